"""Our ResNet against a functional reference on state dicts built and saved outside our code."""

from __future__ import annotations

import pytest
import torch

from vilam_viz.errors import ModelError
from vilam_viz.models.attention import capture_output
from vilam_viz.models.checkpoint import load_vanp_checkpoint
from vilam_viz.models.configuration_vanp import VanpConfig
from vilam_viz.models.resnet import ResNet

STAGES = ("stem", "layer1", "layer2", "layer3", "layer4", "pool")


def _saved_and_loaded(sd: dict[str, torch.Tensor], tmp_path, name: str) -> dict[str, torch.Tensor]:
    path = tmp_path / name
    torch.save(sd, path)
    return torch.load(path, weights_only=True)


def test_resnet50_matches_reference_layer_by_layer(tmp_path, helpers) -> None:
    table = helpers.key_shapes(50)
    sd = _saved_and_loaded(helpers.random_state_dict(table, seed=3), tmp_path, "resnet50.pth")
    model = ResNet(50, num_classes=1000).eval()
    model.load_state_dict(sd, strict=True)  # torchvision's names, nothing missing or extra
    x = torch.randn(2, 3, 98, 126, generator=torch.Generator().manual_seed(0))  # VANP's H×W
    with torch.no_grad():
        ours = model.forward_stages(x)
        ref = helpers.reference(sd, 50, x)
        logits = model(x)
    assert ours["layer4"].shape == (2, 2048, 4, 4)
    for stage in STAGES:
        assert ours[stage].shape == ref[stage].shape, stage
        torch.testing.assert_close(ours[stage], ref[stage], rtol=1e-4, atol=1e-4, msg=stage)
    torch.testing.assert_close(logits, ref["fc"], rtol=1e-4, atol=1e-4)
    # the comparison discriminates: the v1 layout (stride on the 1×1 conv) gives other features
    wrong = helpers.reference(sd, 50, x, stride_on_first_conv=True)
    assert not torch.allclose(wrong["layer2"], ours["layer2"], rtol=1e-3, atol=1e-3)


def test_resnet50_state_dict_loads_through_the_vanp_loader(tmp_path, helpers) -> None:
    table = helpers.key_shapes(50, num_classes=None)
    sd = helpers.random_state_dict(table, seed=5)
    path = tmp_path / "vanp.pth"
    torch.save({"visual_encoder": sd, "epoch": 3}, path)
    model, report = load_vanp_checkpoint(path, VanpConfig())
    x = torch.rand(1, 3, 98, 126, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        feats = model.visual_encoder.forward_features(x)
        ref = helpers.reference(sd, 50, x)["layer4"]
    torch.testing.assert_close(feats, ref, rtol=1e-4, atol=1e-4)
    assert "visual_encoder" in report.loaded


def test_resnet18_width_scaled_matches_reference(tmp_path, helpers) -> None:
    table = helpers.key_shapes(18, width=8, num_classes=None)
    sd = _saved_and_loaded(helpers.random_state_dict(table, seed=9), tmp_path, "r18.pth")
    model = ResNet(18, width=8).eval()
    model.load_state_dict(sd, strict=True)
    x = torch.randn(3, 3, 61, 83, generator=torch.Generator().manual_seed(2))  # odd sizes
    with torch.no_grad():
        ours = model.forward_stages(x)
        ref = helpers.reference(sd, 18, x)
    for stage in STAGES:
        torch.testing.assert_close(ours[stage], ref[stage], rtol=1e-4, atol=1e-4, msg=stage)


def test_vanp_relu_hook_sees_the_block_output() -> None:
    """torchvision reuses one ReLU three times per Bottleneck; VANP's hook keeps the last call."""
    model = ResNet(50, width=8).eval()
    x = torch.rand(1, 3, 98, 126)
    with torch.no_grad(), capture_output(model, "layer4.2.relu") as hooked:
        feats = model.forward_features(x)
    assert torch.equal(hooked["output"], feats)


def test_unknown_depth_names_the_choices() -> None:
    with pytest.raises(
        ModelError, match=r"unknown ResNet depth 20; choose from \[18, 34, 50, 101, 152\]"
    ):
        ResNet(20)
