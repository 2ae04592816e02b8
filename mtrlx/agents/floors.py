"""Does each factor of a compositional family change the Bayes-optimal path? (``worlds generate
--factors``: a factor the optimal agent can ignore tests nothing.)

``bayes`` (the exact belief planner over every variant, world weights) is run without noise
(epsilon 0) once on each variant, every variant with the same random stream for its ties: the
walk's length is the variant's exact floor without noise. Factor k *matters* when some two
variants that differ in factor k alone have different floors (the optimal agent's path, and its
cost, depend on it). ``generate_compositional`` resamples the layout until every factor matters
and every walk succeeds. Reads the variant files: a reference, like
``bayes``, never part of what learns.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from mtrlx.env import BatchedGridEnv
from mtrlx.worlds.world import World


def bayes_walks(world: World, *, seed: int = 0) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """``(lengths (V,), walks, success (V,))``: each variant's epsilon-0 ``bayes`` episode, its
    positions in order, and whether it reached the blue goal."""
    from mtrlx.agents.bayes import BayesAgent

    V = world.n_variants
    agent = BayesAgent(world, epsilon=0.0)
    env = BatchedGridEnv(world, V)
    obs, info = env.reset(seed=[seed] * V, variants=np.arange(V))
    agent.reset(V, np.random.default_rng(seed))
    # the tie-breaking draws are per step and per episode; give every episode the same ones
    trail = [np.array(obs["position"], dtype=np.int64)]
    while not env.done.all():
        a = np.asarray(agent.act(obs, info, ~env.done), dtype=np.int64)
        obs, _, _, _, info = env.step(a)
        trail.append(np.array(obs["position"], dtype=np.int64))
    t = np.stack(trail, axis=1)  # (V, T+1, 2)
    lengths = env.t.copy()
    return lengths, [t[v, : lengths[v] + 1] for v in range(V)], env.final_reward > 0


def factor_effects(world: World, codes: np.ndarray, *, seed: int = 0) -> dict[str, Any]:
    """``{"floors": {stem: steps}, "matters": [bool per factor], "success": [bool per variant]}`` for the
    variants' factor values ``codes (V, K)`` (0/1)."""
    lengths, walks, ok = bayes_walks(world, seed=seed)
    codes = np.asarray(codes, dtype=np.int64)
    V, K = codes.shape
    matters = []
    for k in range(K):
        pairs = [(a, b) for a, b in itertools.combinations(range(V), 2)
                 if (codes[a] != codes[b])[k] and (codes[a] != codes[b]).sum() == 1]
        matters.append(any(lengths[a] != lengths[b] for a, b in pairs))
    return {"floors": {n: int(x) for n, x in zip(world.variant_names, lengths, strict=True)},
            "matters": matters, "success": [bool(x) for x in ok]}


#: Layouts tried before ``generate_compositional`` gives up.
LAYOUT_TRIES = 20


def generate_compositional(params: Any, out: Any, *, force: bool = False) -> tuple[list[Any], dict[str, Any]]:
    """Draw, check and write a compositional family (``mtrlx.worlds.compose``): the first layout seed
    (``seed``, ``seed + 1``, ...) whose every factor changes the floor of some pair of variants and
    whose every variant ``bayes`` solves; the floors go into ``world.toml``. A WorldError when
    ``LAYOUT_TRIES`` layouts all have a factor the optimal agent can ignore."""
    from mtrlx.errors import WorldError
    from mtrlx.worlds.compose import FACTORS, compose, write_composed

    params.validate()
    codes = np.array(list(itertools.product((0, 1), repeat=params.factors)))
    last: dict[str, Any] = {}
    for t in range(LAYOUT_TRIES):
        comp = compose(params, layout_seed=params.seed + t)
        n = len(comp.names)
        w = World(name="candidate", variants=comp.variants, variant_names=comp.names, weights=np.full(n, 1.0 / n),
                  start=comp.start, max_steps=round(200 * (params.height + params.width) / 56))
        last = factor_effects(w, codes)
        if all(last["matters"]) and all(last["success"]):
            eff = {"floors": last["floors"], "factors_matter": dict(zip(FACTORS, last["matters"], strict=False))}
            return write_composed(comp, out, force=force, effects=eff), last
    ignored = [FACTORS[k] for k, m in enumerate(last.get("matters", [])) if not m]
    raise WorldError(f"{out}: in {LAYOUT_TRIES} layouts the optimal agent could ignore factor(s) "
                     f"{', '.join(ignored) or '?'}; try another --seed or size")


__all__ = ["LAYOUT_TRIES", "bayes_walks", "factor_effects", "generate_compositional"]
