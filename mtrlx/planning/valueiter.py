"""Value-iteration planning core shared by every planning agent.

Everything works on a *batch of maps* at once: arrays of shape ``(..., H, W)`` with any leading shape,
typically ``(B, K, H, W)`` (K sampled maps for each of B episodes) or ``(N, H, W)``. No Python loop
runs over maps, samples or cells; only the value-iteration sweeps (and, in numpy, cache-sized blocks
of maps) are loops.

MDP semantics (the paper's environment and README 'Differences from the paper', identical to :mod:`mtrlx.env`):

* a map is ``(reward, terminal, wall)``: the reward is collected on *entering* a cell, entering a
  terminal cell ends the episode, a wall cannot be entered;
* moving into the border or a wall leaves the agent in place with reward ``BUMP_REWARD`` (-0.2), not
  terminal;
* deterministic moves 0 north, 1 south, 2 east, 3 west (``env.MOVES``).

So for a cell ``s`` and action ``a`` with successor ``s' = s + MOVES[a]``::

    Q(s, a) = BUMP + gamma * V(s)                          if s' is the border or a wall
            = R(s') + gamma * (1 - T(s')) * V(s')          otherwise
    V(s)    = max_a Q(s, a)          (V = 0 on terminal and wall cells, where the agent never stands)

``value_iteration`` runs ``iters`` synchronous sweeps from ``V = 0`` (the paper: gamma 0.95, 40
iterations, so values are exact for goals within 40 steps and 0 beyond).

Pseudo-rewards and bonuses (``with_bonus``): a per-cell bonus ``B`` is combined with the map reward
as ``max(R, B)`` (the paper's default, "worked better") or ``R + B``. By default a bonus cell keeps its
map's terminal flag: a non-terminal cell with a positive reward can be collected again and again in
the planner's model, so VI values a pair of adjacent bonus cells at about ``B / (1 - gamma)``. With
``terminal=True`` every cell with a positive bonus becomes terminal ("reach the frontier"): its value
is then exactly the bonus paid once, which is what an unseen cell really pays (once entered it is seen
and its bonus is gone). STRL uses that form; see :mod:`mtrlx.agents.strl`. Note that ``max(R, B)`` on
a red cell turns its -1 into B (it stays terminal): pass ``where=~terminal`` to leave goals intact.

Aggregation over K samples (the paper's V-bar): ``aggregate_q`` averages the per-sample Q tables,
``Q-bar(s, a) = mean_k Q_k(s, a)``. This is "greedy on V-bar of the successor cells" where the value
of a successor includes the reward for entering it, ``R_k(s') + gamma (1 - T_k(s')) V_k(s')``, which
is what a reward-on-entering MDP needs (averaging V alone would forget the goals' own rewards). The
table ``(B, 4, H, W)`` is kept between replans so an agent can act at its *new* position every step
(``q_at``) without re-running value iteration. Value iteration runs once per *distinct* map of the
batch (:mod:`mtrlx.planning.distinct`; posterior samples repeat a lot) and the K slots gather their map's
table and are summed in slot order, so Q-bar is bit-identical to the naive mean over all K
(``aggregate_q_naive`` in :mod:`mtrlx.planning.naive`, the reference the tests compare with).

Action selection (``greedy``, ``epsilon_greedy``) lives in :mod:`mtrlx.planning.acting` and is re-exported here.

Backend: numpy (default) and torch are both implemented and agree to float32 rounding. The numpy
sweep works on a flat array of padded maps in cache-sized blocks (every operation one contiguous pass,
a move a constant offset); the sweep is memory-bound, so keeping a block of maps in cache matters
more than threads. ``benchmarks/agent_throughput.py`` measures it beside torch and a per-map loop.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np

from mtrlx.env import BUMP_REWARD, MOVES
from mtrlx.errors import MtrlxError
from mtrlx.planning.acting import TIE_ATOL, TIE_RTOL, epsilon_greedy, greedy  # noqa: F401  (re-exported: planning's API)
from mtrlx.planning.distinct import distinct
from mtrlx.worlds.world import BLUE, RED, WALL, rgb_to_cells

#: Discount and number of sweeps of the paper.
GAMMA = 0.95
ITERS = 40
#: Reward of the map's cell codes (every other code, markers and start included, is 0).
RED_REWARD = -1.0
BLUE_REWARD = 1.0
#: Large negative used to mask impossible moves inside the max (finite so that 0 * BIG stays 0).
_BIG = np.float32(1e9)
#: Cells per cache block of the numpy sweeps (64 KiB of float32 per array: a few arrays fit in L2).
VI_BLOCK_CELLS = 1 << 14

Combine = Literal["max", "add"]
Backend = Literal["numpy", "torch"]


class MDP(NamedTuple):
    """A batch of maps: ``reward`` float32, ``terminal`` and ``wall`` bool, all ``(..., H, W)``."""

    reward: np.ndarray
    terminal: np.ndarray
    wall: np.ndarray


# ----------------------------------------------------------------------------- maps


def mdp_from_cells(cells: np.ndarray) -> MDP:
    """Deduce an MDP from cell codes ``(..., H, W)`` (README 'Differences from the paper').

    Red: -1 terminal; blue: +1 terminal; grey: wall; empty, start and markers: reward 0.
    """
    c = np.asarray(cells)
    if c.dtype in (np.int8, np.uint8):  # a 256-entry table lookup: one pass instead of five
        u = c.view(np.uint8)
        return MDP(_REWARD_LUT[u], _TERMINAL_LUT[u], _WALL_LUT[u])
    reward = np.where(c == RED, RED_REWARD, np.where(c == BLUE, BLUE_REWARD, 0.0)).astype(np.float32)
    terminal = (c == RED) | (c == BLUE)
    wall = c == WALL
    return MDP(reward, terminal, wall)


def _code_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    codes = np.arange(256, dtype=np.uint8).view(np.int8)  # every byte, read as the int8 code it is
    reward = np.where(codes == RED, RED_REWARD, np.where(codes == BLUE, BLUE_REWARD, 0.0)).astype(np.float32)
    return reward, (codes == RED) | (codes == BLUE), codes == WALL


_REWARD_LUT, _TERMINAL_LUT, _WALL_LUT = _code_tables()


def mdp_from_rgb(rgb: np.ndarray) -> MDP:
    """Deduce an MDP from colour maps ``(..., 3, H, W)`` in [0, 1]: nearest palette colour per cell."""
    return mdp_from_cells(rgb_to_cells(rgb))


def with_bonus(
    mdp: MDP,
    bonus: np.ndarray,
    *,
    combine: Combine = "max",
    terminal: bool = False,
    where: np.ndarray | None = None,
) -> MDP:
    """Combine a per-cell pseudo-reward with the map reward.

    ``bonus`` broadcasts against ``mdp.reward`` (e.g. ``(B, 1, H, W)`` against ``(B, K, H, W)``).
    ``combine="max"`` gives ``max(R, B)``, ``"add"`` gives ``R + B``. Only cells in ``where``
    (broadcastable bool; default: every cell) get the bonus; walls never do. With ``terminal=True``
    the cells that got a positive bonus become terminal (see the module docstring for why).
    """
    if combine not in ("max", "add"):
        raise MtrlxError(f"combine must be 'max' or 'add', got {combine!r}")
    r, t, w = mdp
    b = np.broadcast_to(np.asarray(bonus, dtype=np.float32), r.shape)
    apply = ~w if where is None else (np.broadcast_to(where, r.shape) & ~w)
    combined = np.maximum(r, b) if combine == "max" else r + b
    reward = np.where(apply, combined, r).astype(np.float32)
    term = t | (apply & (b > 0)) if terminal else t
    return MDP(reward, np.asarray(term, dtype=bool), w)


def blocked_moves(wall: np.ndarray) -> np.ndarray:
    """``(..., 4, H, W)`` bool: action ``a`` from each cell hits the border or a wall (a bump)."""
    w = np.asarray(wall, dtype=bool)
    lead, (H, W) = w.shape[:-2], w.shape[-2:]
    pad = np.ones((*lead, H + 2, W + 2), dtype=bool)  # the border blocks like a wall
    pad[..., 1:-1, 1:-1] = w
    out = np.empty((*lead, 4, H, W), dtype=bool)
    for a, (dr, dc) in enumerate(MOVES):  # 4 shifted views, not a loop over cells
        out[..., a, :, :] = pad[..., 1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W]
    return out


def _shift_views(e_pad: np.ndarray, H: int, W: int) -> list[np.ndarray]:
    """The padded entry-value array seen from each cell in the 4 move directions."""
    return [e_pad[..., 1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W] for dr, dc in MOVES]


# ----------------------------------------------------------------------------- value iteration


def _check(reward: np.ndarray, terminal: np.ndarray, wall: np.ndarray) -> tuple[np.ndarray, ...]:
    r = np.asarray(reward, dtype=np.float32)
    t = np.asarray(terminal, dtype=bool)
    w = np.asarray(wall, dtype=bool)
    if r.ndim < 2 or r.shape != t.shape or r.shape != w.shape:
        raise MtrlxError(f"reward, terminal and wall must share one shape (..., H, W); got {r.shape}, {t.shape}, {w.shape}")
    return r, t, w


def value_iteration(
    reward: np.ndarray,
    terminal: np.ndarray,
    wall: np.ndarray,
    *,
    gamma: float = GAMMA,
    iters: int = ITERS,
    bump: float = BUMP_REWARD,
    backend: Backend = "numpy",
) -> np.ndarray:
    """``iters`` synchronous Bellman sweeps from V = 0 over a batch of maps ``(..., H, W)``.

    Returns V float32 of the same shape (0 on terminal and wall cells).
    """
    r, t, w = _check(reward, terminal, wall)
    if iters < 0:
        raise MtrlxError(f"iters must be >= 0, got {iters}")
    if backend == "numpy":
        return _vi_numpy(r, t, w, gamma, iters, bump)
    if backend == "torch":
        return _vi_torch(r, t, w, gamma, iters, bump)
    raise MtrlxError(f"backend must be 'numpy' or 'torch', got {backend!r}")


def _vi_numpy(r: np.ndarray, t: np.ndarray, w: np.ndarray, gamma: float, iters: int, bump: float) -> np.ndarray:
    H, W = r.shape[-2:]
    shape = r.shape
    rf, tf, wf = r.reshape(-1, H, W), t.reshape(-1, H, W), w.reshape(-1, H, W)
    out = np.empty(rf.shape, dtype=np.float32)
    # Cache blocking: all sweeps on a block of maps that fits in L2 is ~2x faster than sweeping the
    # whole batch each time (the sweep is memory-bound). A loop over blocks, not over maps.
    step = max(1, VI_BLOCK_CELLS // (H * W))
    for i in range(0, rf.shape[0], step):
        out[i : i + step] = _vi_numpy_block(rf[i : i + step], tf[i : i + step], wf[i : i + step], gamma, iters, bump)
    return out.reshape(shape)


def _vi_numpy_block(r: np.ndarray, t: np.ndarray, w: np.ndarray, gamma: float, iters: int, bump: float) -> np.ndarray:
    n, H, W = r.shape
    Hp, Wp = H + 2, W + 2
    L = n * Hp * Wp
    g = np.float32(gamma)

    def padded(x: np.ndarray, fill: float) -> np.ndarray:
        out = np.full((n, Hp, Wp), fill, dtype=np.float32)
        out[:, 1:-1, 1:-1] = x
        return out.reshape(L)

    # The block is one flat array of padded maps, so every operation below is a single contiguous
    # pass (with (n, H, W) views numpy loops over rows of only W cells) and a move is a constant
    # offset. The padding ring is a wall: -BIG to enter, V = 0 there; maps never see each other.
    live = padded(~(t | w), 0.0)  # cells where the agent can stand (float, so no cast per sweep)
    # Entering a wall or the border is worth -BIG, so a blocked move never wins the max below; the
    # bump itself is the separate "stay" term, present only where some move is blocked.
    r_eff = padded(np.where(w, -_BIG, r), -float(_BIG))
    bump_base = padded(np.where(blocked_moves(w).any(-3), np.float32(bump), np.float32(bump) - _BIG), bump - float(_BIG))
    margin = Wp + 1  # room for the largest offset on either side; holds -BIG forever
    e = np.full(L + 2 * margin, -_BIG, dtype=np.float32)
    e_in = e[margin : margin + L]  # value of entering each cell
    views = [e[margin + dr * Wp + dc : margin + dr * Wp + dc + L] for dr, dc in MOVES.tolist()]
    V = np.zeros(L, dtype=np.float32)
    gV = np.empty(L, dtype=np.float32)
    for _ in range(iters):
        # gamma * V serves both terms: on dead cells V is 0, so gV + r_eff is r_eff there, exactly
        # what gamma * (1 - T) * V + r_eff gives (bit for bit, signed zeros included).
        np.multiply(V, g, out=gV)
        np.add(gV, r_eff, out=e_in)
        np.add(gV, bump_base, out=V)  # staying put after a bump
        for view in views:
            np.maximum(V, view, out=V)
        np.multiply(V, live, out=V)
    return V.reshape(n, Hp, Wp)[:, 1:-1, 1:-1]


def _vi_torch(r: np.ndarray, t: np.ndarray, w: np.ndarray, gamma: float, iters: int, bump: float) -> np.ndarray:
    import torch

    H, W = r.shape[-2:]
    lead = r.shape[:-2]
    n = int(np.prod(lead, dtype=np.int64)) if lead else 1
    live_np = ~(t | w)
    blocked = blocked_moves(w).reshape(n, 4, H, W)
    with torch.no_grad():
        R = torch.from_numpy(np.ascontiguousarray(r.reshape(n, H, W)))
        live = torch.from_numpy(live_np.reshape(n, H, W).astype(np.float32))
        cont = live * float(gamma)
        neg = torch.from_numpy(np.where(blocked, -_BIG, np.float32(0)))
        bump_base = torch.from_numpy(np.where(blocked.any(1), np.float32(bump), np.float32(bump) - _BIG))
        V = torch.zeros(n, H, W)
        e_pad = torch.zeros(n, H + 2, W + 2)
        e_in = e_pad[:, 1:-1, 1:-1]
        views = [e_pad[:, 1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W] for dr, dc in MOVES.tolist()]
        best = torch.empty(n, H, W)
        tmp = torch.empty(n, H, W)
        for _ in range(iters):
            torch.addcmul(R, cont, V, out=tmp)
            e_in.copy_(tmp)
            torch.add(bump_base, V, alpha=float(gamma), out=best)
            for a in range(4):
                torch.add(views[a], neg[:, a], out=tmp)
                torch.maximum(best, tmp, out=best)
            torch.mul(best, live, out=V)
        return V.numpy().reshape(r.shape)




def _q_from_v(
    V: np.ndarray, r: np.ndarray, t: np.ndarray, blocked: np.ndarray, gamma: float, bump: float
) -> np.ndarray:
    """``(..., 4, H, W)`` one-step Q from V (see the module docstring)."""
    H, W = r.shape[-2:]
    g = np.float32(gamma)
    entry = r + g * (~t) * V  # value of entering each cell (walls are blocked, so never used)
    e_pad = np.zeros((*r.shape[:-2], H + 2, W + 2), dtype=np.float32)
    e_pad[..., 1:-1, 1:-1] = entry
    moves = np.stack(_shift_views(e_pad, H, W), axis=-3)
    stay = (np.float32(bump) + g * V)[..., None, :, :]
    return np.where(blocked, stay, moves).astype(np.float32)


def q_table(
    V: np.ndarray,
    reward: np.ndarray,
    terminal: np.ndarray,
    wall: np.ndarray,
    *,
    gamma: float = GAMMA,
    bump: float = BUMP_REWARD,
) -> np.ndarray:
    """Q for every cell and action: ``(..., 4, H, W)`` from V ``(..., H, W)`` of the same maps."""
    r, t, w = _check(reward, terminal, wall)
    return _q_from_v(np.asarray(V, dtype=np.float32), r, t, blocked_moves(w), gamma, bump)


def _maps4(reward: np.ndarray, terminal: np.ndarray, wall: np.ndarray) -> tuple[np.ndarray, ...]:
    r, t, w = _check(reward, terminal, wall)
    if r.ndim == 3:
        r, t, w = r[:, None], t[:, None], w[:, None]
    if r.ndim != 4:
        raise MtrlxError(f"aggregate_q expects maps of shape (B, K, H, W), got {r.shape}")
    return r, t, w


def aggregate_q(
    reward: np.ndarray,
    terminal: np.ndarray,
    wall: np.ndarray,
    *,
    gamma: float = GAMMA,
    iters: int = ITERS,
    bump: float = BUMP_REWARD,
    backend: Backend = "numpy",
    slots: np.ndarray | None = None,
) -> np.ndarray:
    """Plan on K maps per episode and average: ``(B, K, H, W)`` maps -> Q-bar ``(B, 4, H, W)``.

    Q-bar is the mean over the K samples of each sample's Q table (value iteration per sample).
    ``(B, H, W)`` input is taken as K = 1. ``slots (B, K')`` int, if given, says that the episode's
    K' samples are the maps ``slots[b, j]`` of its K given maps (a caller that has already grouped
    repeated samples, ``distinct.distinct_per_row``, passes only the distinct ones); Q-bar is then
    the mean over the K' samples.

    Value iteration and the Q table run once per *distinct* map of the batch (``distinct``: exact
    byte equality of reward, terminal and wall); the samples of each episode then gather their
    map's table and are summed in sample order and divided by their number, the same float32
    operations in the same order as ``aggregate_q_naive`` (``Q.mean(axis=1)``), so the result is
    bit-identical.
    """
    r, t, w = _maps4(reward, terminal, wall)
    B, K, H, W = r.shape
    if slots is None:
        slots = np.broadcast_to(np.arange(K), (B, K))
    slots = np.asarray(slots, dtype=np.int64)
    if slots.ndim != 2 or slots.shape[0] != B or slots.shape[1] < 1 or slots.min() < 0 or slots.max() >= K:
        raise MtrlxError(f"slots must be (B, K') indices into the {K} maps of each of {B} episodes, got {slots.shape}")
    first, inverse = distinct(r, t, w, axes=2)
    flat = [x.reshape(B * K, H, W)[first] for x in (r, t, w)]
    V = value_iteration(*flat, gamma=gamma, iters=iters, bump=bump, backend=backend)
    q = _q_from_v(V, flat[0], flat[1], blocked_moves(flat[2]), gamma, bump)  # (U, 4, H, W)
    table = inverse.reshape(B, K)[np.arange(B)[:, None], slots]  # (B, K') rows of q
    out = q[table[:, 0]]
    for k in range(1, table.shape[1]):
        out += q[table[:, k]]
    return np.true_divide(out, table.shape[1], out=out)




def q_at(table: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Look up ``(B, 4)`` Q-values at positions ``(B, 2)`` in a ``(B, 4, H, W)`` table."""
    p = np.asarray(pos, dtype=np.int64)
    return table[np.arange(table.shape[0]), :, p[:, 0], p[:, 1]]


def q_values(
    V: np.ndarray,
    reward: np.ndarray,
    terminal: np.ndarray,
    wall: np.ndarray,
    pos: np.ndarray,
    *,
    gamma: float = GAMMA,
    bump: float = BUMP_REWARD,
) -> np.ndarray:
    """``(N, 4)`` Q-values at one position per map (maps ``(N, H, W)``, positions ``(N, 2)``)."""
    r, t, w = _check(reward, terminal, wall)
    V = np.asarray(V, dtype=np.float32)
    p = np.asarray(pos, dtype=np.int64)
    n, (H, W) = r.shape[0], r.shape[-2:]
    idx = np.arange(n)
    g = np.float32(gamma)
    tgt = p[:, None, :] + MOVES[None]  # (N, 4, 2)
    inside = (tgt[..., 0] >= 0) & (tgt[..., 0] < H) & (tgt[..., 1] >= 0) & (tgt[..., 1] < W)
    tr, tc = np.clip(tgt[..., 0], 0, H - 1), np.clip(tgt[..., 1], 0, W - 1)
    ii = idx[:, None]
    blocked = ~inside | w[ii, tr, tc]
    enter = r[ii, tr, tc] + g * (~t[ii, tr, tc]) * V[ii, tr, tc]
    stay = np.float32(bump) + g * V[idx, p[:, 0], p[:, 1]]
    return np.where(blocked, stay[:, None], enter).astype(np.float32)
