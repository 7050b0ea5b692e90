"""torch, imported once with the cyclic collector paused and its objects frozen (`lazy.import_frozen`):
the models package imports this module first, before any module of it imports torch itself."""

from vilam_viz.lazy import import_frozen

__all__: list[str] = []

import_frozen("torch")
