"""The versioned prompt and the strict JSON answer parser."""

from __future__ import annotations

import base64
import json

import pytest

from vilam_viz.errors import VlmError
from vilam_viz.vlm.config import FrontierConfig
from vilam_viz.vlm.frontiers import FrontierScores
from vilam_viz.vlm.prompt import AnswerError, Prompt, build_messages, parse_answer


def test_prompt_file_is_versioned_and_filled_in() -> None:
    p = Prompt.load("frontier_cot_v1")
    assert p.version == "frontier_cot_v1" and len(p.sha) == 12
    text = p.user_text(FrontierConfig(near=1.5, far=5.0, horizon_s=3.0))
    assert "1.5 m to 5 m" in text and "next 3 seconds" in text
    assert "$" not in text and "#" not in p.system + text
    for word in ("LEFT", "CENTER", "RIGHT", "red", "green", "blue", '"reasoning"'):
        assert word in text


def test_unknown_prompt_names_the_known_ones() -> None:
    with pytest.raises(VlmError, match="frontier_cot_v1"):
        Prompt.load("nope_v9")


def test_messages_carry_the_image_as_a_jpeg_data_url() -> None:
    jpeg = b"\xff\xd8\xff\xe0fakejpeg"
    msgs = build_messages(Prompt.load("frontier_cot_v1"), FrontierConfig(), jpeg, "low")
    assert [m["role"] for m in msgs] == ["system", "user"]
    img = msgs[1]["content"][1]["image_url"]
    assert img["detail"] == "low"
    prefix = "data:image/jpeg;base64,"
    assert img["url"].startswith(prefix)
    assert base64.b64decode(img["url"][len(prefix) :]) == jpeg


def test_valid_answer_keeps_reasoning() -> None:
    ans = parse_answer(
        json.dumps({"reasoning": "two people walk left", "left": 0.8, "center": 0.2, "right": 0})
    )
    assert ans.scores == FrontierScores(0.8, 0.2, 0.0)
    assert ans.reasoning == "two people walk left"


def test_reasoning_before_a_fenced_object_is_kept() -> None:
    text = 'Step 1: a man crosses.\n```json\n{"left": 1, "center": 0.25, "right": 0.5}\n```'
    ans = parse_answer(text)
    assert ans.scores == FrontierScores(1.0, 0.25, 0.5)
    assert "a man crosses" in ans.reasoning


@pytest.mark.parametrize(
    "text,kind",
    [
        ("", "empty"),
        ("I cannot help with that.", "malformed"),
        ('{"left": 0.1, "center": 0.2}', "malformed"),
        ('{"left": 0.1, "center": "high", "right": 0.3}', "malformed"),
        ('{"left": true, "center": 0.2, "right": 0.3}', "malformed"),
        ('{"left": 0.1, "center": 20, "right": 0.3}', "out_of_range"),
        ('{"left": -0.1, "center": 0.2, "right": 0.3}', "out_of_range"),
        ('{"left": 0.1, "center": 0.2, "right": 0.3', "malformed"),
    ],
)
def test_bad_answers_are_rejected(text: str, kind: str) -> None:
    with pytest.raises(AnswerError) as info:
        parse_answer(text)
    assert info.value.kind == kind
