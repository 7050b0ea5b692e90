"""Lazy re-exports for a package's `__init__` (PEP 562): a name is imported from its submodule on
first use, so importing one submodule (say a config) does not import its siblings' dependencies."""

# Stdlib only, a dozen lines: scientific-python's `lazy_loader` does the same, but it is not a
# dependency here and a package keeps its exports under `if TYPE_CHECKING:` too, for mypy and for
# the import-layering test, which reads the imports from the source.

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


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
