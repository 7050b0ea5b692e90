"""ProbeLabels (the probe as cached per-class weights) equals attention_probe."""

from __future__ import annotations

import math

import numpy as np

from vilam_viz.metrics.probe import ELSEWHERE, PEOPLE, STATIC, ProbeLabels, attention_probe


def test_cached_weights_give_attention_probes_values() -> None:
    rng = np.random.default_rng(3)
    labels = rng.choice([ELSEWHERE, PEOPLE, STATIC], size=(120, 160), p=[0.7, 0.1, 0.2])
    labels = labels.astype(np.uint8)
    fast = ProbeLabels(labels)
    for shape in ((4, 4), (3, 5), (120, 160), (9, 12)):
        for _ in range(3):
            a = rng.random(shape).astype(np.float32)
            want, got = attention_probe(a, labels), fast.probe(a)
            for w, g in zip(want, got, strict=True):
                assert math.isclose(w, g, rel_tol=1e-12, abs_tol=1e-12)


def test_a_class_without_pixels_is_nan() -> None:
    labels = np.zeros((30, 40), dtype=np.uint8)
    labels[5:10, 5:10] = PEOPLE
    got = ProbeLabels(labels).probe(np.linspace(0, 1, 16).reshape(4, 4))
    want = attention_probe(np.linspace(0, 1, 16).reshape(4, 4), labels)
    assert math.isnan(got.static) and math.isnan(want.static)
    assert math.isclose(got.people, want.people, rel_tol=1e-12)
    assert math.isclose(got.elsewhere, want.elsewhere, rel_tol=1e-12)
