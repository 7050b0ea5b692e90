"""`vilam-viz evaluate`: the paper's table in closed loop on the simulated scenarios (episodes in
parallel processes, resumable), into a folder with the tables, episodes.jsonl, figures and .rrd."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from vilam_viz.cli.app import ConfigOpt, SetOpt, app, executor_opt, ray_address_opt, workers_opt
from vilam_viz.errors import ConfigError

if TYPE_CHECKING:
    from vilam_viz.core.config import ModelsConfig
    from vilam_viz.evaluate.config import EvaluateConfig
    from vilam_viz.evaluate.schedule import EvalSummary
    from vilam_viz.executors import ExecutorSpec


def _ints(text: str, option: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError as err:
        raise ConfigError(
            f"{option} {text!r}: expected comma-separated numbers, e.g. 1,2,3,4"
        ) from err


def apply_options(
    cfg: EvaluateConfig,
    *,
    scenarios: str | None = None,
    trials: int | None = None,
    methods: str | None = None,
    workers: int | None = None,
    time_limit: float | None = None,
    no_rrd: bool = False,
    record_frames: bool = False,
    world: str | None = None,
    lockstep: int | None = None,
) -> EvaluateConfig:
    """Command-line options over the loaded config (validated like `--set`)."""
    from vilam_viz.config import validate_config
    from vilam_viz.evaluate.config import EvaluateConfig

    data = cfg.model_dump()
    if scenarios is not None:
        data["scenarios"] = _ints(scenarios, "--scenarios")
    if trials is not None:
        data["trials"] = trials
    if methods is not None:
        data["methods"]["run"] = [m.strip() for m in methods.split(",") if m.strip()]
    if workers is not None:
        data["workers"] = workers
    if time_limit is not None:
        data["time_limit_s"] = time_limit
    if no_rrd:
        data["rerun"]["enabled"] = False
    if record_frames:
        data["record_frames"] = True
    if world is not None:
        data["world"] = world
    if lockstep is not None:
        data["lockstep"] = lockstep
    return validate_config(EvaluateConfig, data, "command-line options")


def run_with_progress(
    cfg: EvaluateConfig, out: Path, executor: ExecutorSpec | None = None
) -> EvalSummary:
    """`run_evaluation` with a rich progress bar (episodes) and one line per finished episode."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from vilam_viz.evaluate.schedule import run_evaluation

    console = Console(stderr=True)
    progress = Progress(
        TextColumn("[bold]evaluate"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
    )
    task = progress.add_task("episodes", total=None)

    def start(total: int, done: int) -> None:
        if done:
            console.print(f"[dim]resuming: {done} of {total} episodes already done[/dim]")
        progress.update(task, total=total, completed=done)
        progress.start()

    def episode(rec: dict) -> None:
        progress.advance(task)
        m = rec.get("metrics") or {}
        if rec.get("status") == "ok":
            t = m.get("time_to_goal_s") or m.get("duration_s") or 0.0
            progress.console.print(
                f"[dim]{rec['id']:28s} {m.get('outcome', '?'):9s} {t:5.1f} s  "
                f"{rec.get('steps_per_s', 0):5.1f} steps/s[/dim]"
            )
        else:
            progress.console.print(
                f"[red]{rec['id']}: {rec.get('status')}: {rec.get('error')}[/red]"
            )

    try:
        return run_evaluation(cfg, out, on_start=start, on_episode=episode, executor=executor)
    finally:
        if progress.live.is_started:
            progress.stop()


def watch_hint(cfg: EvaluateConfig, out: Path) -> str | None:
    """'rerun …' lines naming an .rrd of this grid that exists (the first in plan order) and,
    when its trial's blueprint exists, all methods of that trial; None when there is none."""
    from vilam_viz.evaluate.episode import load_record, record_file
    from vilam_viz.evaluate.schedule import plan_episodes

    for spec in plan_episodes(cfg):
        rec = load_record(record_file(out, spec))
        rrd = out / str(rec.get("rrd")) if rec and rec.get("rrd") else None
        if rrd is None or not rrd.is_file():
            continue
        hint = f"  watch one: rerun {rrd}"
        rbl = out / "rrd" / f"{spec.trial_id}.rbl"
        if rbl.is_file():
            hint += f"   all methods of a trial: rerun {out / 'rrd'}/{spec.trial_id}_*.rrd {rbl}"
        return hint
    return None


def report(summary: EvalSummary, cfg: EvaluateConfig | None = None) -> None:
    """Print where an evaluation's outputs are and its table."""
    out = summary.out
    typer.echo(
        f"evaluate ({summary.label} grid): {summary.planned} episodes, {summary.reused} reused, "
        f"{summary.ran} run in {summary.wall_s:.1f} s"
    )
    if summary.killed_before:
        typer.echo(f"  killed in an earlier run, run again: {', '.join(summary.killed_before)}")
    if summary.crashed:
        typer.echo(f"  CRASHED: {', '.join(summary.crashed)} (error in episodes/<id>.json)")
    if summary.killed:
        typer.echo(f"  KILLED: {', '.join(summary.killed)} (re-run to retry)")
    typer.echo(
        f"  table:    {out / 'table.md'} (.csv, .tex; with 95 % intervals; details.md: "
        "collisions, proxemics, ViLAM paired with each method)"
    )
    typer.echo(f"  episodes: {out / 'episodes.jsonl'}")
    if "figures" in summary.paths:
        typer.echo(f"  figures:  {out / 'figures'}/scenario<N>.png")
    hint = watch_hint(cfg, out) if cfg is not None and "rrd" in summary.paths else None
    if hint is not None:
        typer.echo(hint)
    md = out / "table.md"
    if md.exists():
        typer.echo("")
        typer.echo(md.read_text(encoding="utf-8"))


# The options of `evaluate`, one alias each, so the command's signature reads as a list.
OutOpt = Annotated[Path, typer.Option("--out", "-o", help="Output folder (re-running it resumes).")]
ScenariosOpt = Annotated[
    str | None, typer.Option("--scenarios", help="Scenario numbers, e.g. 1,2,3,4.")
]
TrialsOpt = Annotated[int | None, typer.Option("--trials", help="Trials per scenario.")]
MethodsOpt = Annotated[
    str | None,
    typer.Option(
        "--methods",
        help="Methods, e.g. dwa_lidar,vlm_online,vanp,vilam_no_history,vilam (vlm_online: "
        "the ground-truth oracle standing in for an online VLM such as CoNVOI).",
    ),
]
WorkersOpt = Annotated[
    int | None, workers_opt("Episodes in parallel (processes, or a local Ray's CPUs).")
]
ExecutorOpt = Annotated[str | None, executor_opt(default="local for 1 worker, else processes")]
RayAddressOpt = Annotated[str | None, ray_address_opt()]
TimeLimitOpt = Annotated[
    float | None,
    typer.Option("--time-limit", help="Episode time limit, s (default: the scenario's)."),
]
NoRrdOpt = Annotated[bool, typer.Option("--no-rrd", help="Skip the per-episode .rrd files.")]
RecordFramesOpt = Annotated[
    bool,
    typer.Option(
        "--record-frames",
        help="Also write each episode's frames and commands to recordings/<episode>.bag "
        "(training data from the states a method reaches: DAgger).",
    ),
]
WorldOpt = Annotated[
    str | None,
    typer.Option(
        "--world",
        help="Which presets the scenario numbers name: a version such as v2 "
        "(configs/scenarios/scenario<N>_v2.yaml, the calibrated worlds) or a folder of "
        "scenario<N>.yaml; default: scenario<N>.yaml (the v1-v4 tables' worlds).",
    ),
]
LockstepOpt = Annotated[
    int | None,
    typer.Option(
        "--lockstep",
        help="Step K episodes together per worker, one batched model call per step "
        "(lockstep=K; 0 = one at a time, the default; docs/evaluation.md).",
    ),
]


@app.command("evaluate")
def evaluate_cmd(
    out: OutOpt = Path("runs/eval"),
    scenarios: ScenariosOpt = None,
    trials: TrialsOpt = None,
    methods: MethodsOpt = None,
    workers: WorkersOpt = None,
    executor: ExecutorOpt = None,
    ray_address: RayAddressOpt = None,
    time_limit: TimeLimitOpt = None,
    no_rrd: NoRrdOpt = False,
    record_frames: RecordFramesOpt = False,
    world: WorldOpt = None,
    lockstep: LockstepOpt = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Closed-loop evaluation on the simulated scenarios: every (scenario, trial, method) runs
    SimEnv until goal, collision, freezing or the time limit; writes table.md/.csv/.tex (the
    paper's layout), episodes.jsonl, figures/ and rrd/. Re-running resumes missing episodes.
    """
    from vilam_viz.executors import ExecutorSpec

    cfg = apply_options(
        _load_evaluate_config(config, set_ or []),
        scenarios=scenarios,
        trials=trials,
        methods=methods,
        workers=workers,
        time_limit=time_limit,
        no_rrd=no_rrd,
        record_frames=record_frames,
        world=world,
        lockstep=lockstep,
    )
    spec = ExecutorSpec.resolve(executor, cfg.workers, ray_address)
    hint = world_models_hint(cfg)
    if hint is not None:
        from rich.console import Console

        Console(stderr=True).print(f"[yellow]{hint}[/yellow]", highlight=False)
    summary = run_with_progress(cfg, out, spec)
    report(summary, cfg)
    if summary.crashed or summary.killed:
        raise typer.Exit(1)


def world_models_hint(cfg: EvaluateConfig) -> str | None:
    """A line for a run in a named world whose own config (configs/evaluate_<world>.yaml) sets
    other model files than the run's: e.g. `--world v2` alone runs the v1-v4 sample models in
    the v2 worlds, where the v2 table ran the models rebuilt on them. None when they agree, for
    the default world and for a world folder."""
    from vilam_viz.config import CONFIGS_DIR, load_config
    from vilam_viz.evaluate.config import EVALUATE_PRESET, EvaluateConfig
    from vilam_viz.sim.config import is_world_folder

    if cfg.world is None or is_world_folder(cfg.world):
        return None
    own = CONFIGS_DIR / f"evaluate_{cfg.world}.yaml"
    if not own.is_file():
        return None
    theirs = load_config(EvaluateConfig, own, [], preset=EVALUATE_PRESET).models

    def files(m: ModelsConfig) -> tuple[object, ...]:
        students = sorted((k, str(v.adapters), str(v.checkpoint)) for k, v in m.students.items())
        return (m.teacher.checkpoint, *students)

    if files(cfg.models) == files(theirs):
        return None
    teacher = cfg.models.teacher.checkpoint or "none: random weights"
    return (
        f"note: world {cfg.world} runs here with the models of this config (teacher {teacher}); "
        f"the sample models rebuilt on it are in configs/{own.name}: --config configs/{own.name}"
    )


def _load_evaluate_config(config: Path | None, sets: list[str]) -> EvaluateConfig:
    """The evaluate config from its preset, --config and --set (before the other options)."""
    from vilam_viz.config import load_config
    from vilam_viz.evaluate.config import EVALUATE_PRESET, EvaluateConfig

    return load_config(EvaluateConfig, config, sets, preset=EVALUATE_PRESET)
