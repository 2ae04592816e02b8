"""Many claims in one report: Holm's correction, and claims that restate the same episodes merged.

A report tests some 30 claims at 5%; left uncorrected, one or two would "hold" or "fail" by chance.
``holm`` gives Holm's (1979) step-down adjusted p-values, which control the family-wise error
rate at the claims' level for any dependence between the tests and reject at least as often as
Bonferroni. Claims on two agent specs that ran *identical* episodes (e.g. ``mtrl0`` and ``mtrl0
[posterior=likelihood]`` on BW-E, where both posteriors pick the same maps) are one test, not two:
``merge_identical`` folds them into one row naming both, before the correction counts them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

#: ``mtrlx.analysis.claims.Claim`` (a dataclass with these fields); not imported, since claims
#: imports this module and an import cycle is refused by the layer test.
Claim = Any


def holm(p: Sequence[float]) -> np.ndarray:
    """Holm-adjusted p-values (NaN entries stay NaN and do not count in the family)."""
    arr = np.asarray(p, dtype=np.float64)
    out = np.full(arr.shape, np.nan)
    ok = np.flatnonzero(np.isfinite(arr))
    m = len(ok)
    if m == 0:
        return out
    order = ok[np.argsort(arr[ok], kind="stable")]
    adj = np.minimum(1.0, (m - np.arange(m)) * arr[order])
    out[order] = np.maximum.accumulate(adj)  # step-down: never below an earlier (smaller) one
    return out


def _key(c: Claim) -> tuple[object, ...]:
    def r(x: float) -> float | None:
        return None if not math.isfinite(x) else round(x, 9)

    # Same test on the same per-seed numbers against the same reference: the same evidence.
    return (c.source, c.world, c.b, c.metric, c.test, c.seed_list, c.per_seed, r(c.estimate), r(c.lo),
            r(c.hi), r(c.threshold), c.claim.replace(c.a, "{a}", 1) if c.a else c.claim)


def merge_identical(claims: Sequence[Claim]) -> list[Claim]:
    """One row per distinct test: a claim about spec B with exactly the numbers of the same claim
    about spec A is folded into A's row (its text names both, ``a`` lists both)."""
    groups: dict[tuple[object, ...], list[Claim]] = {}
    for c in claims:
        groups.setdefault(_key(c), []).append(c)
    out = []
    for c in claims:
        g = groups[_key(c)]
        if g[0] is not c:
            continue
        if len(g) > 1 and c.a:
            names = " = ".join(x.a for x in g)
            out.append(replace(c, claim=c.claim.replace(c.a, f"{names} (identical per-seed values)", 1),
                               a=" = ".join(x.a for x in g)))
        else:
            out.append(c)
    return out


__all__ = ["holm", "merge_identical"]
