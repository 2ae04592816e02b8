"""Posterior samplers over whole maps: partial maps in, K full maps per input out.

Three posteriors share one trained model (``runs/<world>/{vae,vae_tuned,rbm}_seed<k>.pt``);
``posterior=`` picks one (the agents' ``--option posterior=``):

- ``"alg1"``: the paper's Algorithm 1 as written. ``z`` = encoder mean of the partial map; draw K
  hidden states ``h ~ p(h | z)`` from the RBM; the MAP latent of each is the mean of ``p(z | h)``
  = ``b + W h``; decode it with the VAE exactly as ``train-vae`` made it (``vae_seed<k>.pt``). No
  template fitting, no decoder tuning. What the project adds is in the RBM's fit only, and each is
  an ``RBMConfig`` option whose paper value is reachable (``train-rbm --fit-codes all
  --no-calibrate``): the RBM is fitted on the codes of informative maps, and its hidden biases are
  calibrated so that the code of the uninformed maps gets the prior (``rbm.calibrate_hidden_bias``).
- ``"likelihood"`` (the project's): ``p(h | x) ~ p(h) * eps^(mismatches)``, where ``mismatches``
  counts the seen cells of ``x`` whose colour differs from the decoded map of state ``h`` (nearest
  palette colour) and ``p(h)`` is ``rbm.log_prior`` (the states' frequencies as fitted to the
  collected episodes, ``mtrlx.models.prior``). Bayes' rule with the decoder as the likelihood of the seen cells: a map that shows
  nothing decisive gets exactly the prior, one seen marker cell is decisive. It decodes with
  ``vae_tuned_seed<k>.pt``, whose decoder ``train-rbm`` fitted to the RBM's states
  (``train.tune_decoder_to_states``); the encoder is not used to sample (only for the Jacobian).

- ``"vae"`` (the project's, for layouts no training map shows): ``z ~ q(z | x) = N(mu, sigma^2)``,
  the encoder's own posterior given the partial map, decoded by the VAE as ``train-vae`` made it. Its
  samples are not limited to the RBM's states: the decoder fills the unseen cells from the seen ones
  (``conditional_cells`` draws the same way; ``mtrl-bayes``'s re-draw takes its particles from it).
  Where a method needs the states (``state_probs``, ``hypotheses``, settling) it is ``alg1``'s.

Tuning changes the decoder's weights only, so the encoder, and with it ``encode`` and the Jacobian
bonus, is the same in both files. The MAP latent depends only on ``h``, so there are only
``n_states`` (``2^n_hidden`` binary, ``n_hidden`` softmax) distinct decoded maps: they are decoded once and cached, and sampling is an index
into that table (exact, and ~1000x cheaper than decoding B x K latents). ``hypotheses()`` returns
that finite set with its prior, for planners over the model's own hypotheses (``mtrl-bayes``).

The third value of the agents' option, ``"exact"``, is not a model posterior: it is the test
double :class:`mtrlx.models.exact.ExactPosteriorSampler`, which reads the world's variant files.

Numpy in, numpy out; the Bernoulli/categorical draws use the caller's ``np.random.Generator``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from mtrlx.errors import DataError, MtrlxError
from mtrlx.models.checkpoint import load_rbm, load_vae, rbm_path, tuned_vae_path, vae_path
from mtrlx.models.rbm import GaussianBernoulliRBM
from mtrlx.models.vae import MaskedConvVAE
from mtrlx.worlds.world import EMPTY, START, World, rgb_to_cells

#: The model posteriors, in the order ``model-quality`` reports them.
POSTERIORS = ("alg1", "likelihood", "vae")


class PosteriorSampler:
    """``PosteriorSampler(vae, rbm, posterior=...)``; see the module docstring for the posteriors.

    Give ``vae`` as ``train-vae`` made it for ``"alg1"`` and the tuned one for ``"likelihood"``
    (``load`` picks the right file).
    """

    def __init__(
        self, vae: MaskedConvVAE, rbm: GaussianBernoulliRBM, *, posterior: str = "likelihood",
        cell_noise: float = 1e-3, compose: bool = True, base_vae: MaskedConvVAE | None = None,
    ) -> None:
        if posterior not in POSTERIORS:
            raise MtrlxError(f"posterior must be one of {', '.join(POSTERIORS)}, got {posterior!r}")
        if rbm.n_visible != vae.config.latent_dim:
            raise DataError(f"RBM has {rbm.n_visible} visible units but the VAE latent dimension is {vae.config.latent_dim}")
        if not 0 < cell_noise < 1:
            raise MtrlxError(f"cell_noise must be in (0, 1), got {cell_noise}")
        self.vae = vae.eval()
        #: The VAE as ``train-vae`` made it (its encoder and its own decoder): what the ``vae``
        #: posterior and the particles decode with (the tuned decoder was fitted to the states only).
        self.base_vae = (base_vae or vae).eval()
        self.rbm = rbm
        self.posterior = posterior
        #: alg1 and vae read the states through the RBM's p(h | z) (vae only draws its maps apart)
        self._via_rbm = posterior in ("alg1", "vae")
        self.cell_noise = float(cell_noise)
        self.height, self.width = vae.height, vae.width
        self.n_hidden = rbm.n_hidden
        self._states = rbm.states()  # (S, n)
        self._maps: np.ndarray | None = None
        self._cells: np.ndarray | None = None
        #: ``likelihood`` only: the hypotheses of every combination of the states' factors
        #: (``mtrlx.models.factors``); where that adds none, the hidden states as they are.
        self.compose = bool(compose) and posterior == "likelihood"
        self._ext: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._ext_done = False
        self.factoring: object | None = None

    @classmethod
    def load(cls, runs: Path, world_name: str | World, seed: int, *, posterior: str = "likelihood",
             **kwargs: object) -> PosteriorSampler:
        """Load ``runs/<world>/rbm_seed<k>.pt`` with ``vae_seed<k>.pt`` (``"alg1"``) or
        ``vae_tuned_seed<k>.pt`` (``"likelihood"``); a missing or bad file is a DataError naming the
        command that makes it. Given a ``World`` (not just its name), models trained on another
        version of it (its files changed since) are refused too."""
        from mtrlx.data.collect import dataset_path
        from mtrlx.identity import command
        from mtrlx.models.checkpoint import check_world

        if posterior not in POSTERIORS:
            raise MtrlxError(f"posterior must be one of {', '.join(POSTERIORS)}, got {posterior!r}")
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
        rbm, rmeta = load_rbm(rp, make_cmd=f"{make}` or `{refit}")
        if world is not None:
            check_world(rmeta, world, rp, make)
        if rmeta.get("vae_sha256") not in (None, vmeta.get("sha256")):
            raise DataError(f"{rp}: fitted to another VAE than {vp.name} (remake it with `{refit}`)")
        # alg1 and vae decode with the VAE as train-vae made it; the likelihood posterior with the tuned copy
        kwargs.setdefault("base_vae", vae)
        if posterior == "likelihood" and rmeta.get("tuned_vae_sha256"):
            tp = tuned_vae_path(runs, world_name, seed)
            vae, tmeta = load_vae(tp, make_cmd=refit)
            if tmeta.get("sha256") != rmeta["tuned_vae_sha256"]:
                raise DataError(f"{tp}: not the decoder tuned for {rp.name} (remake both with `{refit}`)")
        return cls(vae, rbm, posterior=posterior, **kwargs)  # type: ignore[arg-type]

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

    def _decoded(self) -> tuple[np.ndarray, np.ndarray]:
        """The hidden states' own decoded maps and cells (``rbm.states()`` order)."""
        if self._maps is None:
            z = torch.from_numpy(self.rbm.state_means().astype(np.float32))
            with torch.no_grad():
                self._maps = self.vae.decode(z).numpy().astype(np.float32)
            cells = rgb_to_cells(self._maps)
            cells[cells == START] = EMPTY
            self._cells = cells
        assert self._cells is not None
        return self._maps, self._cells

    def composed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(maps (S', 3, H, W), cells (S', H, W), log_prior (S',))`` of the composed hypotheses
        (``mtrlx.models.factors.product_hypotheses``: the supported states' decoded maps first, then
        each combination no sample showed, drawn in palette colours), or None where composing adds
        nothing (then every method here is exactly the hidden states'). Cached."""
        if not self._ext_done:
            from mtrlx.models.factors import product_hypotheses
            from mtrlx.worlds.world import PALETTE_F

            self._ext_done = True
            if self.compose:
                maps, cells = self._decoded()
                lp = np.asarray(self.rbm.log_prior.numpy(), dtype=np.float64)
                prior = np.exp(lp - lp.max())
                new_cells, new_prior, fac = product_hypotheses(cells, prior / prior.sum())
                self.factoring = fac
                if new_cells is not cells:
                    n = len(fac.support)
                    drawn = PALETTE_F[new_cells[n:]].transpose(0, 3, 1, 2).astype(np.float32)
                    ext_maps = np.concatenate([maps[fac.support], drawn])
                    self._ext = (ext_maps, np.asarray(new_cells), np.log(new_prior))
        return self._ext

    def state_maps(self) -> np.ndarray:
        """``(S, 3, H, W)`` float32 maps of the hypotheses: the decoded MAP latents ``b + W h`` of
        every hidden state (``rbm.states()`` order), decoded by this sampler's VAE, or the composed
        hypotheses where they add combinations (``composed``); cached."""
        ext = self.composed()
        return ext[0] if ext is not None else self._decoded()[0]

    def state_cells(self) -> np.ndarray:
        """``(S, H, W)`` palette codes of ``state_maps`` (start counted as empty)."""
        ext = self.composed()
        return ext[1] if ext is not None else self._decoded()[1]

    def state_log_prior(self) -> np.ndarray:
        """``(S,)`` log prior over the hypotheses that this posterior uses: the RBM's own mixture
        weights ``p(h)`` for ``"alg1"``, ``rbm.log_prior`` for ``"likelihood"`` (the product of the
        factors' marginals for composed hypotheses)."""
        if self._via_rbm:
            return self.rbm.state_log_prior()
        ext = self.composed()
        if ext is not None:
            return ext[2]
        return np.asarray(self.rbm.log_prior.numpy(), dtype=np.float64)

    def hypotheses(self) -> tuple[np.ndarray, np.ndarray]:
        """The model's finite hypothesis set with its prior: ``cells (S, H, W)`` int palette codes of
        every hidden state's decoded map (start as empty; ``state_cells``) and ``prior (S,)``
        float64 summing to 1 (``exp(state_log_prior())``). Rows are in ``rbm.states()`` order,
        the columns of ``state_probs``."""
        lp = self.state_log_prior()
        p = np.exp(lp - lp.max())
        return self.state_cells().copy(), p / p.sum()

    # ------------------------------------------------------------------ public API
    def encode(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """Encoder means ``(B, D)`` float32."""
        x, m = self._tensors(images, masks)
        with torch.no_grad():
            mu, _ = self.vae.encode(x, m)
        return np.asarray(mu.numpy())

    def state_probs(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """``(B, S)`` posterior over the hidden states (``rbm.states()`` order)."""
        if self._via_rbm:
            return np.exp(self.rbm.state_log_posterior(self.encode(images, masks)))
        img = np.asarray(images, dtype=np.float32)
        msk = np.asarray(masks) > 0
        if img.ndim == 3:
            img, msk = img[None], msk[None]
        self._tensors(img, msk)  # shape check
        obs = rgb_to_cells(img)
        obs[obs == START] = EMPTY
        cells = self.state_cells()
        mism = ((obs[:, None] != cells[None]) & msk[:, None]).sum((2, 3))  # (B, S)
        logp = self.state_log_prior()[None] + mism * math.log(self.cell_noise)
        logp -= logp.max(1, keepdims=True)
        p = np.exp(logp)
        return np.asarray(p / p.sum(1, keepdims=True))

    def hidden_probs(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """``(B, n_hidden)`` marginal ``p(h_j = 1 | x)`` under the chosen posterior."""
        if self._via_rbm:
            return self.rbm.hidden_probs(self.encode(images, masks))
        if self.composed() is not None:  # a categorical posterior over the composed hypotheses
            return self.state_probs(images, masks)
        return np.asarray(self.state_probs(images, masks) @ self._states)

    def sample_states(self, images: np.ndarray, masks: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
        """``(B, k)`` indices of sampled hidden states (rows of ``rbm.states()``)."""
        if k < 1:
            raise MtrlxError(f"k must be >= 1, got {k}")
        if self._via_rbm:
            # Algorithm 1: one encoder pass, then k independent draws of the hidden layer (a
            # Bernoulli per binary unit, or one categorical for a softmax unit).
            p = self.rbm.hidden_probs(self.encode(images, masks))  # (B, n)
            if not self.rbm.softmax:
                h = rng.random((p.shape[0], k, p.shape[1])) < p[:, None, :]
                return np.asarray((h * (1 << np.arange(self.n_hidden))).sum(-1), dtype=np.int64)
        else:
            p = self.state_probs(images, masks)
        cdf = np.cumsum(p, axis=1)
        u = rng.random((p.shape[0], k)) * cdf[:, -1:]
        return np.minimum((u[:, :, None] >= cdf[:, None, :]).sum(-1), p.shape[1] - 1).astype(np.int64)

    def sample(
        self, images: np.ndarray, masks: np.ndarray, k: int, rng: np.random.Generator, *, keep_seen: bool = False,
    ) -> np.ndarray:
        """``(B, k, 3, H, W)`` float32 decoded maps. ``keep_seen`` overwrites seen cells with their
        observed colour (the agents do this themselves: samples only fill the unseen cells)."""
        if self.posterior == "vae":
            out = self._vae_maps(images, masks, k, rng)
        else:
            out = self.state_maps()[self.sample_states(images, masks, k, rng)]
        if keep_seen:
            img = np.asarray(images, dtype=np.float32)
            msk = np.asarray(masks) > 0
            if img.ndim == 3:
                img, msk = img[None], msk[None]
            sel = np.broadcast_to(msk[:, None, None], out.shape)
            out = np.where(sel, img[:, None], out)
        return out

    def _vae_maps(self, images: np.ndarray, masks: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
        """``(B, k, 3, H, W)``: ``z ~ q(z | x) = N(mu, sigma^2)`` per input and draw, decoded (the
        ``vae`` posterior: the encoder's own posterior, not limited to the RBM's states)."""
        if k < 1:
            raise MtrlxError(f"k must be >= 1, got {k}")
        x, m = self._tensors(images, masks)
        with torch.no_grad():
            mu, logsig = self.base_vae.encode(x, m)
            eps = torch.from_numpy(rng.standard_normal((mu.shape[0], k, mu.shape[1])).astype(np.float32))
            z = (mu[:, None] + eps * logsig.exp()[:, None]).reshape(-1, mu.shape[1])
            maps = self.base_vae.decode(z).numpy().astype(np.float32)
        return maps.reshape(mu.shape[0], k, 3, self.height, self.width)

    def conditional_cells(self, image: np.ndarray, mask: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
        """``(k, H, W)`` palette codes of ``k`` maps drawn from the VAE given one partial map: latents
        ``z ~ q(z | x_seen) = N(mu, sigma^2)`` of the encoder, each decoded and read as its nearest
        palette colours (start as empty). Not limited to the hidden states' maps: on a layout no
        training map shows, the decoder fills the unseen cells from what the seen ones say (the
        particles of ``mtrl-bayes``'s re-draw). The draws come from ``rng`` (numpy), so they repeat."""
        maps = self._vae_maps(np.array(image, dtype=np.float32)[None], np.array(mask)[None], k, rng)[0]
        cells = rgb_to_cells(maps)
        cells[cells == START] = EMPTY
        return np.asarray(cells, dtype=np.int64)

    def jacobian_norm(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """``(B, H, W)`` float32 ``||dz/dx_s||``: the Frobenius norm over the D latent means and the 3
        colour channels of cell ``s`` (mask channel held fixed). One backward pass per latent
        dimension over the whole batch (samples are independent, so batch sums separate). The
        encoder is the one ``train-vae`` made under either posterior (tuning leaves it alone)."""
        x, m = self._tensors(images, masks)
        x = x.clone().requires_grad_(True)
        with torch.enable_grad():
            mu, _ = self.vae.encode(x, m)
            sq = torch.zeros(x.shape[0], self.height, self.width)
            D = mu.shape[1]
            for d in range(D):
                (g,) = torch.autograd.grad(mu[:, d].sum(), x, retain_graph=d < D - 1)
                sq += g.pow(2).sum(1)
        return np.asarray(sq.sqrt().numpy(), dtype=np.float32)
