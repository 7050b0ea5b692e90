"""The real client against a hostile chat-completions server on loopback (raw sockets): every
body shape ends as a parsed answer or a recorded failure with a short reason, bounded in size,
within the request deadline, and with no API key or Authorization value stored."""

from __future__ import annotations

import gzip
import json
import os
import socket
import socketserver
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from vilam_viz.recording.frame import Frame
from vilam_viz.vlm.annotate import OpenAIAnnotator, annotate_frames
from vilam_viz.vlm.cache import AnnotationCache
from vilam_viz.vlm.client import MAX_BODY_BYTES, ChatClient, TransportFailure, redact
from vilam_viz.vlm.config import OpenAIConfig, VlmConfig
from vilam_viz.vlm.loopback import DEFAULT_ANSWER

KEY = "sk-hostile-SECRET-9876543210"
MAX_LINE = 4096  # a stored failure is a short reason and an excerpt, whatever the body was


@dataclass
class Raw:
    """One raw HTTP response: status, extra headers, body, and an optional per-byte delay."""

    body: bytes
    status: int = 200
    headers: dict[str, str] = field(default_factory=lambda: {"Content-Type": "application/json"})
    trickle_s: float = 0.0  # seconds between body bytes
    stall_after_headers: bool = False  # send the headers, then nothing
    delay_s: float = 0.0  # before the headers


def completion(content: object) -> bytes:
    msg = {"role": "assistant", "content": content}
    return json.dumps({"choices": [{"index": 0, "finish_reason": "stop", "message": msg}]}).encode()


class HostileServer(socketserver.ThreadingTCPServer):
    """Reads one request per connection, answers `reply(request_text)` byte by byte as told."""

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, reply: Callable[[str], Raw]) -> None:
        self.reply = reply
        self.count = 0
        self.stop_event = threading.Event()
        super().__init__(("127.0.0.1", 0), _Handler)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}/v1"


class _Handler(socketserver.BaseRequestHandler):
    def handle(self) -> None:
        srv: HostileServer = self.server  # type: ignore[assignment]
        sock: socket.socket = self.request
        sock.settimeout(5.0)
        data = b""
        try:
            while b"\r\n\r\n" not in data:
                chunk = sock.recv(65536)
                if not chunk:
                    return
                data += chunk
            head, _, body = data.partition(b"\r\n\r\n")
            length = 0
            for line in head.split(b"\r\n")[1:]:
                name, _, value = line.partition(b":")
                if name.strip().lower() == b"content-length":
                    length = int(value)
            while len(body) < length:
                body += sock.recv(65536)
            srv.count += 1
            r = srv.reply(head.decode("latin-1"))
            if r.delay_s and srv.stop_event.wait(r.delay_s):
                return
            headers = {"Content-Length": str(len(r.body)), "Connection": "close", **r.headers}
            out = f"HTTP/1.1 {r.status} X\r\n" + "".join(
                f"{k}: {v}\r\n" for k, v in headers.items()
            )
            sock.sendall(out.encode() + b"\r\n")
            if r.stall_after_headers:
                srv.stop_event.wait(10.0)
                return
            if r.trickle_s:
                for i in range(len(r.body)):
                    sock.sendall(r.body[i : i + 1])
                    if srv.stop_event.wait(r.trickle_s):
                        return
            else:
                sock.sendall(r.body)
        except OSError:
            pass  # the client hung up (deadline, size cap): that is the point


@pytest.fixture
def hostile() -> Iterator[Callable[[Callable[[str], Raw]], HostileServer]]:
    servers: list[HostileServer] = []

    def start(reply: Callable[[str], Raw]) -> HostileServer:
        srv = HostileServer(reply)
        threading.Thread(
            target=srv.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True
        ).start()
        servers.append(srv)
        return srv

    yield start
    for srv in servers:
        srv.stop_event.set()
        srv.shutdown()
        srv.server_close()


def _cfg(url: str, **kw: object) -> VlmConfig:
    o = {
        "base_url": url,
        "model": "test-vlm",
        "timeout_s": 1.5,
        "max_retries": 0,
        "backoff_s": 0.01,
        "backoff_max_s": 0.02,
        "concurrency": 1,
        "max_answer_attempts": 1,
        **kw,
    }
    return VlmConfig(backend="openai", every_s=0.1, openai=OpenAIConfig(**o))


def annotate_once(url: str, out: Path, frames: list[Frame], **kw: object) -> dict[str, object]:
    """One frame through the real client and the annotate runner; the one stored line."""
    cfg = _cfg(url, **kw)
    annotator = OpenAIAnnotator(cfg, ChatClient(cfg.openai, api_key=KEY))
    with AnnotationCache(out) as cache:
        annotate_frames(frames, "rec-a", annotator, cache, cfg.every_s)
    data = out.read_bytes()
    assert KEY.encode() not in data
    (line,) = data.splitlines()
    assert len(line) < MAX_LINE, len(line)
    rec: dict[str, object] = json.loads(line)
    return rec


def _echo_auth(status: int) -> Callable[[str], Raw]:
    """An error body that echoes the request's headers, Authorization included."""

    def reply(head: str) -> Raw:
        auth = next(ln for ln in head.split("\r\n") if ln.lower().startswith("authorization"))
        body = json.dumps({"error": {"message": f"bad key; you sent {auth} and {KEY}"}})
        return Raw(body.encode(), status=status)

    return reply


deep = b"[" * 3000 + b"]" * 3000
gzip_bomb = gzip.compress(b" " * (50 << 20))  # 50 MB of spaces in ~50 KB

# (body or reply function, expected error_kind, a phrase the stored error must contain)
CASES: dict[str, tuple[Raw | Callable[[str], Raw], str, str]] = {
    "html_on_200": (
        Raw(b"<html><body>502 Bad Gateway</body></html>", headers={"Content-Type": "text/html"}),
        "transport",
        "body is not JSON",
    ),
    "empty_list": (Raw(b"[]"), "transport", "body is a list"),
    "null": (Raw(b"null"), "transport", "body is null"),
    "choices_object": (Raw(b'{"choices": {"0": {}}}'), "transport", "'choices' is an object"),
    "choices_string": (Raw(b'{"choices": "none"}'), "transport", "'choices' is a string"),
    "choice_number": (Raw(b'{"choices": [7]}'), "transport", "'choices[0]' is an integer"),
    "message_string": (
        Raw(b'{"choices": [{"message": "hi"}]}'),
        "transport",
        "'choices[0].message' is a string",
    ),
    "content_number": (Raw(completion(0.7)), "malformed", "the answer is a float, not text"),
    "content_object": (Raw(completion({"left": 1})), "malformed", "the answer is a dict"),
    "content_junk_list": (Raw(completion([1, 2, 3])), "malformed", "a list of int"),
    "body_nested_3000": (Raw(deep), "transport", "nested too deep"),
    "content_nested_3000": (Raw(completion("{" * 3000 + "}" * 3000)), "malformed", "deeper than"),
    "junk_5mb": (Raw(os.urandom(5 << 20)), "transport", f"over {MAX_BODY_BYTES:,} bytes"),
    "content_600kb": (Raw(completion("x" * 600_000)), "malformed", "over the 65,536 limit"),
    "invalid_utf8": (Raw(b"\xff\xfe\xfa{" * 100), "transport", "body is not JSON"),
    "gzip_bomb": (
        Raw(gzip_bomb, headers={"Content-Type": "application/json", "Content-Encoding": "gzip"}),
        "transport",
        "compressed (gzip)",
    ),
    "key_echo_400": (_echo_auth(400), "bad_request", "Bearer [redacted]"),
    "key_echo_500": (_echo_auth(500), "transport", "Bearer [redacted]"),
    "key_echo_in_answer": (
        Raw(completion(f"I was called with {KEY}, authorization: Bearer {KEY}")),
        "malformed",
        "no JSON object",
    ),
}


@pytest.mark.parametrize("name", list(CASES))
def test_hostile_body_is_a_short_recorded_failure(
    name: str,
    hostile: Callable[..., HostileServer],
    frames: Callable[..., list[Frame]],
    tmp_path: Path,
) -> None:
    body, kind, phrase = CASES[name]
    srv = hostile(body if callable(body) else (lambda head: body))
    rec = annotate_once(srv.url, tmp_path / "a.jsonl", frames(1))
    assert (rec["ok"], rec["error_kind"]) == (False, kind), rec
    assert phrase in str(rec["error"]), rec["error"]
    assert rec["requests"] == 1 and srv.count == 1
    if name == "content_600kb":  # the answer is kept as an excerpt, not whole
        assert 400 < len(str(rec["text"])) < 1000


def test_content_as_a_list_of_text_parts_is_parsed(
    hostile: Callable[..., HostileServer], frames: Callable[..., list[Frame]], tmp_path: Path
) -> None:
    parts = [
        {"type": "text", "text": DEFAULT_ANSWER[:20]},
        {"type": "text", "text": DEFAULT_ANSWER[20:]},
    ]
    srv = hostile(lambda head: Raw(completion(parts)))
    rec = annotate_once(srv.url, tmp_path / "a.jsonl", frames(1))
    assert rec["ok"] is True and rec["scores"] == {"left": 0.1, "center": 0.5, "right": 0.9}


def test_timeout_is_a_deadline_for_a_trickled_body(hostile: Callable[..., HostileServer]) -> None:
    # 60 bytes at 1 byte / 0.2 s would take 12 s; every single read is well inside timeout_s
    srv = hostile(lambda head: Raw(completion("x" * 10)[:60], trickle_s=0.2))
    client = ChatClient(_cfg(srv.url, timeout_s=1.5).openai, api_key=KEY)
    t0 = time.monotonic()
    with pytest.raises(TransportFailure, match=r"timeout after 1\.5 s") as info:
        client.complete([{"role": "user", "content": "hi"}])
    elapsed = time.monotonic() - t0
    assert info.value.requests == 1
    assert elapsed < 3.0, elapsed  # the deadline (1.5 s) plus scheduling slack, not 12 s
    client.close()


def test_deadline_counts_the_wait_for_headers(hostile: Callable[..., HostileServer]) -> None:
    # headers after 1.4 s, then silence: a per-read timeout would wait 1.4 + 1.5 s
    srv = hostile(lambda head: Raw(b"{}", delay_s=1.4, stall_after_headers=True))
    client = ChatClient(_cfg(srv.url, timeout_s=1.5).openai, api_key=KEY)
    t0 = time.monotonic()
    with pytest.raises(TransportFailure, match=r"timeout after 1\.5 s"):
        client.complete([{"role": "user", "content": "hi"}])
    assert time.monotonic() - t0 < 2.5
    client.close()


def test_a_normal_answer_still_works_after_hostile_ones(
    hostile: Callable[..., HostileServer], frames: Callable[..., list[Frame]], tmp_path: Path
) -> None:
    replies = iter([Raw(b"null"), Raw(os.urandom(2 << 20)), Raw(completion(DEFAULT_ANSWER))])
    srv = hostile(lambda head: next(replies))
    cfg = _cfg(srv.url, max_retries=2)
    client = ChatClient(cfg.openai, api_key=KEY, sleep=lambda s: None)
    reply = client.complete([{"role": "user", "content": "hi"}])
    assert reply.requests == 3 and reply.text == DEFAULT_ANSWER


def test_redact_removes_keys_and_authorization_values() -> None:
    text = (
        f'{{"authorization": "Bearer {KEY}"}} Authorization: Basic dXNlcjpwYXNz '
        f"token={KEY} bearer abc.def-123 Authorization required"
    )
    out = redact(text, (KEY,))
    assert KEY not in out and "dXNlcjpwYXNz" not in out and "abc.def-123" not in out
    assert "Authorization required" in out  # prose about authorization is left alone
