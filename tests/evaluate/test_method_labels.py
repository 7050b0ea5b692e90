"""Every method of the evaluate preset has a label in the table (no raw key like vilam_paper_soc)."""

from __future__ import annotations

from vilam_viz.config import load_config
from vilam_viz.evaluate.config import EVALUATE_PRESET, EvaluateConfig
from vilam_viz.evaluate.report import METHOD_LABELS
from vilam_viz.figures.tables import MetricsTable


def test_every_preset_method_is_labelled_in_the_table() -> None:
    cfg = load_config(EvaluateConfig, preset=EVALUATE_PRESET)
    assert {"vilam_people_only", "vilam_paper_soc"} <= set(cfg.methods.run)
    rows = [{"scenario": "Scen. 1", "method": m, "success_rate": 100.0} for m in cfg.methods.run]
    md = MetricsTable(rows, labels=METHOD_LABELS).to_markdown()
    for m in cfg.methods.run:
        assert f"| {METHOD_LABELS[m]} |" in md
    assert len(set(METHOD_LABELS.values())) == len(METHOD_LABELS)  # no two rows read the same
