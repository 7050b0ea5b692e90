"""Scenario presets load and draw reproducible trials that contain what the paper's scenarios contain."""

from __future__ import annotations

import numpy as np
import pytest

from vilam_viz.errors import ConfigError
from vilam_viz.sim.config import load_scenario
from vilam_viz.sim.world import build_world


def _summary(world):
    return (
        world.start,
        world.goal,
        [(o.kind, o.polygon.round(6).tolist()) for o in world.obstacles],
        [(p.state, p.path.round(6).tolist(), p.speed, p.start_delay_s) for p in world.people],
    )


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_trials_are_reproducible_and_vary(n: int) -> None:
    cfg = load_scenario(n)
    assert _summary(build_world(cfg, 5)) == _summary(build_world(cfg, 5))
    assert _summary(build_world(cfg, 5)) != _summary(build_world(cfg, 6))


def test_scenario_contents() -> None:
    w1 = build_world(load_scenario(1), 0)
    assert [p.state for p in w1.people] == ["walking"] and any(
        o.kind == "box" for o in w1.obstacles
    )
    w2 = build_world(load_scenario(2), 0)
    assert [p.state for p in w2.people] == ["walking"]
    curbs = [o for o in w2.obstacles if o.kind == "curb"]
    assert curbs and all(abs(o.height - 0.12) < 1e-9 for o in curbs)
    assert any(o.kind == "fence" for o in w2.obstacles)
    w3 = build_world(load_scenario(3), 0)
    states = [p.state for p in w3.people]
    assert states.count("walking") >= 2 and "sitting" in states
    kinds = [o.kind for o in w3.obstacles]
    assert kinds.count("table") >= 3 and kinds.count("chair") >= 3
    # the nested fence pillar: a pillar with four fences around it
    pillar = next(
        o for o in w3.obstacles if o.kind == "pillar" and abs(o.polygon[:, 0].mean() - 7.5) < 1.0
    )
    centre = pillar.polygon.mean(axis=0)
    ring = [
        o
        for o in w3.obstacles
        if o.kind == "fence" and np.linalg.norm(o.polygon.mean(axis=0) - centre) < 1.2
    ]
    assert len(ring) == 4
    w4 = build_world(load_scenario(4), 0)
    assert sum(p.state == "walking" for p in w4.people) >= 4
    assert (
        w4.lighting.amplitude > 0
        and w4.config.lighting.shadows.enabled
        and w4.lighting.noise_std > 0
    )


def test_overrides_and_errors() -> None:
    cfg = load_scenario(2, ["rates.camera_hz=15", "expert.v_pref=0.6"])
    assert cfg.rates.camera_hz == 15 and cfg.expert.v_pref == 0.6
    with pytest.raises(ConfigError, match="scenario9"):
        load_scenario(9)
    with pytest.raises(ConfigError, match="unknown key"):
        load_scenario(1, ["lighting.brightnes=2"])
    with pytest.raises(ConfigError, match="brightness"):
        load_scenario(1, ["lighting.brightness=-1"])
