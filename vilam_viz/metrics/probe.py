"""The attention probe: does a map mark people and hazards at all (its mean value on people, on
curbs/obstacles, elsewhere)?"""

# The attention probe: does a map mark people and hazards at all? From ground truth, the mean map
# value on the pixels of people, on the pixels of curbs/obstacles, and elsewhere.
#
# `scene_labels` paints the simulator's ground truth into the image (people as upright boxes facing
# the camera, every static obstacle within `max_range_m` as its extruded footprint; nearer objects
# over farther ones); `attention_probe` resizes a map bilinearly to the label image (as the planner
# reads it) and averages it per class. A class without pixels in a frame gives NaN.

from __future__ import annotations

import functools
from typing import NamedTuple

import cv2
import numpy as np

from vilam_viz.camera import CameraModel
from vilam_viz.geometry import clip_polygon, to_robot_frame
from vilam_viz.groundtruth import GroundTruth
from vilam_viz.metrics.attention import resize_map

__all__ = [
    "ELSEWHERE",
    "PEOPLE",
    "PROBE_CLASSES",
    "STATIC",
    "AttentionProbe",
    "ProbeLabels",
    "attention_probe",
    "scene_labels",
]

ELSEWHERE, PEOPLE, STATIC = 0, 1, 2  # label values: nothing of interest, a person, a curb/obstacle
_PERSON_HEIGHT = {"walking": 1.75, "standing": 1.75, "sitting": 1.3}


class AttentionProbe(NamedTuple):
    """Mean map value on people's pixels, on curbs'/obstacles' pixels, and elsewhere (NaN: none)."""

    people: float
    static: float
    elsewhere: float

    def as_dict(self) -> dict[str, float]:
        """The three class means by name (people, static, elsewhere)."""
        return dict(self._asdict())


PROBE_CLASSES: tuple[str, ...] = AttentionProbe._fields  # the class names, in column order


def attention_probe(attention: np.ndarray, labels: np.ndarray) -> AttentionProbe:
    """Mean of `attention` (h, w), bilinearly resized to `labels`' shape, over each label class."""
    a = resize_map(np.asarray(attention, dtype=np.float64), labels.shape[:2])

    def mean(cls: int) -> float:
        m = labels == cls
        return float(a[m].mean()) if m.any() else float("nan")

    return AttentionProbe(mean(PEOPLE), mean(STATIC), mean(ELSEWHERE))


@functools.lru_cache(maxsize=16)
def _resize_factors(shape: tuple[int, int], out: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(H, h) and (W, w) matrices with `resize_map(a, out) == Rh @ a @ Rw.T` (bilinear is
    separable): column i of Rh is the resize of a map whose rows are all row i of the identity."""
    h, w = shape
    rh = np.stack([resize_map(np.repeat(e[:, None], w, axis=1), out)[:, 0] for e in np.eye(h)], 1)
    rw = np.stack([resize_map(np.repeat(e[None, :], h, axis=0), out)[0, :] for e in np.eye(w)], 1)
    rh.flags.writeable = False
    rw.flags.writeable = False
    return rh, rw


class ProbeLabels:
    """A frame's label image and, per map shape, each class's pixel weights on the map's cells.

    `attention_probe` resizes the map to the labels and averages per class; both steps are
    linear, so for a fixed map shape each class mean is one weighted sum over the map's cells
    (weights = the class's pixels summed through the resize operator). `probe` gives the same
    values as `attention_probe(a, labels)` (to float rounding), for microseconds per map.
    """

    def __init__(self, labels: np.ndarray) -> None:
        self.labels = labels
        self._weights: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

    def weights(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """(3, h·w) per-class weights (PEOPLE, STATIC, ELSEWHERE) and (3,) pixel counts."""
        # sum over a class's pixels of (Rh a Rw^T) = sum over cells of (Rh^T mask Rw) * a
        shape = (int(shape[0]), int(shape[1]))
        got = self._weights.get(shape)
        if got is None:
            rh, rw = _resize_factors(shape, self.labels.shape[:2])
            masks = np.stack([self.labels == c for c in (PEOPLE, STATIC, ELSEWHERE)])
            masks = masks.astype(np.float64)  # (3, H, W)
            w = np.stack([rh.T @ m @ rw for m in masks]).reshape(3, -1)  # (3, h·w)
            got = (w, masks.sum(axis=(1, 2)))
            self._weights[shape] = got
        return got

    def probe(self, attention: np.ndarray) -> AttentionProbe:
        """`attention_probe(attention, self.labels)`, from the cached weights."""
        a = np.asarray(attention, dtype=np.float64)
        w, n = self.weights(a.shape[:2])
        sums = w @ a.ravel()
        means = [float(s / c) if c > 0 else float("nan") for s, c in zip(sums, n, strict=True)]
        return AttentionProbe(*means)


def scene_labels(
    gt: GroundTruth,
    camera: CameraModel,
    size: tuple[int, int] | None = None,
    max_range_m: float = 8.0,
) -> np.ndarray:
    """(H, W) uint8 labels (ELSEWHERE / PEOPLE / STATIC) of the camera image at `size` = (h, w)
    (default the camera's), from ground truth; objects beyond `max_range_m` stay ELSEWHERE."""
    cam = camera if size is None else camera.scaled(size[1], size[0])
    labels = np.zeros((cam.height, cam.width), dtype=np.uint8)
    x_min = float(camera.t[0]) + 0.1  # in front of the camera
    solids: list[tuple[float, np.ndarray, float, int]] = []  # (distance, footprint, height, label)
    # every footprint moved into the robot frame in one call (the same values as one at a time)
    if gt.obstacles:
        sizes = [len(ob.polygon) for ob in gt.obstacles]
        corners = np.asarray([c for ob in gt.obstacles for c in ob.polygon], dtype=np.float64)
        moved = to_robot_frame(corners.reshape(-1, 2), gt.robot)
        for ob, foot in zip(gt.obstacles, np.split(moved, np.cumsum(sizes)[:-1]), strict=True):
            solids.append((0.0, foot, float(ob.height), STATIC))
    for p in gt.people:
        centre = to_robot_frame(np.array([p.x, p.y]), gt.robot)
        ray = centre - camera.t[:2]
        side = np.array([-ray[1], ray[0]]) / max(float(np.hypot(*ray)), 1e-9) * p.radius
        depth = ray / max(float(np.hypot(*ray)), 1e-9) * p.radius
        box = np.array([centre - side - depth, centre + side - depth, centre + side + depth,
                        centre - side + depth])  # fmt: skip
        solids.append((0.0, box, _PERSON_HEIGHT.get(p.state, 1.75), PEOPLE))
    drawn: list[tuple[float, np.ndarray, int]] = []
    for _, foot, height, label in solids:
        if len(foot) < 2:
            continue
        ahead = clip_polygon(foot, foot[:, 0], x_min)  # the part at x >= x_min
        if len(ahead) < 2:
            continue
        dist = float(np.min(np.hypot(ahead[:, 0] - camera.t[0], ahead[:, 1] - camera.t[1])))
        if dist > max_range_m:
            continue
        pts = np.concatenate(
            [np.column_stack([ahead, np.full(len(ahead), z)]) for z in (0.0, height)]
        )  # (2K, 3) the extruded footprint
        pc = cam.robot_to_camera(pts)
        z = np.maximum(pc[:, 2], 1e-3)
        uv = np.stack(
            [cam.K[0, 0] * pc[:, 0] / z + cam.K[0, 2], cam.K[1, 1] * pc[:, 1] / z + cam.K[1, 2]],
            axis=-1,
        )
        drawn.append((dist, uv, label))
    lim = 8 * max(cam.width, cam.height)
    for _, uv, label in sorted(drawn, key=lambda d: -d[0]):  # far first, near paints over
        hull = cv2.convexHull(np.round(np.clip(uv, -lim, lim) * 16).astype(np.int32))
        cv2.fillConvexPoly(labels, hull, label, lineType=cv2.LINE_8, shift=4)
    return labels
