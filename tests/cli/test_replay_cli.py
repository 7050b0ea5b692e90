"""`vilam-viz replay`, `compare` and `export` as a user runs them (subprocess), and their errors
(in-process: the same entry point, one line, exit code 2)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from tests.replay.fixtures import run_cli, short_recording, tiny_config_file
from tests.viz.rrd import rows, verify
from vilam_viz.cli import main

# the tests on `replayed` share one xdist worker, so `make test` builds it once, not once per worker
REPLAY_CLI_REPLAYED = pytest.mark.xdist_group("replay_cli_replayed")


@pytest.fixture(scope="module")
def replayed(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[Path, subprocess.CompletedProcess[str]]:
    base = tmp_path_factory.getbasetemp()
    rec = short_recording(base)
    cfg = tiny_config_file(tmp_path_factory.mktemp("clicfg"))
    out = tmp_path_factory.mktemp("cli") / "run"
    res = run_cli("replay", str(rec), "--config", str(cfg), "--out", str(out), "--max-frames", "15")
    return out, res


@REPLAY_CLI_REPLAYED
@pytest.mark.slow
def test_replay_command(replayed) -> None:  # type: ignore[no-untyped-def]
    out, res = replayed
    assert res.returncode == 0, res.stderr
    assert "replay complete: 15 frames" in res.stdout
    assert f"rerun {out}/replay.rrd" in res.stdout
    assert "frames/s" in res.stderr  # the progress bar's rate
    assert "ORACLE" in res.stderr and "RANDOM" in res.stderr  # what is a stand-in, said
    for name in ("replay.rrd", "metrics.json", "config.yaml", "frames.jsonl", "world.json"):
        assert (out / name).exists(), name
    assert verify(out / "replay.rrd").returncode == 0
    assert rows(out / "replay.rrd", "/camera/image")["frame"] == list(range(15))
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["frames"] == 15 and metrics["vlm_source"] == "oracle"


@REPLAY_CLI_REPLAYED
@pytest.mark.slow
def test_compare_and_export_commands(replayed) -> None:  # type: ignore[no-untyped-def]
    out, _ = replayed
    res = run_cli("compare", str(out), str(out), "--format", "markdown")
    assert res.returncode == 0, res.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    dv = metrics["summary"]["vanp/dv"]["mean"]
    assert "| VANP |" in res.stdout and f"{dv:.3f}" in res.stdout
    assert "vilam_vs_vlm" in res.stdout  # the agreement table
    res = run_cli("export", str(out), "--frames", "0,10", "--set", "formats=[png]")
    assert res.returncode == 0, res.stderr
    written = [Path(line) for line in res.stdout.split()]
    assert {p.name for p in written} == {
        "attention_grid.png",
        "trajectories.png",
        "velocities.png",
        "metrics_table.md",
        "metrics_table.csv",
        "metrics_table.tex",
    }
    assert all(p.exists() for p in written)


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    with pytest.raises(SystemExit) as exc:
        main(args)
    return int(exc.value.code or 0), capsys.readouterr().err


def test_errors_are_one_line_with_exit_code_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, err = _run(["replay", str(tmp_path / "missing.bag"), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and err.strip().count("\n") == 0 and "missing.bag: no such recording" in err
    rc, err = _run(["replay", "x.bag", "--variants", "bogus"], capsys)
    assert rc == 2 and "variant 'bogus' is not defined" in err
    rc, err = _run(["replay", "x.bag", "--vlm", "gpt"], capsys)
    assert rc == 2 and "--vlm 'gpt'" in err
    rc, err = _run(["replay", "x.bag", "--set", "methods.run=[teleport]"], capsys)
    assert rc == 2 and "teleport" in err
    rc, err = _run(["export", str(tmp_path)], capsys)
    assert rc == 2 and "not a replay run directory" in err
    rc, err = _run(["export", str(tmp_path), "--frames", "a,b"], capsys)
    assert rc == 2 and "--frames 'a,b'" in err
    rc, err = _run(["compare", str(tmp_path)], capsys)
    assert rc == 2 and "metrics.json" in err
    assert not (tmp_path / "o").exists()  # nothing written for a bad input


def test_a_corrupt_recording_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "broken.bag"
    bad.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 64)
    rc, err = _run(["replay", str(bad), "--out", str(tmp_path / "o"), "--vlm", "none"], capsys)
    assert rc == 2 and "broken.bag" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()
