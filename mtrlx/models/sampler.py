"""Posterior sampler (the paper's Algorithm 1): partial maps in, K full maps per input out.

Algorithm 1: ``z`` = encoder mean of the partial map; draw K hidden states ``h ~ p(h | z)`` from
the RBM; the MAP latent of each is the mean of ``p(z | h)`` = ``b + W h``; decode it. The MAP latent
depends only on ``h``, so there are only ``2^n_hidden`` distinct decoded maps: they are decoded
once and cached, and sampling is an index into that table (exact, and ~1000x cheaper than
decoding B x K latents).

Two ways to weigh the hidden states (``posterior=``):

- ``"decoder"`` (default): ``p(h | x) ~ p(h) * eps^(mismatches)``, where ``mismatches`` counts the
  seen cells of ``x`` whose colour differs from the decoded map of state ``h`` (nearest palette
  colour) and ``p(h)`` is the state frequency among the informative training codes. A map that
  shows nothing decisive matches every state equally and gets exactly the prior; one seen marker
  cell is decisive. This is Bayes' rule with the VAE decoder as the likelihood of the seen cells,
  and needs nothing from the world files.
- ``"rbm"``: the literal ``p(h | z)`` of Algorithm 1, with hidden biases calibrated at training
  time so that the code of the uninformed maps gets the prior (``rbm.calibrate_hidden_bias``).
  It is kept for comparison: uninformed maps do not all encode to one point, and the RBM's
  conditional is so steep (slope ``|W| / sigma^2``) that their spread still tips the split.

Numpy in, numpy out; the Bernoulli/categorical draws use the caller's ``np.random.Generator``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from ..errors import DataError, MtrlxError
from ..world import EMPTY, START, World, rgb_to_cells
from .checkpoint import load_rbm, load_vae, rbm_path, tuned_vae_path, vae_path
from .rbm import GaussianBernoulliRBM, hidden_states
from .vae import MaskedConvVAE

POSTERIORS = ("decoder", "rbm")


class PosteriorSampler:
    """``PosteriorSampler(vae, rbm)``; see the module docstring for the two posteriors."""

    def __init__(
        self, vae: MaskedConvVAE, rbm: GaussianBernoulliRBM, *, posterior: str = "decoder", cell_noise: float = 1e-3,
    ) -> None:
        if posterior not in POSTERIORS:
            raise MtrlxError(f"posterior must be one of {', '.join(POSTERIORS)}, got {posterior!r}")
        if rbm.n_visible != vae.config.latent_dim:
            raise DataError(f"RBM has {rbm.n_visible} visible units but the VAE latent dimension is {vae.config.latent_dim}")
        if not 0 < cell_noise < 1:
            raise MtrlxError(f"cell_noise must be in (0, 1), got {cell_noise}")
        self.vae = vae.eval()
        self.rbm = rbm
        self.posterior = posterior
        self.cell_noise = float(cell_noise)
        self.height, self.width = vae.height, vae.width
        self.n_hidden = rbm.n_hidden
        self._states = hidden_states(rbm.n_hidden)  # (S, n)
        self._maps: np.ndarray | None = None
        self._cells: np.ndarray | None = None

    @classmethod
    def load(cls, runs: Path, world_name: str | World, seed: int, **kwargs: object) -> PosteriorSampler:
        """Load ``runs/<world>/vae_seed<k>.pt`` and ``rbm_seed<k>.pt``; a missing or bad file is a
        DataError naming the command that makes it. Given a ``World`` (not just its name), models
        trained on another version of it (its files changed since) are refused too."""
        from ..collect import dataset_path
        from ..identity import command
        from .checkpoint import check_world

        world = None if isinstance(world_name, str) else world_name
        world_name = world_name if isinstance(world_name, str) else world_name.name
        runs = Path(runs)
        make = command("train-vae", world or world_name, seed, runs)  # trains the VAE and fits the RBM
        refit = command("train-rbm", world or world_name, seed, runs)  # the RBM alone, for a sound VAE
        vp, rp = vae_path(runs, world_name, seed), rbm_path(runs, world_name, seed)
        if not vp.exists() and not dataset_path(runs, world_name, seed).exists():
            raise DataError(f"{vp}: VAE not found and no dataset to train it (run "
                            f"`{command('collect', world or world_name, seed, runs)}`, then `{make}`)")
        vae, vmeta = load_vae(vp, make_cmd=make)
        if world is not None:
            check_world(vmeta, world, vp, make)
        rbm, rmeta = load_rbm(rp, make_cmd=refit)
        if world is not None:
            check_world(rmeta, world, rp, make)
        if rmeta.get("vae_sha256") not in (None, vmeta.get("sha256")):
            raise DataError(f"{rp}: fitted to another VAE than {vp.name} (remake it with `{refit}`)")
        if rmeta.get("tuned_vae_sha256"):
            tp = tuned_vae_path(runs, world_name, seed)
            vae, tmeta = load_vae(tp, make_cmd=refit)
            if tmeta.get("sha256") != rmeta["tuned_vae_sha256"]:
                raise DataError(f"{tp}: not the decoder tuned for {rp.name} (remake both with `{refit}`)")
        return cls(vae, rbm, **kwargs)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ helpers
    def _tensors(self, images: np.ndarray, masks: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        img = np.asarray(images, dtype=np.float32)
        msk = np.asarray(masks)
        if img.ndim == 3:
            img, msk = img[None], msk[None]
        if img.shape[1:] != (3, self.height, self.width) or msk.shape != (img.shape[0], self.height, self.width):
            raise MtrlxError(
                f"expected images (B, 3, {self.height}, {self.width}) and masks (B, {self.height}, {self.width}), "
                f"got {img.shape} and {msk.shape}"
            )
        return torch.from_numpy(np.ascontiguousarray(img)), torch.from_numpy(msk.astype(np.float32))

    def state_maps(self) -> np.ndarray:
        """``(S, 3, H, W)`` float32 decoded maps of every hidden state (``hidden_states`` order), cached."""
        if self._maps is None:
            z = torch.from_numpy(self.rbm.state_means().astype(np.float32))
            with torch.no_grad():
                self._maps = self.vae.decode(z).numpy().astype(np.float32)
            cells = rgb_to_cells(self._maps)
            cells[cells == START] = EMPTY
            self._cells = cells
        return self._maps

    def state_cells(self) -> np.ndarray:
        """``(S, H, W)`` palette codes of the decoded state maps (start counted as empty)."""
        self.state_maps()
        assert self._cells is not None
        return self._cells

    # ------------------------------------------------------------------ public API
    def encode(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """Encoder means ``(B, D)`` float32."""
        x, m = self._tensors(images, masks)
        with torch.no_grad():
            mu, _ = self.vae.encode(x, m)
        return mu.numpy()

    def state_probs(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """``(B, S)`` posterior over the ``2^n_hidden`` hidden states (``hidden_states`` order)."""
        if self.posterior == "rbm":
            p = self.rbm.hidden_probs(self.encode(images, masks))  # (B, n)
            H = self._states
            return np.exp(np.log(p + 1e-300) @ H.T + np.log(1 - p + 1e-300) @ (1 - H).T)
        img = np.asarray(images, dtype=np.float32)
        msk = np.asarray(masks) > 0
        if img.ndim == 3:
            img, msk = img[None], msk[None]
        self._tensors(img, msk)  # shape check
        obs = rgb_to_cells(img)
        obs[obs == START] = EMPTY
        cells = self.state_cells()
        mism = ((obs[:, None] != cells[None]) & msk[:, None]).sum((2, 3))  # (B, S)
        logp = self.rbm.log_prior.numpy()[None] + mism * math.log(self.cell_noise)
        logp -= logp.max(1, keepdims=True)
        p = np.exp(logp)
        return p / p.sum(1, keepdims=True)

    def hidden_probs(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """``(B, n_hidden)`` marginal ``p(h_j = 1 | x)`` under the chosen posterior."""
        if self.posterior == "rbm":
            return self.rbm.hidden_probs(self.encode(images, masks))
        return self.state_probs(images, masks) @ self._states

    def sample_states(self, images: np.ndarray, masks: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
        """``(B, k)`` indices of sampled hidden states (rows of ``hidden_states``)."""
        if k < 1:
            raise MtrlxError(f"k must be >= 1, got {k}")
        if self.posterior == "rbm":
            p = self.rbm.hidden_probs(self.encode(images, masks))  # (B, n)
            h = rng.random((p.shape[0], k, p.shape[1])) < p[:, None, :]
            return (h * (1 << np.arange(self.n_hidden))).sum(-1).astype(np.int64)
        p = self.state_probs(images, masks)
        cdf = np.cumsum(p, axis=1)
        u = rng.random((p.shape[0], k)) * cdf[:, -1:]
        return np.minimum((u[:, :, None] >= cdf[:, None, :]).sum(-1), p.shape[1] - 1).astype(np.int64)

    def sample(
        self, images: np.ndarray, masks: np.ndarray, k: int, rng: np.random.Generator, *, keep_seen: bool = False,
    ) -> np.ndarray:
        """``(B, k, 3, H, W)`` float32 decoded maps. ``keep_seen`` overwrites seen cells with their
        observed colour (SPEC 4: samples only fill the unseen cells)."""
        idx = self.sample_states(images, masks, k, rng)
        out = self.state_maps()[idx]
        if keep_seen:
            img = np.asarray(images, dtype=np.float32)
            msk = np.asarray(masks) > 0
            if img.ndim == 3:
                img, msk = img[None], msk[None]
            sel = np.broadcast_to(msk[:, None, None], out.shape)
            out = np.where(sel, img[:, None], out)
        return out

    def jacobian_norm(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """``(B, H, W)`` float32 ``||dz/dx_s||``: the Frobenius norm over the D latent means and the 3
        colour channels of cell ``s`` (mask channel held fixed). One backward pass per latent
        dimension over the whole batch (samples are independent, so batch sums separate)."""
        x, m = self._tensors(images, masks)
        x = x.clone().requires_grad_(True)
        with torch.enable_grad():
            mu, _ = self.vae.encode(x, m)
            sq = torch.zeros(x.shape[0], self.height, self.width)
            D = mu.shape[1]
            for d in range(D):
                (g,) = torch.autograd.grad(mu[:, d].sum(), x, retain_graph=d < D - 1)
                sq += g.pow(2).sum(1)
        return sq.sqrt().numpy().astype(np.float32)
