"""`vilam-viz inspect`: what a recording holds, which topics play which role and why, its gaps
and problems; `--verify` reads every message, `--salvage OUT` recovers a damaged file's prefix."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from vilam_viz.cli.app import ConfigOpt, SetOpt, app


@app.command("inspect")
def inspect_cmd(
    path: Annotated[Path, typer.Argument(help="A .bag, a rosbag2 folder, or a .mcap / .db3 file.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the report as JSON.")] = False,
    do_verify: Annotated[
        bool,
        typer.Option("--verify", help="Read and decode every message; compare with the index."),
    ] = False,
    salvage_out: Annotated[
        Path | None,
        typer.Option(
            "--salvage",
            metavar="OUT",
            help="Copy the readable part of a truncated/unindexed .bag or .mcap to OUT (the original is not touched).",
        ),
    ] = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Describe a recording: format, duration, topics, roles chosen and why, gaps and problems."""
    from vilam_viz.recording.options import RECORDING_PRESET, RecordingRoot, load_with_recording
    from vilam_viz.recording.reader import Recording
    from vilam_viz.recording.report import format_report, inspect_recording
    from vilam_viz.recording.salvage import salvage

    cfg = load_with_recording(RecordingRoot, config, set_ or [], preset=RECORDING_PRESET).recording
    salvaged = None
    if salvage_out is not None:
        salvaged = salvage(path, salvage_out)
        path = salvaged.output
    with Recording(path, cfg) as rec:
        report = inspect_recording(rec, do_verify)
    if as_json:
        data = report.to_dict()
        if salvaged is not None:
            data["salvage"] = {
                "source": str(salvaged.source),
                "output": str(salvaged.output),
                "recovered": salvaged.recovered,
                "claimed": salvaged.claimed,
                "per_topic": salvaged.per_topic,
                "stopped": salvaged.stopped,
            }
        typer.echo(json.dumps(data, indent=2))
    else:
        if salvaged is not None:
            typer.echo(f"salvage: {salvaged.summary()}\n")
        typer.echo(format_report(report))
    if do_verify and not report.verify_ok:
        raise typer.Exit(1)
