"""`vilam-viz distill`: train a ViLAM student toward the teacher's and the VLM's attention maps."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from vilam_viz.cli.app import ConfigOpt, SetOpt, app
from vilam_viz.errors import ConfigError

if TYPE_CHECKING:
    from rich.console import Console

    from vilam_viz.models.configuration_vanp import VanpConfig
    from vilam_viz.train.distill import DistillResult
    from vilam_viz.train.distill_config import DistillPreset
    from vilam_viz.train.distill_data import DistillSamples
    from vilam_viz.vlm.config import VlmConfig


def _describe_sources(sources: list[tuple[str, str]]) -> str:
    parts = [
        f"ground-truth oracle {m} (a stand-in for the VLM, not a VLM)"
        if s == "oracle"
        else f"VLM {m}"
        for s, m in sources
    ]
    return ", ".join(parts) or "none"


@app.command("distill")
def distill_cmd(
    recordings: Annotated[
        list[Path],
        typer.Argument(help="Annotated recordings (.bag, rosbag2 folder, .mcap, .db3)."),
    ],
    teacher: Annotated[
        Path,
        typer.Option(
            "--teacher", "-t", help="Teacher checkpoint: a project checkpoint dir or a VANP .pth."
        ),
    ],
    annotations: Annotated[
        Path,
        typer.Option(
            "--annotations", "-a", help="Annotation cache written by `vilam-viz annotate`."
        ),
    ],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Run directory (checkpoints, curves, best/).")
    ],
    resume: Annotated[
        bool,
        typer.Option(
            "--resume/--no-resume", help="Continue the run in --out if it has checkpoints."
        ),
    ] = True,
    export: Annotated[
        Path | None,
        typer.Option(
            "--export",
            help="Also copy the best student (adapters + config) and its validation figures here.",
        ),
    ] = None,
    merged: Annotated[
        bool,
        typer.Option(
            "--merged/--no-merged",
            help="Also write the best student merged into a plain checkpoint (--out/merged).",
        ),
    ] = True,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Distil a LoRA student of --teacher on RECORDING... and their --annotations
    (preset: configs/models/vilam_paper.yaml; --config configs/models/vilam_small.yaml for the
    CPU sample, configs/models/vilam_no_history.yaml for the ablation without image history)."""
    # OpenMP threads spin while they wait, which costs several-fold on a shared machine (as for
    # `vilam-viz pretrain`). Must be set before torch loads; the user's setting wins.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    from rich.console import Console

    from vilam_viz.models.factory import load_teacher
    from vilam_viz.train.distill import distill, export_student, write_merged

    preset = _distill_preset(recordings, annotations, config, set_ or [])
    console = Console(stderr=True)
    model, report = load_teacher(teacher, preset.model)
    console.print(f"teacher: {report.summary()}")
    vlm_cfg, vlm_src = _frontier_config(annotations, preset, config, set_ or [])
    samples = _read_samples(recordings, annotations, model.cfg, preset, vlm_cfg, console)
    sources = _describe_sources(samples.annotation_sources)
    console.print(f"A_vlm from: {sources}; frontiers from {vlm_src}")
    result = distill(
        preset,
        model,
        samples,
        out,
        sources=[str(p) for p in recordings],
        resume=resume,
        provenance=_provenance(teacher, annotations, vlm_src, recordings),
    )
    if os.environ.get("RANK", "0") != "0":  # under torchrun: rank 0 reports and exports
        return
    _print_result(result, out, console, len(recordings), preset.distill.val_fraction)
    if merged:
        console.print(f"merged student: {write_merged(model, result.best_dir, out / 'merged')}")
    if export is not None:
        console.print(f"exported: {export_student(out, export)}")


def _provenance(
    teacher: Path, annotations: Path, vlm_src: Path, recordings: list[Path]
) -> dict[str, object]:
    """What the run records it was distilled from (teacher, annotations, VLM config,
    recordings), as given."""
    return {
        "teacher": str(teacher),
        "annotations": str(annotations),
        "vlm_config": str(vlm_src),
        "recordings": [str(p) for p in recordings],
    }


def _frontier_config(
    annotations: Path, preset: DistillPreset, config: Path | None, sets: list[str]
) -> tuple[VlmConfig, Path]:
    """The VLM config the annotations were made with (where the frontiers are), with the one
    recording config of this run (--config configs/recording/X.yaml, --set recording.…) over
    its recording section; and the file it came from."""
    from vilam_viz.recording.options import take_recording
    from vilam_viz.train.distill_data import vlm_config_for

    vlm_cfg, vlm_src = vlm_config_for(annotations, preset.distill.vlm_config)
    rcfg, _, _ = take_recording(config, sets, base=vlm_cfg.recording)
    return vlm_cfg.model_copy(update={"recording": rcfg}), vlm_src


def _distill_preset(
    recordings: list[Path], annotations: Path, config: Path | None, sets: list[str]
) -> DistillPreset:
    """The distillation preset from --config/--set less their recording section (which goes
    over the one the annotations were made with), after checking the input files exist."""
    from vilam_viz.config import load_config
    from vilam_viz.recording.options import take_recording
    from vilam_viz.train.distill_config import PAPER_PRESET, DistillPreset

    _, own_config, own_sets = take_recording(config, sets)
    preset = load_config(DistillPreset, own_config, own_sets, preset=PAPER_PRESET)
    for p in recordings:
        if not p.exists():
            raise ConfigError(f"{p}: no such recording")
    if not annotations.is_file():
        raise ConfigError(f"{annotations}: no such annotation file")
    return preset


def _read_samples(
    recordings: list[Path],
    annotations: Path,
    cfg: VanpConfig,
    preset: DistillPreset,
    vlm_cfg: VlmConfig,
    console: Console,
) -> DistillSamples:
    """The distillation samples of every recording (frames at an annotation's stamp), read
    under a progress bar; says how many were kept and why the others were skipped."""
    from vilam_viz.cli.progress import load_each_with_progress
    from vilam_viz.models.modeling_vanp import map_size
    from vilam_viz.models.modeling_vilam import student_model_config
    from vilam_viz.train.distill_data import DistillSamples, load_distill_recording
    from vilam_viz.vlm.cache import AnnotationStore

    store = AnnotationStore.load(annotations)
    loaded = load_each_with_progress(
        recordings,
        "read",
        lambda path, tick: load_distill_recording(
            path,
            store,
            image_size=cfg.image_size,
            map_size=map_size(student_model_config(cfg, preset.student)),
            obs_len=cfg.obs_len,
            history_rate_hz=cfg.history_rate_hz,
            vlm=vlm_cfg,
            model=preset.distill.annotation_model,
            prompt_version=preset.distill.prompt_version,
            on_frame=tick,
        ),
        console,
    )
    samples = DistillSamples.join(loaded)
    c = samples.counts
    console.print(
        f"{c['samples']} samples from {c['recordings']} recording(s); "
        f"{c['skipped_no_annotation']} of {c['frames']} frames skipped (no annotation at their "
        f"stamp), {c['skipped_bad_image']} skipped (undecodable image), "
        f"{c['unmatched_annotations']} annotations matched no frame"
    )
    return samples


def _print_result(
    result: DistillResult, out: Path, console: Console, n_recordings: int, val_fraction: float
) -> None:
    """The epochs run, the best epoch's held-out cosines (against the teacher's at epoch 0), or
    why there are none, and where the student and the curves are."""
    best = result.history[result.best_epoch]
    ref = result.history[0]
    where = f"after epoch {result.resumed_from}" if result.resumed_from else "from scratch"
    trained = (
        f"distilled {result.epochs_done} epochs ({where}) on {result.samples['train']} samples"
    )
    if result.samples["validation"]:
        console.print(
            f"{trained}, validated on {result.samples['validation']}; best epoch "
            f"{result.best_epoch}"
        )
        console.print(
            f"held-out cosine: student↔A_vlm {best['cos_vilam_vlm']:.3f} (teacher↔A_vlm "
            f"{ref['cos_pretrained_vlm']:.3f}), student↔teacher "
            f"{best['cos_vilam_pretrained']:.3f}"
        )
    else:  # whole recordings are held out, never parts of one (docs/distillation.md)
        why = "one recording" if n_recordings == 1 else f"distill.val_fraction={val_fraction:g}"
        console.print(
            f"{trained}; no validation data ({why}): best epoch {result.best_epoch} by the "
            "training loss, no held-out figures (pass a second recording, or name one in "
            "distill.val_recordings, to hold it out)"
        )
    console.print(f"student adapters: {result.best_dir}  curves: {out / 'metrics.csv'}")
