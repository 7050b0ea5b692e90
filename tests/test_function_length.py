"""Function length, read from the source by ast: no function or method in vilam_viz/ runs over
80 lines from its `def` to its last line; a longer one is split into named steps."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "vilam_viz"
MAX_LINES = 80

# Functions allowed over MAX_LINES while a change splits them: none now. Keep it empty; an entry
# must go as soon as its function fits (test_allowed_are_still_too_long fails until then).
ALLOWED: set[tuple[str, str]] = set()


def long_functions(source: str, limit: int = MAX_LINES) -> Iterator[tuple[str, int]]:
    """(qualified name, lines) of every function, method or nested function over `limit` lines,
    counted from its `def` line to its last line, as `n.end_lineno - n.lineno + 1`."""

    def walk(parent: ast.AST, owner: str) -> Iterator[tuple[str, int]]:
        for node in ast.iter_child_nodes(parent):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = (node.end_lineno or node.lineno) - node.lineno + 1
                if lines > limit:
                    yield f"{owner}{node.name}", lines
                yield from walk(node, f"{owner}{node.name}.")
            elif isinstance(node, ast.ClassDef):
                yield from walk(node, f"{owner}{node.name}.")
            else:  # functions defined under if/try/with blocks
                yield from walk(node, owner)

    yield from walk(ast.parse(source), "")


def _found() -> dict[tuple[str, str], int]:
    out = {}
    for path in sorted(PKG.rglob("*.py")):
        rel = str(path.relative_to(PKG.parent).as_posix())
        for name, lines in long_functions(path.read_text(encoding="utf-8")):
            out[(rel, name)] = lines
    return out


def test_functions_fit_in_80_lines() -> None:
    found = _found()
    bad = [f"{p}: {name} ({n} lines)" for (p, name), n in found.items() if (p, name) not in ALLOWED]
    why = f"functions over {MAX_LINES} lines; split each into named steps:\n"
    assert not bad, why + "\n".join(bad)


def test_allowed_are_still_too_long() -> None:
    found = _found()
    stale = [f"{p}: {name}" for p, name in sorted(ALLOWED) if (p, name) not in found]
    assert not stale, "now short enough (or gone): remove from ALLOWED:\n" + "\n".join(stale)


def test_the_check_sees_a_violation() -> None:
    body = "".join(f"    x{i} = {i}\n" for i in range(5))
    src = (
        f"def short():\n{body}"
        f"class A:\n    def method(self):\n{body.replace('    ', '        ')}"
        f"    def fits(self):\n        pass\n"
        f"try:\n    pass\nexcept ImportError:\n    def guarded():\n{body.replace('    ', '        ')}"
        f"def outer():\n    def inner():\n{body.replace('    ', '        ')}\n    return inner\n"
    )
    assert dict(long_functions(src, limit=5)) == {
        "short": 6,
        "A.method": 6,
        "guarded": 6,
        "outer": 9,
        "outer.inner": 6,
    }
    assert dict(long_functions(src, limit=6)) == {"outer": 9}
