"""Code fingerprints for the stamps: which source files a step's output depends on, hashed.

A step's ``code_deps`` fingerprint is the mtrlx version plus the SHA-256 of the source files the
step runs: the file defining the step function, and the mtrlx modules reachable by imports from
the step's own modules (``collect`` for collect, ``models.train`` and the model's module for
training, ``evaluate`` plus the agent class's module and its base classes' for an evaluation). The
imports are read from the source (``ast``), function-level ones included, so nothing is imported to
find them. Editing ``agents/strl.py`` thus redoes the ``strl`` evaluations and nothing else,
whether or not the tree is committed; the git commit alone could not tell which outputs an edit
touches.

``tree_fingerprint()`` hashes every module of the package: the value stored as ``code`` in every
stamp, the same for all outputs made (or found fresh) by one source tree, so ``report`` can warn
when one table mixes outputs of different code.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import inspect
from collections.abc import Iterable
from pathlib import Path
from typing import Any

PACKAGE_DIR = Path(__file__).resolve().parent.parent  # .../mtrlx


def _version() -> str:
    from mtrlx import __version__

    return str(__version__)


@functools.cache
def _module_files() -> dict[str, Path]:
    """``"mtrlx.models.vae"`` -> its file, for every module of the package."""
    out: dict[str, Path] = {}
    for p in sorted(PACKAGE_DIR.rglob("*.py")):
        rel = p.relative_to(PACKAGE_DIR.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


@functools.cache
def _imports(module: str) -> frozenset[str]:
    """The mtrlx modules ``module`` imports anywhere in its source (and the packages above them)."""
    files = _module_files()
    path = files.get(module)
    if path is None:
        return frozenset()
    is_pkg = path.name == "__init__.py"
    package = module if is_pkg else module.rpartition(".")[0]
    found: set[str] = set()
    try:
        tree = ast.parse(path.read_text(encoding="utf-8"))
    except (OSError, SyntaxError, UnicodeDecodeError):
        return frozenset()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.add(mod)
            found.update(f"{mod}.{a.name}" for a in node.names)  # `from . import render`
    out: set[str] = set()
    for m in found:
        parts = m.split(".")
        for i in range(1, len(parts) + 1):  # importing a.b.c runs a/__init__ and a/b/__init__ too
            if ".".join(parts[:i]) in files:
                out.add(".".join(parts[:i]))
    out.discard(module)
    return frozenset(out)


def closure(modules: Iterable[str]) -> list[str]:
    """``modules`` and every mtrlx module they reach by imports, sorted."""
    seen: set[str] = set()
    todo = [m for m in modules if m in _module_files()]
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        todo.extend(_imports(m) - seen)
    return sorted(seen)


@functools.cache
def _file_sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def files_of(modules: Iterable[str], extra_files: Iterable[Path] = ()) -> list[Path]:
    files = _module_files()
    return sorted({files[m] for m in closure(modules)} | {Path(p).resolve() for p in extra_files})


def fingerprint(files: Iterable[Path]) -> str:
    """``mtrlx <version> <sha256 of (relative path, file hash) pairs>``."""
    h = hashlib.sha256()
    for p in sorted(Path(f) for f in files):
        try:
            rel = p.relative_to(PACKAGE_DIR.parent).as_posix()
        except ValueError:  # a plugin's file outside the package
            rel = p.name
        h.update(f"{rel}\0{_file_sha(p)}\n".encode())
    return f"mtrlx-{_version()}-{h.hexdigest()[:16]}"


@functools.cache
def tree_fingerprint() -> str:
    """The fingerprint of every module of the package (the stamps' ``code``)."""
    return fingerprint(_module_files().values())


def _class_chain(obj: Any) -> list[Any]:
    return [c for c in inspect.getmro(obj) if c is not object] if inspect.isclass(obj) else [obj]


def step_deps(step_fn: Any, roots: Iterable[str], extra: Iterable[Any] = ()) -> str:
    """The ``code_deps`` fingerprint of a step: its function's file, ``roots``' import closure, and
    the classes in ``extra`` (agents) and their base classes: an mtrlx module with its import
    closure, a plugin's file by itself."""
    mods = set(roots)
    files: set[Path] = set()
    known = _module_files()
    for obj in [step_fn, *(c for e in extra for c in _class_chain(e))]:
        name = getattr(obj, "__module__", None)
        if name in known:
            if obj is step_fn:
                files.add(known[name])  # the step's own file, not everything it imports
            else:
                mods.add(name)
            continue
        try:
            src = inspect.getsourcefile(obj)
        except TypeError:
            src = None
        if src:
            files.add(Path(src).resolve())
    return fingerprint(files_of(mods, files))


def clear_caches() -> None:
    """Forget file hashes (tests edit sources between runs in one process)."""
    for fn in (_module_files, _imports, _file_sha, tree_fingerprint):
        fn.cache_clear()


__all__ = ["clear_caches", "closure", "fingerprint", "files_of", "step_deps", "tree_fingerprint"]
