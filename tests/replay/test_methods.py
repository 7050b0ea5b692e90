"""The per-method stack: VLM target from the oracle or a cache (held, stale), models, planners."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tests.replay.fixtures import tiny_config
from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.config import load_config
from vilam_viz.core.config import VlmTargetConfig
from vilam_viz.core.observation import Observation
from vilam_viz.core.stack import MethodStack
from vilam_viz.core.vlm_target import VlmTargetProvider
from vilam_viz.errors import ReplayError, VlmError
from vilam_viz.groundtruth import GroundTruth, PersonGT
from vilam_viz.planning import load_planner_config
from vilam_viz.replay.config import ReplayConfig
from vilam_viz.types import Twist2D
from vilam_viz.vlm.cache import Annotation, AnnotationCache, AnnotationStore
from vilam_viz.vlm.frontiers import FrontierScores
from vilam_viz.vlm.maps import vlm_map

CAM = CameraModel.from_config(CameraConfig())
S = 1_000_000_000


def _gt(t_ns: int, y: float = 0.0) -> GroundTruth:
    person = PersonGT(id=0, x=3.0, y=y, vx=0.0, vy=0.0, radius=0.3)
    return GroundTruth(t_ns, "test", (0.0, 0.0, 0.0), (0.0, 0.0), (10.0, 0.0), [person])


def _obs(t_ns: int, gt: GroundTruth | None = None, rid: str = "rec") -> Observation:
    rgb = np.full((CAM.height, CAM.width, 3), 128, np.uint8)
    return Observation(t_ns, rgb, CAM, np.array([5.0, 0.0]), Twist2D(0.3, 0.0), None, gt, rid)


@pytest.mark.parametrize("scale", [0.25, 1.0])
def test_vlm_map_equals_the_vlm_stages_map(scale: float) -> None:
    """Σ P(f)·blur(mask_f) is `vlm_map` (the blur is linear), at the configured resolution."""
    cfg = VlmTargetConfig(map_scale=scale)
    p = VlmTargetProvider(cfg, "oracle")
    cam = p.map_camera(CAM)
    assert (cam.width, cam.height) == (round(640 * scale), round(480 * scale))
    for s in [(0.2, 0.5, 0.9), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), (0.1, 0.0, 0.05)]:
        got = p._map(cam, FrontierScores(*s))
        want = vlm_map(cam, FrontierScores(*s), cfg.frontiers, cfg.map)
        np.testing.assert_allclose(got, want, atol=2e-6)


def test_oracle_is_held_between_queries_and_marked_stale() -> None:
    cfg = VlmTargetConfig(every_s=0.25, max_age_s=0.15)
    p = VlmTargetProvider(cfg, "oracle")
    out = []
    for k in range(11):  # 10 Hz for 1 s; the person steps into the centre frontier at 0.5 s
        t = k * S // 10
        out.append(p.at(_obs(t, _gt(t, y=0.0 if k >= 5 else 4.0))))
    assert all(o is not None for o in out)
    fresh = [k for k, o in enumerate(out) if o.fresh]
    assert fresh == [0, 3, 5, 8, 10]  # the first frame of each 0.25 s bin
    ages = [round(o.age_s, 3) for o in out]
    assert ages == [0.0, 0.1, 0.2, 0.0, 0.1, 0.0, 0.1, 0.2, 0.0, 0.1, 0.0]
    assert [o.stale for o in out] == [a > 0.15 for a in ages]
    assert out[4].scores == out[3].scores  # held, not re-asked
    assert out[5].scores.center == 1.0 and out[3].scores.center == 0.0
    assert out[0].source == "oracle" and "not a VLM" in out[0].reasoning


def test_a_held_annotation_keeps_its_read_only_map() -> None:
    cfg = VlmTargetConfig(every_s=0.25)
    p = VlmTargetProvider(cfg, "oracle")
    cam = p.map_camera(CAM)
    # queries at 0, 0.3 and 0.5 s; the person steps into the centre frontier at 0.5 s
    out = [p.at(_obs(k * S // 10, _gt(k * S // 10, y=0.0 if k >= 5 else 4.0))) for k in range(6)]
    assert all(o is not None for o in out)
    for o in out:
        assert np.array_equal(o.map, vlm_map(cam, o.scores, cfg.frontiers, cfg.map))
        assert not o.map.flags.writeable
        with pytest.raises(ValueError):
            o.map[0, 0] = 1.0
    assert out[1].map is out[0].map  # held: the same scores, the same map
    assert out[3].fresh and out[3].scores == out[0].scores and out[3].map is out[0].map
    assert out[5].scores != out[0].scores and not np.array_equal(out[5].map, out[0].map)
    # a config changed in place makes a new map even for the same scores
    cfg.map.sigma_frac = 0.1
    again = p.at(_obs(6 * S // 10, _gt(6 * S // 10, y=0.0)))
    assert again is not None and again.scores == out[5].scores
    assert np.array_equal(again.map, vlm_map(cam, again.scores, cfg.frontiers, cfg.map))
    assert not np.array_equal(again.map, out[5].map)


def test_oracle_latency_delays_the_answer() -> None:
    p = VlmTargetProvider(VlmTargetConfig(every_s=0.5), "oracle", latency_s=0.2)
    got = [p.at(_obs(k * S // 10, _gt(k * S // 10))) for k in range(5)]
    assert got[0] is None and got[1] is None
    assert got[2] is not None and got[2].annotated_ns == 0 and np.isclose(got[2].age_s, 0.2)


def test_oracle_needs_ground_truth() -> None:
    p = VlmTargetProvider(VlmTargetConfig(), "oracle")
    with pytest.raises(VlmError, match="no ground truth"):
        p.at(_obs(0, None))


def _cache(path: Path) -> AnnotationStore:
    with AnnotationCache(path, fsync_every_s=None) as c:
        for t, scores in ((2 * S // 10, (0.1, 0.9, 0.2)), (6 * S // 10, (0.7, 0.0, 0.3))):
            c.append(
                Annotation(
                    "rec", t, "v1", "gpt-test", "openai", True, FrontierScores(*scores), "why"
                )
            )
        c.append(Annotation("rec", 8 * S // 10, "v1", "gpt-test", "openai", False, None, ""))
    return AnnotationStore.load(path)


def test_cache_lookup_holds_the_newest_answer(tmp_path: Path) -> None:
    store = _cache(tmp_path / "ann.jsonl")
    p = VlmTargetProvider(VlmTargetConfig(source="cache", max_age_s=0.25), "cache", store)
    got = [p.at(_obs(k * S // 10)) for k in range(10)]
    assert got[0] is None and got[1] is None  # before the first annotation
    assert got[2].scores == FrontierScores(0.1, 0.9, 0.2) and got[2].fresh
    assert got[5].scores == got[2].scores and np.isclose(got[5].age_s, 0.3) and got[5].stale
    assert not got[5].fresh
    assert got[9].scores == FrontierScores(0.7, 0.0, 0.3)  # the failed line at 0.8 s is skipped
    assert got[9].model == "gpt-test" and got[9].source == "cache"
    assert p.at(_obs(5 * S // 10, rid="other")) is None  # another recording


def test_stack_plans_every_method_and_skips_one_without_its_map(tmp_path: Path) -> None:
    cfg = tiny_config(tmp_path)
    store_path = tmp_path / "ann.jsonl"
    _cache(store_path)
    cfg.vlm.annotations = store_path
    torch.manual_seed(0)
    stack = MethodStack.from_config(
        cfg.models,
        cfg.vlm,
        cfg.methods,
        ["dwa_lidar", "vlm_online", "vanp", "vilam"],
        extra_maps=["vilam_no_history"],
        vlm_source="cache",
    )
    assert stack.methods == ["dwa_lidar", "vlm_online", "vanp", "vilam"]
    assert set(stack.map_keys) == {"teacher", "vilam", "vilam_no_history", "vlm"}
    rng = np.random.default_rng(0)
    for k in range(4):
        obs = _obs(k * S // 10)
        obs = Observation(**{**obs.__dict__, "rgb": rng.integers(0, 255, obs.rgb.shape, np.uint8)})
        out = stack.step(obs)
        assert out.plans["dwa_lidar"] is not None and out.plans["vanp"] is not None
        assert (out.plans["vlm_online"] is None) == (k < 2)  # no annotation before 0.2 s
        for key in ("teacher", "vilam", "vilam_no_history"):
            a = out.maps[key]
            assert (
                a.dtype == np.float32
                and a.shape == out.map_size.hw
                and 0 <= a.min() <= a.max() <= 1
            )
        # untrained students are their teacher (LoRA B = 0) and the default map is VANP's
        np.testing.assert_array_equal(out.maps["vilam"], out.maps["teacher"])
        assert {"models", "plan", "step", "plan/vanp"} <= set(out.latency_ms)
    social = load_planner_config("social")  # the preset's β (chosen on training seeds)
    assert out.plans["vanp"].weights["soc"] == social.weights.soc
    assert "soc" not in out.plans["dwa_lidar"].weights


def test_untrained_standin_equals_a_real_peft_student(tmp_path: Path) -> None:
    """The stand-in (a copy of the teacher) gives the same maps as make_student() + merge."""
    from vilam_viz.models import StreamingAttention, make_student
    from vilam_viz.models.factory import build_attention

    cfg = tiny_config(tmp_path)
    cfg.models.teacher.map = "history"
    cfg.models.students["vilam"].map = "history"
    attn, _kinds, notes = build_attention(cfg.models, ["vilam"])
    assert "UNTRAINED" in notes[1]
    teacher = attn.models["teacher"]
    real = StreamingAttention({"s": make_student(teacher)})
    rng = np.random.default_rng(1)
    for k in range(3):
        rgb = rng.integers(0, 255, (120, 160, 3), np.uint8)
        a = attn.step(rgb, k * S // 4, "r")["vilam"].history_map
        b = real.step(rgb, k * S // 4, "r")["s"].history_map
        np.testing.assert_allclose(a, b, atol=1e-5)


def test_unknown_methods_and_missing_maps_are_errors(tmp_path: Path) -> None:
    cfg = tiny_config(tmp_path)
    with pytest.raises(ReplayError, match="unknown method"):
        MethodStack.from_config(cfg.models, cfg.vlm, cfg.methods, ["teleport"], vlm_source="oracle")
    with pytest.raises(ReplayError, match="VLM target"):
        MethodStack.from_config(cfg.models, cfg.vlm, cfg.methods, ["vlm_online"], vlm_source="none")
    with pytest.raises(ReplayError, match=r"vlm\.annotations"):
        MethodStack.from_config(cfg.models, cfg.vlm, cfg.methods, ["dwa_lidar"], vlm_source="cache")


def test_partial_overrides_keep_the_presets() -> None:
    cfg = load_config(
        ReplayConfig,
        None,
        [
            "methods.planners.social.weights.soc=0.8",
            "models.students.vilam.adapters=x",
            "variants.extra={}",
        ],
    )
    assert cfg.methods.planners["social"].weights.soc == 0.8
    assert cfg.methods.planners["social"].social.outside_image == "clamp"
    lidar = load_planner_config("dwa_lidar")  # the other preset kept
    assert cfg.methods.planners["dwa_lidar"].weights.clearance == lidar.weights.clearance
    assert cfg.methods.planners["dwa_lidar"] == lidar
    assert set(cfg.models.students) == {"vilam", "vilam_no_history"}
    assert cfg.models.students["vilam_no_history"].use_history is False
    assert set(cfg.variants) == {"full", "no_history", "extra"}
    with pytest.raises(Exception, match="variant 'nope'"):
        load_config(ReplayConfig, None, ["run_variants=[nope]"])


def test_a_finer_student_map_sets_the_native_grid_of_the_step(tmp_path: Path) -> None:
    """A motion student with motion_upscale 2 beside the layer4-grid teacher: each map keeps its
    own grid, the step's native size (and A_vlm resampled to it) is the finer one, and the
    student's method plans on its own map."""
    from vilam_viz.models import VanpModel
    from vilam_viz.models.configuration_vanp import StudentConfig, VanpPreset
    from vilam_viz.models.modeling_vilam import VilamStudent

    cfg = tiny_config(tmp_path)
    preset = load_config(VanpPreset, Path(cfg.models.teacher.preset), [])
    teacher = VanpModel(preset.model).eval()
    student = VilamStudent(teacher, StudentConfig(attention="motion", motion_upscale=2))
    with torch.no_grad():
        for p in student.trainable_parameters().values():
            p.add_(torch.randn(p.shape, generator=torch.Generator().manual_seed(0)) * 0.1)
    cfg.models.students["vilam"].checkpoint = student.save_merged(tmp_path / "fine")
    stack = MethodStack.from_config(
        cfg.models, cfg.vlm, cfg.methods, ["vanp", "vilam"], extra_maps=["vlm"], vlm_source="oracle"
    )
    rng = np.random.default_rng(2)
    out = None
    for k in range(3):
        obs = _obs(k * S // 4, _gt(k * S // 4))
        obs = Observation(**{**obs.__dict__, "rgb": rng.integers(0, 255, obs.rgb.shape, np.uint8)})
        out = stack.step(obs)
    assert out is not None
    h, w = out.maps["teacher"].shape
    assert out.maps["vilam"].shape == (2 * h, 2 * w)
    assert out.map_size.hw == (2 * h, 2 * w)
    assert out.maps["vlm"].shape == (2 * h, 2 * w)
    assert out.plans["vilam"] is not None and out.plans["vanp"] is not None
