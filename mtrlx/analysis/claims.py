"""The paper's claims (its Tables 1 and 2, section 5) and the project's, decided over seeds.

Every comparison of two agent specs is a paired test over seeds: both ran on the same trained model
(seed) and the same episode seeds, so the unit is the per-seed mean and the test is on the
per-seed differences (``stats.paired_test``: paired t, two-sided, 5% level; an exact sign-flip p
beside it). Episodes are never pooled across seeds: the models, not the episodes, are the
independent replicates. A claim against a number of the paper uses the 95% interval over seeds of
the table cell (where every seed gave the same rate, the Clopper-Pearson bound over the pooled
episodes, within-model only). Verdicts: ``holds``, ``fails`` (with why), or ``untestable`` (fewer
than two seeds in common). ``decide(seed_means, summary)`` returns the claims; ``claims_frame`` /
``claims_markdown`` render them for ``claims.csv`` / ``claims.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace

import numpy as np
import pandas as pd

from mtrlx.evaluate.stats import PairedTest, paired_test

#: The paper's Tables 1 (average reward) and 2 (average episode length), as printed.
PAPER: dict[str, dict[str, tuple[float, float]]] = {
    "bw-e": {"strl": (0.21, 184.19), "mtrl0": (0.99, 46.20), "mtrl-alpha": (0.99, 46.29)},
    "bw-h": {"strl": (0.23, 183.64), "mtrl0": (0.92, 54.0), "mtrl-alpha": (0.99, 45.8)},
}
ALPHA = 0.05
#: "far below": STRL's reward lower than the model agents' by more than this (paper: 0.21 vs 0.99).
FAR = 0.25
#: "near bayes": mean length within this fraction of bayes' (issue 9's bar for a model agent).
WITHIN = 0.03
#: success a near-Bayes agent must not be significantly below.
NEAR_SUCCESS = 0.995
METRIC_WORDS = {"length": ("longer", "shorter"), "final_reward": ("higher", "lower"), "success_rate": ("higher", "lower")}
METRIC_NAMES = {"length": "length", "final_reward": "reward", "success_rate": "success"}


@dataclass(frozen=True)
class Claim:
    claim: str
    source: str
    world: str
    a: str
    b: str
    metric: str
    test: str
    seeds: int
    seed_list: str
    per_seed: str
    estimate: float
    lo: float
    hi: float
    p: float
    p_signflip: float
    each_way: str
    threshold: float
    verdict: str
    why: str
    p_holm: float = math.nan  # Holm-adjusted over the report's claims (multiplicity.holm)


def _fmt(x: float, nd: int = 3) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{round(x, nd) + 0.0:.{nd}f}"


def _p(p: float) -> str:
    return "–" if not math.isfinite(p) else (f"{p:.2g}" if p >= 1e-3 else f"{p:.1e}")


class _Data:
    def __init__(self, seed_means: pd.DataFrame, summary: pd.DataFrame) -> None:
        self.sm = seed_means
        self.summary = summary.set_index(["world", "agent"])

    def has(self, world: str, spec: str) -> bool:
        return (world, spec) in self.summary.index

    def values(self, world: str, spec: str, metric: str) -> pd.Series:
        g = self.sm[(self.sm["world"] == world) & (self.sm["spec"] == spec)]
        return pd.Series(g[metric].to_numpy(float), index=g["seed"].to_numpy(int)).sort_index()

    def specs(self, world: str, agent: str) -> list[tuple[str, str]]:
        """(spec label, non-default options text) of every run of ``agent`` in ``world``."""
        g = self.sm[(self.sm["world"] == world) & (self.sm["agent"] == agent)]
        return sorted({(str(s), str(o)) for s, o in zip(g["spec"], g["spec_options"], strict=True)},
                      key=lambda t: (t[1] != "", t[0]))


def _pair(d: _Data, world: str, a: str, b: str, metric: str) -> tuple[PairedTest | None, str]:
    va, vb = d.values(world, a, metric), d.values(world, b, metric)
    common = va.index.intersection(vb.index)
    note = ""
    if len(common) < max(len(va), len(vb)):
        note = f"; paired over the {len(common)} seeds both have ({a}: {len(va)}, {b}: {len(vb)})"
    if len(common) == 0:
        return None, note
    return paired_test(va[common].to_numpy(), vb[common].to_numpy(), tuple(int(s) for s in common)), note


def _paired_claim(d: _Data, text: str, source: str, world: str, a: str, b: str, metric: str,
                  rule: str, threshold: float) -> Claim:
    """``rule``: "above"/"below" (significant difference of that sign) or "diff_below" (the whole
    paired interval of a - b below ``threshold``: non-inferiority / "by more than")."""
    r, note = _pair(d, world, a, b, metric)
    up, down = METRIC_WORDS.get(metric, ("higher", "lower"))
    if r is None or r.n < 2:
        return Claim(text, source, world, a, b, metric, "paired t over seeds", 0 if r is None else 1, "", "",
                     math.nan, math.nan, math.nan, math.nan, math.nan, "", threshold, "untestable",
                     "fewer than 2 seeds in common" + note)
    t = r
    diffs = " ".join(f"{x:+.3g}" for x in t.diffs)
    each = f"{t.above} {up}, {t.below} {down}, {t.ties} tied"
    m, lo, hi, p = t.mean, t.lo, t.hi, t.p
    if rule in ("above", "below"):
        sign = 1 if rule == "above" else -1
        if p < ALPHA and np.sign(m) == sign:
            verdict, why = "holds", f"paired t p = {_p(p)} < {ALPHA}"
        elif p < ALPHA:
            verdict, why = "fails", f"significant the other way (p = {_p(p)})"
        else:
            verdict, why = "fails", f"not significant (p = {_p(p)} >= {ALPHA})"
        test = "paired t over seeds"
    else:
        ok = hi < threshold
        verdict = "holds" if ok else "fails"
        why = (f"the 95% interval of the difference lies below {_fmt(threshold)}" if ok
               else f"the 95% interval of the difference reaches {_fmt(hi)} >= {_fmt(threshold)}")
        test = "paired t interval over seeds"
        p = _margin_p(np.asarray(t.diffs), threshold)
    return Claim(text, source, world, a, b, metric, test, t.n, " ".join(map(str, t.seeds)), diffs,
                 m, lo, hi, p, t.p_signflip, each, threshold, verdict, why + note)


def _value_claim(d: _Data, text: str, source: str, world: str, a: str, metric: str, value: float,
                 better: str) -> Claim:
    """Not significantly worse than ``value`` (``better``: "lower" or "higher" is better)."""
    s = d.summary.loc[(world, a)]
    m, lo, hi = float(s[metric]), float(s[f"{metric}_lo"]), float(s[f"{metric}_hi"])
    test = "95% interval over seeds"
    if int(s["seeds"]) < 2:
        test = "95% interval over episodes (1 seed)"
    if math.isfinite(lo) and hi - lo <= 1e-9 and metric in ("final_reward", "success_rate") and s["success_rate"] >= 1:
        cp = float(s["success_rate_cp_lo"])
        lo = 2 * cp - 1 if metric == "final_reward" else cp
        test = "Clopper-Pearson over pooled episodes (every seed at 1.00)"
    vals = d.values(world, a, metric)
    per = " ".join(_fmt(v, 3) for v in vals)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return Claim(text, source, world, a, "", metric, test, int(s["seeds"]), str(s["seed_list"]), per,
                     m, lo, hi, math.nan, math.nan, "", value, "untestable", "no interval (one episode)")
    verdict, why = _against(lo, hi, value, better)
    why = f"95% interval [{_fmt(lo)}, {_fmt(hi)}] {why}"
    p = math.nan
    if test == "95% interval over seeds" and len(vals) >= 2 and np.ptp(vals.to_numpy()) > 1e-12:
        from scipy import stats as st

        from mtrlx.evaluate.stats import t_interval

        p = float(st.ttest_1samp(vals.to_numpy(), value).pvalue)
        _, t_lo, t_hi = t_interval(vals.to_numpy())
        t_verdict, t_why = _against(float(t_lo), float(t_hi), value, better)
        if t_verdict != verdict:  # the two intervals disagree: the data do not decide it
            why = (f"skewness-corrected {why}, but the plain t interval [{_fmt(float(t_lo))}, {_fmt(float(t_hi))}] "
                   f"{t_why}")
            verdict = "inconclusive"
    return Claim(text, source, world, a, "", metric, test, int(s["seeds"]), str(s["seed_list"]), per,
                 m, lo, hi, p, math.nan, "", value, verdict, why)


def _against(lo: float, hi: float, value: float, better: str) -> tuple[str, str]:
    """Verdict of "not significantly worse than ``value``" from one interval."""
    if better == "lower":
        return ("holds" if lo <= value else "fails",
                f"below {value:g}" if hi < value else f"contains {value:g}" if lo <= value else f"wholly above {value:g}")
    return ("holds" if hi >= value else "fails",
            f"above {value:g}" if lo > value else f"contains {value:g}" if hi >= value else f"wholly below {value:g}")


def _margin_p(diffs: np.ndarray, threshold: float) -> float:
    """Two-sided-equivalent p of "mean difference below ``threshold``" (2 x the one-sided paired t
    p of H0: mean >= threshold), so p < 0.05 exactly when the 95% interval lies below it."""
    from scipy import stats as st

    x = diffs - threshold
    if len(x) < 2 or np.ptp(x) < 1e-12:
        return 0.0 if len(x) >= 2 and x[0] < 0 else 1.0 if len(x) >= 2 else math.nan
    return float(min(1.0, 2 * st.ttest_1samp(x, 0.0, alternative="less").pvalue))


def _corrected(claims: list[Claim]) -> list[Claim]:
    """Holm's correction over the report's claims, after folding claims on identical episodes; a
    verdict that rested on an unadjusted p below 0.05 and does not survive it changes."""
    from mtrlx.analysis.multiplicity import holm, merge_identical

    merged = merge_identical(claims)
    adj = holm([c.p for c in merged])
    out = []
    for c, q in zip(merged, adj, strict=True):
        c = replace(c, p_holm=float(q))
        if math.isfinite(q) and q >= ALPHA:
            note = f"; Holm-adjusted p = {_p(float(q))} >= {ALPHA}"
            # a claimed difference (or margin) needs significance to hold; the floor claim ("no
            # agent significantly shorter") and claims against a number need it only to fail
            if c.verdict == "holds" and c.test in ("paired t over seeds", "paired t interval over seeds"):
                c = replace(c, verdict="fails", why=c.why + note)
            elif c.verdict == "fails" and c.test in ("95% interval over seeds", "paired t over seeds (each agent vs bayes)"):
                c = replace(c, verdict="inconclusive", why=c.why + note)
        out.append(c)
    return out


def _floor_claim(d: _Data, world: str) -> Claim | None:
    """bayes is the floor: no spec that is not told the variant is significantly shorter."""
    if not d.has(world, "bayes"):
        return None
    others = [s for s in d.summary.loc[world].index if s != "bayes" and not s.startswith(("oracle", "bayes "))]
    results = []
    for s in others:
        r, _ = _pair(d, world, s, "bayes", "length")
        if r is not None and r.n >= 2:
            results.append((s, r))
    text = f"{world.upper()}: no agent that is not told the variant is shorter than bayes"
    if not results:
        return Claim(text, "project", world, "*", "bayes", "length", "paired t over seeds", 0, "", "", math.nan,
                     math.nan, math.nan, math.nan, math.nan, "", 0.0, "untestable", "no other agent with 2+ seeds")
    beat = [(s, r) for s, r in results if r.p < ALPHA and r.mean < 0]
    s, r = min(beat or results, key=lambda sr: sr[1].mean)
    verdict = "fails" if beat else "holds"
    why = (f"{', '.join(x for x, _ in beat)} significantly shorter" if beat
           else f"closest: {s} ({r.mean:+.2f} steps, p = {_p(r.p)})")
    return Claim(text, "project", world, s, "bayes", "length", "paired t over seeds (each agent vs bayes)", r.n,
                 " ".join(map(str, r.seeds)), " ".join(f"{x:+.3g}" for x in r.diffs), r.mean, r.lo, r.hi,
                 r.p, r.p_signflip, f"{r.above} longer, {r.below} shorter, {r.ties} tied", 0.0, verdict, why)


def decide(seed_means: pd.DataFrame, summary: pd.DataFrame) -> list[Claim]:
    """Every claim that the data can speak to (a claim about an agent that did not run is left out)."""
    d = _Data(seed_means, summary)
    out: list[Claim] = []
    worlds = list(dict.fromkeys(summary["world"]))
    t1, t2 = "paper (Table 1)", "paper (Table 2)"
    for world in worlds:
        W = world.upper()
        # The Jacobian bonus helps on BW-H (section 5): for each option set both agents ran with.
        if world == "bw-h":
            alphas = dict((o, s) for s, o in d.specs(world, "mtrl-alpha"))
            for s0, o in d.specs(world, "mtrl0"):
                if o in alphas:
                    sa = alphas[o]
                    out.append(_paired_claim(d, f"{W}: {sa} reward above {s0} (paper 0.99 vs 0.92)", t1, world,
                                             sa, s0, "final_reward", "above", 0.0))
                    out.append(_paired_claim(d, f"{W}: {sa} shorter than {s0} (paper 45.8 vs 54.0)", t2, world,
                                             sa, s0, "length", "below", 0.0))
        for agent in ("mtrl0", "mtrl-alpha"):
            if agent not in PAPER.get(world, {}):
                continue
            reward, length = PAPER[world][agent]
            for spec, _ in d.specs(world, agent):
                out.append(_value_claim(d, f"{W}: {spec} reward not below the paper's {reward:.2f}", t1, world, spec,
                                        "final_reward", reward, "higher"))
                out.append(_value_claim(d, f"{W}: {spec} length not above the paper's {length:.2f}", t2, world, spec,
                                        "length", length, "lower"))
        if d.has(world, "strl"):
            for agent in ("mtrl0", "mtrl-alpha"):
                if d.has(world, agent):
                    out.append(_paired_claim(
                        d, f"{W}: strl reward below {agent} by more than {FAR:g} (paper: 0.21-0.23 vs 0.92-0.99)",
                        "paper (Table 1)", world, "strl", agent, "final_reward", "diff_below", -FAR))
        floor = _floor_claim(d, world)
        if floor is not None:
            out.append(floor)
        for agent in ("mtrl-info", "mtrl-bayes"):
            if d.has(world, agent) and d.has(world, "bayes"):
                lb = float(d.summary.loc[(world, "bayes"), "length"])
                c = _paired_claim(d, f"{W}: {agent} length within {WITHIN:.0%} of bayes", "project", world,
                                  agent, "bayes", "length", "diff_below", WITHIN * lb)
                out.append(replace(c, why=c.why.replace(f"below {_fmt(WITHIN * lb)}", f"below {_fmt(WITHIN * lb, 2)} "
                                                        f"steps ({WITHIN:.0%} of bayes' {lb:.2f})")))
                out.append(_value_claim(d, f"{W}: {agent} success not below {NEAR_SUCCESS}", "project", world, agent,
                                        "success_rate", NEAR_SUCCESS, "higher"))
    return _corrected(out)


def claims_frame(claims: Sequence[Claim]) -> pd.DataFrame:
    cols = list(Claim.__dataclass_fields__)
    return pd.DataFrame([asdict(c) for c in claims], columns=cols)


CLAIMS_LEGEND = [
    "Each claim is decided over seeds, the trained models, never over pooled episodes. A comparison of two "
    "agents is a paired test: both ran on the same model seed and the same episode seeds, so `per seed` lists "
    "the per-seed differences of means (first minus second), `estimate` is their mean with its paired t 95% "
    f"interval, `p` the two-sided paired t test (`scipy.stats.ttest_rel`; a claim of a difference holds at "
    f"p < {ALPHA} in the claimed direction), `sign-flip p` the exact sign-flip permutation test beside it "
    "(with 5 seeds it cannot go below 0.0625), and `each way` how many seeds go each way. A claim against the "
    "paper's number holds unless the 95% interval over seeds lies wholly on the wrong side of it (`per seed` "
    "then lists the per-seed values). `within`/`by more than` claims need the whole paired interval of the "
    "difference on the claimed side of the margin (their `p` is that of the margin: 2 x the one-sided paired t p "
    "of the difference against it). A claim against a number whose verdict differs between the skewness-corrected "
    "and the plain t interval is **inconclusive**, both shown; its `p` is the one-sample t test against the number. "
    "`Holm p` adjusts the p-values of all the report's claims together (Holm 1979); a verdict that rests on a p "
    "below 0.05 that does not survive the adjustment changes (a claimed difference fails, a claimed shortfall "
    "becomes inconclusive). Claims on two specs that gave identical per-seed values are one row.",
]


def claims_markdown(claims: Sequence[Claim]) -> list[str]:
    L = [*CLAIMS_LEGEND, ""]
    if not claims:
        return L + ["No claim can be decided from these runs (the agents they concern did not run).", ""]
    L += ["| claim | source | seeds | per seed | estimate [95%] | p | Holm p | sign-flip p | each way | verdict |",
          "| :--- | :--- | ---: | :--- | :--- | ---: | ---: | ---: | :--- | :--- |"]
    for c in claims:
        nd = 2 if c.metric == "length" else 3
        est = f"{_fmt(c.estimate, nd)} [{_fmt(c.lo, nd)}, {_fmt(c.hi, nd)}]"
        L.append(f"| {c.claim} | {c.source} | {c.seeds} | {c.per_seed or '–'} | {est} | {_p(c.p)} | "
                 f"{_p(c.p_holm)} | {_p(c.p_signflip)} | {c.each_way or '–'} | **{c.verdict}**: {c.why} |")
    counts = {v: sum(c.verdict == v for c in claims) for v in ("holds", "fails", "inconclusive", "untestable")}
    L += ["", f"{counts['holds']} of {len(claims)} claims hold, {counts['fails']} fail"
          + "".join(f", {counts[v]} {v}" for v in ("inconclusive", "untestable") if counts[v]) + "."]
    few = sorted({c.seeds for c in claims if 0 < c.seeds < 5})
    if few:
        L.append(f"**Note:** some claims rest on {' / '.join(map(str, few))} seeds; five or more are needed before a "
                 "paired test over seeds can say much (with 5, the sign-flip test's smallest p is 0.0625).")
    L.append("")
    return L


__all__ = ["ALPHA", "CLAIMS_LEGEND", "Claim", "FAR", "PAPER", "WITHIN", "claims_frame", "claims_markdown", "decide"]
