"""Person figures: an upright body (legs, torso, arms) and a head, posed for walking, standing or
sitting."""

# Built per rendered frame from a person's true position, heading and gait phase, in world
# coordinates, as the same convex `Part`s the static world uses; heads are spheres drawn as discs.

from __future__ import annotations

import math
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
    """The parts and head of one person (origin at the feet, or the seat centre when sitting)."""
    s = height / 1.75
    c, sn = math.cos(heading), math.sin(heading)
    fwd = np.array([c, sn, 0.0])
    left = np.array([-sn, c, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    o = np.array([x, y, 0.0])

    def at(f: float, lft: float, z: float) -> np.ndarray:
        return o + f * fwd + lft * left + z * up

    parts: list[Part] = []
    if state == "sitting":
        seat = 0.47
        for side in (-1, 1):
            hip, knee, foot = (
                at(-0.02, side * 0.1 * s, seat + 0.05),
                at(0.4 * s, side * 0.1 * s, seat + 0.05),
                at(0.44 * s, side * 0.1 * s, 0.0),
            )
            parts.append(_limb(hip, knee, 0.15 * s, 0.12 * s, left, look.pants))
            parts.append(_limb(knee, foot, 0.11 * s, 0.1 * s, left, look.pants))
        pelvis, chest = at(-0.06 * s, 0.0, seat), at(-0.1 * s, 0.0, seat + 0.56 * s)
        parts.append(_limb(pelvis, chest, 0.34 * s, 0.4 * s, left, look.shirt, depth=0.6))
        for side in (-1, 1):
            sh, hand = (
                at(-0.1 * s, side * 0.24 * s, seat + 0.52 * s),
                at(0.28 * s, side * 0.16 * s, seat + 0.12),
            )
            parts.append(_limb(sh, hand, 0.09 * s, 0.08 * s, fwd, look.shirt))
        head = at(-0.1 * s, 0.0, seat + 0.72 * s)
    else:
        amp = 0.28 * s * min(1.0, speed / 1.1) if state == "walking" else 0.0
        sw = math.sin(phase)
        hip_z = 0.9 * s
        for side in (-1, 1):
            foot_f = side * amp * sw
            hip, foot = at(0.0, side * 0.09 * s, hip_z), at(foot_f, side * 0.1 * s, 0.0)
            parts.append(_limb(foot, hip, 0.11 * s, 0.15 * s, left, look.pants))
        pelvis, chest = at(0.0, 0.0, hip_z - 0.04), at(0.0, 0.0, 1.46 * s)
        parts.append(_limb(pelvis, chest, 0.34 * s, 0.44 * s, left, look.shirt, depth=0.55))
        for side in (-1, 1):
            hand_f = -side * 0.7 * amp * sw
            sh, hand = at(0.0, side * 0.26 * s, 1.42 * s), at(hand_f, side * 0.29 * s, 0.8 * s)
            parts.append(_limb(sh, hand, 0.09 * s, 0.08 * s, fwd, look.shirt))
        head = at(0.0, 0.0, 1.6 * s)
    return parts, Head(head, 0.115 * s, heading, look.skin, look.hair)
