"""The RL² network's hand-written pieces agree with the plain PyTorch ones, values and gradients."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from mtrlx.learned.gru import replay
from mtrlx.learned.rl2 import RL2Net


def _cell_loop(cell: nn.GRUCell, x: torch.Tensor, h0: torch.Tensor, start: torch.Tensor) -> torch.Tensor:
    h, hs = h0, []
    for t in range(x.shape[0]):
        h = cell(x[t], h * (1.0 - start[t])[:, None])
        hs.append(h)
    return torch.stack(hs)


def test_replay_matches_the_cell_loop_with_resets_values_and_gradients() -> None:
    torch.manual_seed(0)
    T, P, n_in, H = 12, 7, 5, 6
    cell = nn.GRUCell(n_in, H)
    x = torch.randn(T, P, n_in, requires_grad=True)
    h0 = torch.randn(P, H, requires_grad=True)
    start = (torch.rand(T, P) < 0.2).float()
    start[0, 0], start[5, 1], start[T - 1, 2] = 1.0, 1.0, 1.0  # resets at the first, a middle and the last step
    weights = torch.randn(T, P, H)
    params = [x, h0, *cell.parameters()]
    a, b = _cell_loop(cell, x, h0, start), replay(cell, x, h0, start)
    assert torch.allclose(a, b, atol=1e-6)
    ga = torch.autograd.grad((a * weights).sum(), params)
    gb = torch.autograd.grad((b * weights).sum(), params)
    for u, v in zip(ga, gb, strict=True):
        assert torch.allclose(u, v, atol=1e-5, rtol=1e-4)
    # A reset cuts the gradient: column 0 restarts at step 5, column 1 never does.
    start[:, :2] = 0.0
    start[5, 0] = 1.0
    after = torch.zeros(T, P, H)
    after[5:, :2] = 1.0
    g_h0 = torch.autograd.grad((replay(cell, x, h0, start) * after).sum(), h0)[0]
    assert torch.all(g_h0[0] == 0) and g_h0[1].abs().sum() > 0

def test_sparse_first_layer_matches_the_dense_one_values_and_gradients() -> None:
    torch.manual_seed(1)
    net = RL2Net(28, 28, 9, 8)
    n = 33
    window = torch.randint(0, 10, (n, 81))
    pos = torch.randint(0, 28, (n, 2))
    present = torch.rand(n, 10) < 0.5
    prev = torch.randint(0, 5, (n,))  # 4: an episode's first step, no previous action
    dense = F.relu(net.inp(net.encode(window, pos, present, prev)))
    sparse = net.embed(window, pos, present, prev)
    assert torch.allclose(dense, sparse, atol=1e-6)
    w = torch.randn_like(dense)
    gd = torch.autograd.grad((dense * w).sum(), [net.inp.weight, net.inp.bias])
    gs = torch.autograd.grad((net.embed(window, pos, present, prev) * w).sum(), [net.inp.weight, net.inp.bias])
    for u, v in zip(gd, gs, strict=True):
        assert torch.allclose(u, v, atol=1e-5)
