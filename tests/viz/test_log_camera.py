"""Camera-panel logging read back from the .rrd: image bytes, heat maps, projected candidates."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.viz.rrd import rows, verify
from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.geometry import Size
from vilam_viz.planning import make_planner
from vilam_viz.types import Twist2D
from vilam_viz.viz import (
    CandidateSet,
    RrdSink,
    encode_jpeg,
    jet_rgba,
    log_attention_overlay,
    log_camera_image,
    log_candidates_2d,
    log_polyline_2d,
)
from vilam_viz.viz.log_camera import (
    candidate_colors,
    decimate_indices,
    packed_candidate_colors,
    packed_rgba,
    solid_color,
    split_valid_runs,
)

W, H = 640, 480


def _pts(strips_row: list) -> list[np.ndarray]:
    return [np.asarray(s, dtype=np.float32) for s in strips_row]


def make_plans(n: int) -> tuple[CameraModel, list]:
    """Real planner results on a scan with a wall of points ahead and an attention map."""
    cam = CameraModel.from_config(CameraConfig())
    planner = make_planner("social")
    ang = np.linspace(-np.pi, np.pi, 180, endpoint=False)
    plans = []
    for k in range(n):
        r = 3.0 + np.sin(2 * ang + 0.3 * k)
        scan = np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)
        amap = np.zeros((4, 4), np.float32)
        amap[2:, k % 4] = 1.0
        plans.append(
            planner.plan((6.0, 1.0), Twist2D(0.5, 0.0), attention=amap, camera=cam, scan=scan)
        )
    return cam, plans


def test_a_replayed_sequence_reads_back_frame_by_frame(tmp_path: Path) -> None:
    n = 6
    cam, plans = make_plans(n)
    rng = np.random.default_rng(0)
    images = [encode_jpeg(rng.integers(0, 255, (H, W, 3), dtype=np.uint8)) for _ in range(n)]
    out = tmp_path / "replay.rrd"
    with RrdSink(out) as sink:
        p = sink.paths
        for k in range(n):
            sink.set_time(k, 10_000 + k)
            log_camera_image(sink.rec, p.camera_image, images[k])
            log_attention_overlay(
                sink.rec, p.attention("teacher"), rng.random((4, 4)), Size(width=W, height=H)
            )
            log_attention_overlay(
                sink.rec, p.attention("vlm"), rng.random((H, W)), Size(width=W, height=H)
            )
            log_candidates_2d(sink.rec, p.camera_plan("vilam"), CandidateSet.from_plan(plans[k]))
            human = plans[k].pixels[0]
            log_polyline_2d(sink.rec, p.camera_human_future, human, plans[k].pixels_valid[0])
    assert verify(out).returncode == 0

    img = rows(out, "/camera/image")
    assert img["frame"] == list(range(n))
    assert [
        bytes(b[0]) for b in img["EncodedImage:blob"]
    ] == images  # the recorded bytes, untouched
    assert img["EncodedImage:media_type"][0] == ["image/jpeg"]

    heat = rows(out, "/camera/attention/teacher")
    assert heat["frame"] == list(range(n))
    assert heat["Transform3D:scale"][0] == [[W / 4, H / 4, 1.0]]
    assert heat["Image:opacity"][0] == [pytest.approx(0.99)]
    vlm = rows(out, "/camera/attention/vlm")
    fmt = vlm["Image:format"][0][0]
    assert (fmt["width"], fmt["height"]) == (48, 36)  # image-size maps are logged at low resolution
    assert vlm["Transform3D:scale"][0] == [[pytest.approx(W / 48), pytest.approx(H / 36), 1.0]]

    cands = rows(out, "/camera/plan/vilam/candidates")
    chosen = rows(out, "/camera/plan/vilam/chosen")
    assert cands["frame"] == list(range(n)) and chosen["frame"] == [
        k for k in range(n) if plans[k].ok
    ]
    total = 0
    for k in range(n):
        plan = plans[k]
        # the admissible candidates' visible runs, at the pixels the camera model gives
        uv, _ = cam.project_ground(plan.trajectories[..., :2])
        adm = plan.admissible
        want, _ = split_valid_runs(uv[adm].astype(np.float32), plan.pixels_valid[adm])
        got = _pts(cands["LineStrips2D:strips"][k])
        assert len(got) == len(want)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(g, w, atol=1e-3)
        total += sum(len(g) for g in got)
    assert total > 100  # the check above compared real, visible candidates
    k = next(i for i in range(n) if plans[i].ok)
    c = plans[k].chosen
    (strip,) = _pts(chosen["LineStrips2D:strips"][chosen["frame"].index(k)])
    np.testing.assert_allclose(strip, plans[k].pixels[c][plans[k].pixels_valid[c]], atol=1e-4)


def test_candidate_pixels_equal_the_input(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    n, t = 9, 12
    pixels = rng.uniform(0, 600, (n, t, 2)).astype(np.float32)
    valid = np.ones((n, t), bool)
    valid[2, 5] = False  # a gap: two strips
    valid[3, :] = False  # nothing visible
    valid[4, 1:] = False  # one point only: not drawable
    cost = rng.random(n)
    admissible = np.ones(n, bool)
    admissible[[1, 6]] = False
    cs = CandidateSet(pixels, valid, cost, admissible, chosen=2)
    out = tmp_path / "c.rrd"
    with RrdSink(out) as sink:
        sink.set_time(0, 0)
        log_candidates_2d(sink.rec, "/camera/plan/m", cs)
        sink.set_time(1, 1)
        log_candidates_2d(sink.rec, "/camera/plan/m", cs, max_points=4)
        sink.set_time(2, 2)
        log_candidates_2d(
            sink.rec,
            "/camera/plan/m",
            CandidateSet(pixels, valid, cost, np.zeros(n, bool), chosen=-1),
        )
        sink.set_time(3, 3)
        log_candidates_2d(sink.rec, "/camera/plan/m", None)
    adm = rows(out, "/camera/plan/m/candidates")
    got = _pts(adm["LineStrips2D:strips"][0])
    want = [pixels[0], pixels[2][:5], pixels[2][6:], *(pixels[i] for i in (5, 7, 8))]
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
    colors = candidate_colors(cost, admissible)
    assert adm["LineStrips2D:colors"][0] == [
        int.from_bytes(bytes(colors[i]), "big") for i in (0, 2, 2, 5, 7, 8)
    ]
    inad = _pts(rows(out, "/camera/plan/m/inadmissible")["LineStrips2D:strips"][0])
    for g, w in zip(inad, [pixels[1], pixels[6]], strict=True):
        np.testing.assert_array_equal(g, w)
    chosen = rows(out, "/camera/plan/m/chosen")
    assert [len(s) for s in chosen["LineStrips2D:strips"][0]] == [5, 6]
    # thinned: a subset of the input points, first and last kept
    idx = decimate_indices(t, 4)
    thinned = _pts(adm["LineStrips2D:strips"][1])
    np.testing.assert_array_equal(thinned[0], pixels[0][idx])
    assert idx[0] == 0 and idx[-1] == t - 1 and len(idx) == 4
    # none admissible: no admissible strips, chosen cleared; None: everything cleared recursively
    assert adm["LineStrips2D:strips"][2] == []
    assert chosen["frame"] == [0, 1, 2] and chosen["Clear:is_recursive"][2] == [False]
    assert rows(out, "/camera/plan/m")["Clear:is_recursive"] == [[True]]


def test_split_valid_runs_and_colors() -> None:
    pts = np.arange(2 * 6 * 2, dtype=np.float32).reshape(2, 6, 2)
    valid = np.array([[1, 1, 0, 1, 1, 1], [0, 0, 0, 0, 0, 1]], bool)
    runs, owners = split_valid_runs(pts, valid)
    assert [len(r) for r in runs] == [2, 3] and owners.tolist() == [0, 0]
    np.testing.assert_array_equal(runs[1], pts[0, 3:])
    assert split_valid_runs(pts, np.zeros((2, 6), bool))[0] == []
    c = candidate_colors(np.array([0.0, 1.0, 0.5, np.inf]), np.array([True, True, True, False]))
    assert c[0, 1] > c[0, 0] and c[1, 0] > c[1, 1]  # cheapest green, dearest red
    assert tuple(c[3]) == (130, 130, 130, 70)  # inadmissible: faint grey


def test_jet_rgba_alpha_follows_attention() -> None:
    a = np.array([[0.0, 0.5, 1.0]], np.float32)
    rgba = jet_rgba(a, alpha_max=0.6)
    assert rgba.shape == (1, 3, 4) and rgba.dtype == np.uint8
    assert rgba[0, :, 3].tolist() == [0, 76, 153]
    want = cv2.applyColorMap(np.array([[0, 128, 255]], np.uint8), cv2.COLORMAP_JET)[..., ::-1]
    np.testing.assert_array_equal(rgba[..., :3], want)
    assert rgba[0, 2, 0] > rgba[0, 2, 2]  # hot is red (RGB order, not OpenCV's BGR)
    with pytest.raises(ValueError):
        jet_rgba(np.zeros((2, 2, 2)))


@pytest.mark.parametrize("shape", [(4, 4), (36, 48), (64, 64), (65, 64), (480, 640)])
def test_jet_rgba_is_opencvs_jet_at_every_size(shape: tuple[int, int]) -> None:
    """Small maps are coloured through a lookup table, large ones by OpenCV: the same colours."""
    a = np.random.default_rng(0).random(shape).astype(np.float32)
    u8 = np.round(a * 255).astype(np.uint8)
    want = cv2.applyColorMap(u8, cv2.COLORMAP_JET)[..., ::-1]
    np.testing.assert_array_equal(jet_rgba(a)[..., :3], want)


def test_rgb_images_are_encoded_and_missing_maps_cleared(tmp_path: Path) -> None:
    out = tmp_path / "x.rrd"
    rgb = np.zeros((48, 64, 3), np.uint8)
    rgb[:, :32] = (255, 0, 0)
    with RrdSink(out) as sink:
        sink.set_time(0, 0)
        log_camera_image(sink.rec, "/camera/image", rgb)
        log_attention_overlay(sink.rec, "/camera/attention/vlm", None, Size(width=64, height=48))
    blob = bytes(rows(out, "/camera/image")["EncodedImage:blob"][0][0])
    back = cv2.cvtColor(
        cv2.imdecode(np.frombuffer(blob, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB
    )
    assert back[10, 5, 0] > 200 and back[10, 5, 2] < 60 and back[10, 60, 0] < 60
    assert rows(out, "/camera/attention/vlm")["Clear:is_recursive"] == [[False]]
    with (
        RrdSink(tmp_path / "y.rrd") as sink,
        pytest.raises(ValueError, match="neither JPEG nor PNG"),
    ):
        log_camera_image(sink.rec, "/x", b"GIF89a")


def test_packed_candidate_colors_are_the_packed_candidate_colors() -> None:
    rng = np.random.default_rng(1)
    for trial in range(400):
        n = int(rng.integers(1, 60))
        cost = rng.normal(size=n) * 10 ** rng.uniform(-3, 3)
        if trial % 3 == 0:
            cost[rng.integers(0, n, 3)] = np.inf  # never admissible
        if trial % 5 == 0:
            cost[:] = cost[0]  # no spread: all green
        adm = rng.random(n) < 0.7
        alpha = int(rng.integers(0, 256))
        expected = packed_rgba(candidate_colors(cost, adm, alpha=alpha))
        got = packed_candidate_colors(cost, adm, alpha=alpha)
        assert got.dtype == np.uint32 and got.tobytes() == expected.tobytes()
    assert packed_candidate_colors(np.zeros(0), np.zeros(0, bool)).shape == (0,)
    one = solid_color((255, 40, 220, 255))
    assert one is solid_color((255, 40, 220, 255))  # made once
    assert one.to_pylist() == [0xFF28DCFF]
