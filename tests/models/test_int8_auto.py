"""Precision `auto`: int8 where the runtime runs it and the load check on calibration frames is
within tolerance, else what `auto` meant before; torch streams unchanged bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from vilam_viz.core.calibration import (
    CALIBRATION_FRAMES,
    CALIBRATION_SPACING_S,
    SAMPLE_RECORDING,
    first_frames,
    recording_calibration,
    sample_calibration,
)
from vilam_viz.models import runtime as runtime_mod
from vilam_viz.models.streaming import (
    CalibrationFrames,
    StreamingAttention,
    map_difference,
    resolve_precision,
)

CAMERA_HZ = 15.0

needs_ort = pytest.mark.skipif(
    not runtime_mod.runtime_available("onnxruntime"), reason="onnxruntime not installed"
)
needs_sample = pytest.mark.skipif(
    not SAMPLE_RECORDING.exists(), reason="the sample recording is not in this checkout"
)


def _later_frames(n: int) -> list[np.ndarray]:
    """Frames of the sample recording after the calibration frames (never checked at load)."""
    from vilam_viz.recording import open_recording

    out = []
    with open_recording(SAMPLE_RECORDING) as rec:
        for i, frame in enumerate(rec.frames()):
            if i >= 80 and i % 7 == 0:
                out.append(frame.image.rgb())
            if len(out) == n:
                break
    return out


def _maps(stream: StreamingAttention, frames: list[np.ndarray]) -> list[np.ndarray]:
    out = []
    for i, img in enumerate(frames):
        res = stream.step(img, 10**9 + round(i * 1e9 / CAMERA_HZ), "r")
        out += [m for k in sorted(res) for m in (res[k].vanp_map, res[k].history_map)]
    return out


@needs_sample
def test_calibration_frames_are_the_recordings_first_frames_spaced() -> None:
    from vilam_viz.recording import open_recording

    got = first_frames(SAMPLE_RECORDING)
    assert len(got) == CALIBRATION_FRAMES
    # the same frames picked by hand: the first ones at least the spacing apart
    want, last = [], None
    with open_recording(SAMPLE_RECORDING) as rec:
        for frame in rec.frames():
            if last is None or frame.stamp_ns - last >= CALIBRATION_SPACING_S * 1e9:
                want.append(frame.image.rgb())
                last = frame.stamp_ns
            if len(want) == CALIBRATION_FRAMES:
                break
    assert all(np.array_equal(a, b) for a, b in zip(got, want, strict=True))
    assert not np.array_equal(got[0], got[-1])
    # read once, then kept; the source says what they are
    calib = recording_calibration(SAMPLE_RECORDING)
    assert calib.images() is calib.images()
    assert "scenario2_seed0.bag" in calib.source and str(CALIBRATION_FRAMES) in calib.source


@needs_sample
def test_a_process_decodes_the_sample_calibration_frames_once(monkeypatch) -> None:
    """Every stack of a worker that asks for the sample's calibration frames gets them from
    one decoding of the recording (`sample_calibration`: one object per process)."""
    import vilam_viz.core.calibration as calibration_mod

    decoded: list[int] = []
    real = calibration_mod.first_frames

    def counting(*args, **kw):
        decoded.append(1)
        return real(*args, **kw)

    monkeypatch.setattr(calibration_mod, "first_frames", counting)
    sample_calibration.cache_clear()
    try:
        frames = [sample_calibration().images() for _ in range(3)]
    finally:
        sample_calibration.cache_clear()  # later tests get an object without the counter
    assert len(decoded) == 1
    assert all(f is frames[0] for f in frames) and len(frames[0]) == CALIBRATION_FRAMES


@needs_ort
@needs_sample
def test_auto_runs_int8_within_the_tolerance_and_falls_back_outside(
    noisy_pair, tiny_config
) -> None:
    pair = noisy_pair()
    auto = tiny_config.inference.model_copy(update={"precision": "auto", "runtime": "onnxruntime"})
    calib = sample_calibration()
    # a tolerance the tiny random models meet (the default 0.02 they miss narrowly: 0.02-0.03)
    loose = StreamingAttention(pair, inference=auto, calibration=calib, int8_tolerance=(0.1, 0.99))
    chk = loose.int8_check
    assert chk is not None and chk.maps == (CALIBRATION_FRAMES // 2) * 2 * 2
    assert loose.precision == "int8" and loose.runtime == "onnxruntime"
    assert 0.0 < chk.max_abs <= 0.1 and chk.min_cosine >= 0.99
    note = loose.precision_note
    assert note is not None and note.startswith("maps: int8 in onnxruntime (precision auto)")
    assert f"max abs {chk.max_abs:.3g}" in note and "scenario2_seed0.bag" in note
    # a tolerance below what int8 measured: the same real check fails, auto means what it did
    tight = StreamingAttention(
        pair, inference=auto, calibration=calib, int8_tolerance=(chk.max_abs / 2, 0.99)
    )
    assert tight.int8_check is not None and tight.int8_check.max_abs == pytest.approx(chk.max_abs)
    assert tight.precision == resolve_precision("auto")
    assert tight.precision_note is not None and "int8 outside" in tight.precision_note
    # on frames neither check saw: int8 differs from float32 within its bound, the fallback not
    exact = StreamingAttention(pair)
    frames = _later_frames(4)
    ref = _maps(exact, frames)
    int8_diff = map_difference(ref, _maps(loose, frames))
    assert 1e-4 < int8_diff.max_abs <= 0.1
    fallback_diff = map_difference(ref, _maps(tight, frames))
    tol = 1e-2 if tight.precision == "bfloat16" else 1e-4
    assert fallback_diff.max_abs < tol


@needs_ort
def test_auto_without_calibration_frames_says_so_and_runs_as_before(
    noisy_pair, tiny_config
) -> None:
    pair = noisy_pair()
    auto = tiny_config.inference.model_copy(update={"precision": "auto", "runtime": "onnxruntime"})
    stream = StreamingAttention(pair, inference=auto)
    assert stream.precision == resolve_precision("auto") and stream.int8_check is None
    assert stream.precision_note is not None and "no calibration frames" in stream.precision_note
    empty = CalibrationFrames("an empty recording", lambda: [])
    assert StreamingAttention(pair, inference=auto, calibration=empty).int8_check is None


def test_auto_on_torch_is_unchanged_and_reads_no_calibration(noisy_pair, tiny_config) -> None:
    pair = noisy_pair()
    reads: list[int] = []

    def load() -> list[np.ndarray]:
        reads.append(1)
        return [np.zeros((48, 64, 3), np.uint8)] * 4

    auto = tiny_config.inference.model_copy(update={"precision": "auto", "runtime": "torch"})
    stream = StreamingAttention(pair, inference=auto, calibration=CalibrationFrames("x", load))
    plain = StreamingAttention(
        pair, inference=auto.model_copy(update={"precision": resolve_precision("auto")})
    )
    assert stream.precision == plain.precision == resolve_precision("auto")
    assert stream.runtime == "torch" and stream.precision_note is None and not reads
    rng = np.random.default_rng(3)
    frames = [rng.integers(0, 256, (96, 128, 3), dtype=np.uint8) for _ in range(5)]
    for a, b in zip(_maps(stream, frames), _maps(plain, frames), strict=True):
        assert np.array_equal(a, b)  # bit for bit


@needs_ort
def test_int8_models_are_cached_by_what_makes_them_and_rebuilt_when_corrupt(
    noisy_pair, tmp_path, monkeypatch, caplog, tiny_config
) -> None:
    import logging

    from vilam_viz.config import PROJECT_ROOT

    folder = tmp_path / "cache"
    monkeypatch.setenv(runtime_mod.INT8_CACHE_ENV, str(folder))
    pair = noisy_pair()
    int8 = tiny_config.inference.model_copy(update={"precision": "int8", "runtime": "onnxruntime"})
    rng = np.random.default_rng(11)
    images = [rng.integers(0, 256, (96, 128, 3), dtype=np.uint8) for _ in range(6)]
    frames = [rng.integers(0, 256, (96, 128, 3), dtype=np.uint8) for _ in range(3)]

    def build(calib: list[np.ndarray]) -> StreamingAttention:
        return StreamingAttention(pair, inference=int8, calibration=calib, int8_tolerance=(1, 0))

    first = build(images)
    assert first.precision == "int8"
    entries = sorted(folder.glob("*.onnx"))
    assert len(entries) == 1  # the frame graph; the batched backbone is quantized on first use
    entry = entries[0].read_bytes()
    want = _maps(first, frames)
    with caplog.at_level(logging.INFO, logger="vilam_viz.models.runtime"):
        second = build(images)
    assert "read from the cache" in caplog.text
    assert sorted(folder.glob("*.onnx")) == entries and entries[0].read_bytes() == entry
    assert all(np.array_equal(a, b) for a, b in zip(want, _maps(second, frames), strict=True))
    # an entry cut short is found out, rebuilt (the same bytes) and replaced
    entries[0].write_bytes(entry[: len(entry) // 2])
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="vilam_viz.models.runtime"):
        third = build(images)
    assert "corrupt" in caplog.text and entries[0].read_bytes() == entry
    assert all(np.array_equal(a, b) for a, b in zip(want, _maps(third, frames), strict=True))
    # other calibration frames make another model, under another key
    build(images[::-1])
    assert len(list(folder.glob("*.onnx"))) == 2
    assert not list(folder.glob("*.tmp*"))  # written atomically, nothing half-written left
    # only the most recently used entries are kept
    monkeypatch.setattr(runtime_mod, "INT8_CACHE_KEEP", 1)
    build(images[1:])
    kept = list(folder.glob("*.onnx"))
    assert len(kept) == 1 and kept[0] not in entries
    # the default folder is the user's cache, never the project; "off" keeps nothing
    monkeypatch.delenv(runtime_mod.INT8_CACHE_ENV)
    default = runtime_mod.int8_cache_dir()
    assert default is not None and not default.resolve().is_relative_to(PROJECT_ROOT.resolve())
    monkeypatch.setenv(runtime_mod.INT8_CACHE_ENV, "off")
    assert runtime_mod.int8_cache_dir() is None
