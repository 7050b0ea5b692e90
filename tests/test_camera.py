"""The shared camera model: projection, ground homography and back-projection agree."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from vilam_viz.camera import CameraConfig, CameraModel


def test_optical_axis_hits_principal_point() -> None:
    cam = CameraModel.from_config(CameraConfig(pitch=0.0))
    uv, ok = cam.project(np.array([[5.0, 0.0, 0.6]]))  # straight ahead at camera height
    assert ok[0]
    np.testing.assert_allclose(uv[0], [320.0, 240.0], atol=1e-9)


def test_left_is_left_and_ground_is_low() -> None:
    cam = CameraModel.from_config(CameraConfig())
    uv, ok = cam.project_ground(np.array([[4.0, 1.0], [4.0, -1.0], [-2.0, 0.0]]))
    assert ok[0] and ok[1] and not ok[2]  # behind the camera is invalid
    assert uv[0, 0] < 320 < uv[1, 0]  # +y (left) projects left of centre
    assert uv[0, 1] > 240  # ground ahead is below the horizon line


@given(st.floats(1.0, 15.0), st.floats(-3.0, 3.0), st.floats(0.0, 0.4))
def test_homography_matches_projection_and_inverts(x: float, y: float, pitch: float) -> None:
    cam = CameraModel.from_config(CameraConfig(pitch=pitch))
    uv, _ = cam.project_ground(np.array([x, y]))
    h = cam.ground_homography @ np.array([x, y, 1.0])
    np.testing.assert_allclose(h[:2] / h[2], uv, rtol=1e-9, atol=1e-6)
    back, ok = cam.pixels_to_ground(uv)
    assert ok
    np.testing.assert_allclose(back, [x, y], atol=1e-6)


def test_scaled_camera_keeps_geometry() -> None:
    cam = CameraModel.from_config(CameraConfig())
    small = cam.scaled(126, 98)
    uv, _ = cam.project_ground(np.array([3.0, 0.5]))
    uvs, _ = small.project_ground(np.array([3.0, 0.5]))
    np.testing.assert_allclose((uvs + 0.5) * [640 / 126, 480 / 98] - 0.5, uv, atol=1e-6)
