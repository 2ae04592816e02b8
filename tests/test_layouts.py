"""Families of layouts (mtrlx.worlds.layouts, `worlds generate --layouts N --test M`) and the
multi-variant world file (mtrlx.worlds.grids, `variants.grids`): the generator's contract cell by
cell, reproducibility, round trips through every format, hostile multi-variant files refused in one
line naming the file and line, and the belief planners' one-line refusal past what they can hold."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mtrlx import limits
from mtrlx.cli.app import app
from mtrlx.errors import MtrlxError, WorldError
from mtrlx.worlds.grids import GRIDS_FILE, format_grids, read_grids
from mtrlx.worlds.layouts import (
    SITES,
    LayoutParams,
    check_layout,
    generate_layouts,
    site_corners,
    write_family,
)
from mtrlx.worlds.world import BLUE, GREEN, RED, START, WALL, YELLOW, export_world, load_world


def _one_line(res: object, *must: str) -> str:
    out = res.stdout + res.stderr  # type: ignore[attr-defined]
    assert res.exit_code == 2, out  # type: ignore[attr-defined]
    assert "Traceback" not in out
    msg = res.stderr.strip()  # type: ignore[attr-defined]
    assert msg.startswith("error: ") and "\n" not in msg, msg
    for m in must:
        assert m in msg, (m, msg)
    return msg


def test_layouts_keep_the_family_contract_cell_by_cell() -> None:
    p = LayoutParams(layouts=24, test=6, seed=11)
    fam = generate_layouts(p)
    v = fam.variants
    assert v.shape == (24, 28, 28) and len(set(fam.names)) == 24
    assert (v[:, 2, 14] == START).all() and (v == START).sum() == 24  # one start, shared
    corners = site_corners(p)
    walls = v == WALL
    assert len({w.tobytes() for w in walls}) == 12  # twelve wall patterns, each in both colours
    for i in range(24):
        c = v[i]
        green = fam.colours[i] == 0
        # the marker's colour names the good goal: green -> left blue, yellow -> right blue
        assert (c[25:, :3] == (BLUE if green else RED)).all() and (c[25:, 25:] == (RED if green else BLUE)).all()
        r, col, m = corners[fam.sites[i]]
        assert (c[r:r + m, col:col + m] == (GREEN if green else YELLOW)).all()
        assert np.isin(c, (GREEN, YELLOW)).sum() == m * m  # exactly the one site
        rows = np.flatnonzero(walls[i].any(1))
        assert 1 <= len(rows) <= 2 and (rows >= 9).all() and (rows <= 22).all()
        for row in rows:  # each wall spans the row but for its doorways
            assert 1 <= (~walls[i, row]).sum() <= 4
        check_layout(c, fam.start, 5, source="x")
    # held out: the train layouts still show every (site, colour)
    train = [i for i, n in enumerate(fam.names) if n not in fam.test]
    assert len(fam.test) == 6 and {(fam.sites[i], fam.colours[i]) for i in train} == {(s, c) for s in range(4) for c in (0, 1)}


def test_layouts_are_reproducible_and_seeded(tmp_path: Path) -> None:
    a, b = generate_layouts(LayoutParams(layouts=10, test=2, seed=5)), generate_layouts(LayoutParams(layouts=10, test=2, seed=5))
    assert np.array_equal(a.variants, b.variants) and a.names == b.names and a.test == b.test
    assert not np.array_equal(a.variants, generate_layouts(LayoutParams(layouts=10, test=2, seed=6)).variants)
    write_family(a, tmp_path / "x")
    write_family(b, tmp_path / "y")
    for f in (GRIDS_FILE, "world.toml"):
        assert (tmp_path / "x" / f).read_bytes() == (tmp_path / "y" / f).read_bytes()


def test_check_layout_refuses_an_unreachable_goal_and_a_late_marker() -> None:
    fam = generate_layouts(LayoutParams(layouts=8, test=0, seed=1))
    c = fam.variants[0].copy()
    c[24, :] = WALL  # seals both goals off
    with pytest.raises(WorldError, match="left goal block cannot be reached"):
        check_layout(c, fam.start, 5, source="x")
    c = np.where(fam.variants[0] == WALL, 0, fam.variants[0]).astype(np.int8)
    check_layout(c, fam.start, 5, source="x", max_goal_moves=40)  # open: every goal cell within 37 moves
    with pytest.raises(WorldError, match="left goal block is 37 moves from the start, more than 35"):
        check_layout(c, fam.start, 5, source="x", max_goal_moves=35)
    c[np.isin(c, (GREEN, YELLOW))] = 0
    c[24, :] = WALL
    c[24, 3] = 0  # the one way down passes the left goal
    c[27, 12] = GREEN  # the marker down there: seen only after a goal could be entered
    with pytest.raises(WorldError, match="not before the nearest goal"):
        check_layout(c, fam.start, 5, source="x")


def test_round_trip_grids_txt_png_cell_by_cell(tmp_path: Path) -> None:
    fam = generate_layouts(LayoutParams(layouts=24, test=6, seed=11))
    write_family(fam, tmp_path / "g")
    w = load_world(tmp_path / "g")
    assert np.array_equal(w.variants, fam.variants) and w.variant_names == fam.names and w.test == fam.test
    assert w.start == fam.start and w.max_steps == 200
    for fmt in ("txt", "png", "grids"):
        export_world(w, tmp_path / fmt, fmt)
        back = load_world(tmp_path / fmt)
        assert np.array_equal(back.variants, w.variants), fmt
        assert back.variant_names == w.variant_names and back.test == w.test and back.start == w.start
    again = load_world(tmp_path / "txt")
    export_world(again, tmp_path / "grids2", "grids")  # folder of files -> one file: the same bytes
    assert (tmp_path / "grids2" / GRIDS_FILE).read_bytes() == (tmp_path / "g" / GRIDS_FILE).read_bytes()


def test_256_layouts_accepted_and_more_refused(runner: CliRunner, tmp_path: Path) -> None:
    out = tmp_path / "w256"
    res = runner.invoke(app, ["worlds", "generate", "--layouts", "256", "--test", "32", "--seed", "3", "--out", str(out)])
    assert res.exit_code == 0, res.output
    w = load_world(out)
    assert w.n_variants == 256 and len(w.test) == 32 and len(w.train_world().variant_names) == 224
    _one_line(runner.invoke(app, ["worlds", "generate", "--layouts", "257", "--out", str(tmp_path / "x")]),
              "--layouts must be in 2..256", "MTRLX_MAX_VARIANTS")
    _one_line(runner.invoke(app, ["worlds", "generate", "--layouts", "10", "--test", "3", "--out", str(tmp_path / "x")]),
              "--test must be in 0..2")
    # the belief planners hold 62 hypotheses: bayes on 256 is refused in one line, before any episode
    res = runner.invoke(app, ["evaluate", "--agent", "bayes", "--world", str(out), "--episodes", "2",
                              "--out", str(tmp_path / "ep.csv"), "--runs", str(tmp_path / "runs")])
    _one_line(res, "at most 62", "256")
    assert not (tmp_path / "ep.csv").exists()


def _grids(tmp_path: Path, text: str | bytes) -> Path:
    d = tmp_path / "m"
    d.mkdir(exist_ok=True)
    (d / GRIDS_FILE).write_bytes(text.encode() if isinstance(text, str) else text)
    return d


A = "> a\nS.B\n...\n"
B = "> b\nS.R\n..B\n"


@pytest.mark.parametrize("text,must", [
    (A + "> b\nS.R\n.XB\n", (f"{GRIDS_FILE}:6:2", "unknown cell character 'X'")),
    (A + "> b\nS.R\n..\n", (f"{GRIDS_FILE}:6", "row has 2 cells, expected 3 (as in line 5)")),
    (A + "> b\n.SR\n..B\n", (f"{GRIDS_FILE}:5:2", "start elsewhere", "line 2 col 1")),
    (A + "> a\nS.R\n..B\n", (f"{GRIDS_FILE}:4", "'a' named twice (first on line 1)")),
    (A + "> b\nS.R\n...\n", (f"{GRIDS_FILE}:5", "no success cell")),
    (A + "> b/../x\nS.R\n..B\n", (f"{GRIDS_FILE}:4", "not a stem")),
    ("S.B\n" + A, (f"{GRIDS_FILE}:1", "rows before the first variant header")),
    (A + "> b\n", (f"{GRIDS_FILE}:4", "has no rows")),
    (A + "> b\nS.R\n..B\n..B\n", (f"{GRIDS_FILE}:5", "is 3x3, the first variant 2x3")),
    (A.encode() + b"> b\nS.\xffR\n..B\n", (f"{GRIDS_FILE}:5:3", "not UTF-8")),
    (A + B.replace("> b", "> a2") + B, ("variant 'b': identical to 'a2'",)),
    (A + B.replace("> b", "> a2") + B.replace("S.R", "SRR"), ()),  # valid: three variants, in file order
])
def test_malformed_grids_refused_naming_file_and_line(runner: CliRunner, tmp_path: Path, text: str | bytes,
                                                       must: tuple[str, ...]) -> None:
    d = _grids(tmp_path, text)
    res = runner.invoke(app, ["worlds", "show", str(d)])
    if not must:
        assert res.exit_code == 0, res.output
        assert load_world(d).variant_names == ("a", "a2", "b")
        return
    _one_line(res, *must)


def test_huge_or_crowded_grids_refused_before_decoding(runner: CliRunner, tmp_path: Path, monkeypatch) -> None:
    d = _grids(tmp_path, "")
    with open(d / GRIDS_FILE, "wb") as f:  # sparse: only its size is ever looked at
        f.truncate(limits.max_grids_bytes() + 1)
    _one_line(runner.invoke(app, ["worlds", "show", str(d)]), GRIDS_FILE, "larger than the limit", "MTRLX_MAX_VARIANTS")
    # 300 headers: refused by their count, before a block is parsed (every block here is broken)
    d = _grids(tmp_path, "".join(f"> v{i}\n?\n" for i in range(300)))
    _one_line(runner.invoke(app, ["worlds", "show", str(d)]), GRIDS_FILE, "300, more than the limit of 256")
    d = _grids(tmp_path, "> a\nS.B\n" + "\n" * 70_000)  # blank lines: refused by their count, before splitting
    _one_line(runner.invoke(app, ["worlds", "show", str(d)]), GRIDS_FILE, "70002 lines, more than 66048")
    # a block taller than MTRLX_MAX_SIDE: refused by its row count
    monkeypatch.setenv("MTRLX_MAX_SIDE", "40")
    d = _grids(tmp_path, "> a\n" + "S.B\n" + "...\n" * 60)
    _one_line(runner.invoke(app, ["worlds", "show", str(d)]), GRIDS_FILE, "61 x 3 cells", "MTRLX_MAX_SIDE")


def test_cli_exports_a_folder_of_files_as_one_grids_file(runner: CliRunner, tmp_path: Path) -> None:
    d = _grids(tmp_path, A + B)
    res = runner.invoke(app, ["worlds", "export", str(d), "--format", "txt", "--out", str(tmp_path / "txt")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "txt" / "a.txt").read_text() == "S.B\n...\n"
    res = runner.invoke(app, ["worlds", "export", str(tmp_path / "txt"), "--format", "grids", "--out", str(tmp_path / "g")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "g" / GRIDS_FILE).read_text() == A + B


def test_grids_and_variant_files_together_refused(runner: CliRunner, tmp_path: Path) -> None:
    d = _grids(tmp_path, A + B)
    (d / "c.txt").write_text("S.B\n.RR\n")
    _one_line(runner.invoke(app, ["worlds", "show", str(d)]), "c.txt", "either variants.grids or variant files")


def test_format_grids_round_trips_and_refuses_a_bad_name(tmp_path: Path) -> None:
    w = load_world(_grids(tmp_path, A + B))
    stems, cells, start = read_grids(w.path / GRIDS_FILE)  # type: ignore[operator]
    assert format_grids(cells, stems) == A + B and start == (0, 0)
    with pytest.raises(MtrlxError, match="not a stem"):
        format_grids(cells, ("a", "b c"))


def test_sites_are_out_of_view_from_the_start() -> None:
    p = LayoutParams()
    start = (2, 14)
    for (r, c, m), name in zip(site_corners(p), SITES, strict=True):
        rows, cols = np.arange(r, r + m), np.arange(c, c + m)
        assert np.abs(cols - start[1]).min() > 2 or np.abs(rows - start[0]).min() > 2, name


def test_collect_on_a_layout_family_draws_train_layouts_only(tmp_path: Path) -> None:
    from mtrlx.data.collect import collect

    fam = generate_layouts(LayoutParams(layouts=24, test=6, seed=11))
    write_family(fam, tmp_path / "w")
    w = load_world(tmp_path / "w")
    ds = collect(w, 60, seed=0, max_steps=30)
    names = ds.meta["variant_names"]
    assert set(names) == set(w.variant_names) - set(w.test) and len(names) == 18
    assert len(set(ds.variants.tolist())) > 12 and int(ds.variants.max()) < 18  # indices into the train layouts


def test_paired_layouts_share_walls_and_site_and_are_held_out_together() -> None:
    fam = generate_layouts(LayoutParams(layouts=24, test=6, seed=11))
    walls = fam.variants == WALL
    for i in range(0, 24, 2):
        assert np.array_equal(walls[i], walls[i + 1]) and fam.sites[i] == fam.sites[i + 1]
        assert {fam.colours[i], fam.colours[i + 1]} == {0, 1}
    held = [fam.names.index(n) for n in fam.test]
    assert {i // 2 for i in held} == {i // 2 for i in held[::2]} and len(held) == 6
    lone = generate_layouts(LayoutParams(layouts=24, test=6, seed=11, paired=False))
    assert sum(np.array_equal(w[0], w[1]) for w in zip(lone.variants[::2] == WALL, lone.variants[1::2] == WALL,
                                                       strict=True)) < 12
