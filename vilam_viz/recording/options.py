"""One recording config for every command that reads bags: the same `recording:` section and
`--config`/`--set` spelling."""

# One recording config for every command that reads bags: the same `recording:` section, the same
# `--config configs/recording/X.yaml` and `--set recording.KEY=VALUE` spelling everywhere.
#
# A recording YAML is either nested (`recording: {topics: …}`, as in configs/recording/) or flat
# (its keys are RecordingConfig's); both are read as the `recording` section. `--set recording=FILE`
# layers such a file over the command's own config, so a model preset and a recording config can be
# given together. A `--set topics.image=…` (the section name forgotten) is refused with a hint.

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, Field

from vilam_viz.config import (
    CONFIGS_DIR,
    StrictModel,
    deep_merge,
    parse_overrides,
    read_yaml,
    validate_config,
)
from vilam_viz.errors import ConfigError
from vilam_viz.recording.config import RecordingConfig

M = TypeVar("M", bound=BaseModel)

RECORDING_PRESET = CONFIGS_DIR / "recording" / "default.yaml"
RECORDING_KEYS = frozenset(RecordingConfig.model_fields)


class RecordingRoot(StrictModel):
    """The config of commands that only read recordings (`inspect`, `config recording`)."""

    recording: RecordingConfig = Field(default_factory=RecordingConfig)


def is_recording_file(data: Mapping[str, Any]) -> bool:
    """A flat recording YAML: every key is a RecordingConfig key."""
    return bool(data) and set(data) <= RECORDING_KEYS


def read_layer(path: Path) -> dict[str, Any]:
    """A config file as a layer; a flat recording YAML is nested under `recording`."""
    data = read_yaml(path)
    return {"recording": data} if is_recording_file(data) else data


def recording_file(path: Path) -> dict[str, Any]:
    """The recording section of a recording YAML (nested or flat)."""
    data = read_yaml(path)
    if is_recording_file(data):
        return data
    if set(data) == {"recording"} and isinstance(data["recording"], Mapping):
        return dict(data["recording"])
    raise ConfigError(
        f"{path}: not a recording config (expected a `recording:` section, as in "
        f"configs/recording/default.yaml; found keys {sorted(data)})"
    )


def check_sets(sets: Sequence[str], own_keys: Sequence[str] = ()) -> None:
    """Refuse `--set topics.image=…` and the like with the spelling that works."""
    for item in sets:
        key = item.partition("=")[0].strip()
        head = key.split(".")[0]
        if head in RECORDING_KEYS and head not in own_keys:
            raise ConfigError(
                f"--set {item!r}: unknown key {head!r}; recording keys are spelled "
                f"recording.{key}=… for every command that reads bags "
                "(`vilam-viz config recording` lists them)"
            )


def _split_file_sets(sets: Sequence[str]) -> tuple[list[Path], list[str]]:
    files, rest = [], []
    for item in sets:
        key, sep, value = item.partition("=")
        if sep and key.strip() == "recording" and value.strip():
            files.append(Path(value.strip()))
        else:
            rest.append(item)
    return files, rest


def load_with_recording(
    cls: type[M],
    config: Path | None,
    sets: Sequence[str],
    preset: Path | None = None,
    environment: tuple[Mapping[str, Any], str] | None = None,
) -> M:
    """`load_config` for a root model with a `recording` field: defaults < preset <
    `environment` (a layer and its name, e.g. from OPENAI_BASE_URL) < --config (a flat recording
    YAML nested) < `--set recording=FILE` < the other `--set` items."""
    check_sets(sets, list(cls.model_fields))
    files, rest = _split_file_sets(sets)
    data: dict[str, Any] = {}
    layers: list[tuple[dict[str, Any], str]] = []
    if preset is not None and preset.exists():
        layers.append((read_layer(preset), str(preset)))
    if environment is not None and environment[0]:
        layers.append((dict(environment[0]), environment[1]))
    if config is not None:
        layers.append((read_layer(config), str(config)))
    layers += [({"recording": recording_file(f)}, str(f)) for f in files]
    for layer, source in layers:
        validate_config(cls, deep_merge(data, layer), source)
        data = deep_merge(data, layer)
    if rest:
        over = parse_overrides(rest)
        validate_config(cls, deep_merge(data, over), "--set " + " ".join(rest))
        data = deep_merge(data, over)
    return validate_config(cls, data, str(config or preset or "<defaults>"))


def take_recording(
    config: Path | None, sets: Sequence[str], base: RecordingConfig | None = None
) -> tuple[RecordingConfig, Path | None, list[str]]:
    """For commands whose own config has no recording section (pretrain, distill): the
    recording config from a recording --config file, `--set recording=FILE` and
    `--set recording.…`; returns it with the --config and --set items left for the command."""
    files, rest = _split_file_sets(sets)
    rec_sets = [s for s in rest if s.partition("=")[0].strip().startswith("recording.")]
    rest = [s for s in rest if s not in rec_sets]
    check_sets(rest)
    data: dict[str, Any] = {} if base is None else base.model_dump(mode="json")
    layers: list[tuple[dict[str, Any], str]] = []
    own = config
    if config is not None:
        raw = read_yaml(config)
        if is_recording_file(raw) or set(raw) == {"recording"}:
            layers.append((recording_file(config), str(config)))
            own = None
        elif "recording" in raw:
            raise ConfigError(
                f"{config}: a `recording:` section beside other keys; give the recording config "
                "in a file of its own with --set recording=FILE.yaml"
            )
    layers += [(recording_file(f), str(f)) for f in files]
    for layer, source in layers:
        validate_config(RecordingConfig, deep_merge(data, layer), source)
        data = deep_merge(data, layer)
    if rec_sets:
        over = parse_overrides(rec_sets)["recording"]
        validate_config(RecordingConfig, deep_merge(data, over), "--set " + " ".join(rec_sets))
        data = deep_merge(data, over)
    return validate_config(RecordingConfig, data, "recording config"), own, rest
