"""Figures like the paper's: VAE reconstructions during training, the RBM fit on the codes, and the
VAE's training curve from a checkpoint's stored history."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from mtrlx.data.collect import Dataset
from mtrlx.io_utils import atomic_path
from mtrlx.models.rbm import GaussianBernoulliRBM, RBMConfig
from mtrlx.models.state_maps import informative_mask
from mtrlx.models.train import encode_dataset, fit_rbm_to_dataset, start_window
from mtrlx.models.vae import MaskedConvVAE, VAEConfig, train_vae
from mtrlx.worlds.world import World


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> None:
    plt = _plt()
    with atomic_path(path) as tmp:  # no Software tag: the same figure gives the same bytes
        fig.savefig(tmp, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)


def loss_curve_figure(meta: dict[str, Any], path: Path, *, title: str = "") -> Path:
    """The VAE's loss per epoch (total, reconstruction, KL) from a checkpoint's JSON ``history``."""
    from mtrlx.errors import DataError

    h = meta.get("history") or {}
    loss = list(h.get("loss") or [])
    if not loss:
        raise DataError(f"{path.name}: the VAE's JSON holds no training curve (trained for 0 epochs?)")
    epochs = list(h.get("epochs") or range(1, len(loss) + 1))
    plt = _plt()
    fig, ax = plt.subplots(figsize=(4.8, 3.2))
    ax.plot(epochs, loss, color="black", label="loss (rec + KL)")
    if h.get("rec"):
        ax.plot(epochs, h["rec"], color="tab:blue", linestyle="--", label="reconstruction")
    if h.get("kl"):
        ax.plot(epochs, h["kl"], color="tab:orange", linestyle=":", label="KL")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss per sample")
    ax.set_title(f"VAE training curve{': ' + title if title else ''}", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, path)
    return path


def _show(ax: Any, rgb: np.ndarray, mask: np.ndarray | None = None) -> None:
    img = np.moveaxis(np.clip(rgb, 0, 1), 0, -1).copy()
    if mask is not None:
        img[mask == 0] = (0.25, 0.25, 0.3)  # unseen cells in dark grey-blue, as "unknown"
    ax.imshow(img, interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])


def _subset(ds: Dataset, idx: np.ndarray) -> Dataset:
    return Dataset(ds.images[idx], ds.masks[idx], ds.variants[idx], ds.lengths[idx], ds.outcomes[idx], ds.meta)


def reconstruction_figure(
    world: World, ds: Dataset, path: Path, *, seed: int = 0, epochs: tuple[int, ...] = (30, 60, 90, 120),
    config: VAEConfig | None = None,
) -> dict[str, Any]:
    """Hold out 4 informative samples, train the VAE (default config, ``max(epochs)`` epochs) on the
    rest and draw each held-out input beside its reconstruction after each of ``epochs``."""
    rng = np.random.default_rng(seed)
    info = np.flatnonzero(informative_mask(ds.images, ds.masks))
    pool = info if info.size >= 4 else np.arange(len(ds))
    held = rng.choice(pool, size=min(4, len(pool)), replace=False)
    rest = np.setdiff1d(np.arange(len(ds)), held)
    x = torch.from_numpy(ds.images[held].astype(np.float32) / 255.0)
    m = torch.from_numpy(ds.masks[held].astype(np.float32))
    snaps: dict[int, np.ndarray] = {}

    def on_epoch(epoch: int, model: MaskedConvVAE) -> None:
        if epoch in epochs:
            with torch.no_grad():
                snaps[epoch] = model.decode(model.encode(x, m)[0]).numpy()

    cfg = config or VAEConfig()
    cfg = VAEConfig.from_dict({**cfg.to_dict(), "epochs": max(epochs)})
    _, hist = train_vae(_subset(ds, rest), cfg, seed, on_epoch=on_epoch)
    plt = _plt()
    n = len(held)
    fig, axes = plt.subplots(n, 1 + len(epochs), figsize=(1.9 * (1 + len(epochs)), 1.9 * n), squeeze=False)
    for i in range(n):
        _show(axes[i, 0], x[i].numpy(), ds.masks[held[i]])
        if i == 0:
            axes[i, 0].set_title("input (seen)", fontsize=8)
        for j, e in enumerate(epochs):
            _show(axes[i, 1 + j], snaps[e][i])
            if i == 0:
                axes[i, 1 + j].set_title(f"epoch {e}", fontsize=8)
    fig.suptitle(f"{world.name}: VAE reconstructions of held-out samples (dark blue-grey: unseen)", fontsize=9)
    fig.tight_layout()
    _save(fig, path)
    return {"held_out": held.tolist(), "loss": hist["loss"][-1]}


def rbm_figure(
    world: World, ds: Dataset, vae: MaskedConvVAE, path: Path, *, seed: int = 0,
    epochs: tuple[int, ...] = (1, 5, 20, 60), config: RBMConfig | None = None,
) -> dict[str, Any]:
    """Scatter the informative codes (data), the RBM's Gaussian means and samples from the fit at
    several CD epochs; uninformative codes in a separate colour (they are left out of the fit)."""
    cfg = config or RBMConfig()
    cfg = RBMConfig.from_dict({**cfg.to_dict(), "epochs": max(cfg.epochs, max(epochs))})
    rbm, hist = fit_rbm_to_dataset(vae, ds, cfg, seed, snapshot_epochs=epochs, start=start_window(world))
    codes = encode_dataset(vae, ds)
    info = informative_mask(ds.images, ds.masks)
    rng = np.random.default_rng(seed)
    plt = _plt()
    fig, axes = plt.subplots(1, len(epochs), figsize=(3.2 * len(epochs), 3.3), squeeze=False)
    for ax, e in zip(axes[0], epochs, strict=True):
        p = hist["snapshots"].get(str(e))
        if p is None:
            continue
        snap = GaussianBernoulliRBM(rbm.n_visible, rbm.n_hidden, rbm.sigma, rbm.softmax)
        snap.set_params(np.array(p["W"]), np.array(p["b"]), np.array(p["c"]))
        means = snap.state_means()
        prior = np.exp(snap.state_log_prior())
        s = rng.choice(len(prior), size=300, p=prior)
        samples = means[s] + rbm.sigma * rng.standard_normal((300, rbm.n_visible))
        ax.scatter(codes[info, 0], codes[info, 1], s=4, c="tab:blue", alpha=0.4, label="codes (fitted)")
        if (~info).any():
            ax.scatter(codes[~info, 0], codes[~info, 1], s=4, c="tab:gray", alpha=0.3, label="uninformative")
        ax.scatter(samples[:, 0], samples[:, 1], s=4, c="tab:orange", alpha=0.4, label="samples from fit")
        ax.scatter(means[:, 0], means[:, 1], s=90, c="red", marker="x", label="Gaussian means")
        ax.set_title(f"{world.name}: RBM after {e} epochs", fontsize=8)
    axes[0, 0].legend(fontsize=6, loc="best")
    fig.tight_layout()
    _save(fig, path)
    return {"means": rbm.state_means().tolist()}
