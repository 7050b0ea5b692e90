"""What `vilam-viz inspect` reports: the recording's description, time gaps on role topics, and the
`--verify` read of every message."""

# What `vilam-viz inspect` reports: the recording's description, time gaps on role topics, and
# `--verify`: every message read and decoded, compared with what the index or metadata claims.
#
# What differs per format (the storage order of messages, storage counts of rosbag2 folders, the
# walk over a file's records) the source answers itself (formats/base.py's Source).

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

import vilam_viz.recording.convert as convert
from vilam_viz.errors import RecordingError
from vilam_viz.groundtruth import GroundTruth
from vilam_viz.recording.damage import LIBRARY_ERRORS
from vilam_viz.recording.reader import HEADERLESS, Recording, RecordingInfo


@dataclass
class TopicVerify:
    topic: str
    claimed: int | None
    read: int
    decode_errors: int = 0
    first_error: str = ""
    storage: int | None = None  # counted straight from the storage files (rosbag2 folders)
    storage_type: str | None = None


@dataclass
class InspectReport:
    info: RecordingInfo
    gaps: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    verify: list[TopicVerify] | None = None
    verify_ok: bool | None = None
    images: Any = None  # probe.ImageCheck under --verify: colour images decoded

    def to_dict(self) -> dict[str, Any]:
        """The report as JSON-ready values."""
        d = self.info.to_dict()
        d["gaps"] = list(self.gaps)
        d["problems"] = list(self.problems)
        d["notes"] = list(self.notes)
        if self.verify is not None:
            d["verify"] = {
                "ok": self.verify_ok,
                "topics": [v.__dict__ for v in self.verify],
            }
            if self.images is not None:
                d["verify"]["images"] = self.images.to_dict()
        return d


BACKWARDS_S = 0.1  # a step back in time larger than this is reported (not receive jitter)


@dataclass
class _TopicTimes:
    log: list[int] = field(default_factory=list)  # in the order the file yields them
    stamp: list[int] = field(default_factory=list)  # header stamps of the same messages (0: none)


def _role_times(rec: Recording) -> dict[str, _TopicTimes]:
    """Log times and header stamps of every message of the role topics, in reading order."""
    roles = {c.topic: c for r, c in rec.info.roles.items() if r != "goal"}
    out = {t: _TopicTimes() for t in roles}
    decoders = {}
    for name, c in roles.items():
        meta = rec.source.topics.get(name)
        if c.msgtype not in HEADERLESS and meta is not None and meta.decodable:
            decoders[name] = rec.source.decoder(name)
    for topic, t, raw in rec.source.messages(list(roles)):
        tt = out[topic]
        tt.log.append(t)
        dec = decoders.get(topic)
        if dec is not None:
            try:
                tt.stamp.append(convert.header_stamp_ns(dec(raw)) or 0)
            except LIBRARY_ERRORS:  # counted by --verify; no stamp to compare here
                tt.stamp.append(0)
    return out


def _gaps(rec: Recording, times: dict[str, _TopicTimes]) -> list[str]:
    """Gaps in role topics: spacing over 5x the topic's median period and at least 0.5 s."""
    roles = {c.topic: r for r, c in rec.info.roles.items() if r not in ("goal", "ground_truth")}
    out: list[str] = []
    t0 = rec.info.start_ns
    for topic, role in roles.items():
        ts = times[topic].log if topic in times else []
        if len(ts) < 3:
            continue
        arr = np.sort(np.asarray(ts, dtype=np.int64))
        d = np.diff(arr)
        med = float(np.median(d))
        limit = max(5 * med, 0.5e9)
        big = np.nonzero(d > limit)[0]
        for i in big[:3]:
            out.append(
                f"{topic} ({role}): no message for {d[i] / 1e9:.2f} s "
                f"after t = {(arr[i] - t0) / 1e9:.2f} s (usual spacing {med / 1e6:.1f} ms)"
            )
        if len(big) > 3:
            out.append(f"{topic} ({role}): {len(big) - 3} more gaps like these")
    return out


def _recording_order(
    rec: Recording, topics: list[str]
) -> dict[str, list[tuple[str, np.ndarray]]] | None:
    """Per topic and storage file, the log times in the order they were recorded (file order).

    The readers yield messages sorted by log time, so a recorder clock that jumped back (NTP,
    a reset) is invisible in what they yield; the storage order shows it. ROS 1: the index's
    (chunk, offset) order; rosbag2 sqlite3: the messages' row ids; MCAP: one non-seeking read
    per file. None where the order cannot be had (the reading order is used then)."""
    return rec.source.recording_order(topics)


def _backwards(rec: Recording, times: dict[str, _TopicTimes]) -> list[str]:
    """Per role topic: log time (in recording order) or header time stepping back more than
    BACKWARDS_S, named with the file, the topic, the message and the time."""
    roles = {c.topic: r for r, c in rec.info.roles.items()}
    out: list[str] = []
    t0 = rec.info.start_ns
    limit = int(BACKWARDS_S * 1e9)
    try:
        ordered = _recording_order(rec, list(times))
    except LIBRARY_ERRORS:  # a damaged file: its other problems are reported
        ordered = None
    for topic, tt in times.items():
        log = np.asarray(tt.log, dtype=np.int64)
        for name, rec_log in [("", log)] if ordered is None else ordered[topic]:
            if len(rec_log) < 2:
                continue
            d = np.diff(rec_log)
            back = np.nonzero(d < -limit)[0]
            if not len(back):
                continue
            i = int(back[np.argmin(d[back])])
            where = f"{name}: " if name else ""
            out.append(
                f"{where}{topic} ({roles.get(topic, '?')}): log time goes back "
                f"{-d[i] / 1e9:.2f} s after message {i + 1} of {len(rec_log)} in recording "
                f"order (from t = {(rec_log[i] - t0) / 1e9:.2f} s to "
                f"{(rec_log[i + 1] - t0) / 1e9:.2f} s; {len(back)} time(s); not monotonic: the "
                "recorder's clock jumped, and readers sort these messages by log time)"
            )
        if tt.stamp and roles.get(topic) != "camera_info":
            stamp = np.asarray(tt.stamp, dtype=np.int64)
            keep = stamp != 0
            ts, at = stamp[keep], log[keep]
            if len(ts) < 2:
                continue
            d = np.diff(ts)
            back = np.nonzero(d < -limit)[0]
            if not len(back):
                continue
            i = int(back[np.argmin(d[back])])
            out.append(
                f"{topic} ({roles.get(topic, '?')}): header time goes back {-d[i] / 1e9:.2f} s "
                f"at t = {(at[i + 1] - t0) / 1e9:.2f} s (message {i + 2} by log time; "
                f"{len(back)} time(s); not monotonic)"
            )
    return out


def _storage_counts(rec: Recording) -> dict[str, tuple[int, str]] | None:
    """Per-topic (count, type) read straight from a rosbag2 folder's storage files."""
    return rec.source.storage_counts()


def verify(rec: Recording) -> tuple[list[TopicVerify], list[str]]:
    """Read and decode every message; compare with the claimed and the storage counts."""
    src = rec.source
    problems: list[str] = []
    results = {t: TopicVerify(t, m.count, 0) for t, m in src.topics.items()}
    decoders = {}
    for t, m in src.topics.items():
        if m.decodable:
            decoders[t] = src.decoder(t)
    gt = rec.info.roles.get("ground_truth")
    gt_topic = gt.topic if gt is not None else None
    try:
        for topic, t_log, raw in src.messages(list(src.topics)):
            v = results[topic]
            v.read += 1
            dec = decoders.get(topic)
            if dec is None:
                continue
            try:
                msg = dec(raw)
                if topic == gt_topic:  # the JSON inside too: a damaged record stops a replay
                    GroundTruth.from_json(msg.data)
            except LIBRARY_ERRORS as err:
                v.decode_errors += 1
                if not v.first_error:
                    v.first_error = f"at log time {t_log}: {type(err).__name__}: {err}"
    except RecordingError as err:
        total = sum(v.read for v in results.values())
        problems.append(f"reading stopped after {total} messages: {err}")
    try:
        storage = _storage_counts(rec)
    except LIBRARY_ERRORS as err:
        storage = None
        problems.append(f"cannot count the storage files directly: {type(err).__name__}: {err}")
    if storage is not None:
        for name, (n, typ) in storage.items():
            if name not in results:
                results[name] = TopicVerify(name, None, 0)
                problems.append(
                    f"{name}: {n} messages in storage, but metadata.yaml does not list the topic "
                    "(rosbags yields none of them)"
                )
            v = results[name]
            v.storage, v.storage_type = n, typ
            meta = src.topics.get(name)
            if meta is not None and typ and meta.msgtype != typ:
                problems.append(
                    f"{name}: metadata.yaml says {meta.msgtype}, storage holds {typ} "
                    f"(rosbags yields {v.read} of {n})"
                )
        for name, v in results.items():
            if name not in storage and v.claimed:
                problems.append(
                    f"{name}: metadata.yaml claims {v.claimed} messages, storage has none"
                )
    for v in results.values():
        if v.claimed is not None and v.read != v.claimed:
            problems.append(
                f"{v.topic}: the index/metadata claims {v.claimed} messages, read {v.read}"
            )
        if (
            v.storage is not None
            and v.read != v.storage
            and not any(v.topic in p for p in problems)
        ):
            problems.append(
                f"{v.topic}: storage holds {v.storage} messages, rosbags yields {v.read}"
            )
        if v.decode_errors:
            problems.append(
                f"{v.topic}: {v.decode_errors} messages do not decode ({v.first_error})"
            )
    return sorted(results.values(), key=lambda v: v.topic), problems


def inspect_recording(rec: Recording, do_verify: bool = False) -> InspectReport:
    """The inspect report of an open recording (`do_verify`: read and decode every message)."""
    report = InspectReport(rec.info, problems=list(rec.info.problems), notes=list(rec.info.notes))
    if not rec.info.roles.get("image"):
        report.notes.append("no colour camera topic: this recording gives no Frames")
    report.notes += rec.source.report_notes()
    try:
        times = _role_times(rec)
    except RecordingError as err:
        report.problems.append(str(err))
    else:
        report.gaps = _gaps(rec, times)
        report.problems += _backwards(rec, times)
    structure = rec.source.structure_problems(deep=do_verify)
    report.problems += structure
    if do_verify:
        report.verify, found = verify(rec)
        image = rec.info.roles.get("image")
        if image is not None:  # the pixels too: first image and a sample (issue 13)
            from vilam_viz.recording.camera_probe import check_images

            report.images = check_images(rec.source, image.topic, image.msgtype)
            found += report.images.problems
        report.problems += found
        report.verify_ok = not found and not structure  # unindexed or damaged records too
    return report


def format_report(report: InspectReport) -> str:
    """Plain-text report for people (the CLI prints it; --json prints to_dict instead)."""
    info = report.info
    lines = [
        f"recording: {info.path}",
        f"format:    {info.format}",
        f"id:        {info.recording_id}",
        f"duration:  {info.duration_s:.3f} s   messages: {info.message_count if info.message_count is not None else 'unknown'}",
        "topics:",
    ]
    width = max((len(t) for t in info.topics), default=10)
    for t in info.topics.values():
        rate = f"{t.rate_hz:.2f} Hz" if t.rate_hz else "-"
        count = "?" if t.count is None else str(t.count)
        lines.append(f"  {t.name:<{width}}  {t.msgtype:<40} {count:>8}  {rate}")
    lines.append("roles:")
    if not info.roles:
        lines.append("  (none)")
    for role, c in info.roles.items():
        clock = info.clocks.get(c.topic)
        ctext = f"; {clock.clock} time ({clock.reason})" if clock else ""
        lines.append(f"  {role:<12} {c.topic}  [{c.reason}{ctext}]")
    for name, why in info.rejected.items():
        lines.append(f"  not the colour camera: {name} ({why})")
    lines += _camera_lines(info)
    if report.gaps:
        lines.append("gaps:")
        lines += [f"  {g}" for g in report.gaps]
    if report.verify is not None:
        lines.append(
            "verify: "
            + (
                "OK: every message read, counts as claimed, no decode errors"
                if report.verify_ok
                else "PROBLEMS"
            )
        )
        for v in report.verify:
            extra = f" storage={v.storage}" if v.storage is not None else ""
            bad = f" decode_errors={v.decode_errors}" if v.decode_errors else ""
            lines.append(f"  {v.topic}: claimed={v.claimed} read={v.read}{extra}{bad}")
        if report.images is not None:
            im = report.images
            lines.append(
                f"  images: decoded {im.decoded} of {im.of} on {im.topic} (the first and a sample)"
            )
    lines.append("problems:" if report.problems else "problems: none found")
    lines += [f"  {p}" for p in report.problems]
    if report.notes:
        lines.append("notes:")
        lines += [f"  {n}" for n in report.notes]
    return "\n".join(lines)


def _camera_lines(info: RecordingInfo) -> list[str]:
    """Image size and encoding of the colour camera, and where its intrinsics come from."""
    image = info.roles.get("image")
    if image is None:
        return []
    probe = info.images.get(image.topic)
    out = []
    if probe is not None:
        out.append(
            f"image:     {probe.size_text}, {probe.kind or 'undecodable'} ({probe.encoding})"
        )
    if info.camera is not None:
        present = "present" if "camera_info" in info.roles else "absent"
        out.append(f"camera:    CameraInfo {present}; {info.camera.text}")
    if info.inputs:  # what a replay of this recording will have, derive, and miss (issue 13)
        out.append("inputs:")
        out += [f"  {line.text()}" for line in info.inputs]
    return out
