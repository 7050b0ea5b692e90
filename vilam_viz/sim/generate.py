"""Expert-driven (or planner-driven) synthetic recordings through the shared `RecordingWriter`,
and the preview contact sheet."""

# A recording holds what a real Husky run holds (compressed colour image + CameraInfo at the camera
# rate, odometry and IMU at the odometry rate, the teleop command, LaserScan, the goal) plus the
# simulator's ground truth per frame. The "human" command is the expert driver's, or, with
# `driver=<planner preset>`, that planner's (training frames only: such a recording's command is
# not a human stand-in, and its sidecar says who drove). Everything is a
# function of (scenario config, seed), so the same inputs give byte-identical files.

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from vilam_viz.config import atomic_write_bytes, atomic_write_text
from vilam_viz.errors import SimError
from vilam_viz.recording.frame import Frame
from vilam_viz.recording.writer import FORMATS, RecordingWriter, WriteFormat
from vilam_viz.sim.config import ScenarioConfig
from vilam_viz.sim.env import SimEnv, StepInfo
from vilam_viz.sim.render import SceneState
from vilam_viz.types import Twist2D

log = logging.getLogger(__name__)

FORMAT_ALIASES: dict[str, WriteFormat] = {
    "ros1": "ros1",
    "bag": "ros1",
    "ros2-mcap": "ros2-mcap",
    "mcap": "ros2-mcap",
    "ros2-sqlite3": "ros2-sqlite3",
    "db3": "ros2-sqlite3",
    "sqlite3": "ros2-sqlite3",
}


def resolve_format(fmt: str | None, out: Path) -> WriteFormat:
    """A writer format from a name or alias (bag, mcap, db3), or from the output's extension."""
    if fmt is None:
        suffix = Path(out).suffix.lower()
        return {".bag": "ros1", ".db3": "ros2-sqlite3"}.get(suffix, "ros2-mcap")  # type: ignore[return-value]
    key = fmt.lower()
    if key not in FORMAT_ALIASES:
        raise SimError(f"unknown recording format {fmt!r}; choose from {sorted(FORMAT_ALIASES)}")
    return FORMAT_ALIASES[key]


def generate_recording(
    scenario: int | str | Path | ScenarioConfig,
    seed: int,
    out: Path,
    fmt: str = "ros1",
    duration_s: float | None = None,
    *,
    sets: list[str] | tuple[str, ...] = (),
    config: Path | None = None,
    progress: bool = False,
    driver: str = "expert",
    driver_noise: float = 0.0,
) -> Path:
    """Drive trial `seed` of `scenario` with `driver` and write it to `out`; returns the path.

    `driver`: 'expert' (the default; the recording's teleop command is the expert's), or a
    LiDAR-only planner preset (e.g. 'dwa_lidar', configs/planner/) that drives instead, so the
    frames show the states a learned planner reaches (into a curb, up to a fence) rather than
    only the expert's; its command is then the recorded one. Stops at the goal (or collision,
    freezing, time-out), or after `duration_s` seconds.

    `driver_noise` > 0 (rad/s) injects noise into the driver's turn rate, DART-style (Laskey et
    al. 2017: perturb the data-collecting supervisor so its frames show the states a learner's
    errors lead to, and how it recovers): see `noisy_driver`.
    """
    out = Path(out)
    wfmt = resolve_format(fmt, out)
    if wfmt not in FORMATS:
        raise SimError(f"{out}: unsupported format {fmt!r}")
    env = SimEnv(scenario, seed, render=True, scan=True, sets=sets, config=config)
    cfg = env.cfg
    limit = cfg.timeout_s if duration_s is None else float(duration_s)
    if limit <= 0:
        raise SimError(f"{out}: duration must be > 0 s (got {duration_s})")
    n_frames = math.floor(limit * cfg.rates.camera_hz + 1e-9) + 1
    command = _driver(driver, env)
    if driver_noise < 0:
        raise SimError(f"{out}: driver-noise must be >= 0 rad/s (got {driver_noise})")
    if driver_noise > 0:
        command = noisy_driver(command, driver_noise, seed, cfg.rates.camera_hz)
    obs = env.reset()
    info: StepInfo | None = None
    bar: Any = None
    if progress:
        from rich.progress import Progress

        bar = Progress(transient=True)
        bar.start()
        task = bar.add_task(f"{cfg.name} seed {seed}", total=n_frames)
    try:
        with RecordingWriter(out, wfmt, jpeg_quality=cfg.rates.jpeg_quality) as w:
            w.write_imu(obs.stamp_ns, 0.0, 0.0, obs.pose.yaw if obs.pose else 0.0)
            for k in range(n_frames):
                cmd = command(obs)
                w.write_frame(dataclasses.replace(obs, command=cmd, command_stale=False))
                if bar is not None:
                    bar.advance(task)
                if env.done or k == n_frames - 1:
                    break
                obs, _, info = env.step(cmd)
                for s in info.odometry:
                    if s.stamp_ns != obs.stamp_ns:
                        w.write_odometry(s.stamp_ns, s.pose, s.twist)
                    w.write_imu(s.stamp_ns, s.twist.w, s.accel, s.pose.yaw)
    finally:
        if bar is not None:
            bar.stop()
    outcome = info.outcome if info is not None else "running"
    log.info(
        "synthetic recording %s: %s seed %d, %.1f s, outcome %s",
        out,
        cfg.name,
        seed,
        env.t,
        outcome,
    )
    return out


def _driver(name: str, env: SimEnv) -> Callable[[Frame], Twist2D]:
    """frame -> command: the expert's, or a LiDAR-only planner preset's on the frame's scan."""
    if name == "expert":
        return lambda frame: env.expert_command()
    from vilam_viz.errors import PlanningError
    from vilam_viz.planning import DwaPlanner, goal_in_robot_frame, load_planner_config

    try:
        planner = DwaPlanner(load_planner_config(name))
    except PlanningError as err:
        raise SimError(f"unknown driver {name!r}: 'expert' or a planner preset ({err})") from err
    if "soc" in planner.config.weights.active():
        raise SimError(f"driver {name!r} needs an attention map; give a LiDAR-only preset")

    def command(frame: Frame) -> Twist2D:
        stop = Twist2D(0.0, 0.0)
        if frame.goal is None or frame.pose is None:
            return stop
        goal = goal_in_robot_frame((frame.goal.x, frame.goal.y), frame.pose)
        return planner.plan(goal, frame.velocity or stop, scan=frame.scan).command

    return command


NOISE_HOLD_S = 1.0
"""How long one draw of `noisy_driver`'s offset is held: white noise at the 10 Hz control rate
averages out in the robot's dynamics before it moves the robot off the driver's line; a held
offset is the persistent drift a learner's error is (the offset is piecewise constant)."""


def noisy_driver(
    command: Callable[[Frame], Twist2D], sigma_w: float, seed: int, rate_hz: float
) -> Callable[[Frame], Twist2D]:
    """`command` with a seeded N(0, `sigma_w`) rad/s offset on its turn rate, redrawn every
    `NOISE_HOLD_S` (DART's noise on the supervisor). The linear speed stays the driver's, so a
    stop stays a stop; the offset is off while the driver stands still (v = 0), so a freeze is
    the driver's, not the noise's. The recording's command is the executed, noisy one."""
    rng = np.random.default_rng([int(seed), 0xDA27])
    hold = max(1, round(NOISE_HOLD_S * rate_hz))
    state = {"k": 0, "offset": 0.0}

    def noisy(frame: Frame) -> Twist2D:
        if state["k"] % hold == 0:
            state["offset"] = float(rng.normal(0.0, sigma_w))
        state["k"] += 1
        cmd = command(frame)
        if cmd.v == 0.0:
            return cmd
        return Twist2D(cmd.v, cmd.w + state["offset"])

    return noisy


def write_resolved(path: Path, cfg: ScenarioConfig, seed: int, extra: dict[str, Any]) -> None:
    """The fully resolved scenario config and seed beside a run's outputs."""
    doc = {"synthetic": True, "seed": int(seed), **extra, "scenario": cfg.model_dump(mode="json")}
    atomic_write_text(path, yaml.safe_dump(doc, sort_keys=False))


def _interest(env: SimEnv) -> float:
    """How good a preview the current view makes: people in view at a comfortable distance."""
    cam = env.camera
    pose = env.pose
    score = 0.0
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    for i in np.flatnonzero(env.crowd.present):
        dx, dy = env.crowd.pos[i, 0] - pose.x, env.crowd.pos[i, 1] - pose.y
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        top = env.crowd.inits[i].height + 0.15
        _, ok = cam.project(np.array([[lx, ly, 0.0], [lx, ly, 1.0], [lx, ly, top]]))
        dist = float(np.hypot(dx, dy))
        if dist > 12.0 or not (ok[0] and ok[1]):
            continue
        # a whole figure counts double; nearer is better
        score += (2.0 if ok[2] else 1.0) + 0.5 * (12.0 - dist) / 9.0
    return score


def preview_scene(
    scenario: int | str | Path, seed: int = 0, sets: list[str] | tuple[str, ...] = ()
) -> tuple[SimEnv, SceneState]:
    """Drive a trial with the expert and keep the moment that shows the most people in view."""
    env = SimEnv(scenario, seed, render=True, scan=False, sets=sets)
    best, best_scene = -1.0, env.scene_state()
    while not env.done and env.t < 15.0:
        score = _interest(env)
        if score > best + 1e-9:
            best, best_scene = score, env.scene_state()
        env.step(env.expert_command())
    return env, best_scene


def preview_sheet(
    out: Path,
    scenarios: tuple[int | str | Path, ...] = (1, 2, 3, 4),
    seed: int = 0,
    sets: list[str] | tuple[str, ...] = (),
) -> Path:
    """A PNG contact sheet with one rendered frame of each scenario, labelled."""
    tiles = []
    for sc in scenarios:
        env, scene = preview_scene(sc, seed, sets)
        img = env.renderer.render(scene)
        bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
        label = f"{env.cfg.name} seed {seed}  t={scene.t:.1f}s  (synthetic)"
        cv2.rectangle(bgr, (0, 0), (bgr.shape[1], 26), (0, 0, 0), -1)
        cv2.putText(
            bgr, label, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA
        )
        tiles.append(bgr)
    while len(tiles) % 2:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[i : i + 2]) for i in range(0, len(tiles), 2)]
    sheet = np.vstack(rows)
    ok, buf = cv2.imencode(".png", sheet)
    if not ok:
        raise SimError(f"{out}: cannot encode the preview PNG")
    out = Path(out)
    atomic_write_bytes(out, buf.tobytes())
    return out
