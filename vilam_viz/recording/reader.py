"""`open_recording`: a recording's topics, roles and clocks, and a lazy Frame stream aligned to the
camera."""

# The stream is one pass over the role topics in log-time order (a streaming merge): each image
# waits in a short queue until messages up to `reorder_slack_s` plus the largest alignment window
# past its time have been seen, then its pose is interpolated, its command held and its scan, ground
# truth and camera attached. Only that window is kept in memory, so memory is flat in the length of
# the recording (nothing is indexed up front, not even odometry).

from __future__ import annotations

import bisect
import hashlib
import logging
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np

import vilam_viz.recording.convert as convert
from vilam_viz.camera import CameraModel
from vilam_viz.errors import RecordingError
from vilam_viz.groundtruth import GroundTruth
from vilam_viz.recording.camera_probe import (
    CameraChoice,
    camera_for_image,
    choose_camera,
    probe_image,
)
from vilam_viz.recording.cloud import CloudScan, chain, frame_name, mount_matrix
from vilam_viz.recording.config import RecordingConfig
from vilam_viz.recording.damage import LIBRARY_ERRORS, to_recording_error
from vilam_viz.recording.frame import Frame, LazyImage
from vilam_viz.recording.images import ImageProbe
from vilam_viz.recording.inputs import InputLine, recording_inputs
from vilam_viz.recording.roles import RoleChoice, detect_roles
from vilam_viz.recording.sources import Source, open_source
from vilam_viz.recording.topics import (
    COMPRESSED_IMAGE,
    IMAGE,
    POINT_CLOUD2,
    ROLES,
    TF_TYPES,
    TWIST,
    Role,
)
from vilam_viz.types import Pose2D, Twist2D

log = logging.getLogger(__name__)

HEADERLESS = {TWIST, "std_msgs/msg/String"}
PRESCAN = 30  # messages per role topic used to judge its header stamps
# log − stamp beyond this is called out: a driver's latency is milliseconds to a few hundred;
# seconds and more mean the sensor's clock (or the recorder's) is not synchronised
STAMP_OFFSET_WARN_S = 1.0


def duration_text(ns: int | float) -> str:
    """A signed duration in its unit: ms below 1 s, s below 2 min, min below 2 h, h below
    2 days, else days (`24794032646.9 ms` reads `287.0 days`)."""
    s = float(ns) / 1e9
    a = abs(s)
    if a < 1.0:
        return f"{s * 1e3:.1f} ms"
    if a < 120.0:
        return f"{s:.2f} s"
    if a < 7200.0:
        return f"{s / 60:.1f} min"
    if a < 172800.0:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.1f} days"


@dataclass(frozen=True)
class TopicSummary:
    name: str
    msgtype: str
    count: int | None  # what the index or metadata claims
    rate_hz: float | None


@dataclass(frozen=True)
class ClockChoice:
    """Which time a role topic is aligned on, and why."""

    clock: str  # "header" or "log"
    reason: str
    offset_ns: int  # median log time minus header stamp over the first messages (0 if no header)


@dataclass
class RecordingInfo:
    """What a recording holds and how it will be read (`vilam-viz inspect` prints this)."""

    path: Path
    format: str
    start_ns: int
    end_ns: int
    message_count: int | None
    topics: dict[str, TopicSummary]
    roles: dict[Role, RoleChoice]
    rejected: dict[str, str]  # image topics not used as the colour camera, and why
    clocks: dict[str, ClockChoice]
    recording_id: str
    problems: list[str] = field(default_factory=list)
    images: dict[str, ImageProbe] = field(default_factory=dict)  # first message of each image topic
    camera: CameraChoice | None = None  # where the intrinsics come from (None: no image role)
    notes: list[str] = field(default_factory=list)  # topics skipped on purpose (service events)
    inputs: list[InputLine] = field(default_factory=list)  # found / derived / absent per role
    cloud_scan: CloudScan | None = None  # the scan role is a PointCloud2: how it is flattened

    @property
    def duration_s(self) -> float:
        """Time from the first to the last message, s."""
        return max(self.end_ns - self.start_ns, 0) / 1e9

    def to_dict(self) -> dict[str, Any]:
        """The description as JSON-ready values (what `inspect --json` prints)."""
        return {
            "path": str(self.path),
            "format": self.format,
            "recording_id": self.recording_id,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": round(self.duration_s, 6),
            "message_count": self.message_count,
            "topics": [
                {"name": t.name, "type": t.msgtype, "count": t.count, "rate_hz": t.rate_hz}
                for t in self.topics.values()
            ],
            "roles": {
                r: {"topic": c.topic, "type": c.msgtype, "reason": c.reason}
                for r, c in self.roles.items()
            },
            "rejected_image_topics": dict(self.rejected),
            "clocks": {
                t: {"clock": c.clock, "reason": c.reason, "offset_ns": c.offset_ns}
                for t, c in self.clocks.items()
            },
            "problems": list(self.problems),
            "images": {t: p.to_dict() for t, p in self.images.items()},
            "camera": None if self.camera is None else self.camera.to_dict(),
            "notes": list(self.notes),
            "inputs": [x.to_dict() for x in self.inputs],
        }


def recording_id(paths: Sequence[Path]) -> str:
    """Stable id from the storage files' names, sizes and first/last 64 KiB (cheap, content-based)."""
    h = hashlib.sha256()
    for p in paths:
        size = p.stat().st_size
        h.update(f"{p.name}:{size}:".encode())
        with p.open("rb") as fh:
            h.update(fh.read(65536))
            if size > 65536:
                fh.seek(max(size - 65536, 65536))
                h.update(fh.read(65536))
    return h.hexdigest()[:16]


def _interp_angle(a: float, b: float, f: float) -> float:
    d = math.atan2(math.sin(b - a), math.cos(b - a))
    return math.atan2(math.sin(a + f * d), math.cos(a + f * d))


class _RoleSamples:
    """Time-ordered samples of one role with bounded history (pruned as frames are emitted)."""

    __slots__ = ("times", "values")

    def __init__(self) -> None:
        self.times: list[int] = []
        self.values: list[Any] = []

    def add(self, t: int, value: Any) -> None:
        if self.times and t < self.times[-1]:  # late arrival: keep the list sorted
            i = bisect.bisect_right(self.times, t)
            self.times.insert(i, t)
            self.values.insert(i, value)
        else:
            self.times.append(t)
            self.values.append(value)

    def prune(self, t_min: int) -> None:
        """Drop samples before t_min but keep the last one at or before it (a left bracket)."""
        i = bisect.bisect_right(self.times, t_min) - 1
        if i > 0:
            del self.times[:i]
            del self.values[:i]

    def at_or_before(self, t: int) -> tuple[int, Any] | None:
        i = bisect.bisect_right(self.times, t) - 1
        return (self.times[i], self.values[i]) if i >= 0 else None

    def nearest(self, t: int, window_ns: int) -> tuple[int, Any] | None:
        i = bisect.bisect_left(self.times, t)
        best = None
        for j in (i - 1, i):
            if 0 <= j < len(self.times):
                d = abs(self.times[j] - t)
                if d <= window_ns and (best is None or d < best[0]):
                    best = (d, j)
        return None if best is None else (self.times[best[1]], self.values[best[1]])

    def bracket(self, t: int) -> tuple[tuple[int, Any] | None, tuple[int, Any] | None]:
        i = bisect.bisect_right(self.times, t)
        a = (self.times[i - 1], self.values[i - 1]) if i > 0 else None
        b = (self.times[i], self.values[i]) if i < len(self.times) else None
        return a, b


@dataclass(frozen=True)
class _Windows:
    """The stream's time windows in ns, from the config (and the scan topic's rate)."""

    tol: int  # header stamp vs log time, beyond the topic's usual offset
    scan: int  # nearest scan to an image
    ground_truth: int  # nearest ground truth to an image
    gap: int  # the longest odometry gap interpolated over
    near: int  # nearest odometry, past a gap
    stale: int  # a command older than this is stale
    horizon: int  # an image waits until messages this far past it have been seen
    keep: int  # history kept per role behind the oldest waiting image

    @classmethod
    def of(
        cls, info: RecordingInfo, cfg: RecordingConfig, roles: Mapping[Any, RoleChoice]
    ) -> _Windows:
        """The windows for one recording."""
        s = 1_000_000_000
        scan_win = cfg.scan_window_s
        if scan_win is None and "scan" in roles:
            rate = info.topics[roles["scan"].topic].rate_hz
            scan_win = 1.0 / rate if rate else 0.1
        scan = int((scan_win or 0.0) * s)
        gt = int(cfg.ground_truth_window_s * s)
        gap = int(cfg.odom_max_gap_s * s)
        stale = int(cfg.command_stale_s * s)
        return cls(
            tol=int(cfg.stamp_tolerance_s * 1e9),
            scan=scan,
            ground_truth=gt,
            gap=gap,
            near=int(cfg.odom_nearest_s * s),
            stale=stale,
            horizon=int(cfg.reorder_slack_s * s) + max(gap, scan, gt),
            keep=max(gap, scan, gt, stale),
        )


class _FrameStream:
    """One pass of `Recording.frames()`: each role message decoded and put on the camera's
    clock, images held until the roles around them have arrived, then a Frame per image with
    the other roles aligned to it; what went wrong on the way is kept for `problems`."""

    def __init__(self, info: RecordingInfo, cfg: RecordingConfig, src: Source) -> None:
        self.info, self.cfg, self.src = info, cfg, src
        self.roles = roles = {r: c for r, c in info.roles.items() if r != "imu"}
        self.topic_role = {c.topic: r for r, c in roles.items()}
        self.decoders = {t: src.decoder(t) for t in self.topic_role}
        self.types = {t: roles[r].msgtype for t, r in self.topic_role.items()}
        image_topic = roles["image"].topic
        clock = info.clocks[image_topic]
        self.cam_offset = clock.offset_ns if clock.clock == "header" else 0
        self.use_header = {t: info.clocks[t].clock == "header" for t in self.topic_role}
        self.offsets = {t: info.clocks[t].offset_ns for t in self.topic_role}
        self.win = _Windows.of(info, cfg, roles)
        self.series: dict[Role, _RoleSamples] = {r: _RoleSamples() for r in roles if r != "image"}
        self.derive = cfg.derive_command and "command" not in roles
        self.pending: list[tuple[int, LazyImage]] = []
        self.camera: CameraModel | None = None if info.camera is None else info.camera.model
        probe = info.images.get(image_topic)
        self.image_size = (probe.width, probe.height) if probe is not None and probe.width else None
        self.last_ci: bytes | None = None
        self.stamp_fallbacks: dict[str, int] = {}
        self.bad_commands = 0
        self.index = 0

    def run(self) -> Iterator[Frame]:
        """The Frames, in time order, as the role messages are read."""
        for topic, log_t, raw in self.src.messages(list(self.topic_role)):
            if self._repeated_camera_info(topic, raw):
                continue
            self._take(topic, log_t, raw)
            now = log_t - self.cam_offset
            while self.pending and now - self.pending[0][0] >= self.win.horizon:
                yield from self._release_one()
            self._prune((self.pending[0][0] if self.pending else now) - self.win.keep)
        while self.pending:
            yield from self._release_one()

    def problems(self) -> list[str]:
        """What the pass had to work around (unusable header stamps, short Joy messages)."""
        out = [
            f"{topic}: {n} messages had unusable header stamps; used log time"
            for topic, n in self.stamp_fallbacks.items()
        ]
        if self.bad_commands:
            out.append(
                f"{self.roles['command'].topic}: {self.bad_commands} Joy messages had too few "
                "axes for joy.*"
            )
        return out

    # -- reading ---------------------------------------------------------------------------

    def _repeated_camera_info(self, topic: str, raw: bytes | memoryview) -> bool:
        """CameraInfo repeats: bytes after seq/stamp (12 bytes in ROS 1 and CDR) unchanged
        mean the same calibration, so it is not decoded again."""
        if self.topic_role[topic] != "camera_info":
            return False
        key = bytes(raw[12:])
        if key == self.last_ci:
            return True
        self.last_ci = key
        return False

    def _take(self, topic: str, log_t: int, raw: bytes | memoryview) -> None:
        """Decode one role message and add it to its role's samples (an image: to the queue)."""
        try:
            msg = self.decoders[topic](raw)
            self._add(self.topic_role[topic], topic, log_t, self._when(topic, log_t, msg), msg)
        except RecordingError:
            raise  # already one line naming file, topic and time (images)
        except LIBRARY_ERRORS as err:
            raise to_recording_error(
                self.src.path, err, f"cannot decode {topic} at log time {log_t}:"
            ) from err

    def _when(self, topic: str, log_t: int, msg: Any) -> int:
        """The message's time on the camera's clock: its header stamp where the topic uses
        header time and the stamp is usable, else its log time moved onto that clock."""
        if self.use_header[topic]:
            st = convert.header_stamp_ns(msg)
            if st and abs((log_t - st) - self.offsets[topic]) <= self.win.tol:
                return st
            self.stamp_fallbacks[topic] = self.stamp_fallbacks.get(topic, 0) + 1
        return log_t - self.cam_offset  # log time, moved onto the camera's header clock

    def _add(self, role: Role, topic: str, log_t: int, t: int, msg: Any) -> None:
        """Convert a decoded message of `role` and keep it at time `t`."""
        cfg, series = self.cfg, self.series
        if role == "image":
            origin = f"{self.src.path} {topic} at log time {log_t}"
            img = (
                convert.compressed_image(msg, origin)
                if self.types[topic] == COMPRESSED_IMAGE
                else convert.raw_image(msg, origin)
            )
            self.pending.append((t, img))
        elif role == "odometry":
            series[role].add(t, convert.odometry(msg))
        elif role == "command":
            c = convert.command(msg, self.types[topic], cfg.joy)
            if c is None:
                self.bad_commands += 1
            else:
                series[role].add(t, c)
        elif role == "scan":
            if self.info.cloud_scan is not None:  # a 3D LiDAR: flattened as configured
                where = f"{self.src.path} {topic} at log time {log_t}"
                series[role].add(t, self.info.cloud_scan.scan(msg, t, where))
            else:
                series[role].add(t, convert.scan(msg, t))
        elif role == "goal":
            series[role].add(t, convert.pose_stamped(msg))
        elif role == "ground_truth":
            series[role].add(t, GroundTruth.from_json(msg.data))
        elif role == "camera_info":
            new_cam = convert.camera_info(msg, cfg.camera)
            if new_cam is not None:  # a recalibration: keep it at the image's size
                size = self.image_size
                self.camera = camera_for_image(new_cam, *size) if size else new_cam

    def _prune(self, t_min: int) -> None:
        """Drop role history no waiting image can need any more."""
        for ser in self.series.values():
            if len(ser.times) > 2:
                ser.prune(t_min)

    # -- emitting --------------------------------------------------------------------------

    def _release_one(self) -> Iterator[Frame]:
        """The Frame of the oldest waiting image."""
        t0, img0 = self.pending.pop(0)
        yield self._emit(t0, img0)
        self.index += 1

    def _emit(self, t: int, image: LazyImage) -> Frame:
        """The Frame at `t`: pose interpolated, command held, scan, goal and ground truth
        attached, camera at the image's size."""
        pose, vel = self._odometry_at(t)
        cmd, stale, cmd_source = self._command_at(t, vel)
        return Frame(
            index=self.index,
            stamp_ns=t,
            image=image,
            camera=self._frame_camera(image),
            pose=pose,
            velocity=vel,
            command=cmd,
            command_stale=stale,
            command_source=cmd_source,
            scan=self._nearest("scan", t, self.win.scan),
            goal=self._held("goal", t),
            ground_truth=self._nearest("ground_truth", t, self.win.ground_truth),
            recording_id=self.info.recording_id,
        )

    def _odometry_at(self, t: int) -> tuple[Pose2D | None, Twist2D | None]:
        """Pose and velocity at `t`: exact, interpolated across a short gap, or the nearest."""
        if "odometry" not in self.series:
            return None, None
        odom = self.series["odometry"]
        a, b = odom.bracket(t)
        if a is not None and a[0] == t:
            pose, vel = a[1]
            return pose, vel
        if a is not None and b is not None and b[0] - a[0] <= self.win.gap:
            f = (t - a[0]) / (b[0] - a[0])
            (pa, va), (pb, vb) = a[1], b[1]
            pose = Pose2D(
                pa.x + f * (pb.x - pa.x),
                pa.y + f * (pb.y - pa.y),
                _interp_angle(pa.yaw, pb.yaw, f),
            )
            return pose, Twist2D(va.v + f * (vb.v - va.v), va.w + f * (vb.w - va.w))
        near = odom.nearest(t, self.win.near)
        if near is None:
            return None, None
        pose, vel = near[1]
        return pose, vel

    def _command_at(
        self, t: int, vel: Twist2D | None
    ) -> tuple[Twist2D | None, bool, Literal["recorded", "odometry", "none"]]:
        """(command, stale, source): the recorded command held at `t`, or with no command
        topic and `derive_command`, what the robot did."""
        if "command" in self.series:
            held = self.series["command"].at_or_before(t)
            if held is None:
                return None, True, "recorded"
            return held[1], (t - held[0]) > self.win.stale, "recorded"
        if self.derive and vel is not None:
            return vel, False, "odometry"
        return None, True, "none"

    def _nearest(self, role: Role, t: int, window_ns: int) -> Any:
        """The sample of `role` nearest `t` within the window (None: none, or no such role)."""
        if role not in self.series:
            return None
        hit = self.series[role].nearest(t, window_ns)
        return None if hit is None else hit[1]

    def _held(self, role: Role, t: int) -> Any:
        """The last sample of `role` at or before `t` (None: none, or no such role)."""
        if role not in self.series:
            return None
        held = self.series[role].at_or_before(t)
        return None if held is None else held[1]

    def _frame_camera(self, image: LazyImage) -> CameraModel | None:
        """The camera at this image's size (raw images are decoded already; compressed ones
        keep the probed size)."""
        rgb = image._rgb
        if self.camera is None or rgb is None:
            return self.camera
        return camera_for_image(self.camera, rgb.shape[1], rgb.shape[0])


class Recording:
    """An opened recording: `info` and a lazy `frames()` stream. Use as a context manager."""

    def __init__(
        self, path: Path | str | Sequence[Path | str], config: RecordingConfig | None = None
    ):
        self.config = config or RecordingConfig()
        self.source: Source = open_source(path)
        try:
            self.info = self._describe()
        except BaseException:
            self.source.close()
            raise
        self.stream_problems: list[str] = []

    # -- description ---------------------------------------------------------------------

    def _describe(self) -> RecordingInfo:
        src = self.source
        name = str(src.path)
        images = self._probe_images()
        roles, rejected = detect_roles(src.topics, self.config, name, images)
        dur = max(src.end_ns - src.start_ns, 0) / 1e9
        topics = {}
        for t, meta in sorted(src.topics.items()):
            rate = (meta.count - 1) / dur if meta.count and meta.count > 1 and dur > 0 else None
            topics[t] = TopicSummary(
                t, meta.msgtype, meta.count, None if rate is None else round(rate, 3)
            )
        problems: list[str] = []
        notes = [*src.notes, *(f"{t}: {why}" for t, why in src.skipped.items())]
        problems += src.warnings
        for t, meta in src.topics.items():
            if not meta.decodable and t not in src.skipped:
                why = (
                    "its connections carry types of different layouts"
                    if meta.msgtype.startswith("mixed:")
                    else ""
                )
                problems.append(
                    f"{t}: no usable message definition for {meta.msgtype}"
                    + (f" ({why})" if why else "")
                )
        clocks = self._choose_clocks(roles, problems)
        camera = None
        if "image" in roles:
            info_msgs = (
                [m for _, m in self._first(roles["camera_info"].topic, PRESCAN)]
                if "camera_info" in roles
                else []
            )
            camera = choose_camera(
                name,
                images.get(roles["image"].topic),
                roles.get("camera_info"),
                info_msgs,
                self.config.camera,
            )
            problems += camera.problems
        try:
            rid = recording_id(src.paths)
        except OSError as err:
            raise RecordingError(f"{name}: cannot read ({err.strerror or err})") from err
        info = RecordingInfo(
            path=src.path,
            format=src.format,
            start_ns=src.start_ns,
            end_ns=src.end_ns,
            message_count=src.message_count,
            topics=topics,
            roles=roles,
            rejected=rejected,
            clocks=clocks,
            recording_id=rid,
            problems=problems,
            images=images,
            camera=camera,
            notes=notes,
        )
        scan = roles.get("scan")
        if scan is not None and scan.msgtype == POINT_CLOUD2:
            info.cloud_scan = self._cloud_scan(scan.topic, problems)
        info.inputs = recording_inputs(
            info.roles, info.images, info.camera, self.config, info.cloud_scan
        )
        return info

    def _cloud_scan(self, topic: str, problems: list[str]) -> CloudScan:
        """How the PointCloud2 `topic` becomes the scan: its frame (first message) moved into
        `cloud_scan.target_frame` by the recording's tf (every /tf_static message, the first
        500 of /tf; the transform is taken as fixed, a LiDAR mount) or the configured mount."""
        cfg = self.config.cloud_scan
        first = self._first(topic, 1)
        frame = frame_name(first[0][1].header.frame_id) if first else ""
        found = None
        if cfg.use_tf and frame:
            tf_topics = sorted(
                (t for t, m in self.source.topics.items() if m.msgtype in TF_TYPES and m.decodable),
                key=lambda t: (not t.endswith("tf_static"), t),
            )
            pairs = [
                (t, tf)
                for t in tf_topics
                for _, msg in self._first(t, 10_000 if t.endswith("tf_static") else 500)
                for tf in msg.transforms
            ]
            found = chain(pairs, frame, cfg.target_frame)
        if found is not None:
            matrix, used = found
            source = f"tf ({used})" if used else "tf (the same frame)"
        else:
            matrix = mount_matrix(cfg.mount)
            source = "the configured mount (recording.cloud_scan.mount)"
            if cfg.use_tf and frame:
                problems.append(
                    f"{topic}: no tf from {frame} to {cfg.target_frame} in the recording; the "
                    f"scan is derived with the configured mount {list(cfg.mount)} "
                    "(recording.cloud_scan.mount)"
                )
        return CloudScan(topic, frame, matrix, source, cfg)

    def _first(self, topic: str, n: int) -> list[tuple[int, Any]]:
        """The first n messages of a topic, deserialized (for judging content and clocks)."""
        dec = self.source.decoder(topic)
        out = []
        gen = self.source.messages([topic])
        try:
            for _, t, raw in gen:
                try:
                    out.append((t, dec(raw)))
                except LIBRARY_ERRORS as err:
                    raise to_recording_error(
                        self.source.path, err, f"cannot decode {topic} at log time {t}:"
                    ) from err
                if len(out) >= n:
                    break
        finally:
            gen.close()
        return out

    def _probe_images(self) -> dict[str, ImageProbe]:
        """Size, encoding and colour of the first message of every image topic."""
        out: dict[str, ImageProbe] = {}
        for name, meta in self.source.topics.items():
            if meta.msgtype not in (COMPRESSED_IMAGE, IMAGE) or not meta.decodable:
                continue
            if meta.count == 0:
                continue
            try:
                first = self._first(name, 1)
            except RecordingError as err:
                out[name] = ImageProbe(name, meta.msgtype, "", None, 0, 0, False, str(err))
                continue
            if first:
                t, msg = first[0]
                origin = f"{self.source.path} {name} at log time {t}"
                out[name] = probe_image(name, meta.msgtype, msg, origin)
        return out

    def _choose_clocks(
        self, roles: dict[Role, RoleChoice], problems: list[str]
    ) -> dict[str, ClockChoice]:
        """Header stamp where present, non-zero, monotonic and consistent with log time; else log time."""
        tol = int(self.config.stamp_tolerance_s * 1e9)
        clocks: dict[str, ClockChoice] = {}
        for role, choice in roles.items():
            topic = choice.topic
            if choice.msgtype in HEADERLESS:
                clocks[topic] = ClockChoice("log", f"{choice.msgtype} has no header", 0)
                continue
            sample = self._first(topic, PRESCAN)
            if not sample:
                clocks[topic] = ClockChoice("log", "no messages", 0)
                continue
            logs = np.array([t for t, _ in sample], dtype=np.int64)
            stamps = np.array([convert.header_stamp_ns(m) or 0 for _, m in sample], dtype=np.int64)
            offsets = logs - stamps
            med = int(np.median(offsets))
            if (stamps == 0).any():
                why = "header stamps are zero"
            elif len(stamps) > 1 and (np.diff(stamps) < 0).any() and role != "camera_info":
                why = "header stamps go backwards"
            elif (np.abs(offsets - med) > tol).mean() > 0.1:
                why = (
                    f"header stamps stray more than {self.config.stamp_tolerance_s} s from log time"
                )
            elif abs(med) > STAMP_OFFSET_WARN_S * 1e9:
                clocks[topic] = ClockChoice(
                    "header",
                    f"header stamps consistent but far from log time (log − stamp ≈ "
                    f"{duration_text(med)})",
                    med,
                )
                side = "behind" if med > 0 else "ahead of"
                problems.append(
                    f"{topic}: header stamps are {duration_text(abs(med))} {side} log time "
                    f"(log − stamp ≈ {duration_text(med)}, more than {STAMP_OFFSET_WARN_S:g} s): "
                    "the sensor's or the recorder's clock is not synchronised; aligned on "
                    "header time, so topics on other clocks may not line up"
                )
                continue
            else:
                clocks[topic] = ClockChoice(
                    "header", f"header stamps sane (log − stamp ≈ {duration_text(med)})", med
                )
                continue
            clocks[topic] = ClockChoice("log", why, med)
            problems.append(f"{topic}: {why}; aligned on log time")
        image = roles.get("image")
        if image is not None and clocks[image.topic].clock == "log":
            # do not mix clocks: with an image on log time, every topic is aligned on log time
            for topic, c in list(clocks.items()):
                if c.clock == "header":
                    clocks[topic] = ClockChoice(
                        "log", "the camera is aligned on log time", c.offset_ns
                    )
        return clocks

    # -- the Frame stream ----------------------------------------------------------------

    def frames(self) -> Iterator[Frame]:
        """Lazy Frames, one per colour image, with odometry, command, scan, goal and ground truth aligned."""
        info, cfg = self.info, self.config
        missing = [r for r in cfg.required_roles if r not in info.roles]
        if missing:
            found = (
                ", ".join(f"{t} ({m.msgtype})" for t, m in sorted(info.topics.items())[:12])
                or "none"
            )
            rej = (
                f"; not used as colour camera: {info.rejected} (to use one anyway: "
                "--set recording.topics.image=TOPIC)"
                if info.rejected and "image" in missing
                else ""
            )
            raise RecordingError(
                f"{info.path}: no {' / '.join(_role_text(r) for r in missing)} topic; "
                f"topics: {found}{rej}"
            )
        probe = info.images.get(info.roles["image"].topic)
        undecodable = probe is not None and probe.kind is None  # the stream says why, per image
        cam = info.camera
        if cfg.require_camera and cam is not None and cam.model is None and not undecodable:
            raise RecordingError(cam.refusal)
        return self._stream()

    def _stream(self) -> Iterator[Frame]:
        """The Frames of one pass (see `_FrameStream`); what it worked around goes to
        `stream_problems` and the log."""
        stream = _FrameStream(self.info, self.config, self.source)
        yield from stream.run()
        self.stream_problems += stream.problems()
        for p in self.stream_problems:
            log.warning("%s: %s", self.info.path, p)

    def final_pose(self) -> tuple[int, Pose2D] | None:
        """(time, pose) of the recording's last odometry message, for a goal at the run's end."""
        odom = self.info.roles.get("odometry")
        if odom is None:
            return None
        last = self.source.last(odom.topic)
        if last is None:
            return None
        _topic, t, raw = last
        try:
            msg = self.source.decoder(odom.topic)(raw)
        except LIBRARY_ERRORS as err:
            raise to_recording_error(
                self.source.path, err, f"cannot decode {odom.topic} at log time {t}:"
            ) from err
        pose, _vel = convert.odometry(msg)
        return t, pose

    # -- lifecycle -----------------------------------------------------------------------

    def close(self) -> None:
        """Close the underlying file(s)."""
        self.source.close()

    def __enter__(self) -> Recording:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


_ROLE_TEXT = {
    "image": "colour camera image",
    "camera_info": "CameraInfo",
    "odometry": "odometry",
    "command": "human command",
    "scan": "2D LiDAR scan",
    "imu": "IMU",
    "goal": "goal",
    "ground_truth": "ground-truth",
}


def _role_text(role: str) -> str:
    return f"{_ROLE_TEXT.get(role, role)} ({role})"


def open_recording(
    path: Path | str | Sequence[Path | str], config: RecordingConfig | None = None
) -> Recording:
    """Open a .bag (or a list of split .bag files), a rosbag2 folder, or a bare .mcap/.db3."""
    return Recording(path, config)


__all__ = ["ROLES", "ClockChoice", "Recording", "RecordingInfo", "TopicSummary", "open_recording"]
