"""The rows the log functions build from Arrow arrays (`viz.rows.Row`) hold what the Rerun
archetypes they replace convert to: the same descriptors, in the same order, and equal arrays."""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr

from vilam_viz.geometry import Size
from vilam_viz.groundtruth import PersonGT
from vilam_viz.types import Pose2D
from vilam_viz.viz import CandidateSet
from vilam_viz.viz.log_camera import (
    CHOSEN_RGBA,
    DRAW_ORDER,
    HUMAN_RGBA,
    candidate_colors,
    decimate_indices,
    jet_rgba,
    log_attention_overlay,
    log_camera_image,
    log_candidates_2d,
    log_polyline_2d,
    packed_rgba,
    valid_run_arrays,
)
from vilam_viz.viz.log_world import (
    PERSON_COLORS,
    log_candidates_3d,
    log_people,
    log_polyline_3d,
    log_robot_pose,
    log_scan,
    thin_candidates,
)
from vilam_viz.viz.rows import constant

Logged = list[tuple[str, list[tuple[Any, pa.Array]]]]


class Capture:
    """A `Logs` that keeps every row's (descriptor, Arrow array) pairs, as `rr.log` reads them."""

    def __init__(self) -> None:
        self.rows: Logged = []

    def log(self, entity_path: str, entity: Any, *extra: Any, static: bool = False) -> None:
        batches: list[Any] = []
        for part in (entity, *extra):
            batches += list(part.as_component_batches())
        self.rows.append(
            (entity_path, [(b.component_descriptor(), b.as_arrow_array()) for b in batches])
        )


def assert_same(got: Logged, want: Logged) -> None:
    assert [e for e, _ in got] == [e for e, _ in want]
    for (entity, g), (_, w) in zip(got, want, strict=True):
        assert [d for d, _ in g] == [d for d, _ in w], entity
        for (d, a), (_, b) in zip(g, w, strict=True):
            assert a.type == b.type, (entity, d)
            assert a.equals(b), (entity, d, a, b)


def reference(*rows: tuple[str, Any]) -> Logged:
    """What `rr.log(entity, archetype...)` would read from each row."""
    cap = Capture()
    for entity, parts in rows:
        cap.log(entity, *(parts if isinstance(parts, tuple) else (parts,)))
    return cap.rows


def candidates(rng: np.random.Generator, n: int = 30, t: int = 12) -> CandidateSet:
    valid = rng.random((n, t)) > 0.2
    valid[:, :3] = True
    return CandidateSet(
        pixels=rng.uniform(0, 600, size=(n, t, 2)),
        valid=valid,
        cost=rng.random(n),
        admissible=rng.random(n) > 0.3,
        chosen=4,
        trajectories=rng.normal(size=(n, t, 3)).astype(np.float32),
    )


def test_camera_image_rows() -> None:
    jpeg = b"\xff\xd8\xff" + bytes(range(256)) * 3
    cap = Capture()
    log_camera_image(cap, "/camera/image", jpeg)
    want = reference(
        (
            "/camera/image",
            rr.EncodedImage(contents=jpeg, media_type="image/jpeg", draw_order=0.0),
        )
    )
    assert_same(cap.rows, want)


@pytest.mark.parametrize("stale", [False, True])
def test_attention_overlay_rows(stale: bool) -> None:
    amap = np.random.default_rng(1).random((6, 8)).astype(np.float32)
    cap = Capture()
    log_attention_overlay(
        cap, "/camera/attention/x", amap, Size(width=640, height=480), stale=stale
    )
    rgba = jet_rgba(amap, alpha_max=0.6 * (0.5 if stale else 1.0), gamma=1.0)
    want = reference(
        (
            "/camera/attention/x",
            (
                rr.Image(
                    rgba,
                    color_model="RGBA",
                    opacity=0.99,
                    draw_order=DRAW_ORDER["attention"],
                    magnification_filter="Linear",
                ),
                rr.Transform3D(scale=[640 / 8, 480 / 6, 1.0]),
            ),
        )
    )
    assert_same(cap.rows, want)


def _runs(
    points: np.ndarray, offsets: np.ndarray, select: np.ndarray | None = None
) -> list[np.ndarray]:
    """The (selected) runs as a list of per-strip float32 point arrays: the archetype's own
    conversion of them is the reference, not `strips_2d`'s one-step Arrow array."""
    out = []
    for r in range(len(offsets) - 1):
        if select is None or select[r]:
            out.append(np.asarray(points[offsets[r] : offsets[r + 1]], dtype=np.float32))
    return out


def test_candidates_2d_and_polyline_rows() -> None:
    rng = np.random.default_rng(2)
    cs = candidates(rng)
    cap = Capture()
    log_candidates_2d(cap, "/camera/plan/m", cs, max_points=8)
    idx = decimate_indices(cs.pixels.shape[1], 8)
    pts, offsets, owners = valid_run_arrays(cs.pixels[:, idx], cs.valid[:, idx])
    colors = packed_rgba(candidate_colors(cs.cost, cs.admissible))[owners]
    adm = cs.admissible[owners]
    c = cs.chosen
    assert c is not None
    chosen = valid_run_arrays(cs.pixels[c : c + 1], cs.valid[c : c + 1])
    want = reference(
        (
            "/camera/plan/m/candidates",
            rr.LineStrips2D(
                _runs(pts, offsets, adm), colors=colors[adm], radii=1.0, draw_order=10.0
            ),
        ),
        (
            "/camera/plan/m/inadmissible",
            rr.LineStrips2D(
                _runs(pts, offsets, ~adm), colors=colors[~adm], radii=1.0, draw_order=9.0
            ),
        ),
        (
            "/camera/plan/m/chosen",
            rr.LineStrips2D(
                _runs(*chosen[:2]),
                colors=packed_rgba(CHOSEN_RGBA),
                radii=3.0,
                draw_order=DRAW_ORDER["chosen"],
            ),
        ),
    )
    assert_same(cap.rows, want)
    uv = rng.uniform(0, 600, size=(9, 2))
    ok = np.ones(9, bool)
    ok[4] = False
    cap = Capture()
    log_polyline_2d(cap, "/camera/human", uv, ok)
    p, o, _ = valid_run_arrays(uv.astype(np.float32)[None], ok[None])
    want = reference(
        (
            "/camera/human",
            rr.LineStrips2D(
                _runs(p, o),
                colors=packed_rgba(HUMAN_RGBA),
                radii=2.5,
                draw_order=DRAW_ORDER["human"],
            ),
        )
    )
    assert_same(cap.rows, want)


def _xyz(xy: np.ndarray, z: float) -> np.ndarray:
    p = np.asarray(xy, dtype=np.float32)
    return np.concatenate([p[..., :2], np.full((*p.shape[:-1], 1), z, np.float32)], axis=-1)


def test_world_rows() -> None:
    rng = np.random.default_rng(3)
    cs = candidates(rng)
    cap = Capture()
    log_robot_pose(cap, "/world/robot", Pose2D(1.5, -2.25, 0.7))
    log_scan(cap, "/world/robot/scan", rng.normal(size=(50, 2)), max_points=20)
    log_candidates_3d(cap, "/world/robot/plan/m", cs, max_points=6, max_candidates=10)
    log_polyline_3d(cap, "/world/path/human", rng.normal(size=(7, 2)))
    people = [
        PersonGT(id=3, x=1.0, y=2.0, vx=0.5, vy=-0.1, radius=0.3, state="walking"),
        PersonGT(id=5, x=-1.0, y=0.5, vx=0.0, vy=0.0, radius=0.25, state="sitting"),
    ]
    log_people(cap, "/world/people", people)
    rng = np.random.default_rng(3)
    cs = candidates(rng)
    scan = rng.normal(size=(50, 2)).astype(np.float32)[::3]
    traj = cs.trajectories
    assert traj is not None and cs.chosen is not None
    idx = decimate_indices(traj.shape[1], 6)
    keep = thin_candidates(len(cs), 10, cs.chosen)
    colors = packed_rgba(candidate_colors(cs.cost, cs.admissible))
    path = rng.normal(size=(7, 2))
    xy = np.array([(p.x, p.y) for p in people], dtype=np.float32)
    want = reference(
        (
            "/world/robot",
            rr.Transform3D(
                translation=[1.5, -2.25, 0.0],
                rotation=rr.RotationAxisAngle(axis=[0.0, 0.0, 1.0], radians=0.7),
            ),
        ),
        (
            "/world/robot/scan",
            rr.Points3D(_xyz(scan, 0.15), radii=0.04, colors=packed_rgba((255, 255, 120, 255))),
        ),
        (
            "/world/robot/plan/m/candidates",
            rr.LineStrips3D(list(_xyz(traj[keep][:, idx], 0.02)), colors=colors[keep], radii=0.01),
        ),
        (
            "/world/robot/plan/m/chosen",
            rr.LineStrips3D(
                [_xyz(traj[cs.chosen], 0.02)], colors=packed_rgba(CHOSEN_RGBA), radii=0.04
            ),
        ),
        (
            "/world/path/human",
            rr.LineStrips3D([_xyz(path, 0.02)], colors=packed_rgba(HUMAN_RGBA), radii=0.03),
        ),
        (
            "/world/people",
            rr.Points3D(
                _xyz(xy, 0.9),
                radii=[0.3, 0.25],
                colors=packed_rgba([PERSON_COLORS["walking"], PERSON_COLORS["sitting"]]),
                labels=["3 walking", "5 sitting"],
                show_labels=False,
            ),
        ),
        (
            "/world/people/velocity",
            rr.Arrows3D(
                origins=_xyz(xy, 0.9),
                vectors=[[0.5, -0.1, 0.0], [0.0, 0.0, 0.0]],
                radii=0.03,
                colors=packed_rgba((255, 80, 80)),
            ),
        ),
    )
    assert_same(cap.rows, want)


def test_constant_is_the_archetypes_conversion_and_shared() -> None:
    a = constant(rr.LineStrips2D, "radii", 1.0)
    assert a is constant(rr.LineStrips2D, "radii", 1.0)
    (batch,) = (
        b
        for b in rr.LineStrips2D([[[0, 0], [1, 1]]], radii=1.0).as_component_batches()
        if b.component_descriptor() == rr.LineStrips2D.descriptor_radii()
    )
    assert a.equals(batch.as_arrow_array())
