"""`vilam-viz annotate` on real recordings written by the recording writer: the oracle, the
real client against a loopback server, SIGKILL halfway and resume, and bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import pytest

from vilam_viz.recording import open_recording, write_frames
from vilam_viz.recording.frame import Frame
from vilam_viz.vlm.cache import AnnotationStore
from vilam_viz.vlm.loopback import ChatServer

ROOT = Path(__file__).resolve().parents[2]
KEY = "sk-loopback-SECRET-kill-test-987654"


def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "vilam_viz", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, **(env or {})},
    )


def _main(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """Run the CLI entry point in-process (for quick error-path checks): (rc, stdout, stderr)."""
    from vilam_viz.cli import main

    with pytest.raises(SystemExit) as info:
        main(list(args))
    out, err = capsys.readouterr()
    return int(info.value.code or 0), out, err


def _lines(path: Path) -> list[dict[str, object]]:
    return [json.loads(x) for x in path.read_bytes().splitlines()]


@pytest.fixture
def bag(tmp_path: Path, frames: Callable[..., list[Frame]]) -> Path:
    return write_frames(tmp_path / "run.bag", frames(30, dt_s=0.1), "ros1")


def test_oracle_annotates_a_recording_and_resumes(
    bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Both runs in-process: what is annotated, cached and said is the point, not the process
    (the kill/resume test below runs `vilam-viz annotate` as a subprocess)."""
    out = tmp_path / "ann.jsonl"
    rc, stdout, err = _main(capsys, "annotate", str(bag), "--out", str(out), "--every", "0.25s")
    assert rc == 0, err
    assert "oracle" in stdout and "not a VLM" in stdout
    lines = _lines(out)
    with open_recording(bag) as rec:
        rid = rec.info.recording_id
        stamps = [f.stamp_ns for f in rec.frames()]
    t0 = stamps[0]
    expected = sorted(
        {
            min(s for s in stamps if (s - t0) // 250_000_000 == b)
            for b in {(s - t0) // 250_000_000 for s in stamps}
        }
    )
    assert [x["stamp_ns"] for x in lines] == expected
    assert all(x["ok"] and x["model"] == "oracle-gt-v1" and x["source"] == "oracle" for x in lines)
    assert all(x["recording_id"] == rid for x in lines)
    assert (tmp_path / "ann.config.yaml").exists()
    before = out.read_bytes()
    rc, stdout, err = _main(capsys, "annotate", str(bag), "--out", str(out), "--every", "250ms")
    assert rc == 0, err
    assert f"0 annotated, 0 failed (0 failed attempts), {len(expected)} already cached" in stdout
    assert out.read_bytes() == before
    # the API: the annotation held at a time between two annotated frames, with its age
    held = AnnotationStore.load(out).lookup(rid, expected[1] + 10_000_000)
    assert held is not None and held.annotation.stamp_ns == expected[1]
    assert held.age_ns == 10_000_000


def test_kill_halfway_then_resume_annotates_each_frame_once(
    tmp_path: Path, frames: Callable[..., list[Frame]]
) -> None:
    bag = write_frames(tmp_path / "run.bag", frames(60, dt_s=0.1), "ros1")
    out = tmp_path / "ann.jsonl"
    args = ["annotate", str(bag), "--out", str(out), "--every", "0.1s", "--vlm", "openai"]
    with ChatServer(delay_s=0.05) as srv:
        sets = [
            "--set",
            f"openai.base_url={srv.url}",
            "--set",
            "openai.model=loopback-vlm",
            "--set",
            "openai.concurrency=4",
        ]
        proc = _cli(*args, *sets, env={"OPENAI_API_KEY": KEY})
        deadline = time.monotonic() + 60
        while srv.count < 24 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert proc.poll() is None, proc.communicate()
        os.kill(proc.pid, signal.SIGKILL)
        out1, err1 = proc.communicate()
        assert proc.returncode == -signal.SIGKILL
        first = _lines(out)  # only complete lines, whatever instant the kill hit
        assert out.read_bytes().endswith(b"\n")
        assert 0 < len(first) < 60
        asked_before = srv.count
        # a kill can also land mid-write on other filesystems: simulate a torn last line
        with out.open("ab") as fh:
            fh.write(b'{"schema":1,"recording_id":"x","stamp')
        proc = _cli(*args, *sets, env={"OPENAI_API_KEY": KEY})
        out2, err2 = proc.communicate(timeout=120)
        assert proc.returncode == 0, err2
    lines = _lines(out)
    counts = Counter(x["stamp_ns"] for x in lines if x["ok"])
    assert len(counts) == 60 and set(counts.values()) == {1}  # every frame exactly once
    assert len(lines) == 60  # nothing re-asked, no duplicate, the torn line gone
    assert srv.count - asked_before == 60 - len(first)
    assert f"{len(first)} already cached" in out2
    for f in tmp_path.rglob("*"):
        if f.is_file():
            assert KEY.encode() not in f.read_bytes(), f
    for text in (out1, err1, out2, err2):
        assert KEY not in text


def test_oracle_refuses_a_recording_without_ground_truth(
    tmp_path: Path, frames: Callable[..., list[Frame]], capsys: pytest.CaptureFixture[str]
) -> None:
    bag = write_frames(
        tmp_path / "real.bag", [replace(f, ground_truth=None) for f in frames(5)], "ros1"
    )
    rc, _, err = _main(capsys, "annotate", str(bag), "--out", str(tmp_path / "a.jsonl"))
    assert rc == 2
    assert err.count("\n") == 1 and "no ground-truth topic" in err
    assert str(bag) in err and "--vlm openai" in err


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--every", "soon"], "--every 'soon'"),
        (["--vlm", "gpt"], "--vlm 'gpt'"),
        (["--set", "frontiers.far=0.5"], "far (0.5) must be greater than near"),
    ],
)
def test_bad_options_are_one_line_errors(
    bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    rc, _, err = _main(capsys, "annotate", str(bag), "--out", str(tmp_path / "a.jsonl"), *extra)
    assert rc == 2 and message in err and err.count("\n") == 1, err
    assert not (tmp_path / "a.jsonl").exists()


def test_openai_without_a_key_says_which_variable(
    bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)  # the preset's api.openai.com
    args = ["annotate", str(bag), "--vlm", "openai", "--out", str(tmp_path / "a.jsonl")]
    rc, _, err = _main(capsys, *args)
    assert rc == 2 and "set the OPENAI_API_KEY environment variable" in err
    assert err.count("\n") == 1 and not (tmp_path / "a.jsonl").exists()


def test_oracle_on_a_generated_crossing_ranks_the_entered_frontier_highest(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Scenario 1: a person crosses the path from the left. From the simulation's actual future
    (not the oracle's constant-velocity guess), find when the person first steps into a frontier;
    one second before, the oracle must already rank that frontier highest."""
    import numpy as np

    from vilam_viz.sim import generate_recording
    from vilam_viz.vlm.config import VlmConfig
    from vilam_viz.vlm.frontiers import FRONTIER_NAMES, frontiers
    from vilam_viz.vlm.people_oracle import people_in_robot_frame

    bag = generate_recording(1, 0, tmp_path / "s1.bag", duration_s=10.0)
    out = tmp_path / "ann.jsonl"
    rc, _, err = _main(capsys, "annotate", str(bag), "--out", str(out), "--every", "0.1s")
    assert rc == 0, err
    with open_recording(bag) as rec:
        gts = [(f.stamp_ns, f.ground_truth) for f in rec.frames() if f.ground_truth is not None]
        rid = rec.info.recording_id
    rects = frontiers(VlmConfig().frontiers)
    entered: tuple[int, str] | None = None
    for t, gt in gts:
        pos, _, rad = people_in_robot_frame(gt)
        for f in rects:  # disc touches the rectangle
            dx = np.maximum(np.maximum(f.x0 - pos[:, 0], pos[:, 0] - f.x1), 0)
            dy = np.maximum(np.maximum(f.y0 - pos[:, 1], pos[:, 1] - f.y1), 0)
            if np.any(np.hypot(dx, dy) <= rad):
                entered = (t, f.name)
                break
        if entered:
            break
    assert entered is not None, "the person never reached a frontier in 10 s"
    t_in, name = entered
    held = AnnotationStore.load(out).lookup(rid, t_in - 1_000_000_000, model="oracle-gt-v1")
    assert held is not None and held.age_ns < 150_000_000
    scores = held.annotation.scores
    assert scores is not None
    best = FRONTIER_NAMES[int(np.argmax(scores))]
    assert best == name and max(scores) > 0.3, (entered, scores)
