"""The hypotheses of ``mtrl-bayes``'s re-draw: what it plans over once the view has contradicted every
state of its model (``mtrlx.agents.mtrl_bayes``, fallback step 1).

Two ways to build them (option ``redraw``):

- ``product`` (the default): walls and objects apart. A map's *objects* are its coloured cells (goals
  and markers), its *walls* the rest. The objects come from the model's states: each state's objects,
  weighted by its prior times ``cell_noise`` per seen cell they get wrong (a seen cell of another colour,
  or a seen open or wall cell where the state has an object), merged. The walls are the seen walls and
  bumps, plus, on unseen cells, (a) the walls *every* state draws (what the model is sure of: the whole
  layout where the states share one, nothing on a family of layouts) and (b) each particle's walls
  (``conditional_cells``: maps the VAE draws given the seen map). Each wall map is crossed with every
  object set: the ``redraw_max // 2`` likeliest object sets (all of them where there are fewer) and
  ``redraw_max // n_objects`` wall maps (the sure map first, then the particles; the sure map alone
  without particles), weight half the sure map's and half the particles', times the objects' weight.
- ``overlay`` (before 2026-12-24): every state overlaid with the seen map (``overlay_seen``), its own
  walls on the unseen cells, plus the particles overlaid the same way; weights as above but over whole
  maps; the ``redraw_max`` most likely kept.

Why the product. On a layout no training map shows, an overlaid state keeps its training layout's
walls where nothing is seen yet, and one state (the one whose walls happen to match the seen ones best)
takes nearly all the weight, with its goal colouring: the agent walked to the goal that state named,
around walls that are not there. Measured on held-out layouts (``benchmarks/layouts.py``, 24-layout
family, model seeds 11-13, 100 episodes each), ``overlay`` walked x1.02, x1.12 and x1.20 ``bayes``,
``product`` x1.03, x1.02 and x1.02. Where the states share one layout (every registered world) the sure
walls are that layout and the product is the overlay, apart from the particles' walls.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import ndimage

from mtrlx.planning.belief import merge_duplicates
from mtrlx.worlds.cells import EMPTY, RED, WALL

#: Smallest weight a re-drawn hypothesis keeps, relative to the most likely one.
MIN_REDRAWN_WEIGHT = 1e-9
REDRAWS = ("product", "overlay")


def overlay_seen(cells: np.ndarray, codes: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """``(S, H, W)`` hypotheses ``cells`` with the seen map ``codes (H, W)`` (where ``seen``) laid over
    them; a hypothesis region of one colour (>= ``RED``: a goal or a marker) that a seen cell shows in
    another colour is repainted in the seen colour throughout (the one most seen there, on a tie)."""
    drawn = np.array(cells, dtype=np.int64, copy=True)
    coloured = seen & (codes >= RED)
    for s in range(len(drawn)):
        hyp = cells[s]
        clash = coloured & (hyp >= RED) & (hyp != codes)
        for colour in np.unique(hyp[clash]).tolist():
            lab, _ = ndimage.label(hyp == colour)  # 4-connected
            for comp in np.unique(lab[clash & (hyp == colour)]).tolist():
                region = lab == comp
                shown = codes[region & coloured]
                vals, counts = np.unique(shown[shown != colour], return_counts=True)
                drawn[s][region] = int(vals[counts.argmax()])
    return np.where(seen[None], codes[None], drawn)


def _relative(logw: np.ndarray) -> np.ndarray:
    return np.maximum(np.exp(logw - logw.max()), MIN_REDRAWN_WEIGHT)


def overlay_hypotheses(cells: np.ndarray, prior: np.ndarray, codes: np.ndarray, seen: np.ndarray,
                       particles: np.ndarray | None, *, cell_noise: float, most: int) -> tuple[np.ndarray, np.ndarray]:
    """``redraw=overlay``: ``(maps, weights)``, every state and particle (the caller keeps the ``most``
    likeliest; module docstring)."""
    wrong = ((cells != codes[None]) & seen[None]).sum(axis=(1, 2))
    w = _relative(np.log(np.maximum(prior, 1e-300)) + wrong * np.log(cell_noise))
    drawn = overlay_seen(cells, codes, seen)
    if particles is not None and len(particles):
        drawn = np.concatenate([drawn, overlay_seen(particles, codes, seen)])
        w = np.concatenate([w, np.full(len(particles), w.max() / len(particles))])
    return drawn, w


def product_hypotheses(cells: np.ndarray, prior: np.ndarray, codes: np.ndarray, seen: np.ndarray,
                       particles: np.ndarray | None, *, cell_noise: float, most: int) -> tuple[np.ndarray, np.ndarray]:
    """``redraw=product``: ``(maps, weights)``, at most ``most`` (module docstring)."""
    obj = np.where(cells >= RED, cells, EMPTY)
    wrong = seen[None] & ((obj >= RED) | (codes >= RED)[None]) & (obj != codes[None])
    wo = _relative(np.log(np.maximum(prior, 1e-300)) + wrong.sum(axis=(1, 2)) * np.log(cell_noise))
    obj, wo, _ = merge_duplicates(obj, wo)
    drawn = particles is not None and len(particles) > 0
    # room for a particle's walls beside the sure map: at most half the set goes to object sets
    order = np.argsort(-wo, kind="stable")[: max(1, most // 2) if drawn else most]
    sure = (cells == WALL).all(axis=0)
    walls = [sure]
    ww = [0.5 if drawn else 1.0]
    if drawn:
        walls += list(particles == WALL)
        ww += [0.5 / len(particles)] * len(particles)
    walls_a = np.where(seen[None], (codes == WALL)[None], np.stack(walls))
    wm, wa, _ = merge_duplicates(walls_a.astype(np.int64), np.array(ww))
    pick = np.sort(np.argsort(-wa, kind="stable")[: max(1, most // len(order))])  # the sure map first
    maps = [np.where(obj[s] >= RED, obj[s], np.where(wm[j] > 0, WALL, EMPTY)) for j in pick for s in order]
    weights = np.array([wa[j] * wo[s] for j in pick for s in order])
    return overlay_seen(np.stack(maps), codes, seen), weights


def redraw_hypotheses(kind: str, cells: np.ndarray, prior: np.ndarray, codes: np.ndarray, seen: np.ndarray,
                      particles: np.ndarray | None, **kw: Any) -> tuple[np.ndarray, np.ndarray]:
    """The re-draw's ``(maps (n, H, W), weights (n,))`` of kind ``kind`` (``REDRAWS``): the model's
    states ``cells``/``prior``, the seen map ``codes``/``seen`` (bumps included), and the particles
    (``None`` or ``(k, H, W)``)."""
    build = product_hypotheses if kind == "product" else overlay_hypotheses
    return build(cells, prior, codes, seen, particles, **kw)


__all__ = ["MIN_REDRAWN_WEIGHT", "REDRAWS", "overlay_hypotheses", "overlay_seen", "product_hypotheses",
           "redraw_hypotheses"]
