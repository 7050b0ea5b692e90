"""The attention probe per model on held-out synthetic recordings: does a map mark people and
curbs/obstacles at all?"""

# The attention probe per model on held-out synthetic recordings: does a map mark people and
# curbs/obstacles at all? Streams each recording through the teacher and the students (as replay
# does) and scores every `every_s` the mean map value on people / curbs+obstacles / elsewhere
# (`metrics.probe`), for each model's map and for the oracle targets' A_vlm.
#
#     python -m vilam_viz.train.probe_models --teacher DIR --student NAME=DIR ... --out probe.json REC...

from __future__ import annotations

import argparse
import json
import math
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vilam_viz.config import atomic_write_text
from vilam_viz.metrics.probe import attention_probe, scene_labels
from vilam_viz.models import (
    StreamingAttention,
    VanpModel,
    VilamStudent,
    load_student,
    load_teacher,
)
from vilam_viz.recording import open_recording
from vilam_viz.vlm.config import FrontierConfig, MapConfig, OracleConfig, OracleModel
from vilam_viz.vlm.maps import vlm_map
from vilam_viz.vlm.oracle import oracle_scores

LABEL_SIZE = (120, 160)  # (h, w): a quarter of the 640×480 camera, where labels are painted
ORACLES: tuple[OracleModel, ...] = ("oracle-scene-v1", "oracle-gt-v1")


def probe_recordings(
    teacher_dir: Path,
    students: dict[str, Path],
    recordings: Sequence[Path],
    every_s: float = 0.25,
) -> dict[str, dict[str, float]]:
    """Mean probe (people, static, elsewhere) and frame count per map over `recordings`."""
    teacher, _ = load_teacher(teacher_dir)
    models: dict[str, VanpModel | VilamStudent] = {"teacher": teacher}
    models.update({n: load_student(teacher, p) for n, p in students.items()})
    fr, mc = FrontierConfig(), MapConfig()
    sums: dict[str, list[list[float]]] = {}
    for path in recordings:
        stream = StreamingAttention(models)
        last = -math.inf
        with open_recording(path) as rec:
            for frame in rec.frames():
                res = stream.maps_of_frame(frame)
                t = frame.stamp_ns * 1e-9
                if t - last < every_s - 1e-9 or frame.ground_truth is None:
                    continue
                last = t
                cam = frame.camera
                if cam is None:
                    continue
                labels = scene_labels(frame.ground_truth, cam, LABEL_SIZE)
                maps = {n: r.get("map") for n, r in res.items()}
                small = cam.scaled(LABEL_SIZE[1], LABEL_SIZE[0])
                for oracle in ORACLES:
                    cfg = OracleConfig(model=oracle)
                    scores = oracle_scores(frame.ground_truth, fr, cfg, cam)
                    maps[f"A_vlm {oracle}"] = vlm_map(small, scores, fr, mc)
                for name, a in maps.items():
                    sums.setdefault(name, []).append(list(attention_probe(a, labels)))
    out: dict[str, dict[str, float]] = {}
    for name, rows in sums.items():
        arr = np.asarray(rows, dtype=np.float64)  # (frames, 3)
        with warnings.catch_warnings():  # a class never in view: NaN, said by its frame count
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(arr, axis=0)
        out[name] = {
            "people": float(mean[0]),
            "static": float(mean[1]),
            "elsewhere": float(mean[2]),
            "frames": float(len(arr)),
            "frames_with_people": float(np.isfinite(arr[:, 0]).sum()),
            "frames_with_static": float(np.isfinite(arr[:, 1]).sum()),
        }
    return out


def main(argv: Sequence[str] | None = None) -> None:
    """Command line: print and write the probe table."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("recordings", nargs="+", type=Path)
    ap.add_argument("--teacher", type=Path, required=True)
    ap.add_argument("--student", action="append", default=[], help="NAME=ADAPTER_DIR")
    ap.add_argument("--every", type=float, default=0.25, help="score one frame per this many s")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    students = dict(s.split("=", 1) for s in args.student)
    table = probe_recordings(
        args.teacher, {k: Path(v) for k, v in students.items()}, args.recordings, args.every
    )
    atomic_write_text(args.out, json.dumps(table, indent=1, sort_keys=True) + "\n")
    print(f"{'map':<28} {'people':>7} {'curbs/obst.':>11} {'elsewhere':>9}  frames")
    for name, row in table.items():
        print(
            f"{name:<28} {row['people']:7.3f} {row['static']:11.3f} {row['elsewhere']:9.3f}"
            f"  {int(row['frames'])}"
        )


if __name__ == "__main__":
    main()
