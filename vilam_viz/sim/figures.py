"""Person figures: an upright body (legs, torso, arms) and a head, posed for walking, standing or
sitting."""

# Built per rendered frame from a person's true position, heading and gait phase, in world
# coordinates, as the same convex `Part`s the static world uses; heads are spheres drawn as discs.

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vilam_viz.sim.shapes import Part

SHIRTS = [
    (200, 40, 40),
    (40, 80, 170),
    (40, 140, 70),
    (230, 190, 40),
    (235, 235, 230),
    (35, 35, 38),
    (230, 120, 30),
    (120, 60, 150),
    (30, 150, 160),
    (150, 150, 150),
    (200, 90, 130),
]
PANTS = [(40, 50, 80), (30, 30, 32), (150, 130, 95), (90, 90, 95), (60, 70, 110)]
SKINS = [(240, 200, 170), (210, 160, 120), (160, 110, 75), (100, 70, 50)]
HAIRS = [(30, 25, 20), (90, 60, 35), (200, 170, 110), (140, 140, 140)]


@dataclass(frozen=True)
class Appearance:
    shirt: tuple[int, int, int]
    pants: tuple[int, int, int]
    skin: tuple[int, int, int]
    hair: tuple[int, int, int]


@dataclass(frozen=True)
class Head:
    centre: np.ndarray  # (3,) world
    radius: float
    heading: float  # facing direction, world yaw
    skin: tuple[int, int, int]
    hair: tuple[int, int, int]


def random_appearance(rng: np.random.Generator) -> Appearance:
    """A person's colours and proportions drawn from `rng`."""
    return Appearance(
        SHIRTS[int(rng.integers(len(SHIRTS)))],
        PANTS[int(rng.integers(len(PANTS)))],
        SKINS[int(rng.integers(len(SKINS)))],
        HAIRS[int(rng.integers(len(HAIRS)))],
    )


_CORNERS = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


def _cross(
    a: tuple[float, float, float], b: tuple[float, float, float]
) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(a: tuple[float, float, float]) -> tuple[float, float, float]:
    n = max(math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]), 1e-9)
    return (a[0] / n, a[1] / n, a[2] / n)


_UP = np.array([0.0, 0.0, 1.0])


def _limb(
    p0: np.ndarray,
    p1: np.ndarray,
    w0: float,
    w1: float,
    side: np.ndarray,
    colour: tuple[int, int, int],
    depth: float = 1.0,
) -> Part:
    """A tapered box-section limb from p0 to p1: widths w0, w1 along `side`, times `depth` across it."""
    # plain-float vector algebra: this runs for every limb of every person in every frame
    axis = _unit((float(p1[0] - p0[0]), float(p1[1] - p0[1]), float(p1[2] - p0[2])))
    other = _unit(_cross(axis, (float(side[0]), float(side[1]), float(side[2]))))
    across = _cross(other, axis)
    basis = np.array([across, [depth * o for o in other]])  # (2, 3)
    offs = _CORNERS @ basis  # (4, 3) corner directions
    rings = np.stack([p0 + 0.5 * w0 * offs, p1 + 0.5 * w1 * offs])
    return Part(rings, (float(colour[0]), float(colour[1]), float(colour[2])))


def figure_parts(
    x: float,
    y: float,
    heading: float,
    height: float,
    state: str,
    phase: float,
    speed: float,
    look: Appearance,
) -> tuple[list[Part], Head]:
    """The parts and head of one person (origin at the feet, or the seat centre when sitting):
    `_limb_rows`' limbs built one at a time (`figure_limbs` builds everyone's at once)."""
    rows, head = _limb_rows(PersonPose(x, y, heading, phase, speed, state, height, look))
    c, sn = math.cos(heading), math.sin(heading)
    fwd = np.array([c, sn, 0.0])
    left = np.array([-sn, c, 0.0])
    o = np.array([x, y, 0.0])

    def at(f: float, lft: float, z: float) -> np.ndarray:
        return o + f * fwd + lft * left + z * _UP

    parts = [
        _limb(
            at(*r[0:3]),
            at(*r[3:6]),
            r[6],
            r[7],
            fwd if r[8] else left,
            look.shirt if r[10] else look.pants,
            depth=r[9],
        )
        for r in rows
    ]
    return parts, head


@dataclass(frozen=True)
class PersonPose:
    """What the renderer needs of one person at one instant."""

    x: float
    y: float
    heading: float
    phase: float
    speed: float
    state: str
    height: float
    look: Appearance


def _limb_rows(p: PersonPose) -> tuple[list[tuple[float, ...]], Head]:
    """One person's limbs as rows (f0, l0, z0, f1, l1, z1, w0, w1, side is forward, depth,
    shirt) of (forward, left, up) coordinates from their feet, and their head: the figure's
    geometry, which `figure_parts` and `figure_limbs` both build from."""
    look, height, heading = p.look, p.height, p.heading
    s = height / 1.75
    c, sn = math.cos(heading), math.sin(heading)
    rows: list[tuple[float, ...]] = []

    def limb(
        a: tuple[float, float, float],
        b: tuple[float, float, float],
        w0: float,
        w1: float,
        along_fwd: bool,
        shirt: bool,
        depth: float = 1.0,
    ) -> None:
        rows.append((*a, *b, w0, w1, float(along_fwd), depth, float(shirt)))

    if p.state == "sitting":
        seat = 0.47
        for side in (-1, 1):
            hip, knee, foot = (
                (-0.02, side * 0.1 * s, seat + 0.05),
                (0.4 * s, side * 0.1 * s, seat + 0.05),
                (0.44 * s, side * 0.1 * s, 0.0),
            )
            limb(hip, knee, 0.15 * s, 0.12 * s, False, False)
            limb(knee, foot, 0.11 * s, 0.1 * s, False, False)
        pelvis, chest = (-0.06 * s, 0.0, seat), (-0.1 * s, 0.0, seat + 0.56 * s)
        limb(pelvis, chest, 0.34 * s, 0.4 * s, False, True, depth=0.6)
        for side in (-1, 1):
            sh, hand = (
                (-0.1 * s, side * 0.24 * s, seat + 0.52 * s),
                (0.28 * s, side * 0.16 * s, seat + 0.12),
            )
            limb(sh, hand, 0.09 * s, 0.08 * s, True, True)
        head = (-0.1 * s, 0.0, seat + 0.72 * s)
    else:
        amp = 0.28 * s * min(1.0, p.speed / 1.1) if p.state == "walking" else 0.0
        sw = math.sin(p.phase)
        hip_z = 0.9 * s
        for side in (-1, 1):
            foot_f = side * amp * sw
            hip, foot = (0.0, side * 0.09 * s, hip_z), (foot_f, side * 0.1 * s, 0.0)
            limb(foot, hip, 0.11 * s, 0.15 * s, False, False)
        pelvis, chest = (0.0, 0.0, hip_z - 0.04), (0.0, 0.0, 1.46 * s)
        limb(pelvis, chest, 0.34 * s, 0.44 * s, False, True, depth=0.55)
        for side in (-1, 1):
            hand_f = -side * 0.7 * amp * sw
            sh, hand = (0.0, side * 0.26 * s, 1.42 * s), (hand_f, side * 0.29 * s, 0.8 * s)
            limb(sh, hand, 0.09 * s, 0.08 * s, True, True)
        head = (0.0, 0.0, 1.6 * s)
    o = np.array([p.x, p.y, 0.0])
    fwd = np.array([c, sn, 0.0])
    left = np.array([-sn, c, 0.0])
    centre = o + head[0] * fwd + head[1] * left + head[2] * _UP
    return rows, Head(centre, 0.115 * s, heading, look.skin, look.hair)


def figure_limbs(
    people: Sequence[PersonPose],
) -> tuple[np.ndarray, list[tuple[float, float, float]], list[Head]]:
    """Every person's limbs at once: rings (N, 2, 4, 3), their colours and the heads, bit for bit
    `figure_parts`' parts of each person in turn (tests/sim/test_render.py compares them)."""
    # The renderer's per-frame figures: `figure_parts` runs its vector algebra per limb (about
    # 20 small numpy calls each); here the same IEEE operations run once over all limbs.
    rows: list[tuple[float, ...]] = []
    owner: list[int] = []
    heads: list[Head] = []
    colours: list[tuple[float, float, float]] = []
    for i, p in enumerate(people):
        r, head = _limb_rows(p)
        rows += r
        owner += [i] * len(r)
        heads.append(head)
        pants = (float(p.look.pants[0]), float(p.look.pants[1]), float(p.look.pants[2]))
        shirt = (float(p.look.shirt[0]), float(p.look.shirt[1]), float(p.look.shirt[2]))
        colours += [shirt if row[10] else pants for row in r]
    if not rows:
        return np.zeros((0, 2, 4, 3)), colours, heads
    a = np.array(rows)
    idx = np.array(owner)
    # math.cos/sin as `figure_parts` (numpy's may differ in the last bit)
    pose = np.array([(p.x, p.y, math.cos(p.heading), math.sin(p.heading)) for p in people])[idx]
    hc, hs = pose[:, 2], pose[:, 3]
    o = np.stack([pose[:, 0], pose[:, 1], np.zeros(len(a))], axis=1)
    fwd = np.stack([hc, hs, np.zeros(len(a))], axis=1)
    left = np.stack([-hs, hc, np.zeros(len(a))], axis=1)

    def at(f: np.ndarray, lft: np.ndarray, z: np.ndarray) -> np.ndarray:
        return o + f[:, None] * fwd + lft[:, None] * left + z[:, None] * _UP

    p0, p1 = at(a[:, 0], a[:, 1], a[:, 2]), at(a[:, 3], a[:, 4], a[:, 5])
    side = np.where(a[:, 8:9] > 0, fwd, left)
    axis = _units(p1 - p0)
    other = _units(_crosses(axis, side))
    across = _crosses(other, axis)
    deep = a[:, 9:10] * other
    # _CORNERS @ basis: each corner is ±across ± depth·other (exact products, one rounding)
    offs = _CORNERS[None, :, 0:1] * across[:, None, :] + _CORNERS[None, :, 1:2] * deep[:, None, :]
    rings = np.stack(
        [
            p0[:, None, :] + (0.5 * a[:, 6])[:, None, None] * offs,
            p1[:, None, :] + (0.5 * a[:, 7])[:, None, None] * offs,
        ],
        axis=1,
    )
    return rings, colours, heads


def _units(a: np.ndarray) -> np.ndarray:
    """`_unit` of each row of (N, 3)."""
    x, y, z = a[:, 0], a[:, 1], a[:, 2]
    n = np.maximum(np.sqrt(x * x + y * y + z * z), 1e-9)
    return a / n[:, None]


def _crosses(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """`_cross` of each row pair of (N, 3)."""
    return np.stack(
        [
            a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
        ],
        axis=1,
    )
