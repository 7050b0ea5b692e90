"""The `vilam-viz` command: importing this package registers every subcommand on `app`."""
# ruff: noqa: I001  (one import line per subcommand, kept apart so parallel edits do not collide)

# First: typer (click, rich) imported with the collector paused and frozen (`lazy.import_frozen`).
from vilam_viz.cli import frozen_typer  # noqa: F401

# One module per subcommand; each registers itself on `app` when imported.
from vilam_viz.cli import annotate  # noqa: F401  (vilam-viz annotate)
from vilam_viz.cli import compare  # noqa: F401  (vilam-viz compare)
from vilam_viz.cli import config_cmd  # noqa: F401  (vilam-viz config)
from vilam_viz.cli import demo  # noqa: F401  (vilam-viz demo)
from vilam_viz.cli import distill  # noqa: F401  (vilam-viz distill)
from vilam_viz.cli import evaluate  # noqa: F401  (vilam-viz evaluate)
from vilam_viz.cli import export  # noqa: F401  (vilam-viz export)
from vilam_viz.cli import inspect  # noqa: F401  (vilam-viz inspect)
from vilam_viz.cli import pretrain  # noqa: F401  (vilam-viz pretrain)
from vilam_viz.cli import replay  # noqa: F401  (vilam-viz replay)
from vilam_viz.cli import simulate  # noqa: F401  (vilam-viz simulate)
from vilam_viz.cli.app import app, main

__all__ = ["app", "main"]
