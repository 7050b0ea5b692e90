"""3D parts the world is built from (convex extrusions and flat panels) and the static obstacle
builders."""

# A `Part` is a convex solid between two rings of K vertices (a box, a tapered limb, a cylinder as a
# K-gon) or a double-sided flat quad (a fence picket, a window). Obstacles are lists of parts plus
# their true footprint (for ground truth and collisions); the LiDAR sees whatever part crosses its
# scan plane, so a 0.12 m curb is invisible to a 0.35 m scan while a fence rail is not.

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vilam_viz.groundtruth import ObstacleKind

_COLOURS: dict[str, tuple[int, int, int]] = {
    "box": (168, 122, 72),
    "fence": (70, 92, 78),
    "pillar": (178, 172, 160),
    "chair": (150, 96, 52),
    "table": (205, 200, 190),
    "curb": (196, 194, 186),
    "wall": (190, 150, 120),
    "tree": (96, 70, 48),
    "lamp": (60, 62, 66),
    "bench": (120, 84, 50),
}
# (length, width, height) defaults per kind
_SIZES: dict[str, tuple[float, float, float]] = {
    "box": (0.8, 0.6, 0.7),
    "fence": (4.0, 0.05, 1.05),
    "pillar": (0.5, 0.5, 2.8),
    "fence_pillar": (1.8, 0.5, 2.8),
    "chair": (0.46, 0.46, 0.9),
    "table": (0.8, 0.8, 0.74),
    "curb": (3.0, 0.3, 0.12),
    "wall": (12.0, 8.0, 9.0),
    "tree": (0.3, 0.3, 4.5),
    "lamp": (0.14, 0.14, 4.2),
    "bench": (1.6, 0.5, 0.85),
}


def default_size(kind: str) -> tuple[float, float, float]:
    """The default (length, width, height) of an obstacle kind, m."""
    return _SIZES[kind]


def default_colour(kind: str) -> tuple[int, int, int]:
    """The default RGB colour of an obstacle kind."""
    return _COLOURS.get(kind, (150, 150, 150))


@dataclass(frozen=True)
class Part:
    """A convex solid between ring `rings[0]` (K, 3) and ring `rings[1]`, or a flat panel (K = 2)."""

    rings: np.ndarray  # (2, K, 3) world coordinates
    colour: tuple[float, float, float]
    panel: bool = False  # double-sided quad between two 2-point rings
    sides: tuple[bool, ...] | None = None  # which side faces to draw (None: all)
    caps: tuple[bool, bool] = (True, True)  # draw ring 0 / ring 1 caps

    @property
    def centroid(self) -> np.ndarray:
        """The mean of the part's vertices."""
        return self.rings.reshape(-1, 3).mean(axis=0)


def rect(cx: float, cy: float, yaw: float, length: float, width: float) -> np.ndarray:
    """(4, 2) counter-clockwise corners of a rectangle centred at (cx, cy), `length` along yaw."""
    c, s = math.cos(yaw), math.sin(yaw)
    hl, hw = 0.5 * length, 0.5 * width
    local = np.array([[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]])
    return local @ np.array([[c, s], [-s, c]]) + np.array([cx, cy])


def ngon(cx: float, cy: float, radius: float, k: int = 10) -> np.ndarray:
    """(k, 2) counter-clockwise regular polygon (a cylinder's cross-section)."""
    a = np.arange(k) * (2 * math.pi / k)
    return np.stack([cx + radius * np.cos(a), cy + radius * np.sin(a)], axis=-1)


def prism(poly: np.ndarray, z0: float, z1: float, colour: tuple[float, float, float]) -> Part:
    """A vertical extrusion of a convex CCW polygon between heights z0 and z1."""
    poly = np.asarray(poly, dtype=np.float64)
    k = len(poly)
    bottom = np.column_stack([poly, np.full(k, z0)])
    top = np.column_stack([poly, np.full(k, z1)])
    return Part(np.stack([bottom, top]), colour, caps=(z0 > 0.005, True))


def box(
    cx: float,
    cy: float,
    yaw: float,
    length: float,
    width: float,
    z0: float,
    z1: float,
    colour: tuple[float, float, float],
    split: float = 0.0,
) -> list[Part]:
    """A box as one part, or as pieces of at most `split` m along its length (for depth sorting).

    Long flat things (curbs, rails, walls) are split so the painter's sort stays right when a
    person stands beside them; the pieces hide the faces between them.
    """
    n = max(1, math.ceil(length / split)) if split > 0 else 1
    if n == 1:
        return [prism(rect(cx, cy, yaw, length, width), z0, z1, colour)]
    c, s = math.cos(yaw), math.sin(yaw)
    piece = length / n
    parts = []
    for i in range(n):
        off = -0.5 * length + (i + 0.5) * piece
        p = prism(rect(cx + c * off, cy + s * off, yaw, piece, width), z0, z1, colour)
        # ring order: 0 = -width side, 1 = +length end, 2 = +width side, 3 = -length end
        sides = (True, i == n - 1, True, i == 0)
        parts.append(Part(p.rings, colour, sides=sides, caps=p.caps))
    return parts


def panel(
    p0: tuple[float, float],
    p1: tuple[float, float],
    z0: float,
    z1: float,
    colour: tuple[float, float, float],
) -> Part:
    """A double-sided vertical quad from p0 to p1 (a picket, a window, a sign)."""
    bottom = np.array([[p0[0], p0[1], z0], [p1[0], p1[1], z0]])
    top = np.array([[p0[0], p0[1], z1], [p1[0], p1[1], z1]])
    return Part(np.stack([bottom, top]), colour, panel=True, caps=(False, False))


def _shade(colour: tuple[int, int, int], f: float) -> tuple[float, float, float]:
    return (colour[0] * f, colour[1] * f, colour[2] * f)


@dataclass(frozen=True)
class Obstacle:
    """A static obstacle: ground-truth footprint (convex, CCW), height and the parts drawn for it."""

    id: int
    kind: ObstacleKind
    polygon: np.ndarray  # (K, 2) footprint, world frame, CCW
    height: float
    parts: list[Part] = field(default_factory=list)


@dataclass(frozen=True)
class Footprint:
    """Where an obstacle stands: centre (x, y), yaw (rad, `length` along it), its length, width
    and height (m).

    The obstacle builders take one of these instead of six loose floats. `local` and `rect` do
    the body-frame arithmetic they did inline, with the same expressions in the same order, so
    the worlds built from a footprint are bit-identical to those built from the loose values.
    """

    x: float
    y: float
    yaw: float
    length: float
    width: float
    height: float

    def local(self, lx: float, ly: float) -> tuple[float, float]:
        """The world (x, y) of body-frame point (lx, ly): `lx` along yaw, `ly` to its left."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return self.x + c * lx - s * ly, self.y + s * lx + c * ly

    def rect(self) -> np.ndarray:
        """(4, 2) counter-clockwise corners of the footprint's length x width rectangle."""
        return rect(self.x, self.y, self.yaw, self.length, self.width)

    def box(
        self, z0: float, z1: float, colour: tuple[float, float, float], split: float = 0.0
    ) -> list[Part]:
        """The footprint's rectangle extruded from z0 to z1, as `box` (split into <= `split` m
        pieces when > 0)."""
        return box(self.x, self.y, self.yaw, self.length, self.width, z0, z1, colour, split)


def lidar_segments(parts: list[Part], height: float) -> np.ndarray:
    """(S, 4) x0 y0 x1 y1 segments where the solid parts cross the scan plane at `height`."""
    segs = []
    for p in parts:
        if p.panel:
            continue
        z0, z1 = p.rings[0, :, 2], p.rings[1, :, 2]
        lo, hi = min(z0.min(), z1.min()), max(z0.max(), z1.max())
        if not (lo <= height <= hi) or np.ptp(z1 - z0) > 1e-6 or abs(z1[0] - z0[0]) < 1e-9:
            continue  # only vertical extrusions are sliced (figures are handled as circles)
        t = (height - z0[0]) / (z1[0] - z0[0])
        ring = p.rings[0, :, :2] + t * (p.rings[1, :, :2] - p.rings[0, :, :2])
        segs.append(np.column_stack([ring, np.roll(ring, -1, axis=0)]))
    return np.concatenate(segs) if segs else np.zeros((0, 4))


def build_obstacle(
    oid: int, kind: str, footprint: Footprint, colour: tuple[int, int, int]
) -> list[Obstacle]:
    """The obstacle(s) of a spec kind standing on `footprint`, in `colour`; `fence_pillar` yields
    a pillar and the four fences around it."""
    fp = footprint
    x, y, yaw, length, width, height = fp.x, fp.y, fp.yaw, fp.length, fp.width, fp.height
    col = colour
    if kind == "box":
        return [Obstacle(oid, "box", fp.rect(), height, fp.box(0.0, height, col))]
    if kind == "curb":
        parts = fp.box(0.0, height, col, split=1.0)
        return [Obstacle(oid, "curb", fp.rect(), height, parts)]
    if kind == "wall":
        return [Obstacle(oid, "wall", fp.rect(), height, _building(fp, col))]
    if kind == "pillar":
        poly = ngon(x, y, 0.5 * length, 12)
        parts = [
            prism(poly, 0.0, height, col),
            prism(ngon(x, y, 0.5 * length + 0.04, 12), 0.0, 0.12, _shade(col, 0.85)),
        ]
        return [Obstacle(oid, "pillar", poly, height, parts)]
    if kind == "fence":
        poly = rect(x, y, yaw, length, max(width, 0.05))
        return [Obstacle(oid, "fence", poly, height, _fence(fp, col))]
    if kind == "fence_pillar":
        return _fence_pillar(oid, fp)
    if kind in _FURNITURE:
        gt_kind, build = _FURNITURE[kind]
        return [Obstacle(oid, gt_kind, fp.rect(), height, build(fp, col))]
    if kind == "tree":
        return [_tree(oid, fp, col)]
    if kind == "lamp":
        poly = ngon(x, y, 0.5 * length, 8)
        c, s = math.cos(yaw), math.sin(yaw)
        head = box(x + 0.35 * c, y + 0.35 * s, yaw, 0.7, 0.16, height - 0.12, height, col)
        parts = [prism(poly, 0.0, height, col), *head]
        return [Obstacle(oid, "post", poly, height, parts)]
    raise ValueError(f"unknown obstacle kind {kind!r}")


def _fence_pillar(oid: int, fp: Footprint) -> list[Obstacle]:
    """A pillar `fp.width` across and the four 1 m fences of a `fp.length` square around it (ids
    `oid`, then `oid` + 1 to + 4), in the kinds' default colours."""
    x, y, yaw, length, width, height = fp.x, fp.y, fp.yaw, fp.length, fp.width, fp.height
    pillar = Footprint(x, y, yaw, width, width, height)
    out = list(build_obstacle(oid, "pillar", pillar, default_colour("pillar")))
    fc = default_colour("fence")
    half = 0.5 * length
    c, s = math.cos(yaw), math.sin(yaw)
    for i, (ox, oy, fy) in enumerate(
        [(0, -half, 0.0), (half, 0, 0.5 * math.pi), (0, half, 0.0), (-half, 0, 0.5 * math.pi)]
    ):
        fx, fyy = x + c * ox - s * oy, y + s * ox + c * oy
        poly = rect(fx, fyy, yaw + fy, length + 0.05, 0.05)
        parts = _fence(Footprint(fx, fyy, yaw + fy, length, 0.05, 1.0), fc)
        out.append(Obstacle(oid + 1 + i, "fence", poly, 1.0, parts))
    return out


def _tree(oid: int, fp: Footprint, col: tuple[int, int, int]) -> Obstacle:
    """A trunk `fp.length` across (a pillar to the ground truth) under a two-cone crown; the
    crown is round, so the footprint's yaw and width are not used."""
    x, y, length, height = fp.x, fp.y, fp.length, fp.height
    r = 0.5 * length
    poly = ngon(x, y, r, 8)
    leaf = (62.0, 112.0, 48.0)
    parts = [
        prism(poly, 0.0, 0.62 * height, col),
        Part(
            np.stack([_ring3(x, y, 1.1, 0.45 * height, 9), _ring3(x, y, 1.5, 0.7 * height, 9)]),
            leaf,
        ),
        Part(
            np.stack([_ring3(x, y, 1.5, 0.7 * height, 9), _ring3(x, y, 0.55, height, 9)]),
            _shade((62, 112, 48), 1.08),
        ),
    ]
    return Obstacle(oid, "pillar", poly, height, parts)


def _ring3(x: float, y: float, r: float, z: float, k: int) -> np.ndarray:
    return np.column_stack([ngon(x, y, r, k), np.full(k, z)])


def _fence(fp: Footprint, col: tuple[int, int, int]) -> list[Part]:
    """Posts every <= 2 m, three rails (one in the LiDAR plane) and thin pickets between them,
    along `fp.length` and `fp.height` tall (a fence is drawn thin whatever `fp.width` says)."""
    x, y, yaw, length, height = fp.x, fp.y, fp.yaw, fp.length, fp.height
    parts: list[Part] = []
    n_posts = max(2, math.ceil(length / 2.0) + 1)
    post_col = _shade(col, 0.8)
    for i in range(n_posts):
        lx = -0.5 * length + i * length / (n_posts - 1)
        px, py = fp.local(lx, 0.0)
        parts += box(px, py, yaw, 0.07, 0.07, 0.0, height + 0.05, post_col)
    for z0, z1 in ((0.06, 0.12), (0.30, 0.40), (height - 0.06, height)):
        parts += box(x, y, yaw, length, 0.04, z0, z1, col, split=1.2)
    n_pick = max(1, int(length / 0.13))
    for i in range(n_pick):
        lx = -0.5 * length + (i + 0.5) * length / n_pick
        a = fp.local(lx - 0.012, 0.0)
        b = fp.local(lx + 0.012, 0.0)
        parts.append(panel(a, b, 0.12, height - 0.06, _shade(col, 0.92)))
    return parts


def _legs(fp: Footprint, z1: float, t: float, col: tuple[float, float, float]) -> list[Part]:
    """Four `t` x `t` legs up to `z1`, inset `t` from the corners of the footprint."""
    yaw, length, width = fp.yaw, fp.length, fp.width
    out: list[Part] = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            lx, ly = sx * (0.5 * length - t), sy * (0.5 * width - t)
            px, py = fp.local(lx, ly)
            out += box(px, py, yaw, t, t, 0.0, z1, col)
    return out


def _chair(fp: Footprint, col: tuple[int, int, int]) -> list[Part]:
    """A chair facing +yaw: four legs, a seat at 0.45 m and a backrest at the rear edge."""
    yaw, length, width, height = fp.yaw, fp.length, fp.width, fp.height
    seat = 0.45
    parts = _legs(fp, seat - 0.04, 0.04, _shade(col, 0.7))
    parts += fp.box(seat - 0.04, seat, col)
    bx, by = fp.local(-0.5 * length + 0.025, 0.0)
    parts += box(bx, by, yaw, 0.05, width, seat, height, col)
    return parts


def _table(fp: Footprint, col: tuple[int, int, int]) -> list[Part]:
    """A table: four grey legs and a 4 cm top at `fp.height`."""
    height = fp.height
    parts = _legs(fp, height - 0.04, 0.05, (90.0, 90.0, 95.0))
    parts += fp.box(height - 0.04, height, col)
    return parts


def _bench(fp: Footprint, col: tuple[int, int, int]) -> list[Part]:
    """A bench facing +width: two grey supports, a seat at 0.42-0.47 m and a backrest."""
    yaw, length, width, height = fp.yaw, fp.length, fp.width, fp.height
    parts: list[Part] = []
    for sx in (-1, 1):
        px, py = fp.local(sx * (0.5 * length - 0.1), 0.0)
        parts += box(px, py, yaw, 0.06, width * 0.9, 0.0, 0.42, (70.0, 70.0, 74.0))
    parts += fp.box(0.42, 0.47, col)
    bx, by = fp.local(0.0, -0.5 * width + 0.03)
    parts += box(bx, by, yaw, length, 0.05, 0.55, height, col)
    return parts


def _building(fp: Footprint, col: tuple[int, int, int]) -> list[Part]:
    """A facade block with a darker ground floor and rows of windows on its four sides."""
    length, width, height = fp.length, fp.width, fp.height
    parts = fp.box(0.0, 3.2, _shade(col, 0.75), split=3.0)
    parts += fp.box(3.2, height, col, split=3.0)
    glass = (70.0, 88.0, 108.0)
    for side in range(4):
        along = length if side % 2 == 0 else width
        off = (0.5 * width if side % 2 == 0 else 0.5 * length) + 0.03
        n = max(1, int(along / 2.2))
        for i in range(n):
            la = -0.5 * along + (i + 0.5) * along / n
            for z0 in np.arange(3.8, height - 1.2, 2.6):
                if side == 0:
                    a, b = (la - 0.55, -off), (la + 0.55, -off)
                elif side == 2:
                    a, b = (la + 0.55, off), (la - 0.55, off)
                elif side == 1:
                    a, b = (off, la - 0.55), (off, la + 0.55)
                else:
                    a, b = (-off, la + 0.55), (-off, la - 0.55)
                pa, pb = fp.local(*a), fp.local(*b)
                parts.append(panel(pa, pb, float(z0), float(z0) + 1.4, glass))
    return parts


# Furniture built from a footprint box: requested kind -> (ground-truth kind, part builder).
_FURNITURE: dict[
    str, tuple[ObstacleKind, Callable[[Footprint, tuple[int, int, int]], list[Part]]]
] = {
    "chair": ("chair", _chair),
    "table": ("table", _table),
    "bench": ("box", _bench),
}
