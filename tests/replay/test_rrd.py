"""The replay's .rrd read back: entities per frame, candidates at the camera's pixels, ablations
on one timeline, an interrupted run still a valid file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from tests.cli import inproc
from tests.replay.conftest import Run
from tests.replay.fixtures import DURATION_S, tiny_config
from tests.viz.rrd import blueprint_views, entity_paths, rows, verify
from vilam_viz.replay.run import replay_recording
from vilam_viz.viz import replay_sinks
from vilam_viz.viz.log_camera import decimate_indices
from vilam_viz.viz.rerun_sink import thin_plan
from vilam_viz.viz.visible import extend_to_visible, visible_candidates

N_FRAMES = round(DURATION_S * 10) + 1


def _temporal(r: dict[str, list], component: str) -> list:
    """The values of `component` per logged row (None where the row was a Clear)."""
    return r.get(component, [None] * len(r.get("frame", [])))


def test_rrd_is_valid_and_complete(single_run: Run) -> None:
    rrd = single_run.out / "replay.rrd"
    assert single_run.summary.status == "complete"
    assert single_run.summary.frames == N_FRAMES
    assert verify(rrd).returncode == 0, verify(rrd).stderr
    reader = RrdReader(str(rrd))
    assert len(reader.recordings()) == 1
    assert len(reader.blueprints()) >= 1  # the layout is embedded (re-sent at the end, centred)


@pytest.mark.parametrize(
    "entity",
    [
        "/camera/image",
        "/camera/attention/teacher",
        "/camera/attention/vilam",
        "/camera/human_future",
        "/camera/plan/vanp/candidates",
        "/camera/plan/vanp/chosen",
        "/camera/plan/vlm_online/candidates",
        "/camera/plan/vilam/candidates",
        "/camera/plan/vilam/inadmissible",
        "/world/robot",
        "/world/robot/scan",
        "/world/robot/plan/vilam/candidates",
        "/world/robot/plan/dwa_lidar/chosen",
        "/world/robot/human_future",
        "/world/people",
        "/world/path/human",
    ],
)
def test_one_row_per_replayed_frame(single_run: Run, entity: str) -> None:
    r = rows(single_run.out / "replay.rrd", entity)
    assert r["frame"] == list(range(N_FRAMES)), entity


def test_series_have_a_value_per_frame(single_run: Run) -> None:
    rrd = single_run.out / "replay.rrd"
    for entity in (
        "/plots/v/vilam",
        "/plots/w/human",
        "/plots/latency/models",
        "/plots/cost/vanp/soc",
    ):
        r = rows(rrd, entity)
        assert r["frame"] == list(range(N_FRAMES)), entity
    # logged values are the per-frame results
    v = rows(rrd, "/plots/v/dwa_lidar")["Scalars:scalars"]
    want = [res.methods["dwa_lidar"].command.v for res in single_run.results]
    np.testing.assert_allclose(np.ravel(v), want)
    agree = rows(rrd, "/plots/agreement/vilam_vs_vlm/cosine")["Scalars:scalars"]
    cols = [res.columns["agreement/vilam_vs_vlm/cosine"] for res in single_run.results]
    np.testing.assert_allclose(np.ravel(agree), [c for c in cols if c is not None])


def test_vlm_target_logged_when_it_changes_and_marked_stale(single_run: Run) -> None:
    """Held between annotations: logged again only when the scores or the stale flag change."""
    r = rows(single_run.out / "replay.rrd", "/camera/attention/vlm")
    held = [(res.step.vlm.scores, res.step.vlm.stale) for res in single_run.results]
    changes = [i for i, h in enumerate(held) if i == 0 or h != held[i - 1]]
    assert r["frame"] == changes
    stale = [res.step.vlm.stale for res in single_run.results]
    assert any(stale) and not all(stale)  # every_s 0.25 > max_age_s 0.15 in the test config
    ages = [res.step.vlm.age_s for res in single_run.results]
    assert max(ages) < 0.25 + 1e-6 and min(ages) == 0.0
    # a stale map is drawn at half the alpha (alpha_max 0.6 -> at most 0.3 · 255)
    alpha = {
        f: int(np.asarray(img).reshape(-1, 4)[:, 3].max())
        for f, img in zip(r["frame"], r["Image:buffer"], strict=True)
    }
    assert all(a <= 77 for f, a in alpha.items() if stale[f])
    assert any(a > 77 for f, a in alpha.items() if not stale[f])


def test_candidates_appear_at_the_camera_models_pixels(single_run: Run) -> None:
    """A plan's drawn candidates and chosen path are its rollouts projected by the camera model."""
    rrd = single_run.out / "replay.rrd"
    cand = rows(rrd, "/camera/plan/vanp/candidates")
    chosen = rows(rrd, "/camera/plan/vanp/chosen")
    cfg = tiny_config(single_run.out.parent)
    checked = checked_chosen = checked_planned = continued = 0
    for f in (10, 25, 40):
        res = single_run.results[f]
        plan = res.step.plans["vanp"]
        assert plan is not None and plan.chosen >= 0
        cam = res.camera
        # drawn: the thinned candidates, slow ones continued on their arcs into view (issue 13)
        thin = thin_plan(plan, cfg.rerun.max_candidates)
        shown = visible_candidates(thin, cam, cfg.rerun.candidates_reach_m)
        assert shown is not None and shown.chosen is not None and thin.trajectories is not None
        ext = extend_to_visible(thin.trajectories, cam, reach_m=cfg.rerun.candidates_reach_m or 1.0)
        continued += int((ext.valid & ~ext.planned).any(axis=1).sum() > 0)
        # the chosen strip: every pose of it the camera sees, in order
        c = shown.chosen
        strips = [np.asarray(s) for s in chosen["LineStrips2D:strips"][f]]
        if shown.valid[c].sum() < 2:  # a turn too tight to ever reach the visible ground
            assert sum(len(s) for s in strips) == 0
        else:
            np.testing.assert_allclose(
                np.concatenate(strips), shown.pixels[c][shown.valid[c]], atol=1e-3
            )
            # its planned poses in view come first, at the camera model's own projection of the
            # rollout (not through the display path the sink shares with `shown`)
            uv, front = cam.project_ground(thin.trajectories[c][:, :2])
            seen = front & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width)
            seen &= (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
            if seen.any():
                np.testing.assert_allclose(
                    np.concatenate(strips)[: int(seen.sum())], uv[seen], atol=1e-3
                )
                checked_planned += 1
            checked_chosen += 1
        # the admissible fan: each drawn point is a projected pose of the shown candidates
        idx = decimate_indices(shown.pixels.shape[1], cfg.rerun.candidate_points)
        adm = shown.admissible
        expected = shown.pixels[adm][:, idx][shown.valid[adm][:, idx]]
        drawn = np.concatenate([np.asarray(s) for s in cand["LineStrips2D:strips"][f]])
        # runs of a single visible pose are not drawn (a strip needs two points)
        assert 0.8 * len(expected) <= len(drawn) <= len(expected)
        d = np.min(np.linalg.norm(drawn[:, None, :] - expected[None, :, :], axis=-1), axis=1)
        assert d.max() < 1e-3
        assert ((drawn >= 0) & (drawn <= [cam.width - 1, cam.height - 1])).all()
        checked += 1
    assert checked == 3 and checked_chosen >= 1 and checked_planned >= 1
    assert continued >= 1  # some candidate is drawn only thanks to its continuation


def test_top_down_has_ground_truth_and_the_scan(single_run: Run) -> None:
    rrd = single_run.out / "replay.rrd"
    paths = entity_paths(rrd)
    assert {
        "/world/obstacles",
        "/world/goal",
        "/world/robot/body",
        "/summary",
        "/bookmarks",
    } <= paths
    people = rows(rrd, "/world/people")["Points3D:positions"]
    gt0 = single_run.results[0].frame.ground_truth
    assert gt0 is not None
    np.testing.assert_allclose(
        np.asarray(people[0])[0][:2], [gt0.people[0].x, gt0.people[0].y], atol=1e-4
    )
    scan = rows(rrd, "/world/robot/scan")["Points3D:positions"]
    for f in (0, 20):
        scan_f = single_run.results[f].frame.scan
        assert scan_f is not None
        pts = scan_f.points()
        pts = pts[:: int(np.ceil(len(pts) / 270))]
        np.testing.assert_allclose(np.asarray(scan[f])[:, :2], pts, atol=1e-4)


def test_summary_panel_and_bookmarks(single_run: Run) -> None:
    rrd = single_run.out / "replay.rrd"
    doc = rows(rrd, "/summary", static=True)["TextDocument:text"][-1][0]  # the last one wins
    assert "status: complete, 41 frames" in doc
    assert "ORACLE" in doc and "RANDOM" in doc and "UNTRAINED" in doc  # stand-ins said so
    marks = rows(rrd, "/bookmarks")
    metrics = json.loads((single_run.out / "metrics.json").read_text())
    listed = {(b["frame"], b["text"]) for b in metrics["bookmarks"]}
    logged = {(f, t[0]) for f, t in zip(marks["frame"], marks["TextLog:text"], strict=True)}
    assert listed and listed <= logged


def test_variants_share_one_recording_and_timeline(variant_run: Run) -> None:
    rrd = variant_run.out / "replay.rrd"
    assert verify(rrd).returncode == 0
    reader = RrdReader(str(rrd))
    assert len(reader.recordings()) == 1
    for v in ("full", "no_history"):
        r = rows(rrd, f"/runs/{v}/camera/image")
        assert r["frame"] == list(range(12))
        assert rows(rrd, f"/runs/{v}/plots/v/vilam")["frame"] == list(range(12))
    # the no_history run shows the ablation's plan under the name 'vilam'
    v_nh = np.ravel(rows(rrd, "/runs/no_history/plots/v/vilam")["Scalars:scalars"])
    want = [res.methods["vilam_no_history"].command.v for res in variant_run.results]
    np.testing.assert_allclose(v_nh, want)
    metrics = json.loads((variant_run.out / "metrics.json").read_text())
    assert metrics["variants"] == {"full": {}, "no_history": {"vilam": "vilam_no_history"}}
    assert "vilam_no_history/frechet" in metrics["summary"]


class _CtrlC:
    """Raises `exc` from the per-frame callback once `n` frames are done (a Ctrl-C or a crash
    in the middle of a replay)."""

    def __init__(self, n: int, exc: BaseException) -> None:
        self.n, self.exc, self.seen = n, exc, 0

    def __call__(self, _result: object) -> None:
        self.seen += 1
        if self.seen == self.n:
            raise self.exc


def test_interrupted_replay_leaves_a_valid_file(recording: Path, tmp_path: Path) -> None:
    """KeyboardInterrupt after 7 frames: a verified .rrd and the metrics of those 7 frames."""
    out = tmp_path / "run"
    summary = replay_recording(
        recording,
        tiny_config(tmp_path),
        out,
        make_sinks=replay_sinks,
        on_frame=_CtrlC(7, KeyboardInterrupt()),
    )
    assert summary.status == "interrupted" and summary.frames == 7
    rrd = out / "replay.rrd"
    assert rrd.exists() and not (out / "replay.incomplete.rrd").exists()
    res = verify(rrd)
    assert res.returncode == 0, res.stderr
    assert rows(rrd, "/camera/image")["frame"] == list(range(7))
    assert rows(rrd, "/plots/v/vilam")["frame"] == list(range(7))  # batched series flushed
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and metrics["frames"] == 7
    assert len((out / "frames.jsonl").read_text().splitlines()) == 7
    texts = [t[0] for t in rows(rrd, "/bookmarks")["TextLog:text"]]
    assert texts.count("run interrupted after frame 6") == 1


def test_failed_replay_keeps_the_partial_file_aside(recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    (out).mkdir()
    (out / "replay.rrd").write_bytes(b"an earlier run")
    with pytest.raises(RuntimeError, match="disk on fire"):
        replay_recording(
            recording,
            tiny_config(tmp_path),
            out,
            make_sinks=replay_sinks,
            on_frame=_CtrlC(5, RuntimeError("disk on fire")),
        )
    # the earlier run is untouched and nothing of the failed one is mixed in (issue 17)
    assert sorted(p.name for p in out.iterdir()) == ["replay.rrd"]
    assert (out / "replay.rrd").read_bytes() == b"an earlier run"
    failed = tmp_path / "run.failed"  # what helps to see the failure, and nothing else
    assert sorted(p.name for p in failed.iterdir()) == [
        "FAILED.txt",
        "config.yaml",
        "replay.incomplete.rrd",
    ]
    partial = failed / "replay.incomplete.rrd"
    assert verify(partial).returncode == 0
    assert rows(partial, "/camera/image")["frame"] == list(range(5))
    assert "FAILED after 5 frames" in (failed / "FAILED.txt").read_text()
    assert "disk on fire" in (failed / "FAILED.txt").read_text()
    assert not (tmp_path / "run.partial").exists()


def test_rrd_size_per_frame(single_run: Run) -> None:
    """The file stays compact (the benchmark prints the figure; this only guards a blow-up)."""
    kb = (single_run.out / "replay.rrd").stat().st_size / 1024 / N_FRAMES
    assert kb < 120, f"{kb:.1f} KB/frame"


def _boxed_in_frames(n: int) -> list:
    """Hand-made frames: the robot creeping forward; from frame 3 to 5 a wall of LiDAR returns
    surrounds it 0.45 m away, so every candidate of every planner is inadmissible."""
    from vilam_viz.camera import CameraConfig, CameraModel
    from vilam_viz.recording.frame import Frame, LazyImage
    from vilam_viz.types import LaserScan2D, Pose2D, Twist2D

    cam = CameraModel.from_config(CameraConfig())
    rng = np.random.default_rng(0)
    frames = []
    for i in range(n):
        ranges = np.full(360, 0.45 if 3 <= i <= 5 else 8.0, dtype=np.float32)
        scan = LaserScan2D(i * 100_000_000, ranges, -np.pi, 2 * np.pi / 360, 0.05, 20.0)
        frames.append(
            Frame(
                index=i,
                stamp_ns=i * 100_000_000,
                image=LazyImage.from_rgb(rng.integers(0, 255, (480, 640, 3), np.uint8)),
                camera=cam,
                pose=Pose2D(0.05 * i, 0.0, 0.0),
                velocity=Twist2D(0.5, 0.0),
                command=Twist2D(0.5, 0.0),
                command_stale=False,
                scan=scan,
                goal=Pose2D(10.0, 0.0, 0.0),
                recording_id="boxed",
            )
        )
    return frames


def test_all_inadmissible_frames_are_bookmarked_live_and_listed(tmp_path: Path) -> None:
    from vilam_viz.core.records import RunInfo
    from vilam_viz.core.stack import MethodStack
    from vilam_viz.replay.engine import ReplayEngine, run_replay
    from vilam_viz.replay.results import RunRecorder
    from vilam_viz.viz.replay_view import replay_sink

    cfg = tiny_config(tmp_path, vlm={"source": "none"}, methods={"run": ["dwa_lidar", "vanp"]})
    stack = MethodStack.from_config(
        cfg.models, cfg.vlm, cfg.methods, extra_maps=["vilam"], vlm_source="none"
    )
    info = RunInfo(
        "boxed", "hand-made", "boxed", stack.methods, stack.map_keys, {}, [], "none", False, cfg
    )
    out = tmp_path / "run"
    summary = run_replay(
        _boxed_in_frames(9),
        ReplayEngine(cfg, stack),
        RunRecorder(out, cfg),
        info,
        [replay_sink(out / "replay.rrd", cfg)],
    )
    assert summary.frames == 9
    marks = [b for b in summary.bookmarks if b.kind == "all_inadmissible"]
    assert {(b.metric, b.frame, b.value) for b in marks} == {
        ("dwa_lidar/admissible", 3, 3.0),
        ("vanp/admissible", 3, 3.0),
    }
    listed = json.loads((out / "metrics.json").read_text())["bookmarks"]
    assert sum(b["kind"] == "all_inadmissible" for b in listed) == 2
    logged = rows(out / "replay.rrd", "/bookmarks")
    live = [(f, t[0]) for f, t in zip(logged["frame"], logged["TextLog:text"], strict=True)]
    assert [f for f, t in live if t.startswith("all_inadmissible: vanp:")] == [3, 4, 5]
    assert any("LiDAR" in t for _, t in live)  # the planner's reason is kept
    # no VLM target: vlm_online is not in the methods; the image panel for it has no map
    assert "/camera/attention/vlm" not in entity_paths(out / "replay.rrd")


def _final_top_down(rrd: Path) -> dict:
    """The top-down view of the blueprint the run sent last (at its end, centred)."""
    tops = [v for views in blueprint_views(rrd) for v in views.values() if v["name"] == "top-down"]
    assert tops and all(v["class"] == "3D" for v in tops)
    (final,) = [v for v in tops if v["EyeControls3D:position"][2] != 25.0]  # the default height
    return final


def _frames(rrd: Path, x: float, y: float, top: dict) -> bool:
    """Whether (x, y) lies at least 4 m inside the square the top-down eye frames."""
    cx, cy, height = top["EyeControls3D:position"]
    assert top["EyeControls3D:look_target"] == [cx, cy, 0.0]
    half = height / 1.2 / 2  # height = 1.2 × (the drawn extent + 8 m)
    return max(abs(x - cx), abs(y - cy)) + 4.0 <= half + 1e-6


def test_many_point_series_are_lines_and_the_goal_is_framed(single_run: Run) -> None:
    rrd = single_run.out / "replay.rrd"
    static = rows(rrd, "/plots/v/vilam", static=True)
    assert "SeriesLines:colors" in static and "SeriesPoints:markers" not in static  # 41 values
    human = rows(rrd, "/plots/v/human", static=True)["SeriesLines:names"]
    assert human == [["expert's command (the simulator's driver)"]]  # a synthetic run's human
    goal = json.loads((single_run.out / "world.json").read_text())["goal_world"]
    assert _frames(rrd, goal[0], goal[1], _final_top_down(rrd))  # the goal's label in view


def test_spot_bag_viewer_shows_single_samples_top_down(realbags: Path, tmp_path: Path) -> None:
    """The real Spot bag has one frame and no odometry: each series is one value (a marker, a
    line alone draws nothing), the top-down view stays a straight-down eye on the robot's
    assumed spot and the goal it steered to, which is logged at 3 m ahead. The replay runs
    in-process (`tests.cli.inproc.run`: the .rrd is the point; tests/cli/test_replay_cli.py runs
    replay as a subprocess)."""
    bag = realbags / "cv_image_transport/test/data/compressed.bag"
    with inproc.like_run_cli():
        r = inproc.run("replay", str(bag), "--out", str(tmp_path / "spot"))
    assert r.rc == 0, r.err
    rrd = tmp_path / "spot" / "replay.rrd"
    assert verify(rrd).returncode == 0
    for m in ("dwa_lidar", "vanp", "vilam"):
        assert len(rows(rrd, f"/plots/v/{m}")["frame"]) == 1
        static = rows(rrd, f"/plots/v/{m}", static=True)  # the lines' row, then the markers'
        logged = {k: [x for x in v if x is not None] for k, v in static.items()}
        assert logged["SeriesPoints:markers"] and logged["SeriesPoints:marker_sizes"][0][0] > 0
        assert logged["SeriesPoints:colors"] == logged["SeriesLines:colors"]
    goal = rows(rrd, "/world/goal")["Points3D:positions"][-1][0]
    assert goal[:2] == pytest.approx([3.0, 0.0])
    top = _final_top_down(rrd)
    assert top["EyeControls3D:eye_up"] == [1.0, 0.0, 0.0]
    assert _frames(rrd, 0.0, 0.0, top) and _frames(rrd, goal[0], goal[1], top)
