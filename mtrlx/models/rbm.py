"""Gaussian-Bernoulli RBM on the VAE's latent means (the paper's experimental setup), trained by contrastive divergence.

Energy ``E(v, h) = ||v - b||^2 / (2 sigma^2) - c.h - v.W h / sigma^2`` with a fixed visible sigma.
Completing the square shows the model is exactly a mixture of Gaussians ``N(b + W h, sigma^2 I)``,
one per hidden state ``h``, with weights ``pi_h ~ exp(c.h + (||b + W h||^2 - ||b||^2) / (2 sigma^2))``,
so for the few hidden states used here the likelihood, the prior over hidden states and the
conditionals are all exact and cheap, and the mean of ``p(v | h)`` is ``b + W h`` (the "MAP z" of
Algorithm 1).

The hidden layer is one of two kinds (``RBMConfig.hidden``):

- **binary** units, as in the paper: ``2^n`` states, ``p(h_j = 1 | v) = sigmoid(c_j + W_j.v / sigma^2)``
  independently per unit. Its ``2^n`` means are ``b`` plus every subset sum of the columns of
  ``W``: with 2 units the four means are the corners of a parallelogram, which four arbitrary
  clusters are not (measured on ``quad``, 4 variants: the fourth state decoded to a blend and one
  variant was never drawn at an episode's start, ``start_share_min`` 0.00 on every seed).
- **softmax**: one K-way unit (a "multinomial" hidden unit, Hinton's *Practical guide to training
  RBMs*, section 13.1): exactly one of K units is on, ``p(h = k | v) = softmax_k(c_k + W_k.v /
  sigma^2)``, and the K means ``b + W_k`` are free. A binary unit is the K = 2 case.

``"auto"`` (default) takes one binary unit where the data show at most 2 states (the paper's
setting, unchanged) and a softmax unit with one state per state found otherwise.

Training is CD-k with minibatches (64 by default), as in the paper; because a CD fit can land in a
poor local optimum (an earlier prototype: "its means land off the true codes"), ``restarts`` independent fits
are run from different initialisations and the one with the best exact log-likelihood is kept.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np
import torch
from torch import nn

from mtrlx.errors import MtrlxError
from mtrlx.models.mixture import em_fit


def hidden_layout(n_states: int, kind: str = "auto") -> tuple[int, bool]:
    """``(units, softmax)`` of the hidden layer for ``n_states`` mixture components (what the data
    need, ``state_count.count_states``, never the variant files) under ``RBMConfig.hidden`` ``kind``."""
    if kind == "binary" or (kind == "auto" and n_states <= 2):
        return hidden_for_states(n_states), False
    return max(2, int(n_states)), True


def hidden_for_states(n_states: int) -> int:
    """Enough binary hidden units for ``n_states`` mixture components: ceil(log2(S)), at least 1.
    ``n_states`` is what the data need (``state_count.count_states``), never the variant files."""
    return max(1, math.ceil(math.log2(max(2, n_states))))


#: ``RBMConfig.fit_codes`` values: the project's default first, then the paper's.
FIT_CODES = ("informative", "all")
#: ``RBMConfig.calibrate_at`` values: the default first.
CALIBRATE_AT = ("start", "uninformed")
#: ``RBMConfig.hidden`` values: the default first (see the module docstring).
HIDDEN_KINDS = ("auto", "binary", "softmax")
#: Most units of a softmax hidden layer (one per state).
MAX_SOFTMAX_UNITS = 1024


@dataclass
class RBMConfig:
    """RBM hyperparameters.

    ``sigma`` 0.3: sigma >= 1 merged both hidden states onto one map and 0.1 collapsed for some
    seeds (measured). ``hidden`` picks the hidden layer (module docstring); ``n_hidden`` None means
    as many units as ``hidden_layout(states found in the data, hidden)`` gives.

    Two project fixes that Algorithm 1 needs to work at all, each with the paper's value reachable
    (``mtrlx train-rbm --fit-codes all --no-calibrate``; ``fit_rbm_to_dataset`` applies them):

    - ``fit_codes`` "informative" (default): fit only the codes of samples that saw a cell whose
      colour differs between samples (``train.informative_mask``); "all" fits every code, as the
      paper does. Maps that saw nothing decisive all encode near one point, a third cluster that
      drags the two-state mixture's means off the variants.
    - ``calibrate`` True (default): shift the hidden biases so that the code the agent meets at
      the start of an episode gets the prior (``calibrate_hidden_bias``); False leaves the CD fit as
      it is (paper). Uncalibrated, the uninformed split came out anywhere from 0.24 to 0.83 over seeds.
      ``calibrate_at`` picks that code: "start" (default) the encoder mean of the start window
      when the window shows no cell the data see vary (else, as on BW-E whose start window shows
      the marker, the uninformed maps' mean code); "uninformed" always the uninformed maps' mean
      code (the earlier fix: on BW-H that code sits ~0.45 from the start code, and the start
      windows went 1.00 / 0.00 to one variant on every seed).
    """

    n_hidden: int | None = None
    hidden: str = "auto"
    sigma: float = 0.3
    lr: float = 0.05
    momentum: float = 0.9
    epochs: int = 60
    batch_size: int = 64
    k: int = 1
    restarts: int = 4
    fit_codes: str = "informative"
    fit: str = "auto"  # "auto": CD for binary units (paper), exact EM for a softmax unit (mixture.py); "cd"
    calibrate: bool = True
    calibrate_at: str = "start"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RBMConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise MtrlxError(f"unknown RBM config key {unknown[0]!r}")
        return cls(**d)

    def validate(self) -> None:
        if self.hidden not in HIDDEN_KINDS:
            raise MtrlxError(f"RBM hidden must be one of {', '.join(HIDDEN_KINDS)}, got {self.hidden!r}")
        top = MAX_SOFTMAX_UNITS if self.hidden == "softmax" else 16
        if self.n_hidden is not None and not 1 <= self.n_hidden <= top:
            raise MtrlxError(f"RBM n_hidden must be in 1..{top} for hidden {self.hidden!r}, got {self.n_hidden}")
        if self.sigma <= 0 or self.lr <= 0 or self.batch_size < 1 or self.k < 1 or self.restarts < 1:
            raise MtrlxError("RBM sigma, lr, batch_size, k and restarts must be positive")
        if self.epochs < 0 or not 0 <= self.momentum < 1:
            raise MtrlxError("RBM epochs must be >= 0 and momentum in [0, 1)")
        if self.fit_codes not in FIT_CODES:
            raise MtrlxError(f"RBM fit_codes must be one of {', '.join(FIT_CODES)}, got {self.fit_codes!r}")
        if self.fit not in ("auto", "cd"):
            raise MtrlxError(f"RBM fit must be auto or cd, got {self.fit!r}")
        if self.calibrate_at not in CALIBRATE_AT:
            raise MtrlxError(f"RBM calibrate_at must be one of {', '.join(CALIBRATE_AT)}, got {self.calibrate_at!r}")
        if not isinstance(self.calibrate, bool):
            raise MtrlxError(f"RBM calibrate must be true or false, got {self.calibrate!r}")


def hidden_states(n_hidden: int) -> np.ndarray:
    """All ``2^n`` binary hidden states ``(2^n, n)``; row ``i`` is the binary expansion of ``i``
    (unit 0 = least significant bit)."""
    return np.array(list(itertools.product((0, 1), repeat=n_hidden)), dtype=np.float64)[:, ::-1].copy()


class GaussianBernoulliRBM(nn.Module):
    """Parameters as buffers (trained by CD, not autograd), so ``state_dict`` round-trips them;
    ``softmax`` makes the hidden layer one ``n_hidden``-way unit (module docstring)."""

    W: torch.Tensor
    b: torch.Tensor
    c: torch.Tensor
    log_prior: torch.Tensor

    def __init__(self, n_visible: int, n_hidden: int, sigma: float = 0.3, softmax: bool = False) -> None:
        super().__init__()
        self.n_visible, self.n_hidden, self.sigma = int(n_visible), int(n_hidden), float(sigma)
        self.softmax = bool(softmax)
        self.register_buffer("W", torch.zeros(n_visible, n_hidden, dtype=torch.float64))
        self.register_buffer("b", torch.zeros(n_visible, dtype=torch.float64))
        self.register_buffer("c", torch.zeros(n_hidden, dtype=torch.float64))
        # Prior over the hidden states used by the sampler's "likelihood" posterior: the state
        # frequencies of the informative training codes (set by ``set_state_prior``); uniform until then.
        n_states = self.n_states
        self.register_buffer("log_prior", torch.full((n_states,), -math.log(n_states), dtype=torch.float64))

    @property
    def n_states(self) -> int:
        return self.n_hidden if self.softmax else 2**self.n_hidden

    def states(self) -> np.ndarray:
        """``(n_states, n_hidden)`` every hidden state as a 0/1 row: the one-hot rows (softmax) or
        ``hidden_states(n_hidden)`` (binary). State indices everywhere are rows of this."""
        return np.eye(self.n_hidden) if self.softmax else hidden_states(self.n_hidden)

    # numpy views of the parameters
    def params(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.W.numpy(), self.b.numpy(), self.c.numpy()

    def set_params(self, W: np.ndarray, b: np.ndarray, c: np.ndarray) -> None:
        self.W.copy_(torch.from_numpy(np.asarray(W, dtype=np.float64)))
        self.b.copy_(torch.from_numpy(np.asarray(b, dtype=np.float64)))
        self.c.copy_(torch.from_numpy(np.asarray(c, dtype=np.float64)))

    def set_state_prior(self, codes: np.ndarray, smoothing: float = 1e-3) -> np.ndarray:
        """Set ``log_prior`` to the frequencies with which ``codes`` fall in each hidden state
        (most probable state under ``p(h | v)``), lightly smoothed; returns the frequencies."""
        S = self.n_states
        counts = np.bincount(self.state_log_posterior(codes).argmax(1), minlength=S).astype(np.float64)
        freq = (counts + smoothing) / (counts.sum() + smoothing * S)
        self.log_prior.copy_(torch.from_numpy(np.log(freq)))
        return freq

    def hidden_probs(self, v: np.ndarray) -> np.ndarray:
        """``p(h_j = 1 | v)`` for ``v (B, D)`` -> ``(B, n_hidden)`` (softmax: rows sum to 1)."""
        W, _, c = self.params()
        a = c + np.asarray(v, dtype=np.float64) @ W / self.sigma**2
        if self.softmax:
            e = np.exp(a - a.max(1, keepdims=True))
            return np.asarray(e / e.sum(1, keepdims=True))
        return _sigmoid(a)

    def state_log_posterior(self, v: np.ndarray) -> np.ndarray:
        """``log p(h | v)`` of every state (``states()`` order) for ``v (B, D)`` -> ``(B, n_states)``."""
        p = self.hidden_probs(v)
        if self.softmax:
            return np.log(p + 1e-300)
        H = self.states()
        return np.asarray(np.log(p + 1e-300) @ H.T + np.log(1 - p + 1e-300) @ (1 - H).T)

    def sample_hidden(self, p: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A 0/1 draw of the hidden layer from ``p = hidden_probs(...)`` (any leading shape)."""
        if not self.softmax:
            return (rng.random(p.shape) < p).astype(np.float64)
        cdf = np.cumsum(p, axis=-1)
        u = rng.random(p.shape[:-1] + (1,)) * cdf[..., -1:]
        k = np.minimum((u >= cdf).sum(-1), p.shape[-1] - 1)
        return np.asarray(np.eye(p.shape[-1])[k])

    def visible_mean(self, h: np.ndarray) -> np.ndarray:
        """Mean of ``p(v | h)`` = ``b + W h`` for ``h (..., n_hidden)`` -> ``(..., D)``."""
        W, b, _ = self.params()
        return b + np.asarray(h, dtype=np.float64) @ W.T

    def state_log_prior(self) -> np.ndarray:
        """``log p(h)`` of every hidden state in ``states()`` order."""
        W, b, c = self.params()
        H = self.states()
        m = b + H @ W.T
        lp = H @ c + ((m**2).sum(1) - (b**2).sum()) / (2 * self.sigma**2)
        return lp - _logsumexp(lp, axis=0)

    def state_means(self) -> np.ndarray:
        """``(n_states, D)`` mixture means ``b + W h`` in ``states()`` order."""
        return self.visible_mean(self.states())

    def log_likelihood(self, v: np.ndarray) -> np.ndarray:
        """Exact ``log p(v)`` per row (the model is a Gaussian mixture)."""
        v = np.asarray(v, dtype=np.float64)
        m = self.state_means()
        d2 = ((v[:, None, :] - m[None]) ** 2).sum(-1)
        D = v.shape[1]
        comp = self.state_log_prior()[None] - d2 / (2 * self.sigma**2) - 0.5 * D * math.log(2 * math.pi * self.sigma**2)
        return _logsumexp(comp, axis=1)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def _logsumexp(x: np.ndarray, axis: int) -> np.ndarray:
    m = np.max(x, axis=axis, keepdims=True)
    return np.squeeze(m, axis=axis) + np.log(np.exp(x - m).sum(axis=axis))


@dataclass
class RBMHistory:
    epochs: list[int] = field(default_factory=list)
    log_likelihood: list[float] = field(default_factory=list)
    restart_log_likelihood: list[float] = field(default_factory=list)
    best_restart: int = 0
    seconds: float = 0.0
    snapshots: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


RBMProgressFn = Callable[[int, int, dict[str, float]], None]


def _cd_fit(
    codes: np.ndarray, n_hidden: int, softmax: bool, cfg: RBMConfig, rng: np.random.Generator,
    progress: Callable[[int, float], None] | None, snap: dict[int, Any] | None,
    init_means: np.ndarray | None = None,
) -> tuple[GaussianBernoulliRBM, list[float]]:
    n, D = codes.shape
    b = codes.mean(0)
    std = codes.std(0).mean() + 1e-6
    W = rng.normal(0.0, 0.5 * std, size=(D, n_hidden))
    if init_means is not None:  # softmax: state k's mean b + W_k starts at init_means[k]
        W = np.asarray(init_means, dtype=np.float64).T - b[:, None]
    c = np.zeros(n_hidden)
    vW, vb, vc = np.zeros_like(W), np.zeros_like(b), np.zeros_like(c)
    rbm = GaussianBernoulliRBM(D, n_hidden, cfg.sigma, softmax)
    curve: list[float] = []
    bs = min(cfg.batch_size, n)
    for epoch in range(1, cfg.epochs + 1):
        perm = rng.permutation(n)
        for lo in range(0, n, bs):
            v0 = codes[perm[lo:lo + bs]]
            rbm.set_params(W, b, c)
            ph0 = rbm.hidden_probs(v0)
            h = rbm.sample_hidden(ph0, rng)
            vk = v0
            for _ in range(cfg.k):
                vk = b + h @ W.T + cfg.sigma * rng.standard_normal(v0.shape)
                phk = rbm.hidden_probs(vk)
                h = rbm.sample_hidden(phk, rng)
            m = v0.shape[0]
            # Gradients of the log-likelihood with the 1/sigma^2 factors folded into the step size
            # (otherwise a small sigma makes the steps explode).
            gW = (v0.T @ ph0 - vk.T @ phk) / m
            gb = (v0 - vk).mean(0)
            gc = (ph0 - phk).mean(0)
            vW = cfg.momentum * vW + cfg.lr * gW
            vb = cfg.momentum * vb + cfg.lr * gb
            vc = cfg.momentum * vc + cfg.lr * gc
            W, b, c = W + vW, b + vb, c + vc
        rbm.set_params(W, b, c)
        ll = float(rbm.log_likelihood(codes).mean())
        curve.append(ll)
        if progress is not None:
            progress(epoch, ll)
        if snap is not None:
            snap[epoch] = {"W": W.tolist(), "b": b.tolist(), "c": c.tolist()}
    rbm.set_params(W, b, c)
    return rbm, curve


def train_rbm(
    codes: np.ndarray,
    config: RBMConfig | None = None,
    seed: int = 0,
    progress: RBMProgressFn | None = None,
    *,
    n_states: int = 2,
    snapshot_epochs: tuple[int, ...] = (),
    init_means: np.ndarray | None = None,
) -> tuple[GaussianBernoulliRBM, dict[str, Any]]:
    """Fit the RBM to latent codes ``(N, D)`` by CD-k with ``restarts`` initialisations; keep the fit
    with the best exact mean log-likelihood. ``n_states`` (found in the data) sets the default hidden
    layer (``hidden_layout``). ``init_means`` ``(n_states, D)``, for a softmax layer: the first
    restart starts its state means there (e.g. the mean code of the samples each state found in the
    data explains), the others at random; the likelihood picks among them as always.
    ``snapshot_epochs`` records the parameters of the kept restart at those epochs (for figures)."""
    cfg = config or RBMConfig()
    cfg.validate()
    codes = np.asarray(codes, dtype=np.float64)
    if codes.ndim != 2 or codes.shape[0] < 2 or not np.isfinite(codes).all():
        raise MtrlxError(f"RBM needs at least 2 finite codes (N, D), got shape {codes.shape}")
    units, softmax = hidden_layout(n_states, cfg.hidden)
    n_hidden = cfg.n_hidden or units
    t0 = time.perf_counter()
    hist = RBMHistory()
    best: tuple[float, GaussianBernoulliRBM, list[float], dict[int, Any]] | None = None
    root = np.random.SeedSequence(seed)
    total = cfg.epochs * cfg.restarts
    for r, child in enumerate(root.spawn(cfg.restarts)):
        rng = np.random.default_rng(child)
        snaps: dict[int, Any] = {}

        def prog(epoch: int, ll: float, r: int = r) -> None:
            if progress is not None:
                progress(r * cfg.epochs + epoch, total, {"loglik": ll, "restart": float(r)})

        init = init_means if (r == 0 and softmax and init_means is not None
                              and np.shape(init_means) == (n_hidden, codes.shape[1])) else None
        if softmax and cfg.fit == "auto":
            W, b, c, curve = em_fit(codes, n_hidden, cfg.sigma, cfg.epochs, rng, init)
            rbm = GaussianBernoulliRBM(codes.shape[1], n_hidden, cfg.sigma, softmax=True)
            rbm.set_params(W, b, c)
            curve.append(float(rbm.log_likelihood(codes).mean()))  # of the final parameters
        else:
            rbm, curve = _cd_fit(codes, n_hidden, softmax, cfg, rng, prog, snaps if snapshot_epochs else None, init)
        ll = curve[-1] if curve else float(rbm.log_likelihood(codes).mean())
        hist.restart_log_likelihood.append(ll)
        if best is None or ll > best[0]:
            best = (ll, rbm, curve, snaps)
            hist.best_restart = r
    assert best is not None
    _, rbm, curve, snaps = best
    hist.epochs = list(range(1, len(curve) + 1))
    hist.log_likelihood = curve
    hist.snapshots = {str(e): snaps[e] for e in snapshot_epochs if e in snaps}
    hist.seconds = time.perf_counter() - t0
    return rbm, hist.to_dict()


def calibrate_hidden_bias(rbm: GaussianBernoulliRBM, z_uninformed: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Shift the hidden biases so that ``p(h_j = 1 | z_uninformed) = target_j`` exactly; returns the shift.

    The code of a map that shows nothing decisive carries no evidence, so Bayes says its posterior
    over variants must be the prior. An uncalibrated RBM gives it whatever side of the decision
    boundary that code happens to fall on (an earlier prototype: 24%-83% over seeds). Only ``c`` moves; the
    means ``b + W h`` (and so the decoded maps) stay where the data put them.
    """
    W, b, c = rbm.params()
    t = np.clip(np.asarray(target, dtype=np.float64), 1e-6, 1 - 1e-6)
    # softmax: ``target`` is the share of each state; logits are free up to a constant
    want = np.log(t) if rbm.softmax else np.log(t / (1 - t))
    have = c + np.asarray(z_uninformed, dtype=np.float64) @ W / rbm.sigma**2
    shift = want - have
    rbm.set_params(W, b, c + shift)
    return shift
