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


MAX_ANSWER_CHARS = 65_536  # a frontier answer is a few hundred characters
MAX_ANSWER_DEPTH = 32  # brackets; the answer object needs 2
EXCERPT_CHARS = 500


def excerpt(text: str | bytes | None, limit: int = EXCERPT_CHARS) -> str | None:
    """At most `limit` characters of `text` (bytes decoded leniently), saying how much was cut."""
    if text is None:
        return None
    if isinstance(text, bytes):
        cut = len(text) > limit * 4
        text = text[: limit * 4].decode("utf-8", "replace")
        if cut:
            text += " …"
    if len(text) <= limit:
        return text
    return f"{text[:limit]} … [{len(text) - limit:,} more characters]"


class AnswerError(ValueError):
    """An answer that is not a valid frontier score object; `kind` says how it failed."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class ParsedAnswer:
    scores: FrontierScores
    reasoning: str


def _nesting(text: str) -> int:
    """The deepest bracket nesting in `text`, counting brackets inside strings too."""
    depth = deepest = 0
    for m in _BRACKETS.finditer(text):
        if m.group() in "[{":
            depth += 1
            deepest = max(deepest, depth)
        else:
            depth = max(0, depth - 1)
    return deepest


_BRACKETS = re.compile(r"[\[\]{}]")


def _json_objects(text: str) -> list[dict[str, Any]]:
    """Every JSON object that starts at some '{' in `text` (outermost first by position)."""
    dec = json.JSONDecoder()
    found: list[dict[str, Any]] = []
    pos = text.find("{")
    while pos != -1:
        try:
            obj, end = dec.raw_decode(text, pos)
        except (json.JSONDecodeError, RecursionError):
            pos = text.find("{", pos + 1)
            continue
        if isinstance(obj, dict):
            found.append(obj)
        pos = text.find("{", end)
    return found


def answer_text(content: object) -> str | None:
    """The text of a message's `content`: a string, or the text parts of a list of parts.

    Raises AnswerError for any other shape (a number, an object, a list of non-parts).
    """
    if content is None or isinstance(content, str):
        return content
    if isinstance(content, list):
        texts = [
            p if isinstance(p, str) else p["text"]
            for p in content
            if isinstance(p, str) or (isinstance(p, dict) and isinstance(p.get("text"), str))
        ]
        if texts or not content:
            return "".join(texts)
        kinds = sorted({type(p).__name__ for p in content})
        raise AnswerError("malformed", f"the answer is a list of {'/'.join(kinds)}, not text")
    raise AnswerError("malformed", f"the answer is a {type(content).__name__}, not text")


def parse_answer(content: object) -> ParsedAnswer:
    """Validate an answer: a JSON object with numeric left/center/right in [0, 1] (+ reasoning).

    `content` is the message content as sent (text, or a list of text parts). Text around the
    object (a model that reasons before answering, or a ```json fence) is kept as reasoning; the
    last object holding all three keys wins. Size and nesting are bounded. Raises AnswerError.
    """
    text = answer_text(content)
    if text is None or not text.strip():
        raise AnswerError("empty", "empty answer")
    if len(text) > MAX_ANSWER_CHARS:
        raise AnswerError(
            "malformed", f"answer is {len(text):,} characters, over the {MAX_ANSWER_CHARS:,} limit"
        )
    if _nesting(text) > MAX_ANSWER_DEPTH:
        raise AnswerError("malformed", f"answer nests brackets deeper than {MAX_ANSWER_DEPTH}")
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
            raise AnswerError("malformed", f"{k!r} is {excerpt(repr(v), 80)}, not a number")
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
