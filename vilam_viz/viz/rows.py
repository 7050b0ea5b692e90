"""Archetype rows built from Arrow arrays: the component batches `rr.log` and `FrameColumns` take,
in the types and values Rerun's archetypes convert to, without an archetype's per-call work."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import rerun as rr

__all__ = ["Described", "Row", "colors_u32", "constant", "floats", "vec3s"]

# Why not the archetypes: building one (`rr.LineStrips2D(...)`, `rr.Transform3D(...)`) runs
# Rerun's converters field by field, 40-80 us of Python a row (measured here: a 48-strip
# LineStrips2D 47 us, a pose's Transform3D 78 us, against 8 us for the same Arrow arrays made
# directly); a replay frame logs ~28 rows in the sink's thread, which shares the GIL with the
# replay. A `Row` holds the arrays as the archetype would (its descriptors, its field order);
# what is the same every frame (a radius, a draw order, an image format) is converted once by the
# archetype itself (`constant`). tests/viz/test_rows.py compares each against the archetype.

_VEC3 = rr.components.Position3DBatch._ARROW_DATATYPE  # fixed_size_list<float32>[3]


class Described:
    """One component's values already in Arrow (what a `DescribedComponentBatch` holds)."""

    __slots__ = ("array", "descriptor")

    def __init__(self, descriptor: rr.ComponentDescriptor, array: pa.Array) -> None:
        self.descriptor = descriptor
        self.array = array

    def component_descriptor(self) -> rr.ComponentDescriptor:
        """The component (archetype, field, type) these values are logged as."""
        return self.descriptor

    def as_arrow_array(self) -> pa.Array:
        """The values."""
        return self.array


@functools.cache
def _field_order(archetype: type) -> dict[str, int]:
    """The archetype's fields in the order its `as_component_batches` yields them."""
    return {a.name: i for i, a in enumerate(archetype.__attrs_attrs__)}  # type: ignore[attr-defined]


@functools.cache
def _descriptor(archetype: type, field: str) -> rr.ComponentDescriptor:
    return getattr(archetype, f"descriptor_{field}")()


@functools.cache
def _layout(
    archetype: type, names: tuple[str, ...]
) -> tuple[tuple[str, ...], tuple[rr.ComponentDescriptor, ...]]:
    """`names` in the archetype's field order, and their descriptors (the same few every row)."""
    order = _field_order(archetype)
    ordered = tuple(sorted(names, key=order.__getitem__))
    return ordered, tuple(_descriptor(archetype, name) for name in ordered)


class Row:
    """One row of `archetype` from its fields' Arrow arrays (None: the field left out, as an
    archetype leaves out a field not given); logged wherever the archetype would be."""

    # `descriptors` and `arrays` in the archetype's field order (what `FrameColumns` keeps);
    # the component batches are made only for `rr.log`

    __slots__ = ("arrays", "descriptors")

    def __init__(self, archetype: type, **arrays: pa.Array | None) -> None:
        names, descriptors = _layout(archetype, tuple(arrays))
        values = [arrays[name] for name in names]
        if any(v is None for v in values):
            kept = [(d, v) for d, v in zip(descriptors, values, strict=True) if v is not None]
            descriptors = tuple(d for d, _ in kept)
            values = [v for _, v in kept]
        self.descriptors: tuple[rr.ComponentDescriptor, ...] = descriptors
        self.arrays: list[pa.Array] = values

    def as_component_batches(self) -> list[Described]:
        """The row's component batches (`rr.log`'s protocol for an archetype)."""
        return [Described(d, a) for d, a in zip(self.descriptors, self.arrays, strict=True)]


@functools.lru_cache(maxsize=1024)
def constant(archetype: type, field: str, value: Any) -> pa.Array:
    """`archetype`'s `field` for `value` (hashable: numbers, strings, tuples), converted once by
    the archetype itself and reused (Arrow arrays are immutable)."""
    (batch,) = archetype.from_fields(**{field: value}).as_component_batches()  # type: ignore[attr-defined]
    array: pa.Array = batch.as_arrow_array()
    return array


def floats(values: npt.ArrayLike) -> pa.Array:
    """Float32 component values (a radius, a scalar per instance), flattened."""
    return pa.array(np.asarray(values, dtype=np.float32).reshape(-1), pa.float32())


def colors_u32(packed: npt.ArrayLike) -> pa.Array:
    """Colours already packed 0xRRGGBBAA (`log_camera.packed_rgba`), as Rerun stores them."""
    return pa.array(np.asarray(packed, dtype=np.uint32).reshape(-1), pa.uint32())


def vec3s(xyz: npt.ArrayLike) -> pa.Array:
    """(N, 3) points or vectors as Rerun's 3D vector component array."""
    flat = np.ascontiguousarray(xyz, dtype=np.float32).reshape(-1)
    return pa.FixedSizeListArray.from_arrays(pa.array(flat, pa.float32()), type=_VEC3)
