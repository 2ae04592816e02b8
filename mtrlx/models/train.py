"""Training pipeline: dataset -> VAE -> codes -> RBM, with checkpoints under ``runs/<world>/``.

The RBM is fitted only to the codes of *informative* samples, found from the data alone: a cell is
"variable" when samples that saw it saw it in different colours, and a sample is informative when
it saw at least one variable cell. A map that saw nothing variable (SPEC 8: ~37% of BW-H samples)
is not a map of any variant, only a blend; left in, those codes form a third cluster that drags the
RBM's means off the variants and makes the uninformed split arbitrary. Their mean code is kept to
calibrate the hidden biases (``rbm.calibrate_hidden_bias``) and the state prior is set to the
frequencies of the informative codes.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..collect import Dataset, dataset_path, load_dataset
from ..errors import DataError
from ..world import EMPTY, START, World, rgb_to_cells
from .checkpoint import load_vae, rbm_path, save_rbm, save_vae, sha256, vae_path
from .rbm import (
    GaussianBernoulliRBM,
    RBMConfig,
    calibrate_hidden_bias,
    default_hidden,
    hidden_states,
    train_rbm,
)
from .vae import MaskedConvVAE, VAEConfig, train_vae

ProgressFn = Callable[[int, int, dict[str, float]], None]


def variable_cells(images: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: cells seen in at least two different palette colours across the samples."""
    img = np.asarray(images)
    if img.dtype == np.uint8:
        img = img.astype(np.float32) / 255.0
    cells = rgb_to_cells(img).astype(np.int64)
    cells[cells == START] = EMPTY
    seen = np.asarray(masks) > 0
    n_codes = 9
    present = np.zeros((n_codes, *cells.shape[1:]), dtype=bool)
    for code in range(n_codes):
        present[code] = ((cells == code) & seen).any(0)
    return present.sum(0) >= 2


def informative_mask(images: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: samples that saw at least one variable cell."""
    var = variable_cells(images, masks)
    return ((np.asarray(masks) > 0) & var).any((1, 2))


def encode_dataset(vae: MaskedConvVAE, ds: Dataset, batch: int = 1024) -> np.ndarray:
    """Encoder means ``(N, D)`` of a dataset."""
    out = []
    with torch.no_grad():
        for lo in range(0, len(ds), batch):
            x = torch.from_numpy(ds.images[lo:lo + batch].astype(np.float32) / 255.0)
            m = torch.from_numpy(ds.masks[lo:lo + batch].astype(np.float32))
            out.append(vae.encode(x, m)[0].numpy())
    return np.concatenate(out).astype(np.float64)


def fit_rbm_to_dataset(
    vae: MaskedConvVAE, ds: Dataset, n_variants: int, config: RBMConfig | None = None, seed: int = 0,
    progress: ProgressFn | None = None, snapshot_epochs: tuple[int, ...] = (),
) -> tuple[GaussianBernoulliRBM, dict[str, Any]]:
    """Encode, select the informative codes, fit the RBM, set its state prior and calibrate it."""
    cfg = config or RBMConfig()
    codes = encode_dataset(vae, ds)
    info = informative_mask(ds.images, ds.masks)
    if info.sum() < 2:
        raise DataError("fewer than 2 samples show anything that differs between maps: collect more episodes")
    rbm, hist = train_rbm(codes[info], cfg, seed, progress, n_variants=n_variants, snapshot_epochs=snapshot_epochs)
    freq = rbm.set_state_prior(codes[info])
    calib: dict[str, Any] = {"informative": int(info.sum()), "uninformative": int((~info).sum()),
                             "state_frequencies": freq.tolist()}
    if (~info).sum() >= 1:
        z0 = codes[~info].mean(0)
        H = hidden_states(rbm.n_hidden)
        target = freq @ H  # marginal frequency of h_j = 1 among informative codes
        shift = calibrate_hidden_bias(rbm, z0, target)
        calib.update(z_uninformed=z0.tolist(), target=target.tolist(), bias_shift=shift.tolist())
    hist["calibration"] = calib
    hist["codes_informative"] = codes[info].tolist() if snapshot_epochs else None
    return rbm, hist


def _check_dataset(ds: Dataset, world: World, path: Path) -> None:
    if len(ds) < 2:
        raise DataError(f"{path}: only {len(ds)} samples; collect more episodes")


def train_vae_for(
    runs: Path, world: World, seed: int, config: VAEConfig | None = None, progress: ProgressFn | None = None,
) -> tuple[MaskedConvVAE, dict[str, Any], Path]:
    """Train the VAE on ``runs/<world>/dataset_seed<k>.npz`` and write ``vae_seed<k>.pt/.json``."""
    dpath = dataset_path(runs, world.name, seed)
    ds = load_dataset(dpath, world)
    _check_dataset(ds, world, dpath)
    cfg = config or VAEConfig()
    model, hist = train_vae(ds, cfg, seed, progress)
    out = vae_path(runs, world.name, seed)
    save_vae(model, out, history=hist, extra={
        "world": world.name, "seed": seed, "dataset": str(dpath), "dataset_sha256": sha256(dpath),
        "samples": len(ds),
    })
    return model, hist, out


def train_rbm_for(
    runs: Path, world: World, seed: int, config: RBMConfig | None = None, progress: ProgressFn | None = None,
) -> tuple[GaussianBernoulliRBM, dict[str, Any], Path]:
    """Encode the dataset with ``vae_seed<k>.pt`` and fit ``rbm_seed<k>.pt/.json``."""
    opts = f"--world {world.name} --seed {seed}" + ("" if Path(runs) == Path("runs") else f" --runs {runs}")
    dpath = dataset_path(runs, world.name, seed)
    vp = vae_path(runs, world.name, seed)
    vae, vmeta = load_vae(vp, shape=world.shape, make_cmd=f"mtrlx train-vae {opts}")
    ds = load_dataset(dpath, world)
    _check_dataset(ds, world, dpath)
    cfg = config or RBMConfig()
    rbm, hist = fit_rbm_to_dataset(vae, ds, world.n_variants, cfg, seed, progress)
    hist.pop("codes_informative", None)
    out = rbm_path(runs, world.name, seed)
    cfg_used = RBMConfig.from_dict({**cfg.to_dict(), "n_hidden": cfg.n_hidden or default_hidden(world.n_variants)})
    save_rbm(rbm, out, config=cfg_used, history=hist, extra={
        "world": world.name, "seed": seed, "vae": str(vp), "vae_sha256": vmeta["sha256"],
        "dataset_sha256": sha256(dpath),
    })
    return rbm, hist, out


def train_models(
    runs: Path, world: World | str, seed: int, *, vae_config: VAEConfig | None = None,
    rbm_config: RBMConfig | None = None, progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """Train VAE then RBM for one (world, seed) from the collected dataset; returns paths and times."""
    from ..env import resolve_world

    w = resolve_world(world)
    _, vh, vp = train_vae_for(runs, w, seed, vae_config, progress)
    _, rh, rp = train_rbm_for(runs, w, seed, rbm_config, progress)
    return {"vae": vp, "rbm": rp, "vae_seconds": vh["seconds"], "rbm_seconds": rh["seconds"]}
