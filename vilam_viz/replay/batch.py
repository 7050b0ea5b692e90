"""Batch replay: many recordings, one run folder each, run where an executor says, then `batch.json` and
what the caller makes of the complete runs (the CLI: one combined `compare` table)."""

# Batch replay: many recordings, one run folder each (`<out>/<recording name>/`, as `vilam-viz
# replay` writes it), run where an executor says (this process, local processes, Ray), then one
# combined `compare` table of all of them (`<out>/compare.md`, `.csv`) and `<out>/batch.json`.
#
# One recording is the unit of work: `replay_task` replays it with the models its worker keeps
# (`ReplayStacks`, loaded once per worker). On Ray it runs in a scratch folder on the worker's
# node and the run folder comes back as files, installed here whole (no shared file system
# needed). A recording that fails is reported in batch.json and the others go on.

from __future__ import annotations

import json
import logging
import shutil
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vilam_viz.config import atomic_folder, atomic_write_bytes, atomic_write_text
from vilam_viz.errors import VilamError
from vilam_viz.executors import ExecutorSpec, WorkerDied, run_tasks, this_worker
from vilam_viz.replay.config import ReplayConfig
from vilam_viz.replay.run import MakeSinks

__all__ = ["BatchSummary", "ReplayStacks", "batch_replay", "replay_task", "run_names"]

log = logging.getLogger(__name__)

BATCH_NAME = "batch.json"
# What the caller does with the complete runs at the end (out, run folders) -> {name: path written}.
Summarise = Callable[[Path, Sequence[Path]], dict[str, str]]


class ReplayStacks:
    """The MethodStacks one worker built, by (config, VLM source, methods): models loaded once
    per worker (kept in `executors.this_worker()` between the recordings it replays; a stack
    that calibrated int8 on its recording is not kept)."""

    def __init__(self) -> None:
        self.stacks: dict[str, Any] = {}


def run_names(recordings: Sequence[Path]) -> list[str]:
    """A run folder name per recording: its name up to the first dot, made unique (-2, -3)."""
    names: list[str] = []
    for p in recordings:
        base = Path(p).name.split(".")[0] or "run"
        name, k = base, 1
        while name in names:
            k += 1
            name = f"{base}-{k}"
        names.append(name)
    return names


def _stack_for(recording: Path, cfg: ReplayConfig) -> Any:
    """The recording's MethodStack from this worker's `ReplayStacks` (built as
    `replay_recording` would: the VLM source depends on whether the recording has ground
    truth), reset."""
    from vilam_viz.recording import open_recording
    from vilam_viz.replay.run import build_stack, run_methods

    with open_recording(recording, cfg.recording) as rec:
        first = next(iter(rec.frames()), None)
    if first is None:
        return None  # replay_recording says why
    source, methods, _ = run_methods(cfg, first.ground_truth is not None)
    key = f"{cfg.model_dump_json()}|{source}|{','.join(methods)}"
    kept = this_worker().get(ReplayStacks).stacks
    stack = kept.get(key)
    if stack is None:
        stack = build_stack(cfg, source, methods, recording)
        # a stack whose stream calibrated int8 on this recording's first frames serves this
        # recording only (each run calibrates on its own frames): not kept for the others
        if stack.attention is None or stack.attention.int8_check is None:
            kept[key] = stack
    stack.reset()
    return stack


def _files(root: Path) -> dict[str, bytes]:
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not p.name.endswith(".tmp")
    }


def replay_task(
    recording: str, cfg: ReplayConfig, run_dir: str, ship: bool, make_sinks: MakeSinks | None
) -> dict[str, Any]:
    """Replay one recording into `run_dir` (or, with `ship`, into a scratch folder whose files
    come back in the result under 'files'); never raises for a recording's own problems.
    `make_sinks` as for `replay_recording` (a module-level function: it travels by name)."""
    from vilam_viz.replay.run import replay_recording

    path, target = Path(recording), Path(run_dir)
    scratch = Path(tempfile.mkdtemp(prefix="vilam-replay-")) if ship else None
    if scratch is not None:
        target = scratch / target.name
    t0 = time.perf_counter()
    try:
        summary = replay_recording(
            path, cfg, target, stack=_stack_for(path, cfg), make_sinks=make_sinks
        )
        result: dict[str, Any] = {
            "status": summary.status,
            "frames": summary.frames,
            "fps": round(summary.fps, 2),
        }
    except VilamError as err:
        result = {"status": "failed", "error": str(err)}
    result["wall_s"] = round(time.perf_counter() - t0, 3)
    if scratch is not None:
        result["files"] = _files(scratch)
        shutil.rmtree(scratch, ignore_errors=True)
    return result


def _install(out: Path, files: dict[str, bytes]) -> None:
    """Each top-level folder of `files` (a run, its `.failed`) put into `out` whole: written
    beside it under a temporary name, then swapped in for the old one."""
    tops = sorted({rel.split("/", 1)[0] for rel in files})
    for top in tops:
        with atomic_folder(out / top) as tmp:
            for rel, data in files.items():
                if rel.split("/", 1)[0] == top:
                    atomic_write_bytes(tmp / rel.split("/", 1)[1], data)


@dataclass
class BatchSummary:
    """What a batch did: each recording's outcome (by run name) and the files written."""

    out: Path
    runs: dict[str, dict[str, Any]] = field(default_factory=dict)
    wall_s: float = 0.0
    paths: dict[str, str] = field(default_factory=dict)

    @property
    def failed(self) -> list[str]:
        """The runs that did not complete, by name."""
        return [n for n, r in self.runs.items() if r.get("status") != "complete"]


def batch_replay(
    recordings: Sequence[Path],
    cfg: ReplayConfig,
    out: Path,
    executor: ExecutorSpec | None = None,
    on_run: Callable[[str, dict[str, Any]], None] | None = None,
    make_sinks: MakeSinks | None = None,
    summarise: Summarise | None = None,
) -> BatchSummary:
    """Replay each recording into `out/<name>/`, then hand the complete runs to `summarise`;
    `make_sinks` adds the Rerun recording (`vilam_viz.viz.replay_sinks`) and `summarise` the
    combined compare table (`vilam_viz.figures.compare.write_compare_tables`), as the CLI passes."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    executor = executor or ExecutorSpec()
    names = run_names(recordings)
    ship = executor.kind == "ray"
    calls = [
        (str(p), cfg, str(out / n), ship, make_sinks)
        for p, n in zip(recordings, names, strict=True)
    ]
    summary = BatchSummary(out)
    t0 = time.perf_counter()
    try:
        for i, res in run_tasks(executor, replay_task, calls):
            if isinstance(res, WorkerDied):
                res = {"status": "killed", "error": f"the worker replaying it died ({res})"}
            files = res.pop("files", None)
            if files:
                _install(out, files)
            summary.runs[names[i]] = {"recording": str(recordings[i]), **res}
            if on_run is not None:
                on_run(names[i], summary.runs[names[i]])
    finally:
        summary.wall_s = time.perf_counter() - t0
        summary.runs = {n: summary.runs[n] for n in names if n in summary.runs}  # given order
        summary.paths = _write_outputs(out, summary, summarise)
    return summary


def _write_outputs(out: Path, summary: BatchSummary, summarise: Summarise | None) -> dict[str, str]:
    runs = summary.runs
    atomic_write_text(out / BATCH_NAME, json.dumps({"runs": runs}, indent=1) + "\n")
    paths = {"batch": str(out / BATCH_NAME)}
    done = [out / n for n, r in runs.items() if r.get("status") == "complete"]
    if done and summarise is not None:
        paths.update(summarise(out, done))
    return paths
