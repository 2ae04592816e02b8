"""``demo-templates``: a deliberately simple generative model of maps, fitted from the collected data.

Training (no torch, a few milliseconds): a cell is *decisive* when the dataset saw it in two or
more colours; the samples that saw a decisive cell are clustered into ``templates`` groups (default:
the world's number of variants) by k-modes on the decisive cells they saw: the samples that saw the
most are placed first, each joins the first group it does not contradict or opens a new one, then
every sample is reassigned to the template it contradicts least until nothing moves. A template is
the per-cell majority colour of its group (cells its group never saw take the whole dataset's
majority, cells nobody saw are empty); its prior is its group's share.

Posterior: ``p(t | x) ~ prior_t * cell_noise ^ (seen cells of x that differ from template t)``, so a
seen decisive cell settles it and a map that shows nothing decisive gets the prior. The model is
enumerable (``hypotheses``, which ``mtrl-bayes`` plans over) and settles (``hidden_probs`` is the
categorical posterior, which ``mtrl-info`` tests); it has no Jacobian, so ``mtrl-alpha`` refuses it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from mtrlx.data.collect import Dataset
from mtrlx.errors import DataError, MtrlxError
from mtrlx.models.plugin import ModelPlugin, train_command
from mtrlx.worlds.cells import EMPTY, START, cells_to_rgb, rgb_to_cells
from mtrlx.worlds.world import World

N_CODES = 9  # palette size (mtrlx.worlds.world.PALETTE)


def artifact_path(out_dir: Path, seed: int) -> Path:
    return Path(out_dir) / f"templates_seed{seed}.npz"


def _codes(images: np.ndarray) -> np.ndarray:
    img = np.asarray(images)
    img = img.astype(np.float32) / 255.0 if img.dtype == np.uint8 else img.astype(np.float32)
    cells = rgb_to_cells(img).astype(np.int64)
    cells[cells == START] = EMPTY
    return cells


def _majority(cells: np.ndarray, seen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(H, W)`` most frequent seen code per cell and ``(H, W)`` whether any sample saw it."""
    counts = np.stack([((cells == c) & seen).sum(0) for c in range(N_CODES)])  # (C, H, W)
    return counts.argmax(0), counts.sum(0) > 0


def fit_templates(cells: np.ndarray, seen: np.ndarray, n: int, max_iter: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """``(T, H, W)`` templates and ``(T,)`` prior from ``(N, H, W)`` codes and seen masks (T <= n)."""
    base, _ = _majority(cells, seen)
    present = np.stack([((cells == c) & seen).any(0) for c in range(N_CODES)])
    decisive = present.sum(0) >= 2
    looked = seen & decisive
    info = looked.any((1, 2))
    if info.sum() < 1:
        raise DataError("no sample saw a cell that differs between maps: collect more episodes")
    X, S = cells[info], looked[info]
    order = np.argsort(-S.sum((1, 2)), kind="stable")
    # greedy start: a group holds the codes its members saw on decisive cells (-1: not seen yet)
    groups: list[np.ndarray] = []
    assign = np.zeros(len(X), dtype=np.int64)
    for i in order:
        for g, t in enumerate(groups):
            if not ((t >= 0) & S[i] & (t != X[i])).any():
                t[S[i] & (t < 0)] = X[i][S[i] & (t < 0)]
                assign[i] = g
                break
        else:
            groups.append(np.where(S[i], X[i], -1))
            assign[i] = len(groups) - 1
    # keep the n largest groups, then k-modes until no sample moves
    sizes = np.bincount(assign, minlength=len(groups))
    keep = np.argsort(-sizes, kind="stable")[:n]
    templates = np.stack([_majority(X[assign == g], S[assign == g])[0] for g in keep])
    for _ in range(max_iter):
        mism = ((X[:, None] != templates[None]) & S[:, None]).sum((2, 3))  # (N, T)
        new = mism.argmin(1)
        counts = np.bincount(new, minlength=len(templates))
        if (new == assign).all() and len(set(new.tolist())) == len(templates):
            break
        assign = new
        templates = np.stack([_majority(X[assign == t], S[assign == t])[0] if counts[t] else templates[t]
                              for t in range(len(templates))])
    counts = np.bincount(assign, minlength=len(templates))
    # cells a template's group never saw take the dataset's majority (they do not differ between maps)
    out = []
    for kept_group in np.flatnonzero(counts):
        tmpl, saw = _majority(X[assign == kept_group], S[assign == kept_group])
        out.append(np.where(saw, tmpl, base))
    kept = counts[counts > 0]
    return np.stack(out).astype(np.int8), kept / kept.sum()


def train(dataset: Dataset, config: dict[str, Any], seed: int, out_dir: Path, world: World) -> dict[str, Any]:
    unknown = sorted(set(config) - {"templates", "cell_noise"})
    if unknown:
        raise MtrlxError(f"model demo-templates: unknown config key {unknown[0]!r} (keys: templates, cell_noise)")
    n = int(config.get("templates") or world.n_variants)
    cells = _codes(dataset.images)
    seen = np.asarray(dataset.masks) > 0
    templates, prior = fit_templates(cells, seen, n)
    path = artifact_path(out_dir, seed)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:  # written whole, then renamed (a crash never leaves half a file)
        np.savez(f, cells=templates, prior=prior, cell_noise=np.float64(config.get("cell_noise", 1e-3)))
    tmp.replace(path)
    return {"files": [str(path)], "templates": len(templates), "prior": prior.round(4).tolist()}


class TemplateSampler:
    """The fitted templates as a sampler (``mtrlx.models.plugin.MapSampler`` + hypotheses + settle)."""

    def __init__(self, cells: np.ndarray, prior: np.ndarray, cell_noise: float = 1e-3) -> None:
        self.cells = np.asarray(cells, dtype=np.int64)
        self.prior = np.asarray(prior, dtype=np.float64)
        self.log_noise = math.log(cell_noise)
        self._rgb = cells_to_rgb(self.cells.astype(np.int8)).astype(np.float32)  # (T, 3, H, W)

    def posterior(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        obs = _codes(images)
        seen = np.asarray(masks) > 0
        mism = ((obs[:, None] != self.cells[None]) & seen[:, None]).sum((2, 3))  # (B, T)
        logp = np.log(self.prior)[None] + mism * self.log_noise
        p = np.exp(logp - logp.max(1, keepdims=True))
        return np.asarray(p / p.sum(1, keepdims=True))

    def sample(self, images: np.ndarray, masks: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
        p = self.posterior(images, masks)
        cdf = np.cumsum(p, axis=1)
        u = rng.random((p.shape[0], k))
        idx = np.minimum((u[..., None] >= cdf[:, None, :]).sum(-1), p.shape[1] - 1)
        return self._rgb[idx]

    def hidden_probs(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        return self.posterior(images, masks).astype(np.float32)

    def map_estimate(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        return self._rgb[self.posterior(images, masks).argmax(1)]

    def hypotheses(self) -> tuple[np.ndarray, np.ndarray]:
        return self.cells.copy(), self.prior.copy()


def load(out_dir: Path, world: World, seed: int, posterior: str | None) -> TemplateSampler:
    path = artifact_path(out_dir, seed)
    make = train_command("demo-templates", world.name, seed, Path(out_dir).parent)
    if not path.exists():
        raise DataError(f"{path}: not found (make it with `{make}`)")
    try:
        with np.load(path, allow_pickle=False) as z:
            cells, prior, noise = z["cells"], z["prior"], float(z["cell_noise"])
    except (OSError, KeyError, ValueError) as e:
        raise DataError(f"{path}: not a demo-templates file ({e}); remake it with `{make}`") from None
    if cells.shape[1:] != world.shape:
        raise DataError(f"{path}: templates are {cells.shape[1:]}, world {world.name} is {world.shape} (remake: `{make}`)")
    return TemplateSampler(cells, prior, noise)


PLUGIN = ModelPlugin(
    name="demo-templates",
    description="Demo plugin: per-cluster majority-colour templates of the seen maps (k-modes on decisive cells).",
    train=train,
    load=load,
    defaults={"templates": None, "cell_noise": 1e-3},
    capabilities=frozenset({"hypotheses", "settle"}),
)
