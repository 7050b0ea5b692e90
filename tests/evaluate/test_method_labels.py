"""Every method of the evaluate preset has a label in the table (no raw key like vilam_paper_soc)."""

from __future__ import annotations

from vilam_viz.config import load_config
from vilam_viz.evaluate.config import EVALUATE_PRESET, EvaluateConfig
from vilam_viz.figures.style import TABLE_ROW_LABELS
from vilam_viz.figures.tables import MetricsTable


def test_every_preset_method_is_labelled_in_the_table() -> None:
    cfg = load_config(EvaluateConfig, preset=EVALUATE_PRESET)
    assert {"vilam_people_only", "vilam_paper_soc"} <= set(cfg.methods.run)
    rows = [{"scenario": "Scen. 1", "method": m, "success_rate": 100.0} for m in cfg.methods.run]
    md = MetricsTable(rows, labels=TABLE_ROW_LABELS).to_markdown()
    for m in cfg.methods.run:
        assert f"| {TABLE_ROW_LABELS[m]} |" in md
    assert len(set(TABLE_ROW_LABELS.values())) == len(TABLE_ROW_LABELS)  # no two rows read the same


def test_every_preset_method_and_map_has_a_figure_label() -> None:
    """Figures and the viewer's panel titles (figures.style) name every method and student map."""
    from vilam_viz.figures.style import map_label, method_label
    from vilam_viz.replay.config import ReplayConfig

    cfg = load_config(EvaluateConfig, preset=EVALUATE_PRESET)
    for m in cfg.methods.run:
        assert method_label(m) != m, m
    replay = load_config(ReplayConfig, None, [])
    for name in replay.models.students:
        assert map_label(name) != name, name
