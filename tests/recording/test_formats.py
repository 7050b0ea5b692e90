"""The format registry: every written recording goes to the one format that claims it, and a format
added as one module plus one registry entry is opened, inspected and salvage-refused like the
built-in ones."""

from __future__ import annotations

import gzip
import shutil
import tempfile
from pathlib import Path

import pytest

import vilam_viz.recording.formats as formats
from tests.recording.synth import make_frames
from vilam_viz.errors import RecordingError
from vilam_viz.recording import open_recording, write_frames
from vilam_viz.recording.formats.base import RecordingFormat, Source, sniff
from vilam_viz.recording.formats.ros1 import Ros1Source
from vilam_viz.recording.formats.ros1 import structure_problems as ros1_walk
from vilam_viz.recording.report import inspect_recording
from vilam_viz.recording.salvage import salvage

GZIP_MAGIC = b"\x1f\x8b"


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("formats")
    frames = list(make_frames(40, size=(48, 64)))
    return {
        "ros1": write_frames(d / "run.bag", frames),
        "rosbag2": write_frames(d / "run.mcap", frames, "ros2-mcap"),
        "rosbag2-sqlite": write_frames(d / "run.db3", frames, "ros2-sqlite3"),
    }


@pytest.mark.parametrize(
    ("name", "fmt"), [("ros1", "ros1"), ("rosbag2", "rosbag2"), ("rosbag2-sqlite", "rosbag2")]
)
def test_each_recording_is_claimed_by_exactly_its_format(
    written: dict[str, Path], name: str, fmt: str
) -> None:
    path = written[name]
    head = b"" if path.is_dir() else sniff(path)
    assert [f.name for f in formats.REGISTRY if f.claims(path, head)] == [fmt]


def test_an_mcap_named_bag_is_the_mcap_formats(written: dict[str, Path], tmp_path: Path) -> None:
    """Claims do not overlap: the .bag suffix alone does not make an MCAP a ROS 1 bag."""
    src = written["rosbag2"]
    mcap = src if src.is_file() else next(src.glob("*.mcap"))
    named = tmp_path / "odd.bag"
    shutil.copy(mcap, named)
    assert [f.name for f in formats.REGISTRY if f.claims(named, sniff(named))] == ["mcap"]


def test_a_sqlite_file_named_bag_is_refused_as_no_ros1_bag(
    written: dict[str, Path], tmp_path: Path
) -> None:
    src = written["rosbag2-sqlite"]
    db3 = src if src.is_file() else next(src.glob("*.db3"))
    named = tmp_path / "odd.bag"
    shutil.copy(db3, named)
    assert [f.name for f in formats.REGISTRY if f.claims(named, sniff(named))] == ["ros1"]
    with pytest.raises(RecordingError, match=r"odd\.bag: not a ROS 1 bag"):
        open_recording(named)


# -- a format added the documented way: one module (here, these lines) and one registry entry --


class _GzipBagSource(Ros1Source):
    """A gzip-compressed ROS 1 bag, read through a decompressed copy removed on close."""

    def __init__(self, path: Path) -> None:
        self._tmp = Path(tempfile.mkdtemp(prefix="vilam-gz-"))
        copy = self._tmp / path.with_suffix("").name
        with gzip.open(path, "rb") as src, copy.open("wb") as dst:
            shutil.copyfileobj(src, dst)
        super().__init__([copy], path, "ros1 bag (gzip)")
        self.paths = [copy]

    def close(self) -> None:
        try:
            super().close()
        finally:
            shutil.rmtree(self._tmp, ignore_errors=True)


def _gz_claims(path: Path, head: bytes) -> bool:
    return path.is_file() and path.name.endswith(".bag.gz") and head.startswith(GZIP_MAGIC)


def _gz_open(path: Path) -> Source:
    return _GzipBagSource(path)


GZIP_FORMAT = RecordingFormat("ros1-gzip", _gz_claims, _gz_open, ros1_walk)


def test_a_format_added_to_the_registry_is_read_inspected_and_refused_like_the_others(
    written: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    gz = tmp_path / "run.bag.gz"
    with written["ros1"].open("rb") as src, gzip.open(gz, "wb") as dst:
        shutil.copyfileobj(src, dst)
    with pytest.raises(RecordingError, match="unrecognised recording format"):
        open_recording(gz)

    monkeypatch.setattr(formats, "REGISTRY", (*formats.REGISTRY, GZIP_FORMAT))
    with open_recording(written["ros1"]) as plain, open_recording(gz) as packed:
        assert packed.info.format == "ros1 bag (gzip)"
        want = [(f.stamp_ns, f.pose) for f in plain.frames()]
        assert [(f.stamp_ns, f.pose) for f in packed.frames()] == want
        assert len(want) == 40
        report = inspect_recording(packed, do_verify=True)
        assert report.verify_ok, report.problems
        copy = packed.source.paths[0]
    assert not copy.exists()  # the decompressed copy goes with the recording
    with pytest.raises(RecordingError, match="salvage works on ROS 1 bags and MCAP files only"):
        salvage(gz, tmp_path / "out.bag")


def test_the_empty_store_answers_what_the_stock_ros1_store_would() -> None:
    """`StockTypes` answers `builtin_interfaces` Time and Duration from rosbags' empty store
    without making the Noetic store: the definitions are the same as the Noetic store's, and any
    other name (or listing them all) makes the stock store and answers from it."""
    from rosbags.typesys import Stores, get_typestore

    from vilam_viz.recording.formats.typestores import StockTypes, default_typestore

    stock = default_typestore(True).fielddefs
    empty = get_typestore(Stores.EMPTY).fielddefs
    assert set(empty) == {"builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration"}
    assert all(empty[name] == stock[name] for name in empty)
    lazy = StockTypes(True).fielddefs
    assert lazy["builtin_interfaces/msg/Time"] == stock["builtin_interfaces/msg/Time"]
    assert (
        "std_msgs/msg/Header" in lazy
        and lazy["std_msgs/msg/Header"] == stock["std_msgs/msg/Header"]
    )
    assert dict(lazy) == stock and "tf2_msgs/msg/TFMessage" in lazy


_OPEN_SAMPLE = """
import sys
from vilam_viz.recording.sources import open_source
src = open_source(sys.argv[1])
print(len(src.topics), "rosbags.typesys.stores.ros1_noetic" in sys.modules)
"""


def test_a_bag_with_complete_definitions_opens_without_the_stock_store() -> None:
    """The sample bag (its definitions complete, its headers' `time` a base type) opens in a fresh
    interpreter without importing rosbags' Noetic store module."""
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[2]
    bag = root / "recordings" / "sample" / "scenario2_seed0.bag"
    proc = subprocess.run(
        [sys.executable, "-c", _OPEN_SAMPLE, str(bag)],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    topics, noetic = proc.stdout.split()
    assert int(topics) >= 5 and noetic == "False"
