"""The look-first upper bound of the approximate belief search: walk to a view that decides, then act.

Anchor: the pessimistic bound of AEMS (Ross and Chaib-draa 2007) and BRTDP (McMahan, Likhachev and
Gordon 2005): the value of one concrete policy, kept beside the admissible (optimistic) bound, so
that the search can (a) act on what a policy is known to achieve rather than on what the optimistic
bound hopes, (b) end a trial whose path already costs more than that known policy, and (c) skip the
search where the two bounds meet. The policy here is the information-gathering one the paper's
exploration idea stands for: walk, through cells that are open in every member hypothesis (so no
member can end the walk on a goal or bump against a wall it does not know), to the cheapest cell
whose view alone decides the belief (``BeliefModel.deciding``), then follow the decided class's
full-information policy. Its value at ``p`` is the cheapest ``path cost (p, c) + sum_u w_u J_u(c)``
over the deciding cells ``c``: one multi-source Dijkstra over the open cells. A step costs ``kappa =
(1 + epsilon / 2) / (1 - epsilon)`` (the noise moves the agent one cell on toward the target with
net probability ``1 - epsilon``, and its sideways pushes, ``epsilon / 2`` a step, each cost a step
back where the path has no slack: the straight line's price, which a diagonal path beats) plus, for a cell beside a goal of any member, the noise's ``epsilon / 4``
chance per such goal of being pushed into it at ``red_cost`` (without that price the walk hugged red
goals: 5 of 200 episodes ended in one on a 28 x 28 four-variant world), and the same chance per
wall or border beside it of a bump that wastes a step. So the value is the
policy's expected steps up to what walls do to the noise. A belief with no deciding cell in reach
has no such policy: ``red_cost``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from mtrlx.worlds.world import BLUE, RED, WALL

if TYPE_CHECKING:
    from mtrlx.planning.belief.model import BeliefModel


def _beside(mask: np.ndarray, *, border: bool) -> np.ndarray:
    """``(H, W) int``: how many of each cell's 4 neighbours are in ``mask`` (the border counted as
    ``border``)."""
    pad = np.pad(mask, 1, constant_values=border).astype(int)
    return pad[:-2, 1:-1] + pad[2:, 1:-1] + pad[1:-1, :-2] + pad[1:-1, 2:]


def look_first_values(model: BeliefModel, sub: int, bound: np.ndarray) -> np.ndarray:
    """``(H * W,)`` float32: the look-first policy's expected steps from every cell for belief ``sub``.

    ``model`` is a :class:`~mtrlx.planning.belief.model.BeliefModel`; ``bound (H * W,)`` the belief's
    full-information values (``sum_u w_u J_u``), exact once it is decided."""
    H, W = model.shape
    cap = model.red_cost
    c = model.cells[model.members(np.array([sub]))[0]]
    open_ = ((c != WALL) & (c != RED) & (c != BLUE)).all(axis=0).reshape(-1)  # open in every member
    src = np.flatnonzero(model.deciding(sub) & open_ & (bound < cap))
    out = np.full(H * W, cap, dtype=np.float32)
    if not src.size:
        return out
    eps = model.epsilon
    kappa = (1.0 + eps / 2.0) / max(1.0 - eps, 1e-6)
    idx = np.arange(H * W).reshape(H, W)
    ok = open_.reshape(H, W)
    # a step onto a cell beside a goal (of any member) risks the noise's eps / 4 push into it, and
    # beside a wall (of any member) or the border, a bump that wastes a step
    beside = _beside(((c == RED) | (c == BLUE)).any(axis=0), border=False)
    bumps = _beside((c == WALL).any(axis=0), border=True)
    risk = (eps / 4.0 * (cap * beside + kappa * bumps)).reshape(-1)
    a = np.concatenate([idx[:, :-1][ok[:, :-1] & ok[:, 1:]], idx[:-1, :][ok[:-1, :] & ok[1:, :]]])
    b = np.concatenate([idx[:, 1:][ok[:, :-1] & ok[:, 1:]], idx[1:, :][ok[:-1, :] & ok[1:, :]]])
    n = H * W
    # node n is a super-source; its edge to each deciding cell carries what acting from there costs
    rows = np.concatenate([a, b, np.full(src.size, n)])
    cols = np.concatenate([b, a, src])
    wts = np.concatenate([kappa + risk[b], kappa + risk[a], bound[src] + 1e-9])
    g = sp.csr_matrix((wts, (rows, cols)), shape=(n + 1, n + 1))
    d = dijkstra(g, directed=True, indices=n)[:n]
    return np.minimum(np.where(np.isfinite(d), d, cap), cap).astype(np.float32)


__all__ = ["look_first_values"]
