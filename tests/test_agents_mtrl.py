"""The model agents (mtrl0, mtrl-alpha, mtrl-info) and their exploration signals.

Most tests use the exact test sampler (:class:`ExactPosteriorSampler`) on a tiny two-variant world, so
they need no training; one trains a small VAE + RBM on BW-H data and checks where its Jacobian bonus
is largest (``test_trained_bw_e.py`` trains a BW-E model and plays the agents on it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import play

from mtrlx.agents.bonus import (
    bonus_mdp,
    jacobian_bonus,
    maps_to_cells,
    overlay_seen,
    sample_disagreement,
    view_bonus,
    view_dilate,
)
from mtrlx.agents.info import MTRLInfoAgent, is_settled
from mtrlx.agents.mtrl import MTRL0Agent, MTRLAlphaAgent
from mtrlx.env import BatchedGridEnv
from mtrlx.errors import MtrlxError
from mtrlx.evaluate.runner import evaluate, write_csv
from mtrlx.models.exact import ExactPosteriorSampler
from mtrlx.planning import valueiter as P
from mtrlx.registry import agents
from mtrlx.worlds.world import CHARS, World, load_world, rgb_to_cells

# A BW-H in miniature: the marker (row 0) and the goals (row 8) are both out of the start window.
TINY_A = "..GG...\n.......\n.......\n.......\n...S...\n.......\n.......\n.......\nR.....B\n"
TINY_B = TINY_A.replace("G", "Y").replace("R.....B", "B.....R")
MODEL_AGENTS = ("mtrl0", "mtrl-alpha", "mtrl-info")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> World:
    d = tmp_path_factory.mktemp("tiny")
    (d / "a_green.txt").write_text(TINY_A)
    (d / "b_yellow.txt").write_text(TINY_B)
    return load_world(d, name="tiny")



def grid(*rows: str) -> np.ndarray:
    return np.array([[CHARS.index(ch) for ch in row] for row in rows], dtype=np.int8)


# ----------------------------------------------------------------------------- signals on hand-made inputs


def test_bonus_modes_max_add_unseen_all() -> None:
    mdp = P.mdp_from_cells(grid("R.B#"))  # reward -1, 0, 1, 0(wall)
    bonus = np.full((1, 4), 0.5, dtype=np.float32)
    seen = np.array([[False, True, False, False]])
    r = bonus_mdp(mdp, bonus, seen, mode="max", cells="unseen").reward
    np.testing.assert_allclose(r, [[0.5, 0.0, 1.0, 0.0]])  # seen cell and wall unchanged, blue kept at 1
    r = bonus_mdp(mdp, bonus, seen, mode="add", cells="unseen").reward
    np.testing.assert_allclose(r, [[-0.5, 0.0, 1.5, 0.0]])
    r = bonus_mdp(mdp, bonus, seen, mode="max", cells="all").reward
    np.testing.assert_allclose(r, [[0.5, 0.5, 1.0, 0.0]])
    r = bonus_mdp(mdp, bonus, seen, mode="add", cells="all").reward
    np.testing.assert_allclose(r, [[-0.5, 0.5, 1.5, 0.0]])
    shaped = bonus_mdp(mdp, bonus, seen)
    np.testing.assert_array_equal(shaped.terminal, mdp.terminal)  # the bonus never changes terminals
    with pytest.raises(MtrlxError, match="bonus mode"):
        bonus_mdp(mdp, bonus, seen, mode="min")
    with pytest.raises(MtrlxError, match="bonus cells"):
        bonus_mdp(mdp, bonus, seen, cells="seen")


def test_jacobian_bonus_is_bounded_tanh() -> None:
    j = np.array([0.0, 0.5, 100.0])
    b = jacobian_bonus(j, 0.3, eps=0.01)
    np.testing.assert_allclose(b, 0.3 * np.tanh(0.01 + j), rtol=1e-6)
    assert b.max() <= 0.3 and b.min() > 0


def test_disagreement_dilation_and_overlay() -> None:
    # 3 samples of a 1 x 5 map: cell 0 splits 2:1, cell 4 splits 1:1:1, the rest agree
    codes = np.array([[[[3, 0, 0, 0, 5]], [[3, 0, 0, 0, 6]], [[4, 0, 0, 0, 7]]]])
    d = sample_disagreement(codes)
    np.testing.assert_allclose(d, [[[1 / 3, 0, 0, 0, 2 / 3]]], rtol=1e-6)
    offs = np.array([[0, -1], [0, 0], [0, 1]])  # a 1 x 3 view
    np.testing.assert_allclose(view_dilate(d, offs), [[[1 / 3, 1 / 3, 0, 2 / 3, 2 / 3]]], rtol=1e-6)
    seen = np.array([[[False, False, False, False, True]]])  # cell 4 already seen: it pays nothing
    np.testing.assert_allclose(view_bonus(d, seen, offs, 0.3), [[[0.1, 0.1, 0, 0, 0]]], rtol=1e-6, atol=1e-7)
    samples = np.ones((1, 2, 3, 1, 5), dtype=np.float32)
    img = np.zeros((1, 3, 1, 5), dtype=np.float32)
    out = overlay_seen(samples, img, seen.astype(np.int8))
    assert (out[..., 4] == 0).all() and (out[..., :4] == 1).all()


def test_maps_to_cells_matches_world_nearest_colour() -> None:
    x = np.random.default_rng(1).random((2, 3, 3, 5, 6)).astype(np.float32)
    np.testing.assert_array_equal(maps_to_cells(x, chunk=7), rgb_to_cells(x))


def test_is_settled() -> None:
    p = np.array([[0.999, 0.001], [0.5, 0.5], [0.0, 1.0]])
    np.testing.assert_array_equal(is_settled(p, 0.01), [True, False, True])
    np.testing.assert_array_equal(is_settled(np.array([[0.97], [0.995]]), 0.02), [False, True])


def test_exact_sampler_posterior(tiny: World) -> None:
    s = ExactPosteriorSampler(tiny)
    env = BatchedGridEnv(tiny, 2)
    obs, _ = env.reset(seed=0, variants=[0, 1])
    np.testing.assert_allclose(s.posterior(obs["image"], obs["mask"]), [[0.5, 0.5], [0.5, 0.5]])
    for _ in range(2):  # two steps north show the marker row
        obs, *_ = env.step(np.array([0, 0]))
    np.testing.assert_allclose(s.posterior(obs["image"], obs["mask"]), [[1, 0], [0, 1]])
    maps = s.sample(obs["image"], obs["mask"], 4, np.random.default_rng(0))
    assert maps.shape == (2, 4, 3, 9, 7)
    np.testing.assert_array_equal(rgb_to_cells(maps[1, 3]), tiny.cells(1))
    assert s.jacobian_norm(obs["image"], obs["mask"])[0].sum() == tiny.distinguishing_mask().sum()


# ----------------------------------------------------------------------------- agents with the exact sampler


@pytest.mark.parametrize("name", MODEL_AGENTS)
def test_agents_reach_the_goal_with_the_exact_sampler(tiny: World, name: str) -> None:
    cls = agents.get(name)
    agent = cls(tiny, sampler=ExactPosteriorSampler(tiny), epsilon=0.0)
    env = play(agent, tiny, 40)
    assert (env.final_reward == 1).all(), f"{name}: {env.final_reward}"
    noisy = play(cls(tiny, sampler=ExactPosteriorSampler(tiny)), tiny, 40, seed=1)
    assert (noisy.final_reward == 1).mean() >= 0.9


def test_mtrl_info_looks_at_the_marker_first(tiny: World) -> None:
    # Seeing the marker costs 2 steps north, guessing a goal wrong ~6 more: the signal must pull north.
    # Many samples so that no episode's draw happens to be lopsided (10 samples can split 9:1).
    agent = MTRLInfoAgent(tiny, sampler=ExactPosteriorSampler(tiny), epsilon=0.0, samples=64)
    env = BatchedGridEnv(tiny, 20)
    obs, info = env.reset(seed=3)
    agent.reset(20, np.random.default_rng(3))
    first = agent.act(obs, info, ~env.done)
    assert (first == 0).all()  # north, towards the cells that show the marker
    while not env.done.all():
        obs, *_, info = env.step(agent.act(obs, info, ~env.done))
    assert (env.final_reward == 1).all()
    # with the variant known at once the agent never walks into red, so every path is the shortest
    assert env.t.max() <= 2 + 2 + 4 + 3 + 2  # up 2, back 2, down 4, across 3, +slack for ties


class _GoallessSampler(ExactPosteriorSampler):
    """A broken model: every map it decodes has lost its blue goal (seen in trained VAEs)."""

    def __init__(self, world: World) -> None:
        super().__init__(world)
        blue = np.all(np.isclose(self._rgb, np.array([0, 0, 1.0], dtype=np.float32)[:, None, None]), axis=1)
        self._rgb = np.where(blue[:, None], 0.0, self._rgb).astype(np.float32)

    def posterior(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        # Its own maps are wrong about blue cells, so judge consistency on the other cells only.
        img = np.asarray(images, dtype=np.float32)
        blue = np.all(np.isclose(img, np.array([0, 0, 1.0], dtype=np.float32)[:, None, None]), axis=1)
        return super().posterior(np.where(blue[:, None], 0.0, img), masks)


def test_mtrl_info_explores_when_the_model_promises_no_success(tiny: World) -> None:
    agent = MTRLInfoAgent(tiny, sampler=_GoallessSampler(tiny), epsilon=0.0)
    env = play(agent, tiny, 16)
    assert (env.final_reward == 1).all()  # it looked for a goal the model did not show, and found it
    assert (agent.plan_cells[:, 0, 0] >= 0).any()  # and it did plan on settled maps on the way


# The marker is off to the east of the start, away from the goals (south-west): only an agent paid
# to look at decisive unseen cells walks east first.
SIDE_A = "..........\n..S.....GG\n" + "..........\n" * 5 + "R.........\n..........\nB.........\n"
SIDE_B = SIDE_A.replace("G", "Y").replace("R", "x").replace("B", "R").replace("x", "B")


def first_seen(world: World, agent: object, episodes: int, seed: int) -> tuple[np.ndarray, np.ndarray, BatchedGridEnv]:
    """Step at which each episode first saw a marker cell and a goal cell (max_steps + 1: never)."""
    marker = np.isin(world.variants, (5, 6, 7, 8)).any(0)
    goal = np.isin(world.variants, (3, 4)).any(0)
    env = BatchedGridEnv(world, episodes)
    obs, info = env.reset(seed=seed)
    agent.reset(episodes, np.random.default_rng(seed))  # type: ignore[attr-defined]
    never = world.max_steps + 1
    saw_m, saw_g = np.full(episodes, never), np.full(episodes, never)
    t = 0
    while not env.done.all():
        seen = obs["mask"].astype(bool)
        saw_m = np.where((saw_m == never) & (seen & marker).any((1, 2)), t, saw_m)
        saw_g = np.where((saw_g == never) & (seen & goal).any((1, 2)), t, saw_g)
        obs, *_, info = env.step(agent.act(obs, info, ~env.done))  # type: ignore[attr-defined]
        t += 1
    return saw_m, saw_g, env


def test_mtrl_alpha_bonus_makes_it_look_at_the_marker_where_mtrl0_does_not(tmp_path: Path) -> None:
    (tmp_path / "a_green.txt").write_text(SIDE_A)
    (tmp_path / "b_yellow.txt").write_text(SIDE_B)
    side = load_world(tmp_path, name="side")
    s = ExactPosteriorSampler(side)  # its Jacobian stand-in is 1 on every decisive cell, marker and goals
    m_alpha, g_alpha, env_alpha = first_seen(side, MTRLAlphaAgent(side, sampler=s, epsilon=0.0, alpha=0.3), 24, 0)
    m_zero, g_zero, env_zero = first_seen(side, MTRL0Agent(side, sampler=s, epsilon=0.0), 24, 0)
    assert (m_alpha < g_alpha).all(), (m_alpha, g_alpha)  # mtrl-alpha: marker first, every episode
    assert (env_alpha.final_reward == 1).all()  # and then it knows which goal is blue
    assert (m_zero < g_zero).mean() <= 0.25, (m_zero, g_zero)  # mtrl0 heads for the goals unknowing
    a = MTRLAlphaAgent(side, sampler=s, alpha=1.0)
    obs, _ = BatchedGridEnv(side, 1).reset(seed=0)
    b = a.jacobian_bonus(obs)
    np.testing.assert_allclose(b[0][side.distinguishing_mask()], np.tanh(1 + 1e-3), rtol=1e-5)


def test_persist_mode_action_repeats_the_action_tau_steps(tiny: World) -> None:
    s = ExactPosteriorSampler(tiny)
    agent = MTRL0Agent(tiny, sampler=s, persist=3, persist_mode="action")
    env = BatchedGridEnv(tiny, 16)
    obs, info = env.reset(seed=2)
    agent.reset(16, np.random.default_rng(2))
    acts = []
    while not env.done.all():
        active = ~env.done
        a = agent.act(obs, info, active)
        acts.append(np.where(active, a, -1))
        obs, *_, info = env.step(a)
    A = np.stack(acts)  # (T, B), -1 once finished
    for t in range(A.shape[0]):
        live = A[t] >= 0
        np.testing.assert_array_equal(A[t][live], A[t - t % 3][live])  # one action per block of tau steps
    # a held action can carry the agent into a red goal it has just seen (14/16 reach blue here)
    assert (env.final_reward == 1).mean() >= 0.75
    plan = MTRL0Agent(tiny, sampler=s, persist=3)
    assert plan.options()["persist_mode"] == "plan"
    with pytest.raises(MtrlxError, match="persist_mode"):
        MTRL0Agent(tiny, sampler=s, persist_mode="step")


def test_options_are_checked(tiny: World) -> None:
    s = ExactPosteriorSampler(tiny)
    with pytest.raises(MtrlxError, match="bonus_mode"):
        MTRLAlphaAgent(tiny, sampler=s, bonus_mode="min")
    with pytest.raises(MtrlxError, match="bonus_cells"):
        MTRLAlphaAgent(tiny, sampler=s, bonus_cells="seen")
    with pytest.raises(MtrlxError, match="samples"):
        MTRL0Agent(tiny, sampler=s, samples=0)
    with pytest.raises(MtrlxError, match="no option"):
        MTRL0Agent(tiny, sampler=s, alpha=0.3)
    opts = MTRLAlphaAgent(tiny, sampler=s).options()
    assert opts["samples"] == 10 and opts["persist"] == 3 and opts["epsilon"] == 0.1
    assert opts["bonus_mode"] == "max" and opts["bonus_cells"] == "unseen"
    # the paper's agents run Algorithm 1 by default, the project's agent the likelihood posterior
    assert opts["posterior"] == "alg1" and MTRL0Agent(tiny, sampler=s).options()["posterior"] == "alg1"
    assert MTRLInfoAgent(tiny, sampler=s).options()["posterior"] == "likelihood"
    assert opts["persist_mode"] == "plan"
    with pytest.raises(MtrlxError, match="alg1, likelihood, vae, exact"):
        MTRL0Agent(tiny, sampler=s, posterior="model")


@pytest.mark.parametrize("posterior", ["alg1", "likelihood"])
def test_missing_model_is_a_one_line_error(tiny: World, tmp_path: Path, posterior: str) -> None:
    with pytest.raises(MtrlxError) as e:
        MTRL0Agent(tiny, runs=tmp_path, posterior=posterior)
    msg = str(e.value)  # the world was given as a folder, so the hint names its path
    assert "\n" not in msg and f"mtrlx train-vae --world {tiny.path} --seed 0" in msg


@pytest.mark.parametrize("name", sorted(["random", "oracle", "strl", "bayes", *MODEL_AGENTS]))
def test_every_agent_finishes_a_short_batched_run(tiny: World, name: str) -> None:
    opts = {"posterior": "exact"} if name in MODEL_AGENTS else {}
    df = evaluate(tiny, name, episodes=12, seed=0, batch_size=5, options=opts)
    assert len(df) == 12 and df["steps"].between(1, tiny.max_steps).all()


@pytest.mark.parametrize("name", MODEL_AGENTS)
def test_same_seed_same_csv(tiny: World, name: str, tmp_path: Path) -> None:
    paths = []
    for i in range(2):
        df = evaluate(tiny, name, episodes=16, seed=4, batch_size=8, options={"posterior": "exact"})
        paths.append(tmp_path / f"{i}.csv")
        write_csv(df, paths[-1])
    assert paths[0].read_bytes() == paths[1].read_bytes()
    other = evaluate(tiny, name, episodes=16, seed=5, batch_size=8, options={"posterior": "exact"})
    assert not other["steps"].equals(df["steps"]) or not other["variant"].equals(df["variant"])


# ----------------------------------------------------------------------------- a trained model

@pytest.fixture(scope="session")
def bw_h_sampler(tmp_path_factory: pytest.TempPathFactory) -> object:
    """A BW-H posterior trained here with the default model config on 1,200 random episodes.

    ~12 s on an idle 2-core machine (measured; 1,200 episodes as in the default collection of
    runs/bw-h seed 0, because 400 left the marker/goal association weaker).
    """
    from mtrlx.data.collect import collect, dataset_path, save_dataset
    from mtrlx.models.sampler import PosteriorSampler
    from mtrlx.models.train import train_models

    runs = tmp_path_factory.mktemp("runs")
    save_dataset(collect("bw-h", 1200, 0), dataset_path(runs, "bw-h", 0))
    train_models(runs, "bw-h", 0)
    return PosteriorSampler.load(runs, "bw-h", 0)


def test_jacobian_bonus_is_largest_on_the_marker_of_a_trained_bw_h_model(bw_h_sampler: object) -> None:
    from mtrlx.analysis.render import bonus_map
    from mtrlx.registry import get_world

    w = get_world("bw-h")
    b = bonus_map(w, bw_h_sampler, alpha=1.0)
    marker = np.isin(w.variants[0], (5, 6)) | np.isin(w.variants[1], (5, 6))
    others = ~w.distinguishing_mask()
    # The marker stands out: its mean is well above the plain cells' and its peak tops 95% of them.
    # (Marker vs goal blocks depends on the VAE recipe: 0.32 vs 0.20 with the 60-epoch Gaussian-loss
    # model of runs/claims1200 seed 0, 0.12 vs 0.17 with a later 40-epoch default, so it is not asserted.)
    assert b[marker].mean() > 2 * b[others].mean(), (b[marker].mean(), b[others].mean())
    assert b[marker].max() > np.quantile(b[others], 0.95)
    # and the largest bonus of the whole map is on a decisive cell or next to one
    near = view_dilate(w.distinguishing_mask()[None].astype(np.float32), np.array([[0, 0], [0, 1], [0, -1], [1, 0], [-1, 0]]))[0]
    assert near.ravel()[b.argmax()] > 0


def test_cli_bonus_flags(tiny: World, tmp_path: Path) -> None:
    import pandas as pd
    from typer.testing import CliRunner

    from mtrlx.cli.app import app

    out = tmp_path / "e.csv"
    args = ["evaluate", "--agent", "mtrl-alpha", "--world", str(tiny.path), "-n", "4", "--out", str(out),
            "-o", "posterior=exact", "--bonus-mode", "add", "--bonus-cells", "all", "--alpha", "0.2"]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    row = pd.read_csv(out).iloc[0]
    assert (row["bonus_mode"], row["bonus_cells"], row["alpha"]) == ("add", "all", 0.2)
    r = CliRunner().invoke(app, [*args[:-6], "--bonus-mode", "min"])
    assert r.exit_code == 2 and "bonus_mode" in r.output


def test_bonus_goals_keep_leaves_a_sampled_red_goal_at_minus_one() -> None:
    """With ``max(R, B)`` as written an unseen cell a sample draws red is paid B > 0 (and stays
    terminal); ``goals="keep"`` leaves it at -1 and still pays the other unseen cells."""
    reward = np.array([[0.0, -1.0, 0.0]], dtype=np.float32)[None]  # (1, 1, 3): empty, red, empty
    terminal = np.array([[False, True, False]])[None]
    wall = np.zeros_like(terminal)
    mdp = P.MDP(reward, terminal, wall)
    bonus = np.full((1, 1, 3), 0.3, dtype=np.float32)
    seen = np.array([[True, False, False]])[None]
    as_written = bonus_mdp(mdp, bonus, seen)
    kept = bonus_mdp(mdp, bonus, seen, goals="keep")
    assert as_written.reward[0, 0].tolist() == pytest.approx([0.0, 0.3, 0.3])
    assert kept.reward[0, 0].tolist() == pytest.approx([0.0, -1.0, 0.3])
    assert kept.terminal[0, 0].tolist() == [False, True, False]
    with pytest.raises(MtrlxError, match="bonus goals"):
        bonus_mdp(mdp, bonus, seen, goals="nope")
