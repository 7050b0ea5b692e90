"""No module-global mutable state in planning/, evaluate/ or sim/ (issue 26), read from the source
by ast: no `global` statement, no memo decorator (`functools.cache`/`lru_cache`), and no
module-level name that the module's code changes in place (item or attribute assignment, `del`,
or a mutating method). Caches are objects a driver creates and hands on (`RolloutCache`,
`TrialCache`, `OffsetTable`, `BodyOutline`, `MethodStacks`)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "vilam_viz"
LAYERS = ("planning", "evaluate", "sim")
MUTATORS = {
    "append",
    "extend",
    "insert",
    "pop",
    "popitem",
    "clear",
    "update",
    "setdefault",
    "add",
    "discard",
    "remove",
    "appendleft",
    "__setitem__",
}
MEMOS = {"cache", "lru_cache", "cached"}


def module_state(source: str) -> list[str]:
    """What in `source` is module-global mutable state, as 'line: why' strings."""
    tree = ast.parse(source)
    names: set[str] = set()
    for node in tree.body:
        targets = (
            node.targets
            if isinstance(node, ast.Assign)
            else [node.target]
            if isinstance(node, ast.AnnAssign)
            else []
        )
        names |= {t.id for t in targets if isinstance(t, ast.Name)}
    found = []

    def base_name(expr: ast.AST) -> str | None:
        while isinstance(expr, ast.Subscript | ast.Attribute):
            expr = expr.value
        return expr.id if isinstance(expr, ast.Name) else None

    for node in ast.walk(tree):
        if isinstance(node, ast.Global):
            found.append(f"{node.lineno}: global {', '.join(node.names)}")
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            for dec in node.decorator_list:
                f = dec.func if isinstance(dec, ast.Call) else dec
                name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
                if name in MEMOS:
                    found.append(f"{node.lineno}: @{name} on {node.name}")
        elif isinstance(node, ast.Assign | ast.AugAssign | ast.Delete):
            targets = node.targets if isinstance(node, ast.Assign | ast.Delete) else [node.target]
            for t in targets:
                if isinstance(t, ast.Subscript | ast.Attribute) and base_name(t) in names:
                    found.append(f"{node.lineno}: {ast.unparse(t)} changed in place")
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr in MUTATORS
            and isinstance(node.func.value, ast.Name)
            and node.func.value.id in names
        ):
            found.append(f"{node.lineno}: {ast.unparse(node.func)}()")
    return sorted(found, key=lambda f: int(f.split(":")[0]))


def test_the_check_finds_each_kind_of_module_state() -> None:
    source = (
        "import functools\n"
        "_A = {}\n_B: list[int] = []\n_C = [None]\n_D = {}\n"
        "def f():\n    global _E\n    _A['k'] = 1\n    _B.append(2)\n    _C[0] = 3\n"
        "    del _D['x']\n"
        "@functools.lru_cache(maxsize=8)\ndef g(): return 1\n"
        "class K:\n    def __init__(self):\n        self._own = {}\n        self._own['k'] = 1\n"
    )
    found = module_state(source)
    assert [f.split(":")[0] for f in found] == ["7", "8", "9", "10", "11", "13"], found


@pytest.mark.parametrize("layer", LAYERS)
def test_no_module_global_mutable_state(layer: str) -> None:
    bad = {
        str(p.relative_to(PKG.parent)): state
        for p in sorted((PKG / layer).rglob("*.py"))
        if (state := module_state(p.read_text(encoding="utf-8")))
    }
    assert not bad, f"module-global mutable state (make it an object the driver owns): {bad}"
