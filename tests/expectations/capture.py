"""Capture and compare the committed behaviour expectations (demo, a short replay, an evaluate run).

Regenerate deliberately (after a change of defaults or sample models), from the repository root:
`.venv/bin/python -m tests.expectations.capture --write`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
SAMPLE = "recordings/sample/scenario2_seed0.bag"

# What each expectation is made from (the commands a user would type).
DEMO_ARGS = ["demo"]
REPLAY_ARGS = ["replay", SAMPLE, "--config", "configs/demo.yaml", "--max-frames", "40"]
EVALUATE_ARGS = [
    "evaluate",
    "--scenarios",
    "2",
    "--trials",
    "1",
    "--methods",
    "dwa_lidar,vilam",
    "--time-limit",
    "6",
]
FILES = {"demo": "demo_metrics.json", "replay": "replay_frames.json", "evaluate": "evaluate.json"}

# Wall-clock figures and paths differ run to run; they are not behaviour.
_VOLATILE_KEYS = {"wall_s", "frames_per_s", "files", "steps_per_s", "latency_ms", "rrd"}
_VOLATILE_RECORD_KEYS = {"config_hash", "models_digest", "traceback"}


def _volatile(key: str) -> bool:
    return key in _VOLATILE_KEYS or key.startswith("latency/")


def compact(value: Any, sig: int = 7) -> Any:
    """Drop volatile keys (timings, paths) and round floats to `sig` significant digits."""
    if isinstance(value, dict):
        return {k: compact(v, sig) for k, v in value.items() if not _volatile(k)}
    if isinstance(value, list):
        return [compact(v, sig) for v in value]
    if isinstance(value, float) and math.isfinite(value):
        return float(f"{value:.{sig}g}")
    return value


Runner = Callable[..., None]

# One torch thread, headless plots: the environment every capture's interpreter runs in.
_ENV = {"MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
_TIMEOUT_S = 900


def _cli(*args: str, cwd: Path = ROOT) -> None:
    """Run `vilam-viz ARGS` in a subprocess (one torch thread, headless plots)."""
    proc = subprocess.run(
        [sys.executable, "-m", "vilam_viz", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        env={**os.environ, **_ENV},
        timeout=_TIMEOUT_S,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"vilam-viz {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")


# The session's interpreter: one JSON line of arguments in, the command run through the CLI's
# entry point (what `python -m vilam_viz` runs), one JSON line {rc, err} out.
_SESSION_LOOP = """
import contextlib, io, json, sys, traceback
from vilam_viz.cli import main
reply = sys.stdout
for line in sys.stdin:
    out, err, rc = io.StringIO(), io.StringIO(), 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(json.loads(line))
        except SystemExit as e:
            rc = e.code if isinstance(e.code, int) else int(e.code is not None)
        except BaseException:
            traceback.print_exc()
            rc = 1
    reply.write(json.dumps({"rc": rc, "err": err.getvalue()[-8000:]}) + "\\n")
    reply.flush()
"""


class CliSession:
    """`vilam-viz` commands run one after another in one fresh interpreter of their own (the
    environment `_cli` gives, not the tests' process), so the captures pay the imports (torch,
    matplotlib, scipy, rerun) once, not once per command; each command runs through the CLI's
    entry point as `python -m vilam_viz` runs it. Call it like `_cli`; `close()` ends it."""

    def __init__(self, cwd: Path = ROOT) -> None:
        # the interpreter's own stderr (not a command's), kept while the session lives
        self._log = tempfile.TemporaryFile("w+")  # noqa: SIM115
        self._proc = subprocess.Popen(
            [sys.executable, "-c", _SESSION_LOOP],
            cwd=cwd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
            text=True,
            env={**os.environ, **_ENV},
        )

    def __call__(self, *args: str) -> None:
        """Run `vilam-viz ARGS`; a non-zero exit raises with the command's stderr."""
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._proc.stdin.write(json.dumps(list(args)) + "\n")
        self._proc.stdin.flush()
        ready, _, _ = select.select([self._proc.stdout], [], [], _TIMEOUT_S)
        line = self._proc.stdout.readline() if ready else ""
        if not line:
            self._log.seek(0)
            raise RuntimeError(
                f"vilam-viz {' '.join(args)}: the session's interpreter "
                f"{'timed out' if not ready else 'ended'}:\n{self._log.read()[-8000:]}"
            )
        reply = json.loads(line)
        if reply["rc"] != 0:
            raise RuntimeError(
                f"vilam-viz {' '.join(args)} failed ({reply['rc']}):\n{reply['err']}"
            )

    def close(self) -> None:
        """End the interpreter (its input closed; killed if it does not end)."""
        assert self._proc.stdin is not None
        self._proc.stdin.close()
        try:
            self._proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._log.close()


def _rrd_entities(path: Path) -> list[str]:
    from rerun.chunk import RrdReader

    return sorted(RrdReader(str(path)).store().schema().entity_paths())


def capture_demo(tmp: Path, cli: Runner = _cli) -> dict[str, Any]:
    """`vilam-viz demo`'s metrics.json (less timings and paths) and the .rrd's entity paths."""
    out = tmp / "demo"
    cli(*DEMO_ARGS, "--out", str(out))
    doc = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    return {
        "command": ["vilam-viz", *DEMO_ARGS],
        "metrics": compact(doc),
        "rrd_entities": _rrd_entities(out / "replay.rrd"),
    }


def capture_replay(tmp: Path, cli: Runner = _cli) -> dict[str, Any]:
    """Every per-frame record (frames.jsonl, less timings) of a 40-frame replay of the sample."""
    out = tmp / "replay"
    cli(*REPLAY_ARGS, "--out", str(out))
    lines = (out / "frames.jsonl").read_text(encoding="utf-8").splitlines()
    doc = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    return {
        "command": ["vilam-viz", *REPLAY_ARGS],
        "frames": [compact(json.loads(x)) for x in lines],
        "bookmarks": compact(doc["bookmarks"]),
        "rrd_entities": _rrd_entities(out / "replay.rrd"),
    }


def capture_evaluate(tmp: Path, cli: Runner = _cli) -> dict[str, Any]:
    """The episode records (less timings, hashes) of a small closed-loop evaluation."""
    out = tmp / "evaluate"
    cli(*EVALUATE_ARGS, "--out", str(out))
    recs = [
        json.loads(x)
        for x in (out / "episodes.jsonl").read_text(encoding="utf-8").splitlines()
        if x.strip()
    ]
    recs.sort(key=lambda r: r["id"])
    episodes = [
        compact({k: v for k, v in r.items() if k not in _VOLATILE_RECORD_KEYS}) for r in recs
    ]
    return {
        "command": ["vilam-viz", *EVALUATE_ARGS],
        "episodes": episodes,
        "table_md": (out / "table.md").read_text(encoding="utf-8"),
        "rrd_entities": {r["id"]: _rrd_entities(out / r["rrd"]) for r in recs if r.get("rrd")},
    }


CAPTURES: dict[str, Callable[[Path, Runner], dict[str, Any]]] = {
    "demo": capture_demo,
    "replay": capture_replay,
    "evaluate": capture_evaluate,
}


def load_expected(name: str) -> dict[str, Any]:
    return json.loads((HERE / FILES[name]).read_text(encoding="utf-8"))


def _loose(path: str) -> bool:
    """Fields the run files already round to 3-4 decimals (a last-digit flip is float rounding)."""
    if "/metrics/" in path or path.startswith("/metrics/summary"):
        return False
    return any(
        f"/{k}" in path
        for k in (
            "pose",
            "human",
            "goal",
            "rollout",
            "command",
            "people",
            "scores",
            "path",
            "age_s",
            "time_s",
        )
    )


def differences(expected: Any, actual: Any, path: str = "", limit: int = 20) -> list[str]:
    """Where `actual` differs from `expected` (floats to rounding), as 'path: expected != actual'."""
    out: list[str] = []

    def walk(e: Any, a: Any, p: str) -> None:
        if len(out) >= limit:
            return
        if isinstance(e, dict) and isinstance(a, dict):
            for k in sorted(set(e) | set(a)):
                if k not in a or k not in e:
                    out.append(f"{p}/{k}: {'missing' if k not in a else 'unexpected'}")
                else:
                    walk(e[k], a[k], f"{p}/{k}")
        elif (
            isinstance(e, list)
            and isinstance(a, list)
            and all(isinstance(x, str) for x in [*e, *a])
        ):
            gone, new = sorted(set(e) - set(a)), sorted(set(a) - set(e))
            out.extend([f"{p}: missing {x}" for x in gone] + [f"{p}: new {x}" for x in new])
        elif isinstance(e, list) and isinstance(a, list):
            if len(e) != len(a):
                out.append(f"{p}: length {len(e)} != {len(a)}")
            for i, (x, y) in enumerate(zip(e, a, strict=False)):
                walk(x, y, f"{p}/{i}")
        elif isinstance(e, float) or isinstance(a, float):
            if (
                not isinstance(a, int | float)
                or isinstance(a, bool)
                or not isinstance(e, int | float)
            ):
                out.append(f"{p}: {e!r} != {a!r}")
                return
            tol = 1.01e-3 if _loose(p) else 1e-6
            if not math.isclose(e, a, rel_tol=1e-5, abs_tol=tol):
                out.append(f"{p}: {e!r} != {a!r}")
        elif e != a:
            out.append(f"{p}: {e!r} != {a!r}")

    walk(expected, actual, path)
    return out


def to_text(doc: dict[str, Any]) -> str:
    """JSON with one line per top-level list item (diffable, compact)."""
    parts = []
    for k in sorted(doc):
        v = doc[k]
        if isinstance(v, list) and v:
            items = ",\n  ".join(json.dumps(x, sort_keys=True, allow_nan=False) for x in v)
            parts.append(f" {json.dumps(k)}: [\n  {items}\n ]")
        else:
            parts.append(f" {json.dumps(k)}: {json.dumps(v, sort_keys=True, allow_nan=False)}")
    return "{\n" + ",\n".join(parts) + "\n}\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("which", nargs="*", default=list(CAPTURES), help="demo, replay, evaluate")
    ap.add_argument("--write", action="store_true", help="Overwrite the committed expectations.")
    args = ap.parse_args(argv)
    bad = 0
    with tempfile.TemporaryDirectory(prefix="vilam-expect-") as tmp:
        for name in args.which:
            got = CAPTURES[name](Path(tmp), _cli)
            if args.write:
                (HERE / FILES[name]).write_text(to_text(got), encoding="utf-8")
                print(f"wrote {HERE / FILES[name]}")
            else:
                diff = differences(load_expected(name), got)
                bad += bool(diff)
                print(f"{name}: " + ("same" if not diff else "DIFFERENT\n  " + "\n  ".join(diff)))
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
