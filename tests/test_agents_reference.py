"""Reference agents (random, oracle, strl, bayes) on hand-made and the paper's worlds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mtrlx.agents.bayes import BayesAgent
from mtrlx.agents.simple import OracleAgent, RandomAgent
from mtrlx.agents.strl import STRLAgent
from mtrlx.errors import MtrlxError
from mtrlx.evaluate.runner import evaluate
from mtrlx.worlds.world import load_world


def make_world(folder: Path, variants: dict[str, list[str]], view_size: int = 3) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for stem, rows in variants.items():
        (folder / f"{stem}.txt").write_text("\n".join(rows) + "\n")
    (folder / "world.toml").write_text(f"view_size = {view_size}\nmax_steps = 200\n")
    return folder


@pytest.fixture()
def marker_world(tmp_path: Path):
    """5 x 9, plus-shaped view: the marker below the start comes into view after one step south.

    Oracle: 2 + 4 = 6 steps to either goal. Bayes: 1 step south to read the marker, then 3 + 4 = 7
    to the blue corner: 8. Peeking at a goal instead (from (0, 7), 5 steps) costs 5 + 1 or 5 + 7,
    mean 9 > 8.
    """
    a = ["R.......B", ".........", "....S....", ".........", "....G...."]
    b = ["B.......R", ".........", "....S....", ".........", "....Y...."]
    return load_world(make_world(tmp_path / "marker", {"a": a, "b": b}))


def test_bayes_and_oracle_exact_lengths_without_noise(marker_world) -> None:
    bayes = BayesAgent(marker_world, epsilon=0.0)
    assert bayes.expected_steps() == pytest.approx(8.0)
    df = evaluate(marker_world, "bayes", episodes=40, seed=3, batch_size=16, options={"epsilon": 0.0})
    assert set(df["outcome"]) == {"success"}
    assert set(df["steps"]) == {8}
    assert set(df["variant"]) == {0, 1}
    df = evaluate(marker_world, "oracle", episodes=40, seed=3, batch_size=16, options={"epsilon": 0.0})
    assert set(df["outcome"]) == {"success"} and set(df["steps"]) == {6}


def test_bayes_uses_the_world_weights(marker_world, tmp_path: Path) -> None:
    """With p(a) = 0.9 it is cheaper to walk to a's blue corner and look: it is in view from (0, 7)
    after 5 steps; 6 if right, else 5 + 7 back to the other corner: 0.9 * 6 + 0.1 * 12 = 6.6 < 8."""
    folder = tmp_path / "skewed"
    folder.mkdir()
    for v in ("a", "b"):
        (folder / f"{v}.txt").write_text((marker_world.path / f"{v}.txt").read_text())
    (folder / "world.toml").write_text("view_size = 3\nweights = [0.9, 0.1]\n")
    w = load_world(folder)
    assert BayesAgent(w, epsilon=0.0).expected_steps() == pytest.approx(6.6)
    df = evaluate(w, "bayes", episodes=60, seed=0, batch_size=60, options={"epsilon": 0.0})
    assert (df["outcome"] == "success").all()
    assert set(df.loc[df["variant"] == 0, "steps"]) == {6} and set(df.loc[df["variant"] == 1, "steps"]) == {12}


def corridor_expected_steps(n: int, eps: float) -> float:
    """Independent solve: 1 x n corridor, start at 0, blue at n - 1, always intend east, noise eps.

    From cell i < n - 1: east w.p. 1 - 3 eps / 4; west w.p. eps / 4 (a bump at i = 0); north/south
    bump w.p. eps / 2. E_i = 1 + sum_j P_ij E_j with E_{n-1} = 0: a linear system.
    """
    m = n - 1
    A = np.eye(m)
    for i in range(m):
        pe, pw, ps = 1 - 0.75 * eps, eps / 4, eps / 2
        if i + 1 < m:
            A[i, i + 1] -= pe
        A[i, max(i - 1, 0)] -= pw
        A[i, i] -= ps
    return float(np.linalg.solve(A, np.ones(m))[0])


def test_bayes_with_noise_matches_an_independent_markov_solve(tmp_path: Path) -> None:
    w = load_world(make_world(tmp_path / "corridor", {"only": ["S.....B"]}))
    eps = 0.3
    expected = corridor_expected_steps(7, eps)
    bayes = BayesAgent(w, epsilon=eps)
    assert bayes.expected_steps() == pytest.approx(expected, rel=1e-6)
    # and the env agrees: the mean length of many episodes lies within its 99.9% interval
    for agent in ("bayes", "oracle"):
        df = evaluate(w, agent, episodes=3000, seed=1, batch_size=1000, options={"epsilon": eps})
        se = df["steps"].std(ddof=1) / np.sqrt(len(df))
        assert abs(df["steps"].mean() - expected) < 3.3 * se, agent


def test_bayes_floor_on_bw_h() -> None:
    assert BayesAgent("bw-h", epsilon=0.0).expected_steps() == pytest.approx(37.5)  # 4 north + 33.5
    assert BayesAgent("bw-h").expected_steps() == pytest.approx(41.66, abs=0.02)  # the floor under eps = 0.1: about 41.7


def test_bayes_handles_walls_and_four_variants(tmp_path: Path) -> None:
    # a wall row with a gap at each end: the way to either goal runs round it
    a = ["R...B", ".###.", "..S..", ".....", "..G.."]
    b = ["B...R", ".###.", "..S..", ".....", "..Y.."]
    w = load_world(make_world(tmp_path / "walls", {"a": a, "b": b}))
    df = evaluate(w, "bayes", episodes=20, seed=0, batch_size=20, options={"epsilon": 0.0})
    # 1 south to read the marker at (4, 2), then (3, 2) -> (0, 4) round the wall: 2 east + 3 north
    assert set(df["outcome"]) == {"success"} and set(df["steps"]) == {6}
    df = evaluate(w, "oracle", episodes=20, seed=0, batch_size=20, options={"epsilon": 0.0})
    assert set(df["steps"]) == {4}  # (2, 2) -> (2, 4) -> (0, 4)
    quad = BayesAgent("quad", epsilon=0.0)
    assert len(quad.subsets) > 4
    df = evaluate("quad", "bayes", episodes=20, seed=0, batch_size=20)
    assert (df["outcome"] == "success").all()


def test_bayes_learns_from_bumps_when_the_view_is_one_cell(tmp_path: Path) -> None:
    # view 1: only the agent's own cell is seen, so a bump is the only news about the wall
    w = load_world(make_world(tmp_path / "blind", {"a": ["R#S.B"], "b": ["B.S#R"]}, view_size=1))
    bayes = BayesAgent(w, epsilon=0.0)
    assert bayes.expected_steps() == pytest.approx(2.5)  # e.g. a: east, east (2); b: bump, west, west (3)
    df = evaluate(w, "bayes", episodes=30, seed=0, batch_size=30, options={"epsilon": 0.0})
    assert (df["outcome"] == "success").all()
    # either side first (a tie): 2 steps if the wall is not that way, else a bump and 2 back. An
    # agent ignoring the bump would keep bumping (same belief, same position) until the timeout.
    assert set(df["steps"]) == {2, 3}


@pytest.mark.parametrize("world", ["bw-h", "bw-e"])
@pytest.mark.parametrize("agent", ["random", "oracle", "strl", "bayes"])
def test_every_agent_finishes_a_short_batched_run(world: str, agent: str) -> None:
    df = evaluate(world, agent, episodes=5, seed=0, batch_size=3)
    assert len(df) == 5 and list(df["episode"]) == [0, 1, 2, 3, 4]
    assert df["outcome"].isin(["success", "failure", "timeout"]).all()
    assert (df["steps"] >= 1).all() and (df["steps"] <= 200).all()


def test_oracle_and_bayes_succeed_on_bw_h() -> None:
    for agent in ("oracle", "bayes"):
        df = evaluate("bw-h", agent, episodes=100, seed=0, batch_size=100)
        assert (df["outcome"] == "success").mean() >= 0.98, agent


def test_strl_is_clearly_below_oracle() -> None:
    df = evaluate("bw-h", "strl", episodes=40, seed=0, batch_size=40)
    assert (df["outcome"] == "success").mean() < 0.8  # about 0.58 over 500 episodes; the oracle 1.0
    assert df["steps"].mean() > 80  # the oracle needs ~33


def test_options_are_checked() -> None:
    with pytest.raises(MtrlxError, match="has no option 'alpha'"):
        STRLAgent("bw-h", alpha=1.0)
    with pytest.raises(MtrlxError, match="epsilon"):
        OracleAgent("bw-h", epsilon=2.0)
    with pytest.raises(MtrlxError, match="persist"):
        OracleAgent("bw-h", persist=0)
    with pytest.raises(MtrlxError, match="no option 'epsilon'"):
        RandomAgent("bw-h", epsilon=0.5)
    a = STRLAgent("bw-h", epsilon=0.2, persist=1)
    assert a.options() == {"epsilon": 0.2, "persist": 1, "eps0": 0.3, "kappa": 0.9, "pseudo": "terminal", "iters": 40}
    assert BayesAgent("bw-h").options()["persist"] == 1


def test_persistence_replans_every_tau_steps() -> None:
    calls: list[int] = []

    class Counting(OracleAgent):
        def plan(self, obs, info, idx):  # type: ignore[no-untyped-def]
            calls.append(int(self.t[idx][0]))
            return super().plan(obs, info, idx)

    evaluate_agent = Counting("bw-h", persist=3, epsilon=0.0)
    from mtrlx.env import BatchedGridEnv

    env = BatchedGridEnv("bw-h", 2)
    obs, info = env.reset(seed=0)
    evaluate_agent.reset(2, np.random.default_rng(0))
    for _ in range(7):
        obs, *_, info = env.step(evaluate_agent.act(obs, info, ~env.done))
    assert calls == [0, 3, 6]
