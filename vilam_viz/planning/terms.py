"""Cost terms as a registry: each term a named function of one planning step's inputs, weighted
by name in `weights` (J = Σ β·cost over the terms with a non-zero β)."""

# A new term is one function here (or in any module imported before the planner runs) and one
# config line: `@cost_term("turn")` over a function of `TermInputs` returning an (N,) cost,
# normalised to roughly [0, 1] with lower meaning better, and `weights: {turn: 0.2}` in a planner
# preset (or `--set weights.turn=0.2`). The planner computes every registered term whose inputs
# are there (`needs`), sums those with a non-zero weight, and reports all of them in
# `PlanResult.costs` (a term may add named parts, as goal does); the viewer plots what a plan
# carries. The registry is the one table of the planning stage that is written after import:
# `COST_TERMS.register` (tests register a term and remove it again).

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from vilam_viz.camera import CameraModel
from vilam_viz.errors import PlanningError
from vilam_viz.planning.clearance import inflation_cost
from vilam_viz.planning.config import PlannerConfig
from vilam_viz.planning.costs import (
    SharedWeights,
    clearance_cost,
    end_goal_costs,
    lookup_social,
    reduce_social,
    social_cost,
    velocity_cost,
)
from vilam_viz.types import Twist2D

__all__ = [
    "COST_TERMS",
    "CostTerm",
    "CostTermRegistry",
    "TermInputs",
    "cost_term",
]

_Look = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # u, v, in_front, in_image (N, T)


class MapMemory(Protocol):
    """What the soc term reads of the planner's ground memory (`memory.GroundMemory`)."""

    def update(
        self, attention: np.ndarray, camera: CameraModel, v: float, w: float, period_s: float
    ) -> None:
        """Move, fade and fuse in this frame's map."""

    def lookup(
        self, x: np.ndarray, y: np.ndarray, shared: SharedWeights | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Remembered values at ground points and whether each was seen (`shared`: where the
        look-up weights of read-only points are kept, `costs.SharedWeights`)."""


@dataclass(frozen=True)
class TermInputs:
    """What one planning step gives its cost terms (N candidates, T rollout poses; read-only)."""

    config: PlannerConfig
    samples: np.ndarray  # (N, 2) candidate (v, ω)
    x: np.ndarray  # (N, T) robot-frame rollout poses
    y: np.ndarray
    yaw: np.ndarray
    times: np.ndarray  # (T,) s
    goal: np.ndarray  # (2,) robot frame, m
    reach_m: float  # fastest speed × horizon, m
    current: Twist2D  # the current velocity
    points: np.ndarray  # (M, 2) LiDAR points, robot frame
    clearance: np.ndarray  # (N,) m (see `PlanResult.clearance_m`)
    pose_clearance: np.ndarray | None  # (N, T) per pose, for clearance.reduce=mean
    zero: np.ndarray  # (N,) read-only zeros
    look: _Look  # the rollouts in the camera's image (all False without a camera)
    lookahead: Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray, _Look]] | None
    #   each candidate's arc out to a length: x, y (N, T), speeds (N,), its look (camera only)
    memory: MapMemory | None  # the planner's ground memory of the map (social.memory_s)
    attention: np.ndarray | None = None  # h×w map in [0, 1]
    camera: CameraModel | None = None
    elapsed_s: float | None = None  # time since the previous plan
    # bilinear weights along this grid's rollouts, kept for every planner that shares the grid
    weights: SharedWeights | None = None


TermFn = Callable[[TermInputs], "np.ndarray | Mapping[str, np.ndarray]"]
# what a `needs` entry is called in the error for a weighted term without it
_NEED_LABELS = {"attention": "attention map", "camera": "camera model"}


@dataclass(frozen=True)
class CostTerm:
    """A named cost term: `fn` gives the (N,) cost (or a mapping holding it under `name` and
    named parts beside it); computed when every `TermInputs` field in `needs` is given."""

    name: str
    fn: TermFn
    needs: tuple[str, ...] = ()

    def missing(self, inputs: Mapping[str, object]) -> str | None:
        """The first of `needs` that `inputs` lacks (None), as the error names it; None if all."""
        for need in self.needs:
            if inputs.get(need) is None:
                return _NEED_LABELS.get(need, need)
        return None

    def compute(self, inputs: TermInputs) -> dict[str, np.ndarray]:
        """The term's cost under its name, and its parts."""
        out = self.fn(inputs)
        if isinstance(out, Mapping):
            if self.name not in out:
                raise PlanningError(f"cost term {self.name!r} returned no {self.name!r} entry")
            return dict(out)
        return {self.name: out}


class CostTermRegistry:
    """The cost terms by name, in registration order (the order plots list them)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._terms: dict[str, CostTerm] = {}

    def register(self, term: CostTerm) -> CostTerm:
        """Add `term`; a name already taken is an error."""
        with self._lock:
            if term.name in self._terms or term.name == "total":
                raise PlanningError(f"cost term {term.name!r} is already registered")
            self._terms[term.name] = term
        return term

    def remove(self, name: str) -> None:
        """Take the term `name` out (tests)."""
        with self._lock:
            self._terms.pop(name, None)

    @contextmanager
    def registered(self, term: CostTerm) -> Iterator[CostTerm]:
        """`term` registered for the block, removed after."""
        self.register(term)
        try:
            yield term
        finally:
            self.remove(term.name)

    def names(self) -> tuple[str, ...]:
        """Every registered term's name."""
        with self._lock:
            return tuple(self._terms)

    def terms(self) -> tuple[CostTerm, ...]:
        """Every registered term."""
        with self._lock:
            return tuple(self._terms.values())

    def __contains__(self, name: object) -> bool:
        with self._lock:
            return name in self._terms


COST_TERMS = CostTermRegistry()


def cost_term(name: str, *, needs: tuple[str, ...] = ()) -> Callable[[TermFn], TermFn]:
    """Register the decorated function as the cost term `name` in `COST_TERMS`."""

    def wrap(fn: TermFn) -> TermFn:
        COST_TERMS.register(CostTerm(name, fn, needs))
        return fn

    return wrap


# -- the built-in terms (registered in the order the plots list them) -------------------------


@cost_term("goal")
def goal_term(t: TermInputs) -> dict[str, np.ndarray]:
    """Progress to the goal from the end poses (`costs.end_goal_costs`), with its parts
    goal_distance and goal_heading."""
    return end_goal_costs(
        t.x[:, -1], t.y[:, -1], t.yaw[:, -1], t.goal, t.reach_m, t.config.goal_heading_weight
    )


@cost_term("soc", needs=("attention", "camera"))
def social_term(t: TermInputs) -> np.ndarray:
    """The ViLAM social cost: the attention map along each path, reduced per `social.reduce`
    (the rollout itself, or its arc out to `social.lookahead_m`; read through the ground memory
    when `social.memory_s` is set, this frame's map where the memory has seen nothing)."""
    cfg, camera = t.config, t.camera
    assert t.attention is not None and camera is not None  # (`needs`)
    look, ground, speeds = t.look, (t.x, t.y), t.samples[:, 0]
    if cfg.social.lookahead_m is not None and t.lookahead is not None:
        lx, ly, speeds, look = t.lookahead(cfg.social.lookahead_m)
        ground = (lx, ly)
    reach_m = max(t.reach_m, cfg.social.lookahead_m or 0.0)
    amap = np.asarray(t.attention)
    size = (camera.width, camera.height)
    if t.memory is None:
        return social_cost(
            amap, *look, size, cfg.social, times=t.times, speeds=speeds, reach_m=reach_m
        )
    dt = cfg.control_period_s if t.elapsed_s is None else t.elapsed_s
    t.memory.update(amap, camera, t.current.v, t.current.w, dt)
    values, use = lookup_social(amap, *look, size, cfg.social, shared=t.weights)
    remembered, known = t.memory.lookup(*ground, shared=t.weights)
    values = np.where(known, remembered, values)
    return reduce_social(
        values, use | known, cfg.social, times=t.times, speeds=speeds, reach_m=reach_m
    )


@cost_term("clearance")
def clearance_term(t: TermInputs) -> np.ndarray:
    """Classical clearance to the LiDAR returns: nav2-like inflation cost of the footprint's
    distance (worst pose, or mean over poses), or linear in the centre's distance to a cap."""
    cfg = t.config
    if cfg.clearance.measure != "footprint":
        return clearance_cost(t.clearance, cfg.clearance_cap_m)
    cc = cfg.clearance
    if not len(t.points):  # no scan: nothing within the inflation radius
        return t.zero
    if t.pose_clearance is None:  # the worst pose: the cost of the smallest clearance
        return inflation_cost(t.clearance, cc.inflation_radius_m, cc.cost_scaling)
    pose_cost = inflation_cost(t.pose_clearance, cc.inflation_radius_m, cc.cost_scaling)
    out: np.ndarray = pose_cost.mean(axis=1)  # moving away from an obstacle lowers it
    return out


@cost_term("velocity")
def velocity_term(t: TermInputs) -> np.ndarray:
    """Classical DWA speed term as a cost: 1 − v/v_max."""
    return velocity_cost(t.samples, t.config.robot.v_max)
