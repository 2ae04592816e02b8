"""The random collector: end-of-episode seen maps of epsilon = 1 episodes.

A dataset file (``runs/<world>/dataset_seed<k>.npz``, written atomically, loaded with
``allow_pickle=False``) holds:

- ``images``   uint8 ``(N, 3, H, W)``: the seen map at the end of the episode, 0-255, unseen 0;
- ``masks``    uint8 ``(N, H, W)``: 1 where the cell was seen;
- ``variants`` int64 ``(N,)``: the episode's variant index;
- ``lengths``  int64 ``(N,)``: steps taken;
- ``outcomes`` int8  ``(N,)``: 1 success, -1 failure, 0 timeout;
- ``meta``     a JSON string: world, seed, episodes, collector, format version, provenance, and
  ``variant_names``, the variants it drew from: on a world with a split (``world.toml`` ``test``)
  only the train variants (``World.train_world``; ``variants`` indexes them), with ``held_out`` and
  ``train_digest``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mtrlx.env import BatchedGridEnv, resolve_world
from mtrlx.env.observed import KnownMoves
from mtrlx.errors import DataError
from mtrlx.io_utils import atomic_path, check_stored, provenance
from mtrlx.worlds.blocks import label_blocks
from mtrlx.worlds.world import World

FORMAT_VERSION = 1


@dataclass
class CollectConfig:
    """Random collection: ``episodes`` epsilon = 1 episodes, only actions that stay on the grid and off
    the walls the walk knows of (seen, or bumped into: ``mtrlx.env.observed.KnownMoves``, never the
    variant's walls; with a view of side >= 3 the neighbours are always seen, so these are the true
    valid actions).

    ``persistence`` is the probability of repeating the previous action when it is still allowed
    (otherwise a uniformly random allowed action); 0 is the paper's uniform collector. Why not 0:
    a uniform random walk of 200 steps stays within ~14 cells of the start, so on BW-H only ~0.9%
    of 2000 samples see the marker *and* a goal, and the VAE learns the marker and the goals as
    independent factors (goal blocks blended in every sample; results/models/README.md). With
    persistence 0.8 the walk covers the map (BW-H: 32% of samples see both, BW-E 60%, quad 55%),
    still knowing nothing about the task.
    """

    world: str = "bw-h"
    # 2000, not the paper's 400: with 400 random episodes a BW-E goal block is seen in 0-4 samples and
    # some of its cells in none, so no model can learn it (results/models/README.md has the counts).
    episodes: int = 2000
    seed: int = 0
    batch_size: int = 1024  # episodes stepped together; does not change the data
    persistence: float = 0.8
    # Steps per collection walk; None: the rule of ``walk_steps`` (the world's max_steps on a world of
    # at most 28 x 28 free cells, longer on larger grids).
    max_steps: int | None = None


#: Free cells of the paper's worlds (28 x 28): the size at which ``walk_steps`` is the world's max_steps.
PAPER_CELLS = 28 * 28


def walk_steps(world: World) -> int:
    """Default steps of a collection walk: ``max_steps x max(1, sqrt(free cells / 784))``, rounded.

    The rule, from the grid alone (never the variants): a persistent random walk is diffusive over
    long times, so reaching a point f times further away takes ~f^2 times the steps. A world's
    ``max_steps`` already grows with its side (generated worlds: 200 (H + W) / 56), i.e. with one
    factor f = sqrt(free / 784); the walk adds the other. On the paper's 28 x 28 worlds (and any
    world of at most 784 free cells) it is exactly ``max_steps``, so their data are unchanged. At
    112 x 112 (f = 4) walks of 4 x 800 steps: the four-times-longer walks that brought the share of
    samples seeing marker and good goal from 1.5% back to 17% (issue 20; more episodes did not).
    The episode count stays ``CollectConfig.episodes`` at every size for the same reason. Capped at
    the world's ``limits.max_steps_bound``."""
    from mtrlx.limits import max_steps_bound
    from mtrlx.worlds.world import WALL

    free = int((np.asarray(world.variants[0]) != WALL).sum())
    steps = round(world.max_steps * max(1.0, math.sqrt(free / PAPER_CELLS)))
    return int(min(steps, max_steps_bound(*world.shape)))


@dataclass
class Dataset:
    images: np.ndarray
    masks: np.ndarray
    variants: np.ndarray
    lengths: np.ndarray
    outcomes: np.ndarray
    meta: dict

    def __len__(self) -> int:
        return int(self.variants.shape[0])

    def float_images(self) -> np.ndarray:
        """``(N, 3, H, W)`` float32 in [0, 1]."""
        return self.images.astype(np.float32) / 255.0


def walk_world(world: World | str, max_steps: int | None, episodes: int) -> World:
    """The world's train variants (``World.train_world``: a collector never sees a held-out variant)
    with a collection walk's length as its ``max_steps`` (``walk_steps`` unless given), after
    checking it and ``episodes``; shared by the random and the directed collectors."""
    w = resolve_world(world).train_world()
    steps = walk_steps(w) if max_steps is None else max_steps
    if steps != w.max_steps:
        from dataclasses import replace

        from mtrlx.limits import check_max_steps

        w = replace(w, max_steps=check_max_steps("--max-steps", steps, *w.shape))
    if episodes < 1:
        raise DataError(f"episodes must be >= 1, got {episodes}")
    return w


def persistent_choice(pool: np.ndarray, u: np.ndarray, prev: np.ndarray, persistence: float) -> np.ndarray:
    """One step of the persistent random walk: the previous action where it is still in ``pool
    (B, 4)`` and ``u[:, 0] < persistence``, else the ``u[:, 1]``-th allowed action."""
    n = pool.sum(1)
    k = np.minimum((u[:, 1] * n).astype(np.int64), np.maximum(n - 1, 0))
    a = np.argmax(np.cumsum(pool, axis=1) > k[:, None], axis=1)  # index of the k-th allowed action
    keep = (prev >= 0) & (u[:, 0] < persistence) & pool[np.arange(len(pool)), np.maximum(prev, 0)]
    return np.where(keep, prev, a)


def collect(
    world: World | str, episodes: int, seed: int, *, batch_size: int = 1024,
    persistence: float = CollectConfig.persistence, progress: Callable[[int], None] | None = None,
    max_steps: int | None = None,
) -> Dataset:
    """Run ``episodes`` random episodes; episode ``i`` is independent of the batch size.
    ``max_steps`` is the length of the walks; None: ``walk_steps(world)`` (see ``CollectConfig``)."""
    w = walk_world(world, max_steps, episodes)
    if not 0.0 <= persistence < 1.0:
        raise DataError(f"persistence must be in [0, 1), got {persistence}")
    ss = np.random.SeedSequence(seed)
    env_seeds = ss.generate_state(episodes, dtype=np.uint32).astype(np.int64)
    action_seqs = ss.spawn(episodes)
    H, W = w.shape
    out_img = np.zeros((episodes, 3, H, W), dtype=np.uint8)
    out_mask = np.zeros((episodes, H, W), dtype=np.uint8)
    out_var = np.zeros(episodes, dtype=np.int64)
    out_len = np.zeros(episodes, dtype=np.int64)
    out_outc = np.zeros(episodes, dtype=np.int8)
    for lo in range(0, episodes, batch_size):
        hi = min(episodes, lo + batch_size)
        B = hi - lo
        env = BatchedGridEnv(w, B, copy_obs=False)  # only the last observation is read, right away
        obs, _ = env.reset(seed=env_seeds[lo:hi].tolist())
        # Two uniforms per episode and step (keep?, which action), drawn per episode so the data do
        # not depend on batching.
        u = np.stack([np.random.default_rng(action_seqs[i]).random((env.max_steps, 2)) for i in range(lo, hi)])
        step = 0
        prev = np.full(B, -1, dtype=np.int64)
        known = KnownMoves(B, (H, W))  # the moves the walk may take, from what it has seen (never the walls)
        while not env.done.all():
            a = persistent_choice(known.valid_actions(obs), u[:, step], prev, persistence)
            prev, before, active = a, obs["position"].copy(), ~env.done
            obs, *_ = env.step(a)
            known.moved(before, a, obs["position"], active)
            step += 1
        out_img[lo:hi] = np.round(obs["image"] * 255).astype(np.uint8)
        out_mask[lo:hi] = obs["mask"]
        out_var[lo:hi] = env.variant
        out_len[lo:hi] = env.t
        out_outc[lo:hi] = np.sign(env.final_reward).astype(np.int8)
        if progress is not None:
            progress(B)
    meta = {
        "format_version": FORMAT_VERSION, "world": w.name, "shape": [H, W],
        "n_variants": w.n_variants, "variant_names": list(w.variant_names),
        "config": asdict(CollectConfig(world=w.name, episodes=episodes, seed=seed, batch_size=batch_size,
                                       persistence=persistence, max_steps=max_steps)),
        "collector": f"random walk (persistence={persistence}; grid- and wall-leaving actions excluded)",
        "walk_steps": int(w.max_steps),
        **split_meta(world),
        "provenance": provenance(),
    }
    return Dataset(out_img, out_mask, out_var, out_len, out_outc, meta)


def split_meta(world: World | str) -> dict[str, object]:
    """What a dataset records of the world's split: the held-out stems and the train set's digest
    (``variant_names`` is already the train variants it drew from). Empty without a split, so the
    datasets of worlds without one are what they were."""
    from mtrlx.identity import train_digest

    w = resolve_world(world)
    if not w.has_split:
        return {}
    return {"held_out": list(w.test), "train_digest": train_digest(w)}


def dataset_path(runs: Path, world: str, seed: int) -> Path:
    return Path(runs) / world / f"dataset_seed{seed}.npz"


def save_dataset(ds: Dataset, path: Path) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(
                f, images=ds.images, masks=ds.masks, variants=ds.variants, lengths=ds.lengths,
                outcomes=ds.outcomes, meta=np.array(json.dumps(ds.meta)),
            )


def load_dataset(path: Path, world: World | None = None) -> Dataset:
    """Load and check a dataset file; any fault is a one-line DataError naming the file."""
    path = Path(path)
    if not path.exists():
        import re

        from mtrlx.identity import command

        m = re.fullmatch(r"dataset_seed(\d+)\.npz", path.name)
        hint = "mtrlx collect" if world is None else command(
            "collect", world, int(m.group(1)) if m else None, path.parent.parent if m else None)
        raise DataError(f"{path}: dataset not found (make it with `{hint}`)")
    check_stored(path, "dataset", DataError)  # size and decoded size, before np.load decodes anything
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in ("images", "masks", "variants", "lengths", "outcomes", "meta")}
    except KeyError as e:
        raise DataError(f"{path}: not an mtrlx dataset (missing {e})") from None
    except Exception as e:
        raise DataError(f"{path}: unreadable or truncated dataset ({type(e).__name__})") from None
    try:
        meta = json.loads(str(arrays["meta"]))
    except ValueError:
        meta = None
    if not isinstance(meta, dict):
        raise DataError(f"{path}: corrupt metadata (not a JSON object)")
    # Check dtypes and ranks before any shape arithmetic, so that a damaged file is a DataError.
    for key, dtype, ndim in (("images", np.uint8, 4), ("masks", np.uint8, 3), ("variants", np.int64, 1),
                             ("lengths", np.int64, 1), ("outcomes", np.int8, 1)):
        a = arrays[key]
        if a.dtype != dtype or a.ndim != ndim:
            raise DataError(f"{path}: {key} is {a.dtype} with {a.ndim} dimensions, expected {np.dtype(dtype)} "
                            f"with {ndim}")
    n = arrays["variants"].shape[0]
    img, msk = arrays["images"], arrays["masks"]
    if (img.shape[1] != 3 or msk.shape != (n, img.shape[2], img.shape[3]) or img.shape[0] != n
            or arrays["lengths"].shape != (n,) or arrays["outcomes"].shape != (n,)):
        raise DataError(f"{path}: inconsistent array shapes {img.shape} / {msk.shape} / {n}")
    if world is not None:
        world = world.train_world()  # the indices of ``variants`` are the train variants'
        # Same-sized worlds (bw-e, bw-h, quad) would pass the shape check below.
        if meta.get("world") != world.name:
            raise DataError(f"{path}: collected on world {meta.get('world')!r}, not on world {world.name}")
        if tuple(img.shape[2:]) != world.shape:
            raise DataError(f"{path}: maps are {img.shape[2]}x{img.shape[3]} but world {world.name} is "
                            f"{world.shape[0]}x{world.shape[1]}")
        # The stored variant labels are not checked against the world here: the trainers never read
        # them (tests/test_blind.py poisons them); the scorers that do check them (``labels``).
        # A dataset of another split: its train set's digest differs (what it drew from, never the
        # labels of what it drew: those are not read here)
        digest = meta.get("train_digest")
        if digest is not None:
            from mtrlx.identity import train_digest

            if digest != train_digest(world):
                held = meta.get("held_out")
                raise DataError(f"{path}: collected on another split of world {world.name} (held out then: "
                                f"{', '.join(map(str, held)) if isinstance(held, list) and held else 'none'}; "
                                f"now: {', '.join(world.test) or 'none'}); recollect with `mtrlx collect`")
    return Dataset(img, msk, arrays["variants"], arrays["lengths"], arrays["outcomes"], meta)


def labels(ds: Dataset, world: World) -> np.ndarray:
    """``ds.variants`` checked against ``world``: the true variants, for scoring only (coverage, model
    quality); a label out of range is a one-line DataError."""
    v = np.asarray(ds.variants)
    if v.size and (int(v.min()) < 0 or int(v.max()) >= world.n_variants):
        raise DataError(f"dataset of world {ds.meta.get('world')!r}: variant index out of range for world {world.name}")
    return v


def coverage(ds: Dataset, world: World) -> dict[str, dict[str, float]]:
    """Per variant: fraction of its samples that saw any cell of each distinguishing block.

    Blocks are the connected groups of cells whose content differs between variants, labelled by
    the cell colour they hold in that variant (e.g. ``marker``, ``goal@25,0``).
    """
    from mtrlx.worlds.world import MARKERS

    world = world.train_world()  # the dataset's variant indices are the train variants'
    diff = world.distinguishing_mask()
    out: dict[str, dict[str, float]] = {}
    blocks = label_blocks(diff)
    truth = labels(ds, world)
    for v, name in enumerate(world.variant_names):
        sel = truth == v
        res: dict[str, float] = {"samples": float(sel.sum())}
        for lab in range(1, blocks.max() + 1):
            cells = blocks == lab
            r, c = np.argwhere(cells)[0]
            kind = "marker" if world.variants[v][r, c] in MARKERS else "goal"
            key = f"{kind}@{r},{c}"
            seen_any = (ds.masks[sel][:, cells] > 0).any(axis=1)
            res[key] = float(seen_any.mean()) if sel.any() else 0.0
        out[name] = res
    return out


def coverage_summary(ds: Dataset, world: World) -> dict[str, float]:
    """Whole-dataset coverage: fraction of samples that saw any marker cell (``marker``), each goal
    block (``goal_min`` / ``goal_mean`` over the blocks), the marker and at least one goal
    (``marker_and_goal``), and the marker and the variant's own blue goal (``marker_and_good``).

    A model can only learn which goal goes with which marker from samples that show both, so
    ``marker_and_good`` is the number to watch as worlds grow (README "Worlds beyond the paper").
    """
    from mtrlx.worlds.world import BLUE, MARKERS, RED

    world = world.train_world()
    seen = np.asarray(ds.masks) > 0
    v = np.asarray(world.variants)
    marker = np.isin(v, MARKERS).any(0)
    goals = label_blocks(((v == RED) | (v == BLUE)).any(0))
    saw_marker = (seen & marker).any((1, 2))
    per_goal = np.stack([(seen & (goals == g)).any((1, 2)) for g in range(1, goals.max() + 1)], 1) \
        if goals.max() else np.zeros((len(ds), 0), dtype=bool)
    good = v[labels(ds, world)] == BLUE  # (N, H, W): each sample's own blue cells
    saw_good = (seen & good).any((1, 2))
    n = max(1, len(ds))
    return {
        "samples": float(len(ds)), "marker": float(saw_marker.sum() / n),
        "goal_min": float(per_goal.mean(0).min()) if per_goal.size else float("nan"),
        "goal_mean": float(per_goal.mean()) if per_goal.size else float("nan"),
        "marker_and_goal": float((saw_marker & per_goal.any(1)).sum() / n),
        "marker_and_good": float((saw_marker & saw_good).sum() / n),
        "mean_length": float(np.asarray(ds.lengths).mean()) if len(ds) else float("nan"),
    }

