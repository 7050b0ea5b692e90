"""Pedestrians: a social-force crowd (Helbing & Molnar 1995) that walks to its goals and reacts to
the robot."""

# Walkers are pulled towards their next waypoint at their preferred speed and pushed by each other
# (anisotropic: what is ahead matters more), by static obstacles (not curbs, which people step over)
# and by the robot, including where the robot will be a moment from now, so they step aside.
# Standing and sitting people stay put. All people are updated together as arrays.

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

from vilam_viz.groundtruth import PersonGT
from vilam_viz.sim.config import CrowdConfig
from vilam_viz.sim.navgrid import NavField, build_field
from vilam_viz.sim.world import PersonInit

WALKING, STANDING, SITTING, GONE = 0, 1, 2, 3
_STATE_NAMES = {WALKING: "walking", STANDING: "standing", SITTING: "sitting"}
STRIDE_M = 1.3  # distance per full gait cycle
_FLIP_Y = np.array([1.0, -1.0])


def _segments_from_polygons(polys: list[np.ndarray]) -> np.ndarray:
    segs = [np.column_stack([p, np.roll(p, -1, axis=0)]) for p in polys]
    return np.concatenate(segs) if segs else np.zeros((0, 4))


def nearest_on_segments(pts: np.ndarray, segs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For (P, 2) points and (S, 4) segments: (P, S, 2) nearest points and (P, S) distances."""
    ax, ay = segs[None, :, 0], segs[None, :, 1]
    ex, ey = segs[None, :, 2] - ax, segs[None, :, 3] - ay
    px, py = pts[:, 0, None], pts[:, 1, None]
    t = np.clip(((px - ax) * ex + (py - ay) * ey) / np.maximum(ex * ex + ey * ey, 1e-12), 0.0, 1.0)
    qx, qy = ax + t * ex, ay + t * ey
    d = np.sqrt((px - qx) ** 2 + (py - qy) ** 2)
    return np.stack([qx, qy], axis=-1), d


class Crowd:
    """The true state of every person; `step` advances it, `predict` rolls a copy forward."""

    def __init__(
        self,
        people: list[PersonInit],
        cfg: CrowdConfig,
        obstacle_polygons: list[np.ndarray],
        bounds: tuple[float, float, float, float] | None = None,
        field_cache: dict[Any, NavField] | None = None,
    ) -> None:
        self.cfg = cfg
        self.inits = people
        n = len(people)
        self.n = n
        segs = _segments_from_polygons(obstacle_polygons)
        if n and len(segs):  # keep segments near where people walk (their paths' box + 3 m)
            allp = np.concatenate([p.path for p in people])
            lo, hi = allp.min(axis=0) - 3.0, allp.max(axis=0) + 3.0
            smin, smax = np.minimum(segs[:, :2], segs[:, 2:]), np.maximum(segs[:, :2], segs[:, 2:])
            segs = segs[np.all((smax >= lo) & (smin <= hi), axis=1)]
        self.segments = segs
        # nearest_on_segments' per-segment terms, computed once (same values, same operations),
        # laid out (S, 1, 2) and (S, 1) for _obstacle_force
        self._seg_a = segs[:, None, :2]
        self._seg_e = segs[:, None, 2:] - self._seg_a
        ee = self._seg_e * self._seg_e
        self._seg_den = np.maximum(ee[..., 0] + ee[..., 1], 1e-12)
        self._mode_key: bytes | None = None
        self._mode_cache: tuple[Any, ...] = ()
        self._waypoint_cache: tuple[Any, ...] = (None, None)
        nmax = max([len(p.path) for p in people] or [1])
        self.paths = np.zeros((n, nmax, 2))
        self.path_len = np.zeros(n, dtype=np.int64)
        for i, p in enumerate(people):
            self.paths[i, : len(p.path)] = p.path
            self.paths[i, len(p.path) :] = p.path[-1]
            self.path_len[i] = len(p.path)
        self.kind = np.array(
            [
                {"walking": WALKING, "standing": STANDING, "sitting": SITTING}[p.state]
                for p in people
            ],
            dtype=np.int64,
        )
        self.v0 = np.array([p.speed for p in people], dtype=np.float64)
        self.delay = np.array([p.start_delay_s for p in people], dtype=np.float64)
        # a walker with a trigger waits for the robot's x to reach it; its delay counts from then
        self.trigger_x = np.array(
            [math.inf if p.trigger_x is None else p.trigger_x for p in people], dtype=np.float64
        )
        self._triggered = np.array([p.trigger_x is None for p in people], dtype=bool)
        self.radius = np.full(n, cfg.radius)
        self.at_goal = [p.at_goal for p in people]
        self.pos = self.paths[:, 0].copy()
        self.vel = np.zeros((n, 2))
        self.target = np.minimum(1, self.path_len - 1)
        self.direction = np.ones(n, dtype=np.int64)
        self.mode = np.where(self.kind == WALKING, STANDING, self.kind)
        heading = np.array([p.yaw for p in people], dtype=np.float64)
        walk = (self.kind == WALKING) & (self.path_len > 1)
        d = self.paths[np.arange(n), self.target] - self.pos
        heading = np.where(walk, np.arctan2(d[:, 1], d[:, 0]), heading)
        self.heading = heading
        self.phase = np.zeros(n)
        self.t = 0.0
        self._slow = np.zeros(n)
        self._detour_until = np.full(n, -1.0)
        self._detour_sign = np.zeros(n)
        self._waiting = (self.kind == WALKING) & (self.path_len > 1)
        self._next_start = self._first_start()
        self._all_triggered = bool(self._triggered.all())
        fields = self._route_fields(
            obstacle_polygons, bounds, {} if field_cache is None else field_cache
        )
        self.fields = fields
        self._stack_fields(fields, nmax)

    def _stack_fields(self, fields: dict[tuple[int, int], NavField], nmax: int) -> None:
        """All route fields share one grid: stack them so every walker is looked up at once."""
        self._field_of = np.full((self.n, max(nmax, 1)), -1, dtype=np.int64)
        uniq: list[NavField] = []
        for (i, k), f in fields.items():
            if not any(f is u for u in uniq):
                uniq.append(f)
            self._field_of[i, k] = next(j for j, u in enumerate(uniq) if u is f)
        if uniq:
            # (F, H, W, 2): x and y of a cell's descent direction side by side, one lookup for both
            self._gxy = np.stack(
                [np.stack([f.gx for f in uniq]), np.stack([f.gy for f in uniq])], axis=-1
            )
            h, w = self._gxy.shape[1:3]
            self._grid_index = (uniq[0].x0, uniq[0].y0, uniq[0].cell, w - 1, h - 1)

    def _first_start(self) -> float:
        """The earliest time a waiting walker whose trigger has fired may start (inf: none)."""
        ready = self._waiting & self._triggered
        return float(self.delay[ready].min()) if ready.any() else math.inf

    def _trigger(self, robot_xy: np.ndarray) -> None:
        """Fire the triggers the robot's x has reached: those walkers' delays count from now."""
        fire = ~self._triggered & (float(robot_xy[0]) >= self.trigger_x)
        if fire.any():
            self._triggered |= fire
            self.delay[fire] += self.t
            self._next_start = self._first_start()

    def _detour(
        self,
        wi: np.ndarray,
        pos: np.ndarray,
        vel: np.ndarray,
        e: np.ndarray,
        rx: float,
        ry: float,
        dt: float,
    ) -> np.ndarray:
        """Break the social-force deadlock with a robot in the way: a walker held up for over
        `stuck_s` turns its desired direction away from the robot for `detour_s`."""
        c = self.cfg
        t = self.t
        slow = [  # per walker on Python floats: numpy's operations
            s + dt if math.sqrt(vx * vx + vy * vy) < 0.15 else 0.0
            for (vx, vy), s in zip(vel.tolist(), self._slow[wi].tolist(), strict=True)
        ]
        self._slow[wi] = slow
        until = self._detour_until[wi]
        held = [u < t and s > c.stuck_s for s, u in zip(slow, until.tolist(), strict=True)]
        if any(held):
            start = np.array(held)
            rel_x = rx - pos[start, 0]
            rel_y = ry - pos[start, 1]
            cross = e[start, 0] * rel_y - e[start, 1] * rel_x  # > 0: robot on the left
            idx = wi[start]
            # turn right / left, away from it
            self._detour_sign[idx] = np.where(cross > 0, -1.0, 1.0)
            self._detour_until[idx] = self.t + c.detour_s
            self._slow[idx] = 0.0
            until = self._detour_until[wi]
        if until.max() >= t:
            on = until >= t
            a = self._detour_sign[wi[on]] * math.radians(70.0)
            ca, sa = np.cos(a), np.sin(a)
            ex, ey = e[on, 0], e[on, 1]
            e = e.copy()
            rot = np.empty((len(a), 2))
            rot[:, 0] = ca * ex - sa * ey
            rot[:, 1] = sa * ex + ca * ey
            e[on] = rot
        return e

    def _route_fields(
        self,
        polygons: list[np.ndarray],
        bounds: tuple[float, float, float, float] | None,
        cache: dict[Any, NavField],
    ) -> dict[tuple[int, int], NavField]:
        """One navigation function per walker waypoint, so people walk round what is in their way."""
        out: dict[tuple[int, int], NavField] = {}
        walkers = [i for i in range(self.n) if self.kind[i] == WALKING and self.path_len[i] > 1]
        if not walkers:
            return out
        pts = np.concatenate([self.paths[i, : self.path_len[i]] for i in walkers])
        lo, hi = pts.min(axis=0) - 2.0, pts.max(axis=0) + 2.0
        if bounds is not None:
            lo = np.minimum(lo, [bounds[0], bounds[2]])
            hi = np.maximum(hi, [bounds[1], bounds[3]])
        grid = (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
        for i in walkers:
            for k in range(self.path_len[i]):
                if k == 0 and self.at_goal[i] != "return":
                    continue
                pt = (round(float(self.paths[i, k, 0]), 3), round(float(self.paths[i, k, 1]), 3))
                key = (pt, grid)
                if key not in cache:
                    cache[key] = build_field(
                        polygons,
                        grid,
                        pt,
                        0.15,
                        self.cfg.radius + 0.05,
                        soft=0.3,
                        soft_weight=1.5,
                        name="pedestrian route",
                    )
                out[(i, k)] = cache[key]
        return out

    def _desired_directions(self, wi: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit directions towards each walker's next waypoint, along its route field when far,
        and those waypoints ((W, 2) each).

        Per walker on Python floats (+ - * / sqrt max and round half to even are numpy's
        operations); a route field's direction is read and normalised in the fields'
        precision with numpy, as before."""
        goal, goal_xy, fields = self._waypoint_terms(wi)
        out = []
        if fields:
            x0, y0, cell, j_max, i_max = self._grid_index
            gxy = self._gxy
        for (px, py), (gx, gy), f in zip(
            pos.tolist(), goal_xy, fields or [-1] * len(wi), strict=True
        ):
            dx, dy = gx - px, gy - py
            dist = math.sqrt(dx * dx + dy * dy)
            dist = 1e-9 if dist < 1e-9 else dist  # max(dist, 1e-9)
            ex, ey = dx / dist, dy / dist
            if f >= 0 and dist > 1.0:
                j = min(max(round((px - x0) / cell), 0), j_max)
                i = min(max(round((py - y0) / cell), 0), i_max)
                d = gxy[f, i, j]
                dd = d * d
                norm = np.sqrt(dd[0] + dd[1])
                if norm > 0.5:
                    ex, ey = (d / norm).tolist()
            out.append((ex, ey))
        return np.array(out), goal

    def _waypoint_terms(self, wi: np.ndarray) -> tuple[np.ndarray, list[Any], list[int]]:
        """The walkers' next waypoints ((W, 2) and as a list of pairs) and their route fields'
        indices (-1: none; an empty list when nobody has one): cached on the targets and modes
        (they change when a waypoint is reached or someone starts or stops; never written)."""
        key = self.target.tobytes()
        hit = self._waypoint_cache
        if hit[0] != key or hit[1] is not self._mode_key:
            tgt = self.target[wi]
            goal = self.paths[wi, tgt]
            fi = self._field_of[wi, tgt].tolist()
            hit = (key, self._mode_key, goal, goal.tolist(), fi if max(fi, default=-1) >= 0 else [])
            self._waypoint_cache = hit
        return hit[2], hit[3], hit[4]

    def copy(self) -> Crowd:
        """An independent copy of the crowd's state."""
        new = copy.copy(self)
        for name in (
            "pos",
            "vel",
            "target",
            "direction",
            "mode",
            "heading",
            "phase",
            "_waiting",
            "_triggered",
            "delay",
            "_slow",
            "_detour_until",
            "_detour_sign",
        ):
            setattr(new, name, getattr(self, name).copy())
        return new

    @property
    def present(self) -> np.ndarray:
        """(N,) bool: the people still in the world."""
        return self.mode != GONE

    def _walker_terms(self) -> tuple[Any, ...]:
        """What the step needs that changes only when someone starts, stops or vanishes: the
        walkers' and the present people's indices and their radius, speed and cap terms. Cached
        on the modes (a copy shares it until its own modes change)."""
        key = self.mode.tobytes()
        if key != self._mode_key:
            c = self.cfg
            wi = np.flatnonzero(self.mode == WALKING)
            others = np.flatnonzero(self.mode != GONE)
            r = self.radius[wi]
            self_pair = wi[:, None] == others[None, :]
            r_pair = r[:, None] + self.radius[None, others]
            self._mode_cache = (
                wi,
                None if len(others) == self.n else others,  # None: everyone is present
                len(others),
                r,
                np.where(self_pair, np.inf, 0.0),  # + inf: a walker's distance to itself
                r_pair,
                self.v0[wi, None],
                c.max_speed_factor * self.v0[wi],
                r + c.robot_radius,
                len(wi) == self.n,
                np.searchsorted(others, wi).tolist(),  # each walker's own column in others
            )
            self._mode_key = key
        return self._mode_cache

    def step(self, dt: float, robot_xy: np.ndarray, robot_vel: np.ndarray) -> None:
        """Advance dt seconds with the robot at robot_xy moving at robot_vel (world m/s)."""
        self._step(dt, robot_xy, float(robot_xy[0]), float(robot_xy[1]), robot_vel)

    def _step(
        self, dt: float, robot_xy: np.ndarray, rx0: float, ry0: float, robot_vel: Any
    ) -> None:
        # The arithmetic is the model's, operation for operation (bit-identical to the plain
        # array version); what is cheaper is the bookkeeping around it: x and y in one (W, 2)
        # operation where both get the same one, and the robot's terms computed once when it
        # stands still (where it is now and in a second are then the same point).
        self.t += dt
        c = self.cfg
        if not self._all_triggered:
            self._trigger(robot_xy)
            self._all_triggered = bool(self._triggered.all())
        if self.t >= self._next_start:  # someone's start delay ran out
            start = self._waiting & self._triggered & (self.t >= self.delay)
            self.mode[start] = WALKING
            self._waiting &= ~start
            self._next_start = self._first_start()
        wi, others, n_others, r, self_inf, r_pair, v0w, cap, r_robot, all_walk, self_col = (
            self._walker_terms()
        )
        if not len(wi):
            self.vel[:] = 0.0
            return
        pos = self.pos[wi]
        vel = self.vel[wi]
        e, goal = self._desired_directions(wi, pos)
        e = self._detour(wi, pos, vel, e, rx0, ry0, dt)
        # (e_y, -e_x): a walker's right times a push, the keep-right terms' (x, y) in one
        e_rot = e[:, ::-1] * _FLIP_Y
        force = (v0w * e - vel) / c.tau
        lam = c.anisotropy
        aniso = (1 - lam) * 0.5
        # other people: anisotropic exponential repulsion
        if 1 < n_others < 8:  # on Python floats (numpy adds fewer than 8 terms in order too)
            fl = self._pair_force(force.tolist(), pos, e, others, r_pair, self_col)
        else:
            if n_others > 1:
                d = pos[:, None, :] - (self.pos if others is None else self.pos[others])[None]
                sq = d * d
                dist = np.sqrt(sq[..., 0] + sq[..., 1]) + self_inf
                n_ij = d / np.maximum(dist, 1e-9)[..., None]
                ne = n_ij * e[:, None, :]
                cos_phi = -(ne[..., 0] + ne[..., 1])
                mag = c.a_person * np.exp((r_pair - dist) / c.b_person)
                mag *= lam + aniso * (1 + cos_phi)
                force += np.add.reduce(mag[..., None] * n_ij, axis=1)
                # keep right: someone ahead also pushes the walker towards its own right
                side = np.add.reduce(mag * np.maximum(cos_phi, 0.0), axis=1) * c.keep_right
                force += side[:, None] * e_rot
            fl = force.tolist()
        if len(self.segments):  # static obstacles (only segments within reach)
            for f, (ox, oy) in zip(fl, self._obstacle_force(pos, r).tolist(), strict=True):
                f[0] += ox
                f[1] += oy
        # the robot, now and where it will be in a second; then the new velocities
        forces = self._robot_force(fl, pos, e, rx0, ry0, robot_vel, r_robot)
        new_vel = [
            (vx + dt * fx, vy + dt * fy)
            for (vx, vy), (fx, fy) in zip(vel.tolist(), forces, strict=True)
        ]
        self._integrate(wi, pos, new_vel, cap, dt, goal, all_walk)

    def _pair_force(
        self,
        force: list[list[float]],
        pos: np.ndarray,
        e: np.ndarray,
        others: np.ndarray | None,
        r_pair: np.ndarray,
        self_col: list[int],
    ) -> list[list[float]]:
        """`force` (W lists [x, y]) plus the other people's anisotropic push and keep-right
        push, on Python floats: the array version's operations in the same order, its sums
        over the others in order from 0.0 (a walker's own term, exactly zero, left out), and
        np.exp on one array of the arguments."""
        c = self.cfg
        lam = c.anisotropy
        aniso = (1 - lam) * 0.5
        opos = (self.pos if others is None else self.pos[others]).tolist()
        pairs, args = [], []
        for w, ((px, py), (e_x, e_y), rp) in enumerate(
            zip(pos.tolist(), e.tolist(), r_pair.tolist(), strict=True)
        ):
            for o, (qx, qy) in enumerate(opos):
                if o == self_col[w]:
                    continue
                dx, dy = px - qx, py - qy
                dist = math.sqrt(dx * dx + dy * dy)
                m = 1e-9 if dist < 1e-9 else dist  # max(dist, 1e-9)
                nx, ny = dx / m, dy / m
                cos_phi = -(nx * e_x + ny * e_y)
                args.append((rp[o] - dist) / c.b_person)
                pairs.append((w, nx, ny, cos_phi))
        sums = [[0.0, 0.0, 0.0] for _ in force]
        for (w, nx, ny, cos_phi), ex in zip(pairs, np.exp(np.array(args)).tolist(), strict=True):
            mag = c.a_person * ex
            mag *= lam + aniso * (1 + cos_phi)
            acc = sums[w]
            acc[0] += mag * nx
            acc[1] += mag * ny
            acc[2] += mag * (0.0 if cos_phi < 0.0 else cos_phi)  # max(cos_phi, 0.0)
        # keep right: someone ahead also pushes the walker towards its own right
        for f, (sx, sy, side), (e_x, e_y) in zip(force, sums, e.tolist(), strict=True):
            side = side * c.keep_right
            f[0] = f[0] + sx + side * e_y
            f[1] = f[1] + sy - side * e_x
        return force

    def _robot_force(
        self,
        force: list[list[float]],
        pos: np.ndarray,
        e: np.ndarray,
        rx0: float,
        ry0: float,
        robot_vel: Any,
        r_robot: np.ndarray,
    ) -> list[list[float]]:
        """`force` (W lists [x, y]) plus the robot's push where it is and where it will be in a
        second, on Python floats (the same operations as numpy's, in the same order; the
        robot's terms once when both points are the same nonzero point)."""
        c = self.cfg
        vx, vy = robot_vel[0], robot_vel[1]
        pos_l, e_l, rr = pos.tolist(), e.tolist(), r_robot.tolist()
        terms: tuple[list[Any], ...] = ()
        at: tuple[float, float] | None = None
        for lead, wgt in ((0.0, 1.0), (1.0, 0.6)):
            # in the arithmetic of robot_vel's type, then exactly as a float64 point
            rx = float(rx0 + lead * vx)
            ry = float(ry0 + lead * vy)
            # the same nonzero point: the same terms (a zero could be -0.0 against 0.0)
            if at is None or not (rx == at[0] and ry == at[1] and rx != 0.0 and ry != 0.0):
                terms = self._robot_terms(pos_l, e_l, rx, ry, rr)
                at = (rx, ry)
            aw = wgt * c.a_robot
            for f, (nx, ny), ex, an, cpos, (e_x, e_y) in zip(force, *terms, e_l, strict=True):
                mag_r = aw * ex
                mag_r *= an
                side_r = mag_r * cpos * c.keep_right
                f[0] += mag_r * nx + side_r * e_y
                f[1] += mag_r * ny - side_r * e_x
        return force

    def _robot_terms(
        self, pos: list[Any], e: list[Any], rx: float, ry: float, r_robot: list[float]
    ) -> tuple[list[Any], ...]:
        """The robot at (rx, ry) on the walkers: unit vectors from it, the exponential falloff
        (np.exp on the (W,) array of its arguments, as before), the anisotropy factor and
        max(cos, 0) of the angle it is ahead at, one entry per walker."""
        c = self.cfg
        lam = c.anisotropy
        aniso = (1 - lam) * 0.5
        units, args, anis, cpos = [], [], [], []
        for (px, py), (e_x, e_y), r in zip(pos, e, r_robot, strict=True):
            dx, dy = px - rx, py - ry
            distr = math.sqrt(dx * dx + dy * dy)
            distr = 1e-9 if distr < 1e-9 else distr  # max(distr, 1e-9)
            nx, ny = dx / distr, dy / distr
            cos_r = -(nx * e_x + ny * e_y)
            units.append((nx, ny))
            args.append((r - distr) / c.b_robot)
            anis.append(lam + aniso * (1 + cos_r))
            cpos.append(0.0 if cos_r < 0.0 else cos_r)  # max(cos_r, 0.0)
        return units, np.exp(np.array(args)).tolist(), anis, cpos

    def _obstacle_force(self, pos: np.ndarray, r: np.ndarray) -> np.ndarray:
        """(W, 2) repulsion of the static segments on the walkers at `pos`:
        `nearest_on_segments` with its per-segment constants hoisted, summed over segments.

        Laid out (S, W, 2), x and y in one operation where both get the same one: numpy adds
        along the first axis in order, as it does along the middle one of (W, S, 2), so the
        sums are the same, with longer inner loops."""
        c = self.cfg
        p = pos[None]
        pr = (p - self._seg_a) * self._seg_e
        t = np.minimum(np.maximum((pr[..., 0] + pr[..., 1]) / self._seg_den, 0.0), 1.0)
        q = p - (self._seg_a + t[..., None] * self._seg_e)
        qq = q * q
        dq = np.sqrt(qq[..., 0] + qq[..., 1])  # (S, W)
        nq = q / np.maximum(dq, 1e-9)[..., None]
        mag_o = np.where(dq < 2.5, c.a_obstacle * np.exp((r - dq) / c.b_obstacle), 0.0)
        return np.add.reduce(mag_o[..., None] * nq, axis=0)

    def _integrate(
        self,
        wi: np.ndarray,
        pos: np.ndarray,
        vel: list[tuple[float, float]],
        cap: np.ndarray,
        dt: float,
        goal: np.ndarray,
        all_walk: bool,
    ) -> None:
        """Cap the walkers' new velocities `vel`, move them, advance their gait, turn their
        heading towards where they walk and move on those who reached their waypoint `goal`.

        Per walker on Python floats: + - * / sqrt min max and % are the same IEEE operations
        as numpy's, in the same order (np.arctan2 stays numpy's, on the same arrays)."""
        k = min(1.0, dt / 0.3)
        tol2 = self.cfg.waypoint_tolerance**2
        capped, speeds = [], []
        for (vx, vy), cm in zip(vel, cap.tolist(), strict=True):
            speed = math.sqrt(vx * vx + vy * vy)
            f = min(1.0, cm / max(speed, 1e-9))
            capped.append((vx * f, vy * f))
            speeds.append(min(speed, cm))
        vel_a = np.array(capped)
        want = np.arctan2(vel_a[:, 1], vel_a[:, 0]).tolist()
        heads = (self.heading if all_walk else self.heading[wi]).tolist()
        phases = (self.phase if all_walk else self.phase[wi]).tolist()
        new_pos, turned, reached = [], [], []
        for m, ((px, py), (vx, vy), (gx, gy)) in enumerate(
            zip(pos.tolist(), capped, goal.tolist(), strict=True)
        ):
            x, y = px + dt * vx, py + dt * vy
            new_pos.append((x, y))
            speed, head = speeds[m], heads[m]
            phases[m] = phases[m] + 2 * math.pi * speed * dt / STRIDE_M
            diff = (want[m] - head + math.pi) % (2 * math.pi) - math.pi
            turned.append(head + diff * k if speed > 0.08 else head)
            dx, dy = gx - x, gy - y
            if dx * dx + dy * dy < tol2:
                reached.append(m)
        if all_walk:
            self.vel[...] = vel_a
            self.pos[...] = new_pos
            self.phase[...] = phases
            self.heading[...] = turned
        else:
            self.vel[:] = 0.0
            self.vel[wi] = vel_a
            self.pos[wi] = new_pos
            self.phase[wi] = phases
            self.heading[wi] = turned
        if reached:
            self._advance_waypoints(wi[reached])

    def _advance_waypoints(self, reached: np.ndarray) -> None:
        """Move the walkers `reached` on to their next waypoint, or apply their at-goal policy."""
        for i in reached:
            last = self.target[i] == (self.path_len[i] - 1 if self.direction[i] > 0 else 0)
            if not last:
                self.target[i] += self.direction[i]
                continue
            policy = self.at_goal[i]
            if policy == "return" and self.path_len[i] > 1:
                self.direction[i] = -self.direction[i]
                self.target[i] += self.direction[i]
            elif policy == "vanish":
                self.mode[i] = GONE
                self.vel[i] = 0.0
                self.pos[i] = (1e6, 1e6)
            else:
                self.mode[i] = STANDING
                self.direction[i] = 0
                self.vel[i] = 0.0

    def predict(self, robot_path: np.ndarray, dt: float) -> np.ndarray:
        """(T, P, 2) future positions over T steps of dt, the robot following robot_path (T, 2).

        This is the "true future" the expert plans against: the same model the world runs,
        integrated ahead (people who react to the robot react to its intended path).
        """
        sim = self.copy()
        out = np.empty((len(robot_path), self.n, 2))
        if robot_path.dtype != np.float64:  # other precisions: the array arithmetic as is
            prev = robot_path[0]
            for k, rp in enumerate(robot_path):
                sim.step(dt, rp, (rp - prev) / dt)
                prev = rp
                out[k] = sim.pos
            return out
        pts = robot_path.tolist()
        px, py = pts[0]
        for k, (x, y) in enumerate(pts):
            # (rp - prev) / dt per coordinate on Python floats: the same IEEE operations
            sim._step(dt, robot_path[k], x, y, ((x - px) / dt, (y - py) / dt))
            px, py = x, y
            out[k] = sim.pos
        return out

    def ground_truth(self) -> list[PersonGT]:
        """The people present, as ground-truth records."""
        out = []
        for i in range(self.n):
            if self.mode[i] == GONE:
                continue
            out.append(
                PersonGT(
                    id=int(self.inits[i].id),
                    x=round(float(self.pos[i, 0]), 4),
                    y=round(float(self.pos[i, 1]), 4),
                    vx=round(float(self.vel[i, 0]), 4),
                    vy=round(float(self.vel[i, 1]), 4),
                    radius=float(self.radius[i]),
                    state=_STATE_NAMES[int(self.mode[i])],  # type: ignore[arg-type]
                )
            )
        return out
