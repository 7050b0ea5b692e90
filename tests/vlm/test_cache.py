"""The append-only JSONL annotation cache and the held-annotation lookup."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from vilam_viz.errors import VlmError
from vilam_viz.vlm.cache import Annotation, AnnotationCache, AnnotationKey, AnnotationStore
from vilam_viz.vlm.frontiers import FrontierScores


def _ok(t: int, rid: str = "r", model: str = "m", p: float = 0.5) -> Annotation:
    return Annotation(rid, t, "v1", model, "openai", True, FrontierScores(p, p, p), "why")


def _fail(t: int, kind: str = "malformed", attempt: int = 1) -> Annotation:
    return Annotation(
        "r",
        t,
        "v1",
        "m",
        "openai",
        False,
        error_kind=kind,
        error="bad",
        text="nonsense\nline",
        attempt=attempt,
    )


def test_lines_round_trip_and_index(tmp_path: Path) -> None:
    path = tmp_path / "a.jsonl"
    with AnnotationCache(path) as c:
        c.append(_ok(10, p=0.25))
        c.append(_fail(20))
        c.append(_fail(30, kind="transport"))
    lines = path.read_bytes().split(b"\n")
    assert lines[-1] == b"" and len(lines) == 4  # three complete lines
    recs = [json.loads(x) for x in lines[:-1]]
    assert recs[0]["scores"] == {"left": 0.25, "center": 0.25, "right": 0.25}
    assert recs[1]["text"] == "nonsense\nline" and recs[1]["ok"] is False
    with AnnotationCache(path) as c:
        assert c.records == 3
        got = c.get(AnnotationKey("r", 10, "v1", "m"))
        assert got is not None and replace(got, created=0) == replace(_ok(10, p=0.25), created=0)
        assert c.failures(AnnotationKey("r", 20, "v1", "m")) == 1
        assert (
            c.failures(AnnotationKey("r", 30, "v1", "m")) == 0
        )  # transport: not the frame's fault


def test_truncated_last_line_is_ignored_by_readers_and_cut_by_the_writer(tmp_path: Path) -> None:
    path = tmp_path / "a.jsonl"
    with AnnotationCache(path) as c:
        c.append(_ok(10))
        c.append(_ok(20))
    whole = path.read_bytes()
    path.write_bytes(whole + _ok(30).to_line()[:25])  # a run killed mid-write
    store = AnnotationStore.load(path)
    assert [a.stamp_ns for a in store.annotations("r")] == [10, 20]
    assert path.read_bytes().endswith(_ok(30).to_line()[:25])  # readers do not modify
    with AnnotationCache(path) as c:
        assert c.repaired_tail and c.records == 2
        c.append(_ok(30))
    assert AnnotationStore.load(path).lookup("r", 30).annotation.stamp_ns == 30  # type: ignore[union-attr]
    assert all(json.loads(x) for x in path.read_bytes().splitlines())


def test_only_one_writer_at_a_time(tmp_path: Path) -> None:
    with AnnotationCache(tmp_path / "a.jsonl"), pytest.raises(VlmError, match="another annotate"):
        AnnotationCache(tmp_path / "a.jsonl")


def test_lookup_holds_the_last_annotation_with_its_age(tmp_path: Path) -> None:
    path = tmp_path / "a.jsonl"
    with AnnotationCache(path) as c:
        for t in (100, 350, 600):
            c.append(_ok(t, p=t / 1000))
        c.append(_fail(850))
    store = AnnotationStore.load(path)
    assert store.lookup("r", 99) is None
    held = store.lookup("r", 400)
    assert held is not None and held.annotation.stamp_ns == 350 and held.age_ns == 50
    held = store.lookup("r", 600)
    assert held is not None and held.age_ns == 0
    held = store.lookup("r", 2_000_000_600)  # failures are never held: 600 stays held, 2 s old
    assert held is not None and held.annotation.stamp_ns == 600
    assert held.age_s == pytest.approx(2.0) and held.is_stale(1.0) and not held.is_stale(3.0)
    assert store.lookup("other", 400) is None


def test_lookup_asks_to_choose_between_sources(tmp_path: Path) -> None:
    path = tmp_path / "a.jsonl"
    with AnnotationCache(path) as c:
        c.append(_ok(100, model="gpt-4o", p=0.1))
        c.append(_ok(100, model="oracle-gt-v1", p=0.9))
    store = AnnotationStore.load(path)
    with pytest.raises(VlmError, match="several sources"):
        store.lookup("r", 100)
    held = store.lookup("r", 100, model="oracle-gt-v1")
    assert held is not None and held.annotation.scores == FrontierScores(0.9, 0.9, 0.9)


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(VlmError, match="no such annotation file"):
        AnnotationStore.load(tmp_path / "nope.jsonl")


def test_a_foreign_line_in_the_middle_is_skipped(tmp_path: Path) -> None:
    path = tmp_path / "a.jsonl"
    path.write_bytes(
        _ok(10).to_line() + b"not json at all\n" + b'{"schema": 1}\n' + _ok(20).to_line()
    )
    with AnnotationCache(path) as c:
        assert c.bad_lines == 2 and c.n_ok == 2 and not c.repaired_tail
