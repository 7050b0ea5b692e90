"""`vilam-viz demo` (what `make demo` runs): the committed synthetic sample recording replayed
with the sample teacher, the ground-truth oracle and the sample students into `runs/demo/`."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from vilam_viz.cli.app import ConfigOpt, SetOpt, app

if TYPE_CHECKING:
    from vilam_viz.core.records import RunSummary
    from vilam_viz.replay.config import ReplayConfig

SAMPLE_RECORDING = Path("recordings/sample/scenario2_seed0.bag")


def fall_back_to_standins(cfg: ReplayConfig) -> tuple[ReplayConfig, list[str]]:
    """Sample models missing from this checkout (not yet trained) become stand-ins, said loudly."""
    from vilam_viz.replay.config import resolve_path

    warnings = []
    cfg = cfg.model_copy(deep=True)
    t = cfg.models.teacher
    p = resolve_path(t.checkpoint)
    if p is not None and not p.exists():
        warnings.append(f"sample teacher {t.checkpoint} not found: using a RANDOM teacher")
        t.checkpoint = None
    for name, spec in cfg.models.students.items():
        for field in ("adapters", "checkpoint"):
            q = resolve_path(getattr(spec, field))
            if q is not None and not q.exists():
                warnings.append(
                    f"sample student {getattr(spec, field)} not found: {name} is an UNTRAINED "
                    "stand-in (the teacher's maps)"
                )
                setattr(spec, field, None)
    return cfg, warnings


def probe_lines(summary: RunSummary) -> list[str]:
    """The attention probe of each map, averaged over the run (mean map value on people /
    curbs+obstacles / elsewhere, from ground truth): does a map mark hazards at all?"""
    from vilam_viz.metrics.probe import PROBE_CLASSES

    maps = sorted({k.split("/")[1] for k in summary.summary if k.startswith("probe/")})
    if not maps:
        return []
    lines = [
        "  attention probe (mean map on people / curbs+obstacles / elsewhere, per frame in metrics.json):"
    ]
    for m in maps:
        vals = [summary.mean(f"probe/{m}/{c}") for c in PROBE_CLASSES]
        shown = " / ".join("  -  " if v is None else f"{v:.3f}" for v in vals)
        lines.append(f"    {m:<18} {shown}")
    return lines


@app.command("demo")
def demo_cmd(
    out: Annotated[Path, typer.Option("--out", "-o", help="Run directory.")] = Path("runs/demo"),
    recording: Annotated[
        Path | None, typer.Option("--recording", help="Another recording instead of the sample.")
    ] = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Replay the sample recording (synthetic) with the sample teacher, the scene-aware
    ground-truth oracle (a stand-in for the VLM) and the sample ViLAM student plus its
    no-history ablation; write the .rrd, metrics.json, config.yaml and figures to runs/demo/."""
    from vilam_viz.cli.replay import report, run_with_progress
    from vilam_viz.config import load_config
    from vilam_viz.errors import ReplayError
    from vilam_viz.figures.export import export_run
    from vilam_viz.replay.config import DEMO_PRESET, ReplayConfig, resolve_path

    rec = resolve_path(recording or SAMPLE_RECORDING)
    assert rec is not None
    if not rec.exists():
        raise ReplayError(f"{rec}: sample recording not found (make sample-recording makes it)")
    cfg = load_config(ReplayConfig, config, set_ or [], preset=DEMO_PRESET)
    cfg, warnings = fall_back_to_standins(cfg)
    for w in warnings:
        typer.secho(f"WARNING: {w}", err=True, fg="yellow")
    summary = run_with_progress(rec, cfg, out)
    res = export_run(out)
    report(summary, out)
    for line in probe_lines(summary):
        typer.echo(line)
    typer.echo(
        f"  figures:       {out}/figures/ ({len(res.paths)} files: attention_grid, "
        "trajectories, velocities .png/.pdf; metrics_table .md/.csv/.tex)"
    )
    for w in warnings:
        typer.echo(f"  note: {w}")
    typer.echo(
        "  everything here is synthetic or a stand-in: simulated scenario, expert driver as the "
        "human, ground-truth oracle as the VLM (see README, 'What is real')"
    )
    if summary.status == "interrupted":
        raise typer.Exit(130)
