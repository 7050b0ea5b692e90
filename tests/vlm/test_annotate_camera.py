"""`vilam-viz annotate` states its camera (the replay's inputs statement), refuses frontier regions
outside the image unless the camera is given, writes nothing when it refuses, and `--preview DIR`
writes the marked images the VLM would receive; on the real Spot bag and the synthetic sample."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.config import PROJECT_ROOT
from vilam_viz.recording import open_recording, write_frames
from vilam_viz.recording.frame import Frame
from vilam_viz.vlm.config import FrontierConfig
from vilam_viz.vlm.frontiers import frontier_masks
from vilam_viz.vlm.loopback import ChatServer

SAMPLE = PROJECT_ROOT / "recordings" / "sample" / "scenario2_seed0.bag"
SPOT = Path("cv_image_transport/test/data/compressed.bag")


def _annotate(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    from vilam_viz.cli import main

    with pytest.raises(SystemExit) as info:
        main(["annotate", *args])
    out, err = capsys.readouterr()
    return int(info.value.code or 0), out, " ".join(err.split())  # unwrap console lines


def _tint(jpeg: Path, rec: Path) -> dict[str, np.ndarray]:
    """Per frontier and outside: the mean colour shift (RGB) of the preview against the
    recording's own image at that stamp."""
    stamp = int(jpeg.stem.rsplit("-", 1)[1])
    with open_recording(rec) as r:
        frame = next(f for f in r.frames() if f.stamp_ns == stamp)
        camera = r.info.camera.model if r.info.camera is not None else None
    assert camera is not None
    raw = frame.image.rgb().astype(np.float64)
    shown = cv2.cvtColor(cv2.imread(str(jpeg)), cv2.COLOR_BGR2RGB).astype(np.float64)
    assert shown.shape == raw.shape
    masks = frontier_masks(camera, FrontierConfig())
    # away from the outlines and labels: the tinted inside and the untouched outside
    kernel = np.ones((9, 9), np.uint8)
    inner = [cv2.erode(m.astype(np.uint8), kernel).astype(bool) for m in masks]
    outside = ~cv2.dilate(masks.any(0).astype(np.uint8), kernel).astype(bool)
    diff = shown - raw
    out = {n: diff[m].mean(0) for n, m in zip(("left", "center", "right"), inner, strict=True)}
    out["outside"] = np.abs(diff[outside]).mean(0)
    return out


def test_the_spot_bag_states_its_assumed_camera_and_previews_what_the_vlm_gets(
    realbags: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    """Spot's hand camera (no CameraInfo, looking at the floor): the regions are drawn for the
    assumed Husky mount, and annotate says so with what it costs; --preview asks nothing (no
    key, no endpoint) and writes the one frame's marked JPEG."""
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    bag = realbags / SPOT
    rc, out, err = _annotate(capsys, str(bag), "--vlm", "openai", "--preview", str(tmp_path / "p"))
    assert rc == 0, err
    assert "inputs: image: found /spot/camera/hand_color/image/cv (640×480 jpeg)" in err
    assert "inputs: camera: assumed recording.camera (no CameraInfo" in err
    assert "intrinsics assumed" in err
    assert (
        "inputs: frontiers: assumed recording.camera (1.5-5 m ahead, for a camera 0.60 m high, "
        "pitched 0.15 rad down, 0.35 m ahead of the robot origin; the regions cover left 9.6 %, "
        "center 27.8 %, right 9.5 % of the image): the mount is not in the recording" in err
    )
    jpegs = sorted((tmp_path / "p").glob("*.jpg"))
    assert len(jpegs) == 1 and jpegs[0].name.startswith("compressed-")
    assert "preview: 1 marked images" in out
    shift = _tint(jpegs[0], bag)
    # each region is tinted toward its colour (red, green, blue); outside only JPEG noise
    assert shift["left"][0] > 5 and shift["left"][0] > shift["left"][1] + 5
    assert shift["center"][1] > 5 and shift["center"][1] > shift["center"][0] + 5
    assert shift["right"][2] > 5 and shift["right"][2] > shift["right"][0] + 5
    assert shift["outside"].max() < 4
    assert not (tmp_path / "annotations.jsonl").exists()


def test_a_given_mount_that_looks_at_the_floor_is_warned_not_refused(
    realbags: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    """The hand camera as it is (pitched 1.2 rad down, 0.8 m high): 1.5-5 m ahead is out of
    the picture. Given by the user, annotating goes on and says so."""
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with ChatServer() as srv:
        monkeypatch.setenv("OPENAI_BASE_URL", srv.url)
        rc, _, err = _annotate(
            capsys,
            str(realbags / SPOT),
            "--vlm",
            "openai",
            "--out",
            str(tmp_path / "a.jsonl"),
            "--set",
            "recording.camera.pitch=1.2",
            "--set",
            "recording.camera.z=0.8",
        )
        assert rc == 0, err
        assert srv.count == 1
    assert "inputs: frontiers: given recording.camera" in err and "0.80 m high" in err
    assert "with the camera you gave, the frontier regions are (nearly) outside the image" in err
    assert (tmp_path / "a.jsonl").is_file() and (tmp_path / "a.config.yaml").is_file()


def test_the_sample_states_its_camerainfo_and_previews_each_frame_on_the_grid(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, out, err = _annotate(capsys, str(SAMPLE), "--every", "5s", "--preview", str(tmp_path / "p"))
    assert rc == 0, err
    assert "inputs: camera: found /camera/color/camera_info (from CameraInfo" in err
    assert "inputs: ground_truth: found /vilam/ground_truth (synthetic recording)" in err
    assert "inputs: frontiers: assumed recording.camera (1.5-5 m ahead" in err
    jpegs = sorted((tmp_path / "p").glob("scenario2_seed0-*.jpg"))
    assert len(jpegs) == 4  # 0, 5, 10 and 15 s (151 frames, 0 to 15.0 s)
    assert "preview: 4 marked images" in out and str(tmp_path / "p") in out
    shift = _tint(jpegs[1], SAMPLE)
    assert shift["center"][1] > shift["center"][0] + 5 and shift["left"][0] > 5
    assert shift["outside"].max() < 4
    assert not list(tmp_path.glob("*.jsonl")) and not list(tmp_path.glob("*.config.yaml"))


@pytest.fixture
def telephoto_bag(tmp_path: Path, frames: Callable[..., list[Frame]]) -> Path:
    """A recording whose CameraInfo is a narrow lens (fx 2000 at 640 px): the side frontiers
    fall almost entirely outside its image with the default mount."""
    cam = CameraModel.from_config(CameraConfig(fx=2000.0, fy=2000.0)).scaled(160, 120)
    return write_frames(tmp_path / "tele.bag", [replace(f, camera=cam) for f in frames(5)], "ros1")


def test_regions_outside_the_image_are_refused_unless_the_camera_is_given(
    telephoto_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "ann" / "a.jsonl"
    rc, _, err = _annotate(capsys, str(telephoto_bag), "--out", str(out))
    assert rc == 2, err
    last = err.split("vilam-viz: error: ")[-1]
    assert last.startswith(f"{telephoto_bag}: the frontier regions fall outside the image")
    assert "left and right cover less than 1 % of the image" in last
    assert "--set recording.camera=FILE" in last and "--preview DIR" in last
    assert not out.parent.exists() or not os.listdir(out.parent)  # nothing written
    # the same camera, given: annotated (the oracle), with the warning
    rc, _, err = _annotate(
        capsys, str(telephoto_bag), "--out", str(out), "--set", "recording.camera.fx=2000"
    )
    assert rc == 0, err
    assert "with the camera you gave" in err and out.is_file()


def test_a_refused_oracle_run_leaves_no_file(
    realbags: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The oracle on a real bag (no ground truth) is refused: no cache, no config beside it."""
    out = tmp_path / "spot.jsonl"
    rc, _, err = _annotate(capsys, str(realbags / SPOT), "--out", str(out))
    assert rc == 2 and "no ground-truth topic" in err
    assert os.listdir(tmp_path) == []


def test_an_endpoint_refused_at_the_first_request_leaves_no_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setenv("OPENAI_BASE_URL", f"http://127.0.0.1:{port}/v1")
    rc, _, err = _annotate(
        capsys, str(SAMPLE), "--vlm", "openai", "--every", "5s", "--out", str(tmp_path / "a.jsonl")
    )
    assert rc == 2 and "connection refused" in err
    assert os.listdir(tmp_path) == []
