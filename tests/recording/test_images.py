"""Real bags' image payloads and cameras (issue 13), in bags written here with rosbags: every
encoding decodes to the expected RGB (or one clear error naming file, topic and time); the colour
camera is the largest colour stream; intrinsics come from CameraInfo, rescaled to the image, and
a bag without CameraInfo is refused unless the configured camera has the image's size."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import qoi

from tests.recording.direct import MS, T0, Msgs, _Out
from vilam_viz.errors import RecordingError
from vilam_viz.recording import RecordingConfig, open_recording
from vilam_viz.recording.options import RecordingRoot, load_with_recording
from vilam_viz.recording.report import format_report, inspect_recording

H, W = 24, 32
CIMG = "sensor_msgs/msg/CompressedImage"
IMG = "sensor_msgs/msg/Image"
CINFO = "sensor_msgs/msg/CameraInfo"


def _scene(h: int = H, w: int = W) -> np.ndarray:
    """An RGB test picture with distinct channels (so a swapped R/B shows)."""
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([(x * 7) % 256, (y * 11) % 256, ((x + y) * 5) % 256], -1).astype(np.uint8)


def _compressed(m: Msgs, t: int, fmt: str, data: bytes) -> Any:
    return m.T[CIMG](
        header=m.header(t, "camera"), format=fmt, data=np.frombuffer(data, np.uint8).copy()
    )


def _raw(m: Msgs, t: int, enc: str, pixels: np.ndarray, big: bool = False) -> Any:
    h, w = pixels.shape[:2]
    if big:
        pixels = pixels.astype(pixels.dtype.newbyteorder(">"))
    data = np.ascontiguousarray(pixels).view(np.uint8).reshape(-1)
    step = data.size // h
    return m.T[IMG](
        header=m.header(t, "camera"),
        height=h,
        width=w,
        encoding=enc,
        is_bigendian=int(big),
        step=step,
        data=data,
    )


def _info(m: Msgs, t: int, w: int, h: int, K: np.ndarray) -> Any:
    msg = m.camera_info(t, K)
    msg.width, msg.height = w, h
    return msg


def _bag(path: Path, topics: dict[str, tuple[str, list[Any]]], ros1: bool = True) -> Path:
    m = Msgs(ros1=ros1)
    with _Out(path, m) as out:
        for topic, (typ, msgs) in topics.items():
            for k, build in enumerate(msgs):
                t = T0 + k * 100 * MS
                out.put(topic, typ, t, build(m, t))
    return path


SMALL = RecordingConfig.model_validate(
    {"camera": {"width": W, "height": H, "fx": 30, "fy": 30, "cx": 16, "cy": 12}}
)


def _first_rgb(path: Path, cfg: RecordingConfig = SMALL) -> np.ndarray:
    with open_recording(path, cfg) as rec:
        return next(iter(rec.frames())).image.rgb()


# -- encodings -------------------------------------------------------------------------------


def test_compressed_encodings_decode(tmp_path: Path) -> None:
    rgb = _scene()
    bgr = np.ascontiguousarray(rgb[:, :, ::-1])
    png = cv2.imencode(".png", bgr)[1].tobytes()
    cases = {
        "png": ("bgr8; png compressed bgr8", png),
        "qoi": ("qoi; rgb8", qoi.encode(np.ascontiguousarray(rgb))),
        "qoi_rgba": ("qoi; rgba8", qoi.encode(np.dstack([rgb, np.full((H, W), 255, np.uint8)]))),
    }
    for name, (fmt, data) in cases.items():
        path = _bag(
            tmp_path / f"{name}.bag",
            {
                "/cam/image/compressed": (
                    CIMG,
                    [lambda m, t, f=fmt, d=data: _compressed(m, t, f, d)],
                )
            },
        )
        assert np.array_equal(_first_rgb(path), rgb), name  # lossless: exact pixels
    jpg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()
    path = _bag(
        tmp_path / "j.bag", {"/cam/c": (CIMG, [lambda m, t: _compressed(m, t, "jpeg", jpg)])}
    )
    assert np.abs(_first_rgb(path).astype(int) - rgb).mean() < 6  # lossy, but not channel-swapped


def test_raw_encodings_decode(tmp_path: Path) -> None:
    rgb = _scene()
    grey = rgb[:, :, 0]
    alpha = np.full((H, W, 1), 7, np.uint8)
    depth = (np.arange(H * W, dtype=np.uint16).reshape(H, W) * 40 + 1000).astype(np.uint16)
    cases: dict[str, tuple[np.ndarray, np.ndarray, bool]] = {
        "rgb8": (rgb, rgb, False),
        "bgr8": (rgb[:, :, ::-1], rgb, False),
        "rgba8": (np.dstack([rgb, alpha]), rgb, False),
        "bgra8": (np.dstack([rgb[:, :, ::-1], alpha]), rgb, False),
        "mono8": (grey, np.dstack([grey] * 3), False),
    }
    for enc, (pixels, want, big) in cases.items():
        path = _bag(
            tmp_path / f"{enc}.bag",
            {"/cam/image_raw": (IMG, [lambda m, t, e=enc, p=pixels, b=big: _raw(m, t, e, p, b)])},
        )
        cfg = SMALL.model_copy(
            update={"topics": SMALL.topics.model_copy(update={"image": "/cam/image_raw"})}
        )
        assert np.array_equal(_first_rgb(path, cfg), want), enc
    # 16-bit (little and big endian) is stretched for display: monotonic, full range, grey
    for enc, big in (("mono16", False), ("16UC1", True)):
        path = _bag(
            tmp_path / f"{enc}.bag",
            {"/d": (IMG, [lambda m, t, e=enc, b=big: _raw(m, t, e, depth, b)])},
        )
        cfg = SMALL.model_copy(update={"topics": SMALL.topics.model_copy(update={"image": "/d"})})
        out = _first_rgb(path, cfg)
        assert out.shape == (H, W, 3) and np.array_equal(out[..., 0], out[..., 1])
        flat = out[..., 0].reshape(-1).astype(int)
        assert flat[0] < 10 and flat[-1] > 245 and (np.diff(flat) >= 0).all(), enc
    # Bayer: an RGGB mosaic of a flat colour demosaics back to that colour
    mosaic = np.zeros((H, W), np.uint8)
    mosaic[0::2, 0::2], mosaic[0::2, 1::2], mosaic[1::2, 0::2], mosaic[1::2, 1::2] = (
        200,
        100,
        100,
        30,
    )
    path = _bag(
        tmp_path / "bayer.bag",
        {"/cam/image_raw": (IMG, [lambda m, t: _raw(m, t, "bayer_rggb8", mosaic)])},
    )
    out = _first_rgb(path)
    assert tuple(out[H // 2, W // 2]) == (200, 100, 30)


def test_unsupported_and_broken_images_fail_in_one_line(tmp_path: Path) -> None:
    path = _bag(
        tmp_path / "yuv.bag",
        {"/cam/image_raw": (IMG, [lambda m, t: _raw(m, t, "nv21", np.zeros((H, W), np.uint8))])},
    )
    with open_recording(path, SMALL) as rec:
        assert "unsupported encoding 'nv21'" in rec.info.rejected["/cam/image_raw"]
    cfg = RecordingConfig.model_validate(
        {**SMALL.model_dump(), "topics": {"image": "/cam/image_raw"}}
    )
    with open_recording(path, cfg) as rec, pytest.raises(RecordingError) as err:
        list(rec.frames())
    text = str(err.value)
    assert text.startswith(
        f"{path} /cam/image_raw at log time {T0}: unsupported Image encoding 'nv21'"
    )
    assert "\n" not in text
    # an h264 CompressedImage: refused by name, in one line
    path = _bag(
        tmp_path / "h264.bag",
        {"/cam/c": (CIMG, [lambda m, t: _compressed(m, t, "h264", b"\0\0\0\1gB")])},
    )
    with (
        open_recording(
            path,
            cfg.model_copy(update={"topics": cfg.topics.model_copy(update={"image": "/cam/c"})}),
        ) as rec,
        pytest.raises(
            RecordingError,
            match=r"/cam/c at log time \d+: unsupported CompressedImage format 'h264'",
        ),
    ):
        list(rec.frames())
    # a JPEG cut in half: the stream's error names the file, topic and time when decoded
    jpg = cv2.imencode(".jpg", _scene())[1].tobytes()
    good = lambda m, t: _compressed(m, t, "jpeg", jpg)  # noqa: E731
    bad = lambda m, t: _compressed(m, t, "jpeg", jpg[:4] + b"\0" * 40)  # noqa: E731
    path = _bag(tmp_path / "cut.bag", {"/cam/c": (CIMG, [good, bad, good])})
    with open_recording(path, SMALL) as rec:
        frames = list(rec.frames())
        with pytest.raises(
            RecordingError,
            match=rf"cut\.bag /cam/c at log time {T0 + 100 * MS}: cannot decode jpeg",
        ):
            frames[1].image.rgb()
        report = inspect_recording(
            rec, do_verify=True
        )  # --verify decodes pixels, not only messages
    assert report.verify_ok is False and report.images is not None
    assert report.images.decoded == 2 and report.images.of == 3
    assert any("cannot decode jpeg" in p for p in report.problems)


def test_qoi_bag_verifies_and_streams(tmp_path: Path) -> None:
    """The case from the issue: `format: "qoi; rgb8"` passed --verify but failed in replay."""
    rgb = _scene()
    data = qoi.encode(np.ascontiguousarray(rgb))
    path = _bag(
        tmp_path / "q",
        {
            "/camera/color/image_raw/compressed": (
                CIMG,
                [lambda m, t: _compressed(m, t, "qoi; rgb8", data)] * 3,
            )
        },
        ros1=False,
    )
    with open_recording(path, SMALL) as rec:
        report = inspect_recording(rec, do_verify=True)
        assert report.verify_ok, report.problems
        assert report.images is not None and report.images.decoded == 3
        assert rec.info.images["/camera/color/image_raw/compressed"].kind == "qoi"
        assert all(np.array_equal(f.image.rgb(), rgb) for f in rec.frames())
    text = format_report(report)
    assert f"image:     {W}×{H}, qoi (qoi; rgb8)" in text


# -- which topic is the colour camera --------------------------------------------------------


def test_largest_colour_stream_wins_and_says_why(tmp_path: Path) -> None:
    tiny = cv2.imencode(".png", np.full((2, 2, 3), 90, np.uint8))[1].tobytes()
    real = cv2.imencode(".jpg", _scene(240, 360))[1].tobytes()
    path = _bag(
        tmp_path / "two.bag",
        {
            "/camera/color/image_raw/compressed": (
                CIMG,
                [lambda m, t: _compressed(m, t, "png", tiny)] * 4,
            ),
            "/usb_cam/image/compressed": (
                CIMG,
                [lambda m, t: _compressed(m, t, "rgb8; jpeg compressed bgr8", real)] * 2,
            ),
        },
    )
    with open_recording(path) as rec:
        image = rec.info.roles["image"]
        assert image.topic == "/usb_cam/image/compressed"  # 360×240 beats a better name at 2×2
        assert image.reason.startswith("largest colour stream (360×240 jpeg")
        assert "/camera/color/image_raw/compressed (2×2)" in image.reason
        probe = rec.info.images["/camera/color/image_raw/compressed"]
        assert (probe.width, probe.height, probe.kind) == (2, 2, "png")


# -- the camera -----------------------------------------------------------------------------


def test_camera_from_camera_info_rescaled_to_the_image(tmp_path: Path) -> None:
    K = np.array([60.0, 0, 31.5, 0, 60.0, 23.5, 0, 0, 1])  # calibrated at 64×48
    jpg = cv2.imencode(".jpg", _scene())[1].tobytes()  # recorded at 32×24
    path = _bag(
        tmp_path / "ci.bag",
        {
            "/cam/image/compressed": (CIMG, [lambda m, t: _compressed(m, t, "jpeg", jpg)] * 3),
            "/cam/camera_info": (CINFO, [lambda m, t: _info(m, t, 64, 48, K)] * 3),
        },
    )
    with open_recording(path) as rec:  # default config: a 640×480 camera, never used here
        cam = rec.info.camera
        assert cam is not None and cam.source == "camera_info" and cam.info_size == (64, 48)
        assert "rescaled to the 32×24 image" in cam.text
        frames = list(rec.frames())
    fc = frames[0].camera
    assert fc is not None and (fc.width, fc.height) == (W, H)
    assert fc.K[0, 0] == pytest.approx(30.0) and fc.K[1, 1] == pytest.approx(30.0)
    assert fc.K[0, 2] == pytest.approx(15.5) and fc.K[1, 2] == pytest.approx(11.5)
    # same size: CameraInfo's K as it is
    jpg64 = cv2.imencode(".jpg", _scene(48, 64))[1].tobytes()
    path = _bag(
        tmp_path / "same.bag",
        {
            "/cam/image/compressed": (CIMG, [lambda m, t: _compressed(m, t, "jpeg", jpg64)]),
            "/cam/camera_info": (CINFO, [lambda m, t: _info(m, t, 64, 48, K)]),
        },
    )
    with open_recording(path) as rec:
        f = next(iter(rec.frames()))
    assert f.camera is not None and np.allclose(f.camera.K.reshape(-1), K)


def test_no_camera_info_is_refused_unless_the_sizes_match(tmp_path: Path) -> None:
    jpg = cv2.imencode(".jpg", _scene(800, 848))[1].tobytes()  # a T265-sized stream
    path = _bag(
        tmp_path / "fish.bag",
        {"/cam/image/compressed": (CIMG, [lambda m, t: _compressed(m, t, "jpeg", jpg)])},
    )
    with open_recording(path) as rec:
        assert rec.info.camera is not None and rec.info.camera.source == "none"
        text = format_report(inspect_recording(rec))
        assert "camera:    CameraInfo absent; no CameraInfo" in text and "848×800" in text
        with pytest.raises(RecordingError) as err:
            rec.frames()
    msg = str(err.value)
    assert msg.startswith(
        f"{path}: no CameraInfo for /cam/image/compressed and its image is 848×800"
    )
    assert "--set recording.camera.width=848" in msg and "--set recording.camera=FILE.yaml" in msg
    assert "\n" not in msg
    # a camera YAML passed as the camera: accepted because its size is the image's
    cam_yaml = tmp_path / "fisheye.yaml"
    cam_yaml.write_text(
        "width: 848\nheight: 800\nfx: 286.0\nfy: 286.0\ncx: 424.0\ncy: 400.0\nz: 0.5\n"
    )
    root = load_with_recording(RecordingRoot, None, [f"recording.camera={cam_yaml}"])
    assert root.recording.camera.fx == 286.0 and root.recording.camera.z == 0.5
    with open_recording(path, root.recording) as rec:
        assert rec.info.camera is not None and rec.info.camera.source == "config"
        f = next(iter(rec.frames()))
    assert f.camera is not None and f.camera.width == 848 and f.camera.K[0, 0] == 286.0
    # pretraining needs no geometry: require_camera off gives frames without a camera
    loose = RecordingConfig(require_camera=False)
    with open_recording(path, loose) as rec:
        assert next(iter(rec.frames())).camera is None


def test_real_t265_fisheye_needs_its_own_camera(realbags: Path) -> None:
    """The issue's case on the real T265 bag: 848×800 mono8 without CameraInfo. Chosen by hand,
    it is refused (never drawn with the 640×480 preset), and reads once its camera is given."""
    bag = realbags / "kapture/samples/t265/trimmed_locoffice.bag"
    with open_recording(bag) as rec, pytest.raises(RecordingError) as err:
        rec.frames()
    assert "--set recording.topics.image=TOPIC" in str(err.value)  # how to use it anyway
    forced = {"topics": {"image": "/camera/fisheye1/image_raw"}}
    with open_recording(bag, RecordingConfig.model_validate(forced)) as rec:
        probe = rec.info.images["/camera/fisheye1/image_raw"]
        assert (probe.width, probe.height, probe.encoding, probe.colour) == (
            848,
            800,
            "mono8",
            False,
        )
        with pytest.raises(
            RecordingError, match=r"its image is 848×800, not the configured camera's 640×480"
        ):
            rec.frames()
    cam = {"width": 848, "height": 800, "fx": 286.0, "fy": 286.0, "cx": 424.0, "cy": 400.0}
    with open_recording(bag, RecordingConfig.model_validate({**forced, "camera": cam})) as rec:
        frames = list(rec.frames())
    assert len(frames) == 3 and frames[0].image.rgb().shape == (800, 848, 3)
    assert frames[0].camera is not None and frames[0].camera.width == 848


def test_the_only_top_level_camera_info_is_the_cameras(tmp_path: Path) -> None:
    """SCAND Spot style: `/image_raw/compressed` with a bare `/camera_info` (no shared prefix)."""
    K = np.array([30.0, 0, 16, 0, 30.0, 12, 0, 0, 1])
    jpg = cv2.imencode(".jpg", _scene())[1].tobytes()
    path = _bag(
        tmp_path / "spot.bag",
        {
            "/image_raw/compressed": (CIMG, [lambda m, t: _compressed(m, t, "jpeg", jpg)]),
            "/camera_info": (CINFO, [lambda m, t: _info(m, t, W, H, K)]),
        },
    )
    with open_recording(path) as rec:
        assert rec.info.roles["camera_info"].topic == "/camera_info"
        assert rec.info.camera is not None and rec.info.camera.source == "camera_info"
    # with a second CameraInfo elsewhere, a top-level one is no longer assumed to be this camera
    path = _bag(
        tmp_path / "two.bag",
        {
            "/image_raw/compressed": (CIMG, [lambda m, t: _compressed(m, t, "jpeg", jpg)]),
            "/camera_info": (CINFO, [lambda m, t: _info(m, t, W, H, K)]),
            "/depth/camera_info": (CINFO, [lambda m, t: _info(m, t, W, H, K)]),
        },
    )
    with open_recording(path) as rec:
        assert "camera_info" not in rec.info.roles
