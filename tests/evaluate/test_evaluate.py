"""Closed-loop evaluation end to end: real SimEnv, real planner, real torch models (the small
VANP preset with random weights and untrained stand-in students, so the test needs no trained
checkpoint), real `.rrd` files read back, real subprocesses killed with SIGKILL."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.cli import inproc
from tests.conftest import ROOT
from tests.viz.rrd import entity_paths, rows, verify
from vilam_viz.errors import EvalError
from vilam_viz.evaluate import EpisodeSpec, EvaluateConfig, run_episode, run_evaluation
from vilam_viz.evaluate.report import read_jsonl, table_rows
from vilam_viz.metrics import EpisodeMetrics, aggregate_episodes

# Stand-in models: the small preset with random weights (teacher) and untrained students.
TINY_MODELS = [
    "--set",
    "models.teacher.checkpoint=null",
    "--set",
    "models.students.vilam.adapters=null",
    "--set",
    "models.students.vilam_no_history.adapters=null",
]


def _tiny(**kw: object) -> EvaluateConfig:
    base: dict[str, object] = {
        "scenarios": [2],
        "trials": 1,
        "methods": {"run": ["dwa_lidar"]},
        "rerun": {"enabled": False},
        "figures": {"formats": ["png"], "all_trials": False},
    }
    return EvaluateConfig.model_validate({**base, **kw})


def _evaluate(out: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "vilam_viz", "evaluate", "--out", str(out), *TINY_MODELS, *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "MPLBACKEND": "Agg"},
        start_new_session=True,
    )


# the tests on `small_run` share one xdist worker, so `make test` builds it once, not once per worker
EVALUATE_SMALL_RUN = pytest.mark.xdist_group("evaluate_small_run")


SMALL_RUN_ARGS = ["--scenarios", "2", "--trials", "2", "--methods", "dwa_lidar,vilam",
                  "--time-limit", "6", *TINY_MODELS]  # fmt: skip


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, inproc.Result]:
    """`vilam-viz evaluate` on scenario 2: two trials × dwa_lidar and vilam, 6 s episodes (three
    of the four end in a collision before 6 s, the fourth at the limit, as they did with 8 s:
    the outputs asserted below do not need the two further seconds of that one vilam episode).

    Run in this process (`tests.cli.inproc.run`: the command's own entry point, exit code and
    output; what it writes is the point, not the process, and this process has the evaluation
    imported already); the kill/resume tests below start `vilam-viz evaluate` as a real
    subprocess, and kill it."""
    out = tmp_path_factory.mktemp("eval") / "run"
    return out, inproc.run("evaluate", *SMALL_RUN_ARGS, "--out", str(out))


@EVALUATE_SMALL_RUN
@pytest.mark.slow
def test_two_trials_two_methods_write_every_output(small_run) -> None:
    out, res = small_run
    assert res.rc == 0, res.err
    for name in ("table.md", "table.csv", "table.tex", "details.md", "episodes.jsonl"):
        assert (out / name).stat().st_size > 0, name
    recs = read_jsonl(out / "episodes.jsonl")
    assert sorted(r["id"] for r in recs) == [
        "s2_t00_dwa_lidar",
        "s2_t00_vilam",
        "s2_t01_dwa_lidar",
        "s2_t01_vilam",
    ]
    assert all(r["status"] == "ok" for r in recs)
    for r in recs:  # every episode ended for a reason the simulator gave, within the limit
        assert r["sim_outcome"] in ("goal", "frozen", "timeout") or r["sim_outcome"].startswith(
            "collision:"
        )
        assert r["metrics"]["duration_s"] <= 6.0 + 1e-6
        assert r["metrics"]["frechet_to_expert"] is not None
    md = (out / "table.md").read_text()
    assert "Scen. 2" in md and "DWA (LiDAR only)" in md and "ViLAM" in md
    assert "**" in md  # best values bold
    tex = (out / "table.tex").read_text()
    assert r"\multirow{2}{*}{Scen. 2}" in tex and r"\textbf{" in tex
    assert (out / "figures" / "scenario2.png").stat().st_size > 10_000
    # every trial's figure; the shown trial's is the scenario's figure, byte for byte
    trials = out / "figures" / "trials"
    assert sorted(p.name for p in trials.iterdir()) == [
        "scenario2_trial00.png",
        "scenario2_trial01.png",
    ]
    assert (trials / "scenario2_trial00.png").read_bytes() == (
        out / "figures" / "scenario2.png"
    ).read_bytes()
    assert (trials / "scenario2_trial01.png").stat().st_size > 10_000
    assert (out / "config.yaml").exists()
    # one .rrd per episode, valid, holding its method under /runs/<method>/ on the frame timeline
    for r in recs:
        rrd = out / r["rrd"]
        assert verify(rrd).returncode == 0, rrd
        paths = entity_paths(rrd)
        assert f"/runs/{r['method']}/world/robot" in paths
        poses = rows(rrd, f"/runs/{r['method']}/world/robot")
        assert len(poses["frame"]) == r["steps"] + 1  # every step and the final state
    vilam = out / "rrd" / "s2_t00_vilam.rrd"
    assert "/runs/vilam/camera/image" in entity_paths(vilam)
    assert "/runs/vilam/camera/attention/map" in entity_paths(vilam)
    # the LiDAR-only method looks at no image, so none is rendered or logged
    assert "/runs/dwa_lidar/camera/image" not in entity_paths(out / "rrd" / "s2_t00_dwa_lidar.rrd")
    assert (out / "rrd" / "s2_t00.rbl").exists()
    # a second run resumes: nothing to do, the same table (in-process too, `tests.cli.inproc.run`:
    # what it reuses and writes is the point, the process is not; the kill/resume tests below
    # start `vilam-viz evaluate` as a real subprocess)
    before = (out / "table.csv").read_text()
    # and a marker a kill left between an episode's record and the marker's removal goes: the
    # episode is finished, not killed
    stale = out / "episodes" / "s2_t01_vilam.started"
    stale.write_text(json.dumps({"pid": 1, "started": 0.0}) + "\n")
    again = inproc.run("evaluate", *SMALL_RUN_ARGS, "--out", str(out))
    assert again.rc == 0, again.err
    assert "4 reused, 0 run" in again.out
    assert not stale.exists() and "killed in an earlier run" not in again.out
    assert (out / "table.csv").read_text() == before


@EVALUATE_SMALL_RUN
@pytest.mark.slow
def test_table_recomputes_from_episodes_jsonl(small_run) -> None:
    out, res = small_run
    assert res.rc == 0, res.err
    recs = read_jsonl(out / "episodes.jsonl")
    with open(out / "table.csv", newline="") as fh:
        table = {(r["scenario"], r["method"]): r for r in csv.DictReader(fh)}
    assert set(table) == {("Scen. 2", "dwa_lidar"), ("Scen. 2", "vilam")}
    for (_, method), row in table.items():
        eps = [EpisodeMetrics.from_dict(r["metrics"]) for r in recs if r["method"] == method]
        assert len(eps) == 2
        agg = aggregate_episodes(eps)
        # the paper's averaging: all trials, failed ones with their duration
        assert float(row["success_rate"]) == pytest.approx(agg["success_rate"])
        assert float(row["time_to_goal_s"]) == pytest.approx(sum(e.duration_s for e in eps) / 2)
        assert float(row["frechet"]) == pytest.approx(
            sum(e.frechet_to_expert for e in eps if e.frechet_to_expert is not None) / 2
        )
    # and the summary rows are the same function of the same records
    summary = json.loads((out / "summary.json").read_text())
    again = table_rows(recs, [2], ["dwa_lidar", "vilam"])
    assert json.loads(json.dumps(again)) == summary["rows"]


def test_dwa_lidar_drives_into_the_curb_and_it_is_recorded_as_a_curb_collision(
    tmp_path: Path,
) -> None:
    """Scenario 2 with the goal straight behind the low curb and nobody around: the curb lies
    below the LiDAR plane, so LiDAR-only DWA sees a free path and drives into it; the expert,
    who knows the curb, drives around."""
    cfg = _tiny(
        time_limit_s=30.0,
        scenario_sets=[
            "start.y=1.0",
            "start.yaw=0.0",
            "goal.x=9.0",
            "goal.y=1.0",
            "people=[]",
        ],
    )
    rec = run_episode(cfg, EpisodeSpec(2, 0, "dwa_lidar", 0), tmp_path)
    assert rec["status"] == "ok", rec.get("error")
    m = rec["metrics"]
    assert rec["sim_outcome"] == "collision:curb"
    assert m["outcome"] == "collision" and not m["success"]
    assert m["first_collision"] == "curb"
    assert m["collisions"] == {"curb": 1}
    expert = json.loads((tmp_path / "expert" / "s2_t00.json").read_text())
    assert expert["outcome"] == "goal"  # the same world is drivable by someone who sees curbs
    on_disk = json.loads((tmp_path / "episodes" / "s2_t00_dwa_lidar.json").read_text())
    assert on_disk["metrics"] == m


def test_crashed_episode_is_reported_and_the_rest_runs(tmp_path: Path) -> None:
    cfg = _tiny(trials=2, scenario_sets=["start.y=2.45"])  # the robot starts inside the fence
    summary = run_evaluation(cfg, tmp_path)
    assert sorted(summary.crashed) == ["s2_t00_dwa_lidar", "s2_t01_dwa_lidar"]
    rec = json.loads((tmp_path / "episodes" / "s2_t00_dwa_lidar.json").read_text())
    assert rec["status"] == "crashed" and "starts inside" in rec["error"]
    assert "0 of 2 trials finished (2 crashed or killed" in (tmp_path / "table.md").read_text()


def test_other_config_in_the_folder_is_refused(tmp_path: Path) -> None:
    (tmp_path / "episodes").mkdir()
    (tmp_path / "episodes" / "s2_t00_dwa_lidar.json").write_text(
        json.dumps({"id": "s2_t00_dwa_lidar", "status": "ok", "config_hash": "0123456789ab"})
    )
    with pytest.raises(EvalError, match="another episode config"):
        run_evaluation(_tiny(), tmp_path)


def _wait_for(pred, proc: subprocess.Popen[str], timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while not pred():
        if proc.poll() is not None:
            raise AssertionError(f"evaluate ended early: {proc.communicate()}")
        if time.monotonic() - t0 > timeout:
            raise AssertionError("timed out waiting")
        time.sleep(0.05)


@pytest.mark.slow
def test_resume_after_sigkill_does_not_repeat_finished_episodes(tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = ["--scenarios", "2", "--trials", "4", "--methods", "dwa_lidar", "--time-limit", "6",
            "--no-rrd"]  # fmt: skip
    proc = _evaluate(out, *args)
    episodes = out / "episodes"

    def running() -> list[str]:
        """Episodes started and not finished: a marker and no record."""
        return [p.stem for p in episodes.glob("*.started") if not p.with_suffix(".json").exists()]

    # two finished and the next one running, so the kill lands inside an episode
    _wait_for(lambda: len(list(episodes.glob("*.json"))) >= 2 and bool(running()), proc)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    finished = {p.name: p.read_bytes() for p in episodes.glob("*.json")}
    # (the kill may also land between an episode's record and the removal of its marker: that
    # episode is finished, reused, and its marker removed by the next run)
    markers = running()
    assert 2 <= len(finished) < 4
    again = _evaluate(out, *args)
    stdout, stderr = again.communicate(timeout=300)
    assert again.returncode == 0, stderr
    assert f"{len(finished)} reused, {4 - len(finished)} run" in stdout
    for name, data in finished.items():  # byte-identical: not run again
        assert (episodes / name).read_bytes() == data
    for m in markers:  # the episode the kill interrupted is reported, then run again
        assert m in stdout
    recs = read_jsonl(out / "episodes.jsonl")
    assert len(recs) == 4 and all(r["status"] == "ok" for r in recs)
    assert not list(episodes.glob("*.started"))


@pytest.mark.slow
def test_killed_worker_is_reported_as_killed_and_retried(tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = ["--scenarios", "1", "--trials", "2", "--methods", "dwa_lidar", "--time-limit", "12",
            "--workers", "2", "--no-rrd"]  # fmt: skip
    proc = _evaluate(out, *args)
    episodes = out / "episodes"
    _wait_for(lambda: any(episodes.glob("*.started")), proc)
    marker = next(episodes.glob("*.started"))
    victim = marker.stem
    pid = json.loads(marker.read_text())["pid"]
    assert pid != proc.pid  # a pool worker, not the scheduler
    os.kill(pid, signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 1, stderr
    assert f"KILLED: {victim}" in stdout
    rec = json.loads((episodes / f"{victim}.json").read_text())
    assert rec["status"] == "killed"
    summary = json.loads((out / "summary.json").read_text())
    assert victim in summary["episodes_killed"]
    again = _evaluate(out, *args)
    stdout, stderr = again.communicate(timeout=300)
    assert again.returncode == 0, stderr
    assert json.loads((episodes / f"{victim}.json").read_text())["status"] == "ok"


def test_a_record_whose_model_files_changed_runs_again(tmp_path: Path) -> None:
    """The episode hash covers config values (checkpoint paths); the record also carries a digest
    of the files behind them, so retraining a model at the same path re-runs its episodes."""
    from vilam_viz.evaluate.episode import models_digest
    from vilam_viz.evaluate.schedule import finished_records, plan_episodes

    ckpt = tmp_path / "teacher.safetensors"
    ckpt.write_bytes(b"weights v1")
    cfg = _tiny(methods={"run": ["dwa_lidar", "vanp"]}, models={"teacher": {"checkpoint": ckpt}})
    specs = plan_episodes(cfg)
    assert models_digest(cfg, "dwa_lidar") == ""  # no model behind a LiDAR-only method
    for s in specs:
        rec = {**s.to_dict(), "id": s.id, "status": "ok", "config_hash": cfg.episode_hash(),
               "models_digest": models_digest(cfg, s.method)}  # fmt: skip
        (tmp_path / "episodes").mkdir(exist_ok=True)
        (tmp_path / "episodes" / f"{s.id}.json").write_text(json.dumps(rec))
    assert set(finished_records(cfg, tmp_path, specs)) == {"s2_t00_dwa_lidar", "s2_t00_vanp"}
    time.sleep(0.01)
    ckpt.write_bytes(b"weights v2, retrained")
    assert set(finished_records(cfg, tmp_path, specs)) == {"s2_t00_dwa_lidar"}


def test_record_frames_writes_the_episode_states_and_commands_as_a_recording(
    tmp_path: Path,
) -> None:
    """`record_frames`: the episode's states (DAgger's training frames) as a ROS 1 bag beside the
    `.rrd`: one frame per state with the simulator's pose and ground truth, each frame's command
    the one the method applied there (the planner's own plan on that frame)."""
    from vilam_viz.planning import DwaPlanner, goal_in_robot_frame
    from vilam_viz.recording import open_recording

    cfg = _tiny(
        record_frames=True,
        rerun={"enabled": True},
        time_limit_s=30.0,
        scenario_sets=["start.y=1.0", "start.yaw=0.0", "goal.x=9.0", "goal.y=1.0", "people=[]"],
    )
    rec = run_episode(cfg, EpisodeSpec(2, 0, "dwa_lidar", 0), tmp_path)
    assert rec["status"] == "ok", rec.get("error")
    assert rec["recording"] == "recordings/s2_t00_dwa_lidar.bag"
    assert (tmp_path / rec["rrd"]).is_file()  # the .rrd is written beside it (both sinks)
    with open_recording(tmp_path / rec["recording"]) as r:
        frames = list(r.frames())
    assert len(frames) == rec["steps"] + 1  # every state, the final one included
    xy = np.array([[f.pose.x, f.pose.y] for f in frames])
    np.testing.assert_allclose(xy, np.asarray(rec["path"]), atol=6e-4)  # the record rounds to mm
    assert all(f.ground_truth is not None and f.scan is not None for f in frames)
    planner = DwaPlanner(cfg.methods.planners["dwa_lidar"])
    for f in frames[:-1]:
        assert f.command is not None and f.goal is not None and f.pose is not None
        goal = goal_in_robot_frame((f.goal.x, f.goal.y), f.pose)
        want = planner.plan(goal, f.velocity, scan=f.scan).command
        assert (f.command.v, f.command.w) == pytest.approx((want.v, want.w), abs=1e-6)
    assert max(f.command.v for f in frames[:-1]) > 0.5  # it drove (into the curb)


# the tests on `plain_episode` share one xdist worker, so `make test` runs it once, not per worker
PLAIN_EPISODE = pytest.mark.xdist_group("evaluate_plain_episode")


@pytest.fixture(scope="module")
def plain_episode(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The record of `_tiny()`'s episode s2_t00_dwa_lidar, run as `run_episode` runs it alone (it
    builds its own stacks): the reference two tests compare their own runs of it with."""
    out = tmp_path_factory.mktemp("plain")
    return run_episode(_tiny(), EpisodeSpec(2, 0, "dwa_lidar", 0), out)


@PLAIN_EPISODE
def test_record_frames_does_not_change_the_episode_or_its_hash(
    tmp_path: Path, plain_episode: dict
) -> None:
    plain = _tiny()
    recorded = _tiny(record_frames=True)
    assert plain.episode_hash() == recorded.episode_hash()
    a = plain_episode
    b = run_episode(recorded, EpisodeSpec(2, 0, "dwa_lidar", 0), tmp_path / "b")
    assert a["path"] == b["path"] and a["metrics"] == b["metrics"]
    assert a["recording"] is None and (tmp_path / "b" / b["recording"]).is_file()


@PLAIN_EPISODE
def test_a_workers_stacks_are_its_own_and_reused(tmp_path: Path, plain_episode: dict) -> None:
    """`MethodStacks` is the worker's: a method's stack is built once per worker and its
    planners share the worker's cache; another worker's stacks share nothing with it; an
    episode stepped with the worker's stacks equals one that builds its own."""
    from vilam_viz.evaluate import MethodStacks
    from vilam_viz.executors import this_worker

    cfg = _tiny()
    mine, theirs = MethodStacks(), MethodStacks()
    stack = mine.get(cfg, "dwa_lidar")
    assert mine.get(cfg, "dwa_lidar") is stack
    assert theirs.get(cfg, "dwa_lidar") is not stack
    (planner, _), (other, _) = (
        stack.planners["dwa_lidar"],
        theirs.get(cfg, "dwa_lidar").planners["dwa_lidar"],
    )
    assert planner.cache is mine.plan_cache and other.cache is theirs.plan_cache
    assert mine.plan_cache is not theirs.plan_cache
    assert this_worker().get(MethodStacks) is this_worker().get(MethodStacks)
    with pytest.raises(EvalError, match="unknown method"):
        mine.get(cfg, "no_such_method")
    a = run_episode(cfg, EpisodeSpec(2, 0, "dwa_lidar", 0), tmp_path / "a", mine)
    b = plain_episode  # the same episode, built its own stacks
    assert a["status"] == b["status"] == "ok"
    assert a["path"] == b["path"] and a["metrics"] == b["metrics"]


def test_episode_rrd_continues_slow_candidates_into_view_only_when_asked(tmp_path: Path) -> None:
    """rerun.candidates_reach_m draws slow candidates continued until the camera sees them, as
    replay does (display only: the same episode); unset, the hash is the v1-v4 tables' one."""
    kw: dict[str, object] = {"time_limit_s": 3.0}
    plain = _tiny(**kw, rerun={"render_blind": True})
    reach = _tiny(**kw, rerun={"render_blind": True, "candidates_reach_m": 1.0})
    assert "candidates_reach_m" not in plain.episode_config()["rerun"]
    assert plain.episode_hash() != reach.episode_hash()
    a = run_episode(plain, EpisodeSpec(2, 0, "dwa_lidar", 0), tmp_path / "a")
    b = run_episode(reach, EpisodeSpec(2, 0, "dwa_lidar", 0), tmp_path / "b")
    assert a["status"] == b["status"] == "ok"
    assert a["path"] == b["path"] and a["metrics"] == b["metrics"]

    def strips(out: Path) -> list[int]:
        """Candidates drawn in the camera at each logged frame."""
        (rrd,) = (out / "rrd").glob("*.rrd")
        verify(rrd)
        (entity,) = [e for e in entity_paths(rrd) if e.endswith("/candidates") and "camera" in e]
        got = rows(rrd, entity)
        key = next(k for k in got if k.endswith("LineStrips2D:strips"))
        return [len(v or []) for v in got[key]]

    shown, continued = strips(tmp_path / "a"), strips(tmp_path / "b")
    assert len(shown) == len(continued) > 0
    # standing still at the start, every candidate ends before the ground in view: nothing is
    # drawn unless continued; once moving, both draw the candidates
    assert shown[0] == 0 < continued[0]
    assert min(shown[1:]) > 0 and min(continued[1:]) > 0


_HASHES = """
from vilam_viz.config import load_config
from vilam_viz.evaluate.config import EVALUATE_PRESET, EvaluateConfig
cfg = load_config(EvaluateConfig, None, ["world=v2"], preset=EVALUATE_PRESET)
print(cfg.models.teacher.preset)
print(*cfg.episode_hashes())
"""


def test_another_clone_computes_the_same_episode_hash(tmp_path: Path) -> None:
    """A copy of the package and its presets at another path (another clone) hashes the same
    config the same, though the default models preset it resolves is another absolute path;
    the legacy hash, which held that path, is the one that differs."""
    import shutil

    clone = tmp_path / "elsewhere" / "vilam-viz"
    skip = shutil.ignore_patterns("__pycache__")
    for part in ("vilam_viz", "configs"):
        shutil.copytree(ROOT / part, clone / part, ignore=skip)
    env = {**os.environ, "PYTHONPATH": str(clone)}

    def hashes(cwd: Path, env: dict[str, str]) -> list[str]:
        proc = subprocess.run(
            [sys.executable, "-c", _HASHES], cwd=cwd, env=env, capture_output=True, text=True
        )
        assert proc.returncode == 0, proc.stderr
        return proc.stdout.split()

    here = hashes(ROOT, {**os.environ, "PYTHONPATH": str(ROOT)})
    there = hashes(tmp_path, env)
    assert here[0] == str(ROOT / "configs/models/vanp_small.yaml")
    assert there[0] == str(clone / "configs/models/vanp_small.yaml")
    assert here[1] == there[1]  # the portable hash
    assert here[2] != there[2]  # the legacy one depended on where the checkout is


def test_records_with_the_legacy_hash_still_resume(tmp_path: Path) -> None:
    """Records an earlier table wrote in this checkout carry the hash made with its absolute
    paths: they are reused and share the folder with new ones; another config's are refused."""
    import hashlib

    from vilam_viz.evaluate.schedule import _check_out, finished_records, plan_episodes

    cfg = _tiny(methods={"run": ["dwa_lidar", "vanp"]})
    new, legacy = cfg.episode_hashes()
    text = json.dumps(cfg.episode_config(), sort_keys=True, separators=(",", ":"))
    assert legacy == hashlib.sha256(text.encode()).hexdigest()[:12]  # what it was before
    assert new == cfg.episode_hash() != legacy
    specs = plan_episodes(cfg)
    (tmp_path / "episodes").mkdir()
    for s, h in zip(specs, (new, legacy), strict=True):
        rec = {**s.to_dict(), "id": s.id, "status": "ok", "config_hash": h}
        (tmp_path / "episodes" / f"{s.id}.json").write_text(json.dumps(rec))
    _check_out(cfg, tmp_path)
    assert set(finished_records(cfg, tmp_path, specs)) == {s.id for s in specs}
    other = _tiny(methods={"run": ["dwa_lidar", "vanp"]}, time_limit_s=3.0)
    assert not finished_records(other, tmp_path, specs)
    with pytest.raises(EvalError, match="made under another episode config"):
        _check_out(other, tmp_path)
