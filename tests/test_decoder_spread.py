"""Decoder tuning's second stage (``mtrlx.models.decoder_spread``): state means a few thousandths
apart, as on the one-wide corridor (docs/robustness.md), are drawn apart, and folding the
preconditioner back into ``dec_fc1`` leaves the decoder's architecture and output as trained."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from mtrlx.models.decoder_spread import spread_stage, whitening
from mtrlx.models.vae import MaskedConvVAE, VAEConfig
from mtrlx.worlds.world import BLUE, EMPTY, PALETTE_F, RED, WALL, rgb_to_cells


def _setup(gap: float) -> tuple[MaskedConvVAE, torch.Tensor, np.ndarray, torch.Tensor]:
    torch.manual_seed(0)
    vae = MaskedConvVAE(6, 10, VAEConfig())
    base = torch.tensor([1.5, -0.7])
    means = torch.stack([base, base + torch.tensor([gap, -gap])])
    maps = np.full((2, 6, 10), WALL, dtype=np.int64)
    maps[:, 2, :] = EMPTY
    maps[0, 2, 9], maps[1, 2, 9] = RED, BLUE  # the two maps differ in two single cells
    maps[0, 3, 4], maps[1, 3, 4] = BLUE, RED
    target = torch.from_numpy(PALETTE_F[maps].transpose(0, 3, 1, 2).astype(np.float32))
    return vae, means, maps, target


def _cells(vae: MaskedConvVAE, means: torch.Tensor) -> np.ndarray:
    with torch.no_grad():
        return rgb_to_cells(vae.decode(means).numpy()).astype(np.int64)


def test_whitening_puts_the_means_at_unit_spread() -> None:
    means = torch.tensor([[1.0, 2.0], [1.004, 2.003]])
    q, c = whitening(means)
    w = (means - c) @ q.T
    assert q.shape == (1, 2) and torch.allclose(w.abs(), torch.ones_like(w), atol=1e-4)


def test_close_means_are_drawn_apart() -> None:
    vae, means, maps, target = _setup(0.004)
    params = [p for n, p in vae.named_parameters() if n.startswith("dec_")]
    opt = torch.optim.Adam(params, lr=1e-2)
    for _ in range(600):  # the first stage's plain steps: the shared cells, not the differing ones
        loss = F.binary_cross_entropy_with_logits(vae.decode_logits(means), target, reduction="sum") / 2
        opt.zero_grad()
        loss.backward()
        opt.step()
    vae.eval()
    assert (_cells(vae, means) != maps).any()
    keys = list(vae.state_dict())
    steps = spread_stage(vae, means, target, lambda: not (_cells(vae, means) != maps).any(),
                         lr=1e-2, max_steps=1000, rounds=50)
    assert 0 < steps < 1000
    assert (_cells(vae, means) == maps).all()  # folded back, the output is what was trained
    assert list(vae.state_dict()) == keys and isinstance(vae.dec_fc1, torch.nn.Linear)
