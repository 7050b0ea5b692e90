"""`vilam-viz pretrain`: VANP's self-supervised pretext training on recordings."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from vilam_viz.cli.app import ConfigOpt, SetOpt, app
from vilam_viz.errors import ConfigError


@app.command("pretrain")
def pretrain_cmd(
    recordings: Annotated[
        list[Path],
        typer.Argument(
            help="Recordings with camera images and odometry (.bag, rosbag2 folder, .mcap, .db3)."
        ),
    ],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Run directory (checkpoints, curves, model/).")
    ],
    resume: Annotated[
        bool,
        typer.Option(
            "--resume/--no-resume", help="Continue the run in --out if it has checkpoints."
        ),
    ] = True,
    init: Annotated[
        Path | None,
        typer.Option(
            "--init", help="Start from a checkpoint: a VANP .pth or a project checkpoint."
        ),
    ] = None,
    export: Annotated[
        Path | None,
        typer.Option("--export", help="Also copy the final model to this directory."),
    ] = None,
    export_half: Annotated[
        bool, typer.Option("--export-half", help="Store the exported weights as float16.")
    ] = False,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Pretrain a VANP teacher on RECORDING... (preset: configs/models/vanp_paper.yaml;
    use --config configs/models/vanp_small.yaml for the CPU-sized model)."""
    # OpenMP threads spin while they wait; on a shared 2-core machine that made a training step
    # 3-5x slower than sleeping, at ~30% cost when idle (measured; docs/benchmarks.md). Must be
    # set before torch loads; a policy the user set wins.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    from rich.console import Console

    from vilam_viz.cli.progress import load_each_with_progress
    from vilam_viz.models.configuration_vanp import PAPER_PRESET
    from vilam_viz.models.factory import load_preset
    from vilam_viz.recording.options import take_recording
    from vilam_viz.train.datasets import load_recording_frames
    from vilam_viz.train.pretrain import export_model, pretrain

    # the one recording config (--config configs/recording/X.yaml, --set recording.…)
    rcfg, config, sets = take_recording(config, set_ or [])
    preset = load_preset(config, sets, preset=PAPER_PRESET)
    for p in recordings:
        if not p.exists():
            raise ConfigError(f"{p}: no such recording")
    console = Console(stderr=True)
    frames = load_each_with_progress(
        recordings,
        "decode",
        lambda path, tick: load_recording_frames(
            path,
            preset.pretrain.sample_rate_hz,
            preset.model.image_size,
            cache_dir=out / "frame_cache",
            on_frame=tick,
            recording=rcfg,
        ),
        console,
    )
    result = pretrain(preset, frames, out, resume=resume, init=init, progress=True)
    if os.environ.get("RANK", "0") != "0":  # under torchrun: rank 0 reports and exports
        return
    last = result.history[-1] if result.history else None
    where = f"after epoch {result.resumed_from}" if result.resumed_from else "from scratch"
    console.print(
        f"pretrained {result.epochs_done} epochs ({where}) on {result.samples} samples from "
        f"{len(frames)} recording(s)" + (f"; last epoch loss {last['loss']:.3f}" if last else "")
    )
    console.print(f"model: {result.model_dir}  curves: {out / 'metrics.csv'}")
    if export is not None:
        export_model(result.model_dir, export, half=export_half)
        console.print(f"exported: {export}")
