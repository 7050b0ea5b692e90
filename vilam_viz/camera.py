"""Pinhole camera on the robot: intrinsics, mount pose, projection and the ground-plane homography."""

# Shared by recording (CameraInfo), sim (rendering), vlm (frontiers) and planning (projecting
# rollouts), so it lives outside all of them and depends on numpy only. Conventions (REP-103): robot
# frame x forward, y left, z up; camera optical frame z forward, x right, y down. Lens distortion is
# ignored (rectified images are assumed); CameraInfo's `D` is kept but unused.

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from pydantic import Field

from vilam_viz.config import StrictModel

# Optical axes expressed in the robot frame for a level, forward-looking camera.
_R_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


class CameraConfig(StrictModel):
    """Colour camera intrinsics and mount; defaults are a RealSense D435i colour stream on a Husky."""

    width: int = Field(640, gt=0, description="image width in pixels")
    height: int = Field(480, gt=0, description="image height in pixels")
    fx: float = Field(615.0, gt=0, description="focal length x in pixels")
    fy: float = Field(615.0, gt=0, description="focal length y in pixels")
    cx: float = Field(320.0, description="principal point x in pixels")
    cy: float = Field(240.0, description="principal point y in pixels")
    x: float = Field(0.35, description="camera position forward of the robot origin, m")
    y: float = Field(0.0, description="camera position left of the robot origin, m")
    z: float = Field(0.6, gt=0, description="camera height above the ground, m")
    pitch: float = Field(0.15, description="downward pitch of the optical axis, rad")
    yaw: float = Field(0.0, description="yaw of the optical axis, left positive, rad")


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class CameraModel:
    """A calibrated camera mounted on the robot; all methods are vectorised over points."""

    width: int
    height: int
    K: np.ndarray  # (3, 3) intrinsics
    R: np.ndarray  # (3, 3) camera optical axes in the robot frame (columns x, y, z)
    t: np.ndarray  # (3,) camera centre in the robot frame, m
    D: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @classmethod
    def from_config(cls, cfg: CameraConfig) -> CameraModel:
        """The camera a `CameraConfig` describes (intrinsics and mount)."""
        K = np.array([[cfg.fx, 0.0, cfg.cx], [0.0, cfg.fy, cfg.cy], [0.0, 0.0, 1.0]])
        return cls.from_intrinsics(cfg.width, cfg.height, K, cfg)

    @classmethod
    def from_intrinsics(
        cls, width: int, height: int, K: np.ndarray, mount: CameraConfig | None = None
    ) -> CameraModel:
        """Intrinsics from CameraInfo (`K`/`k`, row-major 3×3) with the mount taken from config."""
        m = mount or CameraConfig()
        R = _rot_z(m.yaw) @ _rot_y(m.pitch) @ _R_OPTICAL
        K = np.asarray(K, dtype=np.float64).reshape(3, 3)
        return cls(int(width), int(height), K, R, np.array([m.x, m.y, m.z], dtype=np.float64))

    def scaled(self, width: int, height: int) -> CameraModel:
        """The same camera at another resolution (for maps at the model's native size)."""
        sx, sy = width / self.width, height / self.height
        S = np.diag([sx, sy, 1.0])
        K = S @ self.K
        # pixel centres: u' + 0.5 = sx (u + 0.5)
        K[0, 2] += 0.5 * sx - 0.5
        K[1, 2] += 0.5 * sy - 0.5
        return CameraModel(width, height, K, self.R, self.t, self.D)

    def robot_to_camera(self, pts: np.ndarray) -> np.ndarray:
        """(..., 3) robot-frame points to (..., 3) optical-frame points."""
        return (np.asarray(pts, dtype=np.float64) - self.t) @ self.R

    def project(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project (..., 3) robot-frame points to (..., 2) pixels and a validity mask.

        Valid means in front of the camera (z > 1 cm) and inside the image.
        """
        pc = self.robot_to_camera(pts)
        z = pc[..., 2]
        in_front = z > 1e-2
        zs = np.where(in_front, z, 1.0)
        u = self.K[0, 0] * pc[..., 0] / zs + self.K[0, 1] * pc[..., 1] / zs + self.K[0, 2]
        v = self.K[1, 1] * pc[..., 1] / zs + self.K[1, 2]
        uv = np.stack([u, v], axis=-1)
        inside = (u >= 0) & (u <= self.width - 1) & (v >= 0) & (v <= self.height - 1)
        return uv, in_front & inside

    def project_ground(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project (..., 2) ground points (z = 0, robot frame) to pixels and a validity mask."""
        xy = np.asarray(xy, dtype=np.float64)
        pts = np.concatenate([xy, np.zeros((*xy.shape[:-1], 1))], axis=-1)
        return self.project(pts)

    @cached_property
    def cache_key(self) -> bytes:
        """Bytes naming what projections depend on (ground homography, image size): the key of
        per-camera caches (planner rollout pixels, the ground memory's grid)."""
        return self.ground_homography.tobytes() + f"{self.width}x{self.height}".encode()

    @cached_property
    def first_visible_ground_m(self) -> float:
        """Distance ahead (robot x, m) of the nearest ground point the image shows, at its centre
        column; inf when the bottom row sees no ground."""
        uv = np.array([[self.width / 2.0, self.height - 1.0]])
        xy, below = self.pixels_to_ground(uv)
        return float(xy[0, 0]) if bool(below[0]) else float("inf")

    @cached_property
    def ground_homography(self) -> np.ndarray:
        """3×3 H mapping homogeneous ground points (x, y, 1) in the robot frame to pixels
        (read-only, computed once: every planning step's projection reads it)."""
        Rt = self.R.T
        h = self.K @ np.column_stack([Rt[:, 0], Rt[:, 1], -Rt @ self.t])
        h.setflags(write=False)
        return h

    def pixels_to_ground(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Back-project (..., 2) pixels to ground points; mask is False above the horizon."""
        uv = np.asarray(uv, dtype=np.float64)
        hom = np.concatenate([uv, np.ones((*uv.shape[:-1], 1))], axis=-1)
        rays = hom @ np.linalg.inv(self.K).T @ self.R.T  # (..., 3) ray directions, robot frame
        below = rays[..., 2] < -1e-9
        s = np.where(below, -self.t[2] / np.where(below, rays[..., 2], -1.0), 0.0)
        xy = self.t[:2] + s[..., None] * rays[..., :2]
        return xy, below
