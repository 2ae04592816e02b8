"""Measured model quality (issue 3, item 7): decoded maps, informed and uninformed posteriors.

Held-out partial maps come from a fresh random collection (seed ``10_000 + seed``), never the
training data. A decoded map's *variant* is the world variant whose cells it matches on most of
the distinguishing cells (``world.distinguishing_mask()``, nearest palette colours); it is *pure*
when it matches that variant on at least ``PURE_FRACTION`` of them.

- ``map_acc``: cells of the K samples drawn for held-out maps that saw a decisive cell, compared with
  the true variant's full map; ``goal_acc`` / ``marker_acc`` on the goal and marker blocks alone;
  the minimum over variants is reported (``*_min``).
- ``informed_right``: fraction of those samples that are the right variant.
- ``uninformed_*``: samples for the start window alone and for held-out maps that saw no
  distinguishing cell: fraction pure and each variant's share (minimum share reported).

``quality_rows`` measures every posterior the agents can run side by side: ``alg1`` (the paper's
Algorithm 1, VAE as ``train-vae`` made it), ``likelihood`` (the project's, tuned decoder) and
``exact`` (the test double over the variant files: the ceiling, and a check of the measure itself).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mtrlx.data.collect import collect
from mtrlx.env import BatchedGridEnv
from mtrlx.models.ensure import ensure_models
from mtrlx.models.sampler import PosteriorSampler
from mtrlx.worlds.world import EMPTY, MARKERS, START, World, rgb_to_cells

PURE_FRACTION = 0.95
#: What ``model-quality`` reports, side by side: the agents' three ``posterior`` values.
QUALITY_POSTERIORS = ("alg1", "likelihood", "exact")


def classify_maps(world: World, maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``maps (..., 3, H, W)`` -> (variant index ``(...)``, match fraction on distinguishing cells)."""
    diff = world.distinguishing_mask()
    cells = rgb_to_cells(maps)
    cells[cells == START] = EMPTY
    true = np.stack([world.cells(v) for v in range(world.n_variants)])  # (V, H, W)
    match = (cells[..., None, :, :] == true)[..., diff].mean(-1)  # (..., V)
    return match.argmax(-1), match.max(-1)


def decisive_cells(world: World) -> np.ndarray:
    """``(V, H, W)`` bool: cells whose colour in variant v differs from every other variant's."""
    v = world.variants
    out = np.ones(v.shape, dtype=bool)
    for a in range(v.shape[0]):
        for b in range(v.shape[0]):
            if a != b:
                out[a] &= v[a] != v[b]
    return out


@dataclass
class Quality:
    world: str
    seed: int
    posterior: str
    n_hidden: int
    states_found: int
    n_variants: int
    variants_scored: int
    map_acc_min: float
    goal_acc_min: float
    marker_acc_min: float
    informed_n: int
    informed_right: float
    uninformed_n: int
    uninformed_pure: float
    uninformed_share_min: float
    uninformed_shares: str
    start_pure: float
    start_share_min: float
    start_shares: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _shares(idx: np.ndarray, n: int) -> np.ndarray:
    return np.bincount(idx.reshape(-1), minlength=n)[:n] / max(1, idx.size)


def measure(
    sampler: Any, world: World, seed: int, *, episodes: int = 1000, k: int = 10, posterior: str | None = None,
    states_found: int = 0,
) -> Quality:
    """Measure one trained (world, seed) model on held-out random maps (see the module docstring).
    ``sampler``: a ``PosteriorSampler`` or anything with its ``sample``; ``posterior`` names it
    (default: ``sampler.posterior``); ``states_found`` is what the model's JSON records (0: unknown).
    The held-out walks are the agent's own episode length (``world.max_steps``), whatever the
    training collector's walk rule (``collect.walk_steps``)."""
    name = posterior if posterior is not None else str(sampler.posterior)
    # On a world with held-out variants the scores are on the train variants: the held-out walks are
    # fresh episodes, not fresh variants (the dataset's indices are the train world's).
    world = world.train_world()
    rng = np.random.default_rng(20_000 + seed)
    ds = collect(world, episodes, 10_000 + seed, max_steps=world.max_steps)
    img, msk = ds.float_images(), ds.masks
    V = world.n_variants
    diff = world.distinguishing_mask()
    dec = decisive_cells(world)
    seen = msk > 0
    decisive_seen = (seen & dec[ds.variants]).any((1, 2))
    blind = ~(seen & diff).any((1, 2))
    true = np.stack([world.cells(v) for v in range(V)])
    goal_cells = diff & ~np.isin(world.variants, MARKERS).any(0)
    marker_cells = diff & np.isin(world.variants, MARKERS).any(0)
    acc, gacc, macc = [], [], []
    right = []
    sel = np.flatnonzero(decisive_seen)
    if sel.size:
        smp = sampler.sample(img[sel], msk[sel], k, rng)
        cells = rgb_to_cells(smp)
        cells[cells == START] = EMPTY
        tv = true[ds.variants[sel]][:, None]  # (n, 1, H, W)
        ok = cells == tv
        var, _ = classify_maps(world, smp)
        right.append((var == ds.variants[sel][:, None]).mean())
        for v in range(V):
            rows = ds.variants[sel] == v
            if rows.any():
                acc.append(ok[rows].mean())
                gacc.append(ok[rows][..., goal_cells].mean() if goal_cells.any() else 1.0)
                macc.append(ok[rows][..., marker_cells].mean() if marker_cells.any() else 1.0)
            # A variant no held-out map showed decisively is not scored (it used to count as 0.0,
            # which read as a wrong model on 56 x 56 with 16 variants where it was no data);
            # ``variants_scored`` says how many were.
    # uninformed: held-out maps that saw no distinguishing cell, and the start window alone
    ub = np.flatnonzero(blind)
    if ub.size:
        var_u, frac_u = classify_maps(world, sampler.sample(img[ub], msk[ub], k, rng))
        sh_u = _shares(var_u, V)
        pure_u = float((frac_u >= PURE_FRACTION).mean())
    else:
        sh_u, pure_u = np.full(V, np.nan), float("nan")
    env = BatchedGridEnv(world, 200)
    obs, _ = env.reset(seed=seed)
    if ((obs["mask"][0] > 0) & diff).any():  # the start window itself tells the variants apart
        sh_s, pure_s = np.full(V, np.nan), float("nan")
    else:
        var_s, frac_s = classify_maps(world, sampler.sample(obs["image"], obs["mask"], k, rng))
        sh_s, pure_s = _shares(var_s, V), float((frac_s >= PURE_FRACTION).mean())
    return Quality(
        world=world.name, seed=seed, posterior=name, n_hidden=int(getattr(sampler, "n_hidden", 0)),
        states_found=int(states_found), n_variants=V,
        variants_scored=len(acc),
        map_acc_min=float(min(acc)) if acc else float("nan"),
        goal_acc_min=float(min(gacc)) if gacc else float("nan"),
        marker_acc_min=float(min(macc)) if macc else float("nan"),
        informed_n=int(sel.size), informed_right=float(right[0]) if right else float("nan"),
        uninformed_n=int(ub.size), uninformed_pure=pure_u,
        uninformed_share_min=float(np.min(sh_u)) if ub.size else float("nan"),
        uninformed_shares=" ".join(f"{s:.2f}" for s in sh_u),
        start_pure=pure_s, start_share_min=float(np.min(sh_s)),
        start_shares=" ".join(f"{s:.2f}" for s in sh_s),
    )


def training_times(runs: Path, world: World, seed: int) -> dict[str, float]:
    """The seconds (wall and CPU) the ``(world, seed)`` VAE and RBM took to train, from their JSON."""
    from mtrlx.models.checkpoint import rbm_path, vae_path

    times: dict[str, float] = {}
    for kind, p in (("vae", vae_path(runs, world.name, seed)), ("rbm", rbm_path(runs, world.name, seed))):
        meta = json.loads(p.with_suffix(".json").read_text())
        times[f"{kind}_seconds"] = float(meta["history"]["seconds"])
        times[f"{kind}_cpu_seconds"] = float(meta["history"].get("cpu_seconds", float("nan")))
        if kind == "vae":
            times["samples"] = float(meta.get("samples", float("nan")))
    return times


def quality_rows(
    runs: Path, world: World, seeds: list[int], *, posteriors: tuple[str, ...] = QUALITY_POSTERIORS,
    train: bool = True, episodes: int = 1000, directed: str = "auto",
) -> list[dict[str, Any]]:
    """Measure every seed (training missing models when ``train``) under each posterior, on
    ``episodes`` held-out random maps."""
    from mtrlx.models.checkpoint import rbm_path, vae_path
    from mtrlx.models.exact import ExactPosteriorSampler

    rows = []
    V = world.n_variants
    for seed in seeds:
        if train:
            ensure_models(runs, world, seed, directed=directed)
            times = training_times(runs, world, seed)
        else:
            times = {}
            if not (vae_path(runs, world.name, seed).exists() and rbm_path(runs, world.name, seed).exists()):
                PosteriorSampler.load(runs, world.name, seed)  # raises the DataError naming the command
        meta = json.loads(rbm_path(runs, world.name, seed).with_suffix(".json").read_text())
        found = int(meta.get("states_found", 0))  # 0: a model from before states were counted
        for post in posteriors:
            s: Any = ExactPosteriorSampler(world) if post == "exact" else PosteriorSampler.load(
                runs, world.name, seed, posterior=post)
            rows.append({**measure(s, world, seed, episodes=episodes, posterior=post,
                                   states_found=V if post == "exact" else found).to_dict(), **times})
    return rows


def write_quality_csv(rows: list[dict[str, Any]], path: Path) -> None:
    """Merge ``rows`` into ``path``: rows of the same (world, seed, posterior) are replaced."""
    import pandas as pd

    from mtrlx.io_utils import atomic_path

    new = pd.DataFrame(rows)
    if Path(path).exists():
        old = pd.read_csv(path)
        keys = set(zip(new["world"], new["seed"], new["posterior"], strict=True))
        keep = [(w, s, p) not in keys for w, s, p in zip(old["world"], old["seed"], old["posterior"], strict=True)]
        new = pd.concat([old[keep], new], ignore_index=True)
    new = new.sort_values(["world", "posterior", "seed"]).reset_index(drop=True)
    with atomic_path(path) as tmp:
        new.to_csv(tmp, index=False, float_format="%.4f")
