"""What a replay's child processes share: started without re-running the caller's script or
taking Ctrl-C, gone when the replay is killed, and errors that travel back pickled."""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import sys
import threading
import time
import types
from collections.abc import Iterator

from vilam_viz.errors import ReplayError

__all__ = ["child_started", "main_hidden", "portable_error", "sigint_ignored", "watch_parent"]


@contextlib.contextmanager
def main_hidden() -> Iterator[None]:
    """The parent's `__main__` out of sight of a spawned child's start: multiprocessing's spawn
    runs the parent's script again in the child (as `__mp_main__`), which replays the recording
    a second time in a script without an `if __name__ == "__main__"` guard (a researcher's
    script) and imports the CLI for the `vilam-viz` command; the child needs neither."""
    main = sys.modules.get("__main__")
    sys.modules["__main__"] = types.ModuleType("__main__")
    try:
        yield
    finally:
        if main is None:
            del sys.modules["__main__"]
        else:
            sys.modules["__main__"] = main


@contextlib.contextmanager
def sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while the block runs (in the main thread; elsewhere unchanged)."""
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: signals are not ours to change
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def watch_parent(parent: int) -> None:
    """Exit the child when the replay that started it is gone (killed: nobody will close it)."""
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(3)


def child_started(parent: int) -> None:
    """In a child, first: Ctrl-C left to the replay (a terminal sends it to the whole process
    group; the replay ends its children itself), and an exit of its own when the replay dies."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=watch_parent, args=(parent,), daemon=True).start()


def portable_error(err: BaseException, where: str) -> BaseException:
    """`err` if it pickles, else a ReplayError that says what it was and `where`."""
    try:
        pickle.loads(pickle.dumps(err))
    except Exception:
        return ReplayError(f"{where}: {type(err).__name__}: {err}")
    return err
