"""The OpenAI-compatible chat-completions client: official `openai` package, our own retry loop.

The `openai` client is built with `max_retries=0` and retries happen here instead, because the
run needs to see each attempt: the rate limiter counts every request, each retry is logged with
its cause and delay, the number of requests is recorded with the annotation, and the tests and
the "endpoint down" breaker can count them. Retried: 408, 409, 429, 5xx, timeouts and connection
errors (exponential backoff with jitter, honouring Retry-After up to `backoff_max_s`). Fatal for
the run: 401, 403, 404 (a wrong key, model or URL would fail every frame). Other 4xx are a
failure of this frame only.
"""

from __future__ import annotations

import logging
import os
import random
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import openai

from vilam_viz.errors import VlmError
from vilam_viz.vlm.config import OpenAIConfig

log = logging.getLogger(__name__)

RETRY_STATUS = frozenset({408, 409, 429})
FATAL_STATUS = frozenset({401, 403, 404})


class RateLimiter:
    """At most `rate` acquisitions per second across threads (evenly spaced; 0 = unlimited)."""

    def __init__(self, rate: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.interval = 1.0 / rate if rate > 0 else 0.0
        self._clock = clock
        self._next = 0.0
        self._lock = threading.Lock()

    def acquire(self) -> None:
        if self.interval == 0.0:
            return
        with self._lock:
            now = self._clock()
            slot = max(now, self._next)
            self._next = slot + self.interval
        if slot > now:
            time.sleep(slot - now)


@dataclass(frozen=True)
class ChatReply:
    """What one successful HTTP exchange returned."""

    text: str | None
    refusal: str | None
    finish_reason: str | None
    requests: int
    latency_s: float


class TransportFailure(Exception):
    """Every retry of one request failed on transport (429/5xx/timeout/connection)."""

    def __init__(self, message: str, requests: int, latency_s: float) -> None:
        super().__init__(message)
        self.requests = requests
        self.latency_s = latency_s


class RequestRejected(Exception):
    """The server rejected this request (a 4xx other than the fatal ones): this frame fails."""

    def __init__(self, message: str, requests: int, latency_s: float) -> None:
        super().__init__(message)
        self.requests = requests
        self.latency_s = latency_s


def resolve_api_key(cfg: OpenAIConfig) -> str:
    """The key from the environment variable `cfg.api_key_env`.

    Local servers (vLLM, Ollama, llama.cpp) need none; the `openai` client insists on a
    non-empty string, so a placeholder is used there. OpenAI's own endpoint needs a real key.
    """
    key = os.environ.get(cfg.api_key_env, "")
    if key:
        return key
    if "api.openai.com" in cfg.base_url:
        raise VlmError(
            f"openai.base_url={cfg.base_url} needs an API key: set the {cfg.api_key_env} "
            "environment variable"
        )
    log.info("no %s set; sending a placeholder key to %s", cfg.api_key_env, cfg.base_url)
    return "no-key"


def _status_text(err: openai.APIStatusError) -> str:
    body = err.response.text[:300] if err.response is not None else ""
    return f"HTTP {err.status_code}: {body}".strip()


def _retry_after(err: openai.APIStatusError) -> float | None:
    try:
        value = err.response.headers.get("retry-after")
        return float(value) if value is not None else None
    except (AttributeError, ValueError):
        return None


class ChatClient:
    """Thread-safe chat-completions caller with rate limit, timeout and visible retries."""

    def __init__(
        self,
        cfg: OpenAIConfig,
        api_key: str | None = None,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.cfg = cfg
        self._sleep = sleep
        self.limiter = RateLimiter(cfg.rate_limit_per_s)
        self._client = openai.OpenAI(
            base_url=cfg.base_url,
            api_key=api_key if api_key is not None else resolve_api_key(cfg),
            timeout=cfg.timeout_s,
            max_retries=0,
        )

    def _delay(self, retry: int, retry_after: float | None) -> float:
        base = self.cfg.backoff_s * (2.0**retry)
        delay = base * random.uniform(0.5, 1.0)  # jitter so parallel workers do not stampede
        if retry_after is not None:
            delay = max(delay, retry_after)
        return min(delay, self.cfg.backoff_max_s)

    def complete(self, messages: list[dict[str, Any]]) -> ChatReply:
        """Send one chat completion, retrying transport failures; raises TransportFailure,
        RequestRejected, or VlmError for a fatal status."""
        cfg = self.cfg
        extra: dict[str, Any] = {}
        if cfg.json_mode:
            extra["response_format"] = {"type": "json_object"}
        t0 = time.perf_counter()
        last = ""
        for attempt in range(cfg.max_retries + 1):
            self.limiter.acquire()
            retry_after: float | None = None
            try:
                resp = self._client.chat.completions.create(
                    model=cfg.model,
                    messages=messages,  # type: ignore[arg-type]
                    max_tokens=cfg.max_tokens,
                    temperature=cfg.temperature,
                    **extra,
                )
            except openai.APITimeoutError:
                last = f"timeout after {cfg.timeout_s:g} s"
            except openai.APIConnectionError as err:
                last = f"connection error: {err}"
            except openai.APIStatusError as err:
                status = err.status_code
                if status in FATAL_STATUS:
                    hint = {
                        401: "check the API key",
                        403: "check the key's access",
                        404: "check openai.model and openai.base_url",
                    }[status]
                    raise VlmError(
                        f"{cfg.base_url}: {_status_text(err)} for model {cfg.model!r} ({hint})"
                    ) from err
                if status not in RETRY_STATUS and status < 500:
                    raise RequestRejected(
                        _status_text(err), attempt + 1, time.perf_counter() - t0
                    ) from err
                last = _status_text(err)
                retry_after = _retry_after(err)
            except (openai.APIError, ValueError) as err:  # e.g. a 200 whose body is not JSON
                last = f"bad response: {type(err).__name__}: {err}"
            else:
                choice = resp.choices[0] if resp.choices else None
                msg = choice.message if choice is not None else None
                return ChatReply(
                    text=msg.content if msg is not None else None,
                    refusal=getattr(msg, "refusal", None) if msg is not None else None,
                    finish_reason=choice.finish_reason if choice is not None else None,
                    requests=attempt + 1,
                    latency_s=time.perf_counter() - t0,
                )
            if attempt < cfg.max_retries:
                delay = self._delay(attempt, retry_after)
                log.warning(
                    "%s: %s; retry %d/%d in %.2f s",
                    cfg.base_url,
                    last,
                    attempt + 1,
                    cfg.max_retries,
                    delay,
                )
                self._sleep(delay)
        raise TransportFailure(
            f"{last} (gave up after {cfg.max_retries + 1} requests)",
            cfg.max_retries + 1,
            time.perf_counter() - t0,
        )

    def close(self) -> None:
        self._client.close()
