"""`FrameColumns`: the rows a frame logs, kept and sent as columns (`send_columns`) every few
frames: the same entities, components and times that one `rr.log` per row writes."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, Protocol

import numpy as np
import pyarrow as pa
import rerun as rr

from vilam_viz.viz.paths import FRAME_TIMELINE, ROS_TIME_TIMELINE
from vilam_viz.viz.rows import Row

__all__ = ["FrameColumns", "Logs"]


class Logs(Protocol):
    """Where the `log_*` functions write: a `rr.RecordingStream`, or a `FrameColumns`."""

    def log(self, entity_path: str, entity: Any, *extra: Any, static: bool = False) -> None:
        """Log one row of `entity_path` (archetypes, or component batches) at the current time."""
        ...


class _Batch:
    """A concatenated component array (what `rr.ComponentColumn` partitions)."""

    def __init__(self, array: pa.Array) -> None:
        self.array = array

    def as_arrow_array(self) -> pa.Array:
        """The array of every row's values."""
        return self.array


class FrameColumns:
    """`rr.log` rows of the current frame, sent as one chunk per entity every `every` frames."""

    # One `rr.log` costs about 0.1 ms of Python around its native call (descriptor checks, one
    # chunk per call); a replay frame logs ~28 rows. Each row keeps what `rr.log` would send (the
    # archetypes' component batches, converted as `rr.log` converts them); rows of an entity with
    # the same components become one `send_columns` at the same `frame` and `ros_time`. Static
    # rows, and every row with `every` 0, go to `rr.log` at once (the reference path in tests).
    # `flush` sends what is kept: the sink calls it at close, a failed run's included.

    def __init__(self, rec: rr.RecordingStream, every: int = 100) -> None:
        self.rec = rec
        self.every = int(every)
        self._frames: list[int] = []
        self._stamps: list[int] = []
        # (entity, descriptors) -> (row indices, one list of arrays per descriptor)
        self._groups: dict[tuple[str, tuple[Any, ...]], tuple[list[int], list[list[pa.Array]]]] = {}

    def time(self, frame: int, stamp_ns: int) -> None:
        """Start a row: what is logged next belongs to this frame (the stream's time is set apart)."""
        if self.every <= 0:
            return
        if len(self._frames) >= self.every:
            self.flush()
        self._frames.append(int(frame))
        self._stamps.append(int(stamp_ns))

    def log(self, entity_path: str, entity: Any, *extra: Any, static: bool = False) -> None:
        """One row of `entity_path`, as `rr.log(entity_path, entity, *extra)` at this frame."""
        if static or self.every <= 0 or not self._frames:
            self.rec.log(entity_path, entity, *extra, static=static)
            return
        if type(entity) is Row and not extra:  # (distinct components, none left out)
            key = (entity_path, entity.descriptors)
            arrays = entity.arrays
        else:
            descriptors: list[Any] = []
            arrays = []
            for e in (entity, *extra):
                batches = e.as_component_batches() if hasattr(e, "as_component_batches") else e
                for batch in batches:
                    descr = batch.component_descriptor()
                    array = batch.as_arrow_array()
                    # as `rr.log`: a batch that failed to convert is left out, a repeated one
                    # ignored
                    if array is None or descr in descriptors:
                        continue
                    descriptors.append(descr)
                    arrays.append(array)
            key = (entity_path, tuple(descriptors))
        group = self._groups.get(key)
        if group is None:
            group = self._groups[key] = ([], [[] for _ in key[1]])
        group[0].append(len(self._frames) - 1)
        for kept, array in zip(group[1], arrays, strict=True):
            kept.append(array)

    def flush(self) -> None:
        """Send every kept row, one `send_columns` per entity and set of components."""
        frames = np.asarray(self._frames, dtype=np.int64)
        stamps = np.asarray(self._stamps, dtype=np.int64).astype("datetime64[ns]")
        groups, self._groups = self._groups, {}
        self._frames, self._stamps = [], []
        for (entity, descriptors), (rows, per_component) in groups.items():
            idx = np.asarray(rows, dtype=np.int64)
            self.rec.send_columns(
                entity,
                indexes=[
                    rr.TimeColumn(FRAME_TIMELINE, sequence=frames[idx]),
                    rr.TimeColumn(ROS_TIME_TIMELINE, timestamp=stamps[idx]),
                ],
                columns=[
                    _column(descr, arrays)
                    for descr, arrays in zip(descriptors, per_component, strict=True)
                ],
            )


def _column(descriptor: Any, arrays: Iterable[pa.Array]) -> rr.ComponentColumn:
    """Rows' arrays of one component as a column (row i: arrays[i])."""
    arrays = list(arrays)
    offsets = np.zeros(len(arrays) + 1, dtype=np.int32)
    np.cumsum([len(a) for a in arrays], out=offsets[1:])
    values = arrays[0] if len(arrays) == 1 else pa.concat_arrays(arrays)
    return rr.ComponentColumn(descriptor, _Batch(values), offsets=offsets)
