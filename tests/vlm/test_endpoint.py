"""The VLM endpoint a user means: OPENAI_BASE_URL over the preset (under --config and --set), the
host printed before the first request, a fast stop when nothing is there, and a missing key
named. Real `vilam-viz annotate` (in-process) and the real client against loopback servers."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml

from vilam_viz.errors import VlmError
from vilam_viz.recording import write_frames
from vilam_viz.recording.frame import Frame
from vilam_viz.vlm.client import ChatClient, TransportFailure
from vilam_viz.vlm.config import OpenAIConfig
from vilam_viz.vlm.loopback import ChatServer, Reply

KEY = "sk-loopback-SECRET-endpoint-4242"


def _annotate(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    from vilam_viz.cli import main

    with pytest.raises(SystemExit) as info:
        main(["annotate", *args])
    return int(info.value.code or 0), capsys.readouterr().err


@pytest.fixture
def bag(tmp_path: Path, frames: Callable[..., list[Frame]]) -> Path:
    return write_frames(tmp_path / "run.bag", frames(6, dt_s=0.1), "ros1")


@pytest.fixture
def env(monkeypatch: pytest.MonkeyPatch) -> pytest.MonkeyPatch:
    for name in ("OPENAI_BASE_URL", "OPENAI_API_KEY", "MY_VLM_KEY"):
        monkeypatch.delenv(name, raising=False)
    return monkeypatch


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])  # closed again when this returns: nothing listens


def test_openai_base_url_is_honoured_under_config_and_set(
    bag: Path, tmp_path: Path, env: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    env.setenv("OPENAI_API_KEY", KEY)
    with ChatServer() as by_env, ChatServer() as by_config, ChatServer() as by_set:
        env.setenv("OPENAI_BASE_URL", by_env.url)
        common = ["--vlm", "openai", "--every", "0.2s", "--set", "openai.model=loop"]
        rc, err = _annotate(capsys, str(bag), "--out", str(tmp_path / "a.jsonl"), *common)
        assert rc == 0, err
        assert by_env.count > 0 and by_env.requests[0].headers["authorization"] == f"Bearer {KEY}"
        host = by_env.url.split("/")[2]
        line = next(x for x in err.splitlines() if x.startswith("VLM endpoint:"))
        assert line == (
            f"VLM endpoint: {host} ({by_env.url}, from the environment variable "
            "OPENAI_BASE_URL); key: from OPENAI_API_KEY"
        )
        written = yaml.safe_load((tmp_path / "a.config.yaml").read_text())
        assert written["openai"]["base_url"] == by_env.url
        # --config beats the environment
        cfg = tmp_path / "mine.yaml"
        cfg.write_text(yaml.safe_dump({"openai": {"base_url": by_config.url}}))
        rc, err = _annotate(
            capsys, str(bag), "--out", str(tmp_path / "b.jsonl"), "--config", str(cfg), *common
        )
        assert rc == 0, err
        assert by_config.count > 0 and f"from --config {cfg}" in err
        # --set beats --config
        n_config = by_config.count
        rc, err = _annotate(
            capsys,
            str(bag),
            "--out",
            str(tmp_path / "c.jsonl"),
            "--config",
            str(cfg),
            *common,
            "--set",
            f"openai.base_url={by_set.url}",
        )
        assert rc == 0, err
        assert by_set.count > 0 and by_config.count == n_config
        assert "from --set openai.base_url" in err
        assert by_env.count == 3  # 3 frames on the 0.2 s grid, all in the first run


def test_a_closed_port_stops_at_the_first_request(
    bag: Path, tmp_path: Path, env: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    url = f"http://127.0.0.1:{_closed_port()}/v1"
    env.setenv("OPENAI_BASE_URL", url)
    t0 = time.perf_counter()
    rc, err = _annotate(capsys, str(bag), "--vlm", "openai", "--out", str(tmp_path / "a.jsonl"))
    elapsed = time.perf_counter() - t0
    assert rc == 2, err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"vilam-viz: error: {url}: connection refused: nothing listens at")
    assert "OPENAI_BASE_URL=URL" in last and "retry" not in err
    assert elapsed < 10  # one refused connection, not 5 tries a frame with backoff (58 s before)


def test_an_unresolvable_host_stops_at_the_first_request(
    bag: Path, tmp_path: Path, env: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    args = [str(bag), "--vlm", "openai", "--out", str(tmp_path / "a.jsonl")]
    rc, err = _annotate(capsys, *args, "--set", "openai.base_url=http://nonexistent.invalid/v1")
    assert rc == 2, err
    assert "VLM endpoint: nonexistent.invalid (" in err
    last = err.strip().splitlines()[-1]
    assert (
        "http://nonexistent.invalid/v1: the host name in nonexistent.invalid does not resolve"
        in (last)
    )
    assert "retry" not in err


@pytest.mark.parametrize("variable", ["OPENAI_API_KEY", "MY_VLM_KEY"])
def test_a_401_without_a_key_names_the_unset_variable(
    bag: Path,
    tmp_path: Path,
    env: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    variable: str,
) -> None:
    with ChatServer(default=Reply(status=401)) as srv:
        args = [str(bag), "--vlm", "openai", "--out", str(tmp_path / "a.jsonl")]
        rc, err = _annotate(
            capsys,
            *args,
            "--set",
            f"openai.base_url={srv.url}",
            "--set",
            f"openai.api_key_env={variable}",
        )
    assert rc == 2, err
    assert f"key: {variable} unset, none sent" in err  # said before the first request
    last = err.strip().splitlines()[-1]
    assert "HTTP 401" in last and f"{variable} is unset, so no key was sent" in last
    assert f"export {variable}=KEY" in last


def test_a_refused_connection_after_answers_is_retried(chat_server: ChatServer) -> None:
    """A server that answered and then goes away (restarting) is a transport failure of that
    request, retried, not the end of the run."""
    cfg = OpenAIConfig(base_url=chat_server.url, max_retries=2, backoff_s=0.0, timeout_s=2.0)
    client = ChatClient(cfg, api_key=KEY, sleep=lambda _s: None)
    chat_server.push(Reply(headers={"Connection": "close"}))  # no kept-alive socket after it
    assert client.complete([{"role": "user", "content": "hi"}]).requests == 1
    chat_server.stop()
    with pytest.raises(TransportFailure, match="connection error") as info:
        client.complete([{"role": "user", "content": "hi"}])
    assert info.value.requests == 3
    fresh = ChatClient(cfg, api_key=KEY, sleep=lambda _s: None)  # never answered: fatal
    with pytest.raises(VlmError, match="connection refused"):
        fresh.complete([{"role": "user", "content": "hi"}])
