"""Distillation samples: image histories from recordings joined to VLM annotations, with A_vlm."""

# A sample is an annotated camera frame (joined exactly by (recording_id, stamp_ns), the key
# `vilam-viz annotate` writes) with the n history frames StreamingAttention would feed the model at
# that frame at inference (same window and `select_history`), so training and replay see the same
# inputs. Its A_vlm is the annotation's P(f) painted into the frontier regions through the frame's
# camera (`vlm.maps.vlm_map_at`) at the model's map resolution. Only the frames some sample needs
# are decoded, once, and resized to the model's input size.

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from vilam_viz.camera import CameraModel
from vilam_viz.config import CONFIGS_DIR, load_config
from vilam_viz.errors import RecordingError, TrainError, VlmError
from vilam_viz.models.preprocess import resize_rgb
from vilam_viz.models.streaming import select_history
from vilam_viz.recording.frame import LazyImage
from vilam_viz.vlm.cache import Annotation, AnnotationStore
from vilam_viz.vlm.config import VlmConfig
from vilam_viz.vlm.frontiers import FrontierScores
from vilam_viz.vlm.maps import vlm_map_at

log = logging.getLogger(__name__)

ORACLE_VLM_PRESET = CONFIGS_DIR / "vlm" / "oracle.yaml"


def history_indices(stamps_ns: np.ndarray, now: int, obs_len: int, rate_hz: float) -> np.ndarray:
    """Indices (oldest first, `now` last) of the history StreamingAttention uses at frame `now`.

    The stream keeps frames no older than obs_len / rate before the newest (its cache window)
    and picks the nearest to each 1/rate step with `select_history`.
    """
    keep_ns = (obs_len / rate_hz) * 1e9
    lo = min(int(np.searchsorted(stamps_ns, stamps_ns[now] - keep_ns, side="left")), now)
    window = stamps_ns[lo : now + 1]
    return lo + select_history(window, int(stamps_ns[now]), obs_len, rate_hz)


def vlm_config_for(annotations: Path, explicit: Path | None = None) -> tuple[VlmConfig, Path]:
    """The VLM config (frontier geometry, map smoothing) the annotations were made with.

    `explicit`, else the `<stem>.config.yaml` that `vilam-viz annotate` wrote beside the file,
    else the oracle preset; returns the config and where it came from.
    """
    if explicit is not None:
        return load_config(VlmConfig, Path(explicit)), Path(explicit)
    beside = Path(annotations).with_name(Path(annotations).stem + ".config.yaml")
    if beside.is_file():
        return load_config(VlmConfig, beside), beside
    log.warning("%s not found; frontier geometry from %s", beside, ORACLE_VLM_PRESET)
    return load_config(VlmConfig, preset=ORACLE_VLM_PRESET), ORACLE_VLM_PRESET


@dataclass
class DistillRecording:
    """One recording's samples: the frames they need (decoded once), histories and A_vlm."""

    recording_id: str
    source: str
    images: torch.Tensor  # (F, H, W, 3) uint8 at the model input size; only needed frames
    history: np.ndarray  # (S, n) int64 indices into `images`, oldest first, newest last
    a_vlm: torch.Tensor  # (S, h, w) float32 in [0, 1] at the model's map resolution
    stamps_ns: np.ndarray  # (S,) the annotated frames' stamps
    scores: np.ndarray  # (S, 3) P(f) left, centre, right
    frames: int = 0  # camera frames in the recording
    skipped_no_annotation: int = 0  # frames without an annotation at their stamp
    skipped_bad_image: int = 0  # annotated frames dropped: an undecodable image in their history
    unmatched_annotations: int = 0  # annotations of this recording at no frame's stamp
    annotation_sources: list[tuple[str, str]] = field(default_factory=list)  # (source, model)

    def __len__(self) -> int:
        return int(self.history.shape[0])


def _camera_for(
    camera: CameraModel | None, shape: tuple[int, ...], fallback: VlmConfig
) -> CameraModel:
    h, w = shape[:2]
    cam = camera if camera is not None else CameraModel.from_config(fallback.recording.camera)
    return cam if (cam.width, cam.height) == (w, h) else cam.scaled(w, h)


def load_distill_recording(
    path: Path,
    store: AnnotationStore,
    *,
    image_size: tuple[int, int],
    map_size: tuple[int, int],
    obs_len: int,
    history_rate_hz: float,
    vlm: VlmConfig,
    model: str | None = None,
    prompt_version: str | None = None,
    on_frame: Callable[[], None] | None = None,
) -> DistillRecording:
    """Read a recording (any supported format) and build its distillation samples."""
    scan = _scan_recording(path, store, vlm, model, prompt_version, on_frame)
    rec_id, st, annotated, by_stamp = scan.recording_id, scan.stamps, scan.annotated, scan.by_stamp
    matched = {int(st[i]) for i, _, _ in annotated}
    unmatched = sum(1 for s in by_stamp if s not in matched)
    hist = np.array(
        [history_indices(st, i, obs_len, history_rate_hz) for i, _, _ in annotated],
        dtype=np.int64,
    ).reshape(-1, obs_len)
    decoded, shapes, bad = _decode_needed(path, scan.lazy, np.unique(hist), image_size)
    del scan
    keep = np.array([not (set(h.tolist()) & bad) for h in hist], dtype=bool)
    hist = hist[keep]
    kept = [a for a, k in zip(annotated, keep, strict=True) if k]
    order = sorted(decoded)
    remap = np.full(len(st), -1, dtype=np.int64)
    remap[order] = np.arange(len(order))
    maps = [
        vlm_map_at(_camera_for(cam, shapes[i], vlm), scores, vlm.frontiers, vlm.map, map_size)
        for i, cam, scores in kept
    ]
    h, w = image_size
    return DistillRecording(
        recording_id=rec_id,
        source=str(path),
        images=torch.from_numpy(np.stack([decoded[j] for j in order]))
        if order
        else torch.zeros((0, h, w, 3), dtype=torch.uint8),
        history=remap[hist],
        a_vlm=torch.from_numpy(np.stack(maps)) if maps else torch.zeros((0, *map_size)),
        stamps_ns=st[[i for i, _, _ in kept]].astype(np.int64),
        scores=np.array([tuple(s) for _, _, s in kept], dtype=np.float32).reshape(-1, 3),
        frames=len(st),
        skipped_no_annotation=len(st) - len(annotated),
        skipped_bad_image=len(annotated) - len(kept),
        unmatched_annotations=unmatched,
        annotation_sources=sorted({(a.source, a.model) for a in by_stamp.values()}),
    )


@dataclass
class _Scan:
    """One pass over a recording's frames: stamps, lazy images and the annotated frames."""

    recording_id: str
    by_stamp: dict[int, Annotation]
    stamps: np.ndarray  # (F,) int64, never decreasing
    lazy: list[LazyImage]
    annotated: list[tuple[int, CameraModel | None, FrontierScores]]  # (frame, camera, P)


def _scan_recording(
    path: Path,
    store: AnnotationStore,
    vlm: VlmConfig,
    model: str | None,
    prompt_version: str | None,
    on_frame: Callable[[], None] | None,
) -> _Scan:
    """Walk the frames once without decoding, joining annotations by stamp; refuse unordered."""
    from vilam_viz.recording import open_recording

    stamps: list[int] = []
    lazy: list[LazyImage] = []
    annotated: list[tuple[int, CameraModel | None, FrontierScores]] = []  # (frame, camera, P)
    with open_recording(Path(path), vlm.recording) as rec:
        rec_id = rec.info.recording_id
        try:
            by_stamp = {a.stamp_ns: a for a in store.annotations(rec_id, model, prompt_version)}
        except VlmError as err:  # several annotation sources for this recording
            raise TrainError(f"{path}: {err}") from err
        for frame in rec.frames():
            if on_frame is not None:
                on_frame()
            ann = by_stamp.get(frame.stamp_ns)
            if ann is not None and ann.scores is not None:
                annotated.append((len(stamps), frame.camera, ann.scores))
            stamps.append(frame.stamp_ns)
            lazy.append(frame.image)
    st = np.asarray(stamps, dtype=np.int64)
    if len(st) > 1 and np.any(np.diff(st) < 0):
        raise RecordingError(f"{path}: camera stamps go back in time; cannot build histories")
    return _Scan(rec_id, by_stamp, st, lazy, annotated)


def _decode_needed(
    path: Path, lazy: list[LazyImage], needed: np.ndarray, image_size: tuple[int, int]
) -> tuple[dict[int, np.ndarray], dict[int, tuple[int, ...]], set[int]]:
    """Decode only the frames some history needs, resized; damaged ones are named, not fatal."""
    decoded: dict[int, np.ndarray] = {}
    shapes: dict[int, tuple[int, ...]] = {}
    bad: set[int] = set()
    for j in needed.tolist():
        try:
            rgb = lazy[j].rgb()
        except ValueError as err:  # ImageDecodeError: the frame's bytes are damaged
            log.warning("%s: frame %d not decodable (%s); its samples are skipped", path, j, err)
            bad.add(j)
            continue
        shapes[j] = rgb.shape
        decoded[j] = resize_rgb(rgb, image_size)
    return decoded, shapes, bad


@dataclass
class DistillSamples:
    """Several recordings' samples in one table (frame indices made global)."""

    recording_ids: list[str]
    images: torch.Tensor  # (F, H, W, 3) uint8
    history: torch.Tensor  # (S, n) int64 into images
    a_vlm: torch.Tensor  # (S, h, w)
    recording: np.ndarray  # (S,) index into recording_ids
    stamps_ns: np.ndarray  # (S,)
    counts: dict[str, int] = field(default_factory=dict)
    annotation_sources: list[tuple[str, str]] = field(default_factory=list)  # (source, model)

    def __len__(self) -> int:
        return int(self.history.shape[0])

    @classmethod
    def join(cls, recordings: Sequence[DistillRecording]) -> DistillSamples:
        """The samples of several recordings as one set."""
        ids = [r.recording_id for r in recordings]
        dup = {i for i in ids if ids.count(i) > 1}
        if dup:
            raise TrainError(f"recording {sorted(dup)[0]!r} given more than once")
        offsets = np.cumsum([0] + [int(r.images.shape[0]) for r in recordings])
        h, w = recordings[0].a_vlm.shape[1:] if recordings else (0, 0)
        return cls(
            recording_ids=ids,
            images=torch.cat([r.images for r in recordings]) if recordings else torch.zeros(0),
            history=torch.from_numpy(
                np.concatenate([r.history + o for r, o in zip(recordings, offsets, strict=False)])
                if recordings
                else np.zeros((0, 1), dtype=np.int64)
            ),
            a_vlm=torch.cat([r.a_vlm for r in recordings]) if recordings else torch.zeros(0, h, w),
            recording=np.concatenate(
                [np.full(len(r), k, dtype=np.int64) for k, r in enumerate(recordings)]
            )
            if recordings
            else np.zeros(0, dtype=np.int64),
            stamps_ns=np.concatenate([r.stamps_ns for r in recordings])
            if recordings
            else np.zeros(0, dtype=np.int64),
            counts={
                "recordings": len(recordings),
                "frames": sum(r.frames for r in recordings),
                "samples": sum(len(r) for r in recordings),
                "skipped_no_annotation": sum(r.skipped_no_annotation for r in recordings),
                "skipped_bad_image": sum(r.skipped_bad_image for r in recordings),
                "unmatched_annotations": sum(r.unmatched_annotations for r in recordings),
            },
            annotation_sources=sorted({s for r in recordings for s in r.annotation_sources}),
        )


def split_by_recording(
    recording_ids: Sequence[str],
    sources: Sequence[str],
    val_fraction: float,
    val_recordings: Sequence[str],
    seed: int,
) -> tuple[list[int], list[int]]:
    """(train, validation) recording indices; whole recordings are held out, never frames.

    `val_recordings` names recordings by id or file name; otherwise round(val_fraction · N)
    recordings (at least one when val_fraction > 0 and N >= 2) chosen by a seeded shuffle.
    """
    n = len(recording_ids)
    if val_recordings:
        names = {*val_recordings}
        val = [
            k
            for k in range(n)
            if recording_ids[k] in names
            or Path(sources[k]).name in names
            or Path(sources[k]).stem in names
        ]
        found = (
            {recording_ids[k] for k in val}
            | {Path(sources[k]).name for k in val}
            | {Path(sources[k]).stem for k in val}
        )
        missing = sorted(names - found)
        if missing:
            raise TrainError(f"distill.val_recordings: {missing[0]!r} is not among the recordings")
    elif val_fraction > 0 and n >= 2:
        k_val = min(n - 1, max(1, round(val_fraction * n)))
        order = np.random.default_rng(seed).permutation(
            sorted(range(n), key=recording_ids.__getitem__)
        )
        val = sorted(int(i) for i in order[:k_val])
    else:
        val = []
    train = [k for k in range(n) if k not in val]
    if not train:
        raise TrainError("every recording is held out for validation; none is left to train on")
    return train, val
