"""typer (with click and rich), imported once with the cyclic collector paused and its objects
frozen (`lazy.import_frozen`): the CLI package imports this module before any subcommand."""

from vilam_viz.lazy import import_frozen

__all__: list[str] = []

import_frozen("typer")
