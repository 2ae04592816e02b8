"""Generated world families (mtrlx.worlds.generate, `mtrlx worlds generate`) and the size-derived VAE."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mtrlx.cli.app import app
from mtrlx.errors import WorldError
from mtrlx.models.rbm import hidden_for_states
from mtrlx.models.vae import MaskedConvVAE, VAEConfig
from mtrlx.worlds.generate import PLACEMENTS, FamilyParams, check_cells, check_world, generate, generate_world
from mtrlx.worlds.world import BLUE, MARKERS, RED, START, WALL, load_world

params_st = st.builds(
    FamilyParams,
    height=st.integers(16, 72), width=st.integers(16, 72), variants=st.integers(2, 16),
    marker=st.sampled_from(PLACEMENTS), walls=st.integers(-1, 3), seed=st.integers(0, 2**31),
    goals=st.one_of(st.none(), st.integers(2, 16)),
)
NO_ROOM = ("do not fit", "no room for")


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(params_st)
def test_generated_worlds_are_valid_and_reproducible(p: FamilyParams) -> None:
    if p.goals is not None and p.goals > p.variants:
        with pytest.raises(WorldError, match="goals must be in"):
            generate(p)
        return
    try:
        gen = generate(p)
    except WorldError as e:
        # The only refusals: too small for the asked goals or walls, never at the paper's size or above.
        assert any(s in str(e) for s in NO_ROOM), str(e)
        assert min(p.height, p.width) < 28 or p.walls > 1
        return
    with tempfile.TemporaryDirectory() as d:
        a, b = Path(d) / "a", Path(d) / "b"
        generate_world(p, a)
        generate_world(p, b)
        assert _files(a) == _files(b)  # same seed, same bytes
        w = load_world(a)
    assert w.shape == (p.height, p.width) and w.n_variants == p.variants
    assert w.max_steps == (p.max_steps or round(200 * (p.height + p.width) / 56))
    check_world(w)  # reachability and "differ only where they should", re-checked from the files
    cells = np.asarray(w.variants)
    should = np.isin(cells, (*MARKERS, RED, BLUE)).any(0)
    assert np.array_equal(w.distinguishing_mask(), should)
    assert ((cells == WALL).any() > 0) == (p.n_walls() > 0)
    assert np.array_equal(cells, gen.variants)
    assert len(gen.goal_blocks) == (p.goals or p.variants)


def test_placements_mean_what_they_say() -> None:
    for seed in range(3):
        for where in PLACEMENTS:
            g = generate(FamilyParams(height=56, width=56, variants=4, marker=where, seed=seed))
            w_start = np.zeros((56, 56), dtype=bool)
            r0, c0 = g.start
            w_start[max(0, r0 - 2):r0 + 3, max(0, c0 - 2):c0 + 3] = True
            rows = np.nonzero(g.marker_cells.any(1))[0]
            goal_rows = [r for r, _, _ in g.goal_blocks]
            assert min(goal_rows) > r0 and min(goal_rows) > rows.max()  # goals below start and marker
            in_view = (w_start & g.marker_cells).any()
            if where == "on-the-way":
                assert in_view and rows.min() > r0  # between the start and the goals, seen at once
            elif where == "behind":
                assert not in_view and rows.max() < r0  # away from the goals
            else:
                cols = np.nonzero(g.marker_cells.any(0))[0]
                assert not in_view and (cols.min() == 0 or cols.max() == 55) and rows.min() <= r0 <= rows.max()


def test_variants_have_distinct_markers_and_one_good_goal_each() -> None:
    g = generate(FamilyParams(height=28, width=28, variants=16, walls=1, seed=5))
    assert len(g.goal_blocks) == 16 and len(set(g.names)) == 16
    blue_goal = []
    for v in range(16):
        cells = g.variants[v]
        blues = [i for i, (r, c, s) in enumerate(g.goal_blocks) if (cells[r:r + s, c:c + s] == BLUE).all()]
        assert len(blues) == 1
        blue_goal.append(blues[0])
    assert sorted(blue_goal) == list(range(16))  # every goal is the good one of exactly one variant
    markers = {g.variants[v][g.marker_cells].tobytes() for v in range(16)}
    assert len(markers) == 16


def test_different_seeds_differ() -> None:
    a = generate(FamilyParams(height=40, width=40, variants=8, walls=2, seed=1))
    b = generate(FamilyParams(height=40, width=40, variants=8, walls=2, seed=2))
    assert not np.array_equal(a.variants, b.variants)


def test_check_cells_catches_broken_worlds() -> None:
    g = generate(FamilyParams(height=28, width=28, variants=2, walls=1, seed=0))
    offs = load_world_offsets()
    ok = g.variants.copy()
    check_cells(ok, g.start, offs, source="w")
    bad = ok.copy()
    bad[1, 10, 3] = WALL if bad[1, 10, 3] != WALL else 0  # walls differ between variants
    with pytest.raises(WorldError, match="walls or start differ"):
        check_cells(bad, g.start, offs, source="w")
    bad = ok.copy()
    bad[:, g.marker_cells] = bad[0][g.marker_cells]  # both variants show the same marker
    with pytest.raises(WorldError, match="same in every variant|same marker"):
        check_cells(bad, g.start, offs, source="w")
    bad = ok.copy()
    r, c = g.start
    bad[:, r + 1, :] = WALL  # wall the start in from below (marker above it is still seen)
    bad[:, r + 1, c] = WALL
    bad[:, r - 1:r + 2, c - 1] = WALL
    bad[:, r - 1:r + 2, c + 1] = WALL
    bad[:, r - 1, c] = WALL
    with pytest.raises(WorldError, match="cannot be reached|shows the marker"):
        check_cells(bad, g.start, offs, source="w")
    bad = ok.copy()
    bad[1, r + 3, c] = RED  # a cell that differs but is no goal block of every variant
    with pytest.raises(WorldError, match="not in the same places|differs"):
        check_cells(bad, g.start, offs, source="w")


def load_world_offsets() -> np.ndarray:
    from mtrlx.worlds.world import view_offsets

    return view_offsets(5)


def test_bad_parameters_are_refused_before_writing(tmp_path: Path) -> None:
    for kw, msg in ((dict(variants=17), "variants must be"), (dict(marker="above"), "unknown marker placement"),
                    (dict(height=300), "height must be"), (dict(width=8), "width must be"),
                    (dict(height=16, width=16, variants=16), "do not fit")):
        with pytest.raises(WorldError, match=msg):
            generate_world(FamilyParams(**kw), tmp_path / "w")
        assert not (tmp_path / "w").exists()


def test_cli_generate(runner, tmp_path: Path) -> None:
    out = tmp_path / "fam"
    args = ["worlds", "generate", "--out", str(out), "--height", "30", "--width", "44", "--variants", "5",
            "--marker", "side", "--walls", "1", "--seed", "7"]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    w = load_world(out)
    assert w.shape == (30, 44) and w.n_variants == 5 and w.max_steps == 264
    toml = (out / "world.toml").read_text()
    assert 'family = "marker-goals"' in toml and "seed = 7" in toml and 'marker = "side"' in toml
    first = _files(out)
    r = runner.invoke(app, args)  # an existing world is not overwritten silently
    assert r.exit_code == 2 and "--force" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, [*args, "--force"])
    assert r.exit_code == 0 and _files(out) == first
    r = runner.invoke(app, ["worlds", "generate", "--out", str(tmp_path / "x"), "--variants", "1"])
    assert r.exit_code == 2 and "variants must be in 2..16" in r.output
    r = runner.invoke(app, ["worlds", "show", str(out), "--variant", "0"])
    assert r.exit_code == 0


# ----------------------------------------------------------------------------- every stage at any size

# state_dict shapes of the 28 x 28 networks before the architecture was derived from H x W: the
# paper worlds' models must not change.
SHAPES_28 = {
    "enc_conv.0.weight": (8, 4, 3, 3), "enc_conv.0.bias": (8,), "enc_conv.2.weight": (16, 8, 3, 3),
    "enc_conv.2.bias": (16,), "enc_fc.weight": (64, 784), "enc_fc.bias": (64,), "enc_mu.weight": (2, 64),
    "enc_mu.bias": (2,), "enc_logsig.weight": (2, 64), "enc_logsig.bias": (2,), "dec_fc1.weight": (64, 2),
    "dec_fc1.bias": (64,), "dec_dense.weight": (2352, 64), "dec_dense.bias": (2352,),
}
SHAPES_28_ORIGINAL_CONV = {
    "enc_conv.0.weight": (64, 4, 5, 5), "enc_conv.3.weight": (128, 64, 5, 5), "enc_fc.weight": (64, 6272),
    "dec_fc2.weight": (6272, 64), "dec_convs.0.weight": (64, 128, 5, 5), "dec_convs.1.weight": (3, 64, 5, 5),
}


def test_vae_at_28_is_unchanged() -> None:
    m = MaskedConvVAE(28, 28, VAEConfig())
    assert {k: tuple(v.shape) for k, v in m.state_dict().items()} == SHAPES_28
    o = MaskedConvVAE(28, 28, VAEConfig.original(decoder="conv"))
    got = {k: tuple(v.shape) for k, v in o.state_dict().items()}
    assert {k: got[k] for k in SHAPES_28_ORIGINAL_CONV} == SHAPES_28_ORIGINAL_CONV
    assert not any(k.startswith("enc_conv.6") for k in got)
    # and the same initial weights as a fixed two-level network
    torch.manual_seed(3)
    a = MaskedConvVAE(28, 28, VAEConfig()).state_dict()
    torch.manual_seed(3)
    b = MaskedConvVAE(28, 28, VAEConfig(max_grid=None)).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize(("size", "levels"), [(16, 2), (28, 2), (56, 3), (112, 4), (200, 5)])
def test_vae_levels_follow_the_size(size: int, levels: int) -> None:
    m = MaskedConvVAE(size, size + 3, VAEConfig(decoder="hybrid"))
    assert len(m.channels) == levels and max(m.sizes[-1]) <= 8
    x = torch.zeros(2, 3, size, size + 3)
    mu, _ = m.encode(x, torch.zeros(2, size, size + 3))
    assert mu.shape == (2, 2) and m.decode(mu).shape == (2, 3, size, size + 3)


def test_rbm_hidden_units_from_variants() -> None:
    for v in range(2, 17):
        assert hidden_for_states(v) == math.ceil(math.log2(v))


def test_generated_start_is_the_files_start(tmp_path: Path) -> None:
    g = generate(FamilyParams(height=56, width=56, variants=3, marker="behind", seed=2))
    generate_world(g.params, tmp_path / "w")
    w = load_world(tmp_path / "w")
    assert w.start == g.start and (np.asarray(w.variants)[:, g.start[0], g.start[1]] == START).all()


def test_56x56_world_through_the_whole_pipeline(runner, tmp_path: Path) -> None:
    """Generate, collect, train-vae, train-rbm, evaluate mtrl0 on a 56 x 56 world, all through the CLI."""
    import pandas as pd

    world = str(tmp_path / "gen56")
    runs = str(tmp_path / "runs")
    steps = [
        ["worlds", "generate", "--out", world, "--size", "56", "--variants", "2", "--seed", "0"],
        ["collect", "--world", world, "--episodes", "300", "--runs", runs],
        ["train-vae", "--world", world, "--epochs", "10", "--lr", "0.01", "--runs", runs],
        ["train-rbm", "--world", world, "--epochs", "10", "--restarts", "1", "--runs", runs],
        # the paper's 40 value-iteration sweeps reach ~40 cells; the goals are ~50 steps away here
        ["evaluate", "--agent", "mtrl0", "--world", world, "--episodes", "10", "--option", "iters=100",
         "--runs", runs, "--out", str(tmp_path / "ep.csv")],
    ]
    for args in steps:
        r = runner.invoke(app, args)
        assert r.exit_code == 0, (args[0], r.output)
    import json

    rbm = json.loads((Path(runs) / "gen56" / "rbm_seed0.json").read_text())
    assert rbm["n_hidden"] == 1
    df = pd.read_csv(tmp_path / "ep.csv")
    assert len(df) == 10 and (df["iters"] == 100).all()
    assert (df["outcome"] == "success").mean() >= 0.8


def test_generation_respects_the_limits(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("MTRLX_MAX_SIDE", "40")
    with pytest.raises(WorldError, match="height must be in 16..40"):
        generate(FamilyParams(height=56, width=28))
    monkeypatch.setenv("MTRLX_MAX_VARIANTS", "4")
    with pytest.raises(WorldError, match="variants must be in 2..4"):
        generate(FamilyParams(variants=5))
    with pytest.raises(WorldError, match="max_steps"):
        generate(FamilyParams(max_steps=10**6))


@pytest.mark.parametrize(("size", "agent", "suffix"), [(56, "mtrl-info", ".gif"), (112, "oracle", ".png")])
def test_render_at_large_sizes(tmp_path: Path, size: int, agent: str, suffix: str) -> None:
    from mtrlx.analysis.render import render_episode

    generate_world(FamilyParams(height=size, width=size, variants=2, marker="behind", seed=1), tmp_path / "w")
    w = load_world(tmp_path / "w")
    opts: dict[str, object] = {"iters": round(40 * 2 * size / 56)}
    if agent != "oracle":
        opts["posterior"] = "exact"
    out = tmp_path / f"ep{suffix}"
    s = render_episode(w, agent, out, seed=0, options=opts, scale=2)
    assert s["outcome"] == "success"
    from PIL import Image

    with Image.open(out) as im:
        assert im.size[1] >= 2 * size and im.size[0] >= 2 * size  # the whole map, scale pixels per cell
        if suffix == ".gif":
            assert getattr(im, "n_frames", 1) > 1  # animated


@pytest.mark.parametrize("variants", [12, 16])
def test_bayes_at_many_variants_on_a_generated_world(tmp_path: Path, variants: int) -> None:
    """The belief planner over 12 and 16 variant files: it looks at the marker, then goes to the good goal.

    Two goal blocks (``goals=2``): with one goal per variant the goals tell the variants apart one at a
    time and the reachable beliefs exceed the planner's subset budget (a one-line refusal)."""
    from mtrlx.evaluate.runner import evaluate

    generate_world(FamilyParams(height=28, width=28, variants=variants, goals=2, marker="behind", seed=3),
                   tmp_path / "w")
    w = load_world(tmp_path / "w")
    df = evaluate(w, "bayes", episodes=32, seed=0, batch_size=32)
    orc = evaluate(w, "oracle", episodes=32, seed=0, batch_size=32)
    assert df["variant"].nunique() >= 10  # many variants really played
    assert (df["outcome"] == "success").mean() >= 0.95
    # it must walk behind the start to the marker first: longer than the oracle, far from a timeout
    assert orc["steps"].mean() < df["steps"].mean() < 2 * orc["steps"].mean()
