"""Frontier regions: ground rectangles projected through the shared camera model."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.errors import VlmError
from vilam_viz.vlm.config import FrontierConfig
from vilam_viz.vlm.frontiers import (
    FRONTIER_COLORS,
    FRONTIER_NAMES,
    draw_frontiers,
    frontier_masks,
    frontiers,
    project_frontiers,
)


def test_rectangles_tile_the_ground_ahead() -> None:
    cfg = FrontierConfig(near=1.5, far=5.0, center_width=1.2, side_width=2.0)
    left, center, right = frontiers(cfg)
    assert (center.y0, center.y1) == (-0.6, 0.6)
    assert left.y0 == center.y1 and right.y1 == center.y0  # side by side, no gap
    assert left.y1 == pytest.approx(2.6) and right.y0 == pytest.approx(-2.6)
    assert all((f.x0, f.x1) == (1.5, 5.0) for f in (left, center, right))


@pytest.mark.parametrize("pitch,yaw", [(0.15, 0.0), (0.3, 0.2), (0.05, -0.1)])
def test_quadrilaterals_are_the_camera_projection_of_the_corners(pitch: float, yaw: float) -> None:
    cam = CameraModel.from_config(CameraConfig(pitch=pitch, yaw=yaw))
    cfg = FrontierConfig()
    quads = project_frontiers(cam, cfg)
    for f in frontiers(cfg):
        uv, _ = cam.project_ground(f.corners)
        np.testing.assert_allclose(quads[f.name], uv)
        # and the homography says the same (independent path through the camera model)
        hom = np.c_[f.corners, np.ones(4)] @ cam.ground_homography.T
        np.testing.assert_allclose(quads[f.name], hom[:, :2] / hom[:, 2:], atol=1e-6)


@pytest.mark.parametrize("pitch,yaw", [(0.15, 0.0), (0.3, 0.2)])
def test_masks_see_exactly_their_ground_and_match_the_quads(pitch: float, yaw: float) -> None:
    cam = CameraModel.from_config(CameraConfig(pitch=pitch, yaw=yaw))
    cfg = FrontierConfig()
    masks = frontier_masks(cam, cfg)
    assert masks.shape == (3, 480, 640) and masks.dtype == bool
    assert not np.any(masks.sum(axis=0) > 1)  # disjoint
    quads = project_frontiers(cam, cfg)
    for i, f in enumerate(frontiers(cfg)):
        v, u = np.nonzero(masks[i])
        assert len(u) > 500, f"{f.name} frontier barely visible"
        xy, below = cam.pixels_to_ground(np.stack([u, v], axis=-1).astype(float))
        assert below.all()
        eps = 1e-9
        assert np.all((xy[:, 0] >= f.x0 - eps) & (xy[:, 0] <= f.x1 + eps))
        assert np.all((xy[:, 1] >= f.y0 - eps) & (xy[:, 1] <= f.y1 + eps))
        # rasterising the projected quad gives the same region up to its outline
        poly = np.zeros((480, 640), np.uint8)
        cv2.fillPoly(poly, [np.round(quads[f.name] * 16).astype(np.int32)], 1, shift=4)
        inter = np.logical_and(poly > 0, masks[i]).sum()
        union = np.logical_or(poly > 0, masks[i]).sum()
        assert inter / union > 0.97


def test_left_frontier_is_on_the_left_of_the_image() -> None:
    cam = CameraModel.from_config(CameraConfig())
    masks = frontier_masks(cam, FrontierConfig())
    mean_u = [np.nonzero(m)[1].mean() for m in masks]
    assert mean_u[0] < mean_u[1] < mean_u[2]  # left, centre, right


def test_frontier_behind_the_camera_is_a_clear_error() -> None:
    cam = CameraModel.from_config(CameraConfig(x=0.35))
    with pytest.raises(VlmError, match=r"frontiers\.near"):
        project_frontiers(cam, FrontierConfig(near=0.2, far=3.0))


def test_far_must_exceed_near() -> None:
    with pytest.raises(ValueError, match="far"):
        FrontierConfig(near=3.0, far=2.0)


def test_drawing_marks_each_region_in_its_colour() -> None:
    cam = CameraModel.from_config(CameraConfig())
    grey = np.full((480, 640, 3), 128, np.uint8)
    out = draw_frontiers(grey, cam, FrontierConfig())
    assert out.shape == grey.shape and out.dtype == np.uint8
    assert not np.shares_memory(out, grey) and (grey == 128).all()
    masks = frontier_masks(cam, FrontierConfig())
    for i, name in enumerate(FRONTIER_NAMES):
        tint = out[masks[i]].astype(float).mean(axis=0) - 128.0
        colour = np.array(FRONTIER_COLORS[name], float) - 128.0
        assert np.dot(tint, colour) > 0  # tinted towards its own colour
    above = out[:100]  # sky above the horizon is untouched
    assert (above == 128).all()


def test_drawing_refuses_an_image_of_another_size() -> None:
    cam = CameraModel.from_config(CameraConfig())
    with pytest.raises(VlmError, match="640x480"):
        draw_frontiers(np.zeros((100, 100, 3), np.uint8), cam, FrontierConfig())
