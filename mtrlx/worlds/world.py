"""Worlds: a distribution over variants, loaded from a folder and validated.

A world is a folder holding one file per variant (``*.txt`` ASCII or ``*.png`` one pixel per cell)
and an optional ``world.toml``. All arrays are row-major ``(row, col)``; colour images are
``(3, H, W)``. Every World, loaded or made in code, is within the limits of ``mtrlx.limits`` and
has variants an agent can tell apart. The cell codes and palette live in ``mtrlx.worlds.cells`` and the
file formats in ``mtrlx.worlds.files``; both are re-exported here, where the rest of the project
imports them from.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mtrlx import limits
from mtrlx.errors import WorldError
from mtrlx.worlds.cells import (
    _CHAR_TO_CODE,
    _RGB_KEY,
    BLUE,
    CELL_NAMES,
    CHARS,
    CYAN,
    EMPTY,
    GREEN,
    MAGENTA,
    MARKERS,
    PALETTE,
    PALETTE_F,
    RED,
    START,
    WALL,
    YELLOW,
    cells_to_rgb,
    rgb_to_cells,
)
from mtrlx.worlds.files import (
    PNG_SIGNATURE,
    SPLITS,
    WORLD_TOML_KEYS,
    check_test_split,
    parse_ascii,
    parse_png,
    png_header_size,
    read_variant_bytes,
    read_world_toml,
    variant_files,
    write_png,
)
from mtrlx.worlds.grids import GRIDS_FILE, format_grids, read_grids
from mtrlx.worlds.visibility import informative_cells

__all__ = [
    "BLUE", "CELL_NAMES", "CHARS", "CYAN", "DEFAULT_MAX_STEPS", "DEFAULT_VIEW_SIZE", "EMPTY", "GREEN",
    "MAGENTA", "MARKERS", "PALETTE", "PALETTE_F", "PNG_SIGNATURE", "RED", "SPLITS", "START", "WALL",
    "WORLD_TOML_KEYS", "YELLOW", "World", "_CHAR_TO_CODE", "_RGB_KEY", "cells_to_rgb", "check_test_split", "export_world",
    "indistinguishable_pair", "load_world", "parse_ascii", "parse_png", "png_header_size",
    "read_variant_bytes", "rgb_to_cells", "variant_files", "view_offsets", "write_png",
]

DEFAULT_MAX_STEPS = 200
DEFAULT_VIEW_SIZE = 5


def view_offsets(view_size: int = DEFAULT_VIEW_SIZE) -> np.ndarray:
    """``(N, 2)`` (drow, dcol) offsets of the view window: a square of odd side with corners clipped.

    For the default 5 x 5 this is the 21-cell window of the paper.
    """
    if view_size < 1 or view_size % 2 == 0:
        raise WorldError(f"view_size must be a positive odd integer, got {view_size}")
    r = view_size // 2
    d = np.arange(-r, r + 1)
    dr, dc = np.meshgrid(d, d, indexing="ij")
    keep = ~((np.abs(dr) == r) & (np.abs(dc) == r)) if r > 0 else np.ones_like(dr, dtype=bool)
    return np.stack([dr[keep], dc[keep]], axis=1).astype(np.int64)


@dataclass(frozen=True, eq=False)
class World:
    """A distribution over variants sharing one layout size and start cell.

    ``variants`` is an ``(V, H, W)`` int8 array of cell codes; the start cell is coded ``START``.
    """

    name: str
    variants: np.ndarray
    variant_names: tuple[str, ...]
    weights: np.ndarray
    start: tuple[int, int]
    max_steps: int = DEFAULT_MAX_STEPS
    view_size: int = DEFAULT_VIEW_SIZE
    description: str = ""
    path: Path | None = None
    #: The file each variant came from (``a_green.txt``), for messages; empty for a world made in code.
    files: tuple[str, ...] = ()
    #: Stems of the variants held out from everything that learns (``world.toml`` ``test``); empty: no split.
    test: tuple[str, ...] = ()
    offsets: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # The limits and the distinct-variants rule hold for every World, loaded or made in code
        # (a plugin, a generator), before anything sizes an array by them.
        where = str(self.path) if self.path is not None else f"world {self.name}"
        if self.variants.ndim != 3:
            raise WorldError(f"{where}: variants must be a (V, H, W) array of cell codes")
        h, w = self.shape
        limits.check_size(where, h, w)
        if not (0 <= self.start[0] < h and 0 <= self.start[1] < w):
            raise WorldError(f"{where}: start {self.start} is outside the {h} x {w} grid")
        limits.check_variant_count(where, self.n_variants)
        limits.check_view(where, self.view_size, h, w)
        limits.check_max_steps(where, self.max_steps, h, w)
        if np.asarray(self.weights).shape != (self.n_variants,):
            raise WorldError(f"{where}: {np.asarray(self.weights).size} weights for {self.n_variants} variants")
        limits.check_weights(where, [float(x) for x in np.asarray(self.weights)])
        object.__setattr__(self, "test", check_test_split(self.test, self.variant_names, where))
        object.__setattr__(self, "offsets", view_offsets(self.view_size))
        self.variants.setflags(write=False)
        pair = indistinguishable_pair(self.variants, self.start, self.view_size)
        if pair is not None:
            a, b, same = pair
            if self.path is not None and len(self.files) == self.n_variants:
                first, second = self.files[a], str(self.path / self.files[b])
            else:
                first, second = repr(self.variant_names[a]), f"{where}: variant {self.variant_names[b]!r}"
            if same:
                raise WorldError(f"{second}: identical to {first} (every variant must differ where an agent can see)")
            raise WorldError(
                f"{second}: cannot be told apart from {first} (they differ only in cells no reachable "
                "position can see)"
            )

    @property
    def n_variants(self) -> int:
        return int(self.variants.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.variants.shape[1]), int(self.variants.shape[2])

    def cells(self, variant: int, *, start_as_empty: bool = True) -> np.ndarray:
        """Cell codes of one variant; in observations the start is an ordinary empty cell."""
        c = self.variants[variant].copy()
        if start_as_empty:
            c[c == START] = EMPTY
        return c

    def rgb(self, variant: int, *, start_as_empty: bool = True) -> np.ndarray:
        """``(3, H, W)`` float32 image of one variant in [0, 1]."""
        return cells_to_rgb(self.cells(variant, start_as_empty=start_as_empty))

    def to_ascii(self, variant: int) -> str:
        return "\n".join("".join(CHARS[c] for c in row) for row in self.variants[variant]) + "\n"

    # ------------------------------------------------------------------ the train/test split
    @property
    def has_split(self) -> bool:
        return bool(self.test)

    @property
    def test_indices(self) -> np.ndarray:
        """Indices (file order) of the held-out variants; empty without a split."""
        held = set(self.test)
        return np.array([i for i, n in enumerate(self.variant_names) if n in held], dtype=np.int64)

    @property
    def train_indices(self) -> np.ndarray:
        """Indices (file order) of the variants that learning may see: every variant without a split."""
        held = set(self.test)
        return np.array([i for i, n in enumerate(self.variant_names) if n not in held], dtype=np.int64)

    def split_of(self, variants: np.ndarray) -> np.ndarray:
        """``"train"`` / ``"test"`` per variant index."""
        is_test = np.isin(np.asarray(variants, dtype=np.int64), self.test_indices)
        return np.where(is_test, "test", "train")

    def split_weights(self, split: str) -> np.ndarray:
        """The weights an episode of ``split`` (``all``, ``train``, ``test``) draws its variant by: the
        world's weights restricted to those variants and renormalised (``all``, and ``train`` without a
        split, return the world's own array, so their draws are bit-identical to before splits)."""
        if split not in SPLITS:
            raise WorldError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
        if split == "all" or not self.test:
            if split == "test":
                raise WorldError(f"world {self.name}: no test split (world.toml has no test = [...])")
            return self.weights
        keep = self.test_indices if split == "test" else self.train_indices
        w = np.zeros_like(np.asarray(self.weights, dtype=np.float64))
        w[keep] = np.asarray(self.weights, dtype=np.float64)[keep]
        if w.sum() <= 0:
            raise WorldError(f"world {self.name}: the {split} variants all have weight 0")
        return w / w.sum()

    def train_world(self) -> World:
        """The world that learning sees: only the train variants, the world's weights renormalised over
        them, no split (so ``train_world()`` of it is itself). The same object without a split: every
        digest, dataset and model of a world without a split is what it was. Name and path stay, so
        the runs folder and the commands in hints are the world's own."""
        if not self.test:
            return self
        keep = self.train_indices
        w = np.asarray(self.weights, dtype=np.float64)[keep]
        if w.sum() <= 0:
            raise WorldError(f"{self.path or self.name}: the train variants all have weight 0")
        return World(
            name=self.name, variants=np.ascontiguousarray(self.variants[keep]),
            variant_names=tuple(self.variant_names[i] for i in keep), weights=w / w.sum(), start=self.start,
            max_steps=self.max_steps, view_size=self.view_size, description=self.description, path=self.path,
            files=tuple(self.files[i] for i in keep) if len(self.files) == self.n_variants else (),
        )

    def distinguishing_mask(self) -> np.ndarray:
        """``(H, W)`` bool: cells whose content differs between at least two variants."""
        v = self.variants
        return np.any(v != v[:1], axis=0)


def indistinguishable_pair(variants: np.ndarray, start: tuple[int, int], view_size: int) -> tuple[int, int, bool] | None:
    """The first pair ``(a, b, identical)`` (a < b, file order) of variants that no agent can tell
    apart: equal on every cell that can change an observation (``visibility.informative_cells``:
    seen from a reachable position, or next to one). ``None`` when every pair can be told apart."""
    v = np.asarray(variants)
    flat = v.reshape(len(v), -1)
    known: dict[bytes, np.ndarray] = {}  # variants usually share their layout: one search per layout
    for a in range(len(v) - 1):
        cells = v[a]
        free = (cells != WALL) & (cells != RED) & (cells != BLUE)
        key = np.packbits(free).tobytes()
        if key not in known:
            known[key] = informative_cells(free, start, view_size).ravel()
        seen = known[key]
        same = (flat[a + 1 :, seen] == flat[a, seen]).all(axis=1)
        if same.any():
            b = a + 1 + int(np.argmax(same))
            return a, b, bool(np.array_equal(flat[a], flat[b]))
    return None


def load_world(path: str | os.PathLike[str], name: str | None = None) -> World:
    """Load and validate a world folder. Every fault is a WorldError naming the file."""
    folder = Path(path)
    if not folder.is_dir():
        raise WorldError(f"{folder}: not a world folder")
    files = variant_files(folder)
    multi = folder / GRIDS_FILE
    if multi.exists():  # one multi-variant file instead of a file per variant (mtrlx.worlds.grids)
        if files:
            raise WorldError(f"{files[0]}: a world folder holds either {GRIDS_FILE} or variant files, not both")
        stems_m, cells_m, start_m = read_grids(multi)
        return _with_meta(folder, name, cells_m, stems_m, start_m, ())
    if not files:
        raise WorldError(f"{folder}: no variant files (*.txt or *.png)")
    stems: dict[str, Path] = {}
    for p in files:
        if p.stem in stems:
            raise WorldError(f"{p}: variant {p.stem!r} exists as both {stems[p.stem].name} and {p.name}")
        stems[p.stem] = p
    grids = []
    digests: dict[bytes, Path] = {}
    for p in files:
        raw = read_variant_bytes(p)
        digest = hashlib.sha256(raw).digest()
        if digest in digests:  # a copied file: refused before it is parsed
            raise WorldError(
                f"{p}: identical to {digests[digest].name} (every variant must differ where an agent can see)"
            )
        digests[digest] = p
        grids.append(parse_png(p, raw) if p.suffix.lower() == ".png" else parse_ascii(raw, str(p)))
    # The odd one out is blamed: the size most files share (on a tie the larger, as a missing row or
    # column is likelier than an extra one), not whichever file sorts first.
    shapes = [g.shape for g in grids]
    shape0 = max(set(shapes), key=lambda sh: (shapes.count(sh), sh[0] * sh[1], sh))
    ref = files[shapes.index(shape0)]
    start: tuple[int, int] | None = None
    for p, g in zip(files, grids, strict=True):
        if g.shape != shape0:
            raise WorldError(
                f"{p}: size {g.shape[0]}x{g.shape[1]} differs from {ref.name} ({shape0[0]}x{shape0[1]})"
            )
        starts = np.argwhere(g == START)
        if len(starts) == 0:
            raise WorldError(f"{p}: no start cell ('S', white {_rgb_str(START)})")
        if len(starts) > 1:
            (r1, c1), (r2, c2) = starts[:2]
            raise WorldError(
                f"{p}: {len(starts)} start cells, expected one ({_where(p, r1, c1)} and {_where(p, r2, c2)})"
            )
        s = (int(starts[0][0]), int(starts[0][1]))
        if start is None:
            start = s
        elif s != start:
            raise WorldError(
                f"{p}: start cell at {_where(p, *s)} differs from {files[0].name} "
                f"(start at {_where(files[0], *start)})"
            )
        if not (g == BLUE).any():
            raise WorldError(f"{p}: no success cell ('B', blue {_rgb_str(BLUE)})")
    assert start is not None
    return _with_meta(folder, name, np.stack(grids).astype(np.int8), tuple(p.stem for p in files), start,
                      tuple(p.name for p in files))


def _with_meta(folder: Path, name: str | None, variants: np.ndarray, stems: tuple[str, ...],
               start: tuple[int, int], files: tuple[str, ...]) -> World:
    """The World of checked variants and the folder's world.toml (its settings checked here)."""
    meta: dict = {}
    toml_path = folder / "world.toml"
    if toml_path.exists():
        meta = read_world_toml(toml_path)
    weights = _weights(meta.get("weights"), list(stems), toml_path)
    h, w = variants.shape[1:]
    max_steps = limits.check_max_steps(str(toml_path), meta.get("max_steps", DEFAULT_MAX_STEPS), h, w)
    view = limits.check_view(str(toml_path), meta.get("view_size", DEFAULT_VIEW_SIZE), h, w)
    desc = meta.get("description", "")
    if not isinstance(desc, str):
        raise WorldError(f"{toml_path}: description must be a string")
    if not isinstance(meta.get("generated", {}), dict):
        raise WorldError(f"{toml_path}: generated must be a table ([generated])")
    return World(name=name or folder.name, variants=variants, variant_names=stems, weights=weights, start=start,
                 max_steps=max_steps, view_size=view, description=desc, path=folder.resolve(), files=files,
                 test=check_test_split(meta.get("test"), list(stems), str(toml_path)))


def _rgb_str(code: int) -> str:
    return ",".join(str(int(v)) for v in PALETTE[code])


def _where(p: Path, r: int, c: int) -> str:
    """A cell's place as its file format counts it: PNG pixels from 0, text lines and columns from 1."""
    if p.suffix.lower() == ".png":
        return f"pixel (row {int(r)}, col {int(c)})"
    return f"line {int(r) + 1} col {int(c) + 1}"


def _weights(raw: object, stems: list[str], toml_path: Path) -> np.ndarray:
    n = len(stems)
    if raw is None:
        return np.full(n, 1.0 / n)
    if isinstance(raw, dict):
        unknown = sorted(set(raw) - set(stems))
        if unknown:
            raise WorldError(f"{toml_path}: weights name unknown variant {unknown[0]!r} (variants: {', '.join(stems)})")
        vals = [raw.get(s, 0.0) for s in stems]
    elif isinstance(raw, list):
        if len(raw) != n:
            raise WorldError(f"{toml_path}: weights has {len(raw)} entries for {n} variants")
        vals = raw
    else:
        raise WorldError(f"{toml_path}: weights must be a list or a table of numbers")
    w = np.asarray(limits.check_weights(str(toml_path), list(vals)))
    return w / w.sum()

def export_world(world: World, dest: Path, fmt: str = "png") -> list[Path]:
    """Write every variant of ``world`` into ``dest`` as ``png`` or ``txt`` files, or ``grids`` (one
    ``variants.grids`` file, mtrlx.worlds.grids), plus its world.toml."""
    import json

    from mtrlx.io_utils import atomic_write_text

    if fmt not in ("png", "txt", "ascii", "grids"):  # before creating anything
        raise WorldError(f"unknown export format {fmt!r} (known: png, txt, grids)")
    dest.mkdir(parents=True, exist_ok=True)
    out = []
    if fmt == "grids":
        atomic_write_text(dest / GRIDS_FILE, format_grids(world.variants, world.variant_names))
        out.append(dest / GRIDS_FILE)
    for v, stem in enumerate(world.variant_names if fmt != "grids" else ()):
        if fmt == "png":
            p = dest / f"{stem}.png"
            write_png(world.variants[v], p)
        else:
            p = dest / f"{stem}.txt"
            atomic_write_text(p, world.to_ascii(v))
        out.append(p)
    if world.path is not None and (world.path / "world.toml").exists():
        atomic_write_text(dest / "world.toml", (world.path / "world.toml").read_text())
    else:
        # A world made in code (e.g. by a plugin) has no file to copy: write its settings, so that the
        # export loads to the same world. json string/number syntax is valid TOML for these values.
        lines = [
            f"description = {json.dumps(world.description)}",
            f"weights = [{', '.join(repr(float(w)) for w in world.weights)}]",
            f"max_steps = {int(world.max_steps)}",
            f"view_size = {int(world.view_size)}",
        ]
        if world.test:
            lines.append(f"test = [{', '.join(json.dumps(t) for t in world.test)}]")
        atomic_write_text(dest / "world.toml", "\n".join(lines) + "\n")
    return out
