"""Belief planning at any scale (issue 21): the reachable-state exact solver, the RTDP-Bel search,
``planner=exact|approx|auto``, and horizons that follow the world (``iters=auto``, the reach warning)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mtrlx.agents.bayes import BayesAgent
from mtrlx.errors import MtrlxError
from mtrlx.evaluate.runner import evaluate
from mtrlx.planning.belief import (
    BeliefPlanner,
    BeliefTooLarge,
    ReachablePlanner,
    SearchPlanner,
    TooManySubsets,
)
from mtrlx.planning.horizon import UNREACHED, bfs_distance, bfs_distance_near, goal_reach
from mtrlx.registry import get_world
from mtrlx.worlds.cells import EMPTY, GREEN
from mtrlx.worlds.generate import FamilyParams, generate_world
from mtrlx.worlds.world import World, load_world


def hyps(w: World) -> tuple[np.ndarray, np.ndarray]:
    return np.stack([w.cells(v) for v in range(w.n_variants)]), np.asarray(w.weights)


@pytest.fixture(scope="module")
def sixteen(tmp_path_factory: pytest.TempPathFactory) -> World:
    """The issue's world (``mtrlx worlds generate --size 28 --variants 16 --marker behind --seed 3``):
    far more subsets occur than the dense solver takes (today's planner refused it), and more than a
    million reachable states (about 2 GiB): planned by the search."""
    out = tmp_path_factory.mktemp("gen") / "s28v16"
    generate_world(FamilyParams(height=28, width=28, variants=16, marker="behind", seed=3), out)
    return load_world(out)


def test_reachable_solver_matches_the_dense_one() -> None:
    for name in ("bw-h", "quad"):
        w = get_world(name)
        cells, prior = hyps(w)
        d = BeliefPlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1)
        r = ReachablePlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1)
        assert r.expected_steps() == pytest.approx(d.expected_steps(), abs=1e-5)
        H, W = w.shape
        sub, pos = r.index_.masks[r.keys // (H * W)], r.keys % (H * W)
        qd = d.Q.reshape(len(d.subsets), 4, H * W)[d.lookup(sub), :, pos]
        assert np.abs(qd - r.Q).max() < 1e-5


def test_sixteen_variants_refused_by_the_subset_cap_are_planned(
    sixteen: World, monkeypatch: pytest.MonkeyPatch,
) -> None:
    cells, prior = hyps(sixteen)
    with pytest.raises(TooManySubsets, match="belief subsets"):
        BeliefPlanner.over(cells, prior, sixteen.offsets, sixteen.start, epsilon=0.1)
    monkeypatch.setenv("MTRLX_BELIEF_MEMORY_MB", "128")  # refuse the exact solve early (fast test)
    agent = BayesAgent(sixteen)  # planner=auto: the search
    assert agent.planner_used == "approx"
    df = evaluate(sixteen, "bayes", episodes=20, seed=0, batch_size=20, agent=agent)
    assert (df["outcome"] == "success").mean() >= 0.95 and (df["planner"] == "auto").all()
    assert df["steps"].mean() < 45  # exact is out of reach here; the 8-variant world's floor is 35.1


def test_approx_within_3_percent_of_exact() -> None:
    exact = evaluate("steps4", "bayes", episodes=100, seed=1, batch_size=100, options={"planner": "exact"})
    approx = evaluate("steps4", "bayes", episodes=100, seed=1, batch_size=100, options={"planner": "approx"})
    assert (approx["outcome"] == "success").mean() >= 0.97
    assert approx["steps"].mean() <= 1.03 * exact["steps"].mean()


def test_approx_within_3_percent_where_the_old_budget_missed(tmp_path: Path) -> None:
    """The generated world where 8 trials without the resolved-belief cut came out 1.037x exact (50
    episodes): the default search is within 1.03x on the same episode seeds."""
    generate_world(FamilyParams(height=28, width=28, variants=8, marker="behind", seed=3), tmp_path / "w")
    w = load_world(tmp_path / "w")
    exact = evaluate(w, "bayes", episodes=100, seed=0, options={"planner": "exact"})
    approx = evaluate(w, "bayes", episodes=100, seed=0, options={"planner": "approx"})
    assert (exact["planner_used"] == "exact").all() and (approx["planner_used"] == "approx").all()
    assert (approx["outcome"] == "success").all()
    assert approx["steps"].mean() <= 1.03 * exact["steps"].mean()


def test_a_resolved_belief_costs_no_trial() -> None:
    """One hypothesis left: the bound is exact, so the decision is one backup and equals the exact Q."""
    w = get_world("bw-h")
    cells, prior = hyps(w)
    s = SearchPlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1, budget=5)
    flat = np.array([w.start[0] * w.shape[1] + w.start[1]])
    q = s.search(np.array([1]), flat)
    assert s.backups == 1
    exact = BeliefPlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1)
    np.testing.assert_allclose(q[0], exact.q_table(np.array([1]), np.array([w.start]))[0][:, w.start[0], w.start[1]],
                               rtol=1e-5)

def test_a_certified_belief_costs_no_trial_and_acts_as_exact(monkeypatch: pytest.MonkeyPatch) -> None:
    """BW-H's start, both hypotheses: the look-first policy (walk to see the marker, then go) is
    within CERTIFY of the admissible bound, so no trial runs and the decision is the exact planner's;
    with the certificate switched off the trials run."""
    from mtrlx.planning.belief import search as belief_search

    w = get_world("bw-h")
    cells, prior = hyps(w)
    flat = np.array([w.start[0] * w.shape[1] + w.start[1]])
    s = SearchPlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1, budget=5)
    q = s.search(np.array([3]), flat)
    assert s.backups == 1
    lo, hi = s.value(np.array([3]), flat)[0], s.uvalue(np.array([3]), flat)[0]
    assert lo <= hi <= (1 + belief_search.CERTIFY) * lo
    exact = BeliefPlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1)
    qe = exact.q_table(np.array([3]), np.array([w.start]))[0][:, w.start[0], w.start[1]]
    assert q[0].argmin() == qe.argmin()
    monkeypatch.setattr(belief_search, "CERTIFY", -1.0)
    s2 = SearchPlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1, budget=5)
    s2.search(np.array([3]), flat)
    assert s2.backups > 1 + 5


def test_memory_limit_refuses_in_one_line_or_hands_over(sixteen: World, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MTRLX_BELIEF_MEMORY_MB", "1")
    cells, prior = hyps(sixteen)
    with pytest.raises(BeliefTooLarge, match=r"reachable \(position, belief\) states .* MiB limit") as e:
        ReachablePlanner.over(cells, prior, sixteen.offsets, sixteen.start, epsilon=0.1)
    assert "\n" not in str(e.value)
    with pytest.raises(MtrlxError, match="planner=approx"):
        BayesAgent(sixteen, planner="exact")
    agent = BayesAgent(sixteen)  # auto: the search
    assert isinstance(agent.planner, SearchPlanner) and agent.planner_used == "approx"
    with pytest.raises(MtrlxError, match="planner must be one of"):
        BayesAgent(sixteen, planner="fast")


def test_search_bound_is_admissible() -> None:
    w = get_world("bw-h")
    cells, prior = hyps(w)
    s = SearchPlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1)
    exact = BeliefPlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1).expected_steps()
    assert s.expected_steps() <= exact + 1e-9  # the bound, before any search


# ----------------------------------------------------------------------------- horizons


def corridor(folder: Path) -> World:
    """A winding corridor 30 x 16: the goals lie ~110 steps from the start, far beyond 40 sweeps."""
    folder.mkdir()
    H, W = 16, 30
    for k, (good, bad) in enumerate((("B", "R"), ("R", "B"))):
        g = [["#"] * W for _ in range(H)]
        for r in range(0, H, 2):
            for c in range(W):
                g[r][c] = "."
            gap = W - 1 if (r // 2) % 2 == 0 else 0
            if r + 1 < H:
                g[r + 1][gap] = "."
        g[0][0] = "S"
        g[H - 2][0], g[H - 1][W // 2] = good, bad  # the corridor's end, and a pocket off its last leg
        g[0][1] = "GY"[k]
        (folder / f"v{k}.txt").write_text("\n".join("".join(r) for r in g) + "\n")
    (folder / "world.toml").write_text("max_steps = 400\n")
    return load_world(folder)


def test_bfs_distance_and_reach() -> None:
    open_ = np.ones((1, 3, 4), dtype=bool)
    src = np.zeros_like(open_)
    src[0, 0, 0] = True
    assert bfs_distance(open_, src)[0].tolist() == [[0, 1, 2, 3], [1, 2, 3, 4], [2, 3, 4, 5]]
    assert goal_reach(np.stack([get_world("bw-e").cells(v) for v in range(2)]), get_world("bw-e").start) <= 40


def test_bfs_near_is_the_full_field_as_far_as_it_reaches() -> None:
    rng = np.random.default_rng(0)
    passable = rng.random((6, 30, 30)) > 0.25
    sources = rng.random((6, 30, 30)) > 0.995
    sources[5] = False  # no target at all: the field runs out, complete (all UNREACHED)
    near = rng.integers(0, 30, (6, 2))
    full = bfs_distance(passable, sources)
    part, radius = bfs_distance_near(passable, sources, near)
    for b in range(6):
        r = radius[b]
        ok = full[b] <= r
        assert (part[b][ok & (full[b] != UNREACHED)] == full[b][ok & (full[b] != UNREACHED)]).all()
        assert (part[b][full[b] > r] == UNREACHED).all()  # beyond the radius: not yet reached
        here = full[b][near[b, 0], near[b, 1]]
        if r < np.iinfo(np.int64).max:
            assert here != UNREACHED and here < r  # the cell and its neighbours are settled
    assert radius[5] == np.iinfo(np.int64).max and (part[5] == UNREACHED).all()
    assert (radius[:5] < full.max()).any()  # it did stop early somewhere


def test_corridor_needs_auto_sweeps(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    w = corridor(tmp_path / "corridor")
    assert goal_reach(hyps(w)[0], w.start) > 100
    opts = {"posterior": "exact"}
    fixed = evaluate(w, "mtrl0", episodes=8, seed=0, batch_size=8, options=opts)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "iters=auto" in err and "mtrl0" in err
    assert (fixed["outcome"] == "timeout").mean() >= 0.5
    auto = evaluate(w, "mtrl0", episodes=8, seed=0, batch_size=8, options={**opts, "iters": "auto"})
    info = evaluate(w, "mtrl-info", episodes=8, seed=0, batch_size=8, options=opts)
    assert capsys.readouterr().err == ""  # auto sweeps: nothing to warn about
    assert (auto["outcome"] == "success").mean() >= 0.75 and (info["outcome"] == "success").mean() >= 0.75
    assert (info["iters"] == "auto").all()


def test_iters_auto_keeps_the_paper_sweeps_on_the_paper_worlds() -> None:
    from mtrlx.agents.simple import OracleAgent

    for name in ("bw-e", "bw-h"):
        assert OracleAgent(name, iters="auto").iters == 40
        assert OracleAgent(name).horizon_warning() is None
    with pytest.raises(MtrlxError, match="positive integer or auto"):
        OracleAgent("bw-e", iters="far")


def test_subset_bound_is_admissible_and_tighter_than_full_information() -> None:
    """The one-subset solve credits what looking costs (above the full-information bound) and stays
    a lower bound (at most the exact value) at every cell of the reachable solver's start subset."""
    w = get_world("bw-h")
    cells, prior = hyps(w)
    s = SearchPlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1)
    r = ReachablePlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1)
    H, W = w.shape
    full = int(s.universe)
    v = s._subset_values(full)
    q = s._bound(np.full(H * W, full, dtype=np.int64), np.arange(H * W))
    keys = r.keys[r.index_.masks[r.keys // (H * W)] == full] % (H * W)
    exact = r.values(np.full(len(keys), full), np.stack([keys // W, keys % W], axis=1))
    assert (v >= q - 1e-6).all() and (v[keys] <= exact + 1e-4).all()
    start = w.start[0] * W + w.start[1]
    assert v[start] > q[start] + 1.0  # the marker behind the start is worth walking to: the bound knew nothing of it


def test_hypotheses_that_differ_only_in_what_they_show_are_decided() -> None:
    """Two maps with the same walls and goals but another marker colour: one dynamics class, so a
    belief holding both needs no search (its full-information value is exact)."""
    w = get_world("bw-h")
    cells, _ = hyps(w)
    a = cells[0].copy()
    b = a.copy()
    free = np.argwhere(a == EMPTY)[0]
    b[tuple(free)] = GREEN  # a coloured, walkable cell
    s = SearchPlanner.over(np.stack([a, b, cells[1]]), np.ones(3) / 3, w.offsets, w.start, epsilon=0.1)
    assert s.model.dyn_class[0] == s.model.dyn_class[1] != s.model.dyn_class[2]
    assert s.model.decided(np.array([0b011, 0b001, 0b101, 0b111])).tolist() == [True, True, False, False]


def test_look_first_bound_lies_above_the_exact_value_and_close_to_it() -> None:
    """The look-first policy's value (walk to a view that decides, then act) is an upper bound:
    on BW-H, at every open cell where both hypotheses are still possible, exact <= U <= 1.1 exact,
    and at a cell whose view decides, U is the full-information value there."""
    w = get_world("bw-h")
    cells, prior = hyps(w)
    s = SearchPlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1, budget=5)
    e = BeliefPlanner.over(cells, prior, w.offsets, w.start, epsilon=0.1)
    W = s.model.shape[1]
    sub = s.universe
    undecided = ((sub & s.model.view_agree) == sub).all(axis=0)
    cells_open = np.flatnonzero(undecided & (cells != 1).all(axis=0).reshape(-1))
    assert cells_open.size > 100
    s._rows(np.array([sub]), create=True)
    U = s.uvalue(np.full(cells_open.size, sub), cells_open)
    V = e.values(np.full(cells_open.size, sub), np.stack(np.divmod(cells_open, W), axis=1))
    assert (U >= V - 1e-6).all() and (U <= 1.1 * V).all()
    from mtrlx.planning.belief.bounds import look_first_values

    bound = s._bound(np.full(s.model.shape[0] * W, sub), np.arange(s.model.shape[0] * W))
    from mtrlx.worlds.world import BLUE, RED, WALL

    walk = ((cells != WALL) & (cells != RED) & (cells != BLUE)).all(axis=0).reshape(-1)
    dec = np.flatnonzero(s.model.deciding(sub) & walk)
    assert dec.size and np.allclose(look_first_values(s.model, sub, bound)[dec], bound[dec], rtol=1e-5)


def test_the_search_stops_on_the_gap_at_the_root_within_its_budget() -> None:
    """Each searched decision runs at most ``budget`` trials and stops sooner where the bounds at the
    root meet (``GAP``): with budget 1 every searched decision ran exactly one trial; with budget 64
    far fewer than 64 on average, and some searches ended because the gap closed. The budget is an
    agent option and a CSV column."""
    from mtrlx.agents.bayes import BayesAgent
    from mtrlx.evaluate.runner import evaluate

    w = get_world(Path(__file__).parent / "worlds" / "rooms")  # benchmarks/handmade_worlds.py
    one = BayesAgent(w, planner="approx", budget=1)
    evaluate(w, "bayes", episodes=40, seed=0, batch_size=40, agent=one)
    assert one.planner.searched > 0 and one.planner.trials_run == one.planner.searched
    df = evaluate(w, "bayes", episodes=40, seed=0, batch_size=40, options={"planner": "approx", "budget": 64})
    assert (df["budget"] == 64).all() and (df["outcome"] == "success").mean() >= 0.9

    ag = BayesAgent(w, planner="approx", budget=64)
    evaluate(w, "bayes", episodes=40, seed=0, batch_size=40, agent=ag)
    p = ag.planner
    assert p.searched > 0 and p.trials_run < 16 * p.searched and p.closed > 0


def test_auto_builds_the_hypothesis_model_once_for_every_planner_it_tries(
    sixteen: World, monkeypatch: pytest.MonkeyPatch,
) -> None:
    """16 hypotheses told apart piecemeal: the dense solver refuses (too many subsets), the
    reachable-state one refuses (a 1 MiB limit), the search plans; the model is built once and the
    search's is that one."""
    from mtrlx.planning.belief import BeliefModel, make_belief_planner
    from mtrlx.planning.belief import model as framework

    built: list[object] = []
    orig = framework.BeliefModel.__init__

    def counting(self: object, *args: object, **kwargs: object) -> None:
        built.append(self)
        orig(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(framework.BeliefModel, "__init__", counting)
    monkeypatch.setenv("MTRLX_BELIEF_MEMORY_MB", "1")
    cells, prior = hyps(sixteen)
    p = make_belief_planner(cells, prior, sixteen.offsets, sixteen.start, planner="auto", epsilon=0.1)
    assert p.kind == "approx" and len(built) == 1 and p.model is built[0] and isinstance(p.model, BeliefModel)
