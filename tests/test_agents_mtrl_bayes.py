"""mtrl-bayes: bayes's planner over a model's hypotheses, equal to bayes with a right model, robust
to a wrong one (corrupted hypotheses: goal colours swapped, a goal missing)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import play

from mtrlx.agents.bayes import BayesAgent
from mtrlx.agents.mtrl import MTRL0Agent
from mtrlx.agents.mtrl_bayes import MODE_FRONTIER, MODE_REDRAWN, MTRLBayesAgent
from mtrlx.evaluate.runner import evaluate
from mtrlx.registry import get_world
from mtrlx.worlds.cells import BLUE, EMPTY, RED, START, cells_to_rgb
from mtrlx.worlds.world import World, load_world

# 7 x 11, view 5: the marker two cells below the start; goals in the top corners.
A = ["R.........B", "...........", "...........", ".....S.....", "...........", ".....G.....", "..........."]
B = [r.replace("R", "x").replace("B", "R").replace("x", "B").replace("G", "Y") for r in A]


def two_variants(tmp_path_factory: pytest.TempPathFactory, name: str, a: list[str], b: list[str]) -> World:
    """A world folder of two variants, ``a_green`` and ``b_yellow``, 100 steps."""
    folder = tmp_path_factory.mktemp("w") / name
    folder.mkdir()
    (folder / "a_green.txt").write_text("\n".join(a) + "\n")
    (folder / "b_yellow.txt").write_text("\n".join(b) + "\n")
    (folder / "world.toml").write_text("max_steps = 100\n")
    return load_world(folder)


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> World:
    return two_variants(tmp_path_factory, "small", A, B)


def variants(w: World) -> np.ndarray:
    return np.stack([w.cells(v) for v in range(w.n_variants)]).astype(np.int64)


class HypothesisSampler:
    """A model given by its decoded maps: the likelihood posterior (prior x noise^mismatches) over them,
    with the sampler interface mtrl0 uses and the ``hypotheses()`` mtrl-bayes uses."""

    def __init__(self, cells: np.ndarray, prior: np.ndarray, noise: float = 1e-3) -> None:
        self.cells, self.prior, self.noise = cells, prior / prior.sum(), noise
        self.rgb = cells_to_rgb(cells).astype(np.float32)

    def hypotheses(self) -> tuple[np.ndarray, np.ndarray]:
        return self.cells.copy(), self.prior.copy()

    def posterior(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        off = (np.abs(np.asarray(images)[:, None] - self.rgb[None]) > 0.25).any(axis=2)
        wrong = (off & np.asarray(masks, dtype=bool)[:, None]).sum(axis=(2, 3))
        logp = np.log(self.prior)[None] + wrong * np.log(self.noise)
        p = np.exp(logp - logp.max(axis=1, keepdims=True))
        return p / p.sum(axis=1, keepdims=True)

    def sample(self, images: np.ndarray, masks: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
        p = self.posterior(images, masks)
        u = rng.random((p.shape[0], k))
        idx = np.minimum((u[..., None] >= np.cumsum(p, axis=1)[:, None, :]).sum(-1), p.shape[1] - 1)
        return self.rgb[idx]

    encode = hidden_probs = posterior



def test_a_right_model_gives_bayes_itself(small: World) -> None:
    a = evaluate(small, "bayes", episodes=60, seed=2, batch_size=25)
    b = evaluate(small, "mtrl-bayes", episodes=60, seed=2, batch_size=25, options={"posterior": "exact"})
    assert a["steps"].tolist() == b["steps"].tolist() and a["outcome"].tolist() == b["outcome"].tolist()
    # the same through an injected model whose hypotheses are the variants, duplicated (they merge)
    cells = variants(small)
    agent = MTRLBayesAgent(small, hypotheses=(np.concatenate([cells, cells]), np.ones(4)))
    assert agent.planner.model.n == 2
    assert agent.expected_steps() == pytest.approx(BayesAgent(small).expected_steps(), rel=1e-9)


def corrupted(small: World, how: str) -> np.ndarray:
    cells = variants(small)
    a = cells[0]
    if how == "swapped":  # variant a's goal colours swapped: the model sends it into red
        cells[0] = np.where(a == RED, BLUE, np.where(a == BLUE, RED, a))
    else:  # variant a's blue goal missing
        cells[0] = np.where(a == BLUE, EMPTY, a)
    return cells


@pytest.mark.parametrize("how", ["swapped", "missing"])
def test_a_corrupted_model_still_succeeds(small: World, how: str) -> None:
    cells = corrupted(small, how)
    model = HypothesisSampler(cells, np.ones(2))
    agent = MTRLBayesAgent(small, sampler=model)
    env = play(agent, small, 200, seed=1)
    ok = env.final_reward > 0
    assert ok.mean() >= 0.95, (how, ok.mean())
    # the fallback did fire, and only in variant a (where the model is wrong)
    assert agent.fallbacks[env.variant == 0].min() >= 1
    assert agent.fallbacks[env.variant == 1].max() == 0
    assert set(np.unique(agent.mode[env.variant == 0])) <= {MODE_REDRAWN, MODE_FRONTIER}
    # mtrl0 with the same wrong model, for the record (it is not the one asserted on)
    m0 = play(MTRL0Agent(small, sampler=model), small, 200, seed=1)
    assert (m0.final_reward > 0).mean() <= ok.mean() + 0.05


def test_identical_redraws_share_one_planner(small: World) -> None:
    """A model without variant a's blue goal: every episode in a is hopeless at its first step and
    re-draws the same set from the same seen window. The planner is built once and shared (it was
    rebuilt per episode: 64% of the time at 112 x 112), and the episodes are those of one planner
    per episode, to the byte."""
    from mtrlx.env import BatchedGridEnv

    hyp = (corrupted(small, "missing"), np.ones(2))
    agent = MTRLBayesAgent(small, hypotheses=hyp)
    builds: list[int] = []
    make = agent.make_planner
    agent.make_planner = lambda *a, **k: builds.append(1) or make(*a, **k)  # type: ignore[method-assign]
    env = BatchedGridEnv(small, 40)
    obs, info = env.reset(seed=0)
    agent.reset(40, np.random.default_rng(0))
    agent.act(obs, info, ~env.done)
    a = np.flatnonzero(env.variant == 0)
    assert len(a) >= 5 and (agent.fallbacks[a] == 1).all() and (agent.fallbacks[env.variant == 1] == 0).all()
    assert len(builds) == 1 == agent.planner_builds and len({id(agent.own[int(i)]) for i in a}) == 1
    shared = evaluate(small, "mtrl-bayes", episodes=60, seed=2, batch_size=30, agent=MTRLBayesAgent(small, hypotheses=hyp))
    alone = MTRLBayesAgent(small, hypotheses=hyp)
    alone._redrawn_planner = lambda cells, prior, at: alone.make_planner(cells, prior, at)  # type: ignore[method-assign]
    unshared = evaluate(small, "mtrl-bayes", episodes=60, seed=2, batch_size=30, agent=alone)
    assert shared["fallback"].sum() >= 10
    assert shared.to_csv(index=False) == unshared.to_csv(index=False)


def test_a_contradicted_belief_never_stalls(small: World) -> None:
    """A model with no blue goal at all: every belief is hopeless from the start, so the frontier
    step explores until it sees a goal, and it takes it."""
    cells = variants(small)
    cells = np.where(cells == BLUE, EMPTY, cells)
    agent = MTRLBayesAgent(small, hypotheses=(cells, np.ones(2)), epsilon=0.0)
    env = play(agent, small, 20, seed=0)
    assert (env.final_reward > 0).all()
    assert (agent.mode == MODE_FRONTIER).all()
    assert env.t.max() < 40


def test_missing_model_is_a_one_line_error(small: World, tmp_path: Path) -> None:
    pytest.importorskip("torch")
    from mtrlx.errors import MtrlxError

    with pytest.raises(MtrlxError) as e:
        MTRLBayesAgent(small, runs=tmp_path)
    assert "\n" not in str(e.value) and "mtrlx" in str(e.value)


def test_start_is_never_a_hypothesis_cell(small: World) -> None:
    agent = MTRLBayesAgent(small, posterior="exact")
    assert not (agent.planner.cells == START).any()
    assert agent.options()["posterior"] == "exact" and agent.options()["persist"] == 1


def test_overlay_repaints_a_goal_seen_in_another_colour() -> None:
    from mtrlx.agents.mtrl_bayes import overlay_seen

    hyp = np.zeros((2, 4, 6), dtype=np.int64)
    hyp[0, 0:2, 0:2] = BLUE  # a 2 x 2 goal
    hyp[0, 3, 5] = BLUE  # another, apart from it
    hyp[1, 0:2, 0:2] = RED
    codes = np.zeros((4, 6), dtype=np.int64)
    codes[0, 0] = RED  # one cell of the first goal seen, red
    seen = np.zeros((4, 6), dtype=bool)
    seen[0, 0] = True
    out = overlay_seen(hyp, codes, seen)
    assert (out[0, 0:2, 0:2] == RED).all()  # the whole block, not only the seen cell
    assert out[0, 3, 5] == BLUE  # the other goal is not the same region
    assert (out[1] == hyp[1]).all()  # nothing contradicted there
    # an empty cell seen where a goal was drawn changes that cell only (the shape may be off)
    codes[0, 0], seen[:] = EMPTY, False
    seen[0, 0] = True
    out = overlay_seen(hyp, codes, seen)
    assert out[0, 0, 0] == EMPTY and (out[0, 0:2, 1] == BLUE).all()


def test_a_hypothesis_with_an_extra_goal_sends_the_agent_back_nowhere() -> None:
    """The chimera a trained steps4 model drew (measured, model seed 1): the cyan map with the
    magenta goal blue as well. Once the agent has seen part of that goal red, the re-drawn hypotheses
    must not keep its unseen half blue (a per-cell overlay did: 0.84 success, 192 steps in cyan)."""
    w = get_world("steps4")
    cells = variants(w)
    cyan, magenta = w.variant_names.index("c_cyan"), w.variant_names.index("d_magenta")
    cells[cyan] = np.where(cells[magenta] == BLUE, BLUE, cells[cyan])
    cells[cells == START] = EMPTY
    agent = MTRLBayesAgent(w, hypotheses=(cells, np.ones(len(cells))))
    env = play(agent, w, 200, seed=5)
    assert (env.final_reward > 0).mean() >= 0.99
    exact = play(MTRLBayesAgent(w, posterior="exact"), w, 200, seed=5)
    in_cyan = env.variant == cyan
    assert in_cyan.any() and agent.fallbacks[in_cyan].min() >= 1
    # one look at the magenta goal and the walk back up: well under the 200-step limit
    assert env.t[in_cyan].mean() <= exact.t[in_cyan].mean() + 2 * w.shape[0]


def test_frontier_looks_first_where_the_model_disputes() -> None:
    """A detour model whose green map has both goals drawn as walls (a 15-epoch VAE did this). When
    the belief breaks, the frontier step must go to the goal site the model disputes and it has not
    seen, not round every unseen cell (0.81 success), nor stay beside the goal it has seen red."""
    from mtrlx.worlds.cells import WALL

    w = get_world("detour")
    cells = variants(w)
    g = w.variant_names.index("a_green")
    cells[g] = np.where((cells[g] == BLUE) | (cells[g] == RED), WALL, cells[g])
    cells[cells == START] = EMPTY
    agent = MTRLBayesAgent(w, hypotheses=(cells, np.ones(len(cells))))
    env = play(agent, w, 200, seed=4)
    assert (env.final_reward > 0).mean() >= 0.99
    exact = play(MTRLBayesAgent(w, posterior="exact"), w, 200, seed=4)
    assert env.t.mean() <= 1.15 * exact.t.mean()


# 7 x 11: the marker below the start, one wall row with a doorway on the right, goals below it. The
# "model" knows the marker and goals but draws the doorway on the left (a layout it never saw).
LA = ["...........", ".....S.....", ".....G.....", "...........", "########..#", "...........", "B.........R"]
LB = [r.replace("B", "x").replace("R", "B").replace("x", "R").replace("G", "Y") for r in LA]


class ParticleSpy(HypothesisSampler):
    """Fixed hypotheses (the wrong doorway) and ``conditional_cells`` that draws the true layout of the
    marker colour it is shown (a perfect conditional model), recording every call."""

    def __init__(self, cells: np.ndarray, truth: np.ndarray) -> None:
        super().__init__(cells, np.ones(len(cells)))
        self.truth, self.calls = truth, []

    def conditional_cells(self, image: np.ndarray, mask: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
        self.calls.append((np.asarray(mask).astype(bool).copy(), k))
        colour = np.asarray(image)[:, 2, 5]
        v = 1 if colour[2] < 0.5 and colour[0] > 0.5 else 0  # yellow (1, 1, 0) vs green (0, 1, 0)
        return np.repeat(self.truth[v][None], k, axis=0)


@pytest.fixture(scope="module")
def doorway(tmp_path_factory: pytest.TempPathFactory) -> World:
    return two_variants(tmp_path_factory, "doorway", LA, LB)


def test_particles_drawn_given_the_seen_map_find_a_doorway_no_state_shows(doorway: World) -> None:
    truth = variants(doorway)
    wrong = truth.copy()
    wrong[:, 4] = np.array([c == "#" for c in "#..########"], dtype=np.int64)[None] * truth[0, 4, 0]
    ep = 100
    spy = ParticleSpy(wrong, truth)
    with_p = evaluate(doorway, "mtrl-bayes", episodes=ep, seed=3, agent=MTRLBayesAgent(doorway, sampler=spy, epsilon=0.0))
    assert spy.calls, "the re-draw never asked the model for particles"
    # the particles were drawn given what the episode had seen then: at least the start's window
    assert all(m.sum() >= 9 and k == 8 for m, k in spy.calls)
    no_p = evaluate(doorway, "mtrl-bayes", episodes=ep, seed=3,
                    agent=MTRLBayesAgent(doorway, sampler=ParticleSpy(wrong, truth), epsilon=0.0, particles=0))
    best = evaluate(doorway, "bayes", episodes=ep, seed=3, options={"epsilon": 0.0})
    assert (with_p["outcome"] == "success").all() and (no_p["outcome"] == "success").all()
    assert (with_p["fallback"] == 1).all()
    # both walk to the states' doorway first (nothing contradicts them before); from there the
    # particles go straight to the real one, the fixed states alone search for it (the floor knows it)
    assert best["steps"].mean() < with_p["steps"].mean() <= no_p["steps"].mean() - 2.0, (
        best["steps"].mean(), with_p["steps"].mean(), no_p["steps"].mean())
    again = evaluate(doorway, "mtrl-bayes", episodes=ep, seed=3,
                     agent=MTRLBayesAgent(doorway, sampler=ParticleSpy(wrong, truth), epsilon=0.0))
    assert again.equals(with_p)


def test_particles_option_is_checked(small: World) -> None:
    with pytest.raises(Exception, match="particles must be an integer in 0..64"):
        MTRLBayesAgent(small, hypotheses=(variants(small), np.ones(2)), particles=65)
