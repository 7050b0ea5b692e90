"""The attention probe: mean map value on people, on curbs/obstacles and elsewhere, from ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.groundtruth import GroundTruth, ObstacleGT, PersonGT
from vilam_viz.metrics.probe import ELSEWHERE, PEOPLE, STATIC, attention_probe, scene_labels

CAM = CameraModel.from_config(CameraConfig())


def test_probe_equals_its_definition_on_a_constructed_map() -> None:
    a = np.arange(16, dtype=np.float64).reshape(4, 4) / 15.0
    labels = np.zeros((4, 4), dtype=np.uint8)
    labels[0, :2] = PEOPLE  # values 0 and 1/15
    labels[3, 1:] = STATIC  # values 13, 14, 15 / 15
    p = attention_probe(a, labels)
    assert p.people == pytest.approx((0 + 1) / 15 / 2)
    assert p.static == pytest.approx((13 + 14 + 15) / 15 / 3)
    rest = [v for i, v in enumerate(a.ravel()) if labels.ravel()[i] == ELSEWHERE]
    assert p.elsewhere == pytest.approx(float(np.mean(rest)))
    # resized to the labels' resolution first: a constant map gives that constant everywhere
    big = np.zeros((40, 40), dtype=np.uint8)
    big[:10] = PEOPLE
    q = attention_probe(np.full((4, 4), 0.3), big)
    assert q.people == pytest.approx(0.3) and q.elsewhere == pytest.approx(0.3)
    assert math.isnan(q.static)  # no curb/obstacle pixel in this frame


def _gt(people: list[PersonGT], obstacles: list[ObstacleGT]) -> GroundTruth:
    return GroundTruth(0, "t", (0.0, 0.0, 0.0), (0.0, 0.0), None, people, obstacles)


def test_scene_labels_paint_people_and_curbs_where_the_camera_sees_them() -> None:
    person = PersonGT(0, 4.0, 0.0, 0.0, 0.0, 0.3)
    curb = ObstacleGT(1, "curb", [(2.5, -1.0), (2.8, -1.0), (2.8, 1.0), (2.5, 1.0)], 0.12)
    behind = ObstacleGT(2, "box", [(-2.0, -0.5), (-1.5, -0.5), (-1.5, 0.5), (-2.0, 0.5)], 1.0)
    labels = scene_labels(_gt([person], [curb, behind]), CAM, size=(120, 160))
    assert labels.shape == (120, 160)
    (u, v), ok = CAM.scaled(160, 120).project(np.array([4.0, 0.0, 1.0]))
    assert ok and labels[int(v), int(u)] == PEOPLE  # the person's chest, straight ahead
    (cu, cv), ok = CAM.scaled(160, 120).project(np.array([2.65, 0.0, 0.06]))
    assert ok and labels[int(cv), int(cu)] == STATIC  # the curb across the path
    assert (labels == STATIC).sum() < (labels == ELSEWHERE).sum()
    # the box behind the robot is not in the image; nothing beyond max_range_m is painted
    far = _gt([PersonGT(0, 12.0, 0.0, 0.0, 0.0, 0.3)], [])
    assert not (scene_labels(far, CAM, size=(120, 160)) == PEOPLE).any()
    # a nearer person hides a farther obstacle behind them
    wall = ObstacleGT(3, "wall", [(6.0, -3.0), (6.3, -3.0), (6.3, 3.0), (6.0, 3.0)], 3.0)
    both = scene_labels(_gt([person], [wall]), CAM, size=(120, 160))
    assert both[int(v), int(u)] == PEOPLE
    # a map that is 1 exactly on the person's pixels probes 1 there and 0 elsewhere
    m = (labels == PEOPLE).astype(np.float64)
    p = attention_probe(m, labels)
    assert p.people == 1.0 and p.elsewhere == 0.0 and p.static == 0.0
