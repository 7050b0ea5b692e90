"""Cheaper imports: a package's lazy re-exports (`lazy_exports`, PEP 562: a name imported on first
use), and a big library imported without the collector ever walking it (`import_frozen`)."""

# Stdlib only, a dozen lines: scientific-python's `lazy_loader` does the same, but it is not a
# dependency here and a package keeps its exports under `if TYPE_CHECKING:` too, for mypy and for
# the import-layering test, which reads the imports from the source.

from __future__ import annotations

import gc
import importlib
import sys
from collections.abc import Callable, Mapping
from types import ModuleType
from typing import Any

__all__ = ["import_frozen", "lazy_exports"]


def lazy_exports(
    package: str, exports: Mapping[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module `__getattr__` and `__dir__` of `package` whose `exports` map a public name to
    the submodule that defines it; a name is imported on first access and then kept."""

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *exports})

    return __getattr__, __dir__


def import_frozen(name: str) -> ModuleType:
    """Import module `name` with the cyclic garbage collector paused, then freeze (`gc.freeze`)
    every object alive, so no later collection walks them again; a module already imported is
    returned as it is, nothing frozen."""
    # `import torch` makes ~188,000 objects that live as long as the process; the collector's
    # automatic runs walked them 3 times (twice during the import, once more building a model
    # stack: 231 ms CPU of a worker's 2-2.5 s start-up on the 2-core AMD, measured with
    # `gc.callbacks`), and the interpreter's exit once more (80 ms). Paused and frozen, none of that
    # happens. The cost: cycles that became garbage during the import (about 7,000 objects for
    # torch 2.13) and whatever else was alive then, the caller's objects included, are never
    # collected; a pool's forkserver that imports torch this way also leaves its workers' copies of
    # those pages untouched by the collector (the reason CPython added `gc.freeze`).
    module = sys.modules.get(name)
    if module is not None:
        return module
    enabled = gc.isenabled()
    gc.disable()
    try:
        module = importlib.import_module(name)
    finally:
        gc.freeze()
        if enabled:
            gc.enable()
    return module
