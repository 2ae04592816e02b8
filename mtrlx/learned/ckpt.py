"""Policy and checkpoint files without pickle: a zip of one JSON member and one tensor member.

``write_zip(path, meta, tensors, names=(json_name, pt_name))`` writes ``meta`` as JSON and
``tensors`` (a nested dict of tensors and plain values, e.g. a ``state_dict`` or an optimizer's
``state_dict``) with ``torch.save``; ``read_zip`` reads the tensors back with
``torch.load(weights_only=True)``, which refuses anything but tensors and plain containers, so a
hostile file cannot run code. The file is read through ``io_utils.read_bounded`` (refused by its
size before it is read). Writes are atomic (temp file + rename): an interrupted run never leaves a
half-written checkpoint where the last good one was.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path
from typing import Any

from mtrlx.errors import MtrlxError
from mtrlx.identity import train_digest
from mtrlx.io_utils import atomic_path, read_bounded

#: Largest policy or checkpoint file read (one of the default sizes is ~2 MiB); the variable raises it.
MAX_CHECKPOINT_BYTES = 512 * 1024 * 1024
ENV_CHECKPOINT_BYTES = "MTRLX_MAX_CHECKPOINT_BYTES"


def max_checkpoint_bytes() -> int:
    raw = os.environ.get(ENV_CHECKPOINT_BYTES, "")
    try:
        return int(raw) if raw else MAX_CHECKPOINT_BYTES
    except ValueError:
        raise MtrlxError(f"{ENV_CHECKPOINT_BYTES} must be an integer number of bytes, got {raw!r}") from None


def write_zip(path: Path, meta: dict[str, Any], tensors: dict[str, Any],
              names: tuple[str, str] = ("recipe.json", "policy.pt")) -> None:
    import torch

    buf = io.BytesIO()
    torch.save(tensors, buf)
    path = Path(path)
    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(names[0], json.dumps(meta, indent=2, sort_keys=True))
        z.writestr(names[1], buf.getvalue())


def read_zip(path: Path, names: tuple[str, str] = ("recipe.json", "policy.pt"),
             what: str = "policy file") -> tuple[dict[str, Any], dict[str, Any]]:
    """``(meta, tensors)``; any fault is one line naming the file."""
    import torch

    blob = read_bounded(path, max_checkpoint_bytes(), ENV_CHECKPOINT_BYTES, what=what)
    try:
        with zipfile.ZipFile(io.BytesIO(blob)) as z:
            meta = json.loads(z.read(names[0]))
            raw = z.read(names[1])
        tensors = torch.load(io.BytesIO(raw), weights_only=True, map_location="cpu")
    except Exception as e:  # zip, JSON and weights_only refusals (pickle.UnpicklingError) alike: one line
        first = str(e).splitlines()[0] if str(e) else ""
        raise MtrlxError(f"{path}: not a {what} ({type(e).__name__}: {first[:200]})") from None
    if not isinstance(meta, dict) or not isinstance(tensors, dict):
        raise MtrlxError(f"{path}: not a {what} (unexpected layout)")
    return meta, tensors


def check_recipe_world(path: Path, recipe: dict[str, Any], world: Any, algo: str) -> None:
    """A policy is refused (one line) when its world's content changed since training, or when it was
    trained on other train variants (another split): the recipe's digest is that of the world it
    trained on, ``World.train_world()``."""
    digest = recipe.get("world_digest")
    if digest is not None and digest != train_digest(world):
        raise MtrlxError(f"{path}: trained on a different {recipe.get('world')!r} (world digest {str(digest)[:12]}, "
                         f"now {train_digest(world)[:12]}): the world changed (its files or its train variants); retrain: "
                         f"mtrlx train-policy --algo {algo} --world {world.name}")
    if tuple(recipe.get("shape", ())) != tuple(world.shape):
        raise MtrlxError(f"{path}: policy was trained on a {recipe.get('shape')} world, {world.name} is {list(world.shape)}")
