"""A GRU replayed over a rollout with resets, forward and backward written out (``ResetGRU``).

RL²'s PPO epochs replay the GRU over each minibatch's ``n_steps`` from the hidden state the rollout
started with, zeroing it where an episode starts. As a loop of ``nn.GRUCell`` calls that is ~30
autograd nodes per step, and per-op overhead, not arithmetic, dominates at these sizes (64 rows,
64 units). Here the input projections of all steps are one matrix product, each step is one
``addmm`` plus a handful of in-place element-wise ops into preallocated buffers, and the backward
pass is the hand-derived recurrence with the weight gradients as three products over all steps at
the end. The arithmetic is ``nn.GRUCell``'s, with the cell's own parameters (its state_dict is
unchanged); the results agree with the cell loop to float rounding (``tests/test_learned_gru.py``).

PyTorch's gate order and formulas: ``r, z = sigmoid(W_i{r,z} x + b_i{r,z} + W_h{r,z} h + b_h{r,z})``,
``n = tanh(W_in x + b_in + r * (W_hn h + b_hn))``, ``h' = (1 - z) n + z h``.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn


class ResetGRU(torch.autograd.Function):
    """``out (T, P, H)`` of the GRU over ``x (T, P, I)`` from ``h0 (P, H)``; the state entering step
    ``t`` is multiplied by ``keep[t] (P, 1)`` (0 where an episode starts there, else 1)."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor, h0: torch.Tensor, keep: torch.Tensor, w_ih: torch.Tensor,
                w_hh: torch.Tensor, b_ih: torch.Tensor, b_hh: torch.Tensor) -> torch.Tensor:
        T, P, _ = x.shape
        H = h0.shape[1]
        gi = torch.addmm(b_ih, x.reshape(T * P, -1), w_ih.t()).view(T, P, 3 * H)
        hp_all = x.new_empty(T, P, H)   # the state entering each step, after the reset
        rz_all = x.new_empty(T, P, 2 * H)
        n_all = x.new_empty(T, P, H)
        ghn_all = x.new_empty(T, P, H)  # W_hn h + b_hn, what r multiplies
        out = x.new_empty(T, P, H)
        whh_t = w_hh.t()
        tmp = x.new_empty(P, H)
        gh = x.new_empty(P, 3 * H)
        gh_rz, gh_n = gh[:, :2 * H], gh[:, 2 * H:]
        h = h0
        # Every per-step view made up front (one unbind per slice): creating views inside the loop
        # cost as much as the arithmetic at these sizes.
        for gi_rz, gi_n, hp, rz, r, z, n, ghn, o, k in zip(
                gi[:, :, :2 * H].unbind(0), gi[:, :, 2 * H:].unbind(0), hp_all.unbind(0), rz_all.unbind(0),
                rz_all[:, :, :H].unbind(0), rz_all[:, :, H:].unbind(0), n_all.unbind(0), ghn_all.unbind(0),
                out.unbind(0), keep.unbind(0), strict=True):
            torch.mul(h, k, out=hp)
            torch.addmm(b_hh, hp, whh_t, out=gh)
            torch.add(gi_rz, gh_rz, out=rz).sigmoid_()
            ghn.copy_(gh_n)
            torch.addcmul(gi_n, r, ghn, out=n).tanh_()
            torch.sub(hp, n, out=tmp)
            torch.addcmul(n, z, tmp, out=o)
            h = o
        ctx.save_for_backward(x, keep, w_ih, w_hh, hp_all, rz_all, n_all, ghn_all)
        return out

    @staticmethod
    def backward(ctx: Any, dout: torch.Tensor) -> tuple[Any, ...]:  # type: ignore[override]
        x, keep, w_ih, w_hh, hp_all, rz_all, n_all, ghn_all = ctx.saved_tensors
        T, P, H = hp_all.shape
        # Every step's local derivatives at once, so the recurrence below only multiplies.
        dtanh = 1.0 - n_all * n_all
        dsig = rz_all * (1.0 - rz_all)
        one_minus_z = 1.0 - rz_all[:, :, H:]
        hp_minus_n = hp_all - n_all
        z_all = rz_all[:, :, H:]
        dgi = x.new_empty(T, P, 3 * H)  # d loss / d (W_i x + b_i), per step
        dgh = x.new_empty(T, P, 3 * H)  # d loss / d (W_h h + b_h), per step
        drz = x.new_empty(P, 2 * H)
        dh = torch.zeros(P, H, dtype=x.dtype)
        drz_r, drz_z = drz[:, :H], drz[:, H:]
        steps = zip(dout.unbind(0), dgi[:, :, :2 * H].unbind(0), dgi[:, :, 2 * H:].unbind(0), dgh.unbind(0),
                    dgh[:, :, :2 * H].unbind(0), dgh[:, :, 2 * H:].unbind(0), one_minus_z.unbind(0), dtanh.unbind(0),
                    rz_all[:, :, :H].unbind(0), ghn_all.unbind(0), hp_minus_n.unbind(0), dsig.unbind(0),
                    z_all.unbind(0), keep.unbind(0), strict=True)
        for do, dgi_rz, dgi_n, dgh_t, dgh_rz, dgh_n, omz, dt, r, ghn, hmn, ds, z, k in reversed(list(steps)):
            dh = dh + do
            dan = torch.mul(dh * omz, dt, out=dgi_n)
            torch.mul(dan, r, out=dgh_n)
            torch.mul(dan, ghn, out=drz_r)
            torch.mul(dh, hmn, out=drz_z)
            torch.mul(drz, ds, out=dgi_rz)
            dgh_rz.copy_(dgi_rz)
            dh = torch.addmm(dh * z, dgh_t, w_hh).mul_(k)
        dgi2, dgh2 = dgi.view(T * P, 3 * H), dgh.view(T * P, 3 * H)
        need = ctx.needs_input_grad
        dx = (dgi2 @ w_ih).view_as(x) if need[0] else None
        dw_ih = dgi2.t() @ x.reshape(T * P, -1)
        dw_hh = dgh2.t() @ hp_all.view(T * P, H)
        return dx, dh, None, dw_ih, dw_hh, dgi2.sum(0), dgh2.sum(0)


def replay(cell: nn.GRUCell, x: torch.Tensor, h0: torch.Tensor, start: torch.Tensor) -> torch.Tensor:
    """``(T, P, H)``: ``cell`` stepped over ``x (T, P, I)`` from ``h0``, the state zeroed where
    ``start (T, P)`` is 1 (what ``h = cell(x[t], h * (1 - start[t])[:, None])`` in a loop gives)."""
    keep = (1.0 - start).unsqueeze(-1).contiguous()
    out: torch.Tensor = ResetGRU.apply(x, h0, keep, cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh)
    return out
