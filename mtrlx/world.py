"""Cells, palette, world files and their validation.

A world is a folder holding one file per variant (``*.txt`` ASCII or ``*.png`` one pixel per cell)
and an optional ``world.toml``. All arrays are row-major ``(row, col)``; colour images are
``(3, H, W)``.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import WorldError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

# Cell codes. The order is part of the file format of collected datasets: do not reorder.
EMPTY, START, WALL, RED, BLUE, GREEN, YELLOW, CYAN, MAGENTA = range(9)
CELL_NAMES = ("empty", "start", "wall", "red", "blue", "green", "yellow", "cyan", "magenta")
CHARS = ".S#RBGYCM"
PALETTE = np.array(
    [
        [0, 0, 0],
        [255, 255, 255],
        [128, 128, 128],
        [255, 0, 0],
        [0, 0, 255],
        [0, 255, 0],
        [255, 255, 0],
        [0, 255, 255],
        [255, 0, 255],
    ],
    dtype=np.uint8,
)
#: Palette as floats in [0, 1], the scale of observations.
PALETTE_F = PALETTE.astype(np.float32) / 255.0
MARKERS = (GREEN, YELLOW, CYAN, MAGENTA)

_CHAR_TO_CODE = np.full(256, -1, dtype=np.int16)
for _code, _ch in enumerate(CHARS):
    _CHAR_TO_CODE[ord(_ch)] = _code
_RGB_KEY = {int(r) << 16 | int(g) << 8 | int(b): code for code, (r, g, b) in enumerate(PALETTE)}

WORLD_TOML_KEYS = {"description", "weights", "max_steps", "view_size"}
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
    offsets: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "offsets", view_offsets(self.view_size))
        self.variants.setflags(write=False)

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

    def distinguishing_mask(self) -> np.ndarray:
        """``(H, W)`` bool: cells whose content differs between at least two variants."""
        v = self.variants
        return np.any(v != v[:1], axis=0)


def cells_to_rgb(cells: np.ndarray) -> np.ndarray:
    """Cell codes ``(..., H, W)`` to float32 colours ``(..., 3, H, W)``."""
    rgb = PALETTE_F[np.asarray(cells, dtype=np.int64)]  # (..., H, W, 3)
    return np.moveaxis(rgb, -1, -3).copy()


def rgb_to_cells(rgb: np.ndarray) -> np.ndarray:
    """Nearest palette colour of every cell: float ``(..., 3, H, W)`` in [0, 1] to codes ``(..., H, W)``.

    Start (white) is included in the palette; callers that plan treat it as empty.
    """
    x = np.moveaxis(np.asarray(rgb, dtype=np.float32), -3, -1)  # (..., H, W, 3)
    d = ((x[..., None, :] - PALETTE_F) ** 2).sum(-1)  # (..., H, W, 9)
    return d.argmin(-1).astype(np.int8)


# ----------------------------------------------------------------------------- parsing


def parse_ascii(text: str | bytes, source: str) -> np.ndarray:
    """Parse one ASCII variant into an ``(H, W)`` int8 code array, or raise WorldError."""
    if isinstance(text, bytes):
        raw_bytes = text
        try:
            text = raw_bytes.decode("utf-8")
        except UnicodeDecodeError as e:
            # Say where, as line:column like the other text faults (column in bytes of that line).
            lno = raw_bytes.count(b"\n", 0, e.start) + 1
            col = e.start - (raw_bytes.rfind(b"\n", 0, e.start) + 1) + 1
            raise WorldError(f"{source}:{lno}:{col}: not UTF-8 text (byte 0x{raw_bytes[e.start]:02x})") from None
    # Split on "\n" only: str.splitlines() also breaks at \f, \x1c, \u2028 ..., which would shift
    # the reported line numbers away from what an editor shows; such characters are reported as
    # unknown cells at their line and column instead.
    lines = text.split("\n")
    while lines and lines[-1].strip() == "":
        lines.pop()
    if not lines:
        raise WorldError(f"{source}: empty file, expected one line per row")
    width = len(lines[0].rstrip("\r"))
    if width == 0:
        raise WorldError(f"{source}:1: empty first row")
    rows = []
    for i, raw in enumerate(lines, start=1):
        line = raw.rstrip("\r")
        if len(line) != width:
            raise WorldError(f"{source}:{i}: row has {len(line)} cells, expected {width} (as in row 1)")
        codes = np.frombuffer(line.encode("utf-32-le"), dtype=np.uint32)
        bad = np.flatnonzero((codes > 255) | (_CHAR_TO_CODE[np.minimum(codes, 255)] < 0))
        if bad.size:
            j = int(bad[0])
            raise WorldError(
                f"{source}:{i}:{j + 1}: unknown cell character {line[j]!r} (known: {' '.join(CHARS)})"
            )
        rows.append(_CHAR_TO_CODE[codes].astype(np.int8))
    return np.stack(rows)


def parse_png(path: Path) -> np.ndarray:
    """Parse a PNG variant (one RGB pixel per cell, exact palette colours)."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            im.load()
            if im.mode not in ("RGB", "RGBA", "P"):
                raise WorldError(f"{path}: PNG mode {im.mode} is not RGB (save it as 8-bit RGB, one pixel per cell)")
            if im.mode == "RGBA":
                alpha = np.asarray(im.getchannel("A"))
                if (alpha != 255).any():
                    r, c = np.argwhere(alpha != 255)[0]
                    raise WorldError(f"{path}: pixel (row {r}, col {c}) is transparent; cells must be opaque")
            arr = np.asarray(im.convert("RGB"), dtype=np.uint8)
    except WorldError:
        raise
    except Exception as e:  # PIL raises many types (OSError, SyntaxError, EOFError, DecompressionBombError...)
        # PIL's messages repeat the file name; keep only what they add.
        detail = str(e).replace(f"'{path}'", "").replace(str(path), "").strip(" :")
        raise WorldError(f"{path}: not a readable PNG image ({type(e).__name__}{': ' + detail if detail else ''})") from None
    if arr.ndim != 3 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise WorldError(f"{path}: empty image")
    key = (arr[..., 0].astype(np.int64) << 16) | (arr[..., 1].astype(np.int64) << 8) | arr[..., 2]
    out = np.full(key.shape, -1, dtype=np.int8)
    for k, code in _RGB_KEY.items():
        out[key == k] = code
    if (out < 0).any():
        r, c = np.argwhere(out < 0)[0]
        raise WorldError(
            f"{path}: pixel (row {r}, col {c}) has colour {tuple(int(v) for v in arr[r, c])}, not a palette colour"
        )
    return out


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise WorldError(f"{path}: invalid TOML ({e})") from None
    except UnicodeDecodeError as e:
        raise WorldError(f"{path}: not UTF-8 text (byte {e.start})") from None
    except OSError as e:
        raise WorldError(f"{path}: unreadable ({e.strerror})") from None
    unknown = sorted(set(data) - WORLD_TOML_KEYS)
    if unknown:
        raise WorldError(f"{path}: unknown key {unknown[0]!r} (known: {', '.join(sorted(WORLD_TOML_KEYS))})")
    return data


def load_world(path: str | os.PathLike[str], name: str | None = None) -> World:
    """Load and validate a world folder. Every fault is a WorldError naming the file."""
    folder = Path(path)
    if not folder.is_dir():
        raise WorldError(f"{folder}: not a world folder")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in (".txt", ".png") and p.is_file())
    if not files:
        raise WorldError(f"{folder}: no variant files (*.txt or *.png)")
    stems: dict[str, Path] = {}
    for p in files:
        if p.stem in stems:
            raise WorldError(f"{p}: variant {p.stem!r} exists as both {stems[p.stem].name} and {p.name}")
        stems[p.stem] = p
    grids = []
    for p in files:
        if p.suffix.lower() == ".png":
            grids.append(parse_png(p))
        else:
            try:
                raw = p.read_bytes()
            except OSError as e:
                raise WorldError(f"{p}: unreadable ({e.strerror})") from None
            grids.append(parse_ascii(raw, str(p)))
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
    meta: dict = {}
    toml_path = folder / "world.toml"
    if toml_path.exists():
        meta = _read_toml(toml_path)
    weights = _weights(meta.get("weights"), [p.stem for p in files], toml_path)
    max_steps = meta.get("max_steps", DEFAULT_MAX_STEPS)
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise WorldError(f"{toml_path}: max_steps must be a positive integer, got {max_steps!r}")
    view = meta.get("view_size", DEFAULT_VIEW_SIZE)
    if isinstance(view, bool) or not isinstance(view, int) or view < 1 or view % 2 == 0:
        raise WorldError(f"{toml_path}: view_size must be a positive odd integer, got {view!r}")
    desc = meta.get("description", "")
    if not isinstance(desc, str):
        raise WorldError(f"{toml_path}: description must be a string")
    return World(
        name=name or folder.name,
        variants=np.stack(grids).astype(np.int8),
        variant_names=tuple(p.stem for p in files),
        weights=weights,
        start=start,
        max_steps=max_steps,
        view_size=view,
        description=desc,
        path=folder.resolve(),
    )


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
    out = []
    for v in vals:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise WorldError(f"{toml_path}: weights must be finite non-negative numbers, got {v!r}")
        out.append(float(v))
    w = np.asarray(out)
    if w.sum() <= 0:
        raise WorldError(f"{toml_path}: weights sum to zero")
    return w / w.sum()


def write_png(cells: np.ndarray, path: Path, *, scale: int = 1) -> None:
    """Write a cell grid as a PNG, one pixel per cell (or ``scale`` x ``scale`` pixels), atomically."""
    from PIL import Image

    from .io_utils import atomic_path

    img = PALETTE[np.asarray(cells, dtype=np.int64)]
    if scale > 1:
        img = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
    with atomic_path(path) as tmp:
        Image.fromarray(img, mode="RGB").save(tmp, format="PNG")


def export_world(world: World, dest: Path, fmt: str = "png") -> list[Path]:
    """Write every variant of ``world`` into ``dest`` as ``png`` or ``txt``, plus its world.toml."""
    import json

    from .io_utils import atomic_write_text

    if fmt not in ("png", "txt", "ascii"):  # before creating anything
        raise WorldError(f"unknown export format {fmt!r} (known: png, txt)")
    dest.mkdir(parents=True, exist_ok=True)
    out = []
    for v, stem in enumerate(world.variant_names):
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
        atomic_write_text(dest / "world.toml", "\n".join(lines) + "\n")
    return out
