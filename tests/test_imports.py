"""The import graph holds to the layer table (docs/architecture.md): read from the source by ast."""

from __future__ import annotations

import ast
import functools
from collections.abc import Iterator
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "vilam_viz"

# stage -> what it must not import (docs/architecture.md's table; "viz internals" = anything below
# vilam_viz.viz).
# A name is a stage folder, a top-level module, or "rerun".
STAGES = (
    "recording",
    "sim",
    "models",
    "vlm",
    "train",
    "planning",
    "metrics",
    "core",
    "replay",
    "evaluate",
    "viz",
    "figures",
    "cli",
)
FORBIDDEN: dict[str, set[str]] = {
    "recording": {"models", "planning", "viz", "rerun"},
    "sim": {"models", "viz", "rerun"},
    "models": {"recording", "planning", "viz", "rerun"},
    "vlm": {"models", "planning", "viz", "rerun"},
    "train": {"viz", "rerun"},
    # planning: numpy-level helpers only (the shared top-level modules), no other stage
    "planning": {s for s in STAGES if s != "planning"} | {"rerun"},
    "metrics": {"models", "viz", "rerun"},
    # the shared step of both drivers: below replay (open loop) and evaluate (closed loop)
    "core": {"replay", "evaluate", "viz", "figures", "rerun", "cli"},
    "replay": {"viz", "rerun", "evaluate", "figures", "cli"},
    "evaluate": {"replay", "rerun", "viz-internals", "cli"},
    "viz": {"planning-internals", "cli"},
    "figures": {"rerun", "viz", "cli"},
    # the shared top-level modules (config, geometry, camera, types, ...) sit below every stage
    "shared": {*STAGES, "rerun"},
}

# Known violations still to fix: (module, imported) -> why it is tolerated for now. The test fails
# on any violation not listed here, and on an entry that no longer occurs.
KNOWN: dict[tuple[str, str], str] = {}


def _modules() -> Iterator[tuple[str, Path]]:
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        yield ".".join(parts), path


def _imports(module: str, path: Path) -> Iterator[tuple[str, list[str]]]:
    """(imported module, names) for every import in the file, at any depth (lazy ones too)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, []
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join([*up, base] if base else up)
            yield base, [a.name for a in node.names]


@functools.cache
def _package_imports() -> tuple[tuple[str, Path, tuple[tuple[str, list[str]], ...]], ...]:
    """(module, path, its imports) for every module of the package, each file parsed once per test
    process (the checks below all read the same files; before, each parsed all of them again)."""
    return tuple((m, path, tuple(_imports(m, path))) for m, path in _modules())


def _stage(module: str) -> str | None:
    parts = module.split(".")
    if len(parts) < 2 or parts[0] != "vilam_viz" or parts[1] == "__main__":
        return None
    return parts[1] if parts[1] in STAGES else "shared"


def _kinds(imported: str) -> set[str]:
    """What an imported module counts as in the table: its stage, rerun, or an internal of one."""
    if imported == "rerun" or imported.startswith("rerun."):
        return {"rerun"}
    parts = imported.split(".")
    if parts[0] != "vilam_viz" or len(parts) < 2:
        return set()
    out = {parts[1]}
    if len(parts) > 2:
        out.add(f"{parts[1]}-internals")
    return out


def _graph() -> dict[str, set[str]]:
    mods = {m: imports for m, _, imports in _package_imports()}
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, imports in mods.items():
        for imported, names in imports:
            for target in [imported, *(f"{imported}.{n}" for n in names)]:
                if target in mods and target != m:
                    graph[m].add(target)
    return graph


def layer_violations() -> set[tuple[str, str]]:
    """(module, imported) pairs that break the table."""
    bad = set()
    for m, _, imports in _package_imports():
        stage = _stage(m)
        if stage is None:
            continue
        for imported, _ in imports:
            if _kinds(imported) & FORBIDDEN.get(stage, set()):
                bad.add((m, imported))
    return bad


def private_imports() -> set[tuple[str, str]]:
    """(module, 'other.module._name'): a private name taken from another module."""
    bad = set()
    for m, _, imports in _package_imports():
        for imported, names in imports:
            if imported.startswith("vilam_viz") and imported != m:
                for n in names:
                    if n.startswith("_") and not n.startswith("__"):
                        bad.add((m, f"{imported}.{n}"))
    return bad


def package_cycles() -> list[list[str]]:
    """Cycles between stage packages (a stage importing one that imports it back)."""
    edges: dict[str, set[str]] = {}
    for m, targets in _graph().items():
        a = _stage(m)
        for t in targets:
            b = _stage(t)
            if a and b and a != b:
                edges.setdefault(a, set()).add(b)
    cycles, seen = [], set()

    def dfs(node: str, stack: list[str]) -> None:
        for nxt in sorted(edges.get(node, ())):
            if nxt in stack:
                cyc = stack[stack.index(nxt) :]
                key = frozenset(cyc)
                if key not in seen:
                    seen.add(key)
                    cycles.append([*cyc, nxt])
            elif len(stack) < len(STAGES):
                dfs(nxt, [*stack, nxt])

    for s in sorted(edges):
        dfs(s, [s])
    return cycles


def module_cycles(graph: dict[str, set[str]] | None = None) -> list[frozenset[str]]:
    """Strongly connected sets of modules (Tarjan): modules that import each other, at any depth."""
    graph = _graph() if graph is None else graph
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[frozenset[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(frozenset(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle_between_modules() -> None:
    cycles = [sorted(c) for c in module_cycles()]
    assert not cycles, f"modules that import each other: {cycles}"


def test_the_cycle_finder_sees_an_indirect_cycle() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert module_cycles(graph) == [frozenset({"a", "b", "c"})]


def test_no_stage_imports_what_the_layer_table_forbids() -> None:
    bad = layer_violations()
    new = sorted(bad - set(KNOWN))
    assert not new, "imports the layer table forbids (docs/architecture.md):\n" + "\n".join(
        f"  {m} imports {i}" for m, i in new
    )
    stale = sorted(set(KNOWN) - bad)
    assert not stale, f"fixed, remove from KNOWN: {stale}"


def test_no_module_imports_another_modules_private_names() -> None:
    bad = sorted(private_imports())
    assert not bad, "private names imported across modules:\n" + "\n".join(
        f"  {m}: {n}" for m, n in bad
    )


def test_no_cycle_between_stages() -> None:
    assert package_cycles() == []


@pytest.mark.parametrize("stage", ["replay", "planning", "models", "metrics"])
def test_compute_stages_import_no_rerun(stage: str) -> None:
    users = sorted(m for m, i in layer_violations() if _stage(m) == stage and i.startswith("rerun"))
    assert users == []


def test_the_checker_sees_a_violation(tmp_path: Path) -> None:
    """A planner module importing rerun and a replay module importing viz are reported."""
    code = "import rerun\nfrom vilam_viz.viz.rerun_sink import RerunSink\n"
    found = list(_imports("vilam_viz.planning.x", _write(tmp_path / "x.py", code)))
    kinds = set().union(*(_kinds(i) for i, _ in found))
    assert {"rerun", "viz", "viz-internals"} <= kinds
    assert kinds & FORBIDDEN["planning"] and kinds & FORBIDDEN["replay"]


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path
