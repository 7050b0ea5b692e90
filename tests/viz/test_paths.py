"""Entity paths: one module, prefixable for ablations, names checked."""

from __future__ import annotations

import pytest

from vilam_viz.viz.paths import EntityPaths, variant_prefix


def test_paths_and_prefix() -> None:
    p = EntityPaths()
    assert p.camera_image == "/camera/image"
    assert p.attention("vlm") == "/camera/attention/vlm"
    assert p.camera_plan("vilam") == "/camera/plan/vilam"
    assert p.plot_v("human") == "/plots/v/human"
    assert p.plot_agreement("vilam_vs_vlm", "ssim") == "/plots/agreement/vilam_vs_vlm/ssim"
    assert (p.summary, p.bookmarks) == ("/summary", "/bookmarks")
    q = EntityPaths.for_variant("no_history")
    assert q.prefix == variant_prefix("no_history") == "/runs/no_history"
    assert q.world_plan("vilam") == "/runs/no_history/world/robot/plan/vilam"
    assert EntityPaths("runs/x/").camera == "/runs/x/camera"


@pytest.mark.parametrize("bad", ["a b", "x/y", "", "é"])
def test_bad_names_are_rejected(bad: str) -> None:
    with pytest.raises(ValueError, match="not a valid entity name"):
        EntityPaths().plot_v(bad)
