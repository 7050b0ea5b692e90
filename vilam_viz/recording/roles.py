"""Which topic plays which role: known robot names first (Husky ROS 1, Clearpath ROS 2, RealSense,
SCAND Jackal and Spot), then any topic of the right type; each choice keeps the reason it was made.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass

from vilam_viz.errors import RecordingError
from vilam_viz.recording.config import RecordingConfig
from vilam_viz.recording.images import ImageProbe
from vilam_viz.recording.sources import TopicMeta
from vilam_viz.recording.topics import GROUND_TRUTH_TOPIC, POINT_CLOUD2, ROLE_TYPES, ROLES, Role

NS = r"(?:/[A-Za-z0-9_]+)?"  # an optional robot namespace, e.g. Clearpath's /a200_0000

# (pattern, score, what it is) per role; the first matching pattern gives the topic its score.
KNOWN: dict[Role, list[tuple[str, int, str]]] = {
    "image": [
        (rf"{NS}/camera/color/image_raw(/compressed)?", 100, "RealSense colour stream"),
        (
            rf"{NS}/camera/camera/color/image_raw(/compressed)?",
            100,
            "RealSense (ROS 2 4.5x) colour stream",
        ),
        (
            rf"{NS}/sensors/camera_\d+/color/image(_raw)?(/compressed)?",
            100,
            "Clearpath ROS 2 camera",
        ),
        (r"/camera/rgb/image_raw(/compressed)?", 95, "SCAND Jackal Kinect RGB"),
        (r"/image_raw(/compressed)?", 90, "SCAND Spot front RGB"),
        (r"/left/image_color(/compressed)?", 60, "stereo left colour"),
        (r".*(colou?r|rgb).*", 50, "name says colour/RGB"),
        (r".*", 10, "matched by type only"),
    ],
    "camera_info": [(r".*", 10, "matched by type")],  # chosen by closeness to the image topic
    "odometry": [
        (r"/(husky|jackal)_velocity_controller/odom", 100, "Husky/Jackal wheel odometry (ROS 1)"),
        (rf"{NS}/platform/odom", 95, "Clearpath ROS 2 wheel odometry"),
        (r"/odometry/filtered", 90, "robot_localization EKF odometry"),
        (rf"{NS}/platform/odom(/filtered|_filtered)", 90, "Clearpath ROS 2 filtered odometry"),
        (r"/spot/odometry", 85, "Spot odometry"),
        (rf"{NS}/odom", 80, "conventional /odom"),
        (r".*odom.*", 50, "name says odometry"),
        (r".*", 10, "matched by type only"),
    ],
    "command": [
        (rf"{NS}/joy_teleop/cmd_vel", 100, "teleop joystick command (Husky/Clearpath)"),
        (rf"{NS}/bluetooth_teleop/cmd_vel", 95, "teleop joystick command"),
        (r"/bluetooth_teleop/joy", 90, "SCAND Jackal joystick (Joy, mapped by joy.* config)"),
        (r"/joystick", 90, "SCAND Spot joystick (Joy, mapped by joy.* config)"),
        (rf"{NS}/joy_teleop/joy", 85, "teleop joystick (Joy, mapped by joy.* config)"),
        (rf"{NS}/cmd_vel", 60, "velocity command (may include autonomy)"),
        (rf"{NS}/platform/cmd_vel", 55, "Clearpath platform command (may include autonomy)"),
        (r"/(husky|jackal)_velocity_controller/cmd_vel", 50, "controller input (mux output)"),
        (r"/navigation/cmd_vel", 40, "navigation stack command"),
        (r".*(teleop|joy).*", 45, "name says teleop/joystick"),
        (r".*cmd_vel.*", 30, "name says cmd_vel"),
        (r".*", 10, "matched by type only"),
    ],
    "scan": [
        (r"/front/scan", 100, "Husky front LiDAR"),
        (rf"{NS}/sensors/lidar2d_\d+/scan", 100, "Clearpath ROS 2 2D LiDAR"),
        (rf"{NS}/scan", 90, "conventional /scan"),
        (r"/velodyne_2dscan", 85, "SCAND Jackal 2D scan from the Velodyne"),
        (r".*scan.*", 50, "name says scan"),
        (rf"{NS}/velodyne_points", 100, "Velodyne 3D LiDAR"),
        (rf"{NS}/ouster/points", 100, "Ouster 3D LiDAR"),
        (rf"{NS}/sensors/lidar3d_\d+/points", 100, "Clearpath ROS 2 3D LiDAR"),
        (r".*(points|lidar|velodyne|ouster).*", 40, "name says 3D LiDAR"),
        (r".*", 10, "matched by type only"),
    ],
    "imu": [
        (rf"{NS}/imu/data", 100, "conventional IMU"),
        (rf"{NS}/sensors/imu_\d+/data", 100, "Clearpath ROS 2 IMU"),
        (rf"{NS}/imu/data_raw", 80, "raw IMU"),
        (r".*imu.*", 50, "name says IMU"),
        (r".*", 10, "matched by type only"),
    ],
    "goal": [
        (r"/move_base_simple/goal", 100, "move_base goal (ROS 1)"),
        (rf"{NS}/goal_pose", 100, "Nav2 goal (ROS 2)"),
        (r".*goal.*", 50, "name says goal"),
    ],
    "ground_truth": [(re.escape(GROUND_TRUTH_TOPIC), 100, "the simulator's ground-truth topic")],
}

# Never the colour camera: depth, infrared, mono, fisheye (T265), disparity, thermal.
NOT_COLOUR = re.compile(
    r"(depth|infra|(^|[/_])ir([/_]|$)|mono|fisheye|disparity|thermal|compresseddepth|confidence)",
    re.IGNORECASE,
)


@dataclass(frozen=True)
class RoleChoice:
    role: Role
    topic: str
    msgtype: str
    reason: str


def _match(role: Role, name: str) -> tuple[int, str] | None:
    for pattern, score, why in KNOWN[role]:
        if re.fullmatch(pattern, name):
            return score, why
    return None


def _shared_prefix(a: str, b: str) -> int:
    pa, pb = a.strip("/").split("/"), b.strip("/").split("/")
    n = 0
    for x, y in zip(pa, pb, strict=False):
        if x != y:
            break
        n += 1
    return n


# A candidate topic for a role: (sort key: area, score, bonus, message count, name), name, why.
_Candidate = tuple[tuple[int, int, int, int, str], str, str]


def detect_roles(
    topics: Mapping[str, TopicMeta],
    cfg: RecordingConfig,
    source_name: str,
    images: Mapping[str, ImageProbe] | None = None,
) -> tuple[dict[Role, RoleChoice], dict[str, str]]:
    """Choose a topic per role. Returns the choices and the image candidates rejected, with why.

    `images` holds what each image topic's first message showed (size, colour); the colour
    camera is the largest colour stream, then the best-known name.
    """
    images = images or {}
    chosen: dict[Role, RoleChoice] = {}
    rejected: dict[str, str] = {}
    overrides = cfg.topics.model_dump()
    for role in ROLES:  # in this order: camera_info is chosen beside the image chosen before it
        if role in cfg.disabled_roles:
            continue
        want = overrides.get(role)
        if want:
            chosen[role] = _configured(role, want, topics, source_name)
            continue
        cands = _candidates(role, topics, cfg, images, chosen, rejected)
        if cands:
            chosen[role] = _best(role, cands, topics, images)
    return chosen, rejected


def _configured(
    role: Role, want: str, topics: Mapping[str, TopicMeta], source_name: str
) -> RoleChoice:
    """The topic the config names for `role` (recording.topics.<role>), checked to exist and to
    carry a type the role reads: a wrong override is an error, never silently replaced."""
    meta = topics.get(want)
    if meta is None:
        raise RecordingError(
            f"{source_name}: configured topic for {role}, {want!r}, is not in the recording; "
            f"topics are {sorted(topics)}"
        )
    if meta.msgtype not in ROLE_TYPES[role]:
        raise RecordingError(
            f"{source_name}: configured {role} topic {want} is {meta.msgtype}, "
            f"expected one of {list(ROLE_TYPES[role])}"
        )
    why = f"set in config (recording.topics.{role})"
    if role == "scan" and meta.msgtype == POINT_CLOUD2:
        why += " (PointCloud2: a 2D scan is derived from it, recording.cloud_scan)"
    return RoleChoice(role, want, meta.msgtype, why)


def _candidates(
    role: Role,
    topics: Mapping[str, TopicMeta],
    cfg: RecordingConfig,
    images: Mapping[str, ImageProbe],
    chosen: Mapping[Role, RoleChoice],
    rejected: dict[str, str],
) -> list[_Candidate]:
    """Every decodable topic of a type `role` reads, scored; image topics that are not the
    colour camera go to `rejected` with why, so the inputs statement can say what was passed
    over. A LaserScan sorts before any PointCloud2 (area 1), an image by its pixel count."""
    cands: list[_Candidate] = []
    for name, meta in topics.items():
        if meta.msgtype not in ROLE_TYPES[role] or not meta.decodable:
            continue
        cloud = role == "scan" and meta.msgtype == POINT_CLOUD2
        if cloud and not cfg.cloud_scan.enabled:
            continue
        area = 1 if role == "scan" and not cloud else 0  # a LaserScan before any cloud
        probe: ImageProbe | None = None
        if role == "image":
            probe = images.get(name)
            if NOT_COLOUR.search(name):
                rejected[name] = "name says depth/infrared/mono/fisheye"
                continue
            if probe is not None and probe.why_not:
                rejected[name] = f"content: {probe.why_not}"
                continue
            area = probe.width * probe.height if probe is not None else 0
        scored = _score(role, name, meta, probe, topics, chosen)
        if scored is None:
            continue
        score, bonus, why = scored
        if cloud:
            why = f"{why} (PointCloud2: a 2D scan is derived from it, recording.cloud_scan)"
        key = (area, score, bonus, meta.count or 0, name)
        cands.append((key, name, why))
    return cands


def _score(
    role: Role,
    name: str,
    meta: TopicMeta,
    probe: ImageProbe | None,
    topics: Mapping[str, TopicMeta],
    chosen: Mapping[Role, RoleChoice],
) -> tuple[int, int, str] | None:
    """(score, bonus, why) of one topic for `role` from its name (KNOWN), None when it does not
    fit: a CameraInfo is scored by how many name levels it shares with the chosen image topic
    (another camera's is dropped), a compressed image gets a tie-break bonus, an unknown Joy
    scores below an unknown Twist as the command."""
    hit = _match(role, name)
    if hit is None:
        return None
    score, why = hit
    bonus = 0
    if role == "image":
        if probe is not None and probe.width:
            why = f"{probe.size_text} {probe.kind}; {why}"
        if meta.msgtype.endswith("CompressedImage"):
            bonus = 1  # prefer the compressed twin: its JPEG bytes are logged as they are
    if role == "camera_info" and "image" in chosen:
        shared = _shared_prefix(name, chosen["image"].topic)
        infos = [t for t, m in topics.items() if m.msgtype in ROLE_TYPES["camera_info"]]
        if shared == 0 and not (infos == [name] and name.count("/") == 1):
            return None  # a CameraInfo of another camera
        score = 10 + shared
        why = (
            f"beside the image topic ({shared} shared name levels)"
            if shared
            else "the recording's only CameraInfo, at the top level (no namespace)"
        )
    if role == "command" and meta.msgtype.endswith("Joy") and score == 10:
        score = 5  # an unknown Joy is less likely the command than an unknown Twist
    return score, bonus, why


def _best(
    role: Role,
    cands: list[_Candidate],
    topics: Mapping[str, TopicMeta],
    images: Mapping[str, ImageProbe],
) -> RoleChoice:
    """The highest-sorting candidate, its reason naming what it was preferred over (for the
    image: the first three losers with their sizes, and whether it won on size or on name)."""
    cands.sort(reverse=True)
    key, name, why = cands[0]
    others = cands[1:]
    reason = why
    if role == "image" and others:
        lost = ", ".join(
            f"{n} ({images[n].size_text})" if n in images else n for _, n, _ in others[:3]
        )
        more = f" and {len(others) - 3} more" if len(others) > 3 else ""
        if all(k[0] < key[0] for k, _, _ in others):
            reason = f"largest colour stream ({why}); preferred over {lost}{more}"
        else:
            reason = f"{why}; preferred over {lost}{more} (as large: compressed or better name)"
    elif others:
        reason = why + f"; preferred over {len(others)} other candidate(s)"
    return RoleChoice(role, name, topics[name].msgtype, reason)
