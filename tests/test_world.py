"""World files: the shipped worlds against an independent layout, ASCII/PNG equivalence, any size,
validation of broken folders (via the CLI: one line, exit 2, no traceback) and property tests."""

from __future__ import annotations

import io
import string
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import WORLDS
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from PIL import Image
from typer.testing import CliRunner

from mtrlx.cli.app import app
from mtrlx.errors import WorldError
from mtrlx.worlds.world import (
    BLUE,
    CHARS,
    CYAN,
    EMPTY,
    GREEN,
    MAGENTA,
    PALETTE,
    RED,
    START,
    WALL,
    YELLOW,
    cells_to_rgb,
    export_world,
    indistinguishable_pair,
    load_world,
    rgb_to_cells,
)

# ----------------------------------------------------------------------------- independent layouts


def _blank() -> np.ndarray:
    return np.full((28, 28), EMPTY, dtype=np.int8)


def bw_layout(kind: str, variant: str) -> np.ndarray:
    """BW-E / BW-H written out from the paper's layouts, independently of the world files."""
    g = _blank()
    if kind == "bw-e":
        g[2:5, 11:17] = GREEN if variant == "A" else YELLOW
        g[0, 14] = START
    else:
        g[0:2, 11:17] = GREEN if variant == "A" else YELLOW
        g[7, 14] = START
    left, right = (RED, BLUE) if variant == "A" else (BLUE, RED)
    g[25:28, 0:3] = left
    g[25:28, 25:28] = right
    return g


def quad_layout(marker: int) -> np.ndarray:
    """The project's four-variant world (not in the paper): its world.toml says the marker names the
    good corner (green top-left, yellow top-right, cyan bottom-left, magenta bottom-right), the other
    three corners are red; marker rows 8-9, cols 11-16, start (14, 14) as BW's blocks are drawn."""
    g = _blank()
    corners = [(slice(0, 3), slice(0, 3)), (slice(0, 3), slice(25, 28)),
               (slice(25, 28), slice(0, 3)), (slice(25, 28), slice(25, 28))]
    good = {GREEN: 0, YELLOW: 1, CYAN: 2, MAGENTA: 3}[marker]
    for i, (rs, cs) in enumerate(corners):
        g[rs, cs] = BLUE if i == good else RED
    g[8:10, 11:17] = marker
    g[14, 14] = START
    return g


EXPECTED = {
    "bw-e": ([bw_layout("bw-e", "A"), bw_layout("bw-e", "B")], ("a_green", "b_yellow"), (0, 14)),
    "bw-h": ([bw_layout("bw-h", "A"), bw_layout("bw-h", "B")], ("a_green", "b_yellow"), (7, 14)),
    "quad": ([quad_layout(m) for m in (GREEN, YELLOW, CYAN, MAGENTA)],
             ("a_green", "b_yellow", "c_cyan", "d_magenta"), (14, 14)),
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_shipped_world_matches_independent_layout(name: str) -> None:
    w = load_world(WORLDS / name)
    grids, names, start = EXPECTED[name]
    assert w.variant_names == names
    assert w.start == start
    assert w.shape == (28, 28)
    assert w.max_steps == 200 and w.view_size == 5
    np.testing.assert_allclose(w.weights, np.full(len(names), 1 / len(names)))
    for v, g in enumerate(grids):
        diff = np.argwhere(w.variants[v] != g)
        assert diff.size == 0, f"{name} variant {v}: first differing cell {tuple(diff[0])}"
    # Only the marker and the goals differ between variants.
    marker = 18 if name == "bw-e" else 12
    goals = 36 if name == "quad" else 18
    assert w.distinguishing_mask().sum() == marker + goals


def test_bw_variant_a_semantics() -> None:
    # Variant A: green marker, left goal red, right goal blue (the paper's BW-E / BW-H), for both worlds.
    for name in ("bw-e", "bw-h"):
        w = load_world(WORLDS / name)
        a = w.variants[0]
        assert a[26, 1] == RED and a[26, 26] == BLUE and GREEN in a
        b = w.variants[1]
        assert b[26, 1] == BLUE and b[26, 26] == RED and YELLOW in b


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_ascii_and_png_forms_load_identical(name: str, runner: CliRunner, tmp_path: Path) -> None:
    w = load_world(WORLDS / name)
    out = tmp_path / f"{name}-png"
    res = runner.invoke(app, ["worlds", "export", name, "--format", "png", "--out", str(out)])
    assert res.exit_code == 0, res.output
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs == [f"{s}.png" for s in w.variant_names]
    for p in out.glob("*.png"):
        with Image.open(p) as im:
            assert im.mode == "RGB" and im.size == (28, 28)  # one pixel per cell
    w2 = load_world(out)
    assert w2.variants.dtype == w.variants.dtype
    np.testing.assert_array_equal(w2.variants, w.variants)
    assert w2.variant_names == w.variant_names
    np.testing.assert_array_equal(w2.weights, w.weights)
    assert (w2.start, w2.max_steps, w2.view_size, w2.description) == (w.start, w.max_steps, w.view_size, w.description)
    # ...and back to text.
    out3 = tmp_path / f"{name}-txt"
    res = runner.invoke(app, ["worlds", "export", str(out), "--format", "txt", "--out", str(out3)])
    assert res.exit_code == 0, res.output
    for v, stem in enumerate(w.variant_names):
        assert (out3 / f"{stem}.txt").read_text() == (WORLDS / name / f"{stem}.txt").read_text()
        del v


def test_export_into_own_folder_refused(runner: CliRunner, make_world: Callable[..., Path]) -> None:
    f = make_world({"a.txt": "S.B\n"})
    res = runner.invoke(app, ["worlds", "export", str(f), "--format", "png", "--out", str(f)])
    assert res.exit_code == 2 and "own folder" in res.stderr


def test_png_palette_colours() -> None:
    # the world-file format's 8-bit values (README "Add a world"), and the float palette round-trips through rgb_to_cells.
    expect = {EMPTY: (0, 0, 0), START: (255, 255, 255), WALL: (128, 128, 128), RED: (255, 0, 0),
              BLUE: (0, 0, 255), GREEN: (0, 255, 0), YELLOW: (255, 255, 0), CYAN: (0, 255, 255),
              MAGENTA: (255, 0, 255)}
    for code, rgb in expect.items():
        assert tuple(int(x) for x in PALETTE[code]) == rgb
    assert CHARS == ".S#RBGYCM"
    codes = np.arange(9, dtype=np.int8).reshape(3, 3)
    np.testing.assert_array_equal(rgb_to_cells(cells_to_rgb(codes)), codes)


SMALL = "#.......B\n..#.#....\n.S#.#.R..\n..###....\n.........\n"


def test_small_non_square_world_with_walls(make_world: Callable[..., Path]) -> None:
    f = make_world({"v.txt": SMALL, "world.toml": "max_steps = 7\nview_size = 3\n"})
    w = load_world(f)
    assert w.shape == (5, 9) and w.start == (2, 1) and w.max_steps == 7 and w.view_size == 3
    assert w.variants[0][0, 0] == WALL and w.variants[0][0, 8] == BLUE and w.variants[0][2, 6] == RED
    assert len(w.offsets) == 5  # 3x3 minus corners


def test_crlf_and_trailing_blank_lines_accepted(make_world: Callable[..., Path]) -> None:
    a = load_world(make_world({"a.txt": SMALL}))
    b = load_world(make_world({"a.txt": SMALL.replace("\n", "\r\n") + "\n\n"}))
    c = load_world(make_world({"a.txt": SMALL.rstrip("\n")}))
    np.testing.assert_array_equal(a.variants, b.variants)
    np.testing.assert_array_equal(a.variants, c.variants)


def test_weights_list_and_table(make_world: Callable[..., Path]) -> None:
    files = {"a.txt": "S.B\n", "b.txt": "SRB\n", "c.txt": "SBR\n"}
    w = load_world(make_world({**files, "world.toml": "weights = [1, 2, 1]\n"}))
    np.testing.assert_allclose(w.weights, [0.25, 0.5, 0.25])
    w = load_world(make_world({**files, "world.toml": "[weights]\nb = 3\nc = 1\n"}))
    np.testing.assert_allclose(w.weights, [0.0, 0.75, 0.25])


# ----------------------------------------------------------------------------- validation


def _png_bytes(rgb: np.ndarray, mode: str = "RGB") -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.asarray(rgb, dtype=np.uint8), mode=mode).save(buf, format="PNG")
    return buf.getvalue()


def _png_of(text: str) -> bytes:
    codes = np.array([[CHARS.index(ch) for ch in row] for row in text.split()], dtype=np.int64)
    return _png_bytes(PALETTE[codes])


def _huge_png() -> bytes:
    """Just a PNG header claiming 100000 x 100000 pixels: refused by the size in its header."""
    import struct
    import zlib

    def chunk(t: bytes, d: bytes) -> bytes:
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", 100000, 100000, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IEND", b"")


_ODD = PALETTE[np.array([[START, 0, BLUE]])].copy()
_ODD[0, 1] = (1, 2, 3)
_RGBA = np.concatenate([PALETTE[np.array([[START, 0, BLUE]])], np.full((1, 3, 1), 255, np.uint8)], axis=2)
_RGBA[0, 2, 3] = 10
OK = "S.B\n"
OK2 = "SB.\n"  # a second variant an agent can tell from OK

# name -> (files, the file the message must name, fragments the message must hold)
BROKEN: dict[str, tuple[dict[str, str | bytes], str, tuple[str, ...]]] = {
    "unequal rows": ({"a.txt": "S.B\n..\n"}, "a.txt", (":2:", "row has 2 cells, expected 3")),
    "unknown char": ({"a.txt": "S.B\n.x.\n"}, "a.txt", (":2:2:", "'x'")),
    "tab char": ({"a.txt": "S.B\n.\t.\n"}, "a.txt", (":2:2:", "'\\t'")),
    "form feed is not a line break": ({"a.txt": "S.\x0cB\n"}, "a.txt", (":1:3:", "'\\x0c'")),
    "not utf-8": ({"a.txt": b"S.B\n.\xff.\n"}, "a.txt", (":2:2:", "not UTF-8", "0xff")),
    "empty txt": ({"a.txt": ""}, "a.txt", ("empty file",)),
    "unknown png colour": ({"a.png": _png_bytes(_ODD)}, "a.png", ("pixel (row 0, col 1)", "(1, 2, 3)")),
    "transparent png": ({"a.png": _png_bytes(_RGBA, "RGBA")}, "a.png", ("pixel (row 0, col 2)", "transparent")),
    "no start": ({"a.txt": "..B\n"}, "a.txt", ("no start cell",)),
    "several starts": ({"a.txt": "S.B\n.S.\n"}, "a.txt", ("2 start cells", "line 1 col 1", "line 2 col 2")),
    "several starts png": ({"a.png": _png_of("S.B .S.")}, "a.png", ("2 start cells", "pixel (row 1, col 1)")),
    "start moves": ({"a.txt": "S.B\n", "b.txt": ".SB\n"}, "b.txt", ("start cell at line 1 col 2 differs from a.txt",)),
    "no success cell": ({"a.txt": OK, "b.txt": "S.R\n"}, "b.txt", ("no success cell",)),
    # The odd one out is blamed, whichever sorts first; on a tie the smaller (a row is missing).
    "sizes differ": ({"a.txt": OK, "b.txt": "S.B\n...\n"}, "a.txt", ("size 1x3 differs from b.txt (2x3)",)),
    "row missing in the first file": ({"a.txt": OK, "b.txt": "S.B\n...\n", "c.txt": "SBB\n...\n"}, "a.txt",
                                      ("size 1x3 differs from b.txt (2x3)",)),
    "row added in the last file": ({"a.txt": OK, "b.txt": "SBB\n", "c.txt": "S.B\n...\n"}, "c.txt",
                                   ("size 2x3 differs from a.txt (1x3)",)),
    "empty folder": ({}, "", ("no variant files",)),
    "only a toml": ({"world.toml": "max_steps = 3\n"}, "", ("no variant files",)),
    "greyscale png": ({"a.png": _png_bytes(np.zeros((2, 2)), "L")}, "a.png", ("mode L", "not RGB")),
    "random bytes png": ({"a.png": bytes(range(256)) * 3}, "a.png", ("not a readable PNG image",)),
    "huge png header": ({"a.png": _huge_png()}, "a.png", ("100000 x 100000 cells", "MTRLX_MAX_SIDE")),
    "truncated png": ({"a.png": _png_of("S.B")[:40]}, "a.png", ("not a readable PNG image",)),
    "stem twice": ({"a.txt": OK, "a.png": _png_of("S.B")}, "a.txt", ("'a'", "both a.png and a.txt")),
    "toml unknown key": ({"a.txt": OK, "world.toml": "max_step = 3\n"}, "world.toml", ("unknown key 'max_step'",)),
    "toml weights count": ({"a.txt": OK, "world.toml": "weights = [1, 2]\n"}, "world.toml",
                           ("2 entries for 1 variants",)),
    "toml weights negative": ({"a.txt": OK, "b.txt": OK2, "world.toml": "weights = [1, -1]\n"}, "world.toml",
                              ("non-negative", "-1")),
    "toml weights zero": ({"a.txt": OK, "b.txt": OK2, "world.toml": "weights = [0, 0.0]\n"}, "world.toml",
                          ("sum to zero",)),
    "toml weights text": ({"a.txt": OK, "world.toml": "weights = ['x']\n"}, "world.toml", ("'x'",)),
    "toml weights nan": ({"a.txt": OK, "world.toml": "weights = [nan]\n"}, "world.toml", ("finite",)),
    "toml weights scalar": ({"a.txt": OK, "world.toml": "weights = 1\n"}, "world.toml", ("list or a table",)),
    "toml weights unknown stem": ({"a.txt": OK, "world.toml": "[weights]\nb = 1\n"}, "world.toml",
                                  ("unknown variant 'b'",)),
    "toml max_steps zero": ({"a.txt": OK, "world.toml": "max_steps = 0\n"}, "world.toml", ("max_steps", "0")),
    "toml max_steps float": ({"a.txt": OK, "world.toml": "max_steps = 1.5\n"}, "world.toml", ("max_steps", "1.5")),
    "toml max_steps text": ({"a.txt": OK, "world.toml": "max_steps = 'ten'\n"}, "world.toml", ("max_steps", "ten")),
    "toml max_steps bool": ({"a.txt": OK, "world.toml": "max_steps = true\n"}, "world.toml", ("max_steps",)),
    "toml view even": ({"a.txt": OK, "world.toml": "view_size = 4\n"}, "world.toml", ("view_size", "odd")),
    "toml description": ({"a.txt": OK, "world.toml": "description = 3\n"}, "world.toml", ("description",)),
    "toml invalid": ({"a.txt": OK, "world.toml": "max_steps = = 3\n"}, "world.toml", ("invalid TOML", "line 1")),
    "toml unterminated": ({"a.txt": OK, "world.toml": "weights = [1,\n"}, "world.toml", ("invalid TOML",)),
    "toml not utf-8": ({"a.txt": OK, "world.toml": b"description = '\xff'\n"}, "world.toml", ("not UTF-8",)),
}


def _check_one_line_error(res: object, must: tuple[str, ...]) -> str:
    exit_code = res.exit_code  # type: ignore[attr-defined]
    out = res.stdout + res.stderr  # type: ignore[attr-defined]
    assert exit_code == 2, out
    assert "Traceback" not in out
    msg = res.stderr.strip()  # type: ignore[attr-defined]
    assert "\n" not in msg, msg
    assert msg.startswith("error: ")
    for m in must:
        assert m in msg, (m, msg)
    return msg


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_broken_world_refused_via_cli(case: str, runner: CliRunner, make_world: Callable[..., Path]) -> None:
    files, fname, must = BROKEN[case]
    folder = make_world(files, name="broken_" + case.replace(" ", "_"))
    res = runner.invoke(app, ["worlds", "show", str(folder)])
    msg = _check_one_line_error(res, must)
    assert str(folder / fname).rstrip("/") in msg
    with pytest.raises(WorldError):
        load_world(folder)


def test_missing_folder_refused(runner: CliRunner, tmp_path: Path) -> None:
    missing = tmp_path / "nope" / "world"
    res = runner.invoke(app, ["worlds", "show", str(missing)])
    _check_one_line_error(res, (str(missing), "no such world folder"))
    with pytest.raises(WorldError, match="not a world folder"):
        load_world(missing)


def test_file_instead_of_folder_refused(runner: CliRunner, tmp_path: Path) -> None:
    f = tmp_path / "a.txt"
    f.write_text(OK)
    res = runner.invoke(app, ["worlds", "show", str(f)])
    _check_one_line_error(res, (str(f), "not a world folder"))


def test_broken_world_via_subprocess(make_world: Callable[..., Path]) -> None:
    # The installed entry point path (python -m mtrlx.cli.app) behaves the same as the CliRunner.
    import subprocess
    import sys

    folder = make_world({"a.txt": "S.B\n.x.\n"})
    p = subprocess.run([sys.executable, "-m", "mtrlx.cli", "worlds", "show", str(folder)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{folder / 'a.txt'}:2:2:" in lines[0], p.stderr


# ----------------------------------------------------------------------------- properties

JUNK = CHARS + " \t\r\n\x0b\x0c\x1c\x85\u2028x#é\x00"


def _load_or_world_error(files: dict[str, bytes]) -> None:
    with tempfile.TemporaryDirectory() as d:
        for k, v in files.items():
            (Path(d) / k).write_bytes(v)
        try:
            w = load_world(d)
        except WorldError as e:
            assert "\n" not in str(e) and "\r" not in str(e), repr(str(e))
            return
        # Whatever loads satisfies the invariants the env relies on.
        assert w.variants.ndim == 3 and (w.variants == START).sum() == w.n_variants
        assert (w.variants == BLUE).any(axis=(1, 2)).all()


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=300), st.sampled_from(["a.txt", "a.png"]))
def test_random_bytes_load_or_world_error(data: bytes, fname: str) -> None:
    _load_or_world_error({fname: data})


@settings(max_examples=100, deadline=None)
@given(st.lists(st.text(alphabet=JUNK, min_size=0, max_size=8), min_size=0, max_size=6),
       st.lists(st.text(alphabet=CHARS, min_size=3, max_size=3), min_size=0, max_size=3))
def test_random_grids_load_or_world_error(rows: list[str], rows2: list[str]) -> None:
    files = {"a.txt": "\n".join(rows).encode("utf-8")}
    if rows2:
        files["b.txt"] = "\n".join(rows2).encode("utf-8")
    _load_or_world_error(files)


def start_of(g: np.ndarray) -> tuple[int, int]:
    r, c = np.argwhere(g == START)[0]
    return int(r), int(c)


@st.composite
def valid_worlds(draw: st.DrawFn) -> list[np.ndarray]:
    """1-3 variants of one random size (any, non-square included) sharing a start, each with a goal."""
    h = draw(st.integers(1, 7))
    w = draw(st.integers(2 if h == 1 else 1, 7))
    start, goal = draw(st.permutations(range(h * w)))[:2]
    out = []
    for _ in range(draw(st.integers(1, 3))):
        flat = draw(st.lists(st.sampled_from([c for c in range(9) if c != START]), min_size=h * w, max_size=h * w))
        g = np.array(flat, dtype=np.int8).reshape(h, w)
        g.flat[start] = START
        g.flat[goal] = BLUE
        out.append(g)
    return out


@settings(max_examples=60, deadline=None)
@given(valid_worlds())
def test_valid_grids_round_trip_ascii_png(gs: list[np.ndarray]) -> None:
    with tempfile.TemporaryDirectory() as d:
        src, dst, back = Path(d) / "src", Path(d) / "png", Path(d) / "txt"
        src.mkdir()
        for i, g in enumerate(gs):
            (src / f"v{i}.txt").write_text("\n".join("".join(CHARS[c] for c in row) for row in g) + "\n")
        # Random variants may be impossible to tell apart (refused, see tests/test_hostile.py).
        assume(indistinguishable_pair(np.stack(gs), start_of(gs[0]), 5) is None)
        w = load_world(src)
        np.testing.assert_array_equal(w.variants, np.stack(gs))
        export_world(w, dst, "png")
        w2 = load_world(dst)
        np.testing.assert_array_equal(w2.variants, w.variants)
        assert w2.start == w.start and w2.variant_names == w.variant_names
        export_world(w2, back, "txt")
        for i in range(len(gs)):
            assert (back / f"v{i}.txt").read_text() == (src / f"v{i}.txt").read_text()


def test_junk_alphabet_is_printable_in_messages() -> None:
    # Guard for the property test above: every junk char has a one-line repr.
    assert all("\n" not in repr(ch) for ch in JUNK + string.printable)


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 5), st.integers(1, 5), st.data())
def test_random_png_images_load_or_world_error(h: int, w: int, data: st.DataObject) -> None:
    # Mostly palette colours (so that some images load), with the odd foreign colour.
    colours = [tuple(int(v) for v in c) for c in PALETTE] + [(1, 2, 3), (128, 128, 127)]
    px = data.draw(st.lists(st.sampled_from(colours), min_size=h * w, max_size=h * w))
    img = np.array(px, dtype=np.uint8).reshape(h, w, 3)
    mode = data.draw(st.sampled_from(["RGB", "RGBA", "P", "L"]))
    im = Image.fromarray(img, mode="RGB")
    im = im.convert(mode) if mode != "RGB" else im
    buf = io.BytesIO()
    im.save(buf, format="PNG")
    _load_or_world_error({"a.png": buf.getvalue()})


def test_mixed_txt_and_png_variants(make_world: Callable[..., Path]) -> None:
    w = load_world(make_world({"a.txt": "S.B\n", "b.png": _png_of("SBR")}))
    assert w.variant_names == ("a", "b")
    np.testing.assert_array_equal(w.variants[1], [[START, BLUE, RED]])


def test_export_of_world_made_in_code_keeps_settings(tmp_path: Path) -> None:
    from mtrlx.worlds.world import World

    base = load_world(WORLDS / "bw-h")
    w = World(name="made", variants=base.variants.copy(), variant_names=base.variant_names,
              weights=np.array([0.25, 0.75]), start=base.start, max_steps=50, view_size=3,
              description='a "quoted" \\ world')
    export_world(w, tmp_path / "out", "txt")
    w2 = load_world(tmp_path / "out")
    np.testing.assert_array_equal(w2.variants, w.variants)
    np.testing.assert_allclose(w2.weights, w.weights)
    assert (w2.max_steps, w2.view_size, w2.description) == (50, 3, 'a "quoted" \\ world')
    with pytest.raises(WorldError, match="unknown export format"):
        export_world(w, tmp_path / "never", "gif")
    assert not (tmp_path / "never").exists()
