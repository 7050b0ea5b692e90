"""The versioned chain-of-thought prompt, the chat messages sent with the marked image, and the
strict parser of the JSON answer."""

from __future__ import annotations

import base64
import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from string import Template
from typing import Any

from vilam_viz.errors import VlmError
from vilam_viz.vlm.config import FrontierConfig
from vilam_viz.vlm.frontiers import FRONTIER_NAMES, FrontierScores

PROMPTS_DIR = Path(__file__).resolve().parent / "prompts"


@dataclass(frozen=True)
class Prompt:
    """A prompt file: its version (file stem), the two message texts and a hash of the file."""

    version: str
    system: str
    user: str
    sha: str

    @classmethod
    def load(cls, name_or_path: str) -> Prompt:
        """Load `prompts/NAME.txt` from the package, or a .txt file given by path."""
        path = Path(name_or_path)
        if path.suffix != ".txt":
            path = PROMPTS_DIR / f"{name_or_path}.txt"
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as err:
            known = sorted(p.stem for p in PROMPTS_DIR.glob("*.txt"))
            raise VlmError(f"{path}: cannot read prompt ({err.strerror}); known: {known}") from err
        parts: dict[str, list[str]] = {}
        current: list[str] | None = None
        for line in text.splitlines():
            m = re.fullmatch(r"=== (system|user) ===\s*", line)
            if m:
                current = parts.setdefault(m.group(1), [])
            elif current is not None and not line.startswith("#"):
                current.append(line)
        if "user" not in parts:
            raise VlmError(f"{path}: prompt has no '=== user ===' section")
        sha = hashlib.sha256(text.encode()).hexdigest()[:12]
        return cls(
            path.stem,
            "\n".join(parts.get("system", [])).strip(),
            "\n".join(parts["user"]).strip(),
            sha,
        )

    def user_text(self, frontiers: FrontierConfig) -> str:
        """The user message with the frontier geometry and horizon filled in."""
        return Template(self.user).safe_substitute(
            near=f"{frontiers.near:g}", far=f"{frontiers.far:g}", horizon=f"{frontiers.horizon_s:g}"
        )


def image_data_url(jpeg: bytes) -> str:
    """A base64 JPEG data URL, the image form every OpenAI-compatible server accepts."""
    return "data:image/jpeg;base64," + base64.b64encode(jpeg).decode("ascii")


def build_messages(
    prompt: Prompt, frontiers: FrontierConfig, jpeg: bytes, detail: str = "auto"
) -> list[dict[str, Any]]:
    """Chat-completions messages: the system text, then the user text with the marked image."""
    messages: list[dict[str, Any]] = []
    if prompt.system:
        messages.append({"role": "system", "content": prompt.system})
    messages.append(
        {
            "role": "user",
            "content": [
                {"type": "text", "text": prompt.user_text(frontiers)},
                {"type": "image_url", "image_url": {"url": image_data_url(jpeg), "detail": detail}},
            ],
        }
    )
    return messages


class AnswerError(ValueError):
    """An answer that is not a valid frontier score object; `kind` says how it failed."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class ParsedAnswer:
    scores: FrontierScores
    reasoning: str


def _json_objects(text: str) -> list[dict[str, Any]]:
    """Every JSON object that starts at some '{' in `text` (outermost first by position)."""
    dec = json.JSONDecoder()
    found: list[dict[str, Any]] = []
    pos = text.find("{")
    while pos != -1:
        try:
            obj, end = dec.raw_decode(text, pos)
        except json.JSONDecodeError:
            pos = text.find("{", pos + 1)
            continue
        if isinstance(obj, dict):
            found.append(obj)
        pos = text.find("{", end)
    return found


def parse_answer(text: str | None) -> ParsedAnswer:
    """Validate an answer: a JSON object with numeric left/center/right in [0, 1] (+ reasoning).

    Text around the object (a model that reasons before answering, or a ```json fence) is kept
    as reasoning; the last object holding all three keys wins. Raises AnswerError otherwise.
    """
    if text is None or not text.strip():
        raise AnswerError("empty", "empty answer")
    objs = [o for o in _json_objects(text) if all(k in o for k in FRONTIER_NAMES)]
    if not objs:
        raise AnswerError(
            "malformed", "no JSON object with keys 'left', 'center' and 'right' in the answer"
        )
    obj = objs[-1]
    values: list[float] = []
    for k in FRONTIER_NAMES:
        v = obj[k]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise AnswerError("malformed", f"{k!r} is {v!r}, not a number")
        if not 0.0 <= v <= 1.0:
            raise AnswerError("out_of_range", f"{k!r} is {v!r}, outside [0, 1]")
        values.append(float(v))
    reasoning = obj.get("reasoning", "")
    if not isinstance(reasoning, str):
        reasoning = json.dumps(reasoning)
    outside = re.sub(r"```(?:json)?", "", text[: text.find("{")]).strip()
    if outside:
        reasoning = f"{outside}\n{reasoning}".strip()
    return ParsedAnswer(FrontierScores(*values), reasoning)
