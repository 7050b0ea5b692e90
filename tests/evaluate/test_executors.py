"""Where episodes run: a local Ray instance gives the local executor's records, tables and .rrd
files; a killed Ray worker is reported and its episode re-runs; a kill -9 of `evaluate
--workers 2` leaves no process behind; a killed run's temporary files go on the next run; the
closing hint names files that exist. Real SimEnv, planner, torch models and processes."""

from __future__ import annotations

import fcntl
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tests.cli import inproc
from tests.conftest import ROOT
from tests.raylocal import LocalRay, local_ray
from tests.viz.rrd import entity_paths, verify
from vilam_viz.errors import ConfigError, EvalError
from vilam_viz.evaluate import EvaluateConfig, run_evaluation
from vilam_viz.executors import ExecutorSpec

# what differs between two runs of the same episode: how long it took
TIMING = ("wall_s", "steps_per_s", "latency_ms")
STAND_INS = {  # the small preset with random weights and an untrained student
    "teacher": {"checkpoint": None},
    "students": {"vilam": {"adapters": None}},
}


def _cfg(**kw: object) -> EvaluateConfig:
    base: dict[str, object] = {
        "scenarios": [2],
        "trials": 1,
        "methods": {"run": ["dwa_lidar", "vilam"]},
        "time_limit_s": 4.0,
        "models": STAND_INS,
        "figures": {"formats": ["png"], "all_trials": False},
    }
    return EvaluateConfig.model_validate({**base, **kw})


def _records(out: Path) -> dict[str, dict]:
    recs = {}
    for p in sorted((out / "episodes").glob("*.json")):
        r = json.loads(p.read_text())
        recs[p.name] = {k: v for k, v in r.items() if k not in TIMING}
    return recs


def _files(out: Path) -> set[str]:
    return {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}


@pytest.fixture
def ray_local() -> LocalRay:
    return local_ray()


@pytest.mark.slow
def test_ray_gives_the_local_executors_outputs(tmp_path: Path, ray_local: LocalRay) -> None:
    cfg = _cfg()
    local = run_evaluation(cfg, tmp_path / "local", executor=ExecutorSpec("local"))
    on_ray = run_evaluation(cfg, tmp_path / "ray", executor=ExecutorSpec("ray", 2))
    assert (local.ran, on_ray.ran) == (2, 2)
    assert not on_ray.crashed and not on_ray.killed
    a, b = tmp_path / "local", tmp_path / "ray"
    assert _files(a) == _files(b)
    assert not list(ray_local.scratch.iterdir())  # the workers' scratch folders are gone
    # the same episodes, the same metrics and paths; the table byte for byte
    assert _records(a) == _records(b)
    for name in ("table.csv", "table.md", "table.tex", "details.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    # the .rrd came back from the worker whole, and holds its method's run
    for rec in _records(b).values():
        rrd = b / rec["rrd"]
        assert verify(rrd).returncode == 0, rrd
        assert f"/runs/{rec['method']}/world/robot" in entity_paths(rrd)
    again = run_evaluation(cfg, b, executor=ExecutorSpec("ray", 2))  # resumes: nothing to do
    assert (again.reused, again.ran) == (2, 0)


def _wait(pred, timeout: float = 180.0) -> None:
    t0 = time.monotonic()
    while not pred():
        assert time.monotonic() - t0 < timeout, "timed out waiting"
        time.sleep(0.05)


@pytest.mark.slow
def test_a_killed_ray_worker_is_reported_and_its_episode_re_runs(
    tmp_path: Path, ray_local: LocalRay
) -> None:
    cfg = _cfg(
        scenarios=[1], trials=2, methods={"run": ["dwa_lidar"]}, time_limit_s=12.0,
        rerun={"enabled": False},
    )  # fmt: skip
    out = tmp_path / "run"
    result: dict[str, object] = {}

    def run() -> None:
        result["summary"] = run_evaluation(cfg, out, executor=ExecutorSpec("ray", 2))

    th = threading.Thread(target=run)
    th.start()
    # each task runs in a scratch folder under the workers' TMPDIR, marker and all
    _wait(lambda: any(ray_local.scratch.glob("vilam-episode-*/episodes/*.started")))
    marker = next(ray_local.scratch.glob("vilam-episode-*/episodes/*.started"))
    victim = marker.stem
    os.kill(json.loads(marker.read_text())["pid"], signal.SIGKILL)
    th.join(timeout=300)
    summary = result["summary"]
    assert summary.killed == [victim]  # type: ignore[attr-defined]
    rec = json.loads((out / "episodes" / f"{victim}.json").read_text())
    assert rec["status"] == "killed" and "Ray worker" in rec["error"]
    assert victim in json.loads((out / "summary.json").read_text())["episodes_killed"]
    again = run_evaluation(cfg, out, executor=ExecutorSpec("ray", 2))
    assert (again.reused, again.ran, again.killed) == (1, 1, [])
    assert json.loads((out / "episodes" / f"{victim}.json").read_text())["status"] == "ok"
    # the killed worker could not remove its scratch folder; the next task on the node did
    assert not marker.parent.parent.exists()


def _session(sid: int) -> list[int]:
    """Live processes of a session (zombies, already dead, are left out)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        if fields[0] != "Z" and int(fields[3]) == sid:
            pids.append(int(d.name))
    return pids


@pytest.mark.slow
@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc")
def test_kill_9_of_evaluate_leaves_no_process_of_the_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    # episodes with a model (rendering, the stand-in teacher) last seconds: work is queued
    proc = subprocess.Popen(
        [sys.executable, "-m", "vilam_viz", "evaluate", "--out", str(out), "--scenarios", "1",
         "--trials", "3", "--methods", "vanp", "--time-limit", "12", "--workers", "2",
         "--no-rrd", "--set", "models.teacher.checkpoint=null"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        env={**os.environ, "MPLBACKEND": "Agg"}, start_new_session=True,
    )  # fmt: skip
    try:
        _wait(lambda: any((out / "episodes").glob("*.started")))
        workers = _session(proc.pid)
        assert len(workers) >= 3  # the command and its two pool workers (and helpers)
        os.kill(proc.pid, signal.SIGKILL)  # the command only; its workers are not signalled
        proc.wait(timeout=10)
        t0 = time.monotonic()
        while _session(proc.pid) and time.monotonic() - t0 < 5.0:
            time.sleep(0.1)
        assert _session(proc.pid) == [], "processes of the killed run survived 5 s"
    finally:
        for pid in _session(proc.pid):
            os.kill(pid, signal.SIGKILL)


def test_leftover_temporary_files_go_and_the_hint_names_files_that_exist(tmp_path: Path) -> None:
    """`vilam-viz evaluate` in-process (`tests.cli.inproc.run`): the files left and the hint are
    the point, not the process (the kill tests above and tests/evaluate/test_evaluate.py run
    the command as a subprocess)."""
    out = tmp_path / "run"
    (out / "episodes").mkdir(parents=True)
    (out / "rrd").mkdir()
    stale = [  # what a kill -9 mid-write leaves: the atomic writers' temporary names
        out / "episodes" / ".s1_t00_dwa_lidar.json.k2j3h.tmp",
        out / "rrd" / ".s1_t00_dwa_lidar.rrd.4242.tmp",
        out / ".summary.json.x1.tmp",
    ]
    for p in stale:
        p.write_bytes(b"half a file")
    res = inproc.run("evaluate", "--out", str(out), "--scenarios", "1", "--trials", "1",
                     "--methods", "dwa_lidar", "--time-limit", "2")  # fmt: skip
    assert res.rc == 0, res.err
    assert not any(p.exists() for p in stale)
    assert not list(out.rglob("*.tmp"))
    hint = next(line for line in res.out.splitlines() if "watch one" in line)
    named = [w for w in hint.split() if w.endswith((".rrd", ".rbl")) and "*" not in w]
    assert named == [str(out / "rrd" / "s1_t00_dwa_lidar.rrd"), str(out / "rrd" / "s1_t00.rbl")]
    assert all(Path(p).is_file() for p in named)
    assert "s2_t00" not in res.out


def test_a_folder_another_run_is_writing_is_refused(tmp_path: Path) -> None:
    tmp_path.mkdir(exist_ok=True)
    fd = os.open(tmp_path / ".lock", os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        with pytest.raises(EvalError, match="another evaluate run"):
            run_evaluation(_cfg(), tmp_path)
    finally:
        os.close(fd)


def test_executor_options_are_checked() -> None:
    assert ExecutorSpec.resolve(None, 1) == ExecutorSpec("local", 1)
    assert ExecutorSpec.resolve(None, 3).kind == "processes"
    assert ExecutorSpec.resolve(None, 1, "10.0.0.1:6379") == ExecutorSpec("ray", 1, "10.0.0.1:6379")
    with pytest.raises(ConfigError, match="choose one of local, processes, ray"):
        ExecutorSpec.resolve("dask", 2)
    with pytest.raises(ConfigError, match="needs --executor ray"):
        ExecutorSpec.resolve("processes", 2, "10.0.0.1:6379")
