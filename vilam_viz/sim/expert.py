"""The expert driver, standing in for the human teleoperator: a sampling planner over the true
future."""

# It knows what a human driver sees and more: every obstacle and curb (a navigation function,
# Dijkstra over an inflated grid, gives the remaining path length from anywhere, so static geometry
# never traps it), and every pedestrian's true future (the crowd model rolled ahead). Each control
# step it rolls out a grid of (v, w) commands with gentle acceleration, rejects those that touch
# anything, and scores the rest on remaining path, heading, personal space (longer in front of
# walkers, so it passes behind crossing people or waits), passing oncoming people on its right,
# clearance and smoothness. Its commands are the recordings' "human" commands.

from __future__ import annotations

import math

import numpy as np

from vilam_viz.robot import RobotConfig
from vilam_viz.sim.config import ExpertConfig
from vilam_viz.sim.navgrid import NavField, build_field
from vilam_viz.sim.pedestrians import Crowd
from vilam_viz.sim.world import World
from vilam_viz.types import Pose2D, Twist2D

_BIG = 1e4


def build_nav_field(world: World, robot: RobotConfig, cfg: ExpertConfig) -> NavField:
    """The robot's navigation function: every footprint (curbs included), inflated by half its width."""
    return build_field(
        [o.polygon for o in world.obstacles],
        world.config.bounds,
        world.goal,
        cfg.grid_m,
        0.5 * robot.width + cfg.clearance,
        name=f"scenario {world.name}",
    )


class Expert:
    """Plans one command per control step from the true state of the world."""

    def __init__(
        self, world: World, robot: RobotConfig, cfg: ExpertConfig, control_dt: float
    ) -> None:
        self.world = world
        self.robot = robot
        self.cfg = cfg
        self.control_dt = control_dt
        self.nav = build_nav_field(world, robot, cfg)
        self.steps = max(2, round(cfg.horizon_s / cfg.dt))
        v = np.linspace(0.0, min(cfg.v_pref, robot.v_max), cfg.n_v)
        wmax = min(cfg.w_max, robot.w_max)
        w = np.linspace(-wmax, wmax, cfg.n_w)
        vv, ww = np.meshgrid(v, w, indexing="ij")
        self.cand = np.stack([vv.ravel(), ww.ravel()], axis=-1)  # (C, 2)
        self.a = min(robot.a_max, 1.2)
        self.alpha = min(robot.alpha_max, 2.5)
        self.prev = Twist2D(0.0, 0.0)
        self.plan_xy: np.ndarray | None = None
        self._pred: tuple[float, np.ndarray] | None = None
        self.replan_every = max(1, round(cfg.replan_s / control_dt))
        self._disc = 0.93 ** np.arange(self.steps)  # the look-ahead's discount per step
        self._since_plan = 0

    def reset(self) -> None:
        """Forget the previous command (a new episode)."""
        self.prev = Twist2D(0.0, 0.0)
        self.plan_xy = None
        self._pred = None
        self._since_plan = 0

    def _predict(self, crowd: Crowd, plan: np.ndarray) -> np.ndarray:
        """The crowd's true future on the look-ahead grid, re-integrated every `dt` of sim time.

        Between re-integrations the last prediction is shifted by the elapsed time (linear
        interpolation along its own samples), which halves the cost at 10 Hz control.
        """
        dt = self.cfg.dt
        if self._pred is not None:
            t_pred, fut = self._pred
            lag = crowd.t - t_pred
            if 0.0 <= lag < dt - 1e-9 and fut.shape[1] == crowd.n:
                if lag < 1e-9:
                    return fut
                f = lag / dt
                nxt = np.concatenate([fut[1:], 2 * fut[-1:] - fut[-2:-1]])
                return (1 - f) * fut + f * nxt
        fut = crowd.predict(plan, dt)
        self._pred = (crowd.t, fut)
        return fut

    def _rollout(self, pose: Pose2D, v0: float, w0: float) -> tuple[np.ndarray, np.ndarray]:
        """(C, T, 3) poses and (C, T, 2) velocities for every candidate with acceleration limits.

        The speeds ramp step by step; the headings and positions are then running sums along
        the look-ahead (np.add.accumulate adds in order: the same sums as a loop)."""
        dt, n = self.cfg.dt, self.steps
        c = len(self.cand)
        vels = np.empty((c, n, 2))
        v = np.full(c, v0)
        w = np.full(c, w0)
        cv, cw = self.cand[:, 0], self.cand[:, 1]
        lo_v, hi_v = -self.a * dt, self.a * dt
        lo_w, hi_w = -self.alpha * dt, self.alpha * dt
        for k in range(n):  # np.clip as np.minimum(np.maximum(...)): the same values, cheaper
            v = v + np.minimum(np.maximum(cv - v, lo_v), hi_v)
            w = w + np.minimum(np.maximum(cw - w, lo_w), hi_w)
            vels[:, k, 0] = v
            vels[:, k, 1] = w
        vs, ws = vels[..., 0], vels[..., 1]
        steps = np.empty((c, n + 1))
        steps[:, 0] = pose.yaw
        steps[:, 1:] = ws * dt
        th = np.add.accumulate(steps, axis=1)  # (C, T + 1): the heading before and after each
        mid = th[:, :-1] + 0.5 * ws * dt
        poses = np.empty((c, n, 3))
        for axis, start, trig in ((0, pose.x, np.cos), (1, pose.y, np.sin)):
            steps[:, 0] = start
            steps[:, 1:] = vs * dt * trig(mid)
            poses[:, :, axis] = np.add.accumulate(steps, axis=1)[:, 1:]
        poses[:, :, 2] = th[:, 1:]
        return poses, vels

    def command(self, pose: Pose2D, twist: Twist2D, crowd: Crowd) -> Twist2D:
        """The expert's command for the robot at `pose` moving at `twist`, with the crowd's true state.

        It re-plans every `replan_s` (as a person reacts, not every control tick) and in between
        keeps ramping towards the (v, w) it chose.
        """
        if self._since_plan + 1 < self.replan_every and self.plan_xy is not None:
            self._since_plan += 1
            return self._ramp(twist, self.prev)
        self._since_plan = 0
        cfg = self.cfg
        poses, _vels = self._rollout(pose, twist.v, twist.w)
        c, n = poses.shape[:2]
        length, width = self.robot.length, self.robot.width
        offs = np.array([-length / 3, 0.0, length / 3])  # three discs along x cover the footprint
        ct, st = np.cos(poses[..., 2]), np.sin(poses[..., 2])
        circ = np.stack(
            [
                poses[..., 0, None] + offs * ct[..., None],
                poses[..., 1, None] + offs * st[..., None],
            ],
            axis=-1,
        )  # (C, T, 3, 2)
        r_disc = math.hypot(length / 6, 0.5 * width) + 0.01
        clear = self.nav.sample(self.nav.clear, circ) - r_disc  # (C, T, 3)
        min_clear = clear.min(axis=2)
        cost = np.zeros(c)
        hard = min_clear < cfg.clearance * 0.5
        first = np.where(hard.any(axis=1), hard.argmax(axis=1), n)
        cost += np.where(first < n, _BIG * (1.0 + (n - first) / n), 0.0)
        cost += cfg.w_clear * np.exp(-np.maximum(min_clear, 0.0) / 0.25).mean(axis=1)
        # people: the true future, reacting to where the robot meant to go
        present = crowd.present
        if crowd.n and present.any():
            # people are predicted reacting to the robot where it is now, not to where it means
            # to go: a polite driver does not count on being given way
            plan = np.repeat(np.array([[pose.x, pose.y]]), n, axis=0)
            fut = self._predict(crowd, plan)[:, present]  # (T, P, 2)
            prev = np.concatenate([crowd.pos[None, present], fut[:-1]])
            fvel = (fut - prev) / cfg.dt
            # only people who come within reach of any candidate matter
            reach = self.cand[:, 0].max() * cfg.horizon_s + 2.5 * cfg.personal_space + 1.0
            near = np.hypot(fut[..., 0] - pose.x, fut[..., 1] - pose.y).min(axis=0) < reach
            if near.any():
                radius = crowd.radius[present][near]
                cost += self._people_cost(
                    poses, circ, fut[:, near], fvel[:, near], radius, r_disc, n, ct, st
                )
        # goal: remaining path and heading along it
        end = poses[:, -1]
        remaining, gx, gy = self.nav.sample_many(
            (self.nav.dist, self.nav.gx, self.nav.gy), end[:, :2]
        )
        head_err = 1.0 - (np.cos(end[:, 2]) * gx + np.sin(end[:, 2]) * gy) / np.maximum(
            np.hypot(gx, gy), 1e-6
        )
        d_goal = math.hypot(self.world.goal[0] - pose.x, self.world.goal[1] - pose.y)
        near_goal = min(1.0, d_goal / cfg.slow_radius)
        cost += cfg.w_goal * remaining / cfg.v_pref
        cost += cfg.w_heading * head_err * near_goal
        cost += cfg.w_smooth * (
            (self.cand[:, 0] - self.prev.v) ** 2 + 0.3 * (self.cand[:, 1] - self.prev.w) ** 2
        )
        cost += 0.05 * np.abs(self.cand[:, 1])
        # a driver who has stopped for someone waits facing the way, rather than spinning away
        cost += 0.4 * np.abs(self.cand[:, 1]) * (self.cand[:, 0] < 0.05) * near_goal
        best = int(np.argmin(cost))
        target = self.cand[best]
        self.plan_xy = poses[best, :, :2]
        self.prev = Twist2D(float(target[0]), float(target[1]))
        return self._ramp(twist, self.prev)

    def _ramp(self, twist: Twist2D, target: Twist2D) -> Twist2D:
        """One control period of gentle acceleration from `twist` towards `target`."""
        dt = self.control_dt
        dv = max(-self.a * dt, min(self.a * dt, target.v - twist.v))
        dw = max(-self.alpha * dt, min(self.alpha * dt, target.w - twist.w))
        v, w = twist.v + dv, twist.w + dw
        return Twist2D(v, w)

    def _people_cost(
        self,
        poses: np.ndarray,
        circ: np.ndarray,
        fut: np.ndarray,
        fvel: np.ndarray,
        radius: np.ndarray,
        r_disc: float,
        n: int,
        ct: np.ndarray,
        st: np.ndarray,
    ) -> np.ndarray:
        """(C,) cost of each candidate's poses (C, T, 3) and discs `circ` (C, T, 3, 2) against
        the people's futures `fut` and velocities `fvel` (T, P, 2): touching, intrusion and
        personal space (the robot's footprint is its three discs along x). Norms of (x, y) pairs
        are sqrt(x * x + y * y) on the two coordinate arrays: np.linalg.norm's operations (the
        sum of two squares needs no reduction), and `ct`, `st` are `command`'s cos and sin of
        the poses' headings."""
        cfg = self.cfg
        # (C, T, P) gap between the robot's nearest disc and each person: the nearest disc
        # first, as x -> sqrt(x) - r_disc - radius never decreases (correctly rounded steps),
        # so its smallest value is the one at the smallest squared distance
        dx = circ[..., 0, None] - fut[None, :, None, :, 0]
        dy = circ[..., 1, None] - fut[None, :, None, :, 1]
        sq = dx * dx + dy * dy  # (C, T, 3, P)
        nearest = np.minimum(np.minimum(sq[:, :, 0], sq[:, :, 1]), sq[:, :, 2])
        gap = np.sqrt(nearest) - r_disc - radius
        cost = np.zeros(len(poses))
        hit = (gap < 0.02).any(axis=2)
        first = np.where(hit.any(axis=1), hit.argmax(axis=1), n)
        cost += np.where(first < n, 3 * _BIG * (1.0 + (n - first) / n), 0.0)
        intr = np.maximum(cfg.person_clearance - gap, 0.0)
        disc = self._disc
        cost += 300.0 * (intr.max(axis=2) * disc).max(axis=1)
        # asymmetric personal space around each person (centre of the robot)
        rel = poses[:, :, None, :2] - fut[None]  # (C, T, P, 2)
        speed = np.sqrt(fvel[..., 0] * fvel[..., 0] + fvel[..., 1] * fvel[..., 1])  # (T, P)
        e = fvel / np.maximum(speed, 1e-6)[..., None]
        moving = speed > 0.2
        along = np.where(moving, np.einsum("ctpk,tpk->ctp", rel, e), 0.0)
        rel_x, rel_y = rel[..., 0], rel[..., 1]
        lat = np.where(
            moving, rel_y * e[..., 0] - rel_x * e[..., 1], np.sqrt(rel_x * rel_x + rel_y * rel_y)
        )
        sig = cfg.personal_space
        sig_a = np.where(along > 0, sig + cfg.front_space * speed, 0.8 * sig)
        sig_l = 0.8 * sig
        ps = np.exp(-0.5 * ((along / sig_a) ** 2 + (lat / sig_l) ** 2))
        # oncoming people should end up on the robot's left (the robot keeps right)
        hx, hy = ct, st  # (C, T)
        oncoming = moving[None] & (
            (hx[..., None] * e[None, ..., 0] + hy[..., None] * e[None, ..., 1]) < -0.5
        )
        side = hx[..., None] * (-rel_y) - hy[..., None] * (-rel_x)  # person left (+) of robot
        wrong = oncoming & (side < 0)
        ps = ps * (1.0 + cfg.w_right * wrong)
        cost += cfg.w_people * (ps.sum(axis=2) * disc).sum(axis=1) * cfg.dt
        return cost
