"""Versioned worlds: the calibrated `scenario<N>_v2` presets draw deterministically, the old names
still draw the v1-v4 tables' worlds, and a walker's robot trigger holds it until the robot comes."""

from __future__ import annotations

import dataclasses
import importlib.util

import numpy as np
import pytest
import yaml

from tests.conftest import ROOT
from vilam_viz.errors import ConfigError
from vilam_viz.sim.config import (
    CrowdConfig,
    ScenarioConfig,
    load_scenario,
    scenario_preset,
    world_preset,
)
from vilam_viz.sim.pedestrians import WALKING, Crowd
from vilam_viz.sim.world import PersonInit, build_world


def _summary(world):
    return (
        world.start,
        world.goal,
        [(o.kind, o.polygon.round(6).tolist(), round(o.height, 6)) for o in world.obstacles],
        [
            (p.state, p.path.round(6).tolist(), p.speed, p.start_delay_s, p.trigger_x)
            for p in world.people
        ],
        (world.lighting.brightness, world.lighting.amplitude, world.lighting.period_s),
    )


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_v2_worlds_generate_deterministically_and_apart_from_the_old_ones(n: int) -> None:
    path = world_preset(n, "v2")
    assert path.name == f"scenario{n}_v2.yaml"
    cfg = load_scenario(path)
    assert cfg.name == f"scenario{n}_v2"  # its own generator: the old trials are not redrawn
    first, again = build_world(cfg, 400), build_world(load_scenario(path), 400)
    assert _summary(first) == _summary(again)
    assert _summary(first) != _summary(build_world(cfg, 401))
    old = build_world(load_scenario(n), 400)
    assert old.name == f"scenario{n}" and _summary(old) != _summary(first)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_each_v2_preset_is_the_candidate_the_calibration_chose(n: int) -> None:
    """configs/scenarios/scenario<N>_v2.yaml resolves to exactly the candidate world the sweep ran
    (docs/sweeps/issue24-worlds/chosen.yaml), so the sweep's figures are the preset's."""
    sweep_dir = ROOT / "docs" / "sweeps" / "issue24-worlds"
    spec = importlib.util.spec_from_file_location("issue24_sweep", sweep_dir / "sweep.py")
    assert spec is not None and spec.loader is not None
    sweep = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sweep)
    chosen = yaml.safe_load((sweep_dir / "chosen.yaml").read_text())[n]
    edits = yaml.safe_load((sweep_dir / chosen["file"]).read_text())["scenarios"][n]
    candidate = ScenarioConfig.model_validate(sweep.candidate_preset(n, edits[chosen["candidate"]]))
    assert load_scenario(world_preset(n, "v2")).model_dump() == candidate.model_dump()


def test_the_default_world_is_the_old_presets() -> None:
    for n in (1, 2, 3, 4):
        assert world_preset(n) == scenario_preset(n)
        a, b = build_world(load_scenario(world_preset(n)), 3), build_world(load_scenario(n), 3)
        assert _summary(a) == _summary(b)
    # no preset of the old worlds uses the new knobs, so their draws are the ones they always were
    for n in (1, 2, 3, 4):
        cfg = load_scenario(n)
        assert all(p.trigger_x is None for p in cfg.people)
        assert not isinstance(cfg.lighting.brightness_amplitude, tuple)


def test_world_names_and_folders(tmp_path) -> None:
    (tmp_path / "scenario3.yaml").write_text("name: mine\n")
    assert world_preset(3, str(tmp_path)) == tmp_path / "scenario3.yaml"
    with pytest.raises(ConfigError, match=r"scenario1\.yaml: no such scenario preset in world"):
        world_preset(1, str(tmp_path))
    with pytest.raises(ConfigError, match="no such scenario preset"):
        world_preset(1, "v99")
    with pytest.raises(ConfigError, match="expected a version"):
        world_preset(1, "v2;rm")


def test_the_v2_scenario4_draws_its_light_swing_per_trial() -> None:
    cfg = load_scenario(world_preset(4, "v2"))
    lo, hi = cfg.lighting.brightness_amplitude  # type: ignore[misc]
    amps = {build_world(cfg, s).lighting.amplitude for s in range(400, 406)}
    assert len(amps) == 6 and all(lo <= a <= hi for a in amps)
    with pytest.raises(ConfigError, match="brightness_amplitude"):
        load_scenario(4, ["lighting.brightness_amplitude=[0.2, 1.5]"])


def _walker(trigger_x: float | None, delay: float) -> PersonInit:
    person = build_world(load_scenario(1), 0).people[0]
    return dataclasses.replace(person, trigger_x=trigger_x, start_delay_s=delay)


def test_a_triggered_walker_waits_for_the_robot_then_its_delay() -> None:
    """The start delay counts from the moment the robot's x reaches the trigger: before that the
    walker stands, however long; after it, it stands `delay` more seconds, then walks."""
    person = _walker(trigger_x=5.0, delay=1.0)
    crowd = Crowd([person], CrowdConfig(), [], None)
    start = crowd.pos.copy()
    vel = np.zeros(2)
    for _ in range(100):  # 10 s with the robot far from the trigger
        crowd.step(0.1, np.array([0.0, 0.0]), vel)
    assert np.allclose(crowd.pos, start) and crowd.mode[0] != WALKING
    # a prediction that drives the robot past the trigger starts the walker in the copy only
    ahead = crowd.predict(np.array([[4.0 + 0.1 * k, 0.0] for k in range(40)]), 0.1)
    assert np.linalg.norm(ahead[-1, 0] - start[0]) > 0.5
    assert np.allclose(crowd.pos, start)
    for _ in range(9):  # the robot passes x = 5; 0.9 s later the walker still waits
        crowd.step(0.1, np.array([5.2, 0.0]), vel)
    assert np.allclose(crowd.pos, start)
    for _ in range(20):
        crowd.step(0.1, np.array([5.2, 0.0]), vel)
    assert crowd.mode[0] == WALKING and np.linalg.norm(crowd.pos[0] - start[0]) > 0.5


def test_an_untriggered_walker_starts_after_its_delay_as_before() -> None:
    person = _walker(trigger_x=None, delay=0.5)
    crowd = Crowd([person], CrowdConfig(), [], None)
    start = crowd.pos.copy()
    for k in range(10):
        crowd.step(0.1, np.array([0.0, 0.0]), np.zeros(2))
        if k < 4:  # t < 0.5 s
            assert np.allclose(crowd.pos, start), k
    assert crowd.mode[0] == WALKING and not np.allclose(crowd.pos, start)
