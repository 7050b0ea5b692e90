"""A cost term registered by a test, weighted by one config line, is planned on and plotted in
the replay's .rrd like the built-in terms."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tests.replay.fixtures import tiny_config
from tests.viz.rrd import rows
from vilam_viz.core.records import FrameResult
from vilam_viz.planning import COST_TERMS, CostTerm, TermInputs
from vilam_viz.replay.run import replay_recording
from vilam_viz.viz import replay_sinks


def _turn(t: TermInputs) -> np.ndarray:
    out: np.ndarray = np.abs(t.samples[:, 1]) / t.config.robot.w_max
    return out


def test_a_registered_term_is_plotted_per_frame(recording: Path, tmp_path: Path) -> None:
    results: list[FrameResult] = []
    with COST_TERMS.registered(CostTerm("turn", _turn)):
        cfg = tiny_config(
            tmp_path,
            methods={"run": ["dwa_lidar"], "planners": {"dwa_lidar": {"weights": {"turn": 0.5}}}},
            max_frames=6,
        )
        summary = replay_recording(
            recording, cfg, tmp_path / "run", make_sinks=replay_sinks, on_frame=results.append
        )
    assert summary.status == "complete" and len(results) == 6
    assert all("turn" in r.methods["dwa_lidar"].terms for r in results)
    plotted = rows(tmp_path / "run" / "replay.rrd", "/plots/cost/dwa_lidar/turn")
    assert plotted["frame"] == list(range(6))
    want = [r.methods["dwa_lidar"].terms["turn"] for r in results]
    np.testing.assert_allclose(np.ravel(plotted["Scalars:scalars"]), want)
