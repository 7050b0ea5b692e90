"""Evaluation in versioned worlds: the default world runs the v4 episodes as they were recorded,
another world names itself in every record and in the episode hash, so two worlds never share a
folder or a table."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from tests.expectations.capture import compact, differences, load_expected
from vilam_viz.errors import ConfigError, EvalError
from vilam_viz.evaluate import EpisodeSpec, EvaluateConfig, run_episode, run_evaluation
from vilam_viz.sim.config import scenario_preset


def _cfg(**kw: object) -> EvaluateConfig:
    base: dict[str, object] = {
        "scenarios": [2],
        "trials": 1,
        "methods": {"run": ["dwa_lidar"]},
        "rerun": {"enabled": False},
        "figures": {"formats": [], "all_trials": False},
    }
    return EvaluateConfig.model_validate({**base, **kw})


def test_the_default_world_reproduces_the_committed_v4_episode(tmp_path: Path) -> None:
    """The old scenario name still gives the episode tests/expectations recorded (the v4 code's
    `evaluate --scenarios 2 --trials 1 --time-limit 6`, DWA-LiDAR): same outcome, metrics, path."""
    expected = next(
        e for e in load_expected("evaluate")["episodes"] if e["id"] == "s2_t00_dwa_lidar"
    )
    cfg = _cfg(time_limit_s=6.0)
    assert "world" not in cfg.episode_config() and cfg.world_digest() == ""
    rec = run_episode(cfg, EpisodeSpec(2, 0, "dwa_lidar", 0), tmp_path)
    assert "world" not in rec
    got = compact({k: rec[k] for k in expected if k in rec})
    assert set(expected) <= set(rec)
    assert differences({k: expected[k] for k in got}, got) == []


def test_another_world_is_named_in_the_hash_and_every_record(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the calibration sweep's methods read no image, so no camera frame is ever rendered
    from vilam_viz.sim.render import Renderer

    def no_render(*a: object, **k: object) -> None:
        raise AssertionError("a DWA-LiDAR or expert episode rendered a camera image")

    monkeypatch.setattr(Renderer, "render", no_render)
    v4, v2 = _cfg(time_limit_s=2.0), _cfg(time_limit_s=2.0, world="v2")
    assert v2.episode_hash() != v4.episode_hash()
    assert v2.episode_config()["world"] == "v2" and len(v2.world_digest()) == 16
    assert v2.scenario_preset(2) == scenario_preset("scenario2_v2")
    out = tmp_path / "v2"
    summary = run_evaluation(v2, out)
    assert summary.ran == 1 and not summary.crashed
    rec = json.loads((out / "episodes" / "s2_t00_dwa_lidar.json").read_text())
    assert rec["world"] == "v2" and rec["world_digest"] == v2.world_digest()
    expert = json.loads((out / "expert" / "s2_t00.json").read_text())
    assert expert["world"] == "v2"
    assert "world: v2 (presets scenario2_v2.yaml" in (out / "table.md").read_text()
    assert json.loads((out / "summary.json").read_text())["world"] == "v2"
    # the same folder refuses the other world's episodes: a table cannot mix worlds
    with pytest.raises(EvalError, match="another episode config"):
        run_evaluation(v4, out)


def test_a_folder_world_and_an_edit_of_its_preset_change_the_hash(tmp_path: Path) -> None:
    world = tmp_path / "w"
    world.mkdir()
    shutil.copy(scenario_preset(2), world / "scenario2.yaml")
    a = _cfg(world=str(world))
    assert a.scenario_preset(2) == world / "scenario2.yaml"
    before = a.episode_hash()
    assert before == _cfg(world=str(world)).episode_hash()
    text = (world / "scenario2.yaml").read_text()
    (world / "scenario2.yaml").write_text(text.replace("timeout_s: 60.0", "timeout_s: 50.0"))
    b = _cfg(world=str(world))
    assert a.world == b.world and b.episode_hash() != before


def test_a_world_without_the_scenario_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"scenario2_v99\.yaml: no such scenario preset"):
        _cfg(world="v99")
    with pytest.raises(ConfigError, match=r"scenario2\.yaml: no such scenario preset in world"):
        _cfg(world=str(tmp_path))


def test_a_named_world_without_its_models_says_which_run(tmp_path: Path) -> None:
    """`--world v2` alone keeps the v1-v4 sample models: the command says so and names the
    config with the models rebuilt on that world; with that config (or another setting only,
    a runtime) or in the default world it says nothing."""
    from tests.cli import inproc
    from vilam_viz.cli.evaluate import _load_evaluate_config, world_models_hint
    from vilam_viz.config import CONFIGS_DIR

    own = CONFIGS_DIR / "evaluate_v2.yaml"
    hint = world_models_hint(_load_evaluate_config(None, ["world=v2"]))
    assert hint is not None and "--config configs/evaluate_v2.yaml" in hint
    assert "(teacher recordings/models/sample_teacher)" in hint
    random = world_models_hint(_cfg(world="v2"))  # no checkpoint at all: random weights
    assert random is not None and "(teacher none: random weights)" in random
    v2 = _load_evaluate_config(own, [])
    assert v2.world == "v2" and world_models_hint(v2) is None
    runtime = _load_evaluate_config(own, ["models.runtime=onnxruntime"])
    assert world_models_hint(runtime) is None and world_models_hint(_cfg()) is None
    res = inproc.run(
        "evaluate", "--world", "v2", "--scenarios", "2", "--trials", "1", "--methods",
        "dwa_lidar", "--time-limit", "0.5", "--no-rrd", "--out", str(tmp_path / "run"),
        "--set", "figures.formats=[]",
    )  # fmt: skip
    assert res.rc == 0, res.err
    assert "note: world v2 runs here with the models of this config" in res.err
    res = inproc.run(
        "evaluate", "--config", str(own), "--scenarios", "2", "--trials", "1", "--methods",
        "dwa_lidar", "--time-limit", "0.5", "--no-rrd", "--out", str(tmp_path / "run2"),
        "--set", "figures.formats=[]",
    )  # fmt: skip
    assert res.rc == 0, res.err
    assert "note: world" not in res.err
