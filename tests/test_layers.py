"""The package's imports point inward only, in the layer order ARCHITECTURE.md states, with no cycle.

Every import is read from the source (``ast``; module-level, function-level and ``TYPE_CHECKING``
ones alike), so nothing is imported to check. A module may import its own layer and the layers
below it; ``mtrlx.registry`` (the lookup of worlds, agents and models by name) and the root package
are the edge every layer may call, and the registry itself reaches the layers only from inside its
functions, never when it is imported.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "mtrlx"
ARCHITECTURE = PACKAGE.parent / "ARCHITECTURE.md"

#: Inner to outer. Kept in step with ARCHITECTURE.md's "Layers" line (a test below compares them).
LAYERS: list[tuple[str, ...]] = [
    ("mtrlx.errors", "mtrlx.limits", "mtrlx.io_utils", "mtrlx.identity"),
    ("mtrlx.worlds",),
    ("mtrlx.env",),
    ("mtrlx.data",),
    ("mtrlx.models",),
    ("mtrlx.planning",),
    ("mtrlx.agents",),
    ("mtrlx.learned",),
    ("mtrlx.evaluate",),
    ("mtrlx.analysis",),
    ("mtrlx.experiments",),
    ("mtrlx.cli",),
]
EDGE = ("mtrlx", "mtrlx.registry")


def module_files(root: Path = PACKAGE) -> dict[str, Path]:
    out = {}
    for p in sorted(root.rglob("*.py")):
        parts = list(p.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def imports_of(module: str, path: Path, known: set[str]) -> list[tuple[str, int, bool]]:
    """``(imported mtrlx module, line, at module level)`` for every import in the file."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    top = {id(n) for n in tree.body}
    for n in tree.body:  # TYPE_CHECKING blocks count as module level
        if isinstance(n, ast.If):
            top.update(id(c) for c in n.body)
    found = []
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            names = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in known else mod for a in node.names]
        for name in names:
            parts = name.split(".")
            while parts and ".".join(parts) not in known:
                parts.pop()
            if parts and parts[0] == "mtrlx":
                found.append((".".join(parts), node.lineno, id(node) in top))
    return found


def layer_of(module: str) -> int | None:
    for i, group in enumerate(LAYERS):
        if any(module == g or module.startswith(g + ".") for g in group):
            return i
    return None


def violations(root: Path = PACKAGE) -> list[str]:
    files = module_files(root)
    known = set(files)
    bad = []
    graph: dict[str, set[str]] = {m: set() for m in files}
    for mod, path in files.items():
        here = layer_of(mod)
        if here is None and mod not in EDGE:
            bad.append(f"{mod}: in no layer (add it to ARCHITECTURE.md's layers)")
            continue
        for target, line, module_level in imports_of(mod, path, known):
            if target == mod:
                continue
            if target not in EDGE:
                graph[mod].add(target)
            there = layer_of(target)
            if mod == "mtrlx.registry" and module_level and there is not None and there > 0:
                bad.append(f"{path.name}:{line}: the registry imports {target} when it is imported")
            if here is not None and there is not None and there > here:
                bad.append(f"{mod} ({path.relative_to(root.parent)}:{line}) imports {target}, an outer layer")
    bad.extend(f"import cycle: {' -> '.join(c)}" for c in cycles(graph))
    return bad


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle per strongly connected component of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_imports_point_inward_without_cycles() -> None:
    assert violations() == []


def test_the_checker_catches_a_cycle_and_an_outward_import(tmp_path: Path) -> None:
    pkg = tmp_path / "mtrlx"
    for mod, src in {
        "__init__": "",
        "errors": "",
        "worlds/__init__": "",
        "worlds/world": "from mtrlx.worlds import cells\n",
        "worlds/cells": "def f():\n    from mtrlx.worlds.world import x\n",
        "env/__init__": "",
        "agents/__init__": "",
        "agents/x": "",
        "env/batched": "from mtrlx.agents import x\n",
    }.items():
        f = pkg / f"{mod}.py"
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(src)
    found = violations(pkg)
    assert any("import cycle" in v and "mtrlx.worlds.cells" in v and "mtrlx.worlds.world" in v for v in found)
    assert any("mtrlx.env.batched" in v and "outer layer" in v for v in found)


def test_the_layers_match_architecture_md() -> None:
    text = ARCHITECTURE.read_text(encoding="utf-8")
    m = re.search(r"^Layers, inner to outer: (.+)$", text, re.M)
    assert m, "ARCHITECTURE.md states its layer order on a line 'Layers, inner to outer: ...'"
    stated = [g.strip().strip("`") for g in m.group(1).rstrip(".").split(" → ")]
    ours = [" ".join(p.removeprefix("mtrlx.") for p in g) for g in LAYERS]
    assert stated == ours


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_modules_are_short(path: Path) -> None:
    assert len(path.read_text(encoding="utf-8").splitlines()) <= 400
