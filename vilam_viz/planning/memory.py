"""A short ground memory of the attention map, so that a hazard seen once is not forgotten when it
leaves the camera's view."""

# A short ground memory of the attention map, so that a hazard seen once is not forgotten when it
# leaves the camera's view or the robot-relative frontiers.
#
# A per-frame map only marks what the camera sees now: the ground closer than about 1.4 m is below
# the image, and frontier regions start 1.5 m ahead and move with the robot, so a curb that was hot
# from 5 m away turns cold at 1.2 m and the planner drives into it. The memory keeps the map on a
# robot-centred ground grid: each plan it is moved by the odometry twist over one control period,
# faded by exp(−period/τ), and fused by maximum with the map's values on the ground cells the camera
# sees now. The soc look-up then reads the grid along the candidate's path. With no memory
# (`social.memory_s` = None, the paper) the planner reads the image alone.

from __future__ import annotations

import numpy as np

from vilam_viz.camera import CameraModel
from vilam_viz.planning.costs import (
    BilinearWeights,
    SharedWeights,
    bilinear_weights,
    project_rollouts,
    sample_with,
)

# Robot-centred grid: x from X_MIN to X_MAX (forward), y from -Y_HALF to Y_HALF, RES_M cells.
X_MIN, X_MAX, Y_HALF, RES_M = -3.0, 9.0, 6.0, 0.1


def _project_grid(camera: CameraModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xs = X_MIN + RES_M * np.arange(round((X_MAX - X_MIN) / RES_M) + 1)
    ys = -Y_HALF + RES_M * np.arange(round(2 * Y_HALF / RES_M) + 1)
    gx, gy = np.meshgrid(xs, ys)  # rows along y, columns along x
    u, v, _, in_image = project_rollouts(gx, gy, camera)
    for a in (u, v, in_image):
        a.setflags(write=False)
    return u, v, in_image


class GroundMemory:
    """The remembered attention on a robot-centred ground grid (rows y, columns x)."""

    def __init__(self, tau_s: float) -> None:
        self.tau_s = tau_s
        rows = round(2 * Y_HALF / RES_M) + 1
        cols = round((X_MAX - X_MIN) / RES_M) + 1
        self.values: np.ndarray = np.zeros((rows, cols), dtype=np.float32)
        self.seen = np.zeros((rows, cols), dtype=np.float32)  # 1 where the camera has seen it
        # per camera (and map shape): the grid's pixels and the weights that read a map there
        self._pixels: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._weights: dict[tuple[bytes, tuple[int, ...]], tuple[np.ndarray, BilinearWeights]] = {}

    def reset(self) -> None:
        """Forget everything (a new episode or recording)."""
        self.values[:] = 0.0
        self.seen[:] = 0.0

    def update(
        self,
        attention: np.ndarray,
        camera: CameraModel,
        v: float,
        w: float,
        period_s: float,
    ) -> None:
        """Move the grid by the motion (v, ω) over `period_s`, fade it, and fuse today's map in."""
        if v != 0.0 or w != 0.0:
            import cv2  # here: a worker builds its model stack without importing OpenCV

            # The robot moved by (dx, dy, dθ); a remembered ground point p (old frame) is at
            # R(−dθ)·(p − d) in the new frame. As an affine map of grid indices:
            th = w * period_s
            half = 0.5 * th
            chord = v * period_s * (np.sin(half) / half if half != 0.0 else 1.0)
            dx, dy = chord * np.cos(half), chord * np.sin(half)
            c, s = np.cos(th), np.sin(th)
            # new (x, y) = [[c, s], [-s, c]] @ (old − d); col = (x − X_MIN)/RES, row = (y + Y_HALF)/RES
            a = np.array([[c, s], [-s, c]])
            off_old = np.array([X_MIN, -Y_HALF])
            t_new = a @ (off_old - np.array([dx, dy])) - off_old
            m = np.hstack([a, (t_new / RES_M)[:, None]])  # maps old (col, row) to new
            size = (self.values.shape[1], self.values.shape[0])
            for name in ("values", "seen"):
                moved: np.ndarray = cv2.warpAffine(
                    getattr(self, name),
                    m,
                    size,
                    flags=cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=0.0,
                )
                setattr(self, name, moved.astype(np.float32, copy=False))
        if self.tau_s > 0:
            self.values *= np.float32(np.exp(-period_s / self.tau_s))
        if not np.issubdtype(attention.dtype, np.floating):
            attention = attention.astype(np.float32)
        cells, weights = self._seen_weights(camera, attention.shape)
        if min(attention.shape) < 2:  # as sample_bilinear: replicate a single row or column
            pad = ((0, attention.shape[0] < 2), (0, attention.shape[1] < 2))
            attention = np.pad(attention, pad, mode="edge")
        now = sample_with(attention, weights)
        values, seen = self.values.reshape(-1), self.seen.reshape(-1)  # views
        values[cells] = np.maximum(values[cells], now.astype(np.float32))
        seen[cells] = 1.0

    def _grid_pixels(self, camera: CameraModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Image pixels (u, v) of every grid cell centre and whether the camera sees that ground
        (kept for the last 8 camera models)."""
        key = camera.cache_key
        hit = self._pixels.get(key)
        if hit is None:
            if len(self._pixels) >= 8:
                self._pixels.pop(next(iter(self._pixels)))
            hit = self._pixels[key] = _project_grid(camera)
        return hit

    def _seen_weights(
        self, camera: CameraModel, shape: tuple[int, ...]
    ) -> tuple[np.ndarray, BilinearWeights]:
        """Flat indices of the grid cells the camera sees and the bilinear weights that read an
        (h, w) map of the camera's image at them (a map with one row or column is read
        edge-padded to two, as `sample_bilinear` does); kept per camera and shape."""
        key = (camera.cache_key, tuple(shape))
        hit = self._weights.get(key)
        if hit is None:
            u, v_px, seen = self._grid_pixels(camera)
            h, w = shape
            sx, sy = w / camera.width, h / camera.height
            us, vs = u[seen] * sx + (0.5 * sx - 0.5), v_px[seen] * sy + (0.5 * sy - 0.5)
            if len(self._weights) >= 8:
                self._weights.pop(next(iter(self._weights)))
            weights = bilinear_weights((max(h, 2), max(w, 2)), us, vs)
            for a in weights:
                a.setflags(write=False)
            hit = self._weights[key] = (np.flatnonzero(seen), weights)
        return hit

    def lookup(
        self, x: np.ndarray, y: np.ndarray, shared: SharedWeights | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Remembered values at robot-frame ground points, and whether each point lies on ground
        the camera has seen (off the grid or never seen: False). `shared`: where the cells and
        weights of read-only x, y are kept for the other planners' memories (the same values)."""
        shape = self.values.shape

        def make(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, ...]:
            col = (x - X_MIN) / RES_M
            row = (y + Y_HALF) / RES_M
            rows, cols = shape
            inside = (col >= 0) & (col <= cols - 1) & (row >= 0) & (row <= rows - 1)
            return (inside, *bilinear_weights(shape, col, row))

        inside, *weights = make(x, y) if shared is None else shared.get(x, y, shape, make)
        w: BilinearWeights = tuple(weights)  # type: ignore[assignment]
        vals, seen = sample_with(self.values, w), sample_with(self.seen, w)
        known = inside & (seen >= 0.5)
        return vals, known
