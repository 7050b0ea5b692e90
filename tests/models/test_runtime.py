"""Backbone runtimes: the same maps from torch, ONNX Runtime and OpenVINO; clean fallbacks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vilam_viz.errors import ModelError
from vilam_viz.models import runtime as runtime_mod
from vilam_viz.models.configuration_vanp import StudentConfig
from vilam_viz.models.modeling_vanp import VanpModel
from vilam_viz.models.modeling_vilam import VilamStudent
from vilam_viz.models.runtime import BackbonePass, compile_backbone, resolve_runtime
from vilam_viz.models.streaming import StreamingAttention, shared_unit_count

CAMERA_HZ = 15.0


def _frames(n: int, seed: int = 0) -> list[tuple[np.ndarray, int]]:
    rng = np.random.default_rng(seed)
    return [
        (rng.integers(0, 256, (120, 160, 3), dtype=np.uint8), 10**9 + round(i * 1e9 / CAMERA_HZ))
        for i in range(n)
    ]


def test_backbone_pass_equals_each_models_own_features(noisy_pair) -> None:
    pair = noisy_pair()
    models = [pair["teacher"], pair["student"].merged()]  # type: ignore[union-attr]
    shared = shared_unit_count(models)
    assert 0 < shared < 9  # the stem and blocks up to layer3 are shared, layer4 is not
    example = torch.rand(1, 3, 64, 80)
    fn = compile_backbone(BackbonePass(models, shared), "torch", example, channels_last=False)
    x = torch.rand(3, 3, 64, 80)
    with torch.inference_mode():
        want = [m.frame_features(x) for m in models]
    got = fn(x)
    assert len(got) == 2
    for g, w in zip(got, want, strict=True):
        assert torch.equal(g, w)


def test_fused_heads_equal_each_models_own_features(noisy_pair) -> None:
    pair = noisy_pair()
    models = [pair["teacher"], pair["student"].merged()]  # type: ignore[union-attr]
    with torch.no_grad():  # BatchNorm statistics away from identity, so the folding matters;
        for m in models:  # the same in both models, so the trunk stays shared
            g = torch.Generator().manual_seed(3)
            for bn in m.modules():
                if isinstance(bn, torch.nn.BatchNorm2d):
                    bn.running_mean.normal_(0, 0.2, generator=g)
                    bn.running_var.uniform_(0.5, 2.0, generator=g)
                    bn.weight.data.uniform_(0.5, 1.5, generator=g)
    assert 0 < shared_unit_count(models) < 9
    fused = BackbonePass(models, shared_unit_count(models), fuse_heads=True).eval()
    assert fused.fused is not None
    x = torch.rand(3, 3, 64, 80)
    with torch.inference_mode():
        want = [m.frame_features(x) for m in models]
        got = fused(x)
    for g_, w in zip(got, want, strict=True):
        assert g_.shape == w.shape
        assert float((g_ - w).abs().max()) <= 1e-5 * float(w.abs().max())


@pytest.mark.parametrize("name", ["onnxruntime", "openvino"])
def test_other_runtimes_give_the_same_maps(noisy_pair, name, tiny_config) -> None:
    if not runtime_mod.runtime_available(name):
        pytest.skip(f"{name} not installed (optional extra)")
    pair = noisy_pair()
    exact = StreamingAttention(pair)
    other = StreamingAttention(
        pair, inference=tiny_config.inference.model_copy(update={"runtime": name})
    )
    assert other.runtime == name and exact.runtime == "torch"
    baseline = StreamingAttention(pair, use_cache=False)  # a batch of frames through the runtime
    other_nc = StreamingAttention(
        pair, use_cache=False, inference=tiny_config.inference.model_copy(update={"runtime": name})
    )
    worst = 0.0
    for img, t in _frames(8, seed=4):
        a, b = exact.step(img, t), other.step(img, t)
        c, d = baseline.step(img, t), other_nc.step(img, t)
        for k in a:
            for x, y in ((a[k], b[k]), (c[k], d[k])):
                worst = max(worst, float(np.abs(x.map - y.map).max()))
                worst = max(worst, float(np.abs(x.vanp_map - y.vanp_map).max()))
    assert worst < 1e-4


@pytest.mark.parametrize("name", ["onnxruntime", "openvino"])
def test_whole_frame_graph_gives_torchs_maps_and_history(
    name, tiny_config, tiny_student_config
) -> None:
    """`step` through the one-call frame graph (backbone, history Transformer, maps) against the
    torch stream over 10 frames: from the first (the history all the newest frame) through a
    full history window, with a no-history student, and batched steps after it (which build the
    backbone-alone pass on first use) feeding the same cache."""
    if not runtime_mod.runtime_available(name):
        pytest.skip(f"{name} not installed (optional extra)")
    teacher = VanpModel(tiny_config).eval()
    no_hist = VanpModel(tiny_config.model_copy(update={"use_history": False})).eval()
    with torch.no_grad():  # map_head away from zero: the history map depends on the history
        for m in (teacher, no_hist):
            for p in m.map_head.parameters():
                p.normal_(0, 0.5, generator=torch.Generator().manual_seed(2))
    pair = {"teacher": teacher, "student": VilamStudent(teacher, tiny_student_config).eval()}
    models = {**pair, "no_history": VilamStudent(no_hist, tiny_student_config).eval()}
    exact = StreamingAttention(models)
    inf = tiny_config.inference.model_copy(update={"runtime": name})
    graph = StreamingAttention(models, inference=inf)
    assert graph.frame_graph and graph._frame is not None and graph._backbone is None
    assert not StreamingAttention(
        models, inference=inf.model_copy(update={"frame_graph": False})
    ).frame_graph
    frames = _frames(14, seed=9)
    worst = 0.0
    for img, t in frames[:10]:
        a, b = exact.step(img, t), graph.step(img, t)
        for k in a:
            assert a[k].history_stamps_ns == b[k].history_stamps_ns
            assert b[k].vanp_map.dtype == np.float32 and b[k].map.shape == a[k].map.shape
            for x, y in ((a[k].vanp_map, b[k].vanp_map), (a[k].history_map, b[k].history_map)):
                worst = max(worst, float(np.abs(x - y).max()))
    assert worst < 1e-4
    assert float(np.abs(b["teacher"].history_map - b["teacher"].vanp_map).max()) > 1e-3
    imgs, stamps = [f[0] for f in frames[10:]], [f[1] for f in frames[10:]]
    many_a, many_b = exact.step_many(imgs, stamps), graph.step_many(imgs, stamps)
    assert graph._backbone is not None  # built for the batch
    for a, b in zip(many_a, many_b, strict=True):
        for k in a:
            assert float(np.abs(a[k].history_map - b[k].history_map).max()) < 1e-4
    img, t = _frames(1, seed=10)[0]
    a, b = exact.step(img, stamps[-1] + 70_000_000), graph.step(img, stamps[-1] + 70_000_000)
    assert all(float(np.abs(a[k].history_map - b[k].history_map).max()) < 1e-4 for k in a)


def _motion_models(tiny_config) -> dict[str, VanpModel | VilamStudent]:
    """A teacher, a 2x motion student (the sample student's kind) and its no-history ablation,
    their heads perturbed so every map depends on the history."""
    torch.manual_seed(0)
    teacher = VanpModel(tiny_config.model_copy(update={"seed": 5})).eval()
    with torch.no_grad():
        teacher.map_head.weight.normal_(0, 0.5, generator=torch.Generator().manual_seed(2))
    out: dict[str, VanpModel | VilamStudent] = {"teacher": teacher}
    for name, over in (("motion", {}), ("no_history", {"use_history": False})):
        sc = StudentConfig(
            rank=2,
            alpha=4.0,
            dropout=0.0,
            backbone_targets=["layer4.*"],
            attention="motion",
            motion_upscale=2,
            **over,
        )
        student = VilamStudent(teacher, sc).eval()
        g = torch.Generator().manual_seed(len(out))
        with torch.no_grad():
            for p in student.trainable_parameters().values():
                p.add_(torch.randn(p.shape, generator=g) * 0.05)
        out[name] = student
    return out


@pytest.mark.parametrize("name", ["onnxruntime", "openvino"])
def test_whole_frame_graph_runs_motion_students(name, tiny_config) -> None:
    """A motion student's frame in one call: `step` through the frame graph (the history's
    layer4 outputs an input, the new frame's an output the cache keeps) gives torch's maps,
    motion map included, and cache; batched steps after it feed the same cache."""
    if not runtime_mod.runtime_available(name):
        pytest.skip(f"{name} not installed (optional extra)")
    models = _motion_models(tiny_config)
    exact = StreamingAttention(models)
    inf = tiny_config.inference.model_copy(update={"runtime": name})
    graph = StreamingAttention(models, inference=inf)
    assert graph.frame_graph and graph._frame is not None and graph._backbone is None
    frames = _frames(24, seed=12)
    worst = 0.0
    for img, t in frames[:16]:  # past the 1.5 s window
        a, b = exact.step(img, t), graph.step(img, t)
        for k in a:
            assert a[k].history_stamps_ns == b[k].history_stamps_ns
            for field in ("map", "vanp_map", "history_map"):
                x, y = a[k].get(field), b[k].get(field)
                assert x.shape == y.shape and y.dtype == np.float32
                worst = max(worst, float(np.abs(x - y).max()))
    assert worst < 1e-4
    assert b["motion"].get("map").shape == tuple(2 * s for s in a["teacher"].get("map").shape)
    lone = StreamingAttention(models).step(*frames[15])["motion"].get("map")
    assert float(np.abs(b["motion"].get("map") - lone).max()) > 1e-3  # the history matters
    for n in ("motion", "no_history"):
        ca, cb = exact._caches[""], graph._caches[""]
        assert ca.stamps == cb.stamps and len(cb.features[n]) == len(ca.stamps)
        fa, fb = torch.stack(ca.features[n]), torch.stack(cb.features[n])
        torch.testing.assert_close(fb, fa, rtol=0, atol=1e-5 * float(fa.abs().max()))
    imgs, stamps = [f[0] for f in frames[16:]], [f[1] for f in frames[16:]]
    for a, b in zip(exact.step_many(imgs, stamps), graph.step_many(imgs, stamps), strict=True):
        for k in a:
            assert float(np.abs(a[k].get("map") - b[k].get("map")).max()) < 1e-4


@pytest.mark.skipif(
    not runtime_mod.runtime_available("onnxruntime"), reason="onnxruntime not installed"
)
def test_onnxruntime_threads_spin_only_where_asked(noisy_pair, monkeypatch, tiny_config) -> None:
    """Every ONNX Runtime session a stream makes (frame graph, and the batched backbone built
    on first use) carries `inference.spinning` as ORT's allow_spinning entry (default off)."""
    sessions: list[object] = []
    real = runtime_mod.ort_session

    def spy(model: bytes, threads: int, options: dict | None = None) -> object:
        sessions.append(real(model, threads, options))
        return sessions[-1]

    monkeypatch.setattr(runtime_mod, "ort_session", spy)
    pair = noisy_pair()
    frames = _frames(3, seed=11)
    for spinning, want in ((False, "0"), (True, "1")):
        sessions.clear()
        inf = tiny_config.inference.model_copy(
            update={"runtime": "onnxruntime", "spinning": spinning}
        )
        stream = StreamingAttention(pair, inference=inf)
        stream.step(*frames[0])
        stream.step_many([f[0] for f in frames[1:]], [f[1] for f in frames[1:]])
        assert len(sessions) == 2  # the frame graph, then the batched backbone
        for sess in sessions:
            entry = sess.get_session_options().get_session_config_entry(  # type: ignore[attr-defined]
                "session.intra_op.allow_spinning"
            )
            assert entry == want


def test_auto_falls_back_to_torch_without_the_extras(monkeypatch) -> None:
    monkeypatch.setattr(runtime_mod.importlib.util, "find_spec", lambda name: None)
    assert resolve_runtime("auto") == "torch"
    with pytest.raises(ModelError, match=r"vilam-viz\[openvino\]"):
        resolve_runtime("openvino")
    with pytest.raises(ModelError, match=r"vilam-viz\[onnx\]"):
        resolve_runtime("onnxruntime")


def test_auto_prefers_the_first_installed(monkeypatch) -> None:
    monkeypatch.setattr(runtime_mod, "runtime_available", lambda name: name != "openvino")
    assert resolve_runtime("auto") == "onnxruntime"
    monkeypatch.setattr(runtime_mod, "runtime_available", lambda name: True)
    assert resolve_runtime("auto") == "openvino"


def test_models_runtime_reaches_the_stream() -> None:
    from vilam_viz.core.config import ModelsConfig
    from vilam_viz.models.factory import build_attention

    plain, _, plain_notes = build_attention(ModelsConfig(students={}), [])
    assert plain.runtime == "torch"  # the sample teacher's own setting
    assert not any(n.startswith("maps:") for n in plain_notes)
    if not runtime_mod.runtime_available("onnxruntime"):
        pytest.skip("onnxruntime not installed (optional extra)")
    fast, _, notes = build_attention(ModelsConfig(students={}, runtime="onnxruntime"), [])
    assert fast.runtime == "onnxruntime"
    assert "maps: float32 in onnxruntime" in notes  # the run says it left torch
    for img, t in _frames(3, seed=5):
        a, b = plain.step(img, t), fast.step(img, t)
    assert max(float(np.abs(a[k].map - b[k].map).max()) for k in a) < 1e-4


needs_ort = pytest.mark.skipif(
    not runtime_mod.runtime_available("onnxruntime"), reason="onnxruntime not installed"
)


def _sample_frames(n: int, every: int = 5) -> list[np.ndarray]:
    """Real camera frames of the committed sample recording, read the way the replay reads them."""
    from vilam_viz.config import PROJECT_ROOT
    from vilam_viz.recording import open_recording

    rec = open_recording(PROJECT_ROOT / "recordings" / "sample" / "scenario2_seed0.bag")
    out = []
    for i, frame in enumerate(rec.frames()):
        if i % every == 0:
            out.append(frame.image.rgb())
        if len(out) == n:
            break
    assert len(out) == n
    return out


@needs_ort
def test_int8_model_holds_int8_ops_and_ort_runs_them(noisy_pair, tmp_path) -> None:
    import onnx

    pair = noisy_pair()
    models = [pair["teacher"], pair["student"].merged()]  # type: ignore[union-attr]
    module = BackbonePass(models, shared_unit_count(models))
    calib = torch.rand(4, 3, 64, 80)
    q = runtime_mod.quantize_backbone(module, calib[:1], calib, float_stem=False)
    graph = onnx.load_from_string(q).graph
    ops = {n.op_type for n in graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops
    int8_weights = [t for t in graph.initializer if t.data_type == onnx.TensorProto.INT8]
    n_conv = sum(n.op_type == "Conv" for n in graph.node)
    assert len(int8_weights) >= n_conv > 0  # every convolution's weights stored as int8
    # ONNX Runtime fuses the QDQ pairs: the graph it runs computes the convolutions in int8
    optimized = tmp_path / "optimized.onnx"
    runtime_mod.ort_session(q, 1, {"optimized_model_filepath": optimized})
    run_ops = {n.op_type for n in onnx.load(str(optimized)).graph.node}
    assert "QLinearConv" in run_ops
    assert "Conv" not in run_ops and "FusedConv" not in run_ops  # none left in float32
    # the default keeps the stem's convolution float32, and only it
    q = runtime_mod.quantize_backbone(module, calib[:1], calib)
    runtime_mod.ort_session(q, 1, {"optimized_model_filepath": optimized})
    nodes = onnx.load(str(optimized)).graph.node
    floats = [n.name for n in nodes if n.op_type in ("Conv", "FusedConv")]
    assert len(floats) == 1 and "trunk.0/" in floats[0]
    assert sum(n.op_type == "QLinearConv" for n in nodes) == n_conv - 1


@needs_ort
def test_int8_on_the_sample_models_is_measured_and_chosen_only_within_tolerance() -> None:
    from vilam_viz.config import PROJECT_ROOT
    from vilam_viz.core.config import ModelsConfig, StudentSpec, TeacherSpec
    from vilam_viz.models import streaming as streaming_mod
    from vilam_viz.models.factory import build_attention

    trained = PROJECT_ROOT / "recordings" / "models"
    cfg = ModelsConfig(
        teacher=TeacherSpec(checkpoint=trained / "sample_teacher"),
        students={"vilam": StudentSpec(adapters=trained / "sample_student")},
    )
    exact, _, notes = build_attention(cfg, ["vilam"])
    assert not any("RANDOM" in n for n in notes)  # the trained sample teacher and student
    models = exact.models
    frames = _sample_frames(16)
    int8 = exact.inference.model_copy(update={"precision": "int8", "runtime": "onnxruntime"})
    stream = StreamingAttention(models, inference=int8, calibration=frames[:12])
    check = stream.int8_check
    # 6 held-out images; vanp and history maps per model, a motion map where it has one
    per_image = sum(2 + (m.motion_head is not None) for m in models.values())
    assert check is not None and check.maps == 6 * per_image
    assert 0.0 < check.max_abs < 1.0 and 0.9 < check.min_cosine < 1.0  # int8 really differs
    assert stream.precision == ("int8" if check.within() else "float32")
    # on frames the check never saw, the stream's maps are within int8's tolerance of float32
    # (exactly float32's, to 1e-4, where int8 fell back)
    ref = StreamingAttention(
        models, inference=exact.inference.model_copy(update={"runtime": "onnxruntime"})
    )
    a_maps, b_maps = [], []
    for i, img in enumerate(frames[12:]):
        t = 10**9 + round(i * 1e9 / CAMERA_HZ)
        a, b = ref.step(img, t), stream.step(img, t)
        for k in a:
            a_maps += [a[k].vanp_map, a[k].history_map]
            b_maps += [b[k].vanp_map, b[k].history_map]
    diff = streaming_mod.map_difference(a_maps, b_maps)
    if stream.precision == "int8":
        assert diff.max_abs > 0.0 and diff.within()
    else:
        assert diff.max_abs < 1e-4


@needs_ort
def test_int8_choice_follows_the_tolerance(noisy_pair, monkeypatch, tiny_config) -> None:
    from vilam_viz.models import streaming as streaming_mod

    pair = noisy_pair()
    frames = [img for img, _ in _frames(6, seed=7)]
    int8 = tiny_config.inference.model_copy(update={"precision": "int8", "runtime": "auto"})
    monkeypatch.setattr(streaming_mod, "INT8_MAX_ABS", 1.0)
    monkeypatch.setattr(streaming_mod, "INT8_MIN_COSINE", 0.0)
    loose = StreamingAttention(pair, inference=int8, calibration=frames)
    assert loose.precision == "int8" and loose.runtime in runtime_mod.INT8_ORDER
    monkeypatch.setattr(streaming_mod, "INT8_MAX_ABS", 0.0)
    tight = StreamingAttention(pair, inference=int8, calibration=frames)
    assert tight.precision == "float32"
    assert tight.int8_check is not None and tight.int8_check.max_abs > 0.0
    exact = StreamingAttention(pair)
    worst_loose = worst_tight = 0.0
    for img, t in _frames(4, seed=8):
        a, b, c = exact.step(img, t), loose.step(img, t), tight.step(img, t)
        for k in a:
            worst_loose = max(worst_loose, float(np.abs(a[k].map - b[k].map).max()))
            worst_tight = max(worst_tight, float(np.abs(a[k].map - c[k].map).max()))
    assert worst_loose > 1e-4  # int8 really ran
    assert worst_tight < 1e-4  # the fallback is float32


def test_int8_needs_calibration_and_an_int8_runtime(noisy_pair, tiny_config) -> None:
    pair = noisy_pair()
    with pytest.raises(ModelError, match="calibration"):
        StreamingAttention(
            pair,
            inference=tiny_config.inference.model_copy(
                update={"precision": "int8", "runtime": "auto"}
            ),
        )
    with pytest.raises(ModelError, match="int8 runs in"):
        resolve_runtime("torch", "int8")
    assert resolve_runtime("torch") == "torch"  # float32 never needs an extra
    if runtime_mod.runtime_available("onnxruntime"):
        assert resolve_runtime("auto", "int8") == runtime_mod.INT8_ORDER[0]
    # the config default is float32; `auto` without a stream's int8 check is never int8
    # (a stream with `auto` tries int8 only in a compiled runtime: test_int8_auto.py)
    from vilam_viz.models.configuration_vanp import InferenceConfig
    from vilam_viz.models.streaming import resolve_precision

    assert InferenceConfig().precision == "float32"
    assert resolve_precision("auto") in ("float32", "bfloat16")


def test_exports_are_kept_and_keyed_on_everything_they_trace(
    noisy_pair, monkeypatch, tmp_path, caplog
) -> None:
    """An export of the same module, weights and inputs is read from the ONNX cache (the same
    bytes, no second trace); a weight outside the shared trunk (the student's layer4), any
    weight of a one-model pass, or other inputs make another entry; a corrupt entry is exported
    again and replaced; with the cache off every call exports."""
    import logging

    from vilam_viz.models.runtime import FramePass, export_frame_onnx, export_onnx, frame_example

    traces: list[int] = []
    real = torch.onnx.export

    def counting(*args, **kw):
        traces.append(1)
        return real(*args, **kw)

    monkeypatch.setattr(torch.onnx, "export", counting)
    folder = tmp_path / "onnx"
    monkeypatch.setenv(runtime_mod.ONNX_CACHE_ENV, str(folder))
    pair = noisy_pair()
    models = [pair["teacher"], pair["student"].merged()]  # type: ignore[union-attr]
    shared = shared_unit_count(models)
    backbone = BackbonePass(models, shared)
    x = torch.rand(1, 3, 64, 80)
    first = export_onnx(backbone, x)
    assert export_onnx(BackbonePass(models, shared), x.clone()) == first and len(traces) == 1
    assert len(list(folder.glob("*.onnx"))) == 1
    frame = FramePass(models, shared)
    example = frame_example(frame, (64, 80))
    graph = export_frame_onnx(frame, example)
    assert export_frame_onnx(FramePass(models, shared), example) == graph and len(traces) == 2
    with torch.no_grad():  # a weight outside the shared trunk
        models[1].visual_encoder.layer4[-1].conv2.weight.mul_(1.5)
    changed = export_onnx(BackbonePass(models, shared), x)
    assert len(traces) == 3 and changed != first
    y = torch.rand(1, 3, 64, 80)
    other = export_onnx(BackbonePass(models, shared), y)  # other example values
    assert len(traces) == 4 and len(list(folder.glob("*.onnx"))) == 4
    entry = max(folder.glob("*.onnx"), key=lambda p: p.stat().st_mtime_ns)
    whole = entry.read_bytes()
    entry.write_bytes(whole[:100])
    with caplog.at_level(logging.WARNING, logger="vilam_viz.models.runtime"):
        again = export_onnx(BackbonePass(models, shared), y)
    assert "ONNX export cache entry" in caplog.text and "corrupt" in caplog.text
    assert len(traces) == 5 and again == other and entry.read_bytes() == whole
    # one model alone: every unit is its head (no trunk); a change to any weight misses the cache
    alone = export_onnx(BackbonePass(models[:1], 0), x)
    with torch.no_grad():
        models[0].visual_encoder.conv1.weight.add_(0.1)
    assert export_onnx(BackbonePass(models[:1], 0), x) != alone and len(traces) == 7
    monkeypatch.setenv(runtime_mod.ONNX_CACHE_ENV, "off")
    export_onnx(BackbonePass(models, shared), x)
    export_onnx(BackbonePass(models, shared), x)
    assert len(traces) == 9
