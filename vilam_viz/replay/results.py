"""The run directory's record of a replay (`RunRecorder`: frames.jsonl, keyframes/, world.json,
metrics.json, each written under a temporary name and renamed), and reading it back."""

from __future__ import annotations

import bisect
import functools
import io
import json
import logging
import math
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np

from vilam_viz.config import atomic_target, atomic_write_bytes, atomic_write_text
from vilam_viz.core.records import FrameResult, RunInfo, RunStatus, RunSummary
from vilam_viz.metrics import Bookmark, FrameTable, json_safe, to_world_frame
from vilam_viz.metrics.summary import worse_direction
from vilam_viz.replay.config import ReplayConfig
from vilam_viz.rundirs import FRAMES_NAME, KEYFRAMES_DIR, METRICS_NAME, WORLD_NAME

__all__ = [
    "FRAMES_NAME",
    "KEYFRAMES_DIR",
    "METRICS_NAME",
    "WORLD_NAME",
    "RunRecorder",
    "keyframe_indices",
    "read_frames",
    "read_keyframe",
]

log = logging.getLogger(__name__)

FORMAT = "vilam-viz/replay-run"
FORMAT_VERSION = 1


def _round(a: Any, nd: int = 3) -> Any:
    return json_safe(np.round(np.asarray(a, dtype=np.float64), nd))


@functools.lru_cache(maxsize=64)
def _rollout_points(n: int, k: int) -> np.ndarray:
    """The indices of the `k` (or fewer) evenly spaced poses of an n-pose rollout that a frame's
    line keeps (the same few lengths come every frame: kept, read-only)."""
    idx = np.unique(np.round(np.linspace(0, n - 1, k)).astype(int))
    idx.setflags(write=False)
    return idx


def keyframe_name(index: int) -> str:
    """A keyframe's file stem (the frame index, zero-padded)."""
    return f"{index:06d}"


# A keyframe's contents before encoding: (frame index, stamp, the recorded JPEG bytes or None,
# the image (for a JPEG of its pixels), maps by key, the VLM target's image-size map and staleness
# or None). References only: a frame held while it may be bookmarked is encoded only if it is.
_KeyframeParts = tuple[
    int, int, bytes | None, Any, dict[str, np.ndarray], tuple[np.ndarray, bool] | None
]


def _keyframe_parts(r: FrameResult) -> _KeyframeParts:
    """What a keyframe of `r` holds, not yet encoded."""
    assert r.step is not None
    img = r.frame.image
    data = img.encoded if img.encoded is not None and img.format == "jpeg" else None
    vlm = None if r.step.vlm is None else (r.step.vlm.map, bool(r.step.vlm.stale))
    return r.index, r.stamp_ns, data, img if data is None else None, dict(r.step.maps), vlm


def _keyframe_payload(parts: _KeyframeParts) -> tuple[bytes, bytes]:
    """A keyframe's two files' bytes: the image as JPEG and the maps as .npz."""
    index, stamp_ns, data, img, maps, vlm = parts
    if data is None:
        import cv2

        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img.rgb(), cv2.COLOR_RGB2BGR))
        data = bytes(buf) if ok else b""
    arrays: dict[str, np.ndarray] = {
        "frame": np.array(index),
        "stamp_ns": np.array(stamp_ns),
    }
    arrays.update({f"map_{k}": np.asarray(v, dtype=np.float32) for k, v in maps.items()})
    if vlm is not None:
        arrays["vlm_image"] = np.asarray(vlm[0], dtype=np.float32)
        arrays["vlm_stale"] = np.array(vlm[1])
    buf_np = io.BytesIO()
    np.savez_compressed(buf_np, **arrays)  # type: ignore[arg-type]
    return bytes(data), buf_np.getvalue()


class RunRecorder:
    """Writes the run directory's per-frame record and, at `finish`, `metrics.json`."""

    def __init__(self, out_dir: Path, cfg: ReplayConfig) -> None:
        self.out_dir = Path(out_dir)
        self.cfg = cfg
        self.table = FrameTable()
        self.info: RunInfo | None = None
        self._fh: io.TextIOWrapper | None = None
        self._frames_file = ExitStack()  # frames.jsonl: a temporary file renamed at `finish`
        self._last_key_ns: int | None = None
        self._inadmissible_since: dict[str, tuple[int, int]] = {}
        self._last_index = 0
        self.inadmissible_runs: list[Bookmark] = []
        self._world_written = False
        self._t0 = time.perf_counter()
        self._first_ns: int | None = None
        self._last_ns: int | None = None
        self.keyframes: list[int] = []
        # frames that may end up bookmarked: per bookmarked column its current k worst frames
        # (sort key, frame), and each such frame's keyframe held until `finish` decides
        self._worst: dict[str, list[tuple[float, int, int]]] = {}
        self._held: dict[int, _KeyframeParts] = {}
        self._kept: set[int] = set()  # the frames in `keyframes`

    def open(self, info: RunInfo) -> None:
        """Start the run directory's record (frames.jsonl under a temporary name, keyframes/)."""
        self.info = info
        self.out_dir.mkdir(parents=True, exist_ok=True)
        (self.out_dir / KEYFRAMES_DIR).mkdir(exist_ok=True)
        tmp = self._frames_file.enter_context(atomic_target(self.out_dir / FRAMES_NAME))
        self._fh = open(tmp, "w", encoding="utf-8")  # noqa: SIM115 (closed in finish)
        self._t0 = time.perf_counter()

    # per frame ------------------------------------------------------------------------------
    def write(self, r: FrameResult) -> None:
        """Record one open-loop frame (its line, keyframe, world once)."""
        assert self._fh is not None, "RunRecorder.open was not called"
        assert r.step is not None, "open-loop frames always carry a step"
        if self._first_ns is None:
            self._first_ns = r.stamp_ns
        self._last_ns = r.stamp_ns
        self.table.add(r.index, r.stamp_ns, r.columns)
        if not self._world_written:
            self._write_world(r)
        if self._last_key_ns is None or r.stamp_ns - self._last_key_ns >= round(
            self.cfg.export.keyframe_every_s * 1e9
        ):
            self._write_keyframe(r)
            self._last_key_ns = r.stamp_ns
        self._track_inadmissible(r)
        self._hold_if_worst(r)
        self._fh.write(json.dumps(self._line(r), separators=(",", ":")) + "\n")

    def _line(self, r: FrameResult) -> dict[str, Any]:
        k = self.cfg.export.rollout_points
        methods: dict[str, Any] = {}
        for m, mf in r.methods.items():
            if mf is None:
                methods[m] = None
                continue
            world = None
            if mf.rollout is not None:
                idx = _rollout_points(len(mf.rollout), k)
                # without odometry the robot is assumed still at the origin (inputs statement)
                pose = r.pose if r.pose is not None else (0.0, 0.0, 0.0)
                world = _round(to_world_frame(mf.rollout[idx, :2], pose))
            methods[m] = {"command": _round(mf.command, 4), "chosen": mf.chosen, "rollout": world}
        gt = r.frame.ground_truth
        assert r.step is not None
        vlm = r.step.vlm
        return {
            "frame": r.index,
            "stamp_ns": r.stamp_ns,
            "time_s": round(r.time_s, 6),
            "pose": None if r.pose is None else _round(r.pose, 4),
            "human": None if r.human is None else _round(r.human, 4),
            "goal": _round(r.goal, 3),
            "goal_source": r.goal_source,
            "methods": methods,
            "vlm": None
            if vlm is None
            else {
                "scores": _round(vlm.scores, 4),
                "age_s": round(vlm.age_s, 4),
                "stale": vlm.stale,
            },
            "people": None
            if gt is None
            else [[p.id, round(p.x, 3), round(p.y, 3)] for p in gt.people],
            "metrics": json_safe(r.columns),
        }

    def _track_inadmissible(self, r: FrameResult) -> None:
        """Runs of frames where a method had no admissible candidate (bookmarked at their start)."""
        for m, mf in r.methods.items():
            none = mf is not None and mf.chosen < 0
            if none and m not in self._inadmissible_since:
                self._inadmissible_since[m] = (r.index, r.stamp_ns)
                if r.index not in self._kept:  # a bookmark's frame: always kept
                    self._write_keyframe(r)
            elif not none and m in self._inadmissible_since:
                self._close_inadmissible(m, r.index - 1)
        self._last_index = r.index

    def _close_inadmissible(self, method: str, last: int) -> None:
        start, stamp = self._inadmissible_since.pop(method)
        t0 = self._first_ns or stamp
        n = last - start + 1
        self.inadmissible_runs.append(
            Bookmark(
                frame=start,
                stamp_ns=stamp,
                time_s=(stamp - t0) * 1e-9,
                kind="all_inadmissible",
                metric=f"{method}/admissible",
                value=float(n),
                text=f"all_inadmissible: every {method} candidate inadmissible for {n} frame(s) "
                f"from frame {start} (t = {(stamp - t0) * 1e-9:.2f} s)",
            )
        )

    def _write_world(self, r: FrameResult) -> None:
        gt = r.frame.ground_truth
        cam = r.camera
        world = {
            "format": FORMAT,
            "camera": {
                "width": cam.width,
                "height": cam.height,
                "K": cam.K.tolist(),
                "R": cam.R.tolist(),
                "t": cam.t.tolist(),
            },
            "goal_world": None
            if r.frame.goal is None
            else [round(r.frame.goal.x, 4), round(r.frame.goal.y, 4)],
            "obstacles": []
            if gt is None
            else [
                {"id": o.id, "kind": o.kind, "polygon": [list(p) for p in o.polygon]}
                for o in gt.obstacles
            ],
            "scenario": None if gt is None else gt.scenario,
        }
        atomic_write_text(self.out_dir / WORLD_NAME, json.dumps(json_safe(world), indent=1))
        self._world_written = True

    def _bookmark_specs(self) -> list[tuple[str, str, float | None]]:
        """(column, kind, threshold) of every bookmarked column seen so far."""
        cfg = self.cfg.bookmarks
        specs: list[tuple[str, str, float | None]] = []
        for name in self.table.names:
            if name.endswith("/cmd_error"):
                specs.append((name, "command_disagreement", cfg.command_threshold))
            elif name.endswith("/missed_vlm"):
                specs.append((name, "student_missed_target", cfg.missed_threshold))
        return specs

    def _hold_if_worst(self, r: FrameResult) -> None:
        """Keep this frame's keyframe in memory while it is among the k worst of a bookmarked
        column (beyond its threshold): the bookmarks are chosen when the run ends, and a frame
        that is bookmarked then was among the k worst when it was seen, so `finish` can write
        every bookmarked frame's keyframe. At most k frames per column are held."""
        k = self.cfg.bookmarks.per_kind
        if k == 0:
            return
        entered = False
        for name, _, threshold in self._bookmark_specs():
            value = r.columns.get(name)
            if value is None or not math.isfinite(value):
                continue
            high = worse_direction(name) == "high"
            if threshold is not None and (value <= threshold if high else value >= threshold):
                continue
            worst = self._worst.setdefault(name, [])
            # the order `summarize_series` ranks by: worst value first, earlier frame on a tie
            key = (-value if high else value, len(self.table), r.index)
            if len(worst) < k or key < worst[-1]:
                bisect.insort(worst, key)
                del worst[k:]
                entered = True
        if entered and r.index not in self._kept:
            self._held[r.index] = _keyframe_parts(r)  # encoded only if bookmarked at `finish`
        held_now = {f for worst in self._worst.values() for *_, f in worst}
        for f in [f for f in self._held if f not in held_now]:
            del self._held[f]

    def _write_keyframe(self, r: FrameResult) -> None:
        """The recorded image (its own bytes, or a JPEG of the pixels) and every map."""
        self._store_keyframe(r.index, _keyframe_parts(r))

    def _store_keyframe(self, index: int, parts: _KeyframeParts) -> None:
        image, maps = _keyframe_payload(parts)
        base = self.out_dir / KEYFRAMES_DIR / keyframe_name(index)
        atomic_write_bytes(base.with_suffix(".jpg"), image)
        atomic_write_bytes(base.with_suffix(".npz"), maps)
        bisect.insort(self.keyframes, index)
        self._kept.add(index)

    # end ------------------------------------------------------------------------------------
    def bookmarks(self) -> list[Bookmark]:
        """Worst frames per method and kind (command disagreement, student missed the VLM
        target) plus the starts of all-inadmissible runs, in frame order."""
        marks = self.table.bookmarks(self._bookmark_specs(), k=self.cfg.bookmarks.per_kind)
        return sorted([*marks, *self.inadmissible_runs], key=lambda b: (b.frame, b.kind))

    def finish(self, status: RunStatus) -> RunSummary:
        """Close frames.jsonl, write metrics.json; returns the summary (also on interruption)."""
        for m in list(self._inadmissible_since):
            self._close_inadmissible(m, self._last_index)
        if self._fh is not None:
            self._fh.close()
            self._fh = None
            self._frames_file.close()  # renamed into place (also after a failure: what was seen)
        wall = time.perf_counter() - self._t0
        summary = self.table.summarize(
            k=self.cfg.metrics.worst_k,
            worse={n: "low" for n in self.table.names if n.endswith("/admissible")},
        )
        marks = self.bookmarks()
        for b in marks:  # every bookmarked frame keeps its keyframe (export --frames finds it)
            parts = self._held.pop(b.frame, None)
            if parts is not None and b.frame not in self._kept:
                self._store_keyframe(b.frame, parts)
        self._held.clear()
        duration = (
            0.0
            if self._first_ns is None or self._last_ns is None
            else (self._last_ns - self._first_ns) * 1e-9
        )
        result = RunSummary(
            status=status,
            frames=len(self.table),
            duration_s=duration,
            wall_s=wall,
            summary=summary,
            bookmarks=marks,
        )
        self.write_metrics(result)
        return result

    def write_metrics(self, result: RunSummary) -> None:
        """Write metrics.json (atomically) for `result`."""
        info = self.info
        doc: dict[str, Any] = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "name": self.cfg.name,
            "status": result.status,
            "recording": None if info is None else info.recording,
            "recording_id": None if info is None else info.recording_id,
            "frames": result.frames,
            "duration_s": result.duration_s,
            "wall_s": result.wall_s,
            "frames_per_s": result.fps,
            "methods": [] if info is None else list(info.methods),
            "maps": [] if info is None else list(info.maps),
            "variants": {} if info is None else {k: dict(v) for k, v in info.variants.items()},
            "vlm_source": None if info is None else info.vlm_source,
            "notes": [] if info is None else list(info.notes),
            "inputs": [] if info is None else [dict(x) for x in info.inputs],
            "summary": result.summary,
            "bookmarks": [b.to_dict() for b in result.bookmarks],
            "keyframes": self.keyframes,
            "files": dict(result.paths),
        }
        atomic_write_text(
            self.out_dir / METRICS_NAME, json.dumps(json_safe(doc), indent=1, allow_nan=False)
        )


# -- reading a run back (export, compare) ---------------------------------------------------


def read_frames(run_dir: Path) -> list[dict[str, Any]]:
    """Every line of `frames.jsonl` (a line cut by a crash is skipped)."""
    path = Path(run_dir) / FRAMES_NAME
    out = []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                log.warning("%s: skipped an unreadable line", path)
    return out


def keyframe_indices(run_dir: Path) -> list[int]:
    """Frame indices that have a keyframe in `run_dir`."""
    d = Path(run_dir) / KEYFRAMES_DIR
    return sorted(int(p.stem) for p in d.glob("*.npz") if p.stem.isdigit())


def read_keyframe(run_dir: Path, index: int) -> tuple[np.ndarray, dict[str, np.ndarray], bool]:
    """(RGB image, maps by key with 'vlm' at image scale where present, VLM target stale)."""
    import cv2

    base = Path(run_dir) / KEYFRAMES_DIR / keyframe_name(index)
    bgr = cv2.imread(str(base.with_suffix(".jpg")), cv2.IMREAD_COLOR)
    if bgr is None:
        raise OSError(f"{base.with_suffix('.jpg')}: unreadable keyframe image")
    with np.load(base.with_suffix(".npz")) as z:
        maps = {k[4:]: z[k] for k in z.files if k.startswith("map_")}
        if "vlm_image" in z.files:
            maps["vlm"] = z["vlm_image"]
        stale = bool(z["vlm_stale"]) if "vlm_stale" in z.files else False
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), maps, stale
