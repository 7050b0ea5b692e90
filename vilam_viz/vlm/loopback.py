"""A scripted OpenAI-compatible chat-completions server on loopback, for tests and benchmarks."""

# It speaks enough of the protocol (`POST /v1/chat/completions`, JSON in and out, error bodies,
# Retry-After) for the official `openai` client, and plays a script of replies: valid answers,
# malformed ones, refusals, error statuses and slow answers. Requests are recorded for assertions.
# Run it stand-alone with `python -m vilam_viz.vlm.loopback --delay 0.05` (prints its URL), e.g. to
# dry-run `vilam-viz annotate --vlm openai` without a real endpoint.

from __future__ import annotations

import argparse
import json
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

DEFAULT_ANSWER = json.dumps(
    {
        "reasoning": "loopback test server: a fixed answer, not a model",
        "left": 0.1,
        "center": 0.5,
        "right": 0.9,
    }
)


@dataclass(frozen=True)
class Reply:
    """One scripted response."""

    status: int = 200
    content: str | None = DEFAULT_ANSWER  # the assistant message text
    refusal: str | None = None
    finish_reason: str = "stop"
    delay_s: float = 0.0
    headers: dict[str, str] = field(default_factory=dict)
    raw_body: bytes | None = None  # sent verbatim instead of a JSON body


@dataclass
class SeenRequest:
    path: str
    headers: dict[str, str]  # names lower-cased
    body: dict[str, Any]
    received: float


class ChatServer:
    """Thread-backed loopback server; replies come from `script` first, then `default`."""

    def __init__(
        self,
        script: list[Reply] | None = None,
        default: Reply | Callable[[dict[str, Any]], Reply] = Reply(),
        delay_s: float = 0.0,
        record: bool = True,
    ) -> None:
        self.script: deque[Reply] = deque(script or [])
        self.default = default
        self.delay_s = delay_s
        self.record = record
        self.requests: list[SeenRequest] = []
        self.count = 0
        self.in_flight = 0  # requests being answered now
        self.max_in_flight = 0  # the most answered at once (how far a client overlaps them)
        self._lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"
            # without this, headers and body go out in two segments and Nagle's algorithm plus
            # the client's delayed ACK add ~40 ms to every exchange
            disable_nagle_algorithm = True

            def log_message(self, format: str, *args: Any) -> None:
                pass

            def do_POST(self) -> None:
                with server._lock:
                    server.in_flight += 1
                    server.max_in_flight = max(server.max_in_flight, server.in_flight)
                try:
                    server._handle(self)
                finally:
                    with server._lock:
                        server.in_flight -= 1

        self._httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._httpd.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """The server's base URL."""
        host, port = self._httpd.server_address[:2]
        return f"http://{host!s}:{port}/v1"

    def push(self, *replies: Reply) -> None:
        """Queue `replies` for the next requests, in order."""
        with self._lock:
            self.script.extend(replies)

    def _next_reply(self, body: dict[str, Any]) -> Reply:
        with self._lock:
            if self.script:
                return self.script.popleft()
        return self.default(body) if callable(self.default) else self.default

    def _handle(self, h: BaseHTTPRequestHandler) -> None:
        n = int(h.headers.get("Content-Length", "0"))
        raw = h.rfile.read(n)
        try:
            body = json.loads(raw)
        except ValueError:
            body = {}
        with self._lock:
            self.count += 1
            if self.record:
                headers = {k.lower(): v for k, v in h.headers.items()}
                self.requests.append(SeenRequest(h.path, headers, body, time.time()))
        if h.path.rstrip("/") != "/v1/chat/completions":
            reply = Reply(status=404, content=None)
        else:
            reply = self._next_reply(body)
        delay = self.delay_s + reply.delay_s
        if delay > 0:
            time.sleep(delay)
        if reply.raw_body is not None:
            data = reply.raw_body
        elif reply.status == 200:
            data = json.dumps(
                {
                    "id": f"chatcmpl-loopback-{self.count}",
                    "object": "chat.completion",
                    "created": int(time.time()),
                    "model": body.get("model", "loopback"),
                    "choices": [
                        {
                            "index": 0,
                            "finish_reason": reply.finish_reason,
                            "message": {
                                "role": "assistant",
                                "content": reply.content,
                                "refusal": reply.refusal,
                            },
                        }
                    ],
                    "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2},
                }
            ).encode()
        else:
            data = json.dumps(
                {"error": {"message": f"scripted status {reply.status}", "type": "loopback"}}
            ).encode()
        try:
            h.send_response(reply.status)
            h.send_header("Content-Type", "application/json")
            h.send_header("Content-Length", str(len(data)))
            for k, v in reply.headers.items():
                h.send_header(k, v)
            h.end_headers()
            h.wfile.write(data)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the client gave up (its timeout): nothing to answer

    def start(self) -> ChatServer:
        """Serve in a background thread."""
        self._thread = threading.Thread(
            target=self._httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the socket."""
        self._httpd.shutdown()
        self._httpd.server_close()

    def __enter__(self) -> ChatServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def main() -> None:
    """Run the server from the command line (for benchmarks)."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--delay", type=float, default=0.0, help="seconds before every answer")
    args = ap.parse_args()
    srv = ChatServer(delay_s=args.delay, record=False).start()
    print(srv.url, flush=True)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        srv.stop()


if __name__ == "__main__":
    main()
