"""The ground textures' fast path (planes, lookups, in-place float32) is bit for bit the plain
per-texel formula, for every surface kind and a band layout with seams."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vilam_viz.sim import ground
from vilam_viz.sim.config import GroundBand


def _plain_pattern(
    kind: str, xs: np.ndarray, ys: np.ndarray, rng: np.random.Generator, res: float
) -> np.ndarray:
    """The formula as first written, over whole (h, w, 3) arrays: the reference."""
    h, w = ys.shape[0], xs.shape[1]
    img = np.broadcast_to(np.array(ground._BASE[kind], dtype=np.float32), (h, w, 3)).copy()
    big = ground._smooth_noise(rng, (h, w), 2.0 / res)
    mid = ground._smooth_noise(rng, (h, w), 0.35 / res)
    grain = rng.standard_normal((h, w)).astype(np.float32)
    if kind == "asphalt":
        shade = 6 * big + 5 * mid + 3 * grain
    elif kind == "grass":
        shade = 14 * big + 12 * mid + 7 * grain
        img[..., 1] += 8 * mid
    elif kind == "gravel":
        shade = 6 * big + 12 * grain
    else:
        shade = 5 * big + 4 * mid + 1.5 * grain
    img += shade[..., None]
    if kind in ("paving", "tiles", "concrete"):
        step = {"paving": 0.6, "tiles": 0.5, "concrete": 3.0}[kind]
        gx, gy = np.mod(xs, step), np.mod(ys, step)
        joint = (np.minimum(gx, step - gx) < 0.012) | (np.minimum(gy, step - gy) < 0.012)
        cell = (
            np.floor(xs / step).astype(np.int64) * 7919
            + np.floor(ys / step).astype(np.int64) * 104729
        ) % 97
        if kind == "tiles":
            checker = ((np.floor(xs / step) + np.floor(ys / step)) % 2).astype(np.float32)
            img -= 22 * checker[..., None]
        img += ((cell.astype(np.float32) / 97.0 - 0.5) * 12)[..., None]
        img[joint] -= 38
    return img


def test_every_kind_is_the_plain_formula_bit_for_bit() -> None:
    """Negative and positive world coordinates (the cell index's modulo), joints on both axes."""
    res = 0.025
    xs = (-7.3 + np.arange(420, dtype=np.float32) * res)[None, :]
    ys = (4.1 - np.arange(300, dtype=np.float32) * res)[:, None]
    for kind in ground._BASE:
        fast = ground._pattern(kind, xs, ys, np.random.default_rng(7), res)
        plain = _plain_pattern(kind, xs, ys, np.random.default_rng(7), res)
        assert fast.shape == (3, 300, 420) and fast.dtype == np.float32, kind
        assert np.array_equal(cv2.merge(list(fast)), plain), kind
        if kind in ("paving", "tiles", "concrete"):
            assert (plain < np.median(plain) - 30).any(), kind  # joints are drawn


def test_a_banded_texture_is_the_plain_formulas(monkeypatch: pytest.MonkeyPatch) -> None:
    """The whole texture (bands, seams, mip levels) with the plain formula patched in is equal."""
    bands = [
        GroundBand(kind="asphalt", y_min=-1.0, y_max=1.0),
        GroundBand(kind="grass", y_min=1.0, y_max=2.5),
        GroundBand(kind="tiles", y_min=-2.5, y_max=-1.0),
    ]
    extent = (-4.0, 6.0, -4.0, 4.0)
    fast = ground.ground_texture(bands, "paving", extent, 0.025)
    monkeypatch.setattr(ground, "_pattern", lambda *a: np.moveaxis(_plain_pattern(*a), -1, 0))
    plain = ground.ground_texture(bands, "paving", extent, 0.025)
    assert len(fast.levels) == len(plain.levels) == 6
    for a, b in zip(fast.levels, plain.levels, strict=True):
        assert a.dtype == np.uint8 and np.array_equal(a, b)
