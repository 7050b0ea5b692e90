"""`vilam-viz simulate`: write a synthetic, expert-driven recording of one scenario trial, or a preview sheet."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vilam_viz.cli.app import ConfigOpt, SetOpt, app
from vilam_viz.errors import SimError

DriverOpt = Annotated[
    str,
    typer.Option(
        "--driver",
        help="Who drives: expert (the human stand-in) or a LiDAR-only planner preset such as "
        "dwa_lidar (frames of the states a planner reaches, for training data).",
    ),
]
DriverNoiseOpt = Annotated[
    float,
    typer.Option(
        "--driver-noise",
        help="DART: a seeded Gaussian offset of this many rad/s (std) on the driver's turn "
        "rate, redrawn every second (frames of recoveries from drift, for training data).",
    ),
]
WorldOpt = Annotated[
    str | None,
    typer.Option(
        "--world",
        help="With a scenario number: a version such as v2 (scenario<N>_v2.yaml, the "
        "calibrated worlds) or a folder of scenario<N>.yaml; also for --preview.",
    ),
]


@app.command("simulate")
def simulate_cmd(
    scenario: Annotated[
        str,
        typer.Option(
            "--scenario",
            help="Scenario 1-4 (configs/scenarios/scenarioN.yaml), a preset name or a YAML path.",
        ),
    ] = "1",
    seed: Annotated[
        int,
        typer.Option(
            "--seed",
            "--trial",
            help="Trial index: start, goal, timing and people are drawn from it.",
        ),
    ] = 0,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", "-o", help="Recording to write (.bag, .mcap, .db3 or a rosbag2 folder)."
        ),
    ] = None,
    fmt: Annotated[
        str | None,
        typer.Option(
            "--format",
            help="ros1|ros2-mcap|ros2-sqlite3 (or bag|mcap|db3); default from --out's extension.",
        ),
    ] = None,
    duration: Annotated[
        float | None,
        typer.Option("--duration", help="Stop after this many seconds (default: at the goal)."),
    ] = None,
    preview: Annotated[
        Path | None,
        typer.Option(
            "--preview", help="Also write a PNG contact sheet: one frame of each scenario."
        ),
    ] = None,
    driver: DriverOpt = "expert",
    driver_noise: DriverNoiseOpt = 0.0,
    world: WorldOpt = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Drive a synthetic scenario trial with the expert driver (standing in for the human teleoperator), or with a planner."""
    from vilam_viz.sim.config import world_preset

    if out is None and preview is None:
        raise SimError("simulate: give --out PATH (a recording) and/or --preview PNG")
    if out is None and driver != "expert":
        raise SimError("simulate: --driver applies to a recording; give --out PATH")
    if out is None and driver_noise:
        raise SimError("simulate: --driver-noise applies to a recording; give --out PATH")
    if driver_noise < 0:
        raise SimError(f"simulate: --driver-noise must be >= 0 rad/s (got {driver_noise})")
    sets = list(set_ or [])
    if world is not None and not scenario.isdigit():
        raise SimError(f"simulate: --world {world} takes a scenario number, not {scenario!r}")
    preset = world_preset(int(scenario), world) if world is not None else scenario
    if out is not None:
        _write_recording(preset, sets, config, seed, out, fmt, duration, driver, driver_noise)
    if preview is not None:
        _write_preview(preview, world, seed, sets)


def _write_recording(
    preset: str | Path,
    sets: list[str],
    config: Path | None,
    seed: int,
    out: Path,
    fmt: str | None,
    duration: float | None,
    driver: str,
    driver_noise: float = 0.0,
) -> None:
    """Drive the trial into the recording `out`, with its resolved scenario beside it."""
    from vilam_viz.sim.config import load_scenario
    from vilam_viz.sim.generate import generate_recording, resolve_format, write_resolved

    cfg = load_scenario(preset, sets, config)
    wfmt = resolve_format(fmt, out)
    path = generate_recording(
        cfg, seed, out, wfmt, duration, progress=True, driver=driver, driver_noise=driver_noise
    )
    resolved = path.with_name(path.name + ".scenario.yaml")
    extra: dict[str, object] = {
        "format": wfmt,
        "duration_s": duration,
        "recording": path.name,
        "driver": driver,
    }
    if driver_noise:
        extra["driver_noise_rad_s"] = driver_noise
    write_resolved(resolved, cfg, seed, extra)
    who = (
        "expert driver as the human"
        if driver == "expert"
        else f"driven by the {driver} planner, NOT the expert"
    )
    if driver_noise:
        who = f"{who.replace(' as the human', '')} with DART noise {driver_noise:g} rad/s, NOT a human stand-in"
    typer.echo(f"wrote {path} (synthetic {cfg.name}, seed {seed}, {who}) and {resolved.name}")


def _write_preview(preview: Path, world: str | None, seed: int, sets: list[str]) -> None:
    """The PNG contact sheet: one frame of each of scenarios 1-4 (in --world's version)."""
    from vilam_viz.sim.config import world_preset
    from vilam_viz.sim.generate import preview_sheet

    worlds = tuple(world_preset(sc, world) for sc in (1, 2, 3, 4))
    sheet = preview_sheet(preview, worlds, seed=seed, sets=sets)
    typer.echo(f"wrote {sheet} (synthetic scenarios 1-4, seed {seed})")
