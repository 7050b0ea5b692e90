"""The inputs statement: for each role a recording can fill, whether it was found, derived, assumed
or absent, and what it costs."""

# The inputs statement: for each role a recording can fill, whether it was found (which topic),
# derived (from what), assumed or absent, and what cannot be computed without it. `inspect` prints
# it; replay adds what it derives itself (the goal) and writes it to the console, metrics.json,
# config.yaml and the .rrd summary.

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:
    from vilam_viz.recording.camera_probe import CameraChoice
    from vilam_viz.recording.cloud import CloudScan
    from vilam_viz.recording.config import RecordingConfig
    from vilam_viz.recording.images import ImageProbe
    from vilam_viz.recording.roles import RoleChoice
    from vilam_viz.recording.topics import Role

Status = Literal["found", "derived", "assumed", "given", "absent"]  # given: by the user's config

# What each missing role costs a replay (stated next to the role, and in the docs).
COSTS: dict[str, tuple[str, ...]] = {
    "odometry": (
        "robot assumed still: no pose or velocity",
        "no human path: Fréchet distance and path overlays not computed",
        "no 'future' goal (needs the human's later pose)",
        "no human command derived from the odometry twist",
    ),
    "command": ("no human command: command error and the human's rollout not computed",),
    "scan": (
        "no LiDAR: collision check off (planners see an empty world; admissibility not measured)",
    ),
    "camera": ("no camera model: candidates and maps cannot be placed in the image",),
    "goal": ("no goal topic: the goal is derived (see replay's goal line)",),
    "imu": (),
    "ground_truth": ("no ground truth: the oracle VLM stand-in is unavailable",),
}


@dataclass(frozen=True)
class InputLine:
    """One role in the inputs statement."""

    role: str
    status: Status
    source: str  # topic, or what it was derived from
    detail: str = ""
    costs: tuple[str, ...] = field(default_factory=tuple)

    def text(self) -> str:
        """The line as the console shows it."""
        src = f" {self.source}" if self.source else ""
        detail = f" ({self.detail})" if self.detail else ""
        cost = f": {'; '.join(self.costs)}" if self.costs else ""
        return f"{self.role}: {self.status}{src}{detail}{cost}"

    def to_dict(self) -> dict[str, Any]:
        """The line as JSON-ready values."""
        return {
            "role": self.role,
            "status": self.status,
            "source": self.source,
            "detail": self.detail,
            "costs": list(self.costs),
        }


def recording_inputs(
    roles: Mapping[Role, RoleChoice],
    images: Mapping[str, ImageProbe],
    camera: CameraChoice | None,
    cfg: RecordingConfig,
    cloud: CloudScan | None = None,
) -> list[InputLine]:
    """The statement for what the recording gives (its roles, image probes and camera source;
    `cloud`: the scan is derived from this PointCloud2)."""
    out: list[InputLine] = []
    image = roles.get("image")
    if image is None:
        out.append(InputLine("image", "absent", "", "no colour camera topic", ("no frames",)))
    else:
        probe = images.get(image.topic)
        size = f"{probe.size_text} {probe.kind}" if probe is not None else ""
        out.append(InputLine("image", "found", image.topic, size))
        cam = camera
        if cam is not None:
            if cam.source == "camera_info":
                out.append(InputLine("camera", "found", roles["camera_info"].topic, cam.text))
            elif cam.source == "config":
                out.append(InputLine("camera", "assumed", "recording.camera", cam.text))
            else:
                out.append(InputLine("camera", "absent", "", cam.text, COSTS["camera"]))
    odom = roles.get("odometry")
    if odom is not None:
        out.append(InputLine("odometry", "found", odom.topic))
    else:
        out.append(InputLine("odometry", "absent", "", "", COSTS["odometry"]))
    cmd = roles.get("command")
    if cmd is not None:
        how = "Joy mapped by recording.joy" if cmd.msgtype.endswith("Joy") else cmd.msgtype
        out.append(InputLine("command", "found", cmd.topic, how))
    elif cfg.derive_command and odom is not None:
        out.append(
            InputLine(
                "command",
                "derived",
                f"from the odometry twist of {odom.topic}",
                "no command topic; what the teleoperated robot did (recording.derive_command)",
            )
        )
    else:
        out.append(InputLine("command", "absent", "", "", COSTS["command"]))
    for role in ("scan", "goal", "imu"):
        c = roles.get(role)
        if role == "scan" and c is not None and cloud is not None:
            out.append(
                InputLine("scan", "derived", f"from the PointCloud2 {cloud.topic}", cloud.text())
            )
        elif c is not None:
            out.append(InputLine(role, "found", c.topic))
        else:
            out.append(InputLine(role, "absent", "", "", COSTS[role]))
    if "ground_truth" in roles:
        out.append(
            InputLine("ground_truth", "found", roles["ground_truth"].topic, "synthetic recording")
        )
    return out
