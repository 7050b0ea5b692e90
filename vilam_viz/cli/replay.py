"""`vilam-viz replay`: a recording through the teacher, the VLM target, the students and a planner
per method, into a run directory with `replay.rrd`, `metrics.json` and the resolved config."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from vilam_viz.cli.app import ConfigOpt, SetOpt, app, executor_opt, ray_address_opt, workers_opt
from vilam_viz.errors import ConfigError

if TYPE_CHECKING:
    from vilam_viz.core.records import RunSummary
    from vilam_viz.metrics import Bookmark
    from vilam_viz.replay.config import ReplayConfig

VLM_CHOICES = ("auto", "oracle", "cache", "none")


def apply_options(
    cfg: ReplayConfig,
    *,
    variants: str | None = None,
    vlm: str | None = None,
    annotations: Path | None = None,
    teacher: Path | None = None,
    student: Path | None = None,
    max_frames: int | None = None,
    no_rrd: bool = False,
) -> ReplayConfig:
    """Command-line options over the loaded config (validated like `--set`)."""
    from vilam_viz.config import validate_config
    from vilam_viz.replay.config import ReplayConfig

    data = cfg.model_dump()
    if variants is not None:
        data["run_variants"] = [v.strip() for v in variants.split(",") if v.strip()]
    if vlm is not None:
        if vlm not in VLM_CHOICES:
            raise ConfigError(f"--vlm {vlm!r}: choose one of {', '.join(VLM_CHOICES)}")
        data["vlm"]["source"] = vlm
    if annotations is not None:
        data["vlm"]["annotations"] = annotations
        if vlm is None:
            data["vlm"]["source"] = "cache"
    if teacher is not None:
        data["models"]["teacher"]["checkpoint"] = teacher
    if student is not None:
        key = "checkpoint" if (student / "model.safetensors").exists() else "adapters"
        data["models"]["students"]["vilam"] = {"adapters": None, "checkpoint": None, key: student}
    if max_frames is not None:
        data["max_frames"] = max_frames
    if no_rrd:
        data["rerun"]["enabled"] = False
    return validate_config(ReplayConfig, data, "command-line options")


def run_with_progress(recording: Path | list[Path], cfg: ReplayConfig, out: Path) -> RunSummary:
    """`replay_recording` with a rich progress bar (frames, frames/s) on stderr."""
    import time

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from vilam_viz.core.records import FrameResult
    from vilam_viz.lazy import import_frozen
    from vilam_viz.replay.run import ReplayStart, replay_recording

    import_frozen("rerun")  # its ~700 modules (pyarrow too): no collection walks them again
    from vilam_viz.viz import replay_sinks

    console = Console(stderr=True)
    progress = Progress(
        TextColumn("[bold]replay"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        console=console,
    )
    task = progress.add_task("replay", total=None, rate="")
    state = {"t0": time.perf_counter(), "n": 0}

    def start(s: ReplayStart) -> None:
        for note in s.info.notes:
            console.print(f"[dim]{note}[/dim]")
        total = s.expected_frames
        if cfg.max_frames is not None and total is not None:
            total = min(total, cfg.max_frames)
        progress.update(task, total=total)
        progress.start()
        state["t0"] = time.perf_counter()

    def frame(_: FrameResult) -> None:
        state["n"] += 1
        dt = max(time.perf_counter() - state["t0"], 1e-9)
        progress.update(task, completed=state["n"], rate=f"{state['n'] / dt:.1f} frames/s")

    try:
        return replay_recording(
            recording, cfg, out, make_sinks=replay_sinks, on_start=start, on_frame=frame
        )
    finally:
        if progress.live.is_started:
            progress.stop()


def report(summary: RunSummary, out: Path) -> None:
    """Where the outputs are, how to open them, and the first bookmarks."""
    typer.echo(
        f"replay {summary.status}: {summary.frames} frames ({summary.duration_s:.1f} s of "
        f"recording) in {summary.wall_s:.1f} s, {summary.fps:.1f} frames/s"
    )
    typer.echo(f"  run directory: {out}/  (config.yaml, metrics.json, frames.jsonl, keyframes/)")
    rrd = summary.paths.get("rrd")
    if rrd:
        typer.echo(f"  recording:     {rrd}")
        typer.echo(f"  open it with:  rerun {rrd}")
    if summary.bookmarks:
        # the worst frame of each kind and metric (metrics.json lists them all)
        worst: dict[tuple[str, str], Bookmark] = {}
        for b in summary.bookmarks:
            key = (b.kind, b.metric)
            if key not in worst or (b.value or 0.0) > (worst[key].value or 0.0):
                worst[key] = b
        typer.echo(
            f"  {len(summary.bookmarks)} failure bookmarks (all in metrics.json 'bookmarks'); "
            "the worst of each kind:"
        )
        for b in sorted(worst.values(), key=lambda b: b.frame)[:12]:
            value = "" if b.value is None else f" = {b.value:.3g}"
            typer.echo(
                f"    frame {b.frame:5d}  t = {b.time_s:7.2f} s  {b.kind}: {b.metric}{value}"
            )


def batch(
    recordings: list[Path],
    cfg: ReplayConfig,
    out: Path,
    executor: str | None,
    workers: int,
    ray_address: str | None,
) -> None:
    """`replay --each`: one run per recording where the executor says, a line as each ends,
    then the combined compare table; exit 1 when a recording failed."""
    from vilam_viz.executors import ExecutorSpec
    from vilam_viz.figures.compare import write_compare_tables
    from vilam_viz.lazy import import_frozen
    from vilam_viz.models.factory import check_named_models
    from vilam_viz.replay.batch import batch_replay, run_names
    from vilam_viz.replay.run import named_students

    import_frozen("rerun")  # as `run_with_progress` does
    from vilam_viz.viz import replay_sinks

    for p in recordings:
        if not p.exists():
            raise ConfigError(f"{p}: no such recording")
    spec = ExecutorSpec.resolve(executor, workers, ray_address, default="local")
    check_named_models(cfg.models, named_students(cfg))  # before any run starts (teacher too)
    typer.echo(f"replay --each: {len(recordings)} recordings on {spec.describe()} -> {out}/")
    width = max(len(n) for n in run_names(recordings))

    def line(name: str, r: dict) -> None:
        if r.get("status") == "complete":
            typer.echo(
                f"  {name:{width}s}  {r['frames']:5d} frames  {r['wall_s']:6.1f} s  "
                f"{r.get('fps', 0):5.1f} frames/s"
            )
        else:
            typer.echo(f"  {name:{width}s}  {str(r.get('status')).upper()}: {r.get('error', '')}")

    summary = batch_replay(
        recordings,
        cfg,
        out,
        spec,
        on_run=line,
        make_sinks=replay_sinks,
        summarise=write_compare_tables,
    )
    typer.echo(
        f"{len(summary.runs) - len(summary.failed)} of {len(recordings)} recordings replayed in "
        f"{summary.wall_s:.1f} s; runs in {out}/<name>/, status of each in {out}/batch.json"
    )
    if "compare" in summary.paths:
        typer.echo(f"compare table: {summary.paths['compare']} (.csv beside it)")
        typer.echo("")
        typer.echo((out / "compare.md").read_text(encoding="utf-8"))
    if summary.failed:
        raise typer.Exit(1)


# The options of `replay`, one alias each, so the command's signature reads as a list.
RecordingsArg = Annotated[
    list[Path],
    typer.Argument(
        help="Recording (.bag, rosbag2 folder, .mcap, .db3); several .bag files are the "
        "parts of one split recording, merged by time into one run."
    ),
]
OutOpt = Annotated[
    Path | None,
    typer.Option("--out", "-o", help="Run directory (default: runs/<recording name>/)."),
]
VariantsOpt = Annotated[
    str | None,
    typer.Option(
        "--variants",
        help="Ablations on one shared timeline under /runs/<variant>/, e.g. full,no_history.",
    ),
]
VlmOpt = Annotated[
    str | None,
    typer.Option(
        "--vlm",
        help="VLM target: oracle (ground truth, synthetic recordings only: a stand-in, not a "
        "VLM), cache (--annotations FILE), none, or auto.",
    ),
]
AnnotationsOpt = Annotated[
    Path | None,
    typer.Option("--annotations", help="Annotation cache from `vilam-viz annotate`."),
]
TeacherOpt = Annotated[
    Path | None,
    typer.Option("--teacher", help="Teacher checkpoint (VANP .pth or project dir)."),
]
StudentOpt = Annotated[
    Path | None,
    typer.Option(
        "--student",
        help="ViLAM student: a `vilam-viz distill --out` folder (its best/), an adapter "
        "folder or a merged checkpoint.",
    ),
]
MaxFramesOpt = Annotated[
    int | None, typer.Option("--max-frames", help="Stop after this many frames.")
]
NoRrdOpt = Annotated[bool, typer.Option("--no-rrd", help="Skip the Rerun recording.")]
EachOpt = Annotated[
    bool,
    typer.Option(
        "--each",
        help="Batch: every RECORDING is its own run, in --out/<name>/ (default --out "
        "runs/batch/), plus one combined compare table (compare.md, .csv) and batch.json.",
    ),
]
EachExecutorOpt = Annotated[str | None, executor_opt("With --each: ")]
EachWorkersOpt = Annotated[int, workers_opt("With --each: processes (or a local Ray's CPUs).")]
EachRayAddressOpt = Annotated[str | None, ray_address_opt("With --each: ")]


@app.command("replay")
def replay_cmd(
    recordings: RecordingsArg,
    out: OutOpt = None,
    variants: VariantsOpt = None,
    vlm: VlmOpt = None,
    annotations: AnnotationsOpt = None,
    teacher: TeacherOpt = None,
    student: StudentOpt = None,
    max_frames: MaxFramesOpt = None,
    no_rrd: NoRrdOpt = False,
    each: EachOpt = False,
    executor: EachExecutorOpt = None,
    workers: EachWorkersOpt = 1,
    ray_address: EachRayAddressOpt = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Replay RECORDING (one, or the parts of a split one): per frame the teacher map, the VLM
    target, the student map(s), a plan per method and the metrics against the human; writes
    replay.rrd, metrics.json, config.yaml, and states what the recording had, what was derived
    and what could not be computed (the inputs statement).

    Ctrl-C stops early and keeps everything replayed so far (valid .rrd, metrics.json).
    """
    cfg = apply_options(
        _load_replay_config(config, set_ or []),
        variants=variants,
        vlm=vlm,
        annotations=annotations,
        teacher=teacher,
        student=student,
        max_frames=max_frames,
        no_rrd=no_rrd,
    )
    if each:
        batch(recordings, cfg, out or Path("runs") / "batch", executor, workers, ray_address)
        return
    if executor is not None or ray_address is not None or workers != 1:
        raise ConfigError("--executor, --workers and --ray-address go with --each (a batch)")
    _replay_one(recordings, cfg, out)


def _load_replay_config(config: Path | None, sets: list[str]) -> ReplayConfig:
    """The replay config from the preset, --config and --set; a recording YAML
    (configs/recording/X.yaml) is read as the `recording:` section."""
    from vilam_viz.recording.options import load_with_recording
    from vilam_viz.replay.config import REPLAY_PRESET, ReplayConfig

    return load_with_recording(ReplayConfig, config, sets, preset=REPLAY_PRESET)


def _replay_one(recordings: list[Path], cfg: ReplayConfig, out: Path | None) -> None:
    """One run of RECORDING (or the parts of a split one) into --out (default
    runs/<recording name>/), reported; exit 130 when Ctrl-C stopped it."""
    recording: Path | list[Path] = recordings[0] if len(recordings) == 1 else list(recordings)
    out = out or Path("runs") / recordings[0].name.split(".")[0]
    summary = run_with_progress(recording, cfg, out)
    report(summary, out)
    if summary.status == "interrupted":
        raise typer.Exit(130)
