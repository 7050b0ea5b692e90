"""Running the grid: which episodes are missing, a process pool over them, resume, kill reports."""

# Each episode writes its own record (`episodes/<id>.json`, atomically), so resuming is reading the
# folder: records made under the same episode config are kept, everything else runs. A process
# killed mid-episode leaves its `<id>.started` marker and no record; the scheduler reports that
# episode as killed (a record with status 'killed', retried by the next run). A pool whose worker
# dies is rebuilt for the remaining episodes. `concurrent.futures` does the pooling; on Ray
# (`executor.kind == "ray"`) the same unit runs in a scratch folder on the worker's node and its
# files come back to be written here, so the cluster needs no shared file system. Pool workers die
# with the command (parent-death signal and a watchdog); one run at a time holds `out/.lock`, and
# temporary files a killed run left behind are removed when the next run starts.

from __future__ import annotations

import fcntl
import logging
import os
import shutil
import signal
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vilam_viz.config import atomic_write_bytes
from vilam_viz.core.config import TEACHER_MAP
from vilam_viz.errors import EvalError
from vilam_viz.evaluate.config import EvaluateConfig
from vilam_viz.evaluate.episode import (
    STATUS_KILLED,
    STATUS_OK,
    EpisodeSpec,
    MethodStacks,
    expert_file,
    load_record,
    model_map,
    models_digest,
    record_file,
    run_episode,
    run_episodes_lockstep,
    run_expert,
    started_file,
    world_fields,
    write_json,
)
from vilam_viz.executors import (
    ExecutorSpec,
    WorkerDied,
    die_with_parent,
    ray_map,
    ray_session,
    this_worker,
    worker_context,
    worker_environment,
)
from vilam_viz.rundirs import pid_alive, write_config

__all__ = [
    "EvalSummary",
    "finished_records",
    "lockstep_order",
    "plan_episodes",
    "remote_episode",
    "remote_expert",
    "remove_dead_scratch",
    "remove_leftovers",
    "run_evaluation",
]

log = logging.getLogger(__name__)

ProgressFn = Callable[[dict[str, Any]], None]


@dataclass
class EvalSummary:
    """What one `run_evaluation` call did."""

    out: Path
    planned: int
    reused: int = 0
    ran: int = 0
    crashed: list[str] = field(default_factory=list)
    killed: list[str] = field(default_factory=list)
    killed_before: list[str] = field(default_factory=list)  # markers left by an earlier run
    wall_s: float = 0.0
    paths: dict[str, str] = field(default_factory=dict)
    label: str = "reduced"


def plan_episodes(cfg: EvaluateConfig) -> list[EpisodeSpec]:
    """Every (scenario, trial, method) of the grid; trial k uses seed first_seed + k."""
    return [
        EpisodeSpec(sc, t, m, cfg.first_seed + t)
        for t in range(cfg.trials)
        for sc in cfg.scenarios
        for m in cfg.methods.run
    ]


def finished_records(
    cfg: EvaluateConfig, out: Path, specs: list[EpisodeSpec]
) -> dict[str, dict[str, Any]]:
    """Records of `specs` that are done under this config (status ok), by episode id."""
    hashes = cfg.episode_hashes()
    digests = {m: models_digest(cfg, m) for m in {s.method for s in specs}}
    done = {}
    for s in specs:
        r = load_record(record_file(out, s))
        if r is None or r.get("status") != STATUS_OK or r.get("config_hash") not in hashes:
            continue
        # (a record from before model digests were recorded has none: it is kept)
        if r.get("models_digest", digests[s.method]) != digests[s.method]:
            log.warning("episode %s: its model files changed since; running it again", s.id)
            continue
        done[s.id] = r
    return done


def _check_out(cfg: EvaluateConfig, out: Path) -> None:
    """Refuse a folder holding episodes of another episode config (they would mix in the table)."""
    hashes = cfg.episode_hashes()
    folder = out / "episodes"
    if not folder.is_dir():
        return
    for p in sorted(folder.glob("*.json")):
        r = load_record(p)
        if r is not None and r.get("config_hash") not in (None, *hashes):
            raise EvalError(
                f"{p}: made under another episode config (hash {r.get('config_hash')}, now "
                f"{hashes[0]}); "
                "use a new --out, or remove that folder's episodes/ to start over"
            )


def _killed(cfg: EvaluateConfig, out: Path, spec: EpisodeSpec, why: str) -> dict[str, Any]:
    rec = {
        **spec.to_dict(),
        "id": spec.id,
        **world_fields(cfg),
        "config_hash": cfg.episode_hash(),
        "status": STATUS_KILLED,
        "error": why,
    }
    write_json(record_file(out, spec), rec)
    started_file(out, spec).unlink(missing_ok=True)
    return rec


# What a pool worker imports to run episodes, loaded once by the forkserver that forks the workers
# (`executors.worker_context`): a worker starts with them loaded instead of importing them (torch
# included) again, so N workers on a few cores do not each pay the imports.
# The model modules (torch) only where a method of the run plans on a model's map: a LiDAR-only
# or oracle-only run's workers never import torch.
WORKER_PRELOAD = (
    "vilam_viz.evaluate.schedule",
    "vilam_viz.evaluate.closed_loop",
    "vilam_viz.core.stack",
    "vilam_viz.core.step",
    "vilam_viz.sim.env",
    "vilam_viz.metrics",
)
MODEL_PRELOAD = (
    "vilam_viz.models.factory",
    "vilam_viz.models.streaming",
    "safetensors.torch",  # what the model loading imports lazily
)


def _model_maps(cfg: EvaluateConfig) -> set[str]:
    """The maps the run's methods plan on that a model makes (the teacher's, students'), not
    the VLM oracle's; empty for a LiDAR-only run."""
    return {k for m in cfg.methods.run if (k := model_map(cfg, m)) is not None}


def _init_worker(parent_pid: int, env: dict[str, str]) -> None:
    die_with_parent(parent_pid)  # a kill -9 of the command must not leave workers running
    worker_environment(env)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")


def _expert_job(cfg: EvaluateConfig, sc: int, trial: int, seed: int, out: Path) -> None:
    run_expert(cfg, sc, trial, seed, out, this_worker().get(MethodStacks))


def _episodes_job(cfg: EvaluateConfig, specs: list[EpisodeSpec], out: Path) -> list[dict]:
    """A pool job: `specs` one at a time, or in lockstep with `cfg.lockstep` slots, with the
    stacks this worker process keeps between its jobs."""
    stacks = this_worker().get(MethodStacks)
    if cfg.lockstep:
        return list(run_episodes_lockstep(cfg, specs, out, cfg.lockstep, stacks))
    return [run_episode(cfg, s, out, stacks) for s in specs]


def lockstep_order(specs: list[EpisodeSpec]) -> list[EpisodeSpec]:
    """Episodes grouped by method (stable), so the slots of a lockstep worker hold one method's
    episodes, whose observations share one model call."""
    methods = list(dict.fromkeys(s.method for s in specs))
    return sorted(specs, key=lambda s: methods.index(s.method))


def _chunks(cfg: EvaluateConfig, specs: list[EpisodeSpec], workers: int) -> list[list[EpisodeSpec]]:
    """The pool's jobs: one episode each, or for lockstep each method's episodes split evenly
    over the workers (each job fills its slots from its own list)."""
    if not cfg.lockstep:
        return [[s] for s in specs]
    jobs: list[list[EpisodeSpec]] = []
    for method in dict.fromkeys(s.method for s in specs):
        mine = [s for s in specs if s.method == method]
        size = max(cfg.lockstep, -(-len(mine) // workers))
        jobs += [mine[i : i + size] for i in range(0, len(mine), size)]
    return jobs


def _run_pool(
    cfg: EvaluateConfig,
    out: Path,
    todo: list[EpisodeSpec],
    summary: EvalSummary,
    on_episode: ProgressFn | None,
) -> None:
    # forked from a server that only imported modules: no torch/rerun/rich state is inherited
    preload = WORKER_PRELOAD + (MODEL_PRELOAD if _model_maps(cfg) else ())
    ctx = worker_context(preload + (("vilam_viz.viz",) if cfg.rerun.enabled else ()))
    remaining = list(todo)
    experts_done = False
    while remaining:
        started_at = time.time()
        broken = False
        with ProcessPoolExecutor(
            cfg.workers,
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(os.getpid(), dict(os.environ)),
        ) as pool:
            if not experts_done:  # each trial's expert once, before the episodes that use it
                jobs = {
                    (s.scenario, s.trial, s.seed)
                    for s in remaining
                    if load_record(expert_file(out, s.scenario, s.trial)) is None
                }
                try:
                    for f in as_completed([pool.submit(_expert_job, cfg, *j, out) for j in jobs]):
                        f.result()
                except BrokenProcessPool:
                    broken = True
                experts_done = True
            futs: dict[Future[list[dict[str, Any]]], list[EpisodeSpec]] = {}
            if not broken:
                futs = {
                    pool.submit(_episodes_job, cfg, chunk, out): chunk
                    for chunk in _chunks(cfg, remaining, cfg.workers)
                }
            procs: dict[int, Any] = {}
            try:
                for fut in as_completed(futs):
                    try:
                        recs = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        # (private, read-only: which worker died, which the pool then stopped)
                        procs = dict(getattr(pool, "_processes", None) or {})
                        break
                    by_id = {s.id: s for s in futs[fut]}
                    for rec in recs:
                        remaining.remove(by_id[rec["id"]])
                        _count(summary, rec)
                        if on_episode is not None:
                            on_episode(rec)
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
        if not broken:
            break
        _after_broken_pool(cfg, out, remaining, summary, procs, started_at, on_episode)


def _after_broken_pool(
    cfg: EvaluateConfig,
    out: Path,
    remaining: list[EpisodeSpec],
    summary: EvalSummary,
    procs: dict[int, Any],
    started_at: float,
    on_episode: ProgressFn | None,
) -> None:
    """A worker died (killed, out of memory, crashed). The episodes in flight left markers; the
    one whose worker died is reported killed (and leaves `remaining`), the others (their workers
    stopped by the broken pool: SIGTERM) stay in `remaining` to run again in a new pool."""
    in_flight = [
        s
        for s in remaining
        if started_file(out, s).exists() and started_file(out, s).stat().st_mtime >= started_at - 1
    ]
    stopped = {pid for pid, p in procs.items() if p.exitcode == -signal.SIGTERM}
    hit = [s for s in in_flight if _marker_pid(out, s) not in stopped]
    for s in in_flight:
        if s not in hit:
            started_file(out, s).unlink(missing_ok=True)
    for s in hit:
        rec = _killed(cfg, out, s, "the worker process running it died (killed)")
        remaining.remove(s)
        summary.killed.append(s.id)
        log.error("episode %s: worker process died; reported as killed", s.id)
        if on_episode is not None:
            on_episode(rec)
    if not in_flight:
        raise EvalError(f"{out}: the worker pool broke and no episode was in progress")


# -- Ray: the unit runs in a scratch folder on the worker's node; its files come back ----------


def _scratch_files(scratch: Path) -> dict[str, bytes]:
    return {
        p.relative_to(scratch).as_posix(): p.read_bytes()
        for p in sorted(scratch.rglob("*"))
        if p.is_file() and not p.name.startswith(".") and p.suffix != ".started"
    }


def remote_expert(cfg: EvaluateConfig, sc: int, trial: int, seed: int) -> dict[str, bytes]:
    """`run_expert` in a scratch folder; returns its files (relative path -> bytes)."""
    with tempfile.TemporaryDirectory(prefix="vilam-expert-") as d:
        run_expert(cfg, sc, trial, seed, Path(d), this_worker().get(MethodStacks))
        return _scratch_files(Path(d))


def remove_dead_scratch(root: Path | None = None) -> list[Path]:
    """Scratch folders of episodes whose worker died mid-episode (its marker names a pid that
    is gone: a killed worker cannot remove its own), from this node's temporary folder."""
    gone = []
    for d in Path(root or tempfile.gettempdir()).glob("vilam-episode-*"):
        for marker in d.glob("episodes/*.started"):
            pid = (load_record(marker) or {}).get("pid")
            if isinstance(pid, int) and not pid_alive(pid):
                shutil.rmtree(d, ignore_errors=True)
                gone.append(d)
                break
    return gone


def remote_episode(
    cfg: EvaluateConfig, spec: EpisodeSpec, expert: bytes | None
) -> tuple[dict[str, Any], dict[str, bytes]]:
    """`run_episode` in a scratch folder holding the trial's expert record; returns the record
    and the files it wrote (the record itself and the .rrd), relative to the folder. Scratch
    folders that killed workers left on this node are removed first."""
    remove_dead_scratch()
    with tempfile.TemporaryDirectory(prefix="vilam-episode-") as d:
        scratch = Path(d)
        if expert is not None:
            atomic_write_bytes(expert_file(scratch, spec.scenario, spec.trial), expert)
        rec = run_episode(cfg, spec, scratch, this_worker().get(MethodStacks))
        files = _scratch_files(scratch)
        files.pop(expert_file(Path("."), spec.scenario, spec.trial).as_posix(), None)
        return rec, files


def _write_back(out: Path, files: dict[str, bytes]) -> None:
    for rel, data in files.items():
        atomic_write_bytes(out / rel, data)


def _run_ray(
    cfg: EvaluateConfig,
    out: Path,
    todo: list[EpisodeSpec],
    summary: EvalSummary,
    on_episode: ProgressFn | None,
    executor: ExecutorSpec,
) -> None:
    with ray_session(executor) as ray:
        jobs = sorted(
            {
                (s.scenario, s.trial, s.seed)
                for s in todo
                if load_record(expert_file(out, s.scenario, s.trial)) is None
            }
        )
        for _, files in ray_map(ray, remote_expert, [(cfg, *j) for j in jobs]):
            if isinstance(files, WorkerDied):
                raise EvalError(f"{out}: a Ray worker died computing an expert path ({files})")
            _write_back(out, files)
        calls = []
        for s in todo:
            ef = expert_file(out, s.scenario, s.trial)
            calls.append((cfg, s, ef.read_bytes() if ef.is_file() else None))
        for i, result in ray_map(ray, remote_episode, calls):
            spec = todo[i]
            if isinstance(result, WorkerDied):
                rec = _killed(cfg, out, spec, f"the Ray worker running it died ({result})")
                summary.killed.append(spec.id)
                log.error("episode %s: Ray worker died; reported as killed", spec.id)
            else:
                rec, files = result
                _write_back(out, files)
                _count(summary, rec)
            if on_episode is not None:
                on_episode(rec)


# -- one run at a time per folder; what a killed run left behind -----------------------------


def _lock(out: Path) -> int:
    """Hold `out/.lock` for the run (released when the process ends, however it ends)."""
    fd = os.open(out / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        os.close(fd)
        raise EvalError(f"{out}: another evaluate run is writing this folder") from err
    return fd


def remove_leftovers(out: Path) -> list[Path]:
    """Delete the temporary files (`.<name>.*.tmp`) a killed run left in `out`; call it only
    while holding the folder's lock. Returns what was removed."""
    gone = []
    for p in sorted(out.rglob(".*.tmp")):
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
        gone.append(p)
    if gone:
        log.warning("%s: removed %d temporary file(s) left by an interrupted run", out, len(gone))
    return gone


def _marker_pid(out: Path, spec: EpisodeSpec) -> int | None:
    r = load_record(started_file(out, spec))
    return None if r is None else r.get("pid")


def _count(summary: EvalSummary, rec: dict[str, Any]) -> None:
    summary.ran += 1
    if rec.get("status") != STATUS_OK:
        summary.crashed.append(str(rec.get("id")))


def run_evaluation(
    cfg: EvaluateConfig,
    out: Path,
    *,
    on_start: Callable[[int, int], None] | None = None,
    on_episode: ProgressFn | None = None,
    write_outputs: bool = True,
    executor: ExecutorSpec | None = None,
) -> EvalSummary:
    """Run every missing episode of the grid into `out`, then write the tables and figures.

    `executor` says where episodes run (default: this process for `cfg.workers` = 1, else a
    pool of that many processes); `on_start(total, already_done)` and `on_episode(record)`
    report progress.
    """
    out = Path(out)
    executor = executor or ExecutorSpec.resolve(None, cfg.workers)
    # a model the user named that cannot be used stops here, not in every episode (a run of
    # LiDAR-only and oracle methods has none to check, and does not import torch for it)
    maps = _model_maps(cfg)
    if maps:
        from vilam_viz.models.factory import check_named_models

        check_named_models(
            cfg.models,
            sorted(k for k in maps if k in cfg.models.students),
            needs_teacher=TEACHER_MAP in maps,
        )
    out.mkdir(parents=True, exist_ok=True)
    lock = _lock(out)
    try:
        return _run_locked(cfg, out, on_start, on_episode, write_outputs, executor)
    finally:
        os.close(lock)


def _run_locked(
    cfg: EvaluateConfig,
    out: Path,
    on_start: Callable[[int, int], None] | None,
    on_episode: ProgressFn | None,
    write_outputs: bool,
    executor: ExecutorSpec,
) -> EvalSummary:
    _check_out(cfg, out)
    remove_leftovers(out)
    write_config(cfg, out)
    t0 = time.perf_counter()
    specs = plan_episodes(cfg)
    done = finished_records(cfg, out, specs)
    todo = [s for s in specs if s.id not in done]
    for s in specs:  # a kill between writing a record and removing its marker leaves the marker
        if s.id in done:
            started_file(out, s).unlink(missing_ok=True)
    summary = EvalSummary(out=out, planned=len(specs), reused=len(done), label=cfg.run_label())
    for s in todo:
        if started_file(out, s).exists():
            summary.killed_before.append(s.id)
            log.warning("episode %s was killed in an earlier run; running it again", s.id)
    if on_start is not None:
        on_start(len(specs), len(done))
    if cfg.lockstep:
        if executor.kind == "ray":
            raise EvalError("lockstep runs on this machine's processes, not on Ray (lockstep=0)")
        todo = lockstep_order(todo)
    try:
        if executor.kind == "ray" and todo:
            _run_ray(cfg, out, todo, summary, on_episode, executor)
        elif executor.kind == "local" or executor.workers == 1 or len(todo) <= 1:
            stacks = MethodStacks()  # this run's: its models go when it ends
            records = (
                run_episodes_lockstep(cfg, todo, out, cfg.lockstep, stacks)
                if cfg.lockstep
                else (run_episode(cfg, s, out, stacks) for s in todo)
            )
            for rec in records:
                _count(summary, rec)
                if on_episode is not None:
                    on_episode(rec)
        else:
            pool_cfg = cfg
            if cfg.workers != executor.workers:
                pool_cfg = cfg.model_copy(update={"workers": executor.workers})
            _run_pool(pool_cfg, out, todo, summary, on_episode)
    finally:
        summary.wall_s = time.perf_counter() - t0
        if write_outputs:
            from vilam_viz.evaluate.report import write_report

            summary.paths = write_report(cfg, out, specs)
    return summary
