"""The shared geometry: named sizes, frame transforms, map resizing; and the atomic writers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vilam_viz.config import atomic_folder, atomic_write_files
from vilam_viz.geometry import (
    Size,
    fit_long_side,
    resize_map,
    rotate_to_robot,
    to_robot_frame,
    to_world_frame,
)


def test_size_is_given_by_name_and_knows_both_orders() -> None:
    s = Size.of(np.zeros((48, 64)))
    assert (s.width, s.height) == (64, 48) and s.hw == (48, 64) and s.wh == (64, 48)
    with pytest.raises(TypeError):
        Size(64, 48)  # type: ignore[misc]  # positional (w, h) vs (h, w) is exactly the confusion


def test_fit_long_side_keeps_the_aspect() -> None:
    assert fit_long_side(Size(width=640, height=480), 48) == Size(width=48, height=36)
    assert fit_long_side(Size(width=4, height=4), 48) == Size(width=48, height=48)
    assert fit_long_side(Size(width=1000, height=1), 10, minimum=2) == Size(width=10, height=2)


def test_frame_transforms_are_inverse_and_follow_rep103() -> None:
    pose = (2.0, -1.0, np.pi / 2)  # at (2, -1), facing +y
    ahead_left = np.array([[1.0, 0.5]])  # 1 m ahead, 0.5 m to the left
    world = to_world_frame(ahead_left, pose)
    np.testing.assert_allclose(world, [[1.5, 0.0]], atol=1e-12)
    np.testing.assert_allclose(to_robot_frame(world, pose), ahead_left, atol=1e-12)
    # a velocity along +y is straight ahead for a robot facing +y
    v = rotate_to_robot(np.array([0.0, 1.0]), np.pi / 2)
    np.testing.assert_allclose(v, [1.0, 0.0], atol=1e-12)


def test_resize_map_area_when_shrinking_bilinear_when_growing() -> None:
    a = np.zeros((4, 4), np.float32)
    a[:2, :2] = 1.0
    small = resize_map(a, Size(width=2, height=2))
    np.testing.assert_allclose(small, [[1.0, 0.0], [0.0, 0.0]])  # area: block means
    big = resize_map(a, Size(width=8, height=8), method="linear")
    assert big.shape == (8, 8) and big.dtype == np.float32 and 0.0 < big[3, 3] < 1.0
    same = resize_map(a, Size(width=4, height=4), dtype=np.float64)
    assert same.dtype == np.float64 and np.array_equal(same, a)
    with pytest.raises(ValueError, match="2-D"):
        resize_map(np.zeros((2, 2, 3)), Size(width=4, height=4))


def test_atomic_write_files_renames_all_or_none(tmp_path: Path) -> None:
    folder = tmp_path / "ckpt"
    atomic_write_files(folder, {"a.bin": b"1", "b.txt": b"2"})
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == {"a.bin": b"1", "b.txt": b"2"}

    (folder / "sub").write_text("a file where a folder would go")
    with pytest.raises(OSError):
        atomic_write_files(folder, {"a.bin": b"new", "sub/b.txt": b"x"})
    # the failed write renamed nothing: the old files stand, no temporary file is left
    names = {p.name: p.read_bytes() for p in folder.iterdir() if p.name != "sub"}
    assert names == {"a.bin": b"1", "b.txt": b"2"}


def test_atomic_folder_replaces_the_folder_whole_or_not_at_all(tmp_path: Path) -> None:
    dest = tmp_path / "export"
    with atomic_folder(dest) as tmp:
        (tmp / "a.txt").write_text("1")
    (dest / "kept-by-nobody.txt").write_text("x")
    with atomic_folder(dest) as tmp:
        (tmp / "b.txt").write_text("2")
    assert sorted(p.name for p in dest.iterdir()) == ["b.txt"]  # the old folder is gone whole

    with pytest.raises(RuntimeError), atomic_folder(dest) as tmp:
        (tmp / "c.txt").write_text("3")
        raise RuntimeError("a writer failed half way")
    # the failed write left the previous folder as it was and no temporary folder beside it
    assert sorted(p.name for p in dest.iterdir()) == ["b.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["export"]


def test_clip_polygon_keeps_the_part_of_a_half_space() -> None:
    """A unit square cut at x >= 0.25 is the rectangle from 0.25 to 1; all in: unchanged; all
    out: empty with the vertices' dimension; a 3-D face cut at z >= 0.5 along its edge."""
    from vilam_viz.geometry import clip_polygon

    sq = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    cut = clip_polygon(sq, sq[:, 0], 0.25)
    np.testing.assert_allclose(cut, [[0.25, 0.0], [1.0, 0.0], [1.0, 1.0], [0.25, 1.0]])
    np.testing.assert_array_equal(clip_polygon(sq, sq[:, 0], -1.0), sq)
    assert clip_polygon(sq, sq[:, 0], 2.0).shape == (0, 2)
    diag = clip_polygon(sq, sq @ np.array([1.0, 1.0]) - 1.5, 0.0)  # x + y >= 1.5: a triangle
    np.testing.assert_allclose(diag, [[1.0, 0.5], [1.0, 1.0], [0.5, 1.0]])
    face = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]])
    near = clip_polygon(face, face[:, 2], 0.5)
    assert near.shape == (4, 3) and np.all(near[:, 2] >= 0.5)
