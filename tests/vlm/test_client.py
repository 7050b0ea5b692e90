"""The real `openai` client against a loopback chat-completions server, through the annotate
runner and the cache: valid, malformed, refused, 429, 500 storm, timeouts, fatal statuses."""

from __future__ import annotations

import base64
import json
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from vilam_viz.errors import VlmError
from vilam_viz.recording.frame import Frame
from vilam_viz.vlm.annotate import OpenAIAnnotator, annotate_frames
from vilam_viz.vlm.cache import AnnotationCache, AnnotationStore
from vilam_viz.vlm.client import ChatClient, RateLimiter, TransportFailure
from vilam_viz.vlm.config import OpenAIConfig, VlmConfig
from vilam_viz.vlm.frontiers import FrontierScores
from vilam_viz.vlm.loopback import ChatServer, Reply

KEY = "sk-loopback-SECRET-0123456789"


def _cfg(srv: ChatServer, **kw: object) -> VlmConfig:
    o = {
        "base_url": srv.url,
        "model": "test-vlm",
        "timeout_s": 0.5,
        "max_retries": 2,
        "backoff_s": 0.01,
        "backoff_max_s": 0.05,
        "concurrency": 2,
        **kw,
    }
    return VlmConfig(backend="openai", every_s=0.1, openai=OpenAIConfig(**o))  # type: ignore[arg-type]


Run = Callable[..., list[dict[str, object]]]


@pytest.fixture
def run(frames: Callable[..., list[Frame]]) -> Run:
    """run(server, out, n=1, **openai_cfg): annotate `n` hand-made frames into `out` through
    the real client; returns every line of the cache."""

    def _run(srv: ChatServer, out: Path, n: int = 1, **kw: object) -> list[dict[str, object]]:
        cfg = _cfg(srv, **kw)
        annotator = OpenAIAnnotator(cfg, ChatClient(cfg.openai, api_key=KEY))
        with AnnotationCache(out) as cache:
            annotate_frames(frames(n), "rec-a", annotator, cache, cfg.every_s)
        return _lines(out)

    return _run


def _lines(out: Path) -> list[dict[str, object]]:
    data = out.read_bytes()
    assert KEY.encode() not in data  # the API key is never written
    assert data == b"" or data.endswith(b"\n")
    return [json.loads(x) for x in data.splitlines()]


def test_valid_answer_is_cached_with_its_reasoning(
    run: Run, chat_server: ChatServer, tmp_path: Path
) -> None:
    lines = run(chat_server, tmp_path / "a.jsonl")
    assert len(lines) == 1
    rec = lines[0]
    assert rec["ok"] is True and rec["source"] == "openai" and rec["model"] == "test-vlm"
    assert rec["prompt_version"] == "frontier_cot_v2" and rec["recording_id"] == "rec-a"
    assert rec["scores"] == {"left": 0.1, "center": 0.5, "right": 0.9}
    assert "loopback" in str(rec["reasoning"]) and rec["requests"] == 1
    # what went over the wire: bearer key, model, the marked image as a JPEG data URL
    (req,) = chat_server.requests
    assert req.path == "/v1/chat/completions"
    assert req.headers["authorization"] == f"Bearer {KEY}"
    assert req.body["model"] == "test-vlm"
    url = req.body["messages"][-1]["content"][1]["image_url"]["url"]
    assert url.startswith("data:image/jpeg;base64,")
    img = cv2.imdecode(np.frombuffer(base64.b64decode(url.split(",", 1)[1]), np.uint8), 1)
    assert img.shape == (120, 160, 3)
    held = AnnotationStore.load(tmp_path / "a.jsonl").lookup("rec-a", 10**12)
    assert held is not None and held.annotation.scores == FrontierScores(0.1, 0.5, 0.9)


def test_malformed_answers_are_failures_retried_up_to_the_limit(
    run: Run, chat_server: ChatServer, tmp_path: Path
) -> None:
    out = tmp_path / "a.jsonl"
    chat_server.default = Reply(content="Sure! The left looks busy.")
    lines = run(chat_server, out, max_answer_attempts=3)
    assert [(r["ok"], r["error_kind"], r["attempt"]) for r in lines] == [
        (False, "malformed", 1),
        (False, "malformed", 2),
        (False, "malformed", 3),
    ]
    assert all(r["text"] == "Sure! The left looks busy." for r in lines)
    assert chat_server.count == 3
    # a rerun does not ask again for a frame that used up its attempts
    assert run(chat_server, out) == lines and chat_server.count == 3


def test_malformed_then_valid(run: Run, chat_server: ChatServer, tmp_path: Path) -> None:
    chat_server.push(Reply(content='{"left": 0.1, "center": 7, "right": 0.2}'))
    lines = run(chat_server, tmp_path / "a.jsonl")
    assert [(r["ok"], r["error_kind"]) for r in lines] == [(False, "out_of_range"), (True, None)]
    assert lines[1]["attempt"] == 2


def test_refusal_is_recorded_with_its_text(
    run: Run, chat_server: ChatServer, tmp_path: Path
) -> None:
    chat_server.default = Reply(content=None, refusal="I can't assist with that.")
    lines = run(chat_server, tmp_path / "a.jsonl", max_answer_attempts=1)
    assert [(r["ok"], r["error_kind"], r["text"]) for r in lines] == [
        (False, "refusal", "I can't assist with that.")
    ]


def test_429_then_success_honours_retry_after(
    run: Run, chat_server: ChatServer, tmp_path: Path
) -> None:
    chat_server.push(Reply(status=429, headers={"Retry-After": "0.2"}))
    t0 = time.perf_counter()
    lines = run(chat_server, tmp_path / "a.jsonl", backoff_max_s=1.0)
    assert time.perf_counter() - t0 >= 0.2
    assert [(r["ok"], r["requests"]) for r in lines] == [(True, 2)]
    assert chat_server.count == 2


def test_500_storm_stops_the_run_and_a_rerun_resumes(
    run: Run, chat_server: ChatServer, tmp_path: Path
) -> None:
    out = tmp_path / "a.jsonl"
    chat_server.default = Reply(status=500)
    with pytest.raises(VlmError, match="3 frames in a row failed to reach the endpoint") as info:
        run(chat_server, out, n=10, abort_after_failures=3, concurrency=1)
    assert "HTTP 500" in str(info.value) and "run again to resume" in str(info.value)
    lines = _lines(out)
    assert [(r["ok"], r["error_kind"], r["requests"]) for r in lines] == [
        (False, "transport", 3)
    ] * 3
    assert chat_server.count == 9  # 3 frames x (1 + max_retries 2)
    # the endpoint recovers: transport failures do not use up attempts, every frame gets done once
    chat_server.default = Reply()
    lines = run(chat_server, out, n=10)
    oks = [r["stamp_ns"] for r in lines if r["ok"]]
    assert len(oks) == len(set(oks)) == 10


def test_slow_answer_past_the_timeout(run: Run, chat_server: ChatServer, tmp_path: Path) -> None:
    chat_server.default = Reply(delay_s=1.0)
    lines = run(chat_server, tmp_path / "a.jsonl", timeout_s=0.2, max_retries=1, concurrency=1)
    assert [(r["ok"], r["error_kind"], r["requests"]) for r in lines] == [(False, "transport", 2)]
    assert "timeout after 0.2 s" in str(lines[0]["error"])


def test_slow_then_fast_succeeds(run: Run, chat_server: ChatServer, tmp_path: Path) -> None:
    chat_server.push(Reply(delay_s=1.0))
    lines = run(chat_server, tmp_path / "a.jsonl", timeout_s=0.3, concurrency=1)
    assert [(r["ok"], r["requests"]) for r in lines] == [(True, 2)]


@pytest.mark.parametrize("status", [401, 404])
def test_fatal_status_stops_the_run_without_leaking_the_key(
    run: Run, chat_server: ChatServer, tmp_path: Path, status: int
) -> None:
    chat_server.default = Reply(status=status)
    with pytest.raises(VlmError, match=f"HTTP {status}") as info:
        run(chat_server, tmp_path / "a.jsonl", n=4)
    assert KEY not in str(info.value)
    assert not (tmp_path / "a.jsonl").exists()  # refused before any line: no file left


def test_bad_request_fails_only_that_frame(
    run: Run, chat_server: ChatServer, tmp_path: Path
) -> None:
    chat_server.push(Reply(status=400))
    lines = run(chat_server, tmp_path / "a.jsonl", max_answer_attempts=1, n=2, concurrency=1)
    assert [(r["ok"], r["error_kind"]) for r in lines] == [(False, "bad_request"), (True, None)]


def test_unparseable_body_is_retried(run: Run, chat_server: ChatServer, tmp_path: Path) -> None:
    chat_server.push(Reply(raw_body=b"{not json"))
    lines = run(chat_server, tmp_path / "a.jsonl", concurrency=1)
    assert lines[-1]["ok"] is True


def test_concurrency_overlaps_requests(run: Run, tmp_path: Path) -> None:
    # counted on the server, not timed: a wall-clock bound failed on a loaded 2-core machine
    with ChatServer(delay_s=0.2) as srv:  # under the tests' 0.5 s client timeout
        lines = run(srv, tmp_path / "a.jsonl", n=8, concurrency=8)
    assert sum(r["ok"] for r in lines) == 8
    assert srv.max_in_flight >= 4  # several requests answered at once, not one after another
    with ChatServer(delay_s=0.05) as srv:
        run(srv, tmp_path / "b.jsonl", n=4, concurrency=1)
    assert srv.max_in_flight == 1  # and concurrency 1 sends them one at a time


def test_rate_limiter_spaces_requests() -> None:
    lim = RateLimiter(50.0)
    t0 = time.perf_counter()
    for _ in range(6):
        lim.acquire()
    assert time.perf_counter() - t0 >= 5 / 50 - 1e-3


def test_client_transport_failure_counts_requests(chat_server: ChatServer) -> None:
    chat_server.default = Reply(status=503)
    cfg = _cfg(chat_server, max_retries=3).openai
    slept: list[float] = []
    client = ChatClient(cfg, api_key=KEY, sleep=slept.append)
    with pytest.raises(TransportFailure, match="HTTP 503") as info:
        client.complete([{"role": "user", "content": "hi"}])
    assert info.value.requests == 4 and chat_server.count == 4
    assert len(slept) == 3 and all(0 < d <= cfg.backoff_max_s for d in slept)
    assert slept[0] <= cfg.backoff_s  # jittered exponential backoff starts at backoff_s
