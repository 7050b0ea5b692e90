"""`vilam-viz config`: print a preset fully resolved, after --config and --set."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
import yaml
from pydantic import BaseModel

from vilam_viz.cli.app import ConfigOpt, SetOpt, app
from vilam_viz.config import CONFIGS_DIR, load_config
from vilam_viz.errors import ConfigError


@app.command("config")
def config_cmd(
    section: Annotated[
        str, typer.Argument(help="Which config to show: camera or recording.")
    ] = "camera",
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Print the resolved config for SECTION as YAML (defaults < preset < --config < --set)."""
    from vilam_viz.camera import CameraConfig
    from vilam_viz.recording.options import RECORDING_PRESET, RecordingRoot, load_with_recording

    models: dict[str, tuple[type[BaseModel], Path]] = {
        "camera": (CameraConfig, CONFIGS_DIR / "camera" / "realsense_d435i.yaml"),
        "recording": (RecordingRoot, RECORDING_PRESET),
    }
    if section not in models:
        raise ConfigError(f"unknown config section {section!r}; choose from {sorted(models)}")
    cls, preset = models[section]
    cfg: BaseModel
    if cls is RecordingRoot:  # the section every bag-reading command shares, as --config takes it
        cfg = load_with_recording(RecordingRoot, config, set_ or [], preset=preset)
    else:
        cfg = load_config(cls, config, set_ or [], preset=preset if preset.exists() else None)
    typer.echo(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False).rstrip())
