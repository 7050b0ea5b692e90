"""One closed-loop episode, the evaluation's unit of work (a plain function of config, scenario,
trial, method and seed, re-runnable: `run_episode`), and the expert reference of its trial."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import os
import time
import traceback
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vilam_viz.config import atomic_write_text
from vilam_viz.core.config import VLM_MAP
from vilam_viz.errors import EvalError
from vilam_viz.evaluate.config import EvaluateConfig
from vilam_viz.groundtruth import GroundTruth
from vilam_viz.metrics import EpisodeMetrics, EpisodeTrace, episode_metrics

if TYPE_CHECKING:
    from vilam_viz.sim.env import SimEnv, TrialCache

__all__ = [
    "EpisodeSpec",
    "MethodStacks",
    "expert_file",
    "load_record",
    "model_map",
    "models_digest",
    "record_file",
    "run_episode",
    "run_episodes_lockstep",
    "run_expert",
    "started_file",
]

log = logging.getLogger(__name__)

STATUS_OK = "ok"
STATUS_CRASHED = "crashed"
STATUS_KILLED = "killed"


@dataclass(frozen=True, order=True)
class EpisodeSpec:
    """Which episode: scenario number, trial index, method, and the simulator seed of the trial."""

    scenario: int
    trial: int
    method: str
    seed: int

    @property
    def trial_id(self) -> str:
        """`s<N>_t<K>`."""
        return f"s{self.scenario}_t{self.trial:02d}"

    @property
    def id(self) -> str:
        """`s<N>_t<K>_<method>`."""
        return f"{self.trial_id}_{self.method}"

    def to_dict(self) -> dict[str, Any]:
        """The spec as a plain dict."""
        return dataclasses.asdict(self)


def record_file(out: Path, spec: EpisodeSpec) -> Path:
    """`episodes/<id>.json` of an episode."""
    return Path(out) / "episodes" / f"{spec.id}.json"


def recording_file(out: Path, spec: EpisodeSpec) -> Path:
    """Where `record_frames` writes an episode's frames (a ROS 1 bag)."""
    return Path(out) / "recordings" / f"{spec.id}.bag"


def started_file(out: Path, spec: EpisodeSpec) -> Path:
    """Marker written when an episode starts and removed when its record is written: one left
    behind means the process running it was killed."""
    return Path(out) / "episodes" / f"{spec.id}.started"


def expert_file(out: Path, scenario: int, trial: int) -> Path:
    """`expert/s<N>_t<K>.json`: the cached expert run of a trial."""
    return Path(out) / "expert" / f"s{scenario}_t{trial:02d}.json"


def load_record(path: Path) -> dict[str, Any] | None:
    """A record file, or None when it is missing or unreadable (then the episode runs again)."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write compact JSON atomically (NaN refused)."""
    atomic_write_text(path, json.dumps(data, separators=(",", ":"), allow_nan=False) + "\n")


def world_fields(cfg: EvaluateConfig) -> dict[str, Any]:
    """What a record says of its world: nothing for the default one (records as before worlds had
    versions), else the world's name and its presets' digest."""
    if cfg.world is None:
        return {}
    return {"world": cfg.world, "world_digest": cfg.world_digest()}


def scenario_sets(cfg: EvaluateConfig) -> list[str]:
    """The scenario overrides an episode runs with (the config's, plus the time limit)."""
    sets = list(cfg.scenario_sets)
    if cfg.time_limit_s is not None:
        sets.append(f"timeout_s={cfg.time_limit_s}")
    return sets


def _xy(poses: np.ndarray) -> list[list[float]]:
    return np.round(np.asarray(poses)[:, :2], 3).tolist()


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _metrics_dict(m: EpisodeMetrics) -> dict[str, Any]:
    d = m.to_dict()
    for k, v in d.items():
        if isinstance(v, float) and not math.isfinite(v):
            d[k] = None
    return d


# -- the expert reference ---------------------------------------------------------------------


def run_expert(
    cfg: EvaluateConfig,
    scenario: int,
    trial: int,
    seed: int,
    out: Path,
    stacks: MethodStacks | None = None,
) -> dict:
    """The expert's ("human") episode of a trial, cached in `expert/`: path, outcome, the world's
    obstacles and goal (for figures) and people tracks; computed when missing. `stacks`: the
    worker's, whose trials the episodes of this trial then share (None: its own)."""
    path = expert_file(out, scenario, trial)
    cached = load_record(path)
    if cached is not None and cached.get("config_hash") in cfg.episode_hashes():
        return cached
    t0 = time.perf_counter()
    env = (stacks or MethodStacks()).sim_env(cfg, scenario, seed, render=False, scan=False)
    frame = env.reset()
    gts: list[GroundTruth] = [frame.ground_truth]  # type: ignore[list-item]
    done = False
    info = None
    while not done:
        frame, done, info = env.step(env.expert_command())
        gts.append(frame.ground_truth)  # type: ignore[arg-type]
    assert info is not None
    trace = EpisodeTrace.from_ground_truth(
        gts, time_limit_s=env.cfg.timeout_s, reached_goal=info.goal_reached
    )
    m = episode_metrics(trace, None, cfg.metrics)
    people: dict[str, list[list[float]]] = {}
    for g in gts[::5]:
        for p in g.people:
            people.setdefault(str(p.id), []).append([round(p.x, 3), round(p.y, 3)])
    rec = {
        "scenario": scenario,
        "trial": trial,
        "seed": seed,
        **world_fields(cfg),
        "config_hash": cfg.episode_hash(),
        "outcome": info.outcome,
        "metrics": _metrics_dict(m),
        "goal": list(env.world.goal),
        "start": list(env.world.start),
        "bounds": list(env.cfg.bounds),
        "obstacles": [dataclasses.asdict(o) for o in env.world.obstacles_gt()],
        "people": people,
        "path": _xy(trace.poses),
        "wall_s": round(time.perf_counter() - t0, 3),
    }
    write_json(path, rec)
    return rec


# -- the model files behind a method ------------------------------------------------------------

_WEIGHT_SUFFIXES = (".safetensors", ".pth", ".pt", ".ckpt", ".yaml", ".json")
_SKIP_NAMES = ("metrics.json", "summary.json")  # training logs beside the weights
FileDigests = dict[tuple[str, int, int], str]  # (path, mtime, size) -> sha256, a worker's memo


def _one_file(p: Path, memo: FileDigests) -> str:
    st = p.stat()
    key = (str(p.resolve()), st.st_mtime_ns, st.st_size)  # a rewritten file is hashed again
    if key not in memo:
        memo[key] = hashlib.sha256(p.read_bytes()).hexdigest()
    return memo[key]


def _file_digest(path: Path, memo: FileDigests) -> str:
    """sha256 of a checkpoint file, or of a checkpoint folder's weight and config files."""
    if path.is_file():
        files = [path]
    else:
        files = sorted(
            p
            for p in path.rglob("*")
            if p.is_file() and p.suffix in _WEIGHT_SUFFIXES and p.name not in _SKIP_NAMES
        )
    h = hashlib.sha256()
    for p in files:
        h.update(f"{p.name}:{_one_file(p, memo)};".encode())
    return h.hexdigest()[:16]


def model_map(cfg: EvaluateConfig, method: str) -> str | None:
    """The map `method` plans on when a model makes it (the teacher's or a student's), else None
    (LiDAR-only, the VLM oracle, or a method the config does not define)."""
    spec = cfg.methods.specs.get(method)
    return None if spec is None or spec.map is None or spec.map == VLM_MAP else spec.map


def models_digest(cfg: EvaluateConfig, method: str, memo: FileDigests | None = None) -> str:
    """A digest of the model files `method` loads ('' for LiDAR-only and oracle methods);
    `memo`: the caller's file digests, kept between calls (None: every file hashed)."""
    # The episode hash covers config values (checkpoint paths), not the files behind them; a record
    # whose models changed since (a retrained student at the same path) is run again.
    from vilam_viz.config import resolve_path
    from vilam_viz.core.config import TEACHER_MAP

    key = model_map(cfg, method)
    if key is None:
        return ""
    paths = [cfg.models.teacher.checkpoint]
    if key != TEACHER_MAP and key in cfg.models.students:
        st = cfg.models.students[key]
        paths += [st.adapters, st.checkpoint]
    memo = {} if memo is None else memo
    parts = []
    for p in paths:
        q = resolve_path(p)
        parts.append(
            "random-or-stand-in"
            if q is None
            else (_file_digest(q, memo) if q.exists() else "missing")
        )
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:16]


# -- the stacks (one per method, kept by the worker that runs the episodes) ---------------------


class MethodStacks:
    """What one worker keeps between the episodes it runs: the `core.stack.MethodStack` of each
    (config, method), models loaded once per worker, every stack's planners sharing the worker's
    `RolloutCache`; the scenario configs and their trials (`sim.env.TrialCache`).

    A run that steps its episodes in this process makes one; pool and Ray workers keep theirs
    in `executors.this_worker()` for the episodes they run after."""

    def __init__(self) -> None:
        from vilam_viz.planning import RolloutCache

        self.plan_cache = RolloutCache()
        self._trials: TrialCache | None = None  # made with the first environment
        self._stacks: dict[tuple[str, str], Any] = {}
        self._scenarios: dict[tuple[Any, ...], Any] = {}
        self.digests: FileDigests = {}  # the model files' sha256, hashed once per worker

    def scenario_config(self, cfg: EvaluateConfig, scenario: int) -> Any:
        """The `sim.config.ScenarioConfig` episodes of `scenario` run in under `cfg`, loaded once
        per worker for a preset file's state (path, size, mtime) and overrides: the episodes of a
        trial share it, and with it their world, routes and renderer (`sim.env.TrialCache`)."""
        from vilam_viz.sim.config import load_scenario

        path = Path(cfg.scenario_preset(scenario))
        st = path.stat()
        sets = tuple(scenario_sets(cfg))
        key = (str(path.resolve()), st.st_mtime_ns, st.st_size, sets)
        hit = self._scenarios.get(key)
        if hit is None:
            if len(self._scenarios) >= 16:
                self._scenarios.clear()
            hit = self._scenarios[key] = load_scenario(path, list(sets))
        return hit

    def sim_env(self, cfg: EvaluateConfig, scenario: int, seed: int, **kw: Any) -> SimEnv:
        """A `sim.SimEnv` of (`scenario`, `seed`) under `cfg` sharing this worker's trials."""
        from vilam_viz.sim.env import SimEnv, TrialCache

        if self._trials is None:  # the worlds, routes and renderers of this worker's trials
            self._trials = TrialCache()
        return SimEnv(self.scenario_config(cfg, scenario), seed, trials=self._trials, **kw)

    def get(self, cfg: EvaluateConfig, method: str) -> Any:
        """The stack of `method` under `cfg` (built on first use)."""
        from vilam_viz.core.stack import MethodStack

        key = (cfg.episode_hash(), method)
        stack = self._stacks.get(key)
        if stack is None:
            if method not in cfg.methods.specs:
                raise EvalError(
                    f"unknown method {method!r}; choose from {sorted(cfg.methods.specs)}"
                )
            uses_vlm = cfg.methods.specs[method].map == VLM_MAP
            vlm = cfg.vlm.model_copy(update={"every_s": cfg.vlm_online.query_period_s})
            stack = MethodStack.from_config(
                cfg.models,
                vlm,
                cfg.methods,
                [method],
                vlm_source="oracle" if uses_vlm else "none",
                vlm_latency_s=cfg.vlm_online.latency_s if uses_vlm else 0.0,
                needed_maps_only=True,
                plan_cache=self.plan_cache,
            )
            self._stacks[key] = stack
        return stack


def render_size(cfg: EvaluateConfig, stack: Any) -> tuple[int, int] | None:
    """(w, h) an episode's camera renders at: the models' input size with `render_model_size`
    when nothing else reads the pixels (no `.rrd`, no recording), else None (the camera's)."""
    attention = getattr(stack, "attention", None)
    if not cfg.render_model_size or cfg.rerun.enabled or cfg.record_frames or attention is None:
        return None
    h, w = attention.cfg.image_size
    return (int(w), int(h))


# -- one episode ---------------------------------------------------------------------------------


def _start(
    cfg: EvaluateConfig, spec: EpisodeSpec, out: Path, stacks: MethodStacks
) -> dict[str, Any]:
    """Write the episode's started marker; the fields every record of it holds."""
    marker = started_file(out, spec)
    marker.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(marker, json.dumps({"pid": os.getpid(), "started": time.time()}) + "\n")
    return {
        **spec.to_dict(),
        "id": spec.id,
        **world_fields(cfg),
        "config_hash": cfg.episode_hash(),
        "models_digest": models_digest(cfg, spec.method, stacks.digests),
    }


def _crashed(base: dict[str, Any], spec: EpisodeSpec, err: Exception, t0: float) -> dict[str, Any]:
    log.error("episode %s crashed: %s", spec.id, err)
    return {
        **base,
        "status": STATUS_CRASHED,
        "error": f"{type(err).__name__}: {err}",
        "traceback": traceback.format_exc(limit=8)[-4000:],
        "wall_s": round(time.perf_counter() - t0, 3),
    }


def _finish(out: Path, spec: EpisodeSpec, rec: dict[str, Any]) -> dict[str, Any]:
    """Write the record and remove the started marker."""
    write_json(record_file(out, spec), rec)
    started_file(out, spec).unlink(missing_ok=True)
    return rec


def run_episode(
    cfg: EvaluateConfig, spec: EpisodeSpec, out: Path, stacks: MethodStacks | None = None
) -> dict[str, Any]:
    """Run one episode and write its record (status 'ok', or 'crashed' with the error);
    `stacks`: the worker's (None: this episode builds its own)."""
    out = Path(out)
    t0 = time.perf_counter()
    stacks = stacks or MethodStacks()
    base = _start(cfg, spec, out, stacks)
    try:
        setup = _setup(cfg, spec, out, stacks.get(cfg, spec.method), stacks)
        from vilam_viz.evaluate.closed_loop import run_closed_loop

        run = run_closed_loop(setup.episode(spec))
        rec = {**base, **_judge(cfg, spec, out, setup, run)}
    except KeyboardInterrupt:
        raise
    except Exception as err:  # reported per episode; the evaluation goes on with the others
        rec = _crashed(base, spec, err, t0)
    return _finish(out, spec, rec)


@dataclass
class _Setup:
    """An episode ready to run: its world, stack, sink and what judging it needs."""

    env: Any  # sim.SimEnv
    stack: Any  # core.stack.MethodStack
    settings: Any  # core.step.StepSettings
    every_n: int
    sink: Any  # core.sinks.ResultSink | None
    info: Any  # core.records.RunInfo | None
    expert: dict[str, Any]
    t_start: float

    def episode(self, spec: EpisodeSpec, shared_models: bool = False) -> Any:
        """The closed-loop episode of `spec` over this world and stack (`shared_models`: the
        stack's models also serve other episodes, as in lockstep)."""
        from vilam_viz.evaluate.closed_loop import ClosedLoopEpisode

        return ClosedLoopEpisode(
            self.env,
            self.stack,
            spec.method,
            self.settings,
            every_n=self.every_n,
            recording_id=spec.id,
            sink=self.sink,
            info=self.info,
            shared_models=shared_models,
        )


def _setup(
    cfg: EvaluateConfig, spec: EpisodeSpec, out: Path, stack: Any, stacks: MethodStacks
) -> _Setup:
    from vilam_viz.core.records import RunInfo
    from vilam_viz.core.sinks import RecordingSink, ResultSink, TeeSink
    from vilam_viz.core.step import StepSettings

    t_start = time.perf_counter()
    expert = run_expert(cfg, spec.scenario, spec.trial, spec.seed, out, stacks)
    env = stacks.sim_env(
        cfg, spec.scenario, spec.seed, render=True, render_size=render_size(cfg, stack)
    )
    every = env.cfg.rates.camera_hz / cfg.control_hz
    if abs(every - round(every)) > 1e-6 or round(every) < 1:
        raise EvalError(
            f"control_hz={cfg.control_hz} must divide the camera rate {env.cfg.rates.camera_hz} Hz"
        )
    map_key = cfg.methods.specs[spec.method].map
    sinks: list[ResultSink] = []
    info = None
    if cfg.record_frames:
        jpeg = env.cfg.rates.jpeg_quality  # as `vilam-viz simulate` writes its recordings
        sinks.append(RecordingSink(recording_file(out, spec), jpeg_quality=jpeg))
    if cfg.rerun.enabled:
        from vilam_viz.viz import EpisodePart, RerunSink

        part = EpisodePart(
            cfg.rerun,
            episode_id=spec.id,
            trial_id=spec.trial_id,
            method=spec.method,
            map_key=map_key,
            robot=env.cfg.robot,
            expert_xy=np.asarray(expert["path"]),
            goal=(float(env.world.goal[0]), float(env.world.goal[1])),
            obstacles=env.world.obstacles_gt(),
            images=stack.needs_image or cfg.rerun.render_blind,
        )
        sinks.append(RerunSink(Path(out) / "rrd" / f"{spec.id}.rrd", part))
    if sinks:
        info = RunInfo(
            name=spec.id,
            recording=f"simulated scenario {spec.scenario}, seed {spec.seed}",
            recording_id=spec.id,
            methods=[spec.method],
            maps=stack.map_keys,
            variants={},
            notes=list(stack.notes),
            vlm_source="oracle" if map_key == VLM_MAP else "none",
            has_ground_truth=True,
            config=cfg,
        )
    sink = None if not sinks else sinks[0] if len(sinks) == 1 else TeeSink(sinks)
    return _Setup(
        env, stack, StepSettings.for_stack(stack), round(every), sink, info, expert, t_start
    )


def _judge(
    cfg: EvaluateConfig, spec: EpisodeSpec, out: Path, setup: _Setup, run: Any
) -> dict[str, Any]:
    """The record of a finished closed-loop run (`evaluate.closed_loop.ClosedLoopRun`)."""
    from vilam_viz.core.records import RunSummary

    env, sink, stack, expert = setup.env, setup.sink, setup.stack, setup.expert
    end = run.info
    trace = EpisodeTrace.from_ground_truth(
        run.ground_truth, time_limit_s=env.cfg.timeout_s, reached_goal=end.goal_reached
    )
    m = episode_metrics(trace, np.asarray(expert["path"]), cfg.metrics)
    # The simulator ended the episode and says why; metrics' own freeze test (displacement in
    # its window) can label the same failure 'timeout', so the simulator's word is kept.
    if not m.success and m.outcome != "collision" and end.outcome in ("frozen", "timeout"):
        m = dataclasses.replace(m, outcome="frozen" if end.outcome == "frozen" else "timeout")
    wall = time.perf_counter() - setup.t_start
    k, n_plans = run.steps, run.plans
    rrd = recorded = None
    if sink is not None:
        summary = RunSummary(
            status="complete",
            frames=k,
            duration_s=m.duration_s,
            wall_s=wall,
            summary={"episode": m.to_dict()},
            bookmarks=[],
        )
        sink.close("complete", summary)
        rrd = summary.paths.get("rrd")
        recorded = summary.paths.get("recording")
    return {
        "status": STATUS_OK,
        "sim_outcome": end.outcome,
        "metrics": _metrics_dict(m),
        "steps": k,
        "plans": n_plans,
        "no_plan_steps": run.no_plan_steps,
        "wall_s": round(wall, 3),
        "steps_per_s": round(k / max(run.loop_s, 1e-9), 2),  # the closed loop only (no setup)
        "latency_ms": {key: round(v / max(n_plans, 1), 3) for key, v in run.latency_sum_ms.items()},
        "expert_outcome": expert["outcome"],
        "final_distance_to_goal": _finite(end.distance_to_goal),
        "rrd": None if rrd is None else os.path.relpath(rrd, out),
        "recording": None if recorded is None else os.path.relpath(recorded, out),
        "notes": list(stack.notes),
        "path": _xy(trace.poses),
    }


# -- several episodes stepped together -----------------------------------------------------------


@dataclass
class _Running:
    spec: EpisodeSpec
    base: dict[str, Any]
    setup: _Setup
    episode: Any  # evaluate.closed_loop.ClosedLoopEpisode
    t0: float


def run_episodes_lockstep(
    cfg: EvaluateConfig,
    specs: Sequence[EpisodeSpec],
    out: Path,
    slots: int,
    stacks: MethodStacks | None = None,
) -> Iterator[dict[str, Any]]:
    """Run `specs` `slots` at a time in lockstep and yield each record once written: per control
    step one batched model call (padded to `cfg.lockstep_batch` rows) for the episodes of a
    method that plan then, each with its own planners, world and sink; a finished episode's slot
    takes the next one. A crashed episode is recorded as such and the others go on. `stacks`:
    the worker's (None: this call builds its own); each episode plans with a fork of its
    method's stack (its own planners and VLM target, the shared models)."""
    # Every model row always runs at the batch shape `lockstep_batch`, and rows of a fixed-shape
    # batch do not depend on each other (`StreamingAttention.step_streams`), so a record does not
    # depend on which episodes share its batch, on `slots` or on how episodes are split over
    # workers. It does differ from the one-at-a-time loop's (batch 1) by float rounding.
    from vilam_viz.evaluate.closed_loop import perceive_together

    out = Path(out)
    stacks = stacks or MethodStacks()
    queue = list(specs)
    running: list[_Running] = []
    batch = cfg.lockstep_batch
    while queue or running:
        while queue and len(running) < slots:
            spec = queue.pop(0)
            t0 = time.perf_counter()
            base = _start(cfg, spec, out, stacks)
            try:
                setup = _setup(cfg, spec, out, stacks.get(cfg, spec.method).fork(), stacks)
                episode = setup.episode(spec, shared_models=True)
            except KeyboardInterrupt:
                raise
            except Exception as err:
                yield _finish(out, spec, _crashed(base, spec, err, t0))
                continue
            running.append(_Running(spec, base, setup, episode, t0))
        # this control step: the observations to plan on, grouped by the models they need
        pending = [(r, r.episode.pending()) for r in running]
        groups: dict[int, list[tuple[_Running, Any]]] = {}
        for r, obs in pending:
            if obs is not None and r.setup.stack.attention is not None:
                groups.setdefault(id(r.setup.stack.attention), []).append((r, obs))
        seen: dict[int, Any] = {}
        failed: dict[int, Exception] = {}
        for members in groups.values():
            try:
                views = perceive_together([(r.setup.stack, o) for r, o in members], batch)
            except KeyboardInterrupt:
                raise
            except Exception as err:  # the batch's episodes crash together
                for r, _ in members:
                    failed[id(r)] = err
                continue
            for (r, _), view in zip(members, views, strict=True):
                seen[id(r)] = view
        for r, obs in pending:
            try:
                if id(r) in failed:
                    raise failed[id(r)]
                r.episode.advance(obs, seen.get(id(r)))
                if not r.episode.done:
                    continue
                rec = {**r.base, **_judge(cfg, r.spec, out, r.setup, r.episode.result())}
            except KeyboardInterrupt:
                raise
            except Exception as err:
                r.episode.fail()
                rec = _crashed(r.base, r.spec, err, r.t0)
            running.remove(r)
            r.setup.stack.reset(r.spec.id)  # its image history is not needed any more
            yield _finish(out, r.spec, rec)
