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


_SHADE = {  # kind -> weights of the big, mid and grain noise in the shade
    "asphalt": (6, 5, 3),
    "grass": (14, 12, 7),
    "gravel": (6, None, 12),
}
_SHADE_DEFAULT = (5, 4, 1.5)
_JOINT_STEP = {"paving": 0.6, "tiles": 0.5, "concrete": 3.0}


def _pattern(
    kind: str, xs: np.ndarray, ys: np.ndarray, rng: np.random.Generator, res: float
) -> np.ndarray:
    """(3, h, w) float32 RGB planes of one surface kind over world coordinates xs (1, w), ys (h, 1)."""
    # Written for speed, in planes (numpy is slow on a last axis of 3) and with the plain
    # formula's float32 operations in its order, so the texels are bit for bit those of
    # `base + shade (+ 8·mid on green) - 22·checker + cell tint, joints - 38` over (h, w, 3).
    h, w = ys.shape[0], xs.shape[1]
    base = np.array(_BASE[kind], dtype=np.float32)
    big = _smooth_noise(rng, (h, w), 2.0 / res)
    mid = _smooth_noise(rng, (h, w), 0.35 / res)
    # the grain's draws in float64, rounded to float32 before they are scaled (as astype would)
    grain = rng.standard_normal((h, w))
    # fine grain is kept low: it is what JPEG pays most for, and the camera blurs it anyway
    wb, wm, wg = _SHADE.get(kind, _SHADE_DEFAULT)
    green = np.multiply(mid, 8) if kind == "grass" else None
    shade = np.multiply(big, wb, out=big)
    if wm is not None:
        shade += np.multiply(mid, wm, out=mid)
    shade += np.multiply(grain, wg, dtype=np.float32, casting="unsafe")
    img = np.empty((3, h, w), dtype=np.float32)
    for c in range(3):
        if c == 1 and green is not None:
            np.add(np.add(green, base[1], out=green), shade, out=img[1])
        else:
            np.add(shade, base[c], out=img[c])
    if kind in _JOINT_STEP:
        _joints_and_cells(img, kind, xs, ys)
    return img


def _joints_and_cells(img: np.ndarray, kind: str, xs: np.ndarray, ys: np.ndarray) -> None:
    """Darken the checker (tiles), tint each slab and darken the joints of `img`'s planes, in place."""
    step = _JOINT_STEP[kind]
    fx, fy = np.floor(xs / step), np.floor(ys / step)
    if kind == "tiles":
        img -= 22 * ((fx + fy) % 2).astype(np.float32)
    # the cell tint takes 97 values: looked up by the cell's index, not computed per texel
    tint = (np.arange(97, dtype=np.int64).astype(np.float32) / 97.0 - 0.5) * 12
    cx = (fx.astype(np.int64) * 7919) % 97  # (a + b) % 97 == (a % 97 + b % 97) % 97
    cy = (fy.astype(np.int64) * 104729) % 97
    img += tint[np.tile(np.arange(97), 2)][cx.astype(np.uint8) + cy.astype(np.uint8)]
    gx, gy = np.mod(xs[0], step), np.mod(ys[:, 0], step)
    jx = np.minimum(gx, step - gx) < 0.012
    jy = np.minimum(gy, step - gy) < 0.012
    img[:, jy] -= 38  # joint rows, then the joint columns of the other rows: each texel once
    img[:, np.flatnonzero(~jy)[:, None], np.flatnonzero(jx)] -= 38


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
        planes = np.clip(_pattern(str(k), xs, ys[r:e], rng, res), 0, 255).astype(np.uint8)
        img[r:e] = cv2.merge(list(planes))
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
