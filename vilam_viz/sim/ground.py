"""Procedural ground textures in world coordinates (asphalt, paving slabs, grass, tiles) and their
mip levels."""

# The texture is a top-down image of the ground; the renderer maps it into the camera by the
# ground-plane homography. Textures depend only on the bands and extent (fixed noise seed), so a
# driver's `sim.env.TrialCache` keeps them for the environments of the same scenario.

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vilam_viz.sim.config import GroundBand

_BASE = {
    "asphalt": (82, 82, 85),
    "paving": (172, 166, 156),
    "grass": (86, 128, 56),
    "tiles": (196, 186, 166),
    "concrete": (184, 182, 175),
    "gravel": (162, 150, 128),
}


@dataclass(frozen=True)
class GroundTexture:
    """Mip levels of a top-down ground image; texel (i, j) of level 0 is world (x0 + i·res, y1 - j·res)."""

    levels: tuple[np.ndarray, ...]  # each (H_l, W_l, 3) uint8 RGB
    x0: float
    y1: float
    res: float

    def tex_from_world(self, level: int = 0) -> np.ndarray:
        """3×3 matrix taking homogeneous world (x, y, 1) to level-`level` texel coordinates."""
        s = 2.0**level
        # level-0 texel i0 = (x - x0) / res; pyrDown keeps centres at i_l = (i0 + 0.5) / s - 0.5
        a = np.array(
            [
                [1 / self.res, 0.0, -self.x0 / self.res],
                [0.0, -1 / self.res, self.y1 / self.res],
                [0.0, 0.0, 1.0],
            ]
        )
        b = np.array([[1 / s, 0.0, 0.5 / s - 0.5], [0.0, 1 / s, 0.5 / s - 0.5], [0.0, 0.0, 1.0]])
        return b @ a

    def paint_disc(
        self, x: float, y: float, radius: float, colour: tuple[int, int, int]
    ) -> GroundTexture:
        """A copy with a filled disc painted on the ground (test markers, goal marks)."""
        base = self.levels[0].copy()
        i, j = (x - self.x0) / self.res, (self.y1 - y) / self.res
        cv2.circle(
            base,
            (round(i * 16), round(j * 16)),
            round(radius / self.res * 16),
            colour,
            -1,
            cv2.LINE_AA,
            shift=4,
        )
        return make_levels(base, self.x0, self.y1, self.res, len(self.levels))


def make_levels(base: np.ndarray, x0: float, y1: float, res: float, n: int) -> GroundTexture:
    """A texture with `n` mip levels, each half the previous one's resolution."""
    levels = [base]
    for _ in range(n - 1):
        levels.append(cv2.pyrDown(levels[-1]))
    return GroundTexture(tuple(levels), x0, y1, res)


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cell_px: float) -> np.ndarray:
    """Band-limited noise in [-1, 1]-ish with features about `cell_px` texels wide."""
    h, w = shape
    sh, sw = max(2, int(h / cell_px) + 2), max(2, int(w / cell_px) + 2)
    small = rng.standard_normal((sh, sw)).astype(np.float32)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)


def _pattern(
    kind: str, xs: np.ndarray, ys: np.ndarray, rng: np.random.Generator, res: float
) -> np.ndarray:
    """(h, w, 3) float32 RGB of one surface kind over world coordinates xs (1, w), ys (h, 1)."""
    h, w = ys.shape[0], xs.shape[1]
    base = np.array(_BASE[kind], dtype=np.float32)
    img = np.broadcast_to(base, (h, w, 3)).copy()
    big = _smooth_noise(rng, (h, w), 2.0 / res)
    mid = _smooth_noise(rng, (h, w), 0.35 / res)
    grain = rng.standard_normal((h, w)).astype(np.float32)
    # fine grain is kept low: it is what JPEG pays most for, and the camera blurs it anyway
    if kind == "asphalt":
        shade = 6 * big + 5 * mid + 3 * grain
    elif kind == "grass":
        shade = 14 * big + 12 * mid + 7 * grain
        img[..., 1] += 8 * mid
    elif kind == "gravel":
        shade = 6 * big + 12 * grain
    else:
        shade = 5 * big + 4 * mid + 1.5 * grain
    img += shade[..., None]
    if kind in ("paving", "tiles", "concrete"):
        step = {"paving": 0.6, "tiles": 0.5, "concrete": 3.0}[kind]
        gx, gy = np.mod(xs, step), np.mod(ys, step)
        joint = (np.minimum(gx, step - gx) < 0.012) | (np.minimum(gy, step - gy) < 0.012)
        cell = (
            np.floor(xs / step).astype(np.int64) * 7919
            + np.floor(ys / step).astype(np.int64) * 104729
        ) % 97
        if kind == "tiles":
            checker = ((np.floor(xs / step) + np.floor(ys / step)) % 2).astype(np.float32)
            img -= 22 * checker[..., None]
        img += ((cell.astype(np.float32) / 97.0 - 0.5) * 12)[..., None]
        img[joint] -= 38
    return img


def _texture(
    bands: tuple[tuple[str, float, float], ...],
    default: str,
    extent: tuple[float, float, float, float],
    res: float,
) -> GroundTexture:
    x0, x1, y0, y1 = extent
    w, h = round((x1 - x0) / res), round((y1 - y0) / res)
    rng = np.random.default_rng(20240611)
    xs = (x0 + np.arange(w, dtype=np.float32) * res)[None, :]
    ys = (y1 - np.arange(h, dtype=np.float32) * res)[:, None]
    kind_of_row = np.full(h, default, dtype=object)
    for kind, b0, b1 in bands:
        rows = (ys[:, 0] >= b0) & (ys[:, 0] < b1)
        kind_of_row[rows] = kind
    img = np.empty((h, w, 3), dtype=np.uint8)
    r = 0
    while r < h:  # runs of rows with one surface kind
        k = kind_of_row[r]
        e = r
        while e < h and kind_of_row[e] == k:
            e += 1
        img[r:e] = np.clip(_pattern(str(k), xs, ys[r:e], rng, res), 0, 255).astype(np.uint8)
        r = e
    # a thin darker seam where surfaces meet
    edges = np.flatnonzero(kind_of_row[1:] != kind_of_row[:-1])
    for edge in edges:
        lo, hi = max(0, int(edge) - 1), min(h, int(edge) + 2)
        img[lo:hi] = (img[lo:hi].astype(np.float32) * 0.7).astype(np.uint8)
    return make_levels(img, x0, y1, res, 6)


def ground_texture(
    bands: list[GroundBand], default: str, extent: tuple[float, float, float, float], res: float
) -> GroundTexture:
    """The texture for these bands over extent (x0, x1, y0, y1) at `res` m per texel (computed:
    keep it where it is reused, as `sim.env.TrialCache.ground` does)."""
    key = tuple((b.kind, float(b.y_min), float(b.y_max)) for b in bands)
    ext = (round(extent[0], 3), round(extent[1], 3), round(extent[2], 3), round(extent[3], 3))
    return _texture(key, default, ext, float(res))
