"""Experiment files on disk: finding one by name or path, and reading it with its ``extends`` chain."""

from __future__ import annotations

import copy
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mtrlx.errors import MtrlxError
from mtrlx.io_utils import builtin_dir

#: The committed experiment files (the installed package's copy, or the checkout's ``experiments/``).
EXPERIMENTS_DIR = builtin_dir("experiments") or Path(__file__).resolve().parent.parent.parent / "experiments"



def find_experiment(name: str | os.PathLike[str]) -> Path:
    """A path, or a committed experiment's name (``reproduce``, ``quick``, ``ablations``)."""
    p = Path(name)
    if p.is_file():
        return p
    for d in (Path.cwd() / "experiments", EXPERIMENTS_DIR):
        for cand in (d / p, d / f"{p}.toml"):
            if cand.is_file():
                return cand
    known = sorted(q.stem for q in EXPERIMENTS_DIR.glob("*.toml"))
    raise MtrlxError(f"{p}: no such experiment file (committed ones: {', '.join(known) or 'none'})")


def read_toml(path: Path, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The file's table with its ``extends`` chain merged in (tables merge, other values replace).
    Read with ``io_utils.read_toml_bounded`` (size-checked before reading; one-line errors)."""
    from mtrlx.io_utils import read_toml_bounded

    path = Path(path)
    if path.resolve() in _seen:
        raise MtrlxError(f"{path}: extends itself (through {', '.join(str(s) for s in _seen)})")
    data = read_toml_bounded(path)
    base = data.pop("extends", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise MtrlxError(f"{path}: extends: must be a file name, got {base!r}")
    parent = path.parent / base
    if not parent.is_file():
        raise MtrlxError(f"{path}: extends: no such file {parent}")
    return _merge(read_toml(parent, _seen + (path.resolve(),)), data)


def _merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


__all__ = ["EXPERIMENTS_DIR", "find_experiment", "read_toml"]
