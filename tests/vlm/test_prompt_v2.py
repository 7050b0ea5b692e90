"""frontier_cot_v2 (people, low hazards, obstacles, dead ends) through the real client against a
loopback chat-completions server: what is asked, what is cached, and that it is a new cache key."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from vilam_viz.recording.frame import Frame
from vilam_viz.vlm.annotate import OpenAIAnnotator, annotate_frames
from vilam_viz.vlm.cache import AnnotationCache
from vilam_viz.vlm.client import ChatClient
from vilam_viz.vlm.config import FrontierConfig, OpenAIConfig, VlmConfig
from vilam_viz.vlm.loopback import ChatServer, Reply
from vilam_viz.vlm.prompt import Prompt


def _cfg(srv: ChatServer, prompt: str) -> VlmConfig:
    o = OpenAIConfig(
        base_url=srv.url, model="test-vlm", timeout_s=2.0, max_retries=0, prompt=prompt
    )
    return VlmConfig(backend="openai", every_s=0.1, openai=o)


def test_v2_asks_about_hazards_obstacles_and_dead_ends_as_well_as_people() -> None:
    p = Prompt.load("frontier_cot_v2")
    assert p.version == "frontier_cot_v2" and len(p.sha) == 12
    text = p.user_text(FrontierConfig(near=1.5, far=5.0, horizon_s=3.0))
    assert "1.5 m to 5 m" in text and "next 3 seconds" in text
    assert "$" not in text and "#" not in p.system + text
    low = text.lower()
    for phrase in ("person", "curb", "crosses", "runs along", "fence", "dead end", "free lane"):
        assert phrase in low, phrase
    for word in ("LEFT", "CENTER", "RIGHT", "red", "green", "blue", '"reasoning"'):
        assert word in text
    assert Prompt.load("frontier_cot_v1").sha != p.sha


def test_the_default_prompt_is_v2() -> None:
    assert OpenAIConfig().prompt == "frontier_cot_v2"


def test_v2_through_the_loopback_server_is_parsed_and_cached_under_its_version(
    frames: Callable[..., list[Frame]], chat_server: ChatServer, tmp_path: Path
) -> None:
    answer = {
        "reasoning": "1. nobody. 2. a curb crosses the centre. 3. none. 4. none.",
        "left": 0.05,
        "center": 0.95,
        "right": 0.1,
    }
    chat_server.default = Reply(content="Step by step.\n" + json.dumps(answer))
    out = tmp_path / "a.jsonl"
    annotators = {}
    for version in ("frontier_cot_v2", "frontier_cot_v1"):
        cfg = _cfg(chat_server, version)
        annotators[version] = a = OpenAIAnnotator(cfg, ChatClient(cfg.openai, api_key="k"))
        with AnnotationCache(out) as cache:
            annotate_frames(frames(1), "rec-a", a, cache, cfg.every_s)
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert [x["prompt_version"] for x in lines] == ["frontier_cot_v2", "frontier_cot_v1"]
    v2 = lines[0]
    assert v2["ok"] is True and v2["scores"] == {"left": 0.05, "center": 0.95, "right": 0.1}
    assert "a curb crosses the centre" in v2["reasoning"] and "Step by step" in v2["reasoning"]
    # the request carried v2's text, and the two versions have different settings ids
    sent = chat_server.requests[0].body["messages"]
    assert "dead end" in sent[-1]["content"][0]["text"].lower()
    assert "curb" in sent[-1]["content"][0]["text"].lower()
    assert annotators["frontier_cot_v2"].settings != annotators["frontier_cot_v1"].settings
    # a malformed v2 answer still fails strictly
    chat_server.default = Reply(content='{"left": "high", "center": 0.2, "right": 0.1}')
    bad = tmp_path / "b.jsonl"
    cfg = _cfg(chat_server, "frontier_cot_v2").model_copy()
    a = OpenAIAnnotator(cfg, ChatClient(cfg.openai, api_key="k"))
    with AnnotationCache(bad) as cache:
        annotate_frames(frames(1), "rec-a", a, cache, cfg.every_s)
    recs = [json.loads(x) for x in bad.read_text().splitlines()]
    assert recs and all(not r["ok"] and r["error_kind"] == "malformed" for r in recs)
