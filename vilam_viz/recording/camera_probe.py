"""What a recording's first messages say about its camera: each image topic's size, encoding and
colour, and where the intrinsics come from."""

# What the first messages of a recording say about its camera: each image topic's size, encoding and
# colour, and where the intrinsics come from (CameraInfo, rescaled to the image when the sizes
# differ; else the configured camera only when its size is the image's; else a refusal that says how
# to pass one). Never a silent wrong camera.

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import vilam_viz.recording.convert as convert
import vilam_viz.recording.images as images
from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.errors import RecordingError
from vilam_viz.recording.images import ImageProbe
from vilam_viz.recording.roles import RoleChoice
from vilam_viz.recording.topics import COMPRESSED_IMAGE


def probe_image(topic: str, msgtype: str, msg: Any, origin: str) -> ImageProbe:
    """Size, encoding and colour of one image message (decodes a compressed one once)."""
    if msgtype == COMPRESSED_IMAGE:
        fmt = str(msg.format)
        data = msg.data.tobytes() if hasattr(msg.data, "tobytes") else bytes(msg.data)
        try:
            kind, offset = images.compressed_kind(fmt, data, origin)
        except RecordingError as err:
            return ImageProbe(topic, msgtype, fmt, None, 0, 0, False, _tail(err, origin))
        grey = images.compressed_declared_grey(fmt)
        size = images.compressed_size(data, kind, offset)
        if size is None:
            try:
                px = images.decode_compressed(data, kind, origin, offset)
            except RecordingError as err:
                return ImageProbe(topic, msgtype, fmt, kind, 0, 0, False, _tail(err, origin))
            h, w = px.shape[:2]
            channels = 3  # decoded to RGB: trust the format string for grey
        else:
            w, h, channels = size
        if grey:
            return ImageProbe(topic, msgtype, fmt, kind, w, h, False, f"not colour ({grey})")
        if channels < 3:
            return ImageProbe(topic, msgtype, fmt, kind, w, h, False, f"grey content ({fmt})")
        return ImageProbe(topic, msgtype, fmt, kind, w, h, True)
    enc = str(msg.encoding)
    w, h = int(msg.width), int(msg.height)
    low = enc.lower()
    if low not in images.SUPPORTED_ENCODINGS:
        return ImageProbe(topic, msgtype, enc, None, w, h, False, f"unsupported encoding {enc!r}")
    if low not in images.COLOUR_ENCODINGS:
        return ImageProbe(topic, msgtype, enc, "raw", w, h, False, f"not colour ({enc})")
    return ImageProbe(topic, msgtype, enc, "raw", w, h, True)


def _tail(err: BaseException, origin: str) -> str:
    text = str(err)
    return text[len(origin) + 2 :] if origin and text.startswith(origin) else text


@dataclass(frozen=True)
class CameraChoice:
    """Intrinsics for the colour camera, where they came from, and what is wrong (if anything)."""

    source: str  # "camera_info", "config", or "none" (frames() refuses)
    text: str  # one line for people: where the intrinsics come from
    model: CameraModel | None
    refusal: str = ""  # the one-line RecordingError frames() raises when source is "none"
    problems: list[str] = field(default_factory=list)
    info_size: tuple[int, int] | None = None  # CameraInfo's own width, height

    def to_dict(self) -> dict[str, Any]:
        """The choice as JSON-ready values."""
        m = self.model
        return {
            "source": self.source,
            "text": self.text,
            "width": None if m is None else m.width,
            "height": None if m is None else m.height,
            "K": None if m is None else [round(float(x), 6) for x in m.K.reshape(-1)],
            "camera_info_size": None if self.info_size is None else list(self.info_size),
        }


def camera_for_image(cam: CameraModel, width: int, height: int) -> CameraModel:
    """`cam` at the image's size (CameraInfo calibrated at another resolution)."""
    if (cam.width, cam.height) == (width, height) or width <= 0 or height <= 0:
        return cam
    return cam.scaled(width, height)


def choose_camera(
    source: str,
    probe: ImageProbe | None,
    info_role: RoleChoice | None,
    info_msgs: Sequence[Any],
    cfg: CameraConfig,
) -> CameraChoice:
    """The camera for the chosen image topic (see the module docstring for the rules)."""
    img_size = (probe.width, probe.height) if probe is not None and probe.width else None
    size_txt = f"{img_size[0]}×{img_size[1]}" if img_size else "of unknown size"
    uncalibrated = False
    if info_role is not None:
        model = None
        for msg in info_msgs:
            model = convert.camera_info(msg, cfg)
            if model is not None:
                break
        if model is not None:
            info_size = (model.width, model.height)
            problems: list[str] = []
            text = f"from CameraInfo {info_role.topic} ({model.width}×{model.height})"
            if img_size is not None and img_size != info_size:
                ax, ay = img_size[0] / model.width, img_size[1] / model.height
                model = camera_for_image(model, *img_size)
                text += f", rescaled to the {size_txt} image"
                if abs(ax - ay) > 0.01 * max(ax, ay):
                    problems.append(
                        f"{info_role.topic}: CameraInfo is {info_size[0]}×{info_size[1]} but the "
                        f"image is {size_txt} (a different aspect ratio): intrinsics rescaled per "
                        "axis; check that the CameraInfo belongs to this image"
                    )
            return CameraChoice("camera_info", text, model, "", problems, info_size)
        uncalibrated = bool(info_msgs)
    cfg_size = (cfg.width, cfg.height)
    why = (
        f"CameraInfo {info_role.topic} is uncalibrated (K is zero)"
        if uncalibrated and info_role is not None
        else "no CameraInfo"
    )
    cam_txt = f"fx={cfg.fx:g} fy={cfg.fy:g} cx={cfg.cx:g} cy={cfg.cy:g}"
    if img_size is not None and img_size == cfg_size:
        model = CameraModel.from_config(cfg)
        return CameraChoice(
            "config",
            f"{why}: intrinsics from the configured camera ({cfg.width}×{cfg.height}, {cam_txt}), "
            "whose size matches the image",
            model,
        )
    w, h = img_size if img_size else ("W", "H")
    topic = probe.topic if probe is not None else "the image topic"
    refusal = (
        f"{source}: {why} for {topic} and its image is {size_txt}, not the configured camera's "
        f"{cfg.width}×{cfg.height}, so candidates and maps cannot be placed; pass this camera's "
        f"intrinsics: --set recording.camera.width={w} --set recording.camera.height={h} "
        "--set recording.camera.fx=… (and fy, cx, cy), or a camera YAML: "
        "--set recording.camera=FILE.yaml (keys as in configs/camera/realsense_d435i.yaml)"
    )
    text = (
        f"{why}, and the image ({size_txt}) is not the configured camera's {cfg.width}×{cfg.height}"
    )
    return CameraChoice("none", text + ": no camera", None, refusal, [refusal.split(": ", 1)[1]])


@dataclass
class ImageCheck:
    """`inspect --verify`: the first and a sample of the colour camera's images decoded."""

    topic: str
    decoded: int = 0
    of: int = 0
    problems: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """The check as JSON-ready values."""
        return {
            "topic": self.topic,
            "decoded": self.decoded,
            "of": self.of,
            "problems": self.problems,
        }


def check_images(source: Any, topic: str, msgtype: str, samples: int = 20) -> ImageCheck:
    """Decode the first image of `topic` and about `samples` more spread over the recording."""
    meta = source.topics[topic]
    every = max(1, (meta.count or samples) // samples)
    check = ImageCheck(topic)
    dec = source.decoder(topic)
    seen = 0
    for _, t, raw in source.messages([topic]):
        seen += 1
        if (seen - 1) % every:
            continue
        origin = f"{source.path} {topic} at log time {t}"
        try:
            msg = dec(raw)
            img = (
                convert.compressed_image(msg, origin)
                if msgtype == COMPRESSED_IMAGE
                else convert.raw_image(msg, origin)
            )
            img.rgb()
            check.decoded += 1
        except RecordingError as err:
            check.problems.append(str(err))
        except Exception as err:  # a library's own error on a damaged message
            check.problems.append(f"{origin}: {type(err).__name__}: {err}")
        if len(check.problems) >= 3:
            break
    check.of = seen
    return check
