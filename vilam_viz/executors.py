"""Where units of work run: in this process, in a pool of local processes, or on a Ray cluster."""

# The units (one episode, one recording) are plain functions of picklable arguments; this module
# only decides where they run and turns a worker that died into `WorkerDied`, so each caller keeps
# its own resume and kill reports. Ray is an optional extra (`pip install 'vilam-viz[ray]'`):
# `--executor ray` connects to `--ray-address` (or `RAY_ADDRESS`), or starts a local instance with
# `--workers` CPUs. Worker processes are reused between tasks, so what a worker builds for one
# task (`this_worker().get(evaluate.episode.MethodStacks)`, the annotators here) is kept for the
# next: each model is loaded once per worker.

from __future__ import annotations

import contextlib
import ctypes
import logging
import multiprocessing as mp
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing.context import BaseContext
from typing import Any, Literal, TypeVar

from vilam_viz.errors import ConfigError
from vilam_viz.rundirs import pid_alive

__all__ = [
    "EXECUTORS",
    "ExecutorSpec",
    "WorkerDied",
    "WorkerState",
    "die_with_parent",
    "import_ray",
    "ray_map",
    "ray_session",
    "run_tasks",
    "this_worker",
    "worker_context",
    "worker_environment",
]

log = logging.getLogger(__name__)

EXECUTORS = ("local", "processes", "ray")
ExecutorKind = Literal["local", "processes", "ray"]
RAY_HINT = "pip install 'vilam-viz[ray]'"
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
T = TypeVar("T")


class WorkerDied(Exception):
    """The process running a task died (killed, out of memory) before it returned."""


@dataclass(frozen=True)
class ExecutorSpec:
    """Which executor, how many workers (CPUs of a local Ray instance), which Ray cluster."""

    kind: ExecutorKind = "local"
    workers: int = 1
    ray_address: str | None = None

    @classmethod
    def resolve(
        cls,
        kind: str | None,
        workers: int = 1,
        ray_address: str | None = None,
        *,
        default: str | None = None,
    ) -> ExecutorSpec:
        """The spec a command line asks for; no `kind` means `default` (None: local for 1 worker,
        else processes), and Ray when `ray_address` is given."""
        address = ray_address or None
        if kind is None:
            fallback = default or ("local" if workers <= 1 else "processes")
            kind = "ray" if address else fallback
        if kind not in EXECUTORS:
            raise ConfigError(f"--executor {kind!r}: choose one of {', '.join(EXECUTORS)}")
        if address and kind != "ray":
            raise ConfigError(f"--ray-address {address!r} needs --executor ray (got {kind!r})")
        if kind == "ray" and address is None:
            address = os.environ.get("RAY_ADDRESS") or None
        if workers < 1:
            raise ConfigError(f"--workers {workers}: must be at least 1")
        return cls(kind, workers, address)  # type: ignore[arg-type]

    def describe(self) -> str:
        """Where the tasks run, in words (for the console)."""
        if self.kind == "ray":
            where = self.ray_address or f"a local instance with {self.workers} CPUs"
            return f"Ray ({where})"
        return "this process" if self.kind == "local" else f"{self.workers} processes"


class WorkerState:
    """What one worker process keeps between the tasks it runs: one object per kind, made on
    first use (e.g. `evaluate.episode.MethodStacks`: models loaded once per worker)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._owned: dict[type, Any] = {}

    def get(self, kind: type[T]) -> T:
        """This worker's `kind()` (made now if it has none yet)."""
        with self._lock:
            obj = self._owned.get(kind)
            if obj is None:
                obj = self._owned[kind] = kind()
            return obj


# A process pool or Ray worker reaches what it keeps only through its process (a task's
# arguments are pickled anew for each task), so the worker's state is this one object per
# process, owned by the worker and read by the task functions that run there.
_THIS_WORKER = WorkerState()


def this_worker() -> WorkerState:
    """The state of the worker process running this task (pool or Ray worker, or this command)."""
    return _THIS_WORKER


def import_ray() -> Any:
    """The `ray` module, or a ConfigError saying how to install it."""
    try:
        import ray
    except ImportError as err:
        raise ConfigError(f"--executor ray needs Ray, an optional extra: {RAY_HINT}") from err
    return ray


@contextlib.contextmanager
def ray_session(spec: ExecutorSpec) -> Iterator[Any]:
    """Ray connected for the block: an already initialised session (tests, notebooks) is used as
    is; otherwise connect to `spec.ray_address`, or start a local instance (shut down after)."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
    if spec.ray_address:
        kw = {"address": spec.ray_address, "log_to_driver": False}
    else:
        kw["num_cpus"] = spec.workers
    try:
        ray.init(**kw)
    except Exception as err:  # Ray's own ConnectionError, RuntimeError, ...
        where = spec.ray_address or "a local instance"
        raise ConfigError(f"--executor ray: cannot start or reach {where} ({err})") from err
    try:
        yield ray
    finally:
        ray.shutdown()


def _worker_died_types(ray: Any) -> tuple[type[BaseException], ...]:
    ex = ray.exceptions
    names = ("WorkerCrashedError", "RayActorError", "NodeDiedError", "OwnerDiedError")
    return tuple(getattr(ex, n) for n in names if hasattr(ex, n))


def ray_map(
    ray: Any,
    fn: Callable[..., Any],
    calls: Sequence[tuple[Any, ...]],
    *,
    num_cpus: float = 1.0,
) -> Iterator[tuple[int, Any]]:
    """Run `fn(*args)` for every args tuple on Ray; yields (index, result) in completion order.

    The result is `WorkerDied` when the worker process died (tasks are not retried: the caller
    reports it, as the process pool does); an exception inside `fn` is raised here as itself."""
    remote = ray.remote(num_cpus=num_cpus, max_retries=0)(fn)
    refs = {remote.remote(*args): i for i, args in enumerate(calls)}
    died = _worker_died_types(ray)
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            ref = ready[0]
            try:
                result = ray.get(ref)
            except died as err:
                result = WorkerDied(str(err).splitlines()[0] if str(err) else type(err).__name__)
            except ray.exceptions.RayTaskError as err:
                cause = getattr(err, "cause", None)  # the task's own exception, as raised there
                if isinstance(cause, Exception):
                    raise cause from None
                raise err.as_instanceof_cause() from None
            yield refs[ref], result
    finally:
        for ref in pending:  # an error or an interrupt: do not leave work queued on the cluster
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)


def die_with_parent(parent_pid: int, poll_s: float = 0.5) -> None:
    """Make this worker process exit when the command `parent_pid` dies (a kill -9 of it).

    On Linux the kernel sends SIGKILL when the process that forked this one dies (prctl
    PR_SET_PDEATHSIG): the command for a spawned worker, the forkserver (which exits with the
    command) for a forked one; a watchdog thread polling both backs it up everywhere (and covers
    a parent that died before the prctl call)."""
    forked_by = os.getppid()  # the command itself, or its forkserver
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if forked_by != parent_pid and not pid_alive(parent_pid):
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != forked_by or not pid_alive(parent_pid):
                os._exit(1)

    threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


def worker_context(preload: Sequence[str] = ()) -> BaseContext:
    """The multiprocessing context of a local pool: a forkserver that imports `preload` once, so
    each worker it forks starts with those modules loaded instead of importing them again (spawn
    where the platform has no forkserver).

    The server is one per command, started by the first pool with the preload it names; it
    imports modules only (creating no torch thread pool before it forks) and its workers run
    `multiprocessing`'s usual preparation (the command's working directory and `sys.path`). It
    was started with the command's environment as it was then: a worker that must see the
    current one takes it with `worker_environment`."""
    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(list(preload))
    return ctx


def worker_environment(env: dict[str, str]) -> None:
    """Make this worker's `os.environ` the command's `env` (a forkserver's worker inherits the
    environment the server started with, not the command's at the time of the pool)."""
    for name in set(os.environ) - set(env):
        del os.environ[name]
    os.environ.update(env)


def run_tasks(
    spec: ExecutorSpec, fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]]
) -> Iterator[tuple[int, Any]]:
    """`fn(*args)` for every args tuple where `spec` says; yields (index, result) as each ends
    (in order when local). A dead worker's result is `WorkerDied`; `fn`'s errors are raised.
    Closing the iterator early cancels what has not started."""
    if spec.kind == "ray":
        with ray_session(spec) as ray:
            yield from ray_map(ray, fn, calls)
        return
    if spec.kind == "local" or spec.workers == 1 or len(calls) <= 1:
        for i, args in enumerate(calls):
            yield i, fn(*args)
        return
    ctx = mp.get_context("spawn")  # fresh interpreters: no forked torch/rerun/rich state
    with ProcessPoolExecutor(
        min(spec.workers, len(calls)),
        mp_context=ctx,
        initializer=die_with_parent,
        initargs=(os.getpid(),),
    ) as pool:
        futs = {pool.submit(fn, *args): i for i, args in enumerate(calls)}
        try:
            for fut in as_completed(futs):
                try:
                    result = fut.result()
                except BrokenProcessPool as err:
                    result = WorkerDied(str(err) or "a worker process died")
                yield futs[fut], result
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
