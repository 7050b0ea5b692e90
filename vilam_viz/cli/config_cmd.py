"""`vilam-viz config`: print a preset fully resolved, after --config and --set."""

from __future__ import annotations

from typing import Annotated

import typer
import yaml

from vilam_viz.cli.app import ConfigOpt, SetOpt, app
from vilam_viz.config import CONFIGS_DIR, load_config
from vilam_viz.errors import ConfigError


@app.command("config")
def config_cmd(
    section: Annotated[str, typer.Argument(help="Which config to show: camera.")] = "camera",
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Print the resolved config for SECTION as YAML (defaults < preset < --config < --set)."""
    from vilam_viz.camera import CameraConfig

    models = {"camera": (CameraConfig, CONFIGS_DIR / "camera" / "realsense_d435i.yaml")}
    if section not in models:
        raise ConfigError(f"unknown config section {section!r}; choose from {sorted(models)}")
    cls, preset = models[section]
    cfg = load_config(cls, config, set_ or [], preset=preset if preset.exists() else None)
    typer.echo(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False).rstrip())
