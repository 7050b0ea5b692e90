"""Image payloads of real bags (CompressedImage and raw sensor_msgs/Image encodings) to RGB uint8."""

# Image payloads of real bags to RGB uint8: CompressedImage (JPEG, PNG, QOI, WebP, compressedDepth
# PNG) and raw sensor_msgs/Image (rgb/bgr/rgba/bgra 8 and 16 bit, mono8/16, 16UC1, 32FC1, Bayer, YUV
# 4:2:2). 16-bit and float images are scaled to 0–255 for display (robust min–max, zeros being "no
# data" in depth images). Every failure is an ImageDecodeError (a RecordingError) that names where
# the image came from (file, topic, time) and what is wrong, in one line.

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final, Literal

import cv2
import numpy as np

from vilam_viz.errors import RecordingError

Kind = Literal["jpeg", "png", "qoi", "webp", "raw"]

_IMREAD_RGB: int | None = getattr(cv2, "IMREAD_COLOR_RGB", None)

PNG_MAGIC: Final = b"\x89PNG\r\n\x1a\n"
QOI_MAGIC: Final = b"qoif"

# raw sensor_msgs/Image encodings (lower case) that show a colour scene
COLOUR_ENCODINGS: Final = frozenset(
    {
        "rgb8",
        "bgr8",
        "rgba8",
        "bgra8",
        "8uc3",
        "8uc4",
        "rgb16",
        "bgr16",
        "rgba16",
        "bgra16",
        "16uc3",
        "16uc4",
        "yuv422",
        "uyvy",
        "yuv422_yuy2",
        "yuyv",
        *(f"bayer_{p}{b}" for p in ("rggb", "bggr", "gbrg", "grbg") for b in (8, 16)),
    }
)
# raw encodings that decode but are not a colour camera (mono, depth, disparity)
GREY_ENCODINGS: Final = frozenset(
    {"mono8", "mono16", "8uc1", "16uc1", "16sc1", "32fc1", "64fc1", "8sc1"}
)
SUPPORTED_ENCODINGS: Final = COLOUR_ENCODINGS | GREY_ENCODINGS
COMPRESSED_KINDS: Final = ("jpeg", "png", "qoi", "webp")

# OpenCV names Bayer patterns by the second row: ROS `bayer_rggb` is OpenCV `BayerBG`
_BAYER: Final = {
    "rggb": cv2.COLOR_BayerBG2RGB,
    "bggr": cv2.COLOR_BayerRG2RGB,
    "gbrg": cv2.COLOR_BayerGR2RGB,
    "grbg": cv2.COLOR_BayerGB2RGB,
}


class ImageDecodeError(RecordingError, ValueError):
    """Recorded image bytes that do not decode (still a ValueError for older callers)."""


def _fail(origin: str, what: str) -> ImageDecodeError:
    return ImageDecodeError(f"{origin}: {what}" if origin else what)


@dataclass(frozen=True)
class ImageProbe:
    """What the first message of an image topic holds: size, encoding, colour or not."""

    topic: str
    msgtype: str
    encoding: str  # CompressedImage.format or Image.encoding, as recorded
    kind: Kind | None  # payload kind (None: not decodable)
    width: int
    height: int
    colour: bool
    why_not: str = ""  # why it is not usable as the colour camera ("" when it is)

    @property
    def size_text(self) -> str:
        """'W×H' (or 'unknown size')."""
        return f"{self.width}×{self.height}" if self.width else "unknown size"

    def to_dict(self) -> dict[str, Any]:
        """The probe as JSON-ready values."""
        return {
            "msgtype": self.msgtype,
            "encoding": self.encoding,
            "kind": self.kind,
            "width": self.width,
            "height": self.height,
            "colour": self.colour,
            "why_not": self.why_not,
        }


# -- CompressedImage ---------------------------------------------------------------------------


def compressed_kind(fmt: str, data: bytes | memoryview, origin: str = "") -> tuple[Kind, int]:
    """(payload kind, byte offset of the image) from the bytes' magic, else the format string.

    compressedDepth payloads start with a 12-byte header before the PNG, hence the offset.
    """
    head = bytes(data[:32])
    if head[:3] == b"\xff\xd8\xff":
        return "jpeg", 0
    if head[:8] == PNG_MAGIC:
        return "png", 0
    if head[:4] == QOI_MAGIC:
        return "qoi", 0
    if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        return "webp", 0
    at = head.find(PNG_MAGIC)
    if 0 < at <= 16:  # compressedDepth: ConfigHeader (format, depth quantisation) then PNG
        return "png", at
    f = fmt.lower()
    for kind in COMPRESSED_KINDS:
        if kind in f or (kind == "jpeg" and "jpg" in f):
            raise _fail(
                origin,
                f"CompressedImage format {fmt!r} says {kind} but the bytes are not {kind} "
                f"(first bytes {head[:8].hex()})",
            )
    raise _fail(
        origin,
        f"unsupported CompressedImage format {fmt!r} (supported: JPEG, PNG, QOI, WebP; "
        "re-encode the topic or choose another with --set recording.topics.image=TOPIC)",
    )


def compressed_declared_grey(fmt: str) -> str:
    """Why a CompressedImage `format` says it is not colour ("" when it may be colour)."""
    f = fmt.strip().lower()
    if "compresseddepth" in f:
        return f"depth ({fmt})"
    # ROS 1/2 image_transport: "rgb8; jpeg compressed bgr8"; also seen: "qoi; rgb8"
    for part in f.replace(",", ";").split(";"):
        enc = part.strip().split(" ")[0]
        if enc in GREY_ENCODINGS:
            return fmt
    return ""


def decode_compressed(data: bytes, kind: Kind, origin: str = "", offset: int = 0) -> np.ndarray:
    """Encoded bytes to RGB uint8 H×W×3 (grey repeated, alpha dropped, 16-bit scaled)."""
    buf = memoryview(data)[offset:]
    if kind == "qoi":
        try:
            import qoi
        except ImportError as err:  # pragma: no cover - qoi is a dependency
            raise _fail(origin, "QOI image but the `qoi` package is not installed") from err
        try:
            px = qoi.decode(bytes(buf))
        except (RuntimeError, ValueError) as err:
            raise _fail(origin, f"cannot decode qoi image ({len(data)} bytes): {err}") from err
        return _to_rgb8(np.asarray(px), rgb_order=True, origin=origin)
    arr = np.frombuffer(buf, dtype=np.uint8)
    if kind == "jpeg" and _IMREAD_RGB is not None:
        rgb = cv2.imdecode(arr, _IMREAD_RGB)  # straight to RGB, no extra pass
        if rgb is None:
            raise _fail(origin, f"cannot decode jpeg image ({len(data)} bytes)")
        return rgb
    decoded: np.ndarray | None = cv2.imdecode(arr, cv2.IMREAD_UNCHANGED)
    if decoded is None:
        raise _fail(origin, f"cannot decode {kind} image ({len(data)} bytes)")
    return _to_rgb8(decoded, rgb_order=False, origin=origin)


def compressed_size(data: bytes, kind: Kind, offset: int = 0) -> tuple[int, int, int] | None:
    """(width, height, channels) from the image header without decoding pixels, where cheap."""
    b = bytes(memoryview(data)[offset : offset + 33])
    if kind == "png" and len(b) >= 26 and b[12:16] == b"IHDR":
        w, h = int.from_bytes(b[16:20], "big"), int.from_bytes(b[20:24], "big")
        channels = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}.get(b[25], 3)
        return w, h, channels
    if kind == "qoi" and len(b) >= 14:
        return int.from_bytes(b[4:8], "big"), int.from_bytes(b[8:12], "big"), b[12]
    if kind == "jpeg":
        return _jpeg_size(memoryview(data)[offset:])
    return None


def _jpeg_size(data: memoryview) -> tuple[int, int, int] | None:
    """(width, height, components) from a JPEG's start-of-frame marker (no pixel decoding)."""
    i, n = 2, len(data)
    while i + 9 < n:
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        seg = int.from_bytes(data[i + 2 : i + 4], "big")
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            h = int.from_bytes(data[i + 5 : i + 7], "big")
            w = int.from_bytes(data[i + 7 : i + 9], "big")
            return w, h, int(data[i + 9])
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        i += 2 + seg
    return None


# -- raw sensor_msgs/Image ---------------------------------------------------------------------


def raw_to_rgb(msg: Any, origin: str = "") -> np.ndarray:
    """sensor_msgs/Image to RGB uint8 (vectorised; row padding and endianness handled)."""
    enc_raw = str(msg.encoding)
    enc = enc_raw.lower()
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if enc not in SUPPORTED_ENCODINGS:
        raise _fail(
            origin,
            f"unsupported Image encoding {enc_raw!r} (supported: rgb8, bgr8, rgba8, bgra8 and "
            "their 16-bit forms, mono8, mono16, 8UC1-4, 16UC1, 16SC1, 32FC1, bayer_*8/16, "
            "yuv422/uyvy/yuyv)",
        )
    if h == 0 or w == 0:
        raise _fail(origin, f"empty Image ({w}×{h})")
    if h * step > data.size:
        raise _fail(origin, f"Image data is {data.size} bytes, expected {h * step} ({h}×{step})")
    rows = data[: h * step].reshape(h, step)
    big = bool(int(msg.is_bigendian))
    if enc.startswith("bayer_"):
        pattern, bits = enc[6:10], enc[10:]
        if bits == "16":
            b16 = _u16(rows, w, 1, big).reshape(h, w)
            return cv2.cvtColor(_scale_to_u8(b16), _BAYER[pattern])
        return cv2.cvtColor(np.ascontiguousarray(rows[:, :w]), _BAYER[pattern])
    if enc in {"yuv422", "uyvy", "yuv422_yuy2", "yuyv"}:
        code = cv2.COLOR_YUV2RGB_UYVY if enc in {"yuv422", "uyvy"} else cv2.COLOR_YUV2RGB_YUYV
        return cv2.cvtColor(np.ascontiguousarray(rows[:, : w * 2].reshape(h, w, 2)), code)
    channels = 1
    if enc in {"rgb8", "bgr8", "8uc3", "rgb16", "bgr16", "16uc3"}:
        channels = 3
    elif enc in {"rgba8", "bgra8", "8uc4", "rgba16", "bgra16", "16uc4"}:
        channels = 4
    rgb_order = enc.startswith("rgb")
    if enc in {"32fc1", "64fc1"}:
        dt = np.dtype("f4" if enc == "32fc1" else "f8").newbyteorder(">" if big else "<")
        f = rows[:, : w * dt.itemsize].copy().view(dt).reshape(h, w)
        return _to_rgb8(f.astype(np.float32), rgb_order=True, origin=origin)
    if enc == "8sc1":
        return _to_rgb8(rows[:, :w].view(np.int8).astype(np.int16) + 128, True, origin)
    if "16" in enc:
        v = _u16(rows, w, channels, big).reshape(h, w, channels)
        if enc == "16sc1":
            v = (v.view(np.int16).astype(np.int32) + 32768).astype(np.uint16)
        return _to_rgb8(v[:, :, 0] if channels == 1 else v, rgb_order=rgb_order, origin=origin)
    px = rows[:, : w * channels].reshape(h, w, channels)
    return _to_rgb8(px if channels > 1 else px[:, :, 0], rgb_order=rgb_order, origin=origin)


def _u16(rows: np.ndarray, w: int, channels: int, big: bool) -> np.ndarray:
    return rows[:, : w * channels * 2].copy().view(">u2" if big else "<u2")


# -- shared --------------------------------------------------------------------------------------


def _scale_to_u8(v: np.ndarray) -> np.ndarray:
    """16-bit or float pixels to uint8 for display: the 1st–99th percentile of valid (non-zero,
    finite) values stretched to 0–255; all-invalid images come out black."""
    f = v.astype(np.float32)
    valid = np.isfinite(f) & (f != 0)
    if not valid.any():
        return np.zeros(v.shape, np.uint8)
    sample = f[valid]
    if sample.size > 200_000:
        sample = sample[:: sample.size // 100_000]
    lo, hi = np.percentile(sample, [1.0, 99.0])
    if hi <= lo:
        lo, hi = float(sample.min()), float(sample.max())
    scale = 255.0 / (hi - lo) if hi > lo else 0.0
    out = np.clip((np.nan_to_num(f, nan=lo) - lo) * scale, 0, 255)
    out[~valid] = 0
    return out.astype(np.uint8)


def _to_rgb8(px: np.ndarray, rgb_order: bool, origin: str) -> np.ndarray:
    """Any decoded array (H×W, H×W×1/2/3/4; uint8, uint16 or float) to RGB uint8 H×W×3."""
    if px.dtype != np.uint8:
        px = _scale_to_u8(px) if px.ndim == 2 else _scale_to_u8(px[..., :3])
        if px.ndim == 3 and px.shape[2] == 3 and not rgb_order:
            px = px[..., ::-1]
        if px.ndim == 2:
            return np.ascontiguousarray(np.repeat(px[:, :, None], 3, axis=2))
        return np.ascontiguousarray(px)
    if px.ndim == 2 or (px.ndim == 3 and px.shape[2] in (1, 2)):  # grey (2: grey + alpha)
        g = px if px.ndim == 2 else px[:, :, 0]
        return np.ascontiguousarray(np.repeat(g[:, :, None], 3, axis=2))
    if px.ndim != 3 or px.shape[2] not in (3, 4):
        raise _fail(origin, f"image of unexpected shape {px.shape}")
    px = px[:, :, :3]
    if rgb_order:
        return np.ascontiguousarray(px)
    return cv2.cvtColor(np.ascontiguousarray(px), cv2.COLOR_BGR2RGB)
