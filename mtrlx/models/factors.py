"""Compositional hypotheses: the model's decoded state maps split into independent factors, and
every combination of the factors' values assembled, seen together in the data or not.

Why: the likelihood posterior's hypotheses are the decoded maps of the hidden states the data
showed, so a combination of factors that no training sample showed (a variant held out by
``world.toml`` ``test``) has no hypothesis at all, and every agent on it falls back. The paper's
binary RBM could in principle represent it: its ``2^n`` hidden states have latent means
``b + W h``, additive in the units, so each unit adds its own part and unseen combinations of
units exist. This module makes that combination explicit, in cell space, from the state maps
alone (never the variant files):

1. **Support.** The states the data use: prior >= ``SUPPORT`` (the fitted mixing weights put a
   state no sample chose at the ``1e-6`` floor; one sample in 10,000 is above this); identical maps
   merged.
2. **Cell groups.** The variable cells (where supported maps differ), grouped by the partition of
   the states their values induce: cells whose values are functions of each other across the
   states (a goal's nine cells, the marker's site) form one group.
3. **Candidate factors.** Binary partitions of the states read off the groups: a two-valued group
   is one; a group of m > 2 values gives each value against the rest (the marker's site cells show
   green / yellow / empty: "empty" against the rest is the marker's *site*, the colours come from
   the goals).
4. **Factors.** The fewest candidates that (a) tell every supported state apart and (b) vary
   independently: every pair of factors shows all four value pairs among the states (the
   product-structure test; a pair of factors always seen together is one factor as far as the data
   can say). Among sets of that size, the one whose groups depend on the fewest factors in total
   (each group's *parents*: the smallest set of factors its value is a function of).
5. **Hypotheses.** Every combination ``c`` of factor values whose every group can be drawn: for
   each group, some supported state agrees with ``c`` on the group's parents (so a group that
   depends on two factors needs that pair of values seen together: the pairwise coverage that
   ``worlds generate --factors`` keeps). Its map takes each group's cells from such a state.
   The combinations the data showed come out as the state maps themselves.
6. **Prior.** The product of the factors' marginals under the states' prior, ``p(c) = prod_k
   q_k^c_k (1 - q_k)^(1 - c_k)``, ``q_k`` = the prior mass of the states with factor k on:
   independent factors, each as often as the data showed it, so a combination the data are silent
   on gets the mass its parts have, never zero.
7. **A wrong state does not veto the structure.** Where no product structure explains every
   supported state and there are at least 6 of them with some pair of candidates seen varying
   independently, up to 2 states are set aside: the set drawing the most combinations (then the
   fewest parents in total, then the fewest set aside) wins, and the states set aside stay
   hypotheses of their own with their own prior share, as far as the planners' limit
   (``MTRLX_MAX_VARIANTS`` hypotheses) leaves room; a product of more combinations than that is
   not formed. Measured on a 16-variant family (model seed
   11 of ``gen-k4``): two of the model's 13 states were chimeras, each drawing the wall segment of
   one side from another variant (those cells are seen together in few samples); with them every
   product failed and every held-out episode fell back; set aside, the 16 variants' maps are all
   among the 18 hypotheses, cell for cell.

When the rule adds nothing (one factor, as on BW-E / BW-H; all combinations seen; no product
structure) the hypotheses are returned unchanged, the same arrays: the reproduction's agents plan
on exactly what they did before. numpy only.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

#: Prior below which a state counts as unused by the data (``_mixing_weights`` floors them at 1e-6).
SUPPORT = 1e-4
#: Step 7: at most this many states set aside as outliers, tried only with at least this many states.
MAX_OUTLIERS = 2
MIN_FOR_OUTLIERS = 6
#: Most factors searched for (2^6 = 64 combinations), and most candidate sets tried.
MAX_FACTORS = 6
MAX_SUBSETS = 50_000
#: Most nodes of the clique search visited per factor count: the candidate sets bound what is tried,
#: this bounds the search for them (a 56-layout family, whose candidates are every wall cell's
#: partition of the states, searched for 6-cliques for over ten minutes before it was bounded).
MAX_VISITS = 500_000
#: Most (candidate set, cell group) pairs scored by ``_parents`` in all: the registered and generated
#: compositional worlds score at most 40; a 56-layout family's sets told its states apart by the
#: thousand, each scored over hundreds of wall-cell groups.
MAX_SCORED = 2_000


@dataclass(frozen=True)
class Factoring:
    """What ``factor_states`` found: ``factors (S, K) bool`` over the supported states ``support``
    (indices into the input), each group's cells ``groups (G, H, W) bool`` and ``parents`` (factor
    indices per group). ``reason`` says why nothing was added, when so."""

    support: np.ndarray
    factors: np.ndarray
    groups: np.ndarray
    parents: tuple[tuple[int, ...], ...]
    reason: str = ""
    #: States (indices into the input) set aside by step 7, kept as hypotheses of their own.
    outliers: tuple[int, ...] = ()
    #: Pairs of candidate factors seen varying independently (0: no sign of a product structure).
    independent_pairs: int = 0

    @property
    def n_factors(self) -> int:
        return int(self.factors.shape[1])


def _canonical(col: np.ndarray) -> tuple[int, ...]:
    """A column's values relabelled by first occurrence: equal for columns that induce one partition."""
    _, first, inv = np.unique(col, return_index=True, return_inverse=True)
    order = np.argsort(np.argsort(first))
    return tuple(order[inv].tolist())


def _function_of(labels: np.ndarray, keys: np.ndarray) -> bool:
    """Whether ``labels (S,)`` is a function of the rows of ``keys (S, k)``."""
    if keys.shape[1] == 0:
        return bool((labels == labels[0]).all())
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    for g in np.unique(inv):
        if len(np.unique(labels[inv == g])) > 1:
            return False
    return True


def _parents(labels: np.ndarray, F: np.ndarray) -> tuple[int, ...]:
    """The smallest set of factor columns of ``F`` that ``labels`` is a function of (first found)."""
    K = F.shape[1]
    for r in range(K + 1):
        for sub in itertools.combinations(range(K), r):
            if _function_of(labels, F[:, list(sub)]):
                return sub
    return tuple(range(K))


def _cliques(adj: np.ndarray, k: int, chosen: tuple[int, ...] = (), start: int = 0,
             budget: list[int] | None = None):  # type: ignore[no-untyped-def]
    """Every ``k``-subset (increasing) of the nodes of ``adj`` that is a clique, in order, until
    ``MAX_VISITS`` nodes of the search were visited."""
    budget = [MAX_VISITS] if budget is None else budget
    if len(chosen) == k:
        yield chosen
        return
    for i in range(start, len(adj)):
        budget[0] -= 1
        if budget[0] < 0:
            return
        if all(adj[i, j] for j in chosen):
            yield from _cliques(adj, k, chosen + (i,), i + 1, budget)


def _supported(cells: np.ndarray, prior: np.ndarray) -> np.ndarray:
    """Indices of the states the data use (prior >= ``SUPPORT``), identical maps once."""
    p = np.asarray(prior, dtype=np.float64)
    support = np.flatnonzero(p >= SUPPORT * p.sum())
    _, first = np.unique(cells[support].reshape(len(support), -1), axis=0, return_index=True)
    return support[np.sort(first)]


def factor_states(cells: np.ndarray, prior: np.ndarray, support: np.ndarray | None = None,
                  budget: list[int] | None = None) -> Factoring:
    """Split the supported state maps (or the states ``support``) into independent binary factors
    (module docstring, steps 1-4). ``budget``: the clique search's node visits left, shared by the
    calls that pass the same list (``MAX_VISITS`` for this call alone otherwise)."""
    c = np.asarray(cells)
    support = _supported(c, prior) if support is None else np.asarray(support, dtype=np.int64)
    S = len(support)
    empty = Factoring(support, np.zeros((S, 0), bool), np.zeros((0,) + c.shape[1:], bool), ())
    if S < 3:
        return Factoring(**{**empty.__dict__, "reason": f"{S} supported state(s): no second factor"})
    sc = c[support].reshape(S, -1)
    var = np.flatnonzero((sc != sc[:1]).any(0))
    by_part: dict[tuple[int, ...], list[int]] = {}
    for j in var.tolist():
        by_part.setdefault(_canonical(sc[:, j]), []).append(j)
    parts = [np.array(k, dtype=np.int64) for k in by_part]
    cands: list[np.ndarray] = []
    known: set[bytes] = set()
    for lab in parts:
        vals = np.unique(lab)
        splits = [lab == vals[1]] if len(vals) == 2 else [lab == v for v in vals]
        for f in splits:
            f = f if not f[0] else ~f  # state 0 off: one key per partition
            if f.any() and (~f).any() and f.tobytes() not in known:
                known.add(f.tobytes())
                cands.append(f)
    # Two candidates can be factors of one product only if all four value pairs occur: the sets
    # searched are the cliques of that relation (none at all in a family of one-hot goals).
    C = np.stack(cands) if cands else np.zeros((0, S), dtype=bool)
    both = [(C[:, None] & C[None]), (C[:, None] & ~C[None]), (~C[:, None] & C[None]), (~C[:, None] & ~C[None])]
    indep = np.logical_and.reduce([x.any(-1) for x in both])
    pairs = int(np.triu(indep, 1).sum())
    best: tuple[int, tuple[int, ...]] | None = None
    scored = 0
    for K in range(2, min(MAX_FACTORS, len(cands)) + 1):
        if 2**K < S:
            continue
        for sub in itertools.islice(_cliques(indep, K, budget=budget), MAX_SUBSETS):
            F = C[list(sub)].T
            if len(np.unique(F.astype(np.int64) @ (1 << np.arange(K)))) < S:
                continue  # does not tell the states apart
            scored += len(parts)
            if scored > MAX_SCORED and best is not None:
                break
            cost = sum(len(_parents(lab, F)) for lab in parts)
            if best is None or cost < best[0]:
                best = (cost, sub)
        if best is not None:
            break
    if best is None:
        return Factoring(**{**empty.__dict__, "independent_pairs": pairs,
                            "reason": "no set of independent binary factors explains the states"})
    F = np.stack([cands[i] for i in best[1]], axis=1)
    groups = np.zeros((len(parts),) + c.shape[1:], dtype=bool)
    flat = groups.reshape(len(parts), -1)
    for g, key in enumerate(by_part):
        flat[g, by_part[key]] = True
    return Factoring(support, F, groups, tuple(_parents(lab, F) for lab in parts), independent_pairs=pairs)


def _draw(c: np.ndarray, p: np.ndarray, fac: Factoring) -> tuple[list[np.ndarray], list[float]]:
    """The maps and log priors of every drawable combination of ``fac``'s factors, the data's first."""
    F, sup = fac.factors, fac.support
    w = p[sup] / p[sup].sum()
    q = (w[:, None] * F).sum(0)  # marginal of each factor being on
    seen_codes = {tuple(r) for r in F.astype(int).tolist()}
    combos = [tuple(r) for r in F.astype(int).tolist()]  # the data's own first, in their order
    combos += [cb for cb in itertools.product((0, 1), repeat=fac.n_factors) if cb not in seen_codes]
    maps, logp = [], []
    for cb in combos:
        m = c[sup[0]].copy()
        ok = True
        for g, par in enumerate(fac.parents):
            key = np.array(cb, dtype=bool)[list(par)]
            match = np.flatnonzero((F[:, list(par)] == key).all(1)) if par else np.arange(len(sup))
            if not match.size:
                ok = False  # this group's parents were never seen with these values: not drawable
                break
            m[fac.groups[g]] = c[sup[match[0]]][fac.groups[g]]
        if ok:
            maps.append(m)
            logp.append(float(sum(np.log(q[k] if b else 1.0 - q[k]) for k, b in enumerate(cb))))
    return maps, logp


def product_hypotheses(cells: np.ndarray, prior: np.ndarray) -> tuple[np.ndarray, np.ndarray, Factoring]:
    """``(cells', prior', factoring)``: the hypotheses of every drawable combination of the factors
    (module docstring, steps 5-7), the combinations the data showed first, in their order; or the
    inputs themselves (the same arrays) where that adds no combination."""
    c = np.asarray(cells)
    p = np.asarray(prior, dtype=np.float64)
    support = _supported(c, p)
    fac = factor_states(c, p, support)
    maps, logp = _draw(c, p, fac) if fac.n_factors else ([], [])
    out_fac, left = fac, np.zeros(0, dtype=np.int64)
    # A complete product (every combination of its factors among the states) leaves nothing to
    # compose, and setting states aside there only invents combinations: measured on the hand-made
    # code8 worlds (three marker bits, 8 goals, all 8 states right), two true states set aside left
    # six in which each goal looked like a function of two bits, and two chimeras were drawn (model
    # quality 0.89 on goals; the prior the product of the bits' marginals, not the 0.30 ... 0.05 weights).
    complete = bool(fac.n_factors) and len(maps) == 2**fac.n_factors
    if (len(maps) <= len(support) and len(support) >= MIN_FOR_OUTLIERS and fac.independent_pairs
            and not complete):
        # Step 7: states (up to MAX_OUTLIERS) whose removal leaves a product structure that draws
        # more combinations; the removed states stay hypotheses of their own.
        # Among the sets tried: the most combinations drawn, then the groups' fewest parents in
        # total (a state that is a chimera of two factors' values splits their cells into groups of
        # their own with more parents), then the fewest states set aside.
        best: tuple[tuple[int, int, int], Factoring, list[np.ndarray], list[float], np.ndarray] | None = None
        budget = [MAX_VISITS]  # one for every set tried: 34 states make 595 sets
        for r in range(1, MAX_OUTLIERS + 1):
            for drop in itertools.combinations(range(len(support)), r):
                if budget[0] <= 0:
                    break
                keep = np.delete(support, list(drop))
                f = factor_states(c, p, keep, budget)
                if not f.n_factors:
                    continue
                m, lp = _draw(c, p, f)
                key = (len(m), -sum(len(x) for x in f.parents), -r)
                if len(m) > len(keep) and (best is None or key > best[0]):
                    best = (key, f, m, lp, support[list(drop)])
        if best is not None:
            _, out_fac, maps, logp, left = best
    if len(maps) <= len(out_fac.support):
        reason = fac.reason or "every drawable combination is in the data"
        return cells, prior, Factoring(**{**fac.__dict__, "reason": reason})
    from mtrlx.limits import max_variants

    cap = max_variants()  # what the belief planners take (MTRLX_MAX_VARIANTS)
    if len(maps) > cap:
        return cells, prior, Factoring(**{**fac.__dict__, "reason": f"{len(maps)} combinations, over the "
                                          f"planners' {cap} hypotheses (MTRLX_MAX_VARIANTS)"})
    left = left[: cap - len(maps)]  # set-aside states as room allows: the composed set first
    logs = np.array(logp)
    comp = np.exp(logs - logs.max())
    mass = p[left].sum() / p[support].sum()  # the removed states keep their own share
    comp = comp / comp.sum() * (1.0 - mass)
    extra = p[left] / p[support].sum()
    allm = np.concatenate([np.stack(maps), c[left]]) if len(left) else np.stack(maps)
    allp = np.concatenate([comp, extra])
    return allm.astype(c.dtype), allp / allp.sum(), Factoring(**{**out_fac.__dict__, "outliers": tuple(left.tolist())})


__all__ = ["SUPPORT", "Factoring", "factor_states", "product_hypotheses"]
