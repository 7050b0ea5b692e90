"""Issue 24's world calibration sweep: candidate worlds driven by DWA-LiDAR and the expert only.

Each candidate is a scenario's v4 preset (`configs/scenarios/scenario<N>.yaml`) with edits, named
`scenario<N>_v2` (so its trials are drawn exactly as the committed `scenario<N>_v2.yaml` would
draw them); it is written to `OUT/s<N>/<candidate>/scenario<N>.yaml` and run by
`vilam_viz.evaluate.run_evaluation` with `world=<that folder>` (the same episodes `vilam-viz
evaluate --world` runs) for the methods `dwa_lidar` only, the expert's run of every trial coming
with it. No learned method runs here. Output, per candidate: DWA-LiDAR's and the expert's success
and every failure with the label of the rule (rule.md): walker, curb, fence, or other.

    PYTHONPATH=$PWD python docs/sweeps/issue24-worlds/sweep.py \
        docs/sweeps/issue24-worlds/candidates-1.yaml --out runs/issue24-worlds --workers 1
    python docs/sweeps/issue24-worlds/sweep.py CANDIDATES.yaml --emit 1:b  # print a preset
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[3]
FENCE_KINDS = ("fence",)  # a fence_pillar's four sides are `fence` obstacles, the garden fence too
NEAR_M = 1.5  # a freeze counts as "at the fence" when the robot stopped this close to one


def apply_edits(base: dict[str, Any], edits: dict[str, Any]) -> dict[str, Any]:
    """`base` with `edits`: `a.b.0.c: value` sets a value (list items by index), `a.b+: [...]`
    appends items to a list, `a.b-: [i, ...]` removes list items by index."""
    data = copy.deepcopy(base)
    for key, value in edits.items():
        op = key[-1] if key[-1] in "+-" else "="
        parts = (key[:-1] if op != "=" else key).split(".")
        node: Any = data
        for part in parts[:-1]:
            node = node[int(part)] if isinstance(node, list) else node.setdefault(part, {})
        last: Any = int(parts[-1]) if isinstance(node, list) else parts[-1]
        if op == "+":
            node[last] = [*node[last], *copy.deepcopy(value)]
        elif op == "-":
            node[last] = [x for i, x in enumerate(node[last]) if i not in set(value)]
        else:
            node[last] = copy.deepcopy(value)
    return data


def candidate_preset(scenario: int, edits: dict[str, Any]) -> dict[str, Any]:
    """The v4 preset of `scenario` with `edits`, named scenario<N>_v2."""
    base = yaml.safe_load((ROOT / "configs" / "scenarios" / f"scenario{scenario}.yaml").read_text())
    data = apply_edits(base, edits)
    data["name"] = f"scenario{scenario}_v2"
    return data


def _poly_distance(xy: np.ndarray, poly: np.ndarray) -> float:
    """Distance from a point to a polygon's boundary (0 inside)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    e = b - a
    t = np.clip(((xy - a) * e).sum(1) / np.maximum((e * e).sum(1), 1e-12), 0, 1)
    d = np.hypot(*(a + t[:, None] * e - xy).T).min()
    # inside test (convex polygons): same side of every edge
    cross = e[:, 0] * (xy[1] - a[:, 1]) - e[:, 1] * (xy[0] - a[:, 0])
    return 0.0 if (cross >= 0).all() or (cross <= 0).all() else float(d)


def failure_label(rec: dict[str, Any], expert: dict[str, Any]) -> tuple[str, str]:
    """(label, detail) of a failed DWA episode: 'walker' (a person collision), 'curb', 'fence'
    (a collision with, or a freeze within NEAR_M of, a fence), or 'other' (anything else)."""
    outcome = rec.get("sim_outcome", "")
    end = np.asarray(rec["path"][-1], dtype=np.float64)
    near = sorted(
        (_poly_distance(end, np.asarray(o["polygon"])), o["kind"]) for o in expert["obstacles"]
    )
    nearest = f"{near[0][1]} {near[0][0]:.2f} m" if near else "none"
    if outcome == "collision:person":
        return "walker", outcome
    if outcome == "collision:curb":
        return "curb", outcome
    close = [k for d, k in near if d <= NEAR_M]
    if outcome == "collision:obstacle":
        return ("fence" if near and near[0][1] in FENCE_KINDS else "other"), f"{outcome}, {nearest}"
    if outcome == "frozen":
        return ("fence" if any(k in FENCE_KINDS for k in close) else "other"), f"frozen, {nearest}"
    return "other", f"{outcome}, {nearest}"


def run_candidate(
    scenario: int, name: str, edits: dict[str, Any], out: Path, seeds: dict[str, int], workers: int
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Run one candidate (DWA-LiDAR and the expert over the seeds); its summary and episodes."""
    from vilam_viz.config import validate_config
    from vilam_viz.evaluate.config import EvaluateConfig
    from vilam_viz.evaluate.episode import expert_file, load_record, record_file
    from vilam_viz.evaluate.schedule import plan_episodes, run_evaluation

    folder = out / f"s{scenario}" / name
    folder.mkdir(parents=True, exist_ok=True)
    preset = folder / f"scenario{scenario}.yaml"
    preset.write_text(yaml.safe_dump(candidate_preset(scenario, edits), sort_keys=False))
    data = {
        "name": f"issue24-{scenario}-{name}",
        "scenarios": [scenario],
        "trials": seeds["trials"],
        "first_seed": seeds["first"],
        "world": str(folder),
        "workers": workers,
        "methods": {"run": ["dwa_lidar"]},
        "rerun": {"enabled": False},
        "figures": {"formats": [], "all_trials": False},
        "models": {"torch_threads": 1},
    }
    cfg = validate_config(EvaluateConfig, data, "sweep")
    t0 = time.perf_counter()
    run_evaluation(cfg, folder / "eval", write_outputs=False)
    wall = time.perf_counter() - t0
    rows = []
    for spec in plan_episodes(cfg):
        rec = load_record(record_file(folder / "eval", spec)) or {}
        expert = load_record(expert_file(folder / "eval", spec.scenario, spec.trial)) or {}
        ok = bool((rec.get("metrics") or {}).get("success"))
        label, detail = ("", "") if ok else failure_label(rec, expert)
        rows.append(
            {
                "scenario": scenario,
                "candidate": name,
                "seed": spec.seed,
                "dwa_outcome": rec.get("sim_outcome"),
                "dwa_success": int(ok),
                "failure": label,
                "detail": detail,
                "dwa_time_s": (rec.get("metrics") or {}).get("duration_s"),
                "dwa_min_person_m": (rec.get("metrics") or {}).get("min_person_distance"),
                "expert_outcome": expert.get("outcome"),
                "expert_success": int(expert.get("outcome") == "goal"),
            }
        )
    n = len(rows)
    summary = {
        "scenario": scenario,
        "candidate": name,
        "trials": n,
        "dwa_success": sum(r["dwa_success"] for r in rows),
        "expert_success": sum(r["expert_success"] for r in rows),
        "walker": sum(r["failure"] == "walker" for r in rows),
        "curb": sum(r["failure"] == "curb" for r in rows),
        "fence": sum(r["failure"] == "fence" for r in rows),
        "other": sum(r["failure"] == "other" for r in rows),
        "wall_s": round(wall, 1),
        "edits": json.dumps(edits, separators=(",", ":")),
    }
    return summary, rows


def main(argv: list[str] | None = None) -> int:
    """Run every candidate of a candidates file (or the given ones) and write the CSVs."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("candidates", type=Path)
    ap.add_argument("--out", type=Path, default=Path("runs/issue24-worlds"))
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--only", default="", help="comma-separated N:name to run, default all")
    ap.add_argument("--results", type=Path, default=None, help="CSV prefix (default: beside)")
    ap.add_argument("--emit", default="", help="N:name: print that candidate's preset and stop")
    args = ap.parse_args(argv)
    spec = yaml.safe_load(args.candidates.read_text())
    if args.emit:
        sc, name = args.emit.split(":")
        edits = spec["scenarios"][int(sc)][name] or {}
        text = yaml.safe_dump(
            candidate_preset(int(sc), edits), sort_keys=False, default_flow_style=None
        )
        sys.stdout.write(text)
        return 0
    only = {x for x in args.only.split(",") if x}
    prefix = args.results or args.candidates.with_suffix("")
    summaries, episodes = [], []
    t0 = time.perf_counter()
    for sc, cands in spec["scenarios"].items():
        for name, edits in cands.items():
            if only and f"{sc}:{name}" not in only:
                continue
            s, rows = run_candidate(
                int(sc), name, edits or {}, args.out, spec["seeds"], args.workers
            )
            summaries.append(s)
            episodes += rows
            print(
                f"s{sc} {name:10s} dwa {s['dwa_success']:2d}/{s['trials']} expert "
                f"{s['expert_success']:2d}/{s['trials']}  walker {s['walker']} curb {s['curb']} "
                f"fence {s['fence']} other {s['other']}  {s['wall_s']:.0f} s",
                flush=True,
            )
    for suffix, rows in (("-result.csv", summaries), ("-episodes.csv", episodes)):
        if rows:
            path = prefix.with_name(prefix.name + suffix)
            with path.open("w", newline="", encoding="utf-8") as fh:
                w = csv.DictWriter(fh, fieldnames=list(rows[0]))
                w.writeheader()
                w.writerows(rows)
    print(f"wall {time.perf_counter() - t0:.0f} s for {len(summaries)} candidates", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
