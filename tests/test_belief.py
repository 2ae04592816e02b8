"""The shared belief-space planner (mtrlx.planning.belief): merging, closure, 16 hypotheses, limits."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from mtrlx.agents.bayes import BayesAgent
from mtrlx.errors import MtrlxError
from mtrlx.evaluate.runner import evaluate
from mtrlx.planning.belief import BeliefPlanner, merge_duplicates, success_reachable
from mtrlx.registry import get_world
from mtrlx.worlds.world import BLUE, EMPTY, RED, WALL, load_world


def world_cells(name: str) -> tuple[np.ndarray, np.ndarray, object]:
    w = get_world(name)
    return np.stack([w.cells(v) for v in range(w.n_variants)]), np.asarray(w.weights), w


def test_duplicates_merge_and_change_nothing() -> None:
    cells, prior, w = world_cells("quad")
    base = BeliefPlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1)
    # variant 0 twice, with its weight split: the same planning problem
    dup = np.concatenate([cells, cells[:1]])
    p = np.concatenate([prior, prior[:1]]) * np.array([0.5, 1, 1, 1, 0.5])
    merged = BeliefPlanner.over(dup, p, w.offsets, w.start, epsilon=0.1)
    assert merged.model.n == 4 and list(merged.index) == [0, 1, 2, 3, 0]
    assert merged.expected_steps() == pytest.approx(base.expected_steps(), rel=1e-9)
    c, pr, idx = merge_duplicates(dup, np.ones(5))
    assert c.shape[0] == 4 and pr.tolist() == [2.0, 1.0, 1.0, 1.0] and idx.tolist() == [0, 1, 2, 3, 0]


def test_subsets_are_closed_and_start_from_the_first_window() -> None:
    cells, prior, w = world_cells("bw-h")
    p = BeliefPlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1)
    # BW-H: nothing decisive in the first window, so one start belief that splits into two singletons
    assert sorted(p.subsets.tolist()) == [1, 2, 3]
    assert set(p.init_masks.values()) == {3}
    assert p.lookup(np.array([3, 1, 0, 5])).tolist() == [2, 0, -1, -1]


def test_sixteen_hypotheses(tmp_path: Path) -> None:
    """16 variants (two markers in 4 colours each; the first says which of 4 goal blocks is blue):
    only the subsets that can occur are planned (far fewer than 2**16) and every episode succeeds."""
    folder = tmp_path / "sixteen"
    folder.mkdir()
    for k, (a, b) in enumerate(itertools.product(range(4), range(4))):
        g = [["."] * 20 for _ in range(14)]
        g[1][9], g[1][10] = "GYCM"[a], "GYCM"[b]
        g[5][10] = "S"
        for j in range(4):
            for c in range(j * 5 + 1, j * 5 + 4):
                g[13][c] = "B" if j == a else "R"
        (folder / f"v{k:02d}.txt").write_text("\n".join("".join(r) for r in g) + "\n")
    w = load_world(folder)
    agent = BayesAgent(w)
    assert w.n_variants == 16 and len(agent.subsets) < 200
    df = evaluate(w, "bayes", episodes=64, seed=0, batch_size=64)
    assert (df["outcome"] == "success").mean() >= 0.95
    assert df["variant"].nunique() > 8


def test_too_many_subsets_is_a_clear_error(tmp_path: Path) -> None:
    # 12 variants told apart one goal cell at a time: thousands of subsets can occur
    folder = tmp_path / "piecemeal"
    folder.mkdir()
    for k in range(12):
        rows = ["S" + "." * 23, "." * 24, "." * 24, "." * 24, "".join("B" if j == 2 * k else "R" if j % 2 == 0 else "." for j in range(24))]
        (folder / f"v{k:02d}.txt").write_text("\n".join(rows) + "\n")
    w = load_world(folder)
    cells = np.stack([w.cells(v) for v in range(12)])
    with pytest.raises(MtrlxError, match="belief subsets"):
        BeliefPlanner.over(cells, np.ones(12), w.offsets, w.start, epsilon=0.1, max_subsets=50)


def test_success_reachable() -> None:
    a = np.array([[EMPTY, WALL, BLUE], [EMPTY, WALL, EMPTY], [EMPTY, EMPTY, EMPTY]])
    b = a.copy()
    b[2, 1] = RED  # the only way round is through red
    c = a.copy()
    c[0, 2] = EMPTY  # no blue at all
    assert success_reachable(np.stack([a, b, c]), (0, 0)).tolist() == [True, False, False]


def test_bad_hypotheses_are_refused() -> None:
    cells, prior, w = world_cells("bw-h")
    with pytest.raises(MtrlxError, match="prior"):
        BeliefPlanner.over(cells, np.zeros(2), w.offsets, w.start, epsilon=0.1)
    with pytest.raises(MtrlxError, match="at most 1 distinct"):
        BeliefPlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1, max_hypotheses=1)


def test_checking_only_the_newly_seen_cells_gives_the_same_belief() -> None:
    """``consistent_new`` (what the belief agents call each step) against ``consistent`` on every
    seen cell, along growing seen maps of each variant of a world, starting from every mask size."""
    from mtrlx.env import BatchedGridEnv

    cells, prior, w = world_cells("quad")
    p = BeliefPlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1)
    env = BatchedGridEnv(w, 12)
    obs, _ = env.reset(seed=4)
    rng = np.random.default_rng(0)
    full = new = np.full(12, p.universe)
    checked = np.zeros(env.seen.shape, dtype=bool)
    for _ in range(30):
        full = full & p.consistent(obs["image"], obs["mask"])
        new = new & p.consistent_new(obs["image"], obs["mask"], checked)
        checked = obs["mask"].astype(bool)
        assert (full == new).all()
        obs, *_ = env.step(rng.integers(0, 4, 12))
    assert len(set(full.tolist())) > 1  # the walks told some variants apart
    # a wrong colour among the new cells rules its hypotheses out; nothing new leaves the universe
    img = obs["image"].copy()
    img[:, :, 0, 0] = 1.0 - img[:, :, 0, 0]
    seen = np.zeros_like(checked)
    seen[:, 0, 0] = True
    assert (p.consistent_new(img, seen, seen) == p.universe).all()
    assert (p.consistent_new(img, seen, np.zeros_like(seen)) == p.consistent(img, seen)).all()


def test_success_reachable_is_the_flood_fill() -> None:
    """The labelling against a plain walk from the agent's cell, on random maps."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        c = rng.choice([EMPTY, WALL, RED, BLUE], p=[0.55, 0.3, 0.08, 0.07], size=(3, *rng.integers(1, 12, 2)))
        at = (int(rng.integers(c.shape[1])), int(rng.integers(c.shape[2])))
        want = []
        for m in c:
            todo, seen, hit = [at], {at}, bool(m[at] == BLUE)  # (as the old dilation had it)
            while todo:
                r, k = todo.pop()
                for rr, kk in ((r + 1, k), (r - 1, k), (r, k + 1), (r, k - 1)):
                    if 0 <= rr < m.shape[0] and 0 <= kk < m.shape[1] and (rr, kk) not in seen:
                        hit |= bool(m[rr, kk] == BLUE)
                        if m[rr, kk] not in (WALL, RED, BLUE):
                            seen.add((rr, kk))
                            todo.append((rr, kk))
            want.append(hit)
        assert success_reachable(c, at).tolist() == want
