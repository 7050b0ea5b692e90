"""The renderer is a real pinhole camera: ground points, object corners and people land where the shared
CameraModel says, and the light variations change the image as configured."""

from __future__ import annotations

import math

import numpy as np

from vilam_viz.sim.config import load_scenario
from vilam_viz.sim.env import SimEnv
from vilam_viz.sim.figures import figure_limbs, figure_parts, random_appearance
from vilam_viz.sim.ground import ground_texture
from vilam_viz.sim.render import PersonPose, Renderer, SceneState, compile_faces
from vilam_viz.sim.world import build_world
from vilam_viz.types import Pose2D


def _to_robot(pose: Pose2D, xy: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    d = np.asarray(xy, dtype=np.float64) - [pose.x, pose.y]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def _to_world(pose: Pose2D, xy: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    return np.array([pose.x + c * xy[0] - s * xy[1], pose.y + s * xy[0] + c * xy[1]])


def test_ground_point_projects_to_the_predicted_pixel_and_back(make_world) -> None:
    world = build_world(make_world(), 0)
    cfg = world.config
    bx0, bx1, by0, by1 = cfg.bounds
    base = ground_texture(
        world.bands,
        cfg.ground_default,
        (bx0 - 20.0, bx1 + 45.0, by0 - 30.0, by1 + 30.0),
        cfg.render.texture_m_per_px,
    )
    mark = np.array([4.2, 0.9])
    tex = base.paint_disc(float(mark[0]), float(mark[1]), 0.06, (255, 0, 255))
    renderer = Renderer(world, texture=tex)
    for pose in (Pose2D(0.0, 0.0, 0.0), Pose2D(0.7, -0.4, 0.25), Pose2D(-1.0, 1.5, -0.3)):
        img = renderer.render(SceneState(0.0, pose, ()))
        r, g, b = (img[..., k].astype(int) for k in range(3))
        ys, xs = np.nonzero((r > 170) & (b > 170) & (g < 110))
        assert len(xs) > 10, "marker not visible"
        seen = np.array([xs.mean(), ys.mean()])
        uv, ok = renderer.cam.project_ground(_to_robot(pose, mark))
        assert ok
        assert np.abs(seen - uv).max() < 1.0  # pixels
        back, below = renderer.cam.pixels_to_ground(seen)
        assert below
        assert np.linalg.norm(_to_world(pose, back) - mark) < 0.03  # metres


def test_box_corners_land_on_projected_pixels(make_world) -> None:
    spec = [
        {
            "kind": "box",
            "x": 6.0,
            "y": 0.5,
            "length": 1.0,
            "width": 1.0,
            "height": 1.0,
            "colour": [20, 40, 250],
        }
    ]
    world = build_world(make_world(spec), 0)
    renderer = Renderer(world)
    pose = Pose2D(0.0, 0.0, 0.0)
    img = renderer.render(SceneState(0.0, pose, ()))
    r, g, b = (img[..., k].astype(int) for k in range(3))
    ys, xs = np.nonzero((b > r + 60) & (b > g + 60))
    corners = np.array([[x, y, z] for x in (5.5, 6.5) for y in (0.0, 1.0) for z in (0.0, 1.0)])
    uv, ok = renderer.cam.project(corners)
    assert ok.all()
    assert abs(xs.min() - uv[:, 0].min()) <= 1.5 and abs(xs.max() - uv[:, 0].max()) <= 1.5
    assert abs(ys.min() - uv[:, 1].min()) <= 1.5 and abs(ys.max() - uv[:, 1].max()) <= 1.5


def test_people_are_upright_figures_where_they_stand(make_world) -> None:
    people = [
        {"state": "standing", "path": [{"x": 7.0, "y": -0.5}], "yaw": math.pi, "height": 1.75}
    ]
    env = SimEnv(
        make_world(people=people, lighting={"sun_elevation": 1.55})
    )  # sun overhead: shadow at the feet
    img = env.observation().image.rgb()
    empty = env.renderer.render(SceneState(0.0, env.pose, ()))
    diff = np.abs(img.astype(int) - empty.astype(int)).sum(axis=2) > 30
    ys, xs = np.nonzero(diff)
    feet, _ = env.camera.project(np.array([[7.0, -0.5, 0.0]]))
    head, _ = env.camera.project(np.array([[7.0, -0.5, 1.75]]))
    figure = ys < feet[0, 1] + 3  # the shadow falls below the feet; the body is above them
    top, bottom = ys[figure].min(), ys[figure].max()
    assert abs(bottom - feet[0, 1]) < 5 and abs(top - head[0, 1]) < 6
    width = xs[figure].max() - xs[figure].min()
    assert 0.2 < width / (bottom - top) < 0.45  # taller than wide
    shirt = np.array(env.world.people[0].look.shirt, dtype=float)
    torso, _ = env.camera.project(np.array([[7.0, -0.5, 1.2]]))
    u, v = np.round(torso[0]).astype(int)
    patch = img[v - 2 : v + 3, u - 2 : u + 3].reshape(-1, 3).astype(float).mean(axis=0)
    assert (
        np.corrcoef(patch, shirt + 1e-3)[0, 1] > 0.8 or np.abs(patch - shirt).max() < 60
    )  # clothing colour


def test_sky_above_horizon_ground_below() -> None:
    env = SimEnv(1, seed=0)
    img = env.observation().image.rgb().astype(float)
    horizon = env.renderer.ground_row
    assert 130 < horizon < 160  # 0.15 rad pitch, fy 615: horizon near row 147
    top = img[:20].mean(axis=(0, 1))
    assert top[2] > top[0] + 20  # blue sky


def test_lighting_variations_change_the_image() -> None:
    dusk = SimEnv(4, seed=0)
    dusk_img = dusk.observation().image.rgb()
    neutral = SimEnv(
        4,
        seed=0,
        sets=[
            "lighting.brightness=1.0",
            "lighting.gamma=1.0",
            "lighting.noise_std=0",
            "lighting.brightness_amplitude=0",
            "lighting.colour_cast=[1,1,1]",
        ],
    )
    neutral_img = neutral.observation().image.rgb()
    assert dusk_img.mean() < 0.8 * neutral_img.mean()  # darker
    assert (
        dusk_img[..., 2].mean() / dusk_img[..., 0].mean()
        < neutral_img[..., 2].mean() / neutral_img[..., 0].mean()
    )  # warm cast
    # low-light noise differs frame to frame but is reproducible
    state = dusk.scene_state()
    a = dusk.renderer.render(state)
    b = dusk.renderer.render(SceneState(state.t, state.pose, state.people, state.frame_index + 1))
    assert np.array_equal(a, dusk.renderer.render(state)) and not np.array_equal(a, b)
    # moving shadows: the same pose later in time has shadows elsewhere
    later = dusk.renderer.render(
        SceneState(state.t + 3.0, state.pose, state.people, state.frame_index)
    )
    assert np.abs(later[300:].astype(int) - a[300:].astype(int)).mean() > 3


def _crowd(rng: np.random.Generator, n: int) -> tuple[PersonPose, ...]:
    """n people in random poses, states and sizes; some headings on the axes (zero components)."""
    out = []
    for i in range(n):
        heading = float(rng.uniform(-4, 4)) if i % 3 else float(i % 4) * math.pi / 2
        out.append(
            PersonPose(
                float(rng.uniform(-20, 20)),
                float(rng.uniform(-10, 10)),
                heading,
                float(rng.uniform(0, 20)),
                float(rng.uniform(0, 2)),
                ("walking", "standing", "sitting")[int(rng.integers(3))],
                float(rng.uniform(1.4, 2.0)),
                random_appearance(rng),
            )
        )
    return tuple(out)


def test_batched_figures_are_figure_parts_bit_for_bit() -> None:
    # the renderer builds every person's limbs at once (`figure_limbs`); the image stays the one
    # of `figure_parts` compiled part by part only if every float is the same, signed zeros too
    world = build_world(load_scenario(3), 0)
    renderer = Renderer(world, size=(252, 196))
    rng = np.random.default_rng(7)
    for _ in range(60):
        people = _crowd(rng, int(rng.integers(1, 8)))
        rings, colours, heads = figure_limbs(people)
        ref = [
            figure_parts(p.x, p.y, p.heading, p.height, p.state, p.phase, p.speed, p.look)
            for p in people
        ]
        parts = [part for ps, _ in ref for part in ps]
        assert rings.tobytes() == np.stack([p.rings for p in parts]).tobytes()
        assert colours == [p.colour for p in parts]
        for (_, want), got in zip(ref, heads, strict=True):
            assert want.centre.tobytes() == got.centre.tobytes()
            assert (want.radius, want.heading, want.skin, want.hair) == (
                got.radius,
                got.heading,
                got.skin,
                got.hair,
            )
        faces, _ = renderer._people_faces(SceneState(0.0, Pose2D(0.0, 0.0, 0.0), people))
        want_faces = compile_faces(parts, renderer.light.sun, renderer.light.ambient)
        for key in ("verts", "normal", "double", "colour", "centroid"):
            a, b = getattr(faces, key), getattr(want_faces, key)
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), key
    empty, no_heads = renderer._people_faces(SceneState(0.0, Pose2D(0.0, 0.0, 0.0), ()))
    assert len(empty.verts) == 0 and no_heads == []
