"""The expert driver (the stand-in human teleoperator) reaches the goal without collision in every trial."""

from __future__ import annotations

import pytest

from vilam_viz.sim.env import SimEnv


def run_expert(scenario: int, seed: int):
    env = SimEnv(scenario, seed, render=False, scan=False)
    closest = float("inf")
    while True:
        _, done, info = env.step(env.expert_command())
        closest = min(closest, info.min_person_distance)
        if done:
            return info, closest


@pytest.mark.slow
@pytest.mark.parametrize("scenario", [1, 2, 3, 4])
def test_expert_reaches_goal_in_all_trials(scenario: int) -> None:
    for seed in range(10):
        info, closest = run_expert(scenario, seed)
        assert info.outcome == "goal", f"scenario {scenario} trial {seed}: {info.to_dict()}"
        assert closest > 0.3, (
            f"scenario {scenario} trial {seed}: passed {closest:.2f} m from a person"
        )
        assert info.t < 40.0
