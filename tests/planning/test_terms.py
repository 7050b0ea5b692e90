"""Cost terms as a registry: a term registered here is computed, weighted by name from a config
line, summed into J, reported in the plan and in the replay's per-frame terms."""

from __future__ import annotations

import numpy as np
import pytest

from vilam_viz.core.step import method_frame
from vilam_viz.errors import PlanningError
from vilam_viz.planning import (
    COST_TERMS,
    CostTerm,
    PlannerConfig,
    TermInputs,
    load_planner_config,
    make_planner,
)
from vilam_viz.types import Twist2D


def _turn(t: TermInputs) -> np.ndarray:
    """|ω| / ω_max: a test's own term that prefers going straight."""
    out: np.ndarray = np.abs(t.samples[:, 1]) / t.config.robot.w_max
    return out


def test_the_built_in_terms_are_registered_in_plot_order() -> None:
    assert COST_TERMS.names()[:4] == ("goal", "soc", "clearance", "velocity")


def test_a_registered_term_is_computed_weighted_by_name_and_reported() -> None:
    goal, vel = (3.0, 2.0), Twist2D(0.4, 0.0)  # the goal is off to the left: turning helps
    with COST_TERMS.registered(CostTerm("turn", _turn)):
        cfg = load_planner_config("dwa_lidar", ["weights.turn=5.0"])  # the one config line
        assert cfg.weights.active()["turn"] == 5.0
        res = make_planner(cfg).plan(goal, vel)
        plain = make_planner("dwa_lidar").plan(goal, vel)  # registered, not weighted
    assert "turn" in res.terms and "turn" in res.costs and "turn" in plain.costs
    np.testing.assert_array_equal(res.costs["turn"], np.abs(res.samples[:, 1]) / 2.0)
    assert res.weights["turn"] == 5.0 and "turn" not in plain.weights
    want = sum(b * res.costs[k] for k, b in res.weights.items())
    np.testing.assert_allclose(res.total, want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(plain.total, res.total - 5.0 * res.costs["turn"], atol=1e-12)
    assert abs(res.command.w) < abs(plain.command.w)  # the term changed the choice
    assert not res.costs["turn"].flags.writeable
    terms = method_frame(res, None, lambda times: np.zeros((0, 2))).terms
    assert terms["turn"] == pytest.approx(float(res.costs["turn"][res.chosen]))
    assert "turn" not in COST_TERMS  # removed after the block


def test_a_weight_naming_no_term_is_an_error() -> None:
    with pytest.raises(PlanningError, match="weights turn name no cost term"):
        make_planner(PlannerConfig(weights={"turn": 1.0}))
    with pytest.raises(ValueError, match="must be >= 0"):
        PlannerConfig(weights={"turn": -1.0})


def test_a_term_needing_a_map_is_computed_only_with_one() -> None:
    def hot(t: TermInputs) -> np.ndarray:
        assert t.attention is not None
        return np.full(len(t.samples), float(t.attention.max()))

    with COST_TERMS.registered(CostTerm("hot", hot, needs=("attention",))):
        no_map = make_planner("dwa_lidar").plan((3.0, 0.0), Twist2D(0.0, 0.0))
        assert "hot" not in no_map.costs and "hot" not in no_map.terms
        weighted = make_planner(PlannerConfig(name="h", weights={"goal": 1.0, "hot": 1.0}))
        with pytest.raises(PlanningError, match="planner 'h' weights hot but no attention map"):
            weighted.plan((3.0, 0.0), Twist2D(0.0, 0.0))
        with pytest.raises(PlanningError, match="already registered"):
            COST_TERMS.register(CostTerm("hot", hot))
