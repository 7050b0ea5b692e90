"""`vilam-viz simulate` as a user runs it: a recording, the resolved config beside it, clean errors, the preview.

A recording and the preview are written by real subprocesses; the versioned world and the
bad-input checks call the same entry point in-process (`tests.cli.inproc.run`: its output, one
error line and exit code), sparing a process start-up (~1.3 s of imports) per case."""

from __future__ import annotations

from pathlib import Path

import cv2
import pytest
import yaml

from tests.cli.inproc import run
from vilam_viz.recording import open_recording


def test_simulate_writes_a_recording(cli, tmp_path: Path) -> None:
    out = tmp_path / "s2_t1.mcap"
    res = cli(
        "simulate",
        "--scenario",
        "2",
        "--trial",
        "1",
        "--out",
        str(out),
        "--duration",
        "1",
        "--set",
        "rates.odom_hz=30",
    )
    assert res.returncode == 0, res.stderr
    assert "synthetic" in res.stdout
    with open_recording(out) as rec:
        assert len(list(rec.frames())) == 11
        assert rec.info.topics["/husky_velocity_controller/odom"].count == 31
    resolved = yaml.safe_load((tmp_path / "s2_t1.mcap.scenario.yaml").read_text())
    assert resolved["seed"] == 1 and resolved["synthetic"] is True
    assert resolved["scenario"]["rates"]["odom_hz"] == 30


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--scenario", "9"], "scenario9"),
        (["--scenario", "1", "--format", "tar"], "unknown recording format"),
        (["--scenario", "1", "--set", "lighting.gama=2"], "unknown key"),
        (["--scenario", "1", "--duration", "-1"], "duration"),
        (["--scenario", "1", "--driver", "teleport", "--duration", "1"], "unknown driver"),
        (["--scenario", "1", "--world", "v99"], "scenario1_v99.yaml: no such scenario preset"),
        (["--scenario", "scenario2", "--world", "v2"], "takes a scenario number"),
    ],
)
def test_simulate_errors_are_one_line(tmp_path: Path, args: list[str], needle: str) -> None:
    out = tmp_path / "x.bag"
    res = run("simulate", *args, "--out", str(out))
    assert res.rc == 2
    assert needle in res.err and len(res.err.strip().splitlines()) == 1
    assert "Traceback" not in res.err
    assert not out.exists()


def test_simulate_in_a_versioned_world(tmp_path: Path) -> None:
    """In-process: the world the recording and its resolved config name is the point (the
    recording and preview tests run the command as a subprocess)."""
    out = tmp_path / "s2v2.bag"
    res = run("simulate", "--scenario", "2", "--world", "v2", "--trial", "400", "--out", str(out),
              "--duration", "0.5")  # fmt: skip
    assert res.rc == 0, res.err
    resolved = yaml.safe_load((tmp_path / "s2v2.bag.scenario.yaml").read_text())
    assert resolved["scenario"]["name"] == "scenario2_v2" and resolved["seed"] == 400
    curb = resolved["scenario"]["obstacles"][1]
    assert curb["kind"] == "curb" and curb["length"] == 2.1
    with open_recording(out) as rec:
        assert len(list(rec.frames())) == 6


def test_simulate_needs_an_output(tmp_path: Path) -> None:
    res = run("simulate", "--scenario", "1")
    assert res.rc == 2 and "--out" in res.err
    sheet = tmp_path / "p.png"
    res = run("simulate", "--driver", "dwa_lidar", "--preview", str(sheet))
    assert res.rc == 2 and "--driver applies to a recording" in res.err
    assert not sheet.exists()


@pytest.mark.slow
def test_preview_contact_sheet(cli, tmp_path: Path) -> None:
    sheet = tmp_path / "sheet.png"
    res = cli("simulate", "--preview", str(sheet))
    assert res.returncode == 0, res.stderr
    img = cv2.imread(str(sheet))
    assert img is not None and img.shape == (960, 1280, 3)
    tiles = [img[:480, :640], img[:480, 640:], img[480:, :640], img[480:, 640:]]
    assert all(t[40:].std() > 15 for t in tiles)  # four rendered scenes, not blanks
