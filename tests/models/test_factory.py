"""Presets, the factory, and the committed sample teacher."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from vilam_viz.errors import ConfigError
from vilam_viz.models import (
    PAPER_PRESET,
    SMALL_PRESET,
    StreamingAttention,
    load_preset,
    load_teacher,
    native_map_size,
)
from vilam_viz.models.checkpoint import read_safetensors

SAMPLE = Path(__file__).resolve().parents[2] / "recordings" / "models" / "sample_teacher"


def test_presets_hold_vanps_sizes() -> None:
    paper = load_preset(preset=PAPER_PRESET)
    m = paper.model
    assert (m.backbone.depth, m.image_size, m.obs_len, m.history_rate_hz) == (50, (98, 126), 6, 4.0)
    assert (m.feature_size, m.history.nhead, m.history.dim_feedforward, m.history.num_layers) == (
        512,
        4,
        1024,
        4,
    )
    assert (paper.pretrain.sim_coeff, paper.pretrain.std_coeff, paper.pretrain.cov_coeff) == (
        25.0,
        0.5,
        25.0,
    )
    assert paper.pretrain.goal_weight == 0.7 and m.action.pred_len == 20
    assert native_map_size(m) == (4, 4)
    small = load_preset(preset=SMALL_PRESET)
    assert small.model.backbone.depth == 18 and small.model.backbone.width == 16


def test_preset_override_errors_name_the_key() -> None:
    with pytest.raises(ConfigError, match=r"model\.backbone\.depth"):
        load_preset(preset=SMALL_PRESET, sets=["model.backbone.depth=20"])


def test_random_teacher_says_so() -> None:
    model, report = load_teacher(None, load_preset(preset=SMALL_PRESET).model)
    assert report.kind == "random-init" and not model.training


def test_sample_teacher_is_the_small_preset_and_small() -> None:
    if not (SAMPLE / "model.safetensors").is_file():
        pytest.fail(f"sample teacher missing: {SAMPLE} (make sample-teacher)")
    assert (SAMPLE / "model.safetensors").stat().st_size < 3_000_000
    model, _ = load_teacher(SAMPLE)
    assert model.cfg == load_preset(preset=SMALL_PRESET).model
    tensors, meta = read_safetensors(SAMPLE / "model.safetensors")
    assert (
        meta["stored_dtype"] == "float16"
        and tensors["visual_encoder.conv1.weight"].dtype == torch.float16
    )
    assert model.visual_encoder.conv1.weight.dtype == torch.float32
    stream = StreamingAttention(model)
    rng = np.random.default_rng(0)
    for i in range(3):
        out = stream.step(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8), i * 10**8)["model"]
    assert out.map.shape == (4, 4) and out.map.dtype == np.float32
    assert float(out.map.min()) == 0.0 and float(out.map.max()) == 1.0
