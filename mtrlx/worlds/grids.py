"""The multi-variant world file ``variants.grids``: every variant of a world in one ASCII file.

A folder of 256 variant files works, but is 256 files to list, copy and diff; a family of layouts
(``mtrlx.worlds.layouts``) is written as one file instead. Format (docs/worlds.md):

    > l000_green-top-left
    ....S....
    ..#####..
    > l001_yellow-left
    ...

A line starting with ``>`` opens a variant and names it (its stem: letters, digits, ``_ . -``);
the lines after it, up to the next ``>`` line, are its rows in the ASCII variant format of a variant
file (README "Add a world"; docs/worlds.md). Blank lines between blocks are ignored. Variants keep the file's order (variant A is the
first block). A folder holds either this file or ``*.txt`` / ``*.png`` variant files, not both.

Refused in one line naming the file and the line (and column), each before the work it guards: a
file over ``limits.max_grids_bytes()`` by its size alone; more than MTRLX_MAX_VARIANTS headers, or
more lines than that many variants of MTRLX_MAX_SIDE rows can take, by a byte count of them; a block over MTRLX_MAX_SIDE by its row count and first row's width (in
``parse_ascii``) before its cells are decoded. Then, per block, as for variant files: a size
different from the first block's, not exactly one start, a start elsewhere than the first block's,
no success cell, a name used twice or not a stem.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from mtrlx import limits
from mtrlx.errors import WorldError
from mtrlx.worlds.cells import BLUE, CHARS, START
from mtrlx.worlds.files import parse_ascii

GRIDS_FILE = "variants.grids"
_STEM = re.compile(r"[A-Za-z0-9_.\-]{1,100}\Z")


def format_grids(variants: np.ndarray, names: tuple[str, ...] | list[str]) -> str:
    """The ``variants.grids`` text of ``(V, H, W)`` cell codes named ``names`` (one LF per line)."""
    v = np.asarray(variants)
    chars = np.array([ord(c) for c in CHARS], dtype=np.uint8)
    out = []
    for name, grid in zip(names, v, strict=True):
        if not _STEM.match(name):
            raise WorldError(f"variant name {name!r} is not a stem (letters, digits, _ . -)")
        rows = np.concatenate([chars[grid], np.full((grid.shape[0], 1), ord("\n"), dtype=np.uint8)], axis=1)
        out.append(f"> {name}\n" + rows.tobytes().decode("ascii"))
    return "".join(out)


def read_grids(path: Path) -> tuple[tuple[str, ...], np.ndarray, tuple[int, int]]:
    """``(stems, variants (V, H, W) int8, start)`` of a ``variants.grids`` file, checked (module
    docstring); every fault a one-line WorldError naming ``path`` and a line."""
    from mtrlx.io_utils import read_bounded

    raw = read_bounded(path, limits.max_grids_bytes(), limits.ENV_VARIANTS, what="multi-variant file",
                       error=WorldError)
    heads = raw.count(b"\n>") + raw.startswith(b">")
    limits.check_variant_count(str(path), heads)  # before any block is decoded
    most_lines = limits.max_variants() * (limits.max_side() + 2)  # a header, the rows, a blank line each
    n_lines = raw.count(b"\n")
    if n_lines > most_lines:
        raise WorldError(f"{path}: {n_lines} lines, more than {most_lines} (MTRLX_MAX_VARIANTS variants of "
                         f"MTRLX_MAX_SIDE rows, a header and a blank line each)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        lno = raw.count(b"\n", 0, e.start) + 1
        col = e.start - (raw.rfind(b"\n", 0, e.start) + 1) + 1
        raise WorldError(f"{path}:{lno}:{col}: not UTF-8 text (byte 0x{raw[e.start]:02x})") from None
    lines = text.split("\n")
    starts = [i for i, ln in enumerate(lines) if ln.startswith(">")]
    if not starts:
        raise WorldError(f"{path}:1: no variant header ('> name' opens each variant)")
    before = next((i for i in range(starts[0]) if lines[i].strip()), None)
    if before is not None:
        raise WorldError(f"{path}:{before + 1}: rows before the first variant header ('> name')")
    stems: list[str] = []
    where: dict[str, int] = {}
    grids: list[np.ndarray] = []
    first_at: list[int] = []
    for k, h in enumerate(starts):
        name = lines[h][1:].strip()
        if not _STEM.match(name):
            raise WorldError(f"{path}:{h + 1}: variant name {name[:40]!r} is not a stem (letters, digits, _ . -)")
        if name in where:
            raise WorldError(f"{path}:{h + 1}: variant {name!r} named twice (first on line {where[name]})")
        where[name] = h + 1
        end = starts[k + 1] if k + 1 < len(starts) else len(lines)
        body = lines[h + 1:end]
        while body and body[-1].strip() == "":
            body.pop()
        if not body:
            raise WorldError(f"{path}:{h + 1}: variant {name!r} has no rows")
        grids.append(parse_ascii("\n".join(body), str(path), first_line=h + 2))
        stems.append(name)
        first_at.append(h + 2)
    shape0 = grids[0].shape
    start: tuple[int, int] | None = None
    for name, g, line in zip(stems, grids, first_at, strict=True):
        if g.shape != shape0:
            raise WorldError(f"{path}:{line}: variant {name!r} is {g.shape[0]}x{g.shape[1]}, the first variant "
                             f"{shape0[0]}x{shape0[1]}")
        found = np.argwhere(g == START)
        if len(found) != 1:
            raise WorldError(f"{path}:{line}: variant {name!r} has {len(found)} start cells ('S'), expected one")
        s = (int(found[0][0]), int(found[0][1]))
        if start is None:
            start = s
        elif s != start:
            raise WorldError(f"{path}:{line + s[0]}:{s[1] + 1}: variant {name!r} has its start elsewhere than the "
                             f"first variant (line {first_at[0] + start[0]} col {start[1] + 1})")
        if not (g == BLUE).any():
            raise WorldError(f"{path}:{line}: variant {name!r} has no success cell ('B')")
    assert start is not None
    return tuple(stems), np.stack(grids).astype(np.int8), start


__all__ = ["GRIDS_FILE", "format_grids", "read_grids"]
