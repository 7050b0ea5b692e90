"""One recording config for every command that reads bags (issue 13): the same `recording:`
section from configs/recording/X.yaml (nested or flat), `--set recording=FILE` and
`--set recording.KEY=…`, a hint for the forgotten prefix, and `vilam-viz config recording`."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from tests.cli.inproc import run
from vilam_viz.config import CONFIGS_DIR
from vilam_viz.errors import ConfigError
from vilam_viz.recording.options import (
    RECORDING_PRESET,
    RecordingRoot,
    load_with_recording,
    take_recording,
)
from vilam_viz.vlm.config import VlmConfig

SCAND = CONFIGS_DIR / "recording" / "scand_jackal.yaml"


def test_presets_and_flat_files_read_the_same(tmp_path: Path) -> None:
    nested = load_with_recording(RecordingRoot, SCAND, [], preset=RECORDING_PRESET).recording
    assert nested.topics.command == "/bluetooth_teleop/joy" and nested.camera.fx == 525.0
    flat = tmp_path / "flat.yaml"
    flat.write_text(yaml.safe_dump(yaml.safe_load(SCAND.read_text())["recording"]))
    assert load_with_recording(RecordingRoot, flat, [], preset=RECORDING_PRESET).recording == nested
    # the same file and keys in a command whose config has more sections (annotate's)
    vlm = load_with_recording(VlmConfig, SCAND, ["recording.topics.image=/x"])
    assert vlm.recording.topics.image == "/x" and vlm.recording.joy == nested.joy
    # --set recording=FILE layers a recording file over the command's own config
    vlm = load_with_recording(VlmConfig, None, [f"recording={flat}"])
    assert vlm.recording.topics.odometry == "/jackal_velocity_controller/odom"


def test_forgotten_prefix_gets_a_hint() -> None:
    with pytest.raises(ConfigError) as err:
        load_with_recording(RecordingRoot, None, ["topics.image=/cam"])
    assert "recording.topics.image=" in str(err.value) and "config recording" in str(err.value)
    with pytest.raises(ConfigError, match=r"recording keys are spelled recording\.camera\.fx="):
        take_recording(None, ["camera.fx=500"])
    with pytest.raises(ConfigError, match=r"unknown key 'recording.topics.imag'"):
        load_with_recording(RecordingRoot, None, ["recording.topics.imag=/cam"])


def test_take_recording_for_commands_without_the_section(tmp_path: Path) -> None:
    models = CONFIGS_DIR / "models" / "vanp_small.yaml"
    rec, own, rest = take_recording(models, ["recording.topics.image=/c", "pretrain.epochs=2"])
    assert rec.topics.image == "/c" and own == models and rest == ["pretrain.epochs=2"]
    rec, own, rest = take_recording(SCAND, [])
    assert rec.topics.command == "/bluetooth_teleop/joy" and own is None and rest == []
    mixed = tmp_path / "mixed.yaml"
    mixed.write_text("recording: {topics: {image: /c}}\npretrain: {epochs: 1}\n")
    with pytest.raises(ConfigError, match=r"--set recording=FILE\.yaml"):
        take_recording(mixed, [])


def test_config_recording_prints_what_every_command_reads(cli) -> None:  # type: ignore[no-untyped-def]
    r = cli("config", "recording", "--config", str(SCAND), "--set", "recording.topics.scan=/s")
    assert r.returncode == 0, r.stderr
    data = yaml.safe_load(r.stdout)
    assert data["recording"]["topics"] == {
        **dict.fromkeys(["camera_info", "imu", "goal", "ground_truth"]),
        "image": "/camera/rgb/image_raw/compressed",
        "odometry": "/jackal_velocity_controller/odom",
        "command": "/bluetooth_teleop/joy",
        "scan": "/s",
    }
    bad = run("inspect", "nothing.bag", "--set", "topics.image=/x")  # in-process: a message
    assert bad.rc == 2 and "recording.topics.image=" in bad.err


@pytest.mark.parametrize(
    "command",
    [
        ["inspect"],
        ["replay", "--no-rrd"],
        ["annotate", "--out", "{tmp}/a.jsonl"],
        ["pretrain", "--out", "{tmp}/pt"],
    ],
)
def test_every_bag_reading_command_takes_the_same_spelling(
    tmp_path: Path, command: list[str]
) -> None:
    """In-process (`tests.cli.inproc.run`): the exit code and message are the point, not the
    process; each command has real-subprocess tests elsewhere."""
    from tests.recording.synth import make_frames
    from vilam_viz.recording import write_frames

    bag = write_frames(tmp_path / "run.bag", list(make_frames(3)))
    args = [a.format(tmp=tmp_path) for a in command]
    r = run(args[0], str(bag), *args[1:], "--set", "recording.topics.image=/no/such/topic")
    assert r.rc == 2, r.err
    assert "configured topic for image, '/no/such/topic', is not in the recording" in r.err
    r = run(args[0], str(bag), *args[1:], "--set", "topics.image=/x")
    assert r.rc == 2 and "recording keys are spelled recording.topics.image=" in r.err
