"""Config layering, overrides and the one-line errors the CLI shows for bad configs."""

from __future__ import annotations

from pathlib import Path

import pytest

from vilam_viz.camera import CameraConfig
from vilam_viz.config import StrictModel, dump_config, load_config, parse_overrides, read_yaml
from vilam_viz.errors import ConfigError


class Inner(StrictModel):
    a: int = 1
    b: float = 2.0


class Outer(StrictModel):
    name: str = "x"
    inner: Inner = Inner()


def test_layers_and_overrides(tmp_path: Path) -> None:
    preset = tmp_path / "preset.yaml"
    preset.write_text("name: preset\ninner: {a: 5}\n")
    user = tmp_path / "user.yaml"
    user.write_text("inner: {b: 7.5}\n")
    cfg = load_config(Outer, user, ["inner.a=9"], preset=preset)
    assert cfg.name == "preset" and cfg.inner.a == 9 and cfg.inner.b == 7.5


def test_parse_overrides_yaml_values() -> None:
    assert parse_overrides(["x.y=0.8", "x.z=[1, 2]", "w=true"]) == {
        "x": {"y": 0.8, "z": [1, 2]},
        "w": True,
    }
    with pytest.raises(ConfigError, match=r"expected KEY\.PATH=VALUE"):
        parse_overrides(["novalue"])


def test_unknown_key_names_key_and_file(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("inner: {c: 1}\n")
    with pytest.raises(ConfigError) as err:
        load_config(Outer, f)
    assert str(f) in str(err.value) and "inner.c" in str(err.value)


def test_wrong_type_names_key_and_value() -> None:
    with pytest.raises(ConfigError, match=r"--set inner.a=abc: inner.a: .*'abc'"):
        load_config(Outer, None, ["inner.a=abc"])


def test_bad_yaml_and_missing_file(tmp_path: Path) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text("a: [1\n")
    with pytest.raises(ConfigError, match="invalid YAML at line"):
        read_yaml(f)
    with pytest.raises(ConfigError, match="cannot read config"):
        read_yaml(tmp_path / "missing.yaml")


def test_dump_roundtrip(tmp_path: Path) -> None:
    cfg = load_config(CameraConfig, None, ["pitch=0.2"])
    out = tmp_path / "run" / "config.yaml"
    dump_config(cfg, out)
    assert load_config(CameraConfig, out) == cfg
    assert not list(out.parent.glob(".*tmp"))


def test_cli_config_errors_exit_2(cli, tmp_path: Path) -> None:
    r = cli("config", "--set", "bogus=1")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == ["vilam-viz: error: --set bogus=1: unknown key 'bogus'"]
    assert "Traceback" not in r.stderr
    r = cli("config", "--set", "pitch=0.3")
    assert r.returncode == 0 and "pitch: 0.3" in r.stdout


def test_atomic_writes_get_normal_permissions(tmp_path: Path) -> None:
    import os
    import stat

    from vilam_viz.config import atomic_write_bytes, atomic_write_text

    umask = os.umask(0)
    os.umask(umask)
    for path, write in (
        (tmp_path / "a.txt", atomic_write_text),
        (tmp_path / "b.bin", atomic_write_bytes),
    ):
        write(path, "x" if path.suffix == ".txt" else b"x")  # type: ignore[operator]
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.bin"]  # no temp files left
