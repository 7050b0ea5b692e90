"""Behaviour is unchanged: demo, a short replay and a small evaluation equal the committed records.

After a deliberate change of behaviour (defaults, sample models) regenerate them with
`.venv/bin/python -m tests.expectations.capture --write` and commit the diff with the change.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.expectations.capture import (
    CliSession,
    capture_demo,
    capture_evaluate,
    capture_replay,
    differences,
    load_expected,
)

HOW = "regenerate deliberately: .venv/bin/python -m tests.expectations.capture --write"

# the captures share one interpreter (`cli`): one xdist worker runs them, so it starts once
CAPTURES = pytest.mark.xdist_group("expectations_cli")


@pytest.fixture(scope="module")
def cli() -> Iterator[CliSession]:
    """One fresh interpreter of their own for the module's `vilam-viz` commands, run one after
    another (`capture.CliSession`: the environment of a `python -m vilam_viz` subprocess each,
    the imports paid once instead of once per capture)."""
    session = CliSession()
    yield session
    session.close()


def _check(name: str, got: dict) -> None:
    diff = differences(load_expected(name), got)
    assert not diff, f"{name} changed ({HOW}):\n" + "\n".join(diff)


@CAPTURES
def test_replay_per_frame_records_unchanged(tmp_path: Path, cli: CliSession) -> None:
    _check("replay", capture_replay(tmp_path, cli))


@CAPTURES
@pytest.mark.slow
def test_demo_metrics_unchanged(tmp_path: Path, cli: CliSession) -> None:
    _check("demo", capture_demo(tmp_path, cli))


@CAPTURES
@pytest.mark.slow
def test_small_evaluation_unchanged(tmp_path: Path, cli: CliSession) -> None:
    _check("evaluate", capture_evaluate(tmp_path, cli))


def test_comparison_sees_a_changed_choice() -> None:
    """The comparison is not blind: a different candidate or a moved metric is reported."""
    exp = load_expected("replay")
    frames = [dict(f) for f in exp["frames"]]
    f0 = {**frames[0], "methods": dict(frames[0]["methods"])}
    m = next(k for k, v in f0["methods"].items() if v is not None)
    f0["methods"][m] = {**f0["methods"][m], "chosen": f0["methods"][m]["chosen"] + 1}
    metric = next(iter(f0["metrics"]))
    f0["metrics"] = {**f0["metrics"], metric: (f0["metrics"][metric] or 0.0) + 1e-3}
    diff = differences(exp, {**exp, "frames": [f0, *frames[1:]]})
    was, now = exp["frames"][0]["methods"][m]["chosen"], f0["methods"][m]["chosen"]
    assert any(d.endswith(f"/chosen: {was} != {now}") for d in diff)
    assert any(f"/metrics/{metric}" in d for d in diff)
