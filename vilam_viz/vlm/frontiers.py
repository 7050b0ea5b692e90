"""The three navigation frontiers: ground rectangles in the robot frame, their image regions, and
the marked image shown to the VLM."""

# The three navigation frontiers: ground rectangles in the robot frame, their image regions through
# the shared camera model, and the marked image shown to the VLM.
#
# Colours and labels are constants, not config: the prompt text names them, so changing them is a
# new prompt version.

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from vilam_viz.camera import CameraModel
from vilam_viz.errors import VlmError
from vilam_viz.vlm.config import FrontierConfig

FRONTIER_NAMES: tuple[str, str, str] = ("left", "center", "right")
# RGB colours the prompt refers to by name.
FRONTIER_COLORS: dict[str, tuple[int, int, int]] = {
    "left": (255, 40, 40),  # red
    "center": (40, 220, 40),  # green
    "right": (40, 110, 255),  # blue
}
FRONTIER_LABELS: dict[str, str] = {"left": "LEFT", "center": "CENTER", "right": "RIGHT"}


class FrontierScores(NamedTuple):
    """P(f): the likelihood that each frontier becomes crowded, each in [0, 1]."""

    left: float
    center: float
    right: float

    def as_dict(self) -> dict[str, float]:
        """The three scores by frontier name."""
        return {"left": self.left, "center": self.center, "right": self.right}


@dataclass(frozen=True)
class Frontier:
    """One frontier: an axis-aligned ground rectangle x in [x0, x1), y in [y0, y1) (robot frame)."""

    name: str
    x0: float
    x1: float
    y0: float
    y1: float

    @property
    def corners(self) -> np.ndarray:
        """(4, 2) ground corners, counter-clockwise seen from above: near-right, far-right, far-left, near-left."""
        return np.array(
            [[self.x0, self.y0], [self.x1, self.y0], [self.x1, self.y1], [self.x0, self.y1]]
        )

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """Boolean mask of (..., 2) ground points inside the rectangle (half-open edges)."""
        x, y = xy[..., 0], xy[..., 1]
        return (x >= self.x0) & (x < self.x1) & (y >= self.y0) & (y < self.y1)


def frontiers(cfg: FrontierConfig) -> tuple[Frontier, Frontier, Frontier]:
    """Left, centre and right rectangles, side by side, from `near` to `far` ahead of the robot."""
    hc = cfg.center_width / 2.0
    return (
        Frontier("left", cfg.near, cfg.far, hc, hc + cfg.side_width),
        Frontier("center", cfg.near, cfg.far, -hc, hc),
        Frontier("right", cfg.near, cfg.far, -hc - cfg.side_width, -hc),
    )


def _check_in_front(camera: CameraModel, cfg: FrontierConfig) -> None:
    """Every corner must lie in front of the camera, else its projection is meaningless."""
    half = cfg.center_width / 2 + cfg.side_width
    corners = np.array([[x, y, 0.0] for x in (cfg.near, cfg.far) for y in (-half, half)])
    depth = camera.robot_to_camera(corners)[:, 2]
    if np.any(depth <= 1e-2):
        raise VlmError(
            f"frontiers.near={cfg.near} m is not in front of the camera "
            f"(camera at x={camera.t[0]:.2f} m); increase frontiers.near"
        )


def project_frontiers(camera: CameraModel, cfg: FrontierConfig) -> dict[str, np.ndarray]:
    """Pixel quadrilaterals (4, 2) of each frontier's ground corners (may extend past the image)."""
    _check_in_front(camera, cfg)
    return {f.name: camera.project_ground(f.corners)[0] for f in frontiers(cfg)}


def _camera_key(camera: CameraModel, cfg: FrontierConfig) -> tuple[object, ...]:
    return (
        camera.width,
        camera.height,
        camera.K.tobytes(),
        camera.R.tobytes(),
        camera.t.tobytes(),
        cfg.model_dump_json(),
    )


@dataclass(frozen=True)
class _Regions:
    masks: np.ndarray  # (3, H, W) bool, read-only
    anchors: tuple[tuple[float, float] | None, ...]  # median (u, v) of each visible region


def _regions(camera: CameraModel, cfg: FrontierConfig) -> _Regions:
    """Masks and label anchors for one camera and geometry, cached (a recording has one camera)."""
    key = _camera_key(camera, cfg)
    reg = _CACHE.get(key)
    if reg is None:
        _check_in_front(camera, cfg)
        v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
        xy, below = camera.pixels_to_ground(np.stack([u, v], axis=-1))  # (H, W, 2), (H, W)
        masks = np.stack([f.contains(xy) & below for f in frontiers(cfg)])  # (3, H, W)
        masks.flags.writeable = False
        anchors = []
        for m in masks:
            vs, us = np.nonzero(m)
            anchors.append((float(np.median(us)), float(np.median(vs))) if len(us) else None)
        reg = _Regions(masks, tuple(anchors))
        if len(_CACHE) >= 16:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = reg
    return reg


_CACHE: dict[tuple[object, ...], _Regions] = {}


def frontier_masks(camera: CameraModel, cfg: FrontierConfig) -> np.ndarray:
    """(3, H, W) bool, read-only: which pixel centres see each frontier's ground (left, centre,
    right).

    Computed by back-projecting every pixel onto the ground with the camera model, so masks are
    exact per pixel and agree with `project_frontiers` up to the pixel grid.
    """
    return _regions(camera, cfg).masks


def draw_frontiers(rgb: np.ndarray, camera: CameraModel, cfg: FrontierConfig) -> np.ndarray:
    """A copy of `rgb` with each frontier outlined, lightly filled and labelled in its colour."""
    if rgb.shape[:2] != (camera.height, camera.width):
        raise VlmError(
            f"image is {rgb.shape[1]}x{rgb.shape[0]} but the camera model is "
            f"{camera.width}x{camera.height}"
        )
    import cv2  # here: a worker builds its model stack without importing OpenCV

    quads = project_frontiers(camera, cfg)
    anchors = _regions(camera, cfg).anchors
    base = np.ascontiguousarray(rgb, dtype=np.uint8)
    fill = base.copy()
    # cv2 wants int32 vertices; clip far-off corners so the fixed-point maths cannot overflow.
    lim = 8 * max(camera.width, camera.height)
    polys = {n: np.clip(np.round(q), -lim, lim).astype(np.int32) for n, q in quads.items()}
    for name in FRONTIER_NAMES:
        cv2.fillPoly(fill, [polys[name]], FRONTIER_COLORS[name])
    out: np.ndarray = cv2.addWeighted(fill, 0.18, base, 0.82, 0.0)
    thick = max(2, round(camera.width / 213))
    for name in FRONTIER_NAMES:
        cv2.polylines(out, [polys[name]], True, FRONTIER_COLORS[name], thick, cv2.LINE_AA)
    scale = 0.9 * camera.width / 640
    for name, anchor in zip(FRONTIER_NAMES, anchors, strict=True):
        if anchor is None:
            continue  # frontier not visible in this image
        text = FRONTIER_LABELS[name]
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
        cu = int(np.clip(anchor[0] - tw / 2, 0, camera.width - tw))
        cv_ = int(np.clip(anchor[1] + th / 2, th, camera.height - 1))
        cv2.putText(out, text, (cu, cv_), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick + 2)
        cv2.putText(
            out, text, (cu, cv_), cv2.FONT_HERSHEY_SIMPLEX, scale, FRONTIER_COLORS[name], thick
        )
    return out


# A frontier the VLM is to judge must be in the picture: each region covers at least this share of
# the image, and the centre one (the robot's own path) shows at least this share of its ground.
MIN_IMAGE_SHARE = 0.01
MIN_CENTER_IN_VIEW = 0.5


@dataclass(frozen=True)
class FrontierView:
    """How much of each frontier one camera shows: the share of the image each region covers and
    the share of each region's projected area inside the image (left, centre, right)."""

    image_share: tuple[float, float, float]
    in_view: tuple[float, float, float]
    behind: str = ""  # why the regions cannot be projected at all (a corner behind the camera)

    def text(self) -> str:
        """'left 9.6 %, centre 27.8 %, right 9.5 % of the image'."""
        if self.behind:
            return self.behind
        parts = [
            f"{n} {100 * s:.1f} %" for n, s in zip(FRONTIER_NAMES, self.image_share, strict=True)
        ]
        return f"{', '.join(parts)} of the image"

    def problem(self) -> str | None:
        """Why the regions are (nearly) outside the image, or None when they are in it: a region
        below MIN_IMAGE_SHARE of the image, or the centre one below MIN_CENTER_IN_VIEW in view."""
        if self.behind:
            return self.behind
        small = [
            n for n, s in zip(FRONTIER_NAMES, self.image_share, strict=True) if s < MIN_IMAGE_SHARE
        ]
        if small:
            return (
                f"{' and '.join(small)} cover{'s' if len(small) == 1 else ''} less than "
                f"{100 * MIN_IMAGE_SHARE:g} % of the image ({self.text()})"
            )
        if self.in_view[1] < MIN_CENTER_IN_VIEW:
            return (
                f"only {100 * self.in_view[1]:.0f} % of the centre frontier's ground is in the "
                f"image (at least {100 * MIN_CENTER_IN_VIEW:g} % is needed)"
            )
        return None


def frontier_view(camera: CameraModel, cfg: FrontierConfig) -> FrontierView:
    """What `camera` shows of the three frontiers (see `FrontierView`)."""
    try:
        masks = frontier_masks(camera, cfg)
        quads = project_frontiers(camera, cfg)
    except VlmError as err:
        return FrontierView((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), behind=str(err))
    import cv2  # here: a worker builds its model stack without importing OpenCV

    n = float(camera.width * camera.height)
    share = tuple(float(m.sum()) / n for m in masks)
    inside = []
    for name, m in zip(FRONTIER_NAMES, masks, strict=True):
        area = abs(float(cv2.contourArea(quads[name].astype(np.float32))))
        inside.append(min(1.0, float(m.sum()) / area) if area > 0 else 0.0)
    return FrontierView((share[0], share[1], share[2]), (inside[0], inside[1], inside[2]))
