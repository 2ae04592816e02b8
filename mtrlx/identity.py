"""What identifies a world's content, and how to name a world in a command a user can copy.

- :func:`world_digest`: SHA-256 of everything in a world that changes episodes (variant cells,
  weights, start, view window, variant names, step limit). Stored in every model's JSON; a model
  used with a world whose digest differs is refused (the world's files changed since training).
- :func:`train_digest`: the same of the world's train variants (``World.train_world``): what a model
  or policy was trained on; equal to ``world_digest`` where the world has no split.
- :func:`world_ref`: the world as the command line should name it: its registered name when that
  name finds this very world, else its folder path (a world given by path is not a known name).
- :func:`command`: ``mtrlx <cmd> --world W --seed K [--runs R]`` with ``W`` from :func:`world_ref`,
  for hints in error messages ("make it with `...`").

numpy only (no torch), so the world, data and model layers can all use it.
"""

from __future__ import annotations

import hashlib
import json
import os
import shlex
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_RUNS = Path("runs")


def world_digest(world: Any) -> str:
    """Hex SHA-256 of a world's variant maps, weights, start, view offsets, variant names and step limit."""
    h = hashlib.sha256()
    for a in (np.asarray(world.variants, dtype=np.int8), np.asarray(world.weights, dtype=np.float64),
              np.asarray(world.start, dtype=np.int64), np.asarray(world.offsets, dtype=np.int64)):
        h.update(str(a.shape).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(json.dumps([list(world.variant_names), int(world.max_steps)]).encode())
    test = tuple(getattr(world, "test", ()))
    if test:  # only with a split, so that every digest of a world without one is what it was
        h.update(json.dumps({"test": list(test)}).encode())
    return h.hexdigest()


def train_digest(world: Any) -> str:
    """The identity of what learning sees of ``world``: ``world_digest`` of its ``train_world()``
    (the train variants, their renormalised weights). Equal to ``world_digest(world)`` for a world
    without a split. Stored with every model and policy; one trained on other train variants is
    refused."""
    tw = world.train_world() if hasattr(world, "train_world") else world
    return world_digest(tw)


def world_ref(world: Any) -> str:
    """How to name ``world`` on the command line so that the command finds this same world."""
    name = str(getattr(world, "name", world))
    path = getattr(world, "path", None)
    if path is None:  # made in code and registered (e.g. a plugin): only the name can find it
        return name
    try:
        from mtrlx.registry import get_world

        if get_world(name).path == path:
            return name
    except Exception:  # an unknown or broken name: the path is the only way back
        pass
    try:
        rel = os.path.relpath(path)
        shown = rel if not rel.startswith("..") else str(path)
    except ValueError:  # another drive (Windows)
        shown = str(path)
    return shown if ("/" in shown or os.sep in shown or shown.startswith(".")) else f"./{shown}"


def command(cmd: str, world: Any, seed: int | None = None, runs: Path | str | None = None, extra: str = "") -> str:
    """``mtrlx <cmd> --world W [--seed K] [--runs R] [extra]``, quoted for a POSIX shell."""
    parts = ["mtrlx", cmd, "--world", shlex.quote(world_ref(world))]
    if seed is not None:
        parts += ["--seed", str(int(seed))]
    if runs is not None and Path(runs) != DEFAULT_RUNS:
        parts += ["--runs", shlex.quote(str(runs))]
    if extra:
        parts.append(extra)
    return " ".join(parts)


__all__ = ["command", "train_digest", "world_digest", "world_ref"]
