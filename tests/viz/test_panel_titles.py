"""Each camera panel says whose map it shows and which planner's candidates (issue 13)."""

from __future__ import annotations

from vilam_viz.figures.style import map_label, method_label
from vilam_viz.viz.blueprint import panel_title
from vilam_viz.viz.contents import CameraPanel


def test_titles_name_the_map_and_the_planner() -> None:
    t = panel_title(CameraPanel("teacher", "vanp"))
    assert t == f"{map_label('teacher')} map · {method_label('vanp')} candidates"
    assert panel_title(CameraPanel("vlm", None)) == f"{map_label('vlm')} map (no candidates)"
    assert panel_title(CameraPanel("vilam", "vilam", title="mine")) == "mine"
