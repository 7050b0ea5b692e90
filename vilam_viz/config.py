"""Typed configs over YAML presets (strict pydantic models, `--set a.b=value` overrides, resolved
dumps), config paths (`resolve_path`), and the one home of atomic file writes."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from vilam_viz.errors import ConfigError

CONFIGS_DIR = Path(__file__).resolve().parent.parent / "configs"
PROJECT_ROOT = CONFIGS_DIR.parent

M = TypeVar("M", bound=BaseModel)


class StrictModel(BaseModel):
    """Base of every config section: unknown keys are errors, values are validated on assignment."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False)


# PyYAML's safe loader in C (libyaml) where the wheel has it: the same documents as the pure-Python
# one, ten times faster (every preset and config file here; 0.19 s -> 0.02 s for all 25 of them).
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def safe_load(text: str) -> Any:
    """`yaml.safe_load` of `text` with the C loader where the wheel has it (the same documents)."""
    return yaml.load(text, Loader=_SAFE_LOADER)


def read_yaml(path: Path) -> dict[str, Any]:
    """Read a YAML mapping, translating I/O and syntax errors into a one-line ConfigError."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{path}: cannot read config ({err.strerror or err})") from err
    try:
        data = safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}: invalid YAML{where}") from err
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


def deep_merge(base: Mapping[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    """`base` with `update` layered over it: nested mappings merged key by key, any other value
    replaced (the inputs are not changed)."""
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def parse_overrides(sets: Sequence[str]) -> dict[str, Any]:
    """Turn `["planner.v_max=0.8", "vlm.model=gpt-4o"]` into a nested dict; values parse as YAML."""
    tree: dict[str, Any] = {}
    for item in sets:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise ConfigError(f"--set {item!r}: expected KEY.PATH=VALUE")
        try:
            value = safe_load(raw) if raw.strip() else ""
        except yaml.YAMLError as err:
            raise ConfigError(f"--set {item!r}: value is not valid YAML") from err
        node = tree
        parts = key.split(".")
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"--set {item!r}: {part!r} is set both as a value and a section")
            node = child
        node[parts[-1]] = value
    return tree


def _format_validation(err: ValidationError, source: str) -> str:
    first = err.errors()[0]
    loc = ".".join(str(p) for p in first["loc"]) or "<root>"
    kind = first["type"]
    if kind == "extra_forbidden":
        return f"{source}: unknown key {loc!r}"
    got = first.get("input")
    got_txt = "" if isinstance(got, dict) else f" (got {got!r})"
    more = f" (+{len(err.errors()) - 1} more)" if len(err.errors()) > 1 else ""
    return f"{source}: {loc}: {first['msg']}{got_txt}{more}"


def validate_config(cls: type[M], data: Mapping[str, Any], source: str) -> M:
    """Validate a mapping against a config model, raising a one-line ConfigError naming the key."""
    try:
        return cls.model_validate(dict(data))
    except ValidationError as err:
        raise ConfigError(_format_validation(err, source)) from err


def load_config(
    cls: type[M],
    config: Path | None = None,
    sets: Sequence[str] = (),
    preset: Path | None = None,
) -> M:
    """Build a config: model defaults < `preset` < `config` file < `--set` overrides."""
    # Errors name the file (or `--set`) that introduced the bad key, so each layer is validated as
    # it is merged in; the last layer's config is the result (the merged data validated once more
    # gave the same config, and read the planner presets the methods name again).
    data: dict[str, Any] = {}
    cfg: M | None = None
    for layer in (preset, config):
        if layer is None:
            continue
        data = deep_merge(data, read_yaml(layer))
        cfg = validate_config(cls, data, str(layer))
    if sets:
        data = deep_merge(data, parse_overrides(sets))
        cfg = validate_config(cls, data, "--set " + " ".join(sets))
    return cfg if cfg is not None else validate_config(cls, data, "<defaults>")


def resolve_path(path: Path | None) -> Path | None:
    """A config path as given when it exists (or is absolute), else under the project root."""
    if path is None:
        return None
    p = Path(path).expanduser()
    if p.is_absolute() or p.exists():
        return p
    alt = PROJECT_ROOT / p
    return alt if alt.exists() else p


def layer_entries(data: Any, key: str, defaults: Mapping[str, Any]) -> Any:
    """Layer a partially given dict-valued field (`--set a.b.c=X`) over its defaults, per entry."""
    if not isinstance(data, Mapping) or key not in data or not isinstance(data[key], Mapping):
        return data

    def dump(value: Any) -> Any:
        return value.model_dump(mode="json") if isinstance(value, BaseModel) else value

    merged = {k: dump(v) for k, v in defaults.items()}
    for name, entry in data[key].items():
        entry = dump(entry)
        if isinstance(entry, Mapping) and isinstance(merged.get(name), dict):
            merged[name] = deep_merge(merged[name], entry)
        else:
            merged[name] = entry
    return {**data, key: merged}


def default_file_mode() -> int:
    """0o666 minus the umask: what `open()` would give (mkstemp's files are 0o600)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextmanager
def atomic_target(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success give it normal permissions and rename it."""
    # The one mechanism every writer of finished files uses, so a crash never leaves a partial file
    # under the final name and nothing already there is lost.
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, default_file_mode())  # mkstemp makes 0600; give the file what open() would
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


@contextmanager
def atomic_folder(path: Path) -> Iterator[Path]:
    """Yield an empty temporary folder beside `path`; on success it replaces `path` whole."""
    # The folder appears complete or not at all; the old one is moved aside before the rename
    # and removed after it, and a failure leaves the old one as it was.
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    old = path.with_name(f".{path.name}.old")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        yield tmp
        shutil.rmtree(old, ignore_errors=True)
        if path.exists():
            os.replace(path, old)
        os.replace(tmp, path)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def atomic_write_text(path: Path, text: str) -> None:
    """Write a text file under a temporary name in the same folder and rename it into place."""
    with atomic_target(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write a binary file under a temporary name in the same folder and rename it into place."""
    with atomic_target(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_files(folder: Path, files: Mapping[str, bytes]) -> None:
    """Write several files of `folder` atomically: all are written before any is renamed."""
    with ExitStack() as stack:
        for name, payload in files.items():
            stack.enter_context(atomic_target(Path(folder) / name)).write_bytes(payload)


def dump_config(cfg: BaseModel, path: Path) -> None:
    """Write the fully resolved config next to a run's outputs (atomically)."""
    atomic_write_text(path, yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False))
