"""Reading and writing one variant file: ASCII text or a PNG of one pixel per cell, each read with a
size cap and checked against the limits (``mtrlx.limits``) before any cell is decoded; the world
folder's file list (refused by count before any file is read) and its ``world.toml``.
"""

from __future__ import annotations

import io
import os
import struct
import warnings
from pathlib import Path

import numpy as np

from mtrlx import limits
from mtrlx.errors import WorldError
from mtrlx.worlds.cells import _CHAR_TO_CODE, _RGB_KEY, CHARS, PALETTE

# "generated": the parameters of a generated world (mtrlx.worlds.generate), kept for provenance only.
# "test": the variant stems held out from everything that learns (docs/generalisation.md).
WORLD_TOML_KEYS = {"description", "weights", "max_steps", "view_size", "generated", "test"}
VARIANT_SUFFIXES = (".txt", ".png")


def parse_ascii(text: str | bytes, source: str, first_line: int = 1) -> np.ndarray:
    """Parse one ASCII variant into an ``(H, W)`` int8 code array, or raise WorldError. ``first_line``:
    the line number of the text's first row in its file (a block of a ``variants.grids`` file)."""
    if isinstance(text, bytes):
        raw_bytes = text
        try:
            text = raw_bytes.decode("utf-8")
        except UnicodeDecodeError as e:
            # Say where, as line:column like the other text faults (column in bytes of that line).
            lno = raw_bytes.count(b"\n", 0, e.start) + first_line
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
        raise WorldError(f"{source}:{first_line}: empty first row")
    limits.check_size(source, len(lines), width)  # before the per-row work
    rows = []
    for i, raw in enumerate(lines, start=first_line):
        line = raw.rstrip("\r")
        if len(line) != width:
            raise WorldError(f"{source}:{i}: row has {len(line)} cells, expected {width} (as in {'row 1' if first_line == 1 else f'line {first_line}'})")
        codes = np.frombuffer(line.encode("utf-32-le"), dtype=np.uint32)
        bad = np.flatnonzero((codes > 255) | (_CHAR_TO_CODE[np.minimum(codes, 255)] < 0))
        if bad.size:
            j = int(bad[0])
            raise WorldError(
                f"{source}:{i}:{j + 1}: unknown cell character {line[j]!r} (known: {' '.join(CHARS)})"
            )
        rows.append(_CHAR_TO_CODE[codes].astype(np.int8))
    return np.stack(rows)


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_header_size(data: bytes) -> tuple[int, int] | None:
    """``(height, width)`` from a PNG's IHDR chunk (the first 24 bytes), or None if it has none."""
    if len(data) >= 24 and data[:8] == PNG_SIGNATURE and data[12:16] == b"IHDR":
        width, height = struct.unpack(">II", data[16:24])
        return height, width
    return None


def parse_png(path: Path, data: bytes | None = None) -> np.ndarray:
    """Parse a PNG variant (one RGB pixel per cell, exact palette colours).

    ``data`` is the file's bytes (read with the size cap by ``load_world``). The image size is taken
    from the header and checked against the limits before any pixel is decoded; only the PNG decoder
    is tried (Pillow would otherwise open any format it knows, whatever the suffix), and Pillow's own
    decompression-bomb warning is an error here rather than a line on stderr.
    """
    if data is None:
        data = read_variant_bytes(path)
    size = png_header_size(data)
    if size is not None:
        limits.check_size(str(path), *size)
    from PIL import Image  # only now: a refusal by the header costs no import
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data), formats=["PNG"]) as im:
                limits.check_size(str(path), im.size[1], im.size[0])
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


def read_variant_bytes(path: Path) -> bytes:
    """A variant file's bytes, refused by its size alone over MTRLX_MAX_FILE_BYTES."""
    from mtrlx.io_utils import read_bounded

    return read_bounded(path, limits.max_file_bytes(), limits.ENV_FILE_BYTES, what="variant file", error=WorldError)


def read_world_toml(path: Path) -> dict:
    """A world.toml read with the TOML size cap; an unknown key is refused naming the known ones."""
    from mtrlx.io_utils import read_toml_bounded

    data = read_toml_bounded(path, error=WorldError)
    unknown = sorted(set(data) - WORLD_TOML_KEYS)
    if unknown:
        raise WorldError(f"{path}: unknown key {unknown[0]!r} (known: {', '.join(sorted(WORLD_TOML_KEYS))})")
    return data


#: The values of ``evaluate --split``.
SPLITS = ("all", "train", "test")


def check_test_split(raw: object, stems: tuple[str, ...] | list[str], where: str) -> tuple[str, ...]:
    """``world.toml``'s ``test`` as a tuple of stems, or a one-line WorldError naming ``where``:
    a list of distinct known variant stems that leaves at least one variant to train on."""
    if raw is None:
        return ()
    if not isinstance(raw, (list, tuple)) or not all(isinstance(x, str) for x in raw):
        raise WorldError(f"{where}: test must be a list of variant stems, e.g. test = [\"{stems[0]}\"]")
    seen: set[str] = set()
    for x in raw:
        if x not in stems:
            raise WorldError(f"{where}: test names unknown variant {x!r} (variants: {', '.join(stems)})")
        if x in seen:
            raise WorldError(f"{where}: test names variant {x!r} twice")
        seen.add(x)
    if len(seen) >= len(stems):
        raise WorldError(f"{where}: test holds out all {len(stems)} variants; leave at least one to train on")
    return tuple(x for x in stems if x in seen)  # file order: the same split however it is written


def variant_files(folder: Path) -> list[Path]:
    """The variant files (``*.txt``, ``*.png``) of a world folder, sorted by name; refused by their
    count alone (more than MTRLX_MAX_VARIANTS) before any is read, and the scan stops there."""
    limit = limits.max_variants()
    found: list[Path] = []
    try:
        with os.scandir(folder) as it:
            for entry in it:
                if os.path.splitext(entry.name)[1].lower() in VARIANT_SUFFIXES and entry.is_file():
                    found.append(Path(entry.path))
                    if len(found) > limit:
                        limits.check_variant_count(str(folder), len(found), at_least=True)
    except OSError as e:
        raise WorldError(f"{folder}: unreadable folder ({e.strerror or e})") from None
    return sorted(found)


def write_png(cells: np.ndarray, path: Path, *, scale: int = 1) -> None:
    """Write a cell grid as a PNG, one pixel per cell (or ``scale`` x ``scale`` pixels), atomically."""
    from PIL import Image

    from mtrlx.io_utils import atomic_path

    img = PALETTE[np.asarray(cells, dtype=np.int64)]
    if scale > 1:
        img = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
    with atomic_path(path) as tmp:
        Image.fromarray(img, mode="RGB").save(tmp, format="PNG")


def prepare_world_folder(out: str | Path, *, force: bool = False, also: tuple[str, ...] = ()) -> Path:
    """Make ``out`` ready for a written world: refused (one line) when it is a file, or when it holds
    world files (``*.txt``, ``*.png``, ``world.toml``, any name in ``also``) unless ``force``, and
    then those are removed first, so no stale variant lingers beside the new ones."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise WorldError(f"{out}: exists and is not a folder")
    names = ("world.toml", *also)
    old = sorted(q for q in out.glob("*") if q.suffix.lower() in (".txt", ".png") or q.name in names) \
        if out.is_dir() else []
    if old and not force:
        raise WorldError(f"{out}: already holds world files ({old[0].name}); use --force to replace them")
    out.mkdir(parents=True, exist_ok=True)
    for q in old:
        q.unlink()
    return out


def write_ascii_variants(out: Path, names: list[str], variants: np.ndarray, toml: str) -> list[Path]:
    """One ``<stem>.txt`` per variant and ``world.toml``, each written atomically; the paths written."""
    from mtrlx.io_utils import atomic_write_text

    written = []
    for stem, cells in zip(names, variants, strict=True):
        path = out / f"{stem}.txt"
        atomic_write_text(path, "\n".join("".join(CHARS[c] for c in row) for row in cells) + "\n")
        written.append(path)
    atomic_write_text(out / "world.toml", toml)
    written.append(out / "world.toml")
    return written
