"""Tasks never seen in training: the world format's train/test split, the guard that nothing that
learns reads a held-out variant, evaluate --split and per-split report rows, the compositional
hypotheses, and the generator of compositional families (cell by cell)."""

from __future__ import annotations

import itertools
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from mtrlx.cli.app import app
from mtrlx.errors import DataError, MtrlxError, WorldError
from mtrlx.identity import train_digest, world_digest
from mtrlx.registry import get_world
from mtrlx.worlds.world import BLUE, EMPTY, GREEN, RED, START, WALL, YELLOW, load_world

HERE = Path(__file__).parent / "worlds"
COMP = ("comp3", "comp3b")


def _copy(tmp_path: Path, name: str = "comp3", test: str | None = None) -> Path:
    d = tmp_path / name
    shutil.copytree(HERE / name, d)
    if test is not None:
        toml = (d / "world.toml").read_text().splitlines()
        (d / "world.toml").write_text("\n".join([ln for ln in toml if not ln.startswith("test")] + [test]) + "\n")
    return d


def _all_cells(w) -> np.ndarray:
    return np.stack([w.cells(v) for v in range(w.n_variants)])


# ----------------------------------------------------------------------------- the split in the format
@pytest.mark.parametrize("line, says", [
    ('test = ["nope"]', "unknown variant 'nope'"),
    ('test = ["gnl", "gnl"]', "names variant 'gnl' twice"),
    ('test = ["gnl", "gnr", "gwl", "gwr", "ynl", "ynr", "ywl", "ywr"]', "holds out all 8 variants"),
    ('test = "gnl"', "must be a list of variant stems"),
])
def test_bad_splits_are_one_line_errors_naming_the_file(tmp_path: Path, line: str, says: str) -> None:
    d = _copy(tmp_path, test=line)
    with pytest.raises(WorldError) as e:
        load_world(d)
    msg = str(e.value)
    assert says in msg and str(d / "world.toml") in msg and "\n" not in msg


def test_train_world_and_digests() -> None:
    w = load_world(HERE / "comp3")
    assert w.test == ("gwr", "ynl")
    assert w.test_indices.tolist() == [3, 4] and w.train_indices.tolist() == [0, 1, 2, 5, 6, 7]
    tw = w.train_world()
    assert tw.variant_names == ("gnl", "gnr", "gwl", "ynr", "ywl", "ywr") and not tw.has_split
    assert np.array_equal(tw.variants, w.variants[[0, 1, 2, 5, 6, 7]])
    assert np.allclose(tw.weights, 1 / 6) and tw.train_world() is tw
    assert np.allclose(w.split_weights("test"), [0, 0, 0, 0.5, 0.5, 0, 0, 0])
    assert world_digest(w) != train_digest(w) == world_digest(tw)
    # no split: the same object, the same digests as before splits existed
    bw = get_world("bw-h")
    assert bw.train_world() is bw and train_digest(bw) == world_digest(bw)
    assert bw.split_weights("all") is bw.weights and bw.split_weights("train") is bw.weights
    with pytest.raises(WorldError, match="no test split"):
        bw.split_weights("test")


def test_env_draws_from_the_split_and_all_is_unchanged() -> None:
    from mtrlx.env import BatchedGridEnv

    w = load_world(HERE / "comp3")
    seeds = list(range(300))
    drawn = {s: BatchedGridEnv(w, 300, split=s).reset(seed=seeds)[1]["variant"] for s in ("all", "train", "test")}
    assert set(drawn["test"].tolist()) == {3, 4}
    assert set(drawn["train"].tolist()) == {0, 1, 2, 5, 6, 7}
    assert set(drawn["all"].tolist()) == set(range(8))
    default = BatchedGridEnv(w, 300).reset(seed=seeds)[1]["variant"]
    assert np.array_equal(default, drawn["all"])
    from mtrlx.env import GridWorldEnv

    for split in ("train", "test"):  # the single env draws as the batched core does
        one = GridWorldEnv(w, split=split)
        assert [one.reset(seed=s)[1]["variant"] for s in seeds[:40]] == drawn[split][:40].tolist()


# ----------------------------------------------------------------------------- nothing that learns sees a test variant


def test_collectors_and_trainers_never_build_a_test_variant(env_worlds: list, tmp_path: Path) -> None:
    from mtrlx.agents.explore import directed_collect
    from mtrlx.data.collect import collect
    from mtrlx.learned.rl2 import RL2Config, RL2Trainer

    w = load_world(HERE / "comp3")
    held = set(w.test)
    ds = collect(w, 64, 0)
    assert ds.meta["variant_names"] == list(w.train_world().variant_names)
    assert ds.meta["held_out"] == ["gwr", "ynl"] and ds.meta["train_digest"] == train_digest(w)
    # every sample's seen cells are those of its own train variant
    tw = w.train_world()
    truth = _all_cells(tw)[ds.variants]
    from mtrlx.worlds.world import rgb_to_cells

    seen_cells = rgb_to_cells(ds.float_images())
    seen_cells[seen_cells == START] = EMPTY
    m = ds.masks > 0
    assert (seen_cells[m] == truth[m]).all()
    directed_collect(w, _all_cells(w), 16, 0)  # even aimed at every variant's cells
    RL2Trainer(w, RL2Config(steps=1, num_envs=8, n_steps=4, n_minibatches=2, hidden=8)).update()
    assert env_worlds and all(not (held & set(names)) for names in env_worlds), env_worlds


def test_ppo_never_builds_a_test_variant(env_worlds: list, tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3", reason="needs the `rl` extra: pip install -e '.[rl]'")
    from mtrlx.learned.train import TrainConfig, train_policy

    w = load_world(HERE / "comp3")
    train_policy(w, TrainConfig(algo="ppo", steps=64, num_envs=8, n_steps=8, batch_size=32, n_epochs=1),
                 tmp_path / "ppo.zip")
    assert env_worlds and all(not (set(w.test) & set(names)) for names in env_worlds), env_worlds


def test_a_model_of_another_split_is_refused_in_one_line(tmp_path: Path) -> None:
    from mtrlx.data.collect import collect, load_dataset, save_dataset
    from mtrlx.models.checkpoint import check_world

    w = load_world(HERE / "comp3")
    other = load_world(_copy(tmp_path, test='test = ["gnl"]'))
    meta = {"world": "comp3", "world_digest": train_digest(w), "train_variants": list(w.train_world().variant_names)}
    check_world(meta, w, tmp_path / "rbm_seed0.pt", "mtrlx train-vae")  # its own split: accepted
    with pytest.raises(DataError) as e:
        check_world(meta, other, tmp_path / "rbm_seed0.pt", "mtrlx train-vae")
    assert "another split" in str(e.value) and "\n" not in str(e.value)
    p = tmp_path / "ds.npz"
    save_dataset(collect(w, 8, 0), p)
    with pytest.raises(DataError, match="another split") as e:
        load_dataset(p, other)
    assert "\n" not in str(e.value)


# ----------------------------------------------------------------------------- evaluate and report per split
def test_evaluate_split_column_and_report_rows(tmp_path: Path) -> None:
    from mtrlx.evaluate.runner import evaluate, summarize

    w = load_world(HERE / "comp3")
    test = evaluate(w, "bayes", episodes=12, seed=3, split="test")
    assert (test["split"] == "test").all() and set(test["variant"]) <= {3, 4}
    assert (test["outcome"] == "success").all()
    both = evaluate(w, "random", episodes=40, seed=3)
    assert list(both.columns[:7]) == ["world", "agent", "seed", "episode", "variant", "variant_name", "split"]
    assert (both["split"] == np.where(both["variant"].isin([3, 4]), "test", "train")).all()
    s = summarize(pd.concat([test, evaluate(w, "bayes", episodes=12, seed=3, split="train")]))
    assert sorted(s["world"]) == ["comp3 [test]", "comp3 [train]"]
    plain = evaluate(get_world("bw-h"), "random", episodes=4, seed=0)
    assert "split" not in plain.columns  # worlds without a split: the CSV of before
    res = CliRunner().invoke(app, ["evaluate", "--agent", "random", "--world", "bw-h", "--split", "test", "-n", "2",
                                   "--out", str(tmp_path / "x.csv")])
    assert res.exit_code == 2 and "no test split" in res.output and not (tmp_path / "x.csv").exists()


# ----------------------------------------------------------------------------- compositional hypotheses
@pytest.mark.parametrize("name", COMP)
def test_product_hypotheses_add_exactly_the_held_out_maps(name: str) -> None:
    from mtrlx.models.factors import product_hypotheses

    w = load_world(HERE / name)
    tw = w.train_world()
    cells, prior = _all_cells(tw), np.asarray(tw.weights)
    out, p, fac = product_hypotheses(cells, prior)
    assert fac.n_factors == 3 and len(out) == 8
    assert np.array_equal(out[:6], cells)  # the data's own states first, unchanged
    truth = _all_cells(w)
    got = {w.variant_names[int(np.flatnonzero((truth == m).all((1, 2)))[0])] for m in out[6:]}
    assert got == set(w.test)
    # the prior: the product of the factors' marginals (each factor on in 3 of the 6 train maps)
    assert np.allclose(p, 1 / 8)


def test_product_hypotheses_leave_one_factor_worlds_alone() -> None:
    from mtrlx.models.factors import product_hypotheses

    for name in ("bw-e", "bw-h", "quad", "tri", "steps4", "detour", "doorway", "peek"):
        w = get_world(name)
        cells, prior = _all_cells(w), np.asarray(w.weights)
        out, p, fac = product_hypotheses(cells, prior)
        assert out is cells and p is prior, (name, fac.reason)
    # two factors that always change together are one factor: nothing is composed
    w = load_world(HERE / "comp3")
    c = _all_cells(w)[[0, 1, 6, 7]]  # colour and site always equal: gnl gnr ywl ywr
    out, _, fac = product_hypotheses(c, np.full(4, 0.25))
    assert out is c


def test_mtrl_bayes_on_composed_hypotheses_reaches_the_floor_on_held_out_variants() -> None:
    from mtrlx.agents.mtrl_bayes import MTRLBayesAgent
    from mtrlx.evaluate.runner import evaluate
    from mtrlx.models.factors import product_hypotheses

    w = load_world(HERE / "comp3")
    tw = w.train_world()
    composed = product_hypotheses(_all_cells(tw), np.asarray(tw.weights))[:2]
    c = evaluate(w, "mtrl-bayes", episodes=40, seed=5, split="test", agent=MTRLBayesAgent(w, hypotheses=composed))
    ref = evaluate(w, "bayes", episodes=40, seed=5, split="test")
    assert (c["variant"] == ref["variant"]).all()  # paired: the same held-out episodes
    assert (c["outcome"] == "success").all() and c["fallback"].sum() == 0
    assert c["steps"].mean() <= 1.05 * ref["steps"].mean()


# ----------------------------------------------------------------------------- the generator
def test_compositional_family_cell_by_cell() -> None:
    from mtrlx.worlds.compose import ComposeParams, compose, covers_pairs

    c = compose(ComposeParams(height=28, width=40, factors=4, test=3, seed=2))
    lay = c.layout
    assert len(c.names) == 16 and len(set(c.names)) == 16 and len(c.test) == 3
    codes = np.array(list(itertools.product((0, 1), repeat=4)))
    keep = [i for i, n in enumerate(c.names) if n not in c.test]
    assert covers_pairs(codes[keep])
    cl, cr = lay["side_walls"]
    mid, g = 14, lay["goal_side"]
    for v, (cb, name) in enumerate(zip(codes, c.names, strict=True)):
        m = c.variants[v]
        assert name == "gy"[cb[0]] + "tb"[cb[1]] + "ns"[cb[2]] + "ab"[cb[3]]
        d = lay["door_rows"][cb[1]]
        for col in (cl, cr):  # the side walls: wall everywhere but the doorway
            assert (m[d: d + 3, col] == EMPTY).all()
            assert (np.delete(m[:, col], range(d, d + 3)) == WALL).all()
        sr, sc = lay["marker_sites"][cb[2]]
        assert (m[sr: sr + 2, sc: sc + 4] == (GREEN, YELLOW)[cb[0]]).all()
        other = lay["marker_sites"][1 - cb[2]]
        assert (m[other[0]: other[0] + 2, other[1]: other[1] + 4] == EMPTY).all()
        left, right = (BLUE, RED) if cb[0] == 0 else (RED, BLUE)
        assert (m[mid - 1: mid + 2, 0:g] == left).all() and (m[mid - 1: mid + 2, 40 - g:] == right).all()
        r = lay["segment_rows"][cb[3]]
        assert (m[r, : lay["segment_len"]] == WALL).all() and (m[r, 40 - lay["segment_len"]:] == WALL).all()
        assert m[tuple(lay["start"])] == START and (m == START).sum() == 1
    again = compose(ComposeParams(height=28, width=40, factors=4, test=3, seed=2))
    assert np.array_equal(again.variants, c.variants) and again.test == c.test


def test_cli_generates_checked_families_and_refuses_ignorable_factors(tmp_path: Path) -> None:
    from mtrlx.agents.floors import factor_effects

    runner = CliRunner()
    for k, n in ((3, 2), (4, 3)):
        out = tmp_path / f"k{k}"
        res = runner.invoke(app, ["worlds", "generate", "--factors", str(k), "--test", str(n), "--seed", "7",
                                  "--out", str(out)])
        assert res.exit_code == 0, res.output
        w = load_world(out)
        assert w.n_variants == 2**k and len(w.test) == n and w.shape == (28, 40)
        first = (out / "world.toml").read_bytes()
        runner.invoke(app, ["worlds", "generate", "--factors", str(k), "--test", str(n), "--seed", "7",
                            "--out", str(out), "--force"])
        assert (out / "world.toml").read_bytes() == first
    # a factor no optimal walk depends on (a wall cell in a corner nobody needs) is found out
    w = load_world(HERE / "comp3")
    cells = w.variants.copy()
    cells = np.concatenate([cells, cells])
    cells[8:, 27, 39] = WALL
    from mtrlx.worlds.world import World

    names = tuple(n + "0" for n in w.variant_names) + tuple(n + "1" for n in w.variant_names)
    big = World(name="x", variants=cells, variant_names=names, weights=np.full(16, 1 / 16), start=w.start,
                max_steps=250)
    codes = np.array([[*(0 if ch in "gnl" else 1 for ch in n[:3]), int(n[3])] for n in names])
    eff = factor_effects(big, codes)
    assert eff["matters"] == [True, True, True, False] and all(eff["success"])
    for bad in (["--factors", "5"], ["--factors", "3", "--test", "6"], ["--test", "2"]):
        res = runner.invoke(app, ["worlds", "generate", *bad, "--out", str(tmp_path / "bad")])
        assert res.exit_code == 2 and not (tmp_path / "bad").exists(), res.output


def test_hand_made_worlds_every_factor_changes_a_floor() -> None:
    from mtrlx.agents.floors import factor_effects

    for name, zero in (("comp3", "gnl"), ("comp3b", "gte")):
        w = load_world(HERE / name)
        codes = np.array([[int(ch != z) for ch, z in zip(n, zero, strict=True)] for n in w.variant_names])
        eff = factor_effects(w, codes)
        assert eff["matters"] == [True, True, True] and all(eff["success"]), (name, eff)
    with pytest.raises(MtrlxError):
        load_world(HERE / "comp3").split_weights("nope")


def test_a_chimeric_state_is_set_aside_not_trusted() -> None:
    from mtrlx.models.factors import product_hypotheses

    w = load_world(HERE / "comp3")
    tw = w.train_world()
    cells = _all_cells(tw)
    chimera = cells[0].copy()  # gnl with the right doorway open as well: no variant has two doorways
    chimera[18, 24:27] = EMPTY
    withc = np.concatenate([cells, chimera[None]])
    out, p, fac = product_hypotheses(withc, np.full(7, 1 / 7))
    truth = _all_cells(w)
    assert all((out == truth[v]).all((1, 2)).any() for v in range(w.n_variants))  # every variant, held out too
    assert fac.outliers == (6,) and (out[-1] == chimera).all() and np.isclose(p[-1], 1 / 7)


def test_a_complete_product_sets_no_state_aside() -> None:
    # code8-skew: three marker bits and 8 goals, every combination a state. Setting two true states
    # aside used to leave six in which each goal looked like a function of two bits, and two
    # chimeras were drawn with a product prior (docs/robustness.md); the states are the hypotheses.
    from mtrlx.models.factors import product_hypotheses

    w = load_world(HERE / "code8-skew")
    cells = _all_cells(w)
    prior = np.asarray(w.weights, dtype=np.float64)
    out, p, fac = product_hypotheses(cells, prior)
    assert out is cells and p is prior and fac.outliers == ()


def test_the_clique_search_stops_at_its_budget() -> None:
    # a complete graph of 30 nodes has C(30, 6) = 593,775 6-cliques: the search visits 1,000 nodes
    from math import comb

    from mtrlx.models.factors import _cliques

    adj = ~np.eye(30, dtype=bool)
    budget = [1000]
    got = list(_cliques(adj, 6, budget=budget))
    assert budget[0] < 0 and 0 < len(got) < comb(30, 6)
    assert got == sorted(got) and all(len(set(c)) == 6 for c in got)
    assert len(list(_cliques(adj[:8, :8], 3))) == comb(8, 3)  # unbounded where the graph is small
