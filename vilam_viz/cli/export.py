"""`vilam-viz export RUN_DIR`: PNG/PDF figures and the metrics table from a replay run."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vilam_viz.cli.app import ConfigOpt, SetOpt, app
from vilam_viz.errors import ConfigError


def parse_frames(text: str | None) -> list[int] | None:
    """'120,240' -> [120, 240]."""
    if text is None:
        return None
    try:
        frames = [int(t) for t in text.split(",") if t.strip()]
    except ValueError as err:
        raise ConfigError(f"--frames {text!r}: expected frame numbers like 120,240") from err
    if any(f < 0 for f in frames):
        raise ConfigError(f"--frames {text!r}: frame numbers are >= 0")
    return frames


@app.command("export")
def export_cmd(
    run_dir: Annotated[Path, typer.Argument(help="A replay run directory (with metrics.json).")],
    frames: Annotated[
        str | None,
        typer.Option("--frames", help="Frames for the attention grid, e.g. 120,240 (default: 4)."),
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Figure folder (default: RUN_DIR/figures).")
    ] = None,
    screenshot: Annotated[
        int | None,
        typer.Option(
            "--screenshot",
            help="Also a PNG of the Rerun viewer at this frame (needs a Vulkan driver).",
        ),
    ] = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Attention grid (image, teacher, VLM target, students), trajectories vs the human, v/ω over
    time (PNG + PDF), and the metrics table (Markdown, CSV, LaTeX), from the stored run data."""
    from vilam_viz.config import load_config
    from vilam_viz.figures.export import FigureConfig, export_run
    from vilam_viz.replay.staging import require_finished

    require_finished(run_dir, "nothing exported")
    cfg = load_config(FigureConfig, config, set_ or [])
    res = export_run(run_dir, parse_frames(frames), out_dir=out, cfg=cfg)
    for note in res.notes:
        typer.echo(f"note: {note}", err=True)
    for p in res.paths:
        typer.echo(str(p))
    if screenshot is not None:
        from vilam_viz.errors import ReplayError
        from vilam_viz.viz.screenshot import viewer_screenshot

        folder = out or run_dir / "figures"
        try:
            png = viewer_screenshot(
                run_dir / "replay.rrd", folder / f"viewer_frame_{screenshot}.png", screenshot
            )
        except ReplayError as err:
            typer.echo(f"note: screenshot skipped: {err}", err=True)
        else:
            typer.echo(str(png))
