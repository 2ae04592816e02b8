"""Value iteration and action selection against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from mtrlx.agents.bonus import maps_to_cells
from mtrlx.errors import MtrlxError
from mtrlx.planning import naive as N
from mtrlx.planning import valueiter as P
from mtrlx.planning.distinct import distinct, distinct_per_row
from mtrlx.worlds.world import BLUE, CHARS, EMPTY, GREEN, RED, START, WALL, cells_to_rgb

G = P.GAMMA


def grid(*rows: str) -> np.ndarray:
    return np.array([[CHARS.index(ch) for ch in row] for row in rows], dtype=np.int8)


def test_mdp_from_cells_and_rgb() -> None:
    c = grid("RB#", "SGY", "CM.")
    r, t, w = P.mdp_from_cells(c)
    assert r.dtype == np.float32
    np.testing.assert_array_equal(r, [[-1, 1, 0], [0, 0, 0], [0, 0, 0]])
    np.testing.assert_array_equal(t, [[1, 1, 0], [0, 0, 0], [0, 0, 0]])
    np.testing.assert_array_equal(w, [[0, 0, 1], [0, 0, 0], [0, 0, 0]])
    # slightly off colours still map to the nearest palette colour
    rgb = np.clip(cells_to_rgb(c) + 0.1, 0, 1)
    for a, b in zip(P.mdp_from_rgb(rgb), (r, t, w), strict=True):
        np.testing.assert_array_equal(a, b)


def test_corridor_values_are_powers_of_gamma() -> None:
    r, t, w = P.mdp_from_cells(grid("...B"))
    V = P.value_iteration(r, t, w)
    np.testing.assert_allclose(V[0], [G**2, G, 1.0, 0.0], rtol=1e-6)
    q = P.q_table(V, r, t, w)[:, 0]  # (4, W): north, south, east, west at each column
    # column 2: east enters blue (+1); west enters column 1; north/south bump and stay
    np.testing.assert_allclose(q[:, 2], [-0.2 + G * 1.0, -0.2 + G * 1.0, 1.0, G * G], rtol=1e-6)
    # column 0: west is the border
    np.testing.assert_allclose(q[3, 0], -0.2 + G * G**2, rtol=1e-6)
    np.testing.assert_allclose(P.q_values(V[None], r[None], t[None], w[None], np.array([[0, 2]]))[0], q[:, 2])
    for backend in ("numpy", "torch"):
        np.testing.assert_allclose(P.value_iteration(r, t, w, backend=backend), V, rtol=1e-6)


def test_red_is_avoided_and_terminal_value_is_zero() -> None:
    r, t, w = P.mdp_from_cells(grid("R..B"))
    V = P.value_iteration(r, t, w)
    np.testing.assert_allclose(V[0], [0, G, 1.0, 0], rtol=1e-6)
    q = P.q_table(V, r, t, w)[:, 0, 1]
    assert q[3] == pytest.approx(-1.0)  # west enters red
    assert int(np.argmax(q)) == 2


def test_bump_only_cell_and_iteration_count() -> None:
    r, t, w = P.mdp_from_cells(grid("."))
    for iters in (1, 2, 40):
        V = P.value_iteration(r, t, w, iters=iters)
        assert V[0, 0] == pytest.approx(-0.2 * (1 - G**iters) / (1 - G), rel=1e-5)
    # a goal farther than `iters` steps is invisible
    r, t, w = P.mdp_from_cells(grid("." * 5 + "B"))
    V = P.value_iteration(r, t, w, iters=3)
    np.testing.assert_allclose(V[0], [0, 0, G**2, G, 1, 0], rtol=1e-6)


def test_wall_blocks_and_forces_a_detour() -> None:
    r, t, w = P.mdp_from_cells(grid(".#.B", "...."))
    V = P.value_iteration(r, t, w)
    assert V[0, 1] == 0  # wall
    assert V[0, 2] == pytest.approx(1.0)
    # (0, 0) must go south, east, east, north, east: value gamma**4
    assert V[0, 0] == pytest.approx(G**4, rel=1e-6)
    q = P.q_table(V, r, t, w)[:, 0, 0]
    assert q[2] == pytest.approx(-0.2 + G * V[0, 0], rel=1e-6)  # east bumps into the wall
    # a cell boxed in by walls can only bump
    r, t, w = P.mdp_from_cells(grid("###", "#.#", "###"))
    V = P.value_iteration(r, t, w, iters=40)
    assert V[1, 1] == pytest.approx(-0.2 * (1 - G**40) / (1 - G), rel=1e-5)


def test_batched_numpy_torch_and_loop_agree() -> None:
    rng = np.random.default_rng(0)
    cells = rng.choice([EMPTY, EMPTY, EMPTY, WALL, RED, BLUE, GREEN, START], size=(3, 5, 9, 11)).astype(np.int8)
    mdp = P.mdp_from_cells(cells)
    ref = N.value_iteration_loop(*mdp)
    assert ref.shape == (3, 5, 9, 11)
    np.testing.assert_allclose(P.value_iteration(*mdp, backend="numpy"), ref, atol=1e-5)
    np.testing.assert_allclose(P.value_iteration(*mdp, backend="torch"), ref, atol=1e-5)
    with pytest.raises(MtrlxError):
        P.value_iteration(*mdp, backend="jax")  # type: ignore[arg-type]
    with pytest.raises(MtrlxError):
        P.value_iteration(mdp.reward, mdp.terminal[..., :3], mdp.wall)


def test_aggregate_q_is_the_mean_of_sample_tables() -> None:
    a, b = grid("...B"), grid("B...")
    mdp = P.mdp_from_cells(np.stack([a, b])[None])  # (B=1, K=2, 1, 4)
    qbar = P.aggregate_q(*mdp)
    assert qbar.shape == (1, 4, 1, 4)
    per = [P.q_table(P.value_iteration(*m), *m) for m in (P.mdp_from_cells(a), P.mdp_from_cells(b))]
    np.testing.assert_allclose(qbar[0], (per[0] + per[1]) / 2, rtol=1e-6)
    np.testing.assert_allclose(P.q_at(qbar, np.array([[0, 1]]))[0], qbar[0, :, 0, 1])


def test_with_bonus_combinations() -> None:
    mdp = P.mdp_from_cells(grid("R.#B"))
    bonus = np.full((1, 4), 0.5, dtype=np.float32)
    r, t, w = P.with_bonus(mdp, bonus, combine="max")
    np.testing.assert_allclose(r[0], [0.5, 0.5, 0, 1.0])  # walls never get a bonus
    np.testing.assert_array_equal(t[0], [1, 0, 0, 1])
    r, t, _ = P.with_bonus(mdp, bonus, combine="add", where=np.array([[True, True, True, False]]))
    np.testing.assert_allclose(r[0], [-0.5, 0.5, 0, 1.0])
    _, t, _ = P.with_bonus(mdp, bonus, terminal=True)
    np.testing.assert_array_equal(t[0], [1, 1, 0, 1])
    # a terminal bonus cell pays once: the neighbour's value is gamma-discounted, not 0.5 / (1 - gamma)
    m2 = P.with_bonus(P.mdp_from_cells(grid("...")), np.array([[0, 0, 0.5]], dtype=np.float32), terminal=True)
    np.testing.assert_allclose(P.value_iteration(*m2)[0], [G * 0.5, 0.5, 0], rtol=1e-6)
    with pytest.raises(MtrlxError):
        P.with_bonus(mdp, bonus, combine="mul")  # type: ignore[arg-type]


def test_epsilon_greedy_ties_and_noise() -> None:
    rng = np.random.default_rng(0)
    q = np.tile(np.array([[1.0, 1.0, 0.0, 0.5]]), (20000, 1))
    a = P.epsilon_greedy(q, 0.0, rng)
    assert set(np.unique(a)) == {0, 1}
    assert abs((a == 0).mean() - 0.5) < 0.02
    a = P.epsilon_greedy(q, 1.0, rng)
    np.testing.assert_allclose(np.bincount(a, minlength=4) / len(a), 0.25, atol=0.02)
    a = P.epsilon_greedy(q, 0.2, rng)
    # greedy 0/1 get 0.4 + 0.05 each, the others 0.05
    np.testing.assert_allclose(np.bincount(a, minlength=4) / len(a), [0.45, 0.45, 0.05, 0.05], atol=0.02)
    a1 = P.epsilon_greedy(q[:50], 0.3, np.random.default_rng(7))
    a2 = P.epsilon_greedy(q[:50], 0.3, np.random.default_rng(7))
    np.testing.assert_array_equal(a1, a2)
    assert a1.dtype == np.int64
    with pytest.raises(MtrlxError):
        P.epsilon_greedy(q, 1.5, rng)


# ----------------------------------------------------------------------------- distinct maps


def _bits_equal(a: np.ndarray, b: np.ndarray) -> bool:
    """Same shape and the same float32 bits (signed zeros included)."""
    return a.shape == b.shape and np.array_equal(np.asarray(a, np.float32).view(np.uint32), np.asarray(b, np.float32).view(np.uint32))


def _sampled_mdp(rng: np.random.Generator, B: int, K: int, n_distinct: int) -> P.MDP:
    """B episodes of K samples drawn from ``n_distinct`` maps each, with walls and a real-valued bonus."""
    codes = [EMPTY] * 5 + [WALL, RED, BLUE, GREEN, START]
    pool = rng.choice(codes, size=(B, n_distinct, 7, 9)).astype(np.int8)
    if n_distinct >= K:  # all distinct for sure: stamp each sample's index into a corner
        pool[:, :, 0, 0] = np.arange(n_distinct) % 9
        pool[:, :, 0, 1] = np.arange(n_distinct) // 9
    pick = np.argsort(rng.random((B, n_distinct)), axis=1)[:, :K] if n_distinct >= K else rng.integers(0, n_distinct, (B, K))
    maps = pool[np.arange(B)[:, None], pick]
    bonus = rng.random((B, 1, 7, 9)).astype(np.float32) * 0.3
    return P.with_bonus(P.mdp_from_cells(maps), bonus, where=rng.random((B, 1, 7, 9)) < 0.5)


@pytest.mark.parametrize("n_distinct", [1, 2, 3, 12])
def test_deduplicated_aggregate_q_is_bit_identical_to_the_naive_mean(n_distinct: int) -> None:
    rng = np.random.default_rng(n_distinct)
    mdp = _sampled_mdp(rng, B=6, K=10 if n_distinct < 12 else 12, n_distinct=n_distinct)
    naive = N.aggregate_q_naive(*mdp)
    assert _bits_equal(P.aggregate_q(*mdp), naive)
    # The same through a caller's own grouping (the model agents pass each episode's distinct maps).
    kept, slots = distinct_per_row(np.stack(mdp, axis=2))
    assert kept.shape[1] <= n_distinct and slots.shape == (6, mdp.reward.shape[1])
    few = P.MDP(*(x[np.arange(6)[:, None], kept] for x in mdp))
    assert _bits_equal(P.aggregate_q(*few, slots=slots), naive)
    with pytest.raises(MtrlxError):
        P.aggregate_q(*few, slots=slots + kept.shape[1])


def test_flat_sweep_equals_the_per_map_loop_exactly() -> None:
    # Exactly equal values (the loop writes +0.0 where the sweep may leave -0.0 on a dead cell).
    mdp = _sampled_mdp(np.random.default_rng(5), B=4, K=3, n_distinct=3)
    assert np.array_equal(P.value_iteration(*mdp), N.value_iteration_loop(*mdp))


def test_distinct_groups_by_bytes_and_survives_hash_collisions(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(0)
    x = rng.integers(0, 3, size=(40, 2, 3)).astype(np.float32)  # many repeats among 40 maps
    y = np.zeros((40, 5), dtype=bool)
    y[::7, 0] = True
    first, inverse = distinct(x, y)
    keys = [(x[i].tobytes(), y[i].tobytes()) for i in range(40)]
    assert len(first) == len(set(keys)) and sorted(first) == list(first)  # first occurrences, in order
    assert all(keys[first[inverse[i]]] == keys[i] for i in range(40))
    assert [keys.index(k) for k in keys] == list(first[inverse])
    # Every hash equal: the full comparison catches it and the exact byte sort decides instead.
    monkeypatch.setattr("mtrlx.planning.distinct._multipliers", lambda n: np.zeros(n, dtype=np.uint64))
    f2, i2 = distinct(x, y)
    np.testing.assert_array_equal(f2, first)
    np.testing.assert_array_equal(i2, inverse)
    assert distinct(np.zeros((0, 3)))[0].size == 0


def test_mdp_from_cells_table_lookup_matches_the_comparisons() -> None:
    codes = np.arange(-128, 128, dtype=np.int8).reshape(16, 16)
    for c in (codes, codes.view(np.uint8)):
        fast, slow = P.mdp_from_cells(c), P.mdp_from_cells(c.astype(np.int64))
        for a, b in zip(fast, slow, strict=True):
            assert a.dtype == b.dtype and np.array_equal(a, b)


def test_maps_to_cells_converts_repeated_samples_once_with_the_same_codes() -> None:
    rng = np.random.default_rng(1)
    pool = rng.random((4, 2, 3, 5, 6)).astype(np.float32)
    maps = pool[np.arange(4)[:, None], rng.integers(0, 2, (4, 7))]  # (4, 7, 3, 5, 6), repeats
    np.testing.assert_array_equal(maps_to_cells(maps), maps_to_cells(maps.reshape(-1, 3, 5, 6)).reshape(4, 7, 5, 6))
