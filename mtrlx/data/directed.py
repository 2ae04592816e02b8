"""Directed collection: episodes that go where the data (or a model) say the variants differ.

The random collector (``mtrlx.data.collect``) knows nothing; on large worlds few of its walks see the
marker and the good goal together, and a model can only learn which goal goes with which marker from
samples that show both. A second round goes to the *disputed* cells: where the hypotheses of a
model trained on the first round disagree (``mtrlx.agents.explore.explore_round``, ``collect
--explore``), or, in the default pipeline's round (``mtrlx.models.directed``), the cells the data
have seen in different colours. Those are the cells that decide the variant, so a walker that keeps
going to the nearest such cell it has not yet seen gathers the evidence the model lacks. That is the
paper's exploration idea (look where the model is unsure) used to collect data for the model rather
than to act; the episodes still carry no reward signal and read nothing of the variant files.

The walker, per step and episode: targets are the unseen disputed cells (once none is left, every
unseen cell); it moves to a neighbour that is one step closer to a target by breadth-first
distance over its seen map (seen walls and goals block: a goal ends the walk), ties and the
no-target case broken by the same per-episode uniforms as the random walk (persistence included).
It reads only the observation and its own bumps (``mtrlx.env.observed``), never the variant.
Distances are recomputed only for episodes whose target count changed, whose last move bumped or
that saw a wall or goal come into view on the plan's field, so a step costs a BFS only where the
plan went stale. Episode ``i`` does not depend on the batch.
It lives in ``data/`` (it is data collection) so that the models layer's default pipeline can run it.
"""

from __future__ import annotations

import numpy as np

from mtrlx.data.collect import Dataset, persistent_choice, walk_world
from mtrlx.env import MOVES, BatchedGridEnv
from mtrlx.env.observed import KnownMoves, codes_at, seen_codes
from mtrlx.errors import DataError
from mtrlx.io_utils import provenance
from mtrlx.worlds.cells import BLUE, RED, WALL
from mtrlx.worlds.distance import UNREACHED, bfs_distance_near
from mtrlx.worlds.world import World


def disputed_cells(cells: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: cells where the hypotheses ``cells (S, H, W)`` do not all agree."""
    c = np.asarray(cells)
    return np.asarray((c != c[:1]).any(0))


def directed_collect(
    world: World | str, hypotheses: np.ndarray, episodes: int, seed: int, *, batch_size: int = 256,
    persistence: float = 0.8, max_steps: int | None = None,
) -> Dataset:
    """``episodes`` end-of-episode seen maps of the directed walker (module docstring) on ``world``,
    aiming at the cells where ``hypotheses (S, H, W)`` (palette codes) disagree."""
    hyp = np.asarray(hypotheses)
    shape = resolve_shape(world)
    if hyp.ndim != 3 or hyp.shape[1:] != shape:
        raise DataError(f"hypotheses must be (S, {shape[0]}, {shape[1]}) maps, got {hyp.shape}")
    return directed_collect_at(world, disputed_cells(hyp), episodes, seed, batch_size=batch_size,
                               persistence=persistence, max_steps=max_steps,
                               aim=f"the model's {len(hyp)} hypotheses disagree")


def resolve_shape(world: World | str) -> tuple[int, int]:
    from mtrlx.env import resolve_world

    return resolve_world(world).shape


def directed_collect_at(
    world: World | str, disputed: np.ndarray, episodes: int, seed: int, *, batch_size: int = 256,
    persistence: float = 0.8, max_steps: int | None = None, aim: str = "the disputed cells",
) -> Dataset:
    """``directed_collect`` aimed at the cells ``disputed (H, W)`` bool (``aim`` says what they are,
    for the dataset's ``collector``)."""
    w = walk_world(world, max_steps, episodes)
    H, W = w.shape
    disputed = np.asarray(disputed, dtype=bool)
    if disputed.shape != (H, W):
        raise DataError(f"disputed cells must be a ({H}, {W}) mask, got {disputed.shape}")
    ss = np.random.SeedSequence([seed, 0xD1EC7])  # another stream than the random round's
    env_seeds = ss.generate_state(episodes, dtype=np.uint32).astype(np.int64)
    action_seqs = ss.spawn(episodes)
    out = (np.zeros((episodes, 3, H, W), np.uint8), np.zeros((episodes, H, W), np.uint8),
           np.zeros(episodes, np.int64), np.zeros(episodes, np.int64), np.zeros(episodes, np.int8))
    for lo in range(0, episodes, batch_size):
        hi = min(episodes, lo + batch_size)
        env = BatchedGridEnv(w, hi - lo, copy_obs=False)
        env.reset(seed=env_seeds[lo:hi].tolist())
        u = np.stack([np.random.default_rng(action_seqs[i]).random((env.max_steps, 2)) for i in range(lo, hi)])
        _walk(env, disputed, u, persistence)
        obs = env.observation()
        out[0][lo:hi] = np.round(obs["image"] * 255).astype(np.uint8)
        out[1][lo:hi] = obs["mask"]
        out[2][lo:hi], out[3][lo:hi] = env.variant, env.t
        out[4][lo:hi] = np.sign(env.final_reward).astype(np.int8)
    meta = {"world": w.name, "shape": [H, W], "n_variants": w.n_variants, "variant_names": list(w.variant_names),
            "collector": f"directed (nearest unseen cell where {aim}; persistence={persistence})",
            "config": {"episodes": episodes, "seed": seed, "persistence": persistence, "max_steps": max_steps,
                       "disputed_cells": int(disputed.sum())},
            "walk_steps": int(w.max_steps), "provenance": provenance()}
    return Dataset(out[0], out[1], out[2], out[3], out[4], meta)


def _walk(env: BatchedGridEnv, disputed: np.ndarray, u: np.ndarray, persistence: float) -> None:
    """Step ``env`` to the end with the directed walker. It reads only what the episodes observe (the
    seen map, the position, whether an episode ended) and its own bumps: never the variant or its
    walls (``tests/test_blind.py`` holds it to that)."""
    obs = env.observation()
    B, H, W = obs["mask"].shape
    rows = np.arange(B)
    dist = np.full((B, H, W), UNREACHED, dtype=np.int64)
    radius = np.zeros(B, dtype=np.int64)  # dist is exact up to here (bfs_distance_near)
    blocked = np.zeros((B, H, W), dtype=bool)  # seen walls and goals (and cells bumped into), as of the last plan
    planned = np.zeros((B, H, W), dtype=bool)  # the cells seen at the last plan
    known = KnownMoves(B, (H, W))
    n_targets = np.full(B, -1, dtype=np.int64)
    stale = np.ones(B, dtype=bool)
    prev = np.full(B, -1, dtype=np.int64)
    done = np.zeros(B, dtype=bool)
    step = 0
    while not done.all():
        seen = obs["mask"] > 0
        pos = obs["position"]
        targets = disputed[None] & ~seen
        none = ~targets.any((1, 2))
        targets[none] = ~seen[none]  # nothing disputed left unseen: the unseen rest
        count = targets.sum((1, 2))
        here = dist[rows, pos[:, 0], pos[:, 1]]
        beyond = ((here == UNREACHED) & (radius < np.iinfo(np.int64).max)) | (here >= radius)
        # A wall or goal come into view where the plan's field ran through it: the plan is stale (a
        # walker that kept it oscillated at the first bend of a corridor).
        b, r, c = np.nonzero(seen & ~planned & (dist != UNREACHED))
        hit = np.isin(codes_at(obs["image"], b, r, c), (WALL, RED, BLUE))
        walled = np.zeros(B, dtype=bool)
        walled[b[hit]] = True
        redo = (stale | (count != n_targets) | beyond | walled) & ~done
        if redo.any():
            planned[redo] = seen[redo]
            # A seen cell shows its true colour, so the observed image gives its code.
            blocked[redo] = np.isin(seen_codes(obs["image"][redo], obs["mask"][redo]), (WALL, RED, BLUE)) \
                | known.bumped[redo]
            dist[redo], radius[redo] = bfs_distance_near(~blocked[redo], targets[redo], pos[redo])
            n_targets[redo] = count[redo]
        valid = known.valid_actions(obs)
        nb = pos[:, None, :] + MOVES[None]  # (B, 4, 2)
        r, c = np.clip(nb[..., 0], 0, H - 1), np.clip(nb[..., 1], 0, W - 1)
        d = dist[rows[:, None], r, c]
        # A blocked cell has the distance at which BFS entered it; never step onto it (a goal ends the walk).
        d = np.where(valid & (d != UNREACHED) & ~blocked[rows[:, None], r, c], d, np.iinfo(np.int64).max)
        here = dist[rows, pos[:, 0], pos[:, 1]]
        closer = d < np.where(here == UNREACHED, np.iinfo(np.int64).max, here)[:, None]
        best = closer & (d == d.min(1, keepdims=True))
        # No step closer (no target in reach, or standing where the plan ran out): the random walk.
        safe = valid & ~blocked[rows[:, None], r, c]
        pool = np.where(best.any(1)[:, None], best, np.where(safe.any(1)[:, None], safe, valid))
        a = persistent_choice(pool, u[:, step], prev, persistence)
        before, active = pos.copy(), ~done
        obs, _, terminated, truncated, _ = env.step(a)
        known.moved(before, a, obs["position"], active)
        done = done | terminated | truncated
        stale = (obs["position"] == before).all(1)  # a bump: a wall the plan did not know
        prev = a
        step += 1


def append_datasets(first: Dataset, second: Dataset) -> Dataset:
    """``first`` then ``second`` as one dataset; ``meta["rounds"]`` lists both collections."""
    if first.images.shape[1:] != second.images.shape[1:]:
        raise DataError(f"datasets of different maps: {first.images.shape[1:]} vs {second.images.shape[1:]}")
    rounds = list(first.meta.get("rounds") or [{k: first.meta.get(k) for k in ("collector", "config", "walk_steps")}])
    rounds.append({k: second.meta.get(k) for k in ("collector", "config", "walk_steps")})
    meta = {**first.meta, "rounds": rounds, "collector": "; then ".join(str(r["collector"]) for r in rounds)}
    cat = [np.concatenate([a, b]) for a, b in zip(
        (first.images, first.masks, first.variants, first.lengths, first.outcomes),
        (second.images, second.masks, second.variants, second.lengths, second.outcomes), strict=True)]
    return Dataset(cat[0], cat[1], cat[2], cat[3], cat[4], meta)


__all__ = ["append_datasets", "directed_collect", "directed_collect_at", "disputed_cells"]
