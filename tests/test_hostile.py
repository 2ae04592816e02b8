"""Hostile and oversized input (issue 13): every case is built in tmp_path, handed to the CLI as a
user would (`mtrlx worlds show`, `mtrlx evaluate --agent bayes --episodes 5`, `mtrlx report`), and
must be refused with exit 2 and one line, no traceback, by the limits of mtrlx.limits. Large files
are sparse (their size is all that is read); nothing large is committed. Time and memory of each
refusal are measured by benchmarks/hostile_input.py, not here."""

from __future__ import annotations

import shutil
import struct
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import WORLDS
from typer.testing import CliRunner

from mtrlx import limits
from mtrlx.cli.app import app
from mtrlx.errors import MtrlxError, WorldError
from mtrlx.io_utils import read_bounded, read_toml_bounded
from mtrlx.worlds.visibility import dilate_view, informative_cells, start_component
from mtrlx.worlds.world import WALL, indistinguishable_pair, load_world, view_offsets

MB = 1 << 20


def png_claiming(width: int, height: int) -> bytes:
    """A structurally valid PNG (signature, IHDR, a tiny IDAT, IEND) whose header claims
    ``width x height`` RGB pixels: a few dozen bytes that would decode to width x height x 3."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\x00" * 64)) + chunk(b"IEND", b"")


def sparse(path: Path, size: int) -> Path:
    """A file of ``size`` bytes made instantly (a hole): only its size is ever looked at."""
    with open(path, "wb") as f:
        f.truncate(size)
    return path


def bw_h(dest: Path, toml: str | None = None) -> Path:
    """A copy of the shipped BW-H world (optionally with another world.toml) to spoil."""
    shutil.copytree(WORLDS / "bw-h", dest)
    if toml is not None:
        (dest / "world.toml").write_text(toml)
    return dest


def case_huge_png(d: Path) -> Path:
    w = bw_h(d)
    (w / "c_huge.png").write_bytes(png_claiming(12000, 12000))
    return w


def case_png_over_pillow_bomb(d: Path) -> Path:
    w = bw_h(d)  # beyond Pillow's own DecompressionBombError threshold too
    (w / "c_huge.png").write_bytes(png_claiming(100000, 100000))
    return w


def case_ascii_many_rows(d: Path) -> Path:
    w = bw_h(d)  # under the byte cap, refused by its row count before any row is parsed
    (w / "c_tall.txt").write_bytes(b"S.B\n" * 200_000)
    return w


def case_ascii_over_cap(d: Path) -> Path:
    w = bw_h(d)  # stands in for the 87 MB, 3,000,000-row file: the cap refuses both by size
    sparse(w / "c_tall.txt", limits.max_file_bytes() + 1)
    return w


def case_identical_files(d: Path) -> Path:
    d.mkdir()
    text = (WORLDS / "bw-h" / "a_green.txt").read_bytes()
    for i in range(3000):
        (d / f"v{i:04d}.txt").write_bytes(text)
    return d


def case_huge_txt(d: Path) -> Path:
    d.mkdir()
    sparse(d / "a.txt", 100 * MB)
    return d


def case_huge_png_file(d: Path) -> Path:
    w = bw_h(d)
    with open(w / "c.png", "wb") as f:  # a real PNG header at the front of 100 MB
        f.write(png_claiming(28, 28))
        f.truncate(100 * MB)
    return w


def case_huge_toml(d: Path) -> Path:
    w = bw_h(d)
    sparse(w / "world.toml", 100 * MB)
    return w


TOML = 'description = "x"\n'
# name -> (builder, fragments the one line must hold)
CASES: dict[str, tuple[Callable[[Path], Path], tuple[str, ...]]] = {
    "png header 12000 x 12000": (case_huge_png, ("c_huge.png", "12000 x 12000 cells", "MTRLX_MAX_SIDE")),
    "png header 100000 x 100000": (case_png_over_pillow_bomb, ("c_huge.png", "100000 x 100000", "MTRLX_MAX_SIDE")),
    "ascii 200,000 rows": (case_ascii_many_rows, ("c_tall.txt", "200000 x 3 cells", "MTRLX_MAX_SIDE")),
    "ascii over the byte cap": (case_ascii_over_cap, ("c_tall.txt", "larger than the limit", "MTRLX_MAX_FILE_BYTES")),
    "3000 identical variant files": (case_identical_files, ("more than 256 variant files", "MTRLX_MAX_VARIANTS")),
    "view_size = 999": (lambda d: bw_h(d, "view_size = 999\n"), ("world.toml", "view_size = 999", "57")),
    "max_steps = 10^12": (lambda d: bw_h(d, "max_steps = 1000000000000\n"),
                          ("world.toml", "max_steps = 1000000000000", "3136", "MTRLX_MAX_STEPS")),
    "weights = [1e308, 1e308]": (lambda d: bw_h(d, "weights = [1e308, 1e308]\n"), ("world.toml", "overflow")),
    "weights = [10^400, 1]": (lambda d: bw_h(d, f"weights = [{10**400}, 1]\n"), ("world.toml", "finite")),
    "toml nested 100,000 deep": (lambda d: bw_h(d, "weights = " + "[" * 100_000 + "]" * 100_000 + "\n"),
                                 ("world.toml", "nested too deeply")),
    "100 MB .txt": (case_huge_txt, ("a.txt", "100.0 MiB", "MTRLX_MAX_FILE_BYTES")),
    "100 MB .png": (case_huge_png_file, ("c.png", "100.0 MiB", "MTRLX_MAX_FILE_BYTES")),
    "100 MB world.toml": (case_huge_toml, ("world.toml", "100.0 MiB", "MTRLX_MAX_TOML_BYTES")),
}


def one_line_error(res: object, must: tuple[str, ...]) -> str:
    out = res.stdout + res.stderr  # type: ignore[attr-defined]
    assert res.exit_code == 2, out  # type: ignore[attr-defined]
    assert "Traceback" not in out
    msg = res.stderr.strip()  # type: ignore[attr-defined]
    assert msg.startswith("error: ") and "\n" not in msg, msg
    for m in must:
        assert m in msg, (m, msg)
    return msg


@pytest.mark.parametrize("case", list(CASES))
def test_hostile_world_refused_by_show_and_evaluate(case: str, runner: CliRunner, tmp_path: Path) -> None:
    build, must = CASES[case]
    folder = build(tmp_path / "w")
    one_line_error(runner.invoke(app, ["worlds", "show", str(folder)]), must)
    out = tmp_path / "ep.csv"
    res = runner.invoke(app, ["evaluate", "--agent", "bayes", "--episodes", "5", "--world", str(folder),
                              "--out", str(out), "--runs", str(tmp_path / "runs")])
    one_line_error(res, must)
    assert not out.exists()


def test_duplicates_refused_when_the_count_limit_is_raised(runner: CliRunner, tmp_path: Path) -> None:
    folder = case_identical_files(tmp_path / "w")
    res = runner.invoke(app, ["worlds", "show", str(folder)], env={"MTRLX_MAX_VARIANTS": "5000"})
    one_line_error(res, (str(folder / "v0001.txt"), "identical to v0000.txt"))


def test_same_grid_in_two_formats_refused(runner: CliRunner, tmp_path: Path) -> None:
    folder = bw_h(tmp_path / "w")
    res = runner.invoke(app, ["worlds", "export", str(folder), "--format", "png", "--out", str(tmp_path / "png")])
    assert res.exit_code == 0, res.output
    shutil.copy(tmp_path / "png" / "a_green.png", folder / "c_copy.png")
    one_line_error(runner.invoke(app, ["worlds", "show", str(folder)]), ("c_copy.png", "identical to a_green.txt"))


# A wall (column 3) hides column 4 from every reachable cell when the view is 3 x 3.
HIDDEN_A = "S.B#.\n...#.\n"
HIDDEN_B = "S.B#R\n...#.\n"


@pytest.mark.parametrize("files,must", [
    ({"a.txt": HIDDEN_A, "b.txt": HIDDEN_B, "world.toml": "view_size = 3\n"}, ("b.txt", "cannot be told apart from a.txt")),
    # Behind the goal: the episode ends on entering B, so column 5 is never seen.
    ({"a.txt": "S.B...\n", "b.txt": "S.B..G\n", "world.toml": "view_size = 3\n"}, ("b.txt", "from a.txt")),
    # Other bytes, same cells (CRLF, a trailing blank line): compared as cells, not as bytes.
    ({"a.txt": "S.B\n", "b.txt": "S.B\r\n\n"}, ("b.txt", "identical to a.txt")),
])
def test_variants_no_agent_can_tell_apart_refused(
    files: dict[str, str], must: tuple[str, ...], runner: CliRunner, make_world: Callable[..., Path]
) -> None:
    folder = make_world(files)
    one_line_error(runner.invoke(app, ["worlds", "show", str(folder)]), must)


@pytest.mark.parametrize("files", [
    # The same hidden column is in view with the default 5-wide window: accepted.
    {"a.txt": HIDDEN_A, "b.txt": HIDDEN_B},
    # A marker seen across a wall that no path gets round (view 5 from the start).
    {"a.txt": "S#G\n.#.\nB#.\n", "b.txt": "S#Y\n.#.\nB#.\n"},
    # View 1 sees only the agent's own cell, but a wall is felt as a bump (the position stays).
    {"a.txt": "S.B\n", "b.txt": "S#B\n", "world.toml": "view_size = 1\n"},
])
def test_variants_an_agent_can_tell_apart_load(files: dict[str, str], make_world: Callable[..., Path]) -> None:
    w = load_world(make_world(files))
    assert w.n_variants == 2


@pytest.mark.parametrize("name", sorted(p.name for p in WORLDS.iterdir() if p.is_dir()))
def test_shipped_worlds_within_limits_and_distinct(name: str) -> None:
    # Every world in worlds/ (BW-E, BW-H, quad and any added later) loads under the default limits.
    w = load_world(WORLDS / name)
    assert indistinguishable_pair(w.variants, w.start, w.view_size) is None
    assert w.view_size <= limits.max_view(*w.shape) and w.max_steps <= limits.max_steps_bound(*w.shape)


def test_world_made_in_code_is_held_to_the_same_rules() -> None:
    from mtrlx.worlds.world import World

    base = load_world(WORLDS / "bw-h")
    twice = np.stack([base.variants[0], base.variants[0]])
    with pytest.raises(WorldError, match="variant 'b'.*identical to 'a'"):
        World(name="made", variants=twice, variant_names=("a", "b"), weights=np.array([0.5, 0.5]), start=base.start)
    with pytest.raises(WorldError, match="view_size = 999"):
        World(name="made", variants=base.variants, variant_names=base.variant_names, weights=base.weights,
              start=base.start, view_size=999)


def test_limits_raised_deliberately_by_environment(make_world: Callable[..., Path],
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    wide = make_world({"a.txt": "S" + "." * 298 + "B\n", "world.toml": "max_steps = 5000\n"})
    with pytest.raises(WorldError, match="1 x 300 cells.*MTRLX_MAX_SIDE"):
        load_world(wide)
    monkeypatch.setenv("MTRLX_MAX_SIDE", "300")
    with pytest.raises(WorldError, match="max_steps = 5000 is more than the limit of 1200"):
        load_world(wide)
    monkeypatch.setenv("MTRLX_MAX_STEPS", "5000")
    w = load_world(wide)
    assert w.shape == (1, 300) and w.max_steps == 5000


@pytest.mark.parametrize("value", ["abc", "0", "-3", "1e3"])
def test_bad_limit_value_is_one_line(value: str, runner: CliRunner) -> None:
    res = runner.invoke(app, ["worlds", "show", "bw-h"], env={"MTRLX_MAX_SIDE": value})
    one_line_error(res, ("MTRLX_MAX_SIDE", "not a positive integer"))


# ----------------------------------------------------------------------------- other inputs


def test_report_refuses_enormous_and_foreign_csv(runner: CliRunner, tmp_path: Path) -> None:
    eps = tmp_path / "episodes"
    eps.mkdir()
    sparse(eps / "big.csv", limits.max_csv_bytes() + 1)
    one_line_error(runner.invoke(app, ["report", "--episodes-dir", str(eps), "--out", str(tmp_path / "r")]),
                   ("big.csv", "larger than the limit", "MTRLX_MAX_CSV_BYTES"))
    (eps / "big.csv").unlink()
    (eps / "foreign.csv").write_text("name,price\n" + "widget,3\n" * 1000)
    one_line_error(runner.invoke(app, ["report", "--episodes-dir", str(eps), "--out", str(tmp_path / "r")]),
                   ("foreign.csv", "not an mtrlx episode CSV"))
    assert not (tmp_path / "r").exists()


def test_evaluate_read_csv_bounded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from mtrlx.evaluate.runner import read_csv

    p = tmp_path / "x.csv"
    p.write_text("name,price\nwidget,3\n")
    with pytest.raises(MtrlxError, match="not an episode CSV"):
        read_csv(p)
    monkeypatch.setenv("MTRLX_MAX_CSV_BYTES", "10")
    with pytest.raises(MtrlxError, match="larger than the limit.*MTRLX_MAX_CSV_BYTES"):
        read_csv(p)


def test_bounded_readers(tmp_path: Path) -> None:
    p = tmp_path / "exp.toml"
    p.write_text('name = "sweep"\nseeds = [0, 1]\n')
    assert read_toml_bounded(p) == {"name": "sweep", "seeds": [0, 1]}
    with pytest.raises(MtrlxError, match="exp.toml: TOML file of 30 bytes is larger than the limit of 10 bytes"):
        read_toml_bounded(p, limit=10)
    p.write_text("seeds = [0,\n")
    with pytest.raises(MtrlxError, match="exp.toml: invalid TOML"):
        read_toml_bounded(p)
    with pytest.raises(MtrlxError, match="not a regular file"):
        read_bounded(tmp_path, 10, "X")
    with pytest.raises(MtrlxError, match="unreadable"):
        read_bounded(tmp_path / "missing", 10, "X")


# ----------------------------------------------------------------------------- visibility against a reference


def _bfs(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    seen = np.zeros_like(free)
    seen[start] = True
    todo = [start]
    while todo:
        r, c = todo.pop()
        for rr, cc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
            if 0 <= rr < free.shape[0] and 0 <= cc < free.shape[1] and free[rr, cc] and not seen[rr, cc]:
                seen[rr, cc] = True
                todo.append((rr, cc))
    return seen


def _seen_by_offsets(mask: np.ndarray, view: int) -> np.ndarray:
    out = np.zeros_like(mask)
    for r, c in np.argwhere(mask):
        for dr, dc in view_offsets(view):
            if 0 <= r + dr < mask.shape[0] and 0 <= c + dc < mask.shape[1]:
                out[r + dr, c + dc] = True
    return out


def test_reachability_and_view_match_plain_loops() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        h, w = (int(x) for x in rng.integers(1, 12, 2))
        free = rng.random((h, w)) < rng.random()
        start = (int(rng.integers(h)), int(rng.integers(w)))
        free[start] = True
        comp = start_component(free, start)
        np.testing.assert_array_equal(comp, _bfs(free, start))
        view = 2 * int(rng.integers(0, 5)) + 1
        np.testing.assert_array_equal(dilate_view(comp, view), _seen_by_offsets(comp, view))


def test_long_maze_reachability() -> None:
    # A 256 x 256 serpentine: one path of ~33,000 cells (a BFS would take as many layers).
    n = 256
    free = np.ones((n, n), dtype=bool)
    for r in range(1, n, 2):
        free[r, :] = False
        free[r, n - 1 if (r // 2) % 2 == 0 else 0] = True
    comp = start_component(free, (0, 0))
    assert comp.sum() == free.sum() == 128 * 256 + 128
    cells = np.where(free, 0, WALL).astype(np.int8)
    seen = informative_cells(cells != WALL, (0, 0), 3)
    assert seen.all()  # every wall row is next to a corridor
