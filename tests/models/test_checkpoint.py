"""VANP `.pth` dicts and the project's safetensors checkpoints: loading, maps, and bad files."""

from __future__ import annotations

import zipfile
from pathlib import Path, PurePosixPath

import numpy as np
import pytest
import torch
from torch import nn

from vilam_viz.errors import ModelError
from vilam_viz.models.attention import capture_output
from vilam_viz.models.checkpoint import (
    load_checkpoint,
    load_model,
    load_vanp_checkpoint,
    save_checkpoint,
)
from vilam_viz.models.modeling_vanp import VanpModel


def _torch_transformer(cfg) -> nn.TransformerEncoder:
    """VANP's history encoder exactly as VANP builds it, from torch's own classes."""
    layer = nn.TransformerEncoderLayer(
        cfg.feature_size,
        cfg.history.nhead,
        cfg.history.dim_feedforward,
        dropout=0.4,
        activation="gelu",
        batch_first=True,
        norm_first=True,
    )
    return nn.TransformerEncoder(layer, cfg.history.num_layers, enable_nested_tensor=False)


def _vanp_dict(cfg, helpers, seed: int = 11) -> dict:
    """A dict shaped like VANP's train_pretext.py `save()` output, built without our modules
    except the action encoder (VANP-specific names, taken from a differently seeded model)."""
    torch.manual_seed(seed)
    table = helpers.key_shapes(cfg.backbone.depth, cfg.backbone.width, num_classes=None)
    visual = helpers.random_state_dict(table, seed)
    c = cfg.backbone.width * 8
    img_comp = nn.Sequential(nn.Linear(c, cfg.feature_size), nn.LeakyReLU())
    transformer = _torch_transformer(cfg)
    other = VanpModel(cfg.model_copy(update={"seed": seed + 1}))
    params = list(img_comp.parameters()) + list(transformer.parameters())
    opt = torch.optim.AdamW(params, lr=5e-4)
    sum(p.sum() for p in params).backward()
    opt.step()
    return {
        "time": "2024-07-29 10:00:00.000000",
        "epoch": 10,
        "iteration": 1234,
        "visual_encoder": visual,
        "action_encoder": other.action_encoder.state_dict(),
        "transformer_encoder": transformer.state_dict(),
        "img_compressor": img_comp.state_dict(),
        "action_compressor": other.action_compressor.state_dict(),
        "model_name": "PretextModel",
        "optimizer": opt.state_dict(),
        "optimizer_name": "AdamW",
        "best": np.float64(0.25),
        "e_loss": [np.float64(1.5), np.float64(0.9)],
        "e_loss_dt": [np.float64(0.3)],
        "e2e_model": {
            **{f"image_encoder.{k}": v for k, v in visual.items()},
            "controller.ctx_token_emb": torch.full((1, 1, cfg.feature_size), 0.125),
        },
    }


def _frames(cfg, b: int = 2, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, cfg.obs_len, 3, *cfg.image_size, generator=g)


def test_vanp_checkpoint_loads_and_map_is_the_direct_channel_mean(
    tmp_path, tiny_config, helpers
) -> None:
    data = _vanp_dict(tiny_config, helpers)
    path = tmp_path / "vanp-E10.pth"
    torch.save(data, path)
    model, report = load_vanp_checkpoint(path, tiny_config)
    for group in ("visual_encoder", "transformer_encoder", "img_compressor", "action_encoder"):
        own = getattr(model, group).state_dict()
        for key, value in data[group].items():
            assert torch.equal(own[key], value), f"{group}.{key}"
    assert torch.equal(model.ctx_token_emb, data["e2e_model"]["controller.ctx_token_emb"])
    assert "reg_token_emb" in report.initialised
    assert "positional_encoding.positional_encoding" in report.initialised
    assert "projector" in report.initialised and "map_head" in report.initialised
    assert not model.training

    frames = _frames(tiny_config)
    with torch.no_grad(), capture_output(model.visual_encoder, "layer4.1.relu") as hooked:
        maps = model.attention_maps(frames)
    # VANP's own recipe: hook layer4[-1].relu on the newest frame, mean over channels
    newest = hooked["output"].view(2, tiny_config.obs_len, *hooked["output"].shape[1:])[:, -1]
    direct = newest.mean(dim=1)
    lo = direct.flatten(1).min(1).values[:, None, None]
    hi = direct.flatten(1).max(1).values[:, None, None]
    assert torch.equal(maps.vanp, (direct - lo) / (hi - lo))
    assert torch.equal(maps.history, maps.vanp)  # the zero-initialised head: VANP's map exactly
    assert maps.vanp.dtype == torch.float32 and maps.vanp.shape == (2, 4, 4)
    # ... and from the raw file, without our ResNet at all
    x = (frames[:, -1] - model.pixel_mean) / model.pixel_std
    ref = helpers.reference(data["visual_encoder"], 18, x)["layer4"].mean(dim=1)
    ref = (ref - ref.flatten(1).min(1).values[:, None, None]) / (
        ref.flatten(1).max(1).values - ref.flatten(1).min(1).values
    )[:, None, None]
    torch.testing.assert_close(maps.vanp, ref, rtol=1e-4, atol=1e-5)


def test_history_encoder_computes_torchs_transformer(tmp_path, tiny_config, helpers) -> None:
    data = _vanp_dict(tiny_config, helpers)
    torch.save(data, tmp_path / "v.pth")
    model, _ = load_vanp_checkpoint(tmp_path / "v.pth", tiny_config)
    ref = _torch_transformer(tiny_config).eval()
    ref.load_state_dict(data["transformer_encoder"])
    emb = torch.randn(3, tiny_config.obs_len, tiny_config.feature_size)
    with torch.no_grad():
        tokens = (
            torch.cat(
                [model.ctx_token_emb.expand(3, -1, -1), emb, model.reg_token_emb.expand(3, -1, -1)],
                1,
            )
            + model.positional_encoding.positional_encoding
        )
        torch.testing.assert_close(
            model.encode_history(emb), ref(tokens)[:, 0], rtol=1e-5, atol=1e-5
        )


def test_numpy_1x_pickles_load_too(tmp_path, tiny_config, helpers) -> None:
    """Files written under numpy 1.x name numpy.core.multiarray, not numpy._core."""
    path = tmp_path / "new.pth"
    torch.save(_vanp_dict(tiny_config, helpers), path)
    old = tmp_path / "old.pth"
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(old, "w", zipfile.ZIP_STORED) as zout:
        for item in zin.infolist():
            payload = zin.read(item.filename)
            if PurePosixPath(item.filename).name == "data.pkl":
                assert b"numpy._core.multiarray" in payload
                payload = payload.replace(b"numpy._core.multiarray", b"numpy.core.multiarray")
            zout.writestr(item, payload)
    _, report = load_vanp_checkpoint(old, tiny_config)
    assert "visual_encoder" in report.loaded


def test_unsafe_pickle_is_refused_not_executed(tmp_path) -> None:
    path = tmp_path / "evil.pth"
    torch.save({"visual_encoder": {}, "where": Path("/etc")}, path)
    with pytest.raises(ModelError, match=r"evil\.pth: not a readable torch checkpoint"):
        load_vanp_checkpoint(path)


def test_shape_mismatch_names_first_key_and_both_shapes(tmp_path, tiny_config, helpers) -> None:
    torch.save(_vanp_dict(tiny_config, helpers), tmp_path / "w8.pth")
    wider = tiny_config.model_copy(
        update={"backbone": tiny_config.backbone.model_copy(update={"width": 16})}
    )
    with pytest.raises(ModelError) as err:
        load_vanp_checkpoint(tmp_path / "w8.pth", wider)
    msg = str(err.value)
    assert "w8.pth" in msg and "visual_encoder.conv1.weight" in msg
    assert "(8, 3, 7, 7)" in msg and "(16, 3, 7, 7)" in msg


@pytest.mark.parametrize("payload", [b"", b"not a checkpoint at all" * 10, bytes(range(256)) * 4])
def test_garbage_files_name_the_file(tmp_path, payload: bytes) -> None:
    for name in ("bad.pth", "bad.safetensors"):
        path = tmp_path / name
        path.write_bytes(payload)
        with pytest.raises(ModelError, match=rf"{name}"):
            load_model(path)


def test_missing_visual_encoder_is_reported(tmp_path) -> None:
    torch.save({"epoch": 1, "optimizer": {}}, tmp_path / "x.pth")
    with pytest.raises(ModelError, match=r"x\.pth: no 'visual_encoder'"):
        load_model(tmp_path / "x.pth")


def test_project_checkpoint_round_trip(tmp_path, tiny_config) -> None:
    model = VanpModel(tiny_config.model_copy(update={"seed": 4})).eval()
    out = save_checkpoint(model, tmp_path / "ckpt", metadata={"epoch": "3"})
    assert sorted(p.name for p in out.iterdir()) == ["config.yaml", "model.safetensors"]
    loaded, report = load_checkpoint(out)
    assert loaded.cfg == model.cfg and "epoch 3" in report.loaded
    for key, value in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key
    frames = _frames(tiny_config)
    with torch.no_grad():
        assert torch.equal(loaded.attention_maps(frames).vanp, model.attention_maps(frames).vanp)
    # half-precision storage for small committed checkpoints: loads back as float32
    half = save_checkpoint(model, tmp_path / "half", dtype=torch.float16)
    small, _ = load_model(half)
    assert small.visual_encoder.conv1.weight.dtype == torch.float32
    assert (half / "model.safetensors").stat().st_size < 0.6 * (
        out / "model.safetensors"
    ).stat().st_size
    with torch.no_grad():
        diff = (small.attention_maps(frames).vanp - model.attention_maps(frames).vanp).abs().max()
    assert diff < 0.05


def test_project_checkpoint_against_another_config(tmp_path, tiny_config) -> None:
    save_checkpoint(VanpModel(tiny_config), tmp_path / "c")
    other = tiny_config.model_copy(update={"feature_size": 48})
    with pytest.raises(
        ModelError,
        match=r"c/model\.safetensors: ctx_token_emb has shape \(1, 1, 32\) in the checkpoint but \(1, 1, 48\) in the model config",
    ):
        load_checkpoint(tmp_path / "c", other)


def test_truncated_safetensors_names_the_file(tmp_path, tiny_config) -> None:
    out = save_checkpoint(VanpModel(tiny_config), tmp_path / "t")
    weights = out / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    with pytest.raises(ModelError, match=r"model\.safetensors: not a readable safetensors file"):
        load_checkpoint(out)
