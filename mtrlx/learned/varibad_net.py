"""VariBAD's networks: a recurrent trajectory encoder (a Gaussian belief over a task latent), a
policy on the observation and that belief, and the decoders its ELBO trains.

Zintgraf et al., *VariBAD: a very good method for Bayes-adaptive deep RL via meta-learning* (ICLR
2020). The pieces, on this project's observation (the ``compact`` layout of
:mod:`mtrlx.learned.features`, as integers, like :mod:`mtrlx.learned.rl2`):

* **encoder** ``q(m | tau_{:t})``: sparse input layer (observation, previous action, and whether the
  previous step bumped: VariBAD's ``(s', a, r)``, where a move's reward is 0 or the bump's -0.2 and
  a goal's ends the episode) -> ReLU -> GRU cell -> ``(mu, logvar)`` of a ``latent``-dimensional
  Gaussian, reset at each episode's start;
* **policy** ``pi(a | s_t, mu_t, logvar_t)``: actor and critic apart, each two tanh layers of
  ``hidden`` units on the observation (a sparse input layer) and the belief (detached: no policy
  gradient reaches the encoder, as in the paper), like the ppo baseline's MlpPolicy;
* **map decoder** ``p(cell | m)``: the colour of every cell the episode saw (by its end), one
  categorical per cell; **reward decoder** ``p(r_j | pos_j, a_j, m)`` over the four rewards
  (0, bump, red, blue) of every transition of the episode.

The ELBO of an episode at step ``t`` reconstructs the *whole* episode (past and future, the paper's
choice) from ``m ~ q_t`` and pays ``KL(q_t || q_{t-1})``, with ``q_{-1} = N(0, I)`` (the prior is
the previous step's posterior).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from mtrlx.learned.features import N_CATS
from mtrlx.learned.rl2 import NO_ACTION, SparseInput, _layer

#: Reward classes of the reward decoder: a move (0), a bump (-0.2), the red goal (-1), the blue (+1).
REWARD_CLASSES = 4


def reward_class(world_reward: np.ndarray) -> np.ndarray:
    """``(B,) int8`` class of each step's world reward (the bonus excluded)."""
    r = np.asarray(world_reward, dtype=np.float64)
    return np.select([r > 0.5, r < -0.5, r < -0.05], [3, 2, 1], 0).astype(np.int8)


class _ObsInput:
    """Where the compact observation's one-hot vector is non-zero: the window (one column per cell
    and category), row, column, presence flags, and optionally previous action and bump flag."""

    def __init__(self, height: int, width: int, crop: int, with_action: bool) -> None:
        k = crop * crop
        self.k = k
        self.b0, self.b1 = k * N_CATS, k * N_CATS + height
        self.b2 = self.b1 + width
        self.b3 = self.b2 + N_CATS
        self.with_action = with_action
        self.n_in = self.b3 + (5 if with_action else 0)
        self.win_base = torch.arange(k) * N_CATS
        self.pres_base = torch.arange(N_CATS) + self.b2

    def index(self, window: torch.Tensor, pos: torch.Tensor, present: torch.Tensor,
              prev_action: torch.Tensor | None = None,
              bumped: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        n = window.shape[0]
        parts = [window.long() + self.win_base, pos[:, :1].long() + self.b0, pos[:, 1:].long() + self.b1,
                 self.pres_base.expand(n, -1)]
        vals = [torch.ones(n, self.k + 2), present.float()]
        if self.with_action:
            assert prev_action is not None and bumped is not None
            pa = prev_action.long()
            parts += [(pa.clamp(max=3) + self.b3)[:, None], torch.full((n, 1), self.b3 + 4, dtype=torch.int64)]
            vals += [(pa < NO_ACTION).float()[:, None], bumped.float()[:, None]]
        return torch.cat(parts, dim=1), torch.cat(vals, dim=1)


class VariBADNet(nn.Module):
    """Encoder, policy and decoders of one VariBAD agent (module docstring)."""

    def __init__(self, height: int, width: int, crop: int, hidden: int, latent: int) -> None:
        super().__init__()
        self.height, self.width, self.crop, self.hidden, self.latent = height, width, crop, hidden, latent
        self._enc_in = _ObsInput(height, width, crop, with_action=True)
        self._pol_in = _ObsInput(height, width, crop, with_action=False)
        self.enc_inp = _layer(nn.Linear(self._enc_in.n_in, hidden), float(np.sqrt(2)))
        self.enc_gru = nn.GRUCell(hidden, hidden)
        self.enc_out = nn.Linear(hidden, 2 * latent)
        # actor and critic apart, each tanh 64 x 64 on the observation and the belief, as SB3's
        # MlpPolicy (the ppo baseline), so that the two differ by the belief and its training alone
        self.pi_inp = _layer(nn.Linear(self._pol_in.n_in, hidden), float(np.sqrt(2)))
        self.v_inp = _layer(nn.Linear(self._pol_in.n_in, hidden), float(np.sqrt(2)))
        self.pi_lat = _layer(nn.Linear(2 * latent, hidden), float(np.sqrt(2)))
        self.v_lat = _layer(nn.Linear(2 * latent, hidden), float(np.sqrt(2)))
        self.pi_fc = _layer(nn.Linear(hidden, hidden), float(np.sqrt(2)))
        self.v_fc = _layer(nn.Linear(hidden, hidden), float(np.sqrt(2)))
        self.pi = _layer(nn.Linear(hidden, 4), 0.01)
        self.v = _layer(nn.Linear(hidden, 1), 1.0)
        self.map_dec = nn.Sequential(nn.Linear(latent, 2 * hidden), nn.ReLU(),
                                     nn.Linear(2 * hidden, height * width * (N_CATS - 1)))
        # the reward decoder's first layer on the one-hot (row, column, action) and the latent, as
        # embeddings summed: the transitions' part is computed once per episode, not once per latent
        self.rew_row = nn.Embedding(height, hidden)
        self.rew_col = nn.Embedding(width, hidden)
        self.rew_act = nn.Embedding(4, hidden)
        self.rew_lat = nn.Linear(latent, hidden)
        self.rew_out = nn.Linear(hidden, REWARD_CLASSES)

    # ---------------------------------------------------------------- encoder
    def enc_embed(self, window: torch.Tensor, pos: torch.Tensor, present: torch.Tensor,
                  prev_action: torch.Tensor, bumped: torch.Tensor) -> torch.Tensor:
        idx, val = self._enc_in.index(window, pos, present, prev_action, bumped)
        out: torch.Tensor = SparseInput.apply(idx, val, self.enc_inp.weight, self.enc_inp.bias, self._enc_in.n_in)
        return F.relu(out)

    def enc_step(self, x: torch.Tensor, h: torch.Tensor, start: torch.Tensor) -> torch.Tensor:
        """The encoder's next hidden state; ``start`` (float, 1 at an episode's first step) resets it."""
        return self.enc_gru(x, h * (1.0 - start)[:, None])

    def belief(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(mu, logvar)`` of ``q(m | tau)`` from the encoder's hidden state (logvar clamped to
        [-8, 4] so that neither the KL nor the sampled latents blow up early in training)."""
        mu, logvar = self.enc_out(h).chunk(2, dim=-1)
        return mu, logvar.clamp(-8.0, 4.0)

    # ---------------------------------------------------------------- policy
    def policy(self, window: torch.Tensor, pos: torch.Tensor, present: torch.Tensor,
               belief: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(logits (N, 4), value (N,))``; ``belief`` is ``cat(mu, logvar)``, already detached."""
        idx, val = self._pol_in.index(window, pos, present)
        n = self._pol_in.n_in
        a = torch.tanh(SparseInput.apply(idx, val, self.pi_inp.weight, self.pi_inp.bias, n) + self.pi_lat(belief))
        c = torch.tanh(SparseInput.apply(idx, val, self.v_inp.weight, self.v_inp.bias, n) + self.v_lat(belief))
        return self.pi(torch.tanh(self.pi_fc(a))), self.v(torch.tanh(self.v_fc(c))).squeeze(-1)

    # ---------------------------------------------------------------- decoders
    def map_nll(self, m: torch.Tensor, seen_map: torch.Tensor) -> torch.Tensor:
        """``(N,)`` minus log-likelihood of each episode's seen map (``(N, H*W)`` categories, 0 unseen)
        under latents ``m (N, latent)``, summed over the seen cells."""
        logits = self.map_dec(m).view(m.shape[0], self.height * self.width, N_CATS - 1)
        target = seen_map.long() - 1  # unseen -> -1, ignored
        nll = F.cross_entropy(logits.transpose(1, 2), target.clamp(min=0), reduction="none")
        return (nll * (target >= 0)).sum(1)

    def reward_nll(self, m: torch.Tensor, pos: torch.Tensor, action: torch.Tensor, rclass: torch.Tensor,
                   valid: torch.Tensor) -> torch.Tensor:
        """``(S, E)`` minus log-likelihood of the rewards of whole episodes, ``pos (E, L, 2)``,
        ``action``, ``rclass (E, L)``, ``valid (E, L)`` (False on padding), under ``S`` latents per
        episode, ``m (S, E, latent)``, summed over each episode's transitions."""
        base = self.rew_row(pos[..., 0].long()) + self.rew_col(pos[..., 1].long()) + self.rew_act(
            action.long().clamp(max=3))  # (E, L, hidden)
        x = F.relu(base[None] + self.rew_lat(m)[:, :, None, :])  # (S, E, L, hidden)
        logp = F.log_softmax(self.rew_out(x), dim=-1)
        nll = -logp.gather(-1, rclass.long()[None, ..., None].expand(m.shape[0], -1, -1, 1)).squeeze(-1)
        return (nll * valid[None]).sum(-1)


def gaussian_kl(mu: torch.Tensor, logvar: torch.Tensor, mu0: torch.Tensor, logvar0: torch.Tensor) -> torch.Tensor:
    """``KL(N(mu, e^logvar) || N(mu0, e^logvar0))`` summed over the last dimension."""
    return 0.5 * (logvar0 - logvar + (logvar.exp() + (mu - mu0).pow(2)) / logvar0.exp() - 1.0).sum(-1)


def params_of(net: VariBADNet, part: str) -> list[Any]:
    """The parameters trained by the policy loss (``"policy"``) or by the ELBO (``"vae"``)."""
    vae = {"enc_inp", "enc_gru", "enc_out", "map_dec", "rew_row", "rew_col", "rew_act", "rew_lat", "rew_out"}
    return [p for n, p in net.named_parameters() if (n.split(".")[0] in vae) == (part == "vae")]
