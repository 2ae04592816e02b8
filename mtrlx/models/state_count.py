"""How many hidden states the data need, found from the data alone (never from the variant files).

A sample of the task family is a partial view of one whole map. On the *variable* cells (seen in
different colours across samples, ``state_maps.variable_cells``) the collected views are exact: a
cell seen is seen in its true colour. So ``S`` whole-map templates explain the data exactly when
every informative sample agrees, on every variable cell it saw, with at least one template, and
the number of maps in the family is the fewest templates that do (``count_states``).

For ``S = 1, 2, ...`` the templates are fitted by the classification EM of ``state_maps`` from
three starts, the best kept (fewest contradicted samples): laid down greedily by the most
informative samples (``_greedy_templates``); *split*, the ``S - 1`` fit plus one template laid
down by the samples it contradicts (kept as it is where the EM from it lands worse, so that the
contradicted count never rises with ``S``); and *re-seeded*, the ``S`` fit with its least used template
replaced by one laid down by the contradicted samples (the EM's local optima: measured on 28 x 28
with 16 variants, the greedy start alone left 48 samples contradicted at 16 templates and 2 at 17).
The count stops at the first ``S`` that explains every sample, when two more templates explained
no more than the noise allowance below, or at ``max_states``.

``S`` is the smallest count whose contradicted samples are within ``noise_share`` (1%) of the
informative samples of the best count tried: an EM that cannot place a handful of samples (a few
the search never fits) must not buy a state for them, while two real variants merged contradict
every sample that saw where they differ (at 112 x 112 and 16 variants still >= 2% of the samples:
measured). This is model selection by the data's own misfit, the noise-free limit of a likelihood
test; a likelihood per cell with BIC was not used because its penalty counts every goal cell as a
parameter (thousands at 112 x 112), which would merge real variants.

Where the count so picked leaves samples contradicted, the conflict graph decides
(``mtrlx.models.conflicts``): a clique of samples that disagree pairwise proves that no count below
its size explains the data, so the allowance may not pick one (measured: ``code8-skew``'s 0.05 map,
18-19 samples, had been taken for noise), and a colouring's templates, which explain every sample,
stand at their count where the EM did worse (``code16``: the EM left 67 samples contradicted at 14
templates and the count took 12; the colouring's 16 explain all, and the clique proves 16). Where
the pick explains every sample the graph is not built, and the count is what the EM found.

A family of many maps is counted by the graph alone. The EM search fits every count from 1, up to
four fits a count, and one fit of 56 templates to 3,000 samples took 28 s (a 64-layout family's
count ran past 72 minutes, and its EM at 56 templates still left 1,115 samples contradicted). So
the graph is built first wherever there are ``PROVEN_FIRST`` (24) informative samples or more, and
where its clique proves at least ``PROVEN_FIRST`` maps the colouring's templates stand (they explain
every sample; the clique says how far above the fewest they can be) without the EM (``start``
"colouring"). Below that proof the search runs as above: the registered worlds (at most 16 maps)
are counted as they were.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mtrlx.data.collect import Dataset
from mtrlx.limits import max_variants
from mtrlx.models.conflicts import exact_bounds
from mtrlx.models.state_maps import (
    _classification_em,
    _greedy_templates,
    _mixing_weights,
    _observed_cells,
    informative_cells,
)
from mtrlx.worlds.world import EMPTY, PALETTE_F

#: Contradicted samples tolerated, as a share of the informative ones (see the module docstring).
NOISE_SHARE = 0.01
#: Re-seed moves tried per count while samples stay contradicted.
RESEEDS = 3
#: Where a clique proves at least this many maps, the conflict graph's colouring is the count (see
#: the module docstring: the EM search's cost grows with every count it fits on the way there).
PROVEN_FIRST = 24


@dataclass
class StateCount:
    """``n_states`` found, the fitted templates ``maps (n_states, H, W)`` (palette codes on the
    variable cells, -1 elsewhere), which start won (``start``: "greedy", "split" or "reseed") and,
    per count tried, the samples left contradicted."""

    n_states: int
    maps: np.ndarray
    assign: np.ndarray  # (n,) the template each informative sample agrees with most
    weights: np.ndarray  # (n_states,) maximum-likelihood mixing weights of the templates
    start: str = "greedy"
    contradicted: list[int] = field(default_factory=list)
    informative: int = 0
    unconfirmed: list[int] = field(default_factory=list)  # per template: see ``unconfirmed_cells``
    lower_bound: int = 1  # a clique of conflicting samples (``conflicts``), where it was consulted

    def summary(self) -> dict[str, object]:
        return {"states_found": self.n_states, "start": self.start, "contradicted_by_count": self.contradicted,
                "informative": self.informative, "noise_share": NOISE_SHARE,
                "unconfirmed_cells": self.unconfirmed, "lower_bound": self.lower_bound}


def unconfirmed_cells(o: np.ndarray, s: np.ndarray, templates: np.ndarray, mism: np.ndarray | None = None) -> list[int]:
    """Per template, its *decisive* cells (where it differs from another template) that no sample
    confirms: none of the samples that fit this template and no other saw the cell. There the
    template, and the model state made from it, is a guess: a sample that saw the marker but not
    the good goal (or the reverse) fits several templates and tells the pair apart for none.

    ``o``, ``s``: ``(n, 1, K)`` the informative samples' codes and seen flags on the ``K`` variable
    cells; ``templates``: ``(S, 1, K)``; ``mism``: ``(n, S)`` each sample's mismatches per template,
    where the caller has them (computed here otherwise). Measured on the scale grid (28 / 56 / 112 x 2-16 variants,
    marker behind; ``benchmarks/thin_data.py``): zero on every model up to 8 variants at 28 x 28, up
    to 4 at 56 x 56 and at 2 at 112 x 112, and on every registered world; above zero on every
    16-variant model, wrong or right, and on every 56 x 8, 112 x 4 and 112 x 8 one: where the random
    data are thin, which takes in every wrong model there but not only those.
    """
    if mism is None:
        mism = ((o[:, None] != templates[None]) & s[:, None]).sum((2, 3))
    fits = mism == 0  # (n, S)
    alone = fits.sum(1) == 1
    seen = s[:, 0]
    T = templates[:, 0]
    out = []
    for k in range(T.shape[0]):
        decisive = (np.delete(T, k, axis=0) != T[k]).any(0)
        confirmed = seen[alone & fits[:, k]].any(0)
        out.append(int((decisive & ~confirmed).sum()))
    return out


def _unfitted(o: np.ndarray, s: np.ndarray, maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``maps`` as they are (an unknown cell EMPTY) and each sample's mismatch count per map; as the
    split's candidate, the start before the EM moves it, so that a template added never leaves
    more samples contradicted."""
    maps = np.where(maps < 0, EMPTY, maps)
    return maps, ((o[:, None] != maps[None]) & s[:, None]).sum((2, 3))


def _fit(o: np.ndarray, s: np.ndarray, v: np.ndarray, maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Classification EM from ``maps`` (an unknown template cell: any colour, the EM fills it),
    scored as ``_unfitted`` scores."""
    maps, _, _, _ = _classification_em(o, s, np.where(maps < 0, EMPTY, maps), v, PALETTE_F.shape[0], 100)
    return _unfitted(o, s, maps)


def _n_bad(fit: tuple[np.ndarray, np.ndarray]) -> int:
    """Samples that no map of ``fit`` explains."""
    return int((fit[1].min(1) > 0).sum())


def _seed_from(o: np.ndarray, s: np.ndarray, v: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """One template laid down by the contradicted samples ``bad``, most informative first."""
    return _greedy_templates(o[bad], s[bad], v, 1)


def count_states(ds: Dataset, info: np.ndarray, *, max_states: int | None = None) -> StateCount:
    """Find how many whole maps the informative samples (``info``) of ``ds`` need; see the module
    docstring. Works on the variable cells only (``(n, 1, K)`` views), so its cost does not grow
    with the empty cells of a large grid."""
    most = max_states if max_states is not None else max_variants()
    rows = np.flatnonzero(info)
    obs, seen = _observed_cells(ds, rows)
    var = informative_cells(ds)
    o, s = obs[:, var][:, None], seen[:, var][:, None]
    v = np.ones((1, int(var.sum())), dtype=bool)
    bounds = exact_bounds(o[:, 0], s[:, 0]) if rows.size >= PROVEN_FIRST else None
    if bounds is not None and bounds[0] >= PROVEN_FIRST and len(bounds[1]) <= most:
        return _counted(o, s, var, bounds[1][:, None], "colouring", rows.size, bounds[0])
    fits: list[tuple[np.ndarray, int, str]] = []
    prev: tuple[np.ndarray, np.ndarray] | None = None
    for S in range(1, most + 1):
        best = _fit(o, s, v, _greedy_templates(o, s, v, S))
        nbad = _n_bad(best)
        start = "greedy"
        if prev is not None and (prev[1].min(1) > 0).any():
            grown = np.concatenate([prev[0], _seed_from(o, s, v, prev[1].min(1) > 0)])
            # The EM from the grown set can land worse than the grown set itself (measured: 56 x 56,
            # 16 variants, marker on the way: 1,361 contradicted at 4 templates, 1,386 at 5, and the
            # count stopped at 4 where the 16 variant maps explain every sample); keeping the better
            # of the two makes the contradicted count fall with every template added.
            for cand in (_fit(o, s, v, grown), _unfitted(o, s, grown)):
                if _n_bad(cand) < nbad:
                    best, nbad, start = cand, _n_bad(cand), "split"
        for _ in range(RESEEDS if S > 1 else 0):
            if nbad == 0:
                break
            # Replace the least used template by one laid down by the samples left contradicted.
            use = np.bincount(best[1].argmin(1), minlength=S)
            keep = np.delete(best[0], int(use.argmin()), axis=0)
            cand = _fit(o, s, v, np.concatenate([keep, _seed_from(o, s, v, best[1].min(1) > 0)]))
            cbad = _n_bad(cand)
            if cbad >= nbad:
                break
            best, nbad, start = cand, cbad, "reseed"
        fits.append((best[0], nbad, start))
        prev = best
        # Done when every sample is explained, or when two more templates bought no more than the
        # noise allowance (a sample no count explains must not run the search to max_states).
        if nbad == 0 or (S >= 3 and nbad > fits[-3][1] - NOISE_SHARE * rows.size):
            break
    counts = [b for _, b, _ in fits]
    floor = min(counts) + NOISE_SHARE * rows.size
    pick = next(i for i, b in enumerate(counts) if b <= floor)
    lower = 1
    if counts[pick] > 0:
        # The pick leaves samples contradicted: a search's failure or real maps taken for noise? The
        # conflict graph answers exactly (``conflicts``): no count below its clique explains the
        # data, and its colouring's templates explain every sample.
        lower, colour = bounds if bounds is not None else exact_bounds(o[:, 0], s[:, 0])  # built once
        C = len(colour)
        if C <= most:
            grown = colour[:, None]
            cand = min((_fit(o, s, v, grown), _unfitted(o, s, grown)), key=_n_bad)
            while len(fits) < C:
                fits.append((fits[-1][0], -1, "not tried"))  # a count the search did not reach
            if not 0 <= fits[C - 1][1] <= _n_bad(cand):
                fits[C - 1] = (cand[0], _n_bad(cand), "colouring")
            fits = fits[:C]
        counts = [b for _, b, _ in fits]
        floor = min(b for b in counts if b >= 0) + NOISE_SHARE * rows.size
        first = min(lower, len(counts)) - 1
        tried = [i for i, b in enumerate(counts) if b >= 0 and i >= first]
        pick = next((i for i in tried if counts[i] <= floor), min(tried, key=lambda i: counts[i]))
    return _counted(o, s, var, fits[pick][0], fits[pick][2], rows.size, lower, counts)


def _counted(o: np.ndarray, s: np.ndarray, var: np.ndarray, templates: np.ndarray, start: str, informative: int,
             lower: int, counts: list[int] | None = None) -> StateCount:
    """The ``StateCount`` of ``templates (S, 1, K)`` on the variable cells ``var``."""
    templates = np.where(templates < 0, EMPTY, templates)
    maps = np.full((len(templates), *var.shape), -1, dtype=np.int64)
    maps[:, var] = templates[:, 0]
    mism = ((o[:, None] != templates[None]) & s[:, None]).sum((2, 3))
    if counts is None:  # the colouring alone: every sample explained at its count
        counts = [-1] * (len(templates) - 1) + [int((mism.min(1) > 0).sum())]
    return StateCount(n_states=len(templates), maps=maps, assign=mism.argmin(1), weights=_mixing_weights(mism),
                      start=start, contradicted=counts, informative=int(informative),
                      unconfirmed=unconfirmed_cells(o, s, templates, mism), lower_bound=lower)


def prior_of_states(found: StateCount, state: np.ndarray, n_states: int) -> np.ndarray:
    """``(n_states,)`` the templates' mixing weights carried to the RBM's states: template ``t`` goes to
    the state its samples' codes fall in most (``state``: each informative sample's most probable
    RBM state), one template per state (``state_maps._match``; spare states get 0).

    Why not the RBM's own state frequencies: a CD fit that puts two variants' codes in one state
    (BW-H seed 1 at 1000 episodes: 0.85 / 0.15 for two equal variants) would make the calibrated
    blank window as skewed as the fit; the templates' weights come from the cells the samples saw."""
    from mtrlx.models.state_maps import _match

    T = min(found.n_states, n_states)
    score = np.zeros((n_states, n_states))
    np.add.at(score, (found.assign, state), 1.0)
    state_of = _match(score)
    pi = np.zeros(n_states)
    np.add.at(pi, state_of[:T], found.weights[:T])
    return pi / pi.sum()


__all__ = ["NOISE_SHARE", "StateCount", "count_states", "prior_of_states", "unconfirmed_cells"]
