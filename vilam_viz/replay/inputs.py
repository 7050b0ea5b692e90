"""A replay's inputs statement: the recording's roles, the goal this run steers to and what each
planner lacks."""

# A replay's inputs statement: the recording's roles (found / derived / assumed / absent, see
# `recording.inputs`) with the goal this run steers to and what each planner lacks, as lines for the
# console, metrics.json, config.yaml and the .rrd summary.

from __future__ import annotations

from collections.abc import Sequence

from vilam_viz.recording.inputs import InputLine
from vilam_viz.recording.reader import RecordingInfo
from vilam_viz.replay.config import ReplayConfig
from vilam_viz.types import Pose2D

NO_LIDAR = "no LiDAR: collision check off"


def goal_line(info: RecordingInfo, cfg: ReplayConfig, final: Pose2D | None) -> InputLine:
    """Which goal the planners steer to, and where it comes from."""
    g = cfg.goal
    goal = info.roles.get("goal")
    odom = info.roles.get("odometry")
    if goal is not None and g.source in ("auto", "recorded"):
        return InputLine("goal", "found", goal.topic, "goal.source " + g.source)
    if g.source == "final" and final is not None:
        return InputLine(
            "goal",
            "derived",
            f"the recording's final odometry pose (x {final.x:.2f} m, y {final.y:.2f} m)",
            "goal.source final",
        )
    if g.source in ("auto", "future") and odom is not None:
        return InputLine(
            "goal",
            "derived",
            f"where the recorded robot was {g.future_s:g} s later (goal.future_s; the last pose "
            "near the end)",
            f"goal.source {g.source}; no goal topic" if goal is None else f"goal.source {g.source}",
        )
    why = "no goal topic and no odometry" if odom is None else f"goal.source {g.source}"
    return InputLine(
        "goal",
        "assumed",
        f"straight ahead at goal.fallback_distance {g.fallback_distance:g} m",
        why,
        ("the goal is made up: goal-distance costs steer to a point, not where the human went",),
    )


def run_inputs(
    info: RecordingInfo,
    cfg: ReplayConfig,
    methods: Sequence[str],
    final: Pose2D | None = None,
) -> list[InputLine]:
    """The statement for one replay: recording roles, this run's goal, each method's gaps."""
    lines = [x for x in info.inputs if x.role != "goal"]
    lines.append(goal_line(info, cfg, final))
    if "scan" not in info.roles:
        for m in methods:
            lines.append(
                InputLine(
                    m,
                    "absent",
                    "",
                    NO_LIDAR,
                    ("planned in an empty world; its admissible share is not reported",),
                )
            )
    return lines


def human_note(lines: Sequence[InputLine], synthetic: bool) -> str:
    """The console's `human:` line, true to where the human command came from."""
    cmd = next((x for x in lines if x.role == "command"), None)
    if synthetic:
        return (
            "human: the recorded command, here the simulator's EXPERT driver standing in for a "
            "teleoperator (synthetic recording)"
        )
    if cmd is None or cmd.status == "absent":
        return "human: NONE (no command topic, no odometry): command metrics not computed"
    if cmd.status == "derived":
        return f"human: DERIVED {cmd.source} (no command topic in the recording)"
    return f"human: the recorded teleoperation command on {cmd.source}"


def config_header(lines: Sequence[InputLine]) -> str:
    """YAML comment lines stating the inputs at the top of a run's config.yaml."""
    body = "\n".join(f"#   {x.text()}" for x in lines)
    return f"# inputs of this run (a statement, not config keys):\n{body}\n"
