"""Run folders when a replay fails, is killed or is rerun (issue 17; docs/reliability.md): a
failure before the first frame leaves nothing; a later one leaves only `<out>.failed/` (config,
the partial .rrd, FAILED.txt) and an earlier run in `<out>` byte for byte; a rerun replaces an
earlier run's files as a whole; `export` and `compare` of a failed run say so (exit 2)."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.cli.inproc import run
from tests.recording import mutate as m
from tests.recording.synth import make_frames
from tests.replay.fixtures import replaying
from tests.viz.rrd import rows, verify
from vilam_viz.errors import ReplayError
from vilam_viz.recording import write_frames
from vilam_viz.replay.staging import OWNER_NAME, StagedRun, failed_dir, staging_dir

FAST = ("--set", "methods.run=[dwa_lidar]", "--vlm", "none")
N = 120  # frames at 10 Hz: the 5 s look-ahead leaves about 50 frames replayed before frame 100


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("runfolders")
    good = write_frames(d / "good.bag", list(make_frames(N)), chunk_bytes=50_000)
    return {
        "good": good,
        "mid": m.rewrite_bag(good, d / "mid.bag", m.flip_gt_key_at(100, '"radius"')),
        "first": m.rewrite_bag(good, d / "first.bag", m.flip_gt_key_at(0, '"people"')),
    }


def _tree(d: Path) -> dict[str, str]:
    """Every file under `d` with its digest."""
    return {
        str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(d.rglob("*"))
        if p.is_file()
    }


def test_failure_before_the_first_frame_leaves_nothing(
    bags: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "run"
    r = run("replay", str(bags["first"]), "--out", str(out), *FAST)
    assert r.rc == 2 and "damaged keys" in r.err
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_failure_mid_stream_keeps_only_the_failed_folder(
    bags: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "run"
    r = run("replay", str(bags["mid"]), "--out", str(out), *FAST)
    assert r.rc == 2
    (line,) = [ln for ln in r.err.splitlines() if ln.startswith("vilam-viz: error:")]
    failed = failed_dir(out)
    assert "/vilam/ground_truth at log time" in line and f"kept in {failed}/" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.failed"]
    assert sorted(p.name for p in failed.iterdir()) == [
        "FAILED.txt",
        "config.yaml",
        "replay.incomplete.rrd",
    ]
    text = (failed / "FAILED.txt").read_text()
    n = int(text.split("FAILED after ")[1].split(" frames")[0])
    assert 0 < n < 100 and "damaged keys" in text
    rrd = failed / "replay.incomplete.rrd"
    assert verify(rrd).returncode == 0
    assert rows(rrd, "/camera/image")["frame"] == list(range(n))
    # export and compare refuse it in one line
    for args in (("export", str(failed)), ("compare", str(failed))):
        r = run(*args)
        assert r.rc == 2 and "a failed replay" in r.err and "Traceback" not in r.err, r.err
        assert len(r.err.strip().splitlines()) == 1
    assert not (failed / "figures").exists()


def test_a_failed_rerun_leaves_the_earlier_run_as_it_was(
    bags: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "run"
    assert run("replay", str(bags["good"]), "--out", str(out), "--max-frames", "60", *FAST).rc == 0
    before = _tree(out)
    assert "replay.rrd" in before and "metrics.json" in before
    r = run("replay", str(bags["mid"]), "--out", str(out), *FAST)
    assert r.rc == 2 and f"{out} is unchanged" in r.err
    assert _tree(out) == before
    assert failed_dir(out).is_dir() and not staging_dir(out).exists()
    # a complete rerun supersedes the failed attempt as well
    assert run("replay", str(bags["good"]), "--out", str(out), "--max-frames", "5", *FAST).rc == 0
    assert not failed_dir(out).exists()


def test_a_rerun_replaces_the_earlier_runs_files_as_a_whole(
    bags: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "run"
    assert run("replay", str(bags["good"]), "--out", str(out), "--max-frames", "40", *FAST).rc == 0
    (out / "notes.txt").write_text("the researcher's own file")
    (out / "figures").mkdir()
    (out / "figures" / "old.png").write_bytes(b"from the earlier run")
    old_keyframes = {p.name for p in (out / "keyframes").iterdir()}
    assert run("replay", str(bags["good"]), "--out", str(out), "--max-frames", "6", *FAST).rc == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["frames"] == 6 and metrics["status"] == "complete"
    assert len((out / "frames.jsonl").read_text().splitlines()) == 6
    new_keyframes = {p.name for p in (out / "keyframes").iterdir()}
    assert new_keyframes < old_keyframes  # the earlier run's later keyframes are gone
    assert not (out / "figures").exists()  # figures of the earlier run are not this run's
    assert (out / "notes.txt").read_text() == "the researcher's own file"
    assert metrics["files"]["rrd"] == str(out / "replay.rrd")  # not the staging folder


def test_a_killed_replay_leaves_the_earlier_run_and_its_leftovers_are_cleaned(
    bags: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "run"
    assert run("replay", str(bags["good"]), "--out", str(out), "--max-frames", "5", *FAST).rc == 0
    before = _tree(out)
    proc = replaying(out, str(bags["good"]), *FAST, env={**os.environ, "OMP_NUM_THREADS": "1"})
    stage = staging_dir(out)
    try:
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(30)
    assert _tree(out) == before  # nothing of the killed run is in the run folder
    assert (stage / OWNER_NAME).read_text().strip() == str(proc.pid)
    r = run("export", str(stage))
    assert r.rc == 2 and "an unfinished replay" in r.err
    # the next replay removes what the killed one left and writes a complete run
    assert run("replay", str(bags["good"]), "--out", str(out), "--max-frames", "5", *FAST).rc == 0
    assert not stage.exists() and json.loads((out / "metrics.json").read_text())["frames"] == 5


def test_a_live_replay_into_the_same_folder_is_refused(tmp_path: Path) -> None:
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        stage = staging_dir(tmp_path / "run")
        stage.mkdir()
        (stage / OWNER_NAME).write_text(f"{sleeper.pid}\n")
        with pytest.raises(ReplayError, match=f"another replay \\(pid {sleeper.pid}\\)"):
            StagedRun(tmp_path / "run").open()
        assert (stage / OWNER_NAME).exists()  # left alone
    finally:
        sleeper.kill()
        sleeper.wait()


def test_an_out_that_is_a_file_is_one_line(bags: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.write_text("not a folder")
    r = run("replay", str(bags["good"]), "--out", str(out), "--max-frames", "2", *FAST)
    assert r.rc == 2 and "exists and is not a folder" in r.err and "Traceback" not in r.err
    assert out.read_text() == "not a folder" and not staging_dir(out).exists()
