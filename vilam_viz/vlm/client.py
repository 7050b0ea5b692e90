"""The OpenAI-compatible chat-completions client: official `openai` package, our own retry loop."""

# The `openai` client is built with `max_retries=0` and retries happen here instead, because the run
# needs to see each attempt: the rate limiter counts every request, each retry is logged with its
# cause and delay, the number of requests is recorded with the annotation, and the tests and the
# "endpoint down" breaker can count them. Retried: 408, 409, 429, 5xx, timeouts and connection
# errors (exponential backoff with jitter, honouring Retry-After up to `backoff_max_s`). Fatal for
# the run: 401, 403, 404 (a wrong key, model or URL would fail every frame), and, until the endpoint
# has answered once, a host name that does not resolve or a refused connection (a wrong URL or a
# server not started: retrying 5 times a frame only delays the same answer by a minute). Once it
# has answered, those are retried like any connection error (a server restarting). Other 4xx are a
# failure of this frame only.
#
# Every answer is untrusted. `timeout_s` is a deadline for the whole HTTP exchange (connect to the
# last body byte: each socket read is clamped to the time left, so a trickled body cannot hold a
# request), bodies are capped at `MAX_BODY_BYTES` and asked for uncompressed, the JSON is parsed
# here (any shape that is not a chat completion is a short "bad response" reason, retried like a
# transport failure), and every error text has the API key and any Authorization value redacted.

from __future__ import annotations

import json
import logging
import os
import random
import re
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import httpcore2
import httpx2
import openai

from vilam_viz.errors import VlmError
from vilam_viz.vlm.config import BASE_URL_ENV, OpenAIConfig, endpoint_host
from vilam_viz.vlm.prompt import AnswerError, answer_text, excerpt

log = logging.getLogger(__name__)

RETRY_STATUS = frozenset({408, 409, 429})
FATAL_STATUS = frozenset({401, 403, 404})
# a chat completion of `max_tokens` tokens is a few KB; anything this large is not an answer
MAX_BODY_BYTES = 1 << 20


class RateLimiter:
    """At most `rate` acquisitions per second across threads (evenly spaced; 0 = unlimited)."""

    def __init__(self, rate: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.interval = 1.0 / rate if rate > 0 else 0.0
        self._clock = clock
        self._next = 0.0
        self._lock = threading.Lock()

    def acquire(self) -> None:
        """Wait until the next request may go."""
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
    """What one successful HTTP exchange returned (`content` as the server sent it)."""

    content: object
    refusal: str | None
    finish_reason: str | None
    requests: int
    latency_s: float

    @property
    def text(self) -> str | None:
        """The content as text for the record: the text itself, or an excerpt of its JSON."""
        try:
            return answer_text(self.content)
        except AnswerError:
            try:
                return excerpt(json.dumps(self.content, default=str))
            except (RecursionError, ValueError):
                return f"<{type(self.content).__name__} nested too deep to show>"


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


class BadResponse(ValueError):
    """A 200 answer whose body is not a chat completion; the message is a short reason."""


class BodyTooLarge(httpx2.ReadError):
    """The server sent more than MAX_BODY_BYTES (reading stopped there)."""


class CompressedBody(httpx2.ReadError):
    """The server compressed the body although `Accept-Encoding: identity` was asked."""


_DEADLINE = threading.local()  # monotonic deadline of the request this thread is sending


def _clamp(timeout: float | None, exc: type[Exception]) -> float | None:
    deadline: float | None = getattr(_DEADLINE, "t", None)
    if deadline is None:
        return timeout
    left = deadline - time.monotonic()
    if left <= 0:
        raise exc("request deadline passed")
    return left if timeout is None else min(timeout, left)


class _DeadlineStream(httpcore2.NetworkStream):
    """A socket stream whose every read and write ends by the request's deadline."""

    def __init__(self, inner: httpcore2.NetworkStream) -> None:
        self._inner = inner

    def read(self, max_bytes: int, timeout: float | None = None) -> bytes:
        return self._inner.read(max_bytes, _clamp(timeout, httpcore2.ReadTimeout))

    def write(self, buffer: bytes, timeout: float | None = None) -> None:
        self._inner.write(buffer, _clamp(timeout, httpcore2.WriteTimeout))

    def close(self) -> None:
        self._inner.close()

    def start_tls(
        self, ssl_context: Any, server_hostname: str | None = None, timeout: float | None = None
    ) -> httpcore2.NetworkStream:
        t = _clamp(timeout, httpcore2.ConnectTimeout)
        return _DeadlineStream(self._inner.start_tls(ssl_context, server_hostname, t))

    def get_extra_info(self, info: str) -> Any:
        return self._inner.get_extra_info(info)


class _DeadlineBackend(httpcore2.NetworkBackend):
    def __init__(self) -> None:
        self._inner = httpcore2.SyncBackend()

    def connect_tcp(
        self,
        host: str,
        port: int,
        timeout: float | None = None,
        local_address: str | None = None,
        socket_options: Any = None,
    ) -> httpcore2.NetworkStream:
        t = _clamp(timeout, httpcore2.ConnectTimeout)
        return _DeadlineStream(
            self._inner.connect_tcp(host, port, t, local_address, socket_options)
        )

    def sleep(self, seconds: float) -> None:
        self._inner.sleep(seconds)


class _CappedStream(httpx2.SyncByteStream):
    def __init__(self, inner: httpx2.SyncByteStream, limit: int) -> None:
        self._inner = inner
        self._limit = limit

    def __iter__(self) -> Iterator[bytes]:
        n = 0
        for chunk in self._inner:
            n += len(chunk)
            if n > self._limit:
                raise BodyTooLarge(f"response body over {self._limit:,} bytes (stopped reading)")
            yield chunk

    def close(self) -> None:
        self._inner.close()


class GuardedTransport(httpx2.HTTPTransport):
    """HTTP transport with a whole-request deadline, a body size cap and no compression."""

    def __init__(self, timeout_s: float, max_body_bytes: int = MAX_BODY_BYTES) -> None:
        super().__init__()
        self.timeout_s = timeout_s
        self.max_body_bytes = max_body_bytes
        # the same pool httpx builds, with sockets whose reads and writes end by the deadline
        self._pool = httpcore2.ConnectionPool(
            ssl_context=httpx2.create_ssl_context(),
            max_connections=1000,
            max_keepalive_connections=100,
            network_backend=_DeadlineBackend(),
        )

    def handle_request(self, request: httpx2.Request) -> httpx2.Response:
        """Send `request`, its whole response bounded by the timeout."""
        _DEADLINE.t = time.monotonic() + self.timeout_s  # read in this thread until the body ends
        request.headers["Accept-Encoding"] = "identity"  # so the size cap is on what we hold
        resp = super().handle_request(request)
        encoding = resp.headers.get("content-encoding", "identity").strip().lower()
        if encoding not in ("", "identity"):
            resp.close()
            raise CompressedBody(f"response body is compressed ({encoding}) though not asked")
        assert isinstance(resp.stream, httpx2.SyncByteStream)
        return httpx2.Response(
            status_code=resp.status_code,
            headers=resp.headers,
            stream=_CappedStream(resp.stream, self.max_body_bytes),
            extensions=resp.extensions,
        )


def _kind(value: object) -> str:
    names = {
        dict: "an object",
        list: "a list",
        str: "a string",
        bool: "a boolean",
        int: "an integer",
        float: "a number",
    }
    if value is None:
        return "null"
    return names.get(type(value), f"a {type(value).__name__}")


def parse_completion(body: bytes) -> tuple[object, str | None, str | None]:
    """(content, refusal, finish_reason) of the first choice of a chat-completion body.

    Raises BadResponse with a short reason for anything that is not one (not JSON, nested past
    the parser's depth, a list or null, `choices` or `message` of the wrong type).
    """
    try:
        data = json.loads(body)
    except RecursionError:
        raise BadResponse("body is nested too deep to parse") from None
    except ValueError as err:  # also UnicodeDecodeError
        raise BadResponse(f"body is not JSON ({type(err).__name__}): {excerpt(body)}") from None
    if not isinstance(data, dict):
        raise BadResponse(f"body is {_kind(data)}, not a chat completion object")
    choices = data.get("choices")
    if not isinstance(choices, list):
        raise BadResponse(f"'choices' is {_kind(choices)}, not a list")
    if not choices:
        return None, None, None
    choice = choices[0]
    if not isinstance(choice, dict):
        raise BadResponse(f"'choices[0]' is {_kind(choice)}, not an object")
    message = choice.get("message")
    if not isinstance(message, dict):
        raise BadResponse(f"'choices[0].message' is {_kind(message)}, not an object")
    refusal = message.get("refusal")
    finish = choice.get("finish_reason")
    return (
        message.get("content"),
        excerpt(refusal) if isinstance(refusal, str) and refusal else None,
        finish if isinstance(finish, str) else None,
    )


_AUTH_VALUE = re.compile(
    r"(?i)(authorization[\"']?\s*[:=]\s*[\"']?)(bearer\s+|basic\s+)?[^\s\"',;}]+"
)
_BEARER = re.compile(r"(?i)\b(bearer\s+)[A-Za-z0-9._~+/=-]+")


def redact(text: str, secrets: tuple[str, ...] = ()) -> str:
    """`text` with each secret, every Authorization value and every bearer token replaced."""
    for secret in secrets:
        if len(secret) >= 4:
            text = text.replace(secret, "[redacted]")
    text = _AUTH_VALUE.sub(lambda m: f"{m.group(1)}{m.group(2) or ''}[redacted]", text)
    return _BEARER.sub(r"\1[redacted]", text)


def _status_text(err: openai.APIStatusError) -> str:
    try:
        body = err.response.text if err.response is not None else ""
    except (httpx2.HTTPError, ValueError):  # an error body we could not read or decode
        body = ""
    return f"HTTP {err.status_code}: {excerpt(body, 300)}".strip()


def _retry_after(err: openai.APIStatusError) -> float | None:
    try:
        value = err.response.headers.get("retry-after")
        return float(value) if value is not None else None
    except (AttributeError, ValueError):
        return None


def unreachable(err: BaseException, base_url: str) -> str | None:
    """Why `err` (a connection error) says the endpoint is not there: its host name does not
    resolve, or nothing listens at its port; None for other connection errors."""
    host = endpoint_host(base_url)
    seen: set[int] = set()
    e: BaseException | None = err
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, socket.gaierror):
            return f"the host name in {host} does not resolve ({e.strerror or e})"
        if isinstance(e, ConnectionRefusedError):
            return f"connection refused: nothing listens at {host}"
        e = e.__cause__ or e.__context__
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
        # whether a key was found: without one a placeholder is sent (local servers need none)
        self.has_key = api_key is not None or bool(os.environ.get(cfg.api_key_env))
        self.answered = False  # set once the endpoint has sent any HTTP response
        key = api_key if api_key is not None else resolve_api_key(cfg)
        self._secrets = (key,)
        self._client = openai.OpenAI(
            base_url=cfg.base_url,
            api_key=key,
            timeout=cfg.timeout_s,
            max_retries=0,
            http_client=openai.DefaultHttpxClient(transport=GuardedTransport(cfg.timeout_s)),
        )

    def redact(self, text: str) -> str:
        """`text` without the API key or any Authorization value (for every stored error)."""
        return redact(text, self._secrets)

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
                raw = self._client.chat.completions.with_raw_response.create(
                    model=cfg.model,
                    messages=messages,  # type: ignore[arg-type]
                    max_tokens=cfg.max_tokens,
                    temperature=cfg.temperature,
                    **extra,
                )
                self.answered = True
                content, refusal, finish = parse_completion(raw.http_response.content)
            except openai.APITimeoutError:
                last = f"timeout after {cfg.timeout_s:g} s (deadline for the whole request)"
            except openai.APIConnectionError as err:
                last = self._connection_failure(err)
            except openai.APIStatusError as err:
                self.answered = True
                status = err.status_code
                if status in FATAL_STATUS:
                    raise self._fatal_status(err) from err
                if status not in RETRY_STATUS and status < 500:
                    raise RequestRejected(
                        self.redact(_status_text(err)), attempt + 1, time.perf_counter() - t0
                    ) from err
                last = _status_text(err)
                retry_after = _retry_after(err)
            except BadResponse as err:
                last = f"bad response: {err}"
            except (openai.APIError, ValueError, RecursionError) as err:
                last = f"bad response: {type(err).__name__}: {excerpt(str(err), 200)}"
            else:
                return ChatReply(
                    content=content,
                    refusal=refusal,
                    finish_reason=finish,
                    requests=attempt + 1,
                    latency_s=time.perf_counter() - t0,
                )
            finally:
                _DEADLINE.t = None
            last = self.redact(last)
            if attempt < cfg.max_retries:
                self._wait_to_retry(attempt, last, retry_after)
        raise TransportFailure(
            f"{last} (gave up after {cfg.max_retries + 1} requests)",
            cfg.max_retries + 1,
            time.perf_counter() - t0,
        )

    def _connection_failure(self, err: openai.APIConnectionError) -> str:
        """The retry reason for a connection error; VlmError (fatal) when the endpoint has
        never answered and its host does not resolve or refuses the connection."""
        cfg = self.cfg
        cause = err.__cause__
        gone = None if self.answered else unreachable(err, cfg.base_url)
        if gone is not None:
            raise VlmError(
                f"{cfg.base_url}: {gone}; start the server or give its URL "
                f"({BASE_URL_ENV}=URL, or --set openai.base_url=URL)"
            ) from err
        if isinstance(cause, BodyTooLarge | CompressedBody):
            return f"bad response: {cause}"
        return f"connection error: {err}" + (f" ({cause})" if cause else "")

    def _fatal_status(self, err: openai.APIStatusError) -> VlmError:
        """The run-stopping error for a 401, 403 or 404, with what to check (redacted)."""
        cfg = self.cfg
        no_key = (
            f"{cfg.api_key_env} is unset, so no key was sent: export "
            f"{cfg.api_key_env}=KEY (openai.api_key_env names the variable)"
        )
        hint = {
            401: no_key if not self.has_key else f"check the key in {cfg.api_key_env}",
            403: "check the key's access"
            + ("" if self.has_key else f"; {cfg.api_key_env} is unset"),
            404: "check openai.model and openai.base_url",
        }[err.status_code]
        return VlmError(
            self.redact(f"{cfg.base_url}: {_status_text(err)} for model {cfg.model!r} ({hint})")
        )

    def _wait_to_retry(self, attempt: int, last: str, retry_after: float | None) -> None:
        """Log the failed attempt's reason and sleep the backoff before the next one."""
        cfg = self.cfg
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

    def close(self) -> None:
        """Close the HTTP client."""
        self._client.close()
