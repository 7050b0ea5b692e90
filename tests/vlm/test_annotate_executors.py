"""Annotation with each recording as a task: processes and a local Ray instance against the
loopback chat-completions server write the local run's lines (one writer, each frame once, in
the recordings' order) and resume from a cache the local run started."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.raylocal import TEST_API_KEY, LocalRay, local_ray
from vilam_viz.executors import ExecutorSpec
from vilam_viz.recording import write_frames
from vilam_viz.recording.frame import Frame
from vilam_viz.vlm.annotate import annotate_recordings
from vilam_viz.vlm.config import OpenAIConfig, VlmConfig
from vilam_viz.vlm.loopback import ChatServer

KEY = TEST_API_KEY  # in the Ray workers' environment
VARIES = ("created", "latency_s")  # when and how fast an answer came


@pytest.fixture
def ray_local() -> LocalRay:
    return local_ray()


@pytest.fixture
def bags(tmp_path: Path, frames: Callable[..., list[Frame]]) -> list[Path]:
    return [
        write_frames(tmp_path / "a.bag", frames(12, dt_s=0.1), "ros1"),
        write_frames(tmp_path / "b.bag", frames(8, dt_s=0.1), "ros1"),
    ]


def _cfg(srv: ChatServer) -> VlmConfig:
    o = OpenAIConfig(base_url=srv.url, model="loopback-vlm", concurrency=2, timeout_s=5.0)
    return VlmConfig(backend="openai", every_s=0.1, openai=o)


def _lines(path: Path) -> list[dict[str, object]]:
    data = path.read_bytes()
    assert KEY.encode() not in data and data.endswith(b"\n")
    return [{k: v for k, v in json.loads(x).items() if k not in VARIES} for x in data.splitlines()]


def _order(x: dict[str, object]) -> tuple[str, int, int]:
    return (str(x["recording_id"]), int(x["stamp_ns"]), int(x["attempt"]))  # type: ignore[call-overload]


@pytest.mark.slow
def test_processes_and_ray_write_the_local_runs_lines(
    tmp_path: Path, bags: list[Path], ray_local: LocalRay
) -> None:
    with ChatServer() as srv:
        cfg = _cfg(srv)
        local = annotate_recordings(bags, cfg, tmp_path / "local.jsonl")
        n = srv.count
        procs = annotate_recordings(
            bags, cfg, tmp_path / "procs.jsonl", executor=ExecutorSpec("processes", 2)
        )
        on_ray = annotate_recordings(
            bags, cfg, tmp_path / "ray.jsonl", executor=ExecutorSpec("ray", 2)
        )
        assert srv.count == 3 * n == 3 * 20  # every frame asked once per run
    for s in (local, procs, on_ray):
        assert (s.selected, s.done, s.failed, s.cached, s.requests) == (20, 20, 0, 0, 20)
    ref = _lines(tmp_path / "local.jsonl")
    a, b = ref[0]["recording_id"], ref[-1]["recording_id"]
    for name in ("procs.jsonl", "ray.jsonl"):
        lines = _lines(tmp_path / name)
        # one recording after the other, as the local run writes them (inside a recording,
        # answers land in the order they come back from the concurrent requests, as locally)
        assert [x["recording_id"] for x in lines] == [a] * 12 + [b] * 8, name
        assert sorted(lines, key=_order) == sorted(ref, key=_order), name


@pytest.mark.slow
def test_ray_resumes_a_cache_the_local_run_started(
    tmp_path: Path, bags: list[Path], ray_local: LocalRay
) -> None:
    out = tmp_path / "ann.jsonl"
    with ChatServer() as srv:
        cfg = _cfg(srv)
        annotate_recordings(bags[:1], cfg, out)  # the first recording, locally
        assert srv.count == 12
        stats = annotate_recordings(bags, cfg, out, executor=ExecutorSpec("ray", 2))
        assert srv.count == 20  # only the second recording's frames were asked
        assert (stats.cached, stats.done) == (12, 8)
        again = annotate_recordings(bags, cfg, out, executor=ExecutorSpec("ray", 2))
        assert srv.count == 20 and (again.cached, again.done) == (20, 0)
    lines = _lines(out)
    counts = Counter((x["recording_id"], x["stamp_ns"]) for x in lines if x["ok"])
    assert len(lines) == 20 and set(counts.values()) == {1}  # every frame exactly once
