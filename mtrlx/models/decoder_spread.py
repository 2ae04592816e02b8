"""Decoder tuning's second stage: where the state means lie too close together to be drawn apart.

``state_maps.tune_decoder_to_states`` trains the decoder to draw each RBM state's map at that
state's mean ``b + W h``. Where the VAE's codes hardly vary, the means do not either, and the
decoder must map inputs a hundredth apart to maps that differ in a few cells. Measured on the
hand-made one-wide corridor ``tests/worlds/corridor-thin`` (2 variants, single-cell marker and
goals; seeds 0-5, 2000 random walks): the informative samples' codes spread 0.002-0.009 around
their mean, the two state means lay 0.007-0.062 apart, and the two seeds whose means were closest
(0.007 and 0.018) still had 4 goal cells drawn as walls after the 3000-step cap (the likelihood
posterior then saw no goal there: goal score 0.000); the others needed 900-2100 steps. Plain
gradient steps on the first layer move its output along the means' spread by lr times that
spread, so the steps needed grow as the spread shrinks.

The second stage preconditions that direction: the first decoder layer ``dec_fc1`` gets an extra
term ``A Q (z - c)`` (``c`` the means' centre, ``Q`` whitening the centred means in their span, so
the states sit at unit spread), ``A`` trained from zero with the rest of the decoder, then folded
into ``dec_fc1`` (``W += A Q``, ``b -= A Q c``): the saved decoder has the architecture it had, and
its output at the state means is what was trained. It runs only where the first stage left cells
off target, so every decoder the first stage draws right (BW-E's, BW-H's) is the bytes it was.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from mtrlx.models.vae import MaskedConvVAE

#: Singular values of the centred means below this share of the largest are not whitened (float
#: noise, not a direction the means vary in; at most ``S - 1`` directions are kept).
RANK_TOL = 1e-3


class _Preconditioned(nn.Module):
    """``dec_fc1`` plus ``A Q (z - c)``."""

    q: torch.Tensor
    c: torch.Tensor

    def __init__(self, base: nn.Linear, q: torch.Tensor, c: torch.Tensor) -> None:
        super().__init__()
        self.base = base
        self.register_buffer("q", q)
        self.register_buffer("c", c)
        self.a = nn.Parameter(torch.zeros(base.out_features, q.shape[0], dtype=base.weight.dtype))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.base(z) + ((z - self.c) @ self.q.T) @ self.a.T

    def folded(self) -> nn.Linear:
        out = nn.Linear(self.base.in_features, self.base.out_features)
        with torch.no_grad():
            aq = self.a @ self.q
            out.weight.copy_(self.base.weight + aq)
            out.bias.copy_(self.base.bias - aq @ self.c)
        return out


def decoder_steps(vae: MaskedConvVAE, opt: torch.optim.Optimizer, means: torch.Tensor, target: torch.Tensor,
                  n: int) -> torch.Tensor | None:
    """``n`` Adam steps of the decoder toward drawing ``target (S, 3, H, W)`` from the state means
    (binary cross-entropy per state); the last loss (None for ``n`` = 0). Both tuning stages use it."""
    import torch.nn.functional as F

    vae.train()
    loss = None
    for _ in range(n):
        loss = F.binary_cross_entropy_with_logits(vae.decode_logits(means), target, reduction="sum") / means.shape[0]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    vae.eval()
    return loss


def whitening(means: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(Q (r, D), c (D,))``: ``Q (m - c)`` of the state means ``m`` has unit spread along each
    of the ``r`` directions in which they vary."""
    m = means.double()
    c = m.mean(0)
    _, s, vt = torch.linalg.svd(m - c, full_matrices=False)
    keep = (s > RANK_TOL * float(s.max())) & (torch.arange(s.numel()) < means.shape[0] - 1)
    scale = float(np.sqrt(means.shape[0]))  # root mean square 1 over the states, per direction
    return (vt[keep] * (scale / s[keep])[:, None]).to(means.dtype), c.to(means.dtype)


def spread_stage(vae: MaskedConvVAE, means: torch.Tensor, target: torch.Tensor, drawn: Callable[[], bool],
                 *, lr: float, max_steps: int, rounds: int) -> int:
    """Train the decoder with ``dec_fc1`` preconditioned (module docstring) in rounds of ``rounds``
    steps until ``drawn()`` or ``max_steps``; fold it back. Returns the steps taken."""
    base = vae.dec_fc1
    assert isinstance(base, nn.Linear)  # the VAE's first decoder layer (MaskedConvVAE)
    q, c = whitening(means.to(base.weight.dtype))
    if q.shape[0] == 0:
        return 0
    pre = _Preconditioned(base, q, c)
    vae.dec_fc1 = pre  # type: ignore[assignment]  # a Linear plus the preconditioner, folded back below
    params = [p for n, p in vae.named_parameters() if n.startswith("dec_")]
    opt = torch.optim.Adam(params, lr=lr)
    done = 0
    try:
        while done < max_steps:
            decoder_steps(vae, opt, means, target, rounds)
            done += rounds
            if drawn():
                break
    finally:
        vae.dec_fc1 = pre.folded()
    return done


__all__ = ["decoder_steps", "spread_stage", "whitening"]
