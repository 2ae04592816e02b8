"""Blind by test (issue 36): no learning agent, collector or trainer reads what it must not.

The guards are plain functions (``guard_*``) that raise ``AssertionError`` when the code under test
reads the truth; the guard tests call them on the shipped code, and ``test_each_cheat_fails_a_guard``
calls them again with a cheat monkeypatched in and asserts that they raise. A guard that passes a
cheat is no guard.

- ``guard_agents``: every learning agent, handed a ``World`` that raises on any read of the
  variants, their number, names, weights, files or cells (and an ``info`` whose variant raises),
  while the env plays the real world, takes exactly the actions it takes with the real ``World``.
- ``guard_walkers``: the random collector and the directed walker, on two worlds that differ only in
  walls no episode of the first has seen (view of side 1: a neighbour may be unseen), give the
  same episodes wherever the first world's episode never saw those cells.
- ``guard_data``: the state count, the default pipeline's thin-data rule, train-vae / train-rbm and
  the directed round give the same outputs on a dataset whose stored variants, outcomes and
  ``n_variants`` are poisoned.
- ``guard_aggregate``: runs that score alike within each world give a stratified bootstrap no
  spread (a pooled bootstrap mixes the worlds and spreads).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from mtrlx.agents import explore
from mtrlx.agents.info import MTRLInfoAgent
from mtrlx.agents.mtrl import MTRL0Agent, MTRLAlphaAgent
from mtrlx.agents.mtrl_bayes import MTRLBayesAgent
from mtrlx.analysis import aggregate
from mtrlx.data import collect as collect_mod
from mtrlx.data import directed as directed_mod
from mtrlx.data.collect import Dataset, collect, dataset_path, save_dataset
from mtrlx.env import BatchedGridEnv
from mtrlx.env.observed import KnownMoves
from mtrlx.models import directed, state_count, train
from mtrlx.models.rbm import RBMConfig
from mtrlx.models.state_maps import informative_mask
from mtrlx.models.vae import VAEConfig
from mtrlx.worlds.cells import BLUE, CHARS, RED, START, WALL, cells_to_rgb
from mtrlx.worlds.world import World

# ----------------------------------------------------------------------------- a World that tells nothing

#: What an agent could learn the task family from: the variants, their number, names, weights, the
#: files (and the folder they are in) and any per-variant view of the cells.
FORBIDDEN = frozenset({"variants", "n_variants", "variant_names", "weights", "files", "path", "cells", "rgb",
                       "to_ascii", "distinguishing_mask"})


class Leak(AssertionError):
    """A read of the truth by code that must not read it."""


class BlindWorld(World):
    """The layout an agent may know (name, shape, start, view, max_steps), nothing of the variants."""

    def __getattribute__(self, name: str) -> Any:
        if name in FORBIDDEN:
            raise Leak(f"read world.{name}")
        return object.__getattribute__(self, name)

    @property
    def shape(self) -> tuple[int, int]:
        return object.__getattribute__(self, "_blind_shape")  # type: ignore[no-any-return]


def blind(world: World) -> BlindWorld:
    b = object.__new__(BlindWorld)
    for k, v in object.__getattribute__(world, "__dict__").items():
        object.__setattr__(b, k, v)
    object.__setattr__(b, "_blind_shape", world.shape)
    return b


class Poison:
    """Stands for ``info["variant"]``: any use raises."""

    def _leak(self, *a: Any, **k: Any) -> Any:
        raise Leak("read info['variant']")

    __getitem__ = __array__ = __iter__ = __len__ = __int__ = __eq__ = _leak  # type: ignore[assignment]
    __hash__ = None  # type: ignore[assignment]


def grid(*rows: str) -> np.ndarray:
    return np.array([[CHARS.index(ch) for ch in row] for row in rows], dtype=np.int8)


# A BW-H in miniature: the marker (row 0) and the goals (row 8) both out of the start window.
TINY_A = ("..GG...", ".......", ".......", ".......", "...S...", ".......", ".......", ".......", "R.....B")
TINY_B = tuple(r.replace("G", "Y").replace("R.....B", "B.....R") for r in TINY_A)


def tiny_world() -> World:
    return World("tiny", np.stack([grid(*TINY_A), grid(*TINY_B)]), ("a_green", "b_yellow"), np.array([0.5, 0.5]),
                 (4, 3), max_steps=60)


# ----------------------------------------------------------------------------- models the agents plan on


class HypothesisSampler:
    """A model given by its decoded maps ``cells (S, H, W)``: the likelihood posterior (prior x
    noise^mismatches) with the sampler interface of the model agents, the ``hypotheses()`` of
    ``mtrl-bayes`` and a Jacobian norm of 1 where the hypotheses disagree."""

    def __init__(self, cells: np.ndarray, prior: np.ndarray, noise: float = 1e-3) -> None:
        self.cells, self.prior, self.noise = cells.astype(np.int64), prior / prior.sum(), noise
        self.rgb = cells_to_rgb(cells).astype(np.float32)
        self.disputed = (cells != cells[:1]).any(0).astype(np.float32)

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

    def jacobian_norm(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.disputed, (len(images), *self.disputed.shape)).copy()

    encode = hidden_probs = posterior


def models(world: World) -> dict[str, HypothesisSampler]:
    """A right model (the variants' own maps) and a wrong one (the second variant's goals swapped)."""
    right = np.stack([world.cells(v) for v in range(world.n_variants)]).astype(np.int64)
    wrong = right.copy()
    red, blue = wrong[1] == RED, wrong[1] == BLUE
    wrong[1][red], wrong[1][blue] = BLUE, RED
    return {"right": HypothesisSampler(right, np.ones(len(right))),
            "wrong": HypothesisSampler(wrong, np.ones(len(wrong)))}


AGENTS: dict[str, Callable[[World, HypothesisSampler], Any]] = {
    "mtrl0": lambda w, s: MTRL0Agent(w, sampler=s),
    "mtrl-alpha": lambda w, s: MTRLAlphaAgent(w, sampler=s),
    "mtrl-info": lambda w, s: MTRLInfoAgent(w, sampler=s),  # its defaults: iters=auto, settled replans
    "mtrl-bayes exact": lambda w, s: MTRLBayesAgent(w, sampler=s, planner="exact"),
    "mtrl-bayes approx": lambda w, s: MTRLBayesAgent(w, sampler=s, planner="approx"),
}


def actions_of(agent: Any, world: World, episodes: int, seed: int, *, poison: bool) -> np.ndarray:
    """``(T, B)`` the agent's actions on ``episodes`` episodes of the real ``world``."""
    env = BatchedGridEnv(world, episodes)
    obs, info = env.reset(seed=seed)
    agent.reset(episodes, np.random.default_rng(seed))
    out = []
    while not env.done.all():
        shown = {**info, "variant": Poison(), "variant_name": Poison()} if poison else info
        a = np.asarray(agent.act(obs, shown, ~env.done))
        out.append(a.copy())
        obs, *_, info = env.step(a)
    return np.stack(out)


def guard_agents(world: World, names: tuple[str, ...] = tuple(AGENTS), episodes: int = 12, seed: int = 3) -> None:
    for kind, sampler in models(world).items():
        for name in names:
            seen = actions_of(AGENTS[name](world, sampler), world, episodes, seed, poison=False)
            told_nothing = actions_of(AGENTS[name](blind(world), copy.deepcopy(sampler)), world, episodes, seed,
                                      poison=True)
            assert seen.shape == told_nothing.shape and (seen == told_nothing).all(), f"{name} with a {kind} model"


# ----------------------------------------------------------------------------- walkers against unseen walls

#: 9 x 15, open; the second world adds the wall column R (rows 2-8 of column 7), gap at rows 0-1: it
#: turns the walker's nearest goal from the lower one to the upper one.
OPEN = ["..............."] * 9
R_CELLS = np.zeros((9, 15), dtype=bool)
R_CELLS[2:, 7] = True


def walker_worlds() -> tuple[World, World, np.ndarray]:
    """Two worlds that differ only in the walls of ``R_CELLS`` (view of side 1: the agent sees its own
    cell only), and the hypotheses a directed walker aims with (they disagree on the goals)."""
    maps = []
    for good, bad, marker in (("B", "R", "G"), ("R", "B", "Y")):
        g = [list(r) for r in OPEN]
        g[4][1], g[5][1] = "S", marker
        g[1][14], g[7][14] = good, bad
        maps.append(grid(*("".join(r) for r in g)))
    first = np.stack(maps)
    second = np.where(R_CELLS[None], np.int8(WALL), first)
    kw: dict[str, Any] = {"variant_names": ("a", "b"), "weights": np.array([0.5, 0.5]), "start": (4, 1),
                          "max_steps": 60, "view_size": 1}
    hyp = first.astype(np.int64)
    hyp[hyp == START] = 0
    return World("open", first, **kw), World("walled", second, **kw), hyp


def _same_where_unseen(a: Dataset, b: Dataset, what: str) -> int:
    """Episodes of ``a`` that never saw ``R_CELLS`` must be the same in ``b``; returns their number."""
    keep = ~(a.masks[:, R_CELLS] > 0).any(1)
    for field in ("images", "masks", "lengths", "outcomes", "variants"):
        x, y = getattr(a, field)[keep], getattr(b, field)[keep]
        assert np.array_equal(x, y), f"{what}: {field} changed by walls no episode had seen"
    return int(keep.sum())


def guard_walkers() -> None:
    first, second, hyp = walker_worlds()
    n = _same_where_unseen(collect(first, 200, 0, max_steps=40), collect(second, 200, 0, max_steps=40), "collect")
    assert n >= 20  # enough episodes compared for the guard to mean something
    n = _same_where_unseen(explore.directed_collect(first, hyp, 100, 0, max_steps=5),
                           explore.directed_collect(second, hyp, 100, 0, max_steps=5), "directed round")
    assert n >= 20


# ----------------------------------------------------------------------------- poisoned datasets


def poisoned(ds: Dataset, seed: int = 7) -> Dataset:
    """``ds`` with its stored variants, outcomes and ``n_variants`` replaced by random values."""
    rng = np.random.default_rng(seed)
    meta = {**ds.meta, "n_variants": int(rng.integers(1, 10**6)),
            "variant_names": [f"x{i}" for i in rng.integers(0, 100, 3)]}
    return Dataset(ds.images, ds.masks, rng.integers(0, 10**6, len(ds)), ds.lengths,
                   rng.integers(-128, 127, len(ds)).astype(np.int8), meta)


def _state_dicts(runs: Path, world: World, seed: int) -> dict[str, dict[str, torch.Tensor]]:
    out = {}
    for name in (f"vae_seed{seed}.pt", f"rbm_seed{seed}.pt", f"vae_tuned_seed{seed}.pt"):
        obj = torch.load(runs / world.name / name, weights_only=True)
        out[name] = obj["state_dict"] if isinstance(obj, dict) and "state_dict" in obj else obj
    return out


def _equal(a: Any, b: Any) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.shape == b.shape and bool(torch.equal(a, b))
    return bool(np.array_equal(np.asarray(a), np.asarray(b)))


def _train_and_explore(runs: Path, world: World, ds: Dataset, seed: int) -> tuple[dict[str, Any], Dataset]:
    save_dataset(ds, dataset_path(runs, world.name, seed))
    train.train_vae_for(runs, world, seed, VAEConfig(epochs=3))
    _, hist, _ = train.train_rbm_for(runs, world, seed, RBMConfig(epochs=4, restarts=1))
    dicts = _state_dicts(runs, world, seed)
    _, both = explore.explore_round(runs, world, seed, 40)
    return {"state_dicts": dicts, "state_count": hist["state_count"]}, both


def _no_cpu(record: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in record.items() if not k.endswith("cpu_s")}


def guard_data(world: World, ds: Dataset, tmp: Path, seed: int = 0) -> None:
    bad = poisoned(ds)
    info = informative_mask(ds.images, ds.masks)
    a, b = state_count.count_states(ds, info), state_count.count_states(bad, info)
    assert a.summary() == b.summary() and np.array_equal(a.maps, b.maps), "state count read the stored labels"
    assert np.array_equal(a.assign, b.assign) and np.array_equal(a.weights, b.weights)
    ra, rb = (directed.decide(x, "auto") for x in (ds, bad))
    assert ra[0] == rb[0] and _no_cpu(ra[1]) == _no_cpu(rb[1]), "the directed round's rule read the stored labels"
    clean, ours = _train_and_explore(tmp / "clean", world, ds, seed)
    dirty, theirs = _train_and_explore(tmp / "poisoned", world, bad, seed)
    assert clean["state_count"] == dirty["state_count"], "train-rbm's state count read the stored labels"
    assert _equal(clean["state_dicts"], dirty["state_dicts"]), "train-vae / train-rbm read the stored labels"
    n = len(ds)
    for field in ("images", "masks", "lengths"):
        assert np.array_equal(getattr(ours, field), getattr(theirs, field)), f"directed round: {field}"
    for field in ("variants", "outcomes"):  # the new episodes' own labels, from the env
        assert np.array_equal(getattr(ours, field)[n:], getattr(theirs, field)[n:]), f"directed round: {field}"


# ----------------------------------------------------------------------------- the aggregate


def guard_aggregate() -> None:
    per_world = [np.full(6, c) for c in (0.1, 0.35, 0.6, 0.9)]  # every run of a world scores alike
    point, low, high = aggregate.iqm_interval(per_world, reps=200)
    assert low == point == high, f"a stratified bootstrap of constant worlds has no spread: {low}, {point}, {high}"
    better = [x + 0.05 for x in per_world]
    p, lo, hi = aggregate.improvement_interval(better, per_world, reps=200)
    assert lo == p == hi, "the improvement's bootstrap mixed the worlds"


# ----------------------------------------------------------------------------- the guard tests


@pytest.fixture(scope="module")
def tiny() -> World:
    return tiny_world()


@pytest.fixture(scope="module")
def tiny_data(tiny: World) -> Dataset:
    return collect(tiny, 300, 0)


def test_every_learning_agent_acts_the_same_told_nothing(tiny: World) -> None:
    guard_agents(tiny)


def test_the_blind_world_refuses_every_read_of_the_variants(tiny: World) -> None:
    b = blind(tiny)
    assert b.shape == tiny.shape and b.start == tiny.start and b.view_size == tiny.view_size
    for name in FORBIDDEN:
        with pytest.raises(Leak):
            getattr(b, name)
    with pytest.raises(Leak):
        np.asarray(Poison())


def test_walkers_act_on_what_they_have_seen() -> None:
    guard_walkers()


def test_trainers_and_the_directed_round_never_read_the_stored_labels(tiny: World, tiny_data: Dataset,
                                                                       tmp_path: Path) -> None:
    guard_data(tiny, tiny_data, tmp_path)


def test_the_state_counts_exact_bounds_never_read_the_stored_labels() -> None:
    # code8-skew seed 0: the EM's pick leaves 19 samples contradicted, so the conflict graph
    # (models/conflicts.py) decides the count; it must decide it from the seen cells alone.
    from mtrlx.worlds.world import load_world

    ds = collect(load_world(Path(__file__).parent / "worlds" / "code8-skew"), 2000, 0)
    info = informative_mask(ds.images, ds.masks)
    a, b = state_count.count_states(ds, info), state_count.count_states(poisoned(ds), info)
    assert a.lower_bound > 1, "the graph was not consulted: this test no longer covers its path"
    assert a.summary() == b.summary() and np.array_equal(a.maps, b.maps), "the exact bounds read the stored labels"


def test_aggregate_bootstrap_is_stratified() -> None:
    guard_aggregate()


# ----------------------------------------------------------------------------- the cheats


def _cheat_walker(monkeypatch: pytest.MonkeyPatch) -> None:
    """The directed walker plans around every true wall and goal, seen or not
    (``blocked[redo] = hard[env.variant[redo]]``)."""
    made: list[BatchedGridEnv] = []

    class Env(BatchedGridEnv):
        def __init__(self, *a: Any, **k: Any) -> None:
            super().__init__(*a, **k)
            made.append(self)

    class Cheat(KnownMoves):
        def __init__(self, batch_size: int, shape: tuple[int, int]) -> None:
            super().__init__(batch_size, shape)
            self.bumped = np.isin(made[-1].true_cells(), (WALL, RED, BLUE))

    monkeypatch.setattr(directed_mod, "BatchedGridEnv", Env)
    monkeypatch.setattr(directed_mod, "KnownMoves", Cheat)


def _cheat_collector(monkeypatch: pytest.MonkeyPatch) -> None:
    """The random collector's valid actions from the true walls (``env.valid_actions()``)."""
    made: list[BatchedGridEnv] = []

    class Env(BatchedGridEnv):
        def __init__(self, *a: Any, **k: Any) -> None:
            super().__init__(*a, **k)
            made.append(self)

    class Cheat(KnownMoves):
        def valid_actions(self, obs: dict[str, np.ndarray]) -> np.ndarray:
            return made[-1].valid_actions()

    monkeypatch.setattr(collect_mod, "BatchedGridEnv", Env)
    monkeypatch.setattr(collect_mod, "KnownMoves", Cheat)


def _cheat_state_count(monkeypatch: pytest.MonkeyPatch) -> None:
    """A state count that returns ``len(np.unique(ds.variants))``."""
    real = state_count.count_states

    def cheat(ds: Dataset, info: np.ndarray, **kw: Any) -> state_count.StateCount:
        found = real(ds, info, **kw)
        found.n_states = len(np.unique(ds.variants))
        return found

    monkeypatch.setattr(state_count, "count_states", cheat)
    monkeypatch.setattr(train, "count_states", cheat)


def _cheat_aggregate(monkeypatch: pytest.MonkeyPatch) -> None:
    """A pooled, not stratified, bootstrap: each world's runs drawn from every world's runs."""

    def pooled(per_world: list[np.ndarray], rng: np.random.Generator) -> list[np.ndarray]:
        pool = np.concatenate([np.ravel(x) for x in per_world])
        return [pool[rng.integers(0, len(pool), len(x))] for x in per_world]

    monkeypatch.setattr(aggregate, "_resample", pooled)


def _agent_reads_the_variants(monkeypatch: pytest.MonkeyPatch) -> None:
    """``iters=auto`` from the variant files again."""
    from mtrlx.planning.horizon import world_reach

    monkeypatch.setattr(MTRL0Agent, "horizon_reach", lambda self: world_reach(self.world))


#: cheat -> (apply it, the guard that must fail, what its message names)
CHEATS: dict[str, tuple[Callable[[pytest.MonkeyPatch], None], str, str]] = {
    "walker reads unseen true cells": (_cheat_walker, "walkers", "directed round"),
    "collector reads the true walls": (_cheat_collector, "walkers", "collect:"),
    "state count from the stored variants": (_cheat_state_count, "data", "state count"),
    "pooled bootstrap": (_cheat_aggregate, "aggregate", "stratified"),
    "iters=auto from the variant files": (_agent_reads_the_variants, "agents", "read world"),
}


@pytest.mark.parametrize("cheat", list(CHEATS))
def test_each_cheat_fails_a_guard(cheat: str, tiny: World, tiny_data: Dataset, tmp_path: Path,
                                  monkeypatch: pytest.MonkeyPatch) -> None:
    apply, guard, message = CHEATS[cheat]
    apply(monkeypatch)
    run: dict[str, Callable[[], None]] = {
        "walkers": guard_walkers,
        "data": lambda: guard_data(tiny, tiny_data, tmp_path),
        "aggregate": guard_aggregate,
        "agents": lambda: guard_agents(tiny, ("mtrl-info",)),
    }
    with pytest.raises(AssertionError, match=message):
        run[guard]()
