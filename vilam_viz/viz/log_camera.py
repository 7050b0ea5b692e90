"""Logging of the camera panel: the image, attention heat maps and projected candidates (what is
absent at a frame is cleared, so the viewer never shows a stale map or plan)."""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cv2
import numpy as np
import numpy.typing as npt
import pyarrow as pa
import rerun as rr

from vilam_viz.figures.style import jet_rgba
from vilam_viz.geometry import Size, fit_long_side, resize_map
from vilam_viz.viz.contents import CandidateSet
from vilam_viz.viz.rows import Row, colors_u32, constant

if TYPE_CHECKING:
    from vilam_viz.viz.columns import Logs

__all__ = [
    "CLEAR",
    "CLEAR_TREE",
    "DRAW_ORDER",
    "CandidateRuns",
    "candidate_colors",
    "candidate_runs_2d",
    "decimate_indices",
    "encode_jpeg",
    "jet_rgba",
    "log_attention_overlay",
    "log_camera_image",
    "log_candidate_runs_2d",
    "log_candidates_2d",
    "log_polyline_2d",
    "packed_candidate_colors",
    "packed_rgba",
    "solid_color",
    "split_valid_runs",
    "strips_2d",
    "valid_run_arrays",
]

DRAW_ORDER = {"image": 0.0, "attention": 1.0, "candidates": 10.0, "human": 12.0, "chosen": 15.0}
INADMISSIBLE_RGBA = (130, 130, 130, 70)
CHOSEN_RGBA = (255, 40, 220, 255)
HUMAN_RGBA = (0, 230, 255, 255)


def packed_rgba(colors: npt.ArrayLike) -> np.ndarray:
    """(N, 3|4) uint8 colours (or one) as (N,) uint32 0xRRGGBBAA, the packing Rerun stores."""
    # Rerun packs a uint8 array on every call (a vstack and a copy per colour batch); packed
    # values pass through its converter as they are: the same component values, less work.
    c = np.asarray(colors, dtype=np.uint32)
    c = c.reshape(-1, c.shape[-1])
    alpha = c[:, 3] if c.shape[1] == 4 else np.uint32(0xFF)
    out: np.ndarray = (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | alpha
    return out


_INADMISSIBLE = int(packed_rgba(INADMISSIBLE_RGBA)[0])
# one Clear of each kind, logged as often as an entity is absent (built once: the same rows)
CLEAR = rr.Clear(recursive=False)
CLEAR_TREE = rr.Clear(recursive=True)
_STRIP2D = rr.components.LineStrip2DBatch._ARROW_DATATYPE  # list<fixed_size_list<float32>[2]>
_VEC2 = _STRIP2D.value_type
_BLOB = rr.components.BlobBatch._ARROW_DATATYPE  # list<uint8>


def blob(data: bytes | np.ndarray) -> pa.Array:
    """Bytes as one Rerun blob (an encoded image's or an image buffer's component value)."""
    values = np.frombuffer(data, dtype=np.uint8) if isinstance(data, bytes) else data.reshape(-1)
    offsets = pa.array(np.array([0, len(values)], dtype=np.int32))
    return pa.ListArray.from_arrays(offsets, pa.array(values, pa.uint8()), type=_BLOB)


@functools.lru_cache(maxsize=64)
def _rgba_format(width: int, height: int) -> pa.Array:
    """The ImageFormat of an RGBA uint8 image of this size (converted by rr.Image, once)."""
    fmt = rr.Image(np.zeros((height, width, 4), np.uint8), color_model="RGBA")
    (array,) = (
        b.as_arrow_array()
        for b in fmt.as_component_batches()
        if b.component_descriptor() == rr.Image.descriptor_format()
    )
    return array


def encode_jpeg(rgb: np.ndarray, quality: int = 85) -> bytes:
    """JPEG bytes of an RGB uint8 image (OpenCV encodes BGR: converted here)."""
    ok, buf = cv2.imencode(
        ".jpg",
        cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2BGR),
        [cv2.IMWRITE_JPEG_QUALITY, int(quality)],
    )
    if not ok:
        raise ValueError(f"cannot JPEG-encode an image of shape {np.shape(rgb)}")
    return bytes(buf)


def _media_type(data: bytes) -> str:
    if data[:3] == b"\xff\xd8\xff":
        return "image/jpeg"
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "image/png"
    raise ValueError("encoded image is neither JPEG nor PNG")


def log_camera_image(
    rec: Logs, entity: str, image: bytes | np.ndarray, *, jpeg_quality: int = 85
) -> None:
    """Log the camera frame: recorded JPEG/PNG bytes as they are, or RGB (H×W×3) as a JPEG."""
    data = (
        bytes(image) if isinstance(image, bytes | bytearray) else encode_jpeg(image, jpeg_quality)
    )
    rec.log(
        entity,
        Row(
            rr.EncodedImage,
            blob=blob(data),
            media_type=constant(rr.EncodedImage, "media_type", _media_type(data)),
            draw_order=constant(rr.EncodedImage, "draw_order", DRAW_ORDER["image"]),
        ),
    )


def log_attention_overlay(
    rec: Logs,
    entity: str,
    amap: np.ndarray | None,
    image_size: Size,
    *,
    alpha_max: float = 0.6,
    gamma: float = 1.0,
    stale: bool = False,
    max_side: int = 48,
) -> None:
    """Log a map at low resolution as RGBA, scaled up to `image_size` in the viewer."""
    # The verified recipe for Rerun 0.41: low-res RGBA + Transform3D scale on the same entity +
    # linear magnification + opacity 0.99 (opacity 1 would hide the image underneath). Maps larger
    # than `max_side` pixels on their long side (e.g. A_vlm at image size) are area-averaged down
    # first. A stale map (a VLM target held between annotations) is drawn at half the alpha. None
    # clears the entity.
    if amap is None:
        rec.log(entity, CLEAR)
        return
    a = np.asarray(amap, dtype=np.float32)
    if a.ndim == 2 and max(a.shape) > max_side:
        a = resize_map(a, fit_long_side(Size.of(a), max_side), method="area")
    rgba = jet_rgba(a, alpha_max=alpha_max * (0.5 if stale else 1.0), gamma=gamma)
    h, w = rgba.shape[:2]
    width, height = image_size.width, image_size.height
    rec.log(
        entity,
        Row(
            rr.Image,
            buffer=blob(np.ascontiguousarray(rgba, dtype=np.uint8)),
            format=_rgba_format(w, h),
            opacity=constant(rr.Image, "opacity", 0.99),
            draw_order=constant(rr.Image, "draw_order", DRAW_ORDER["attention"]),
            magnification_filter=constant(rr.Image, "magnification_filter", "Linear"),
        ),
        Row(rr.Transform3D, scale=constant(rr.Transform3D, "scale", (width / w, height / h, 1.0))),
    )


def _cost_gradient(
    cost: np.ndarray, admissible: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(which candidates are admissible, their red and green in [0, 1]): green at the lowest
    total cost through yellow to red at the highest."""
    cost = np.asarray(cost, dtype=np.float64)
    adm = np.asarray(admissible, dtype=bool) & np.isfinite(cost)
    c = cost[adm]
    if len(c) == 0:
        return adm, c, c
    span = float(c.max() - c.min())
    u = (c - c.min()) / span if span > 0 else np.zeros_like(c)
    return adm, np.clip(2.0 * u, 0.0, 1.0), np.clip(2.0 * (1.0 - u), 0.0, 1.0)


def candidate_colors(cost: np.ndarray, admissible: np.ndarray, alpha: int = 210) -> np.ndarray:
    """(N, 4) uint8: admissible candidates from green (lowest total cost) through yellow to red
    (highest); inadmissible ones a faint grey."""
    adm, r, g = _cost_gradient(cost, admissible)
    out = np.tile(np.array(INADMISSIBLE_RGBA, dtype=np.uint8), (len(adm), 1))
    if adm.any():
        out[adm, 0] = np.round(255 * r)
        out[adm, 1] = np.round(220 * g)
        out[adm, 2] = 40
        out[adm, 3] = alpha
    return out


def packed_candidate_colors(
    cost: np.ndarray, admissible: np.ndarray, alpha: int = 210
) -> np.ndarray:
    """`packed_rgba(candidate_colors(cost, admissible, alpha))` in one step (N,) uint32: the
    same values without the (N, 4) array between."""
    adm, r, g = _cost_gradient(cost, admissible)
    out = np.full(len(adm), _INADMISSIBLE, dtype=np.uint32)
    if adm.any():
        # through uint8 as `candidate_colors` stores them
        red = np.round(255 * r).astype(np.uint8).astype(np.uint32)
        green = np.round(220 * g).astype(np.uint8).astype(np.uint32)
        out[adm] = (red << 24) | (green << 16) | np.uint32((40 << 8) | (int(alpha) & 0xFF))
    return out


@functools.lru_cache(maxsize=64)
def solid_color(rgba: tuple[int, ...]) -> pa.Array:
    """One colour as Rerun's colour component array (`colors_u32(packed_rgba(rgba))`), made
    once per colour (Arrow arrays are immutable)."""
    return colors_u32(packed_rgba(rgba))


def decimate_indices(t: int, max_points: int | None) -> np.ndarray:
    """Indices of at most `max_points` samples along a T-point rollout, first and last kept."""
    if max_points is not None and t > max_points and max_points < 2:
        raise ValueError("max_points must be at least 2")
    return _decimate_indices(int(t), max_points)


@functools.lru_cache(maxsize=256)
def _decimate_indices(t: int, max_points: int | None) -> np.ndarray:
    # the same few (T, max_points) every frame: computed once, shared read-only
    if max_points is None or t <= max_points:
        idx = np.arange(t)
    else:
        idx = np.unique(np.round(np.linspace(0, t - 1, max_points)).astype(np.int64))
    idx.setflags(write=False)
    return idx


def valid_run_arrays(
    points: np.ndarray, valid: np.ndarray, min_len: int = 2
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The runs of `split_valid_runs` as arrays: points (P, D), offsets (R + 1,), owners (R,)."""
    # Run r is points[offsets[r]:offsets[r + 1]], in the order of `split_valid_runs`; no Python
    # loop over candidates or runs (the replay draws ~150 strips a frame).
    pts = np.asarray(points)
    v = np.asarray(valid, dtype=bool)
    n, t = v.shape
    flat = pts.reshape(n * t, -1)
    if v.all():
        if t < min_len:
            return flat[:0], np.zeros(1, np.int64), np.zeros(0, np.int64)
        return flat, np.arange(0, n * t + 1, t, dtype=np.int64), np.arange(n)
    starts = v.copy()
    starts[:, 1:] &= ~v[:, :-1]  # a valid point after an invalid one (or at t = 0) opens a run
    flat_s = starts.ravel()
    n_runs = int(flat_s.sum())
    if n_runs == 0:
        return flat[:0], np.zeros(1, np.int64), np.zeros(0, np.int64)
    flat_v = v.ravel()
    ids = (np.cumsum(flat_s) - 1)[flat_v]  # run id of every valid point
    lengths = np.bincount(ids, minlength=n_runs)
    owners = np.nonzero(flat_s)[0] // t
    keep = lengths >= min_len
    kept = flat[flat_v][keep[ids]]
    offsets = np.zeros(int(keep.sum()) + 1, np.int64)
    np.cumsum(lengths[keep], out=offsets[1:])
    return kept, offsets, owners[keep]


def split_valid_runs(
    points: np.ndarray, valid: np.ndarray, min_len: int = 2
) -> tuple[list[np.ndarray], np.ndarray]:
    """Cut each of N polylines (N, T, D) into its runs of consecutive valid points."""
    # Returns the runs (each (L, D), L >= min_len) and, for each, the index of its polyline, so a
    # candidate that leaves the image and comes back is drawn as two strips, never a false chord.
    pts, offsets, owners = valid_run_arrays(points, valid, min_len)
    return [pts[a:b] for a, b in itertools.pairwise(offsets.tolist())], owners


def strips_2d(
    points: np.ndarray, offsets: np.ndarray, select: np.ndarray | None = None
) -> pa.Array:
    """Runs (`valid_run_arrays`) as one Arrow LineStrip2D array (those `select`ed), built in
    one step instead of one conversion per strip."""
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 2)
    offsets = np.asarray(offsets, dtype=np.int64)
    if select is not None:
        lengths = np.diff(offsets)[select]
        pts = pts[np.repeat(select, np.diff(offsets))]
        offsets = np.zeros(len(lengths) + 1, np.int64)
        np.cumsum(lengths, out=offsets[1:])
    inner = pa.FixedSizeListArray.from_arrays(pa.array(pts.ravel(), pa.float32()), type=_VEC2)
    return pa.ListArray.from_arrays(pa.array(offsets.astype(np.int32)), inner, type=_STRIP2D)


@dataclass(frozen=True)
class CandidateRuns:
    """What `log_candidates_2d` draws of a candidate set, before its colours: the valid runs
    (`valid_run_arrays`) of every candidate's thinned points, and the chosen one's in full."""

    points: np.ndarray  # (P, 2) the runs' points, in order
    offsets: np.ndarray  # (R + 1,) run r is points[offsets[r]:offsets[r + 1]]
    owners: np.ndarray  # (R,) the candidate each run belongs to
    chosen: tuple[np.ndarray, np.ndarray] | None  # the chosen one's points and offsets
    # their Arrow strips, made once per selection of runs (Arrow arrays are immutable): the
    # plans that share these runs mostly agree on which candidates are admissible
    _strips: dict[object, pa.Array] = field(default_factory=dict, compare=False, repr=False)

    def strips(self, select: np.ndarray | None = None) -> pa.Array:
        """`strips_2d` of the runs `select`ed (a bool mask over runs; None: the chosen one's)."""
        key = None if select is None else select.tobytes()
        held = self._strips.get(key)
        if held is None:
            if select is None:
                assert self.chosen is not None
                held = strips_2d(*self.chosen)
            else:
                held = strips_2d(self.points, self.offsets, select)
            self._strips[key] = held
        return held


def candidate_runs_2d(candidates: CandidateSet, max_points: int | None = None) -> CandidateRuns:
    """The runs `log_candidates_2d` draws of `candidates` (its rollouts thinned to
    `max_points`; the chosen one not thinned): they depend on the pixels alone, so a caller
    drawing the same candidates with other costs computes them once."""
    idx = decimate_indices(candidates.pixels.shape[1], max_points)
    pts, offsets, owners = valid_run_arrays(candidates.pixels[:, idx], candidates.valid[:, idx])
    chosen = None
    if candidates.chosen is not None:
        c = candidates.chosen
        cp, co, _ = valid_run_arrays(candidates.pixels[c : c + 1], candidates.valid[c : c + 1])
        chosen = (cp, co)
    return CandidateRuns(pts, offsets, owners, chosen)


def log_candidates_2d(
    rec: Logs,
    base: str,
    candidates: CandidateSet | None,
    *,
    max_points: int | None = None,
    radius: float = 1.0,
    chosen_radius: float = 3.0,
) -> None:
    """Projected candidates:"""
    # admissible ones at `base/candidates` coloured by total cost (input order kept), inadmissible
    # ones dimmed at `base/inadmissible` (drawn underneath), the chosen one at `base/chosen`.
    # `max_points` thins each rollout for display (None: every point). None clears all three; no
    # chosen candidate clears `base/chosen`.
    if candidates is None:
        rec.log(base, CLEAR_TREE)
        return
    log_candidate_runs_2d(
        rec,
        base,
        candidate_runs_2d(candidates, max_points),
        candidates.cost,
        candidates.admissible,
        radius=radius,
        chosen_radius=chosen_radius,
    )


def log_candidate_runs_2d(
    rec: Logs,
    base: str,
    runs: CandidateRuns,
    cost: np.ndarray,
    admissible: np.ndarray,
    *,
    radius: float = 1.0,
    chosen_radius: float = 3.0,
) -> None:
    """`log_candidates_2d` of runs made already (`candidate_runs_2d`), coloured by the
    candidates' `cost` (N,) float64 and `admissible` (N,) bool."""
    colors = packed_candidate_colors(cost, admissible)[runs.owners]
    adm = admissible[runs.owners]
    for name, sel, order in (
        ("candidates", adm, DRAW_ORDER["candidates"]),
        ("inadmissible", ~adm, DRAW_ORDER["candidates"] - 1.0),
    ):
        rec.log(
            f"{base}/{name}",
            Row(
                rr.LineStrips2D,
                strips=runs.strips(sel),
                colors=colors_u32(colors[sel]),
                radii=constant(rr.LineStrips2D, "radii", radius),
                draw_order=constant(rr.LineStrips2D, "draw_order", order),
            ),
        )
    if runs.chosen is None:
        rec.log(f"{base}/chosen", CLEAR)
        return
    rec.log(
        f"{base}/chosen",
        Row(
            rr.LineStrips2D,
            strips=runs.strips(),
            colors=solid_color(CHOSEN_RGBA),
            radii=constant(rr.LineStrips2D, "radii", chosen_radius),
            draw_order=constant(rr.LineStrips2D, "draw_order", DRAW_ORDER["chosen"]),
        ),
    )


def log_polyline_2d(
    rec: Logs,
    entity: str,
    pixels: np.ndarray | None,
    valid: np.ndarray | None = None,
    *,
    color: tuple[int, ...] = HUMAN_RGBA,
    radius: float = 2.5,
    draw_order: float = DRAW_ORDER["human"],
) -> None:
    """A projected path (M, 2) such as the human's future path; invalid points split the line."""
    if pixels is None or len(pixels) == 0:
        rec.log(entity, CLEAR)
        return
    px = np.asarray(pixels, dtype=np.float32)[None]
    ok = np.ones(px.shape[:2], dtype=bool) if valid is None else np.asarray(valid, dtype=bool)[None]
    pts, offsets, _ = valid_run_arrays(px, ok)
    rec.log(
        entity,
        Row(
            rr.LineStrips2D,
            strips=strips_2d(pts, offsets),
            colors=solid_color(tuple(color)),
            radii=constant(rr.LineStrips2D, "radii", radius),
            draw_order=constant(rr.LineStrips2D, "draw_order", draw_order),
        ),
    )
