"""Fuzz (issue 17): seeded mutations of a small bag written here (bit flips in record headers
and data, truncation, zeroed and duplicated chunks, huge length fields, data after the index,
empty images, corrupt ground truth, time going backwards), each through `inspect`,
`inspect --verify` and `replay --max-frames` in-process: exit 0, 1 or 2, never a traceback,
and a failed replay leaves what docs/reliability.md says."""

from __future__ import annotations

import random
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.cli.inproc import Result, run
from tests.recording import mutate as m
from tests.recording.synth import make_frames
from vilam_viz.recording import write_frames
from vilam_viz.replay.staging import FAILED_NAME, KEPT_ON_FAILURE, failed_dir, staging_dir


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("fuzz")
    frames = list(make_frames(30))
    return {
        "bag": write_frames(d / "base.bag", frames, chunk_bytes=20_000),
        "mcap": write_frames(d / "base.mcap", frames, "ros2-mcap"),
    }


Bytes = Callable[[bytes, random.Random], bytes]


def _header_flips(n: int) -> Bytes:
    def f(data: bytes, rng: random.Random) -> bytes:
        regions = m.header_regions(data)
        out = data
        for _ in range(n):
            lo, hi = rng.choice(regions)
            out = m.flip_bits(out, rng, 1, lo, hi)
        return out

    return f


def _data_flips(n: int) -> Bytes:
    return lambda data, rng: m.flip_bits(data, rng, n, len(data) // 10)


def _truncate(frac: float) -> Bytes:
    return lambda data, rng: data[: int(len(data) * frac)]


BYTE_CASES: dict[str, tuple[str, Bytes]] = {
    **{f"bag_header_flip_{i}": ("bag", _header_flips(1 + i % 3)) for i in range(6)},
    **{f"bag_data_flip_{i}": ("bag", _data_flips(4 + 8 * i)) for i in range(6)},
    **{f"bag_truncate_{f}": ("bag", _truncate(f / 100)) for f in (10, 50, 90, 99)},
    "bag_zero_first_chunk": ("bag", lambda d, r: m.zero_chunk(d, 0)),
    "bag_zero_middle_chunk": ("bag", lambda d, r: m.zero_chunk(d, 2)),
    "bag_duplicate_chunk": ("bag", lambda d, r: m.duplicate_chunk(d, 1)),
    "bag_huge_chunk_length": ("bag", lambda d, r: m.huge_length(d, 1)),
    "bag_huge_message_length": ("bag", lambda d, r: m.huge_message_length(d, 2)),
    "bag_chunk_after_index": ("bag", lambda d, r: m.append_chunk_after_index(d, 1)),
    "bag_chunk_size_field": ("bag", lambda d, r: m.chunk_size_field(d, 1)),
    "mcap_truncate_50": ("mcap", _truncate(0.5)),
    "mcap_data_flip": ("mcap", _data_flips(16)),
    "mcap_appended_bytes": ("mcap", lambda d, r: d + d[8:4000]),
}

MESSAGE_CASES: dict[str, Callable[[], m.Edit]] = {  # a fresh edit each time (they count messages)
    "empty_first_image": lambda: m.empty_image_at(0),
    "empty_image_mid_stream": lambda: m.empty_image_at(15),
    "gt_flipped_key_first": lambda: m.flip_gt_key_at(0, '"people"'),
    "gt_flipped_key_mid_stream": lambda: m.flip_gt_key_at(20, '"radius"'),
    "odom_5s_back": lambda: m.odom_back_in_time(18, 5.0),
    "odom_clock_5s_back": lambda: m.odom_clock_back(18, 5.0),
}

CASES = [*BYTE_CASES, *MESSAGE_CASES]


def _mutated(name: str, base: dict[str, Path], d: Path) -> Path:
    if name in MESSAGE_CASES:
        return m.rewrite_bag(base["bag"], d / f"{name}.bag", MESSAGE_CASES[name]())
    kind, fn = BYTE_CASES[name]
    rng = random.Random(f"issue17-{name}")  # seeded per case: a failure replays exactly
    path = d / f"{name}.{kind}"
    path.write_bytes(fn(base[kind].read_bytes(), rng))
    return path


def _one_line_error(r: Result, path: Path) -> None:
    if r.rc == 2:
        lines = [ln for ln in r.err.splitlines() if ln.startswith("vilam-viz: error:")]
        assert len(lines) == 1, r.err
        assert str(path) in lines[0] or path.name in lines[0], lines[0]
    assert "Traceback" not in r.err + r.out


def test_the_mutations_are_many_and_distinct(base: dict[str, Path], tmp_path: Path) -> None:
    assert len(CASES) >= 30
    digests = {_mutated(n, base, tmp_path).read_bytes() for n in CASES}
    assert len(digests) == len(CASES)


@pytest.mark.parametrize("name", CASES)
def test_mutated_bag_never_gives_a_traceback(
    name: str, base: dict[str, Path], tmp_path: Path
) -> None:
    path = _mutated(name, base, tmp_path)
    r = run("inspect", str(path))
    assert r.rc in (0, 2), r
    _one_line_error(r, path)
    r = run("inspect", str(path), "--verify")
    assert r.rc in (0, 1, 2), r
    _one_line_error(r, path)
    out = tmp_path / "run"
    args = ("--max-frames", "6", "--set", "methods.run=[dwa_lidar]", "--vlm", "none")
    r = run("replay", str(path), "--out", str(out), *args)
    assert r.rc in (0, 2), r
    _one_line_error(r, path)
    check_run_folder(out, r)


def check_run_folder(out: Path, r: Result) -> None:
    """What a replay leaves (docs/reliability.md): a complete run in `out`, or no `out` and at
    most `out.failed/` with the partial .rrd, the config and FAILED.txt."""
    assert not staging_dir(out).exists()
    if r.rc == 0:
        assert "replay complete" in r.out, r.out
        for name in ("config.yaml", "metrics.json", "replay.rrd", "frames.jsonl"):
            assert (out / name).is_file(), name
        assert not any(p.name.endswith(".tmp") for p in out.rglob("*"))
        assert not failed_dir(out).exists()
    else:
        assert not out.exists()
        failed = failed_dir(out)
        if failed.exists():
            assert {p.name for p in failed.iterdir()} <= set(KEPT_ON_FAILURE)
            assert (failed / FAILED_NAME).is_file()


@pytest.mark.parametrize("name", ["bag_chunk_size_field", "odom_clock_5s_back"])
def test_inspect_no_longer_calls_these_fine(
    name: str, base: dict[str, Path], tmp_path: Path
) -> None:
    """Issue 27: a chunk size field of 0xFFFFFFFF and odometry whose clock jumps 5 s back
    (header stamp and log time) were "problems: none found"; now each is named, with the
    file, the topic(s) and where."""
    path = _mutated(name, base, tmp_path)
    for extra in ((), ("--verify",)):
        r = run("inspect", str(path), *extra)
        # --verify fails on the damaged chunk; the clock jump is a problem of the content, the
        # messages all read and decode (verify: OK), and it is listed under problems:
        assert r.rc == (1 if extra and name.startswith("bag") else 0), r
        assert "problems: none found" not in r.out and "Traceback" not in r.err + r.out
        problems = r.out.split("\nproblems:\n", 1)[1].split("\nnotes:", 1)[0]
        want = "uncompressed but holds" if name.startswith("bag") else "log time goes back 4.90 s"
        (line,) = [ln for ln in problems.splitlines() if want in ln]
        assert line.strip().startswith(f"{path.name}: "), line
        assert m.ODOM_TOPIC in line if name.startswith("odom") else m.IMAGE_TOPIC in line
