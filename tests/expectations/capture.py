"""Capture and compare the committed behaviour expectations (demo, a short replay, an evaluate run).

Regenerate deliberately (after a change of defaults or sample models), from the repository root:
`.venv/bin/python -m tests.expectations.capture --write`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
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


def _cli(*args: str, cwd: Path = ROOT) -> None:
    """Run `vilam-viz ARGS` in a subprocess (one torch thread, headless plots)."""
    env = {**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "vilam_viz", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"vilam-viz {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")


def _rrd_entities(path: Path) -> list[str]:
    from rerun.chunk import RrdReader

    return sorted(RrdReader(str(path)).store().schema().entity_paths())


def capture_demo(tmp: Path) -> dict[str, Any]:
    """`vilam-viz demo`'s metrics.json (less timings and paths) and the .rrd's entity paths."""
    out = tmp / "demo"
    _cli(*DEMO_ARGS, "--out", str(out))
    doc = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    return {
        "command": ["vilam-viz", *DEMO_ARGS],
        "metrics": compact(doc),
        "rrd_entities": _rrd_entities(out / "replay.rrd"),
    }


def capture_replay(tmp: Path) -> dict[str, Any]:
    """Every per-frame record (frames.jsonl, less timings) of a 40-frame replay of the sample."""
    out = tmp / "replay"
    _cli(*REPLAY_ARGS, "--out", str(out))
    lines = (out / "frames.jsonl").read_text(encoding="utf-8").splitlines()
    doc = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    return {
        "command": ["vilam-viz", *REPLAY_ARGS],
        "frames": [compact(json.loads(x)) for x in lines],
        "bookmarks": compact(doc["bookmarks"]),
        "rrd_entities": _rrd_entities(out / "replay.rrd"),
    }


def capture_evaluate(tmp: Path) -> dict[str, Any]:
    """The episode records (less timings, hashes) of a small closed-loop evaluation."""
    out = tmp / "evaluate"
    _cli(*EVALUATE_ARGS, "--out", str(out))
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


CAPTURES: dict[str, Callable[[Path], dict[str, Any]]] = {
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
            got = CAPTURES[name](Path(tmp))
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
