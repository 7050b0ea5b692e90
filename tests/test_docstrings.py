"""The project's docstrings (docs/architecture.md), read from the source by ast: modules say
what they are for in one or two lines, and every public function and method has a docstring."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "vilam_viz"
MAX_MODULE_LINES = 2


def module_problem(source: str) -> str | None:
    """Why a module's docstring breaks the rule (None: it keeps it)."""
    doc = ast.get_docstring(ast.parse(source), clean=True)
    if doc is None:
        return "no module docstring"
    n = len(doc.strip().splitlines())
    return f"module docstring of {n} lines" if n > MAX_MODULE_LINES else None


def undocumented(source: str) -> Iterator[str]:
    """Public functions and methods of public classes without a docstring, as `Class.name`."""

    def walk(body: list[ast.stmt], owner: str = "") -> Iterator[str]:
        for node in body:
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                if not node.name.startswith("_") and ast.get_docstring(node) is None:
                    yield f"{owner}{node.name}"
            elif isinstance(node, ast.ClassDef) and not owner and not node.name.startswith("_"):
                yield from walk(node.body, f"{node.name}.")

    yield from walk(ast.parse(source).body)


def _sources() -> Iterator[tuple[str, str]]:
    for path in sorted(PKG.rglob("*.py")):
        yield str(path.relative_to(PKG.parent)), path.read_text(encoding="utf-8")


def test_module_docstrings_fit_in_two_lines() -> None:
    bad = [f"{p}: {why}" for p, src in _sources() if (why := module_problem(src))]
    assert not bad, "a module docstring in one or two lines:\n" + "\n".join(bad)


def test_public_functions_have_a_docstring() -> None:
    bad = [f"{p}: {name}" for p, src in _sources() for name in undocumented(src)]
    assert not bad, "public functions without a docstring:\n" + "\n".join(bad)


def test_the_checks_see_a_violation() -> None:
    src = (
        '"""One.\n\nTwo.\nThree."""\n'
        "def f():\n    pass\n"
        "def _private():\n    pass\n"
        "class A:\n"
        "    def m(self):\n        pass\n"
        '    def ok(self):\n        """Documented."""\n'
        "    def _h(self):\n        pass\n"
    )
    assert module_problem(src) == "module docstring of 4 lines"
    assert module_problem('"""Fine, in\ntwo lines."""\n') is None
    assert module_problem("x = 1\n") == "no module docstring"
    assert list(undocumented(src)) == ["f", "A.m"]
