"""Exploration signals from a posterior sampler.

Everything here is batched numpy over ``(B, H, W)`` (or ``(B, K, H, W)``) maps: no Python loop over
cells or samples (the only loop, in :func:`view_dilate`, runs over the 21 offsets of the view window).

- :func:`jacobian_bonus` is the paper's ``B(s) = alpha * tanh(eps + ||dz/dx_s||)``.
- :func:`bonus_mdp` folds a bonus into a reward map as ``max(R, B)`` or ``R + B``, on the unseen
  cells only (default: a seen cell has told all it can, and an earlier prototype measured that a bonus on seen
  cells traps the agent) or on every cell (the paper's literal wording).
- :func:`sample_disagreement` and :func:`view_bonus` make ``mtrl-info``'s signal: how much the K
  sampled maps disagree at each unseen cell, paid on the cells from which that cell comes into view.

The exact posterior test double that the ``exact`` posterior uses lives in :mod:`mtrlx.models.exact`.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from mtrlx.errors import MtrlxError
from mtrlx.planning.distinct import distinct
from mtrlx.planning.valueiter import MDP, with_bonus
from mtrlx.worlds.world import PALETTE_F

BonusMode = Literal["max", "add"]
BonusCells = Literal["unseen", "all"]
BONUS_MODES: tuple[str, ...] = ("max", "add")
BONUS_CELLS: tuple[str, ...] = ("unseen", "all")
#: How a cell the sampled map draws as a goal takes the bonus (``bonus_mdp``): the formula as written, or kept.
BONUS_GOALS: tuple[str, ...] = ("bonus", "keep")
#: The paper's eps inside the tanh: keeps the bonus defined (and strictly positive) where the
#: Jacobian vanishes, small enough not to attract the agent anywhere by itself.
JACOBIAN_EPS = 1e-3


def check_bonus_options(mode: str, cells: str) -> None:
    """Raise a one-line MtrlxError for an unknown bonus mode or cell set."""
    if mode not in BONUS_MODES:
        raise MtrlxError(f"bonus mode must be one of {', '.join(BONUS_MODES)}, got {mode!r}")
    if cells not in BONUS_CELLS:
        raise MtrlxError(f"bonus cells must be one of {', '.join(BONUS_CELLS)}, got {cells!r}")


def jacobian_bonus(jacobian_norm: np.ndarray, alpha: float, eps: float = JACOBIAN_EPS) -> np.ndarray:
    """``alpha * tanh(eps + ||dz/dx_s||)`` elementwise; tanh bounds the bonus by ``alpha``."""
    return (alpha * np.tanh(eps + np.asarray(jacobian_norm, dtype=np.float64))).astype(np.float32)


def bonus_mdp(mdp: MDP, bonus: np.ndarray, seen: np.ndarray, *, mode: str = "max", cells: str = "unseen",
              goals: str = "bonus") -> MDP:
    """Fold a per-cell bonus into a batch of maps (``mdp`` arrays ``(..., H, W)``).

    ``mode="max"``: ``max(R, B)`` (the paper's default: a cell that already pays well is not paid
    more); ``mode="add"``: ``R + B``. ``cells="unseen"`` leaves seen cells at their own reward
    (default; an earlier prototype measured that a bonus on seen cells traps the agent on the seen marker);
    ``cells="all"`` applies it everywhere, as the paper literally writes. ``bonus`` and ``seen``
    broadcast against the maps (e.g. ``(B, 1, H, W)`` against ``(B, K, H, W)``). Walls never get a
    bonus and the terminal flags are kept (a bonus cell stays collectable, as in the paper).

    ``goals`` is how a cell the *sampled map* draws as a goal (terminal) is treated. ``"bonus"``
    (default, the paper's formula as written: ``R_s = max(R_s(x), B(s))`` on every cell) pays an
    unseen cell drawn red ``max(-1, B) = B > 0`` and keeps it terminal, so a plan no longer avoids
    a predicted red goal; ``"keep"`` leaves the sampled goals' own rewards untouched and pays the
    bonus on the other cells only. README "Differences from the paper, and why" gives the
    measured effect of each.
    """
    check_bonus_options(mode, cells)
    if goals not in BONUS_GOALS:
        raise MtrlxError(f"bonus goals must be one of {', '.join(BONUS_GOALS)}, got {goals!r}")
    where = None if cells == "all" else ~np.asarray(seen, dtype=bool)
    if goals == "keep":
        where = ~mdp.terminal if where is None else (where & ~mdp.terminal)
    return with_bonus(mdp, bonus, combine=mode, where=where)  # type: ignore[arg-type]


def sample_disagreement(codes: np.ndarray, n_codes: int = 9) -> np.ndarray:
    """``(B, K, H, W)`` cell codes of K sampled maps -> ``(B, H, W)`` fraction off the majority code.

    0 where every sample agrees, up to ``1 - 1/min(K, n_codes)``; a cheap proxy of the information
    that looking at the cell would give (it is nonzero exactly where the samples name different maps).
    """
    c = np.asarray(codes, dtype=np.int64)
    K = c.shape[1]
    counts = (c[..., None] == np.arange(n_codes)).sum(axis=1)  # (B, H, W, n_codes)
    return (1.0 - counts.max(axis=-1) / K).astype(np.float32)


def view_dilate(values: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """``out[..., p] = max over view offsets o of values[..., p + o]`` (outside the grid counts as 0).

    With ``values >= 0`` this is the most a cell's view window would reveal: the cells from which a
    valuable unseen cell comes into view. Symmetric windows make "p sees q" and "q sees p" the same.
    """
    v = np.asarray(values, dtype=np.float32)
    H, W = v.shape[-2:]
    r = int(np.abs(offsets).max()) if len(offsets) else 0
    pad = np.zeros(v.shape[:-2] + (H + 2 * r, W + 2 * r), dtype=np.float32)
    pad[..., r : r + H, r : r + W] = v
    out = np.zeros_like(v)
    for dr, dc in np.asarray(offsets, dtype=np.int64):
        np.maximum(out, pad[..., r + dr : r + dr + H, r + dc : r + dc + W], out=out)
    return out


def view_bonus(disagreement: np.ndarray, seen: np.ndarray, offsets: np.ndarray, alpha: float) -> np.ndarray:
    """``alpha *`` the largest disagreement over the still unseen cells each cell's window would show."""
    d = np.where(np.asarray(seen, dtype=bool), 0.0, disagreement).astype(np.float32)
    return (alpha * view_dilate(d, offsets)).astype(np.float32)


def overlay_seen(samples: np.ndarray, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """Keep the observed colour of every seen cell in every sample (README 'Differences from the paper'): ``(B, K, 3, H, W)``."""
    seen = np.asarray(masks, dtype=bool)[:, None, None, :, :]
    return np.where(seen, np.asarray(images, dtype=np.float32)[:, None], samples).astype(np.float32, copy=False)


def maps_to_cells(maps: np.ndarray, chunk: int = 1 << 14) -> np.ndarray:
    """Nearest palette colour of every cell of ``(..., 3, H, W)`` maps -> int8 codes ``(..., H, W)``.

    Same answer as :func:`mtrlx.worlds.cells.rgb_to_cells` (ties aside) but through ``|x|^2 - 2 x.p + |p|^2``
    in cache-sized chunks of cells (measured ~6x faster than one big broadcast, which would need
    ~0.4 GB for 500 episodes x 10 samples).
    """
    m = np.asarray(maps, dtype=np.float32)
    if m.ndim > 4:  # (B, K, 3, H, W) posterior samples repeat: convert each distinct map once
        first, inverse = distinct(m, axes=m.ndim - 3)
        if first.size < inverse.size:
            codes = maps_to_cells(m.reshape(-1, *m.shape[-3:])[first], chunk)
            return codes[inverse].reshape(m.shape[:-3] + m.shape[-2:])
    x = np.moveaxis(m, -3, -1)
    lead = x.shape[:-1]
    flat = x.reshape(-1, 3)
    out = np.empty(flat.shape[0], dtype=np.int8)
    p = PALETTE_F.astype(np.float32)  # (9, 3)
    pn = (p**2).sum(1)
    for i in range(0, flat.shape[0], chunk):  # a loop over memory chunks, not cells
        f = flat[i : i + chunk]
        out[i : i + chunk] = (pn[None, :] - 2.0 * (f @ p.T)).argmin(axis=1)
    return out.reshape(lead)


# ----------------------------------------------------------------------------- test double


__all__ = [
    "BONUS_CELLS",
    "BONUS_GOALS",
    "BONUS_MODES",
    "JACOBIAN_EPS",
    "check_bonus_options",
    "bonus_mdp",
    "jacobian_bonus",
    "maps_to_cells",
    "overlay_seen",
    "sample_disagreement",
    "view_bonus",
    "view_dilate",
]
