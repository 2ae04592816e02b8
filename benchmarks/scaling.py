"""Scale study (issue 12): the whole pipeline on generated worlds of growing size and variant count.

    nice -n 10 python benchmarks/scaling.py run --sizes 28,56,112 --variants 2,4,8,16 --seeds 0,1,2
    python benchmarks/scaling.py coverage            # collector coverage at 28/56/112 and its remedies
    python benchmarks/scaling.py figures             # summary.csv and the figures from stages.csv

For every (size, variants, seed) a world of the ``marker-goals`` family is generated (family seed =
seed, marker ``--marker``), then each stage runs in a fresh process (so its peak resident memory is
its own; the figure includes the ~0.3-0.4 GB of an interpreter with torch loaded, reported apart
as ``base_rss_mb``): collect (the default collector), train-vae, train-rbm (default configs but
``--vae-epochs``), quality (``models.quality.measure`` on held-out maps) and evaluate, one stage
per agent. Each stage appends one row to ``results/scaling/stages.csv``; a rerun skips the rows that
are there (and whose models still exist), so an interrupted run resumes. The planning agents get
``iters = round(40 (H + W) / 56)`` value-iteration sweeps (the paper's 40 at 28 x 28, scaled like
max_steps): with a fixed 40, no planner sees a goal more than 40 steps away, so every agent fails
at 56 x 56 for that reason alone (README "Worlds beyond the paper"). ``figures`` writes
``summary.csv`` (per world, seed and agent: success and length, and both as ratios to ``bayes``
and to ``oracle``) and the PNGs.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import resource
import sys
import time
import traceback
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

KEYS = ("size", "variants", "seed", "stage", "agent")
PLANNERS = ("oracle", "strl", "mtrl0", "mtrl-alpha", "mtrl-info")


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def world_dir(runs: Path, size: int, variants: int, seed: int, marker: str) -> Path:
    return runs / "worlds" / f"gen{size}-v{variants}-{marker}-s{seed}"


def iters_for(h: int, w: int) -> int:
    return round(40 * (h + w) / 56)


def _stage(job: dict[str, Any], q: Any) -> None:
    """One stage in a fresh process; puts a result dict on ``q``."""
    try:
        import torch

        torch.set_num_threads(1)
        from mtrlx.worlds.world import load_world

        base = _rss_mb()
        runs, seed = Path(job["runs"]), job["seed"]
        w = load_world(job["world"])
        out: dict[str, Any] = {}
        t0, c0 = time.perf_counter(), time.process_time()  # CPU time: less sensitive to a loaded machine
        if job["stage"] == "collect":
            from mtrlx.data.collect import (
                CollectConfig,
                collect,
                coverage_summary,
                dataset_path,
                save_dataset,
            )

            ds = collect(w, CollectConfig().episodes, seed)
            save_dataset(ds, dataset_path(runs, w.name, seed))
            secs = time.perf_counter() - t0
            out = {f"cov_{k}": v for k, v in coverage_summary(ds, w).items()}
        elif job["stage"] == "train-vae":
            from dataclasses import replace

            from mtrlx.models.train import train_vae_for
            from mtrlx.models.vae import VAEConfig

            cfg = VAEConfig() if job["vae_epochs"] is None else replace(VAEConfig(), epochs=job["vae_epochs"])
            train_vae_for(runs, w, seed, cfg)
            secs = time.perf_counter() - t0
            out = {"vae_epochs": cfg.epochs}
        elif job["stage"] == "train-rbm":
            from mtrlx.models.train import train_rbm_for

            rbm, hist, _ = train_rbm_for(runs, w, seed)
            secs = time.perf_counter() - t0
            out = {"n_hidden": rbm.n_hidden, "states_found": hist["states_found"]}
        elif job["stage"] == "quality":
            from mtrlx.models.quality import measure
            from mtrlx.models.sampler import PosteriorSampler

            s = PosteriorSampler.load(runs, w.name, seed)
            qd = measure(s, w, seed, episodes=job["quality_episodes"]).to_dict()
            secs = time.perf_counter() - t0
            out = {f"q_{k}": qd[k] for k in ("map_acc_min", "goal_acc_min", "marker_acc_min", "informed_n",
                                             "informed_right", "uninformed_n", "uninformed_pure",
                                             "uninformed_share_min", "start_pure", "start_share_min")}
        else:
            from mtrlx.evaluate.runner import evaluate

            agent = job["agent"]
            opts = {"iters": iters_for(*w.shape)} if agent in PLANNERS else {}
            df = evaluate(w, agent, episodes=job["episodes"], seed=seed, runs=runs, options=opts)
            secs = time.perf_counter() - t0
            oc = df["outcome"].value_counts(normalize=True)
            out = {"episodes": len(df), "success": float(oc.get("success", 0.0)),
                   "failure": float(oc.get("failure", 0.0)), "timeout": float(oc.get("timeout", 0.0)),
                   "length": float(df["steps"].mean()), "iters": opts.get("iters", ""),
                   # the records of what ran (mtrlx.agents.records): mtrl-bayes's fallback share, the
                   # belief agents' share of episodes the search planned ("" where the agent has none)
                   "fallback": float(df["fallback"].mean()) if "fallback" in df else "",
                   "approx_share": float((df["planner_used"] == "approx").mean()) if "planner_used" in df else ""}
        q.put({"status": "done", "seconds": secs, "cpu_seconds": time.process_time() - c0, "peak_rss_mb": _rss_mb(),
               "base_rss_mb": base, **out})
    except Exception as e:  # recorded as the row's status; the study goes on
        q.put({"status": f"error: {type(e).__name__}: {str(e)[:160]}", "trace": traceback.format_exc()[-800:]})


def run_stage(job: dict[str, Any], timeout: float) -> dict[str, Any]:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_stage, args=(job, q))
    p.start()
    t0 = time.perf_counter()
    res: dict[str, Any] | None = None
    while res is None and time.perf_counter() - t0 < timeout:
        try:
            res = q.get(timeout=1.0)
        except Exception:
            if not p.is_alive():
                res = {"status": f"error: process died (exit {p.exitcode})"}
    if res is None:
        p.kill()
        res = {"status": f"timeout after {timeout:.0f}s"}
    p.join()
    return res


def _read(path: Path) -> list[dict[str, Any]]:
    import pandas as pd

    return pd.read_csv(path).to_dict("records") if path.exists() else []


def _write(rows: list[dict[str, Any]], path: Path) -> None:
    import pandas as pd

    from mtrlx.io_utils import atomic_path

    df = pd.DataFrame(rows)
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False, float_format="%.5g")


def cmd_run(a: argparse.Namespace) -> None:
    from mtrlx.io_utils import git_commit
    from mtrlx.worlds.generate import FamilyParams, generate_world

    commit = git_commit()  # each row says which code made it (a resumed grid can span commits)
    out, runs = Path(a.out), Path(a.runs)
    out.mkdir(parents=True, exist_ok=True)
    path = out / a.csv
    rows = _read(path)
    done = {tuple(str(r[k]) for k in KEYS) for r in rows if str(r.get("status")) == "done"}
    sizes, variants, seeds = (list(map(int, x.split(","))) for x in (a.sizes, a.variants, a.seeds))
    agents = [x for x in a.agents.split(",") if x]  # --agents "": models and quality only
    order = [(s, v, sd) for sd in seeds for s in sizes for v in variants]
    order.sort(key=lambda t: (t[2], t[1] != 2, t[0], t[1]))  # per seed: the 2-variant size sweep first
    note = a.note or f"sizes {a.sizes} x variants {a.variants} x seeds {a.seeds}; vae_epochs {a.vae_epochs}; " \
        f"{a.episodes} evaluation episodes; loaded shared 2-core machine"
    for size, V, seed in order:
        wd = world_dir(runs, size, V, seed, a.marker)
        try:
            generate_world(FamilyParams(height=size, width=size, variants=V, marker=a.marker, walls=a.walls,
                                        seed=seed), wd, force=True)
        except Exception as e:
            print(f"skip {size}x{size} V={V}: {e}", flush=True)
            continue
        failed = False
        for stage, agent in [("collect", ""), ("train-vae", ""), ("train-rbm", ""), ("quality", "")] + \
                [("evaluate", ag) for ag in agents]:
            key = (str(size), str(V), str(seed), stage, agent if agent else "nan")
            key2 = (str(size), str(V), str(seed), stage, agent)
            model = runs / wd.name / f"rbm_seed{seed}.pt"
            needs_model = stage in ("collect", "train-vae", "train-rbm")
            if (key in done or key2 in done) and (not needs_model or model.exists()):
                continue
            if failed and stage != "evaluate":
                break
            if failed and agent not in ("oracle", "bayes", "random"):
                continue
            job = dict(runs=str(runs), world=str(wd), seed=seed, stage=stage, agent=agent, episodes=a.episodes,
                       vae_epochs=a.vae_epochs, quality_episodes=a.quality_episodes)
            res = run_stage(job, a.timeout)
            row = {"size": size, "variants": V, "seed": seed, "stage": stage, "agent": agent, "cells": size * size,
                   "marker": a.marker, "walls": a.walls, "grid": note, "commit": commit, **{k: v for k, v in res.items() if k != "trace"}}
            rows = [r for r in rows if tuple(str(r[k]) for k in KEYS) not in (key, key2)] + [row]
            _write(rows, path)
            print(f"{size}x{size} V={V} seed {seed} {stage} {agent}: {res.get('status')} "
                  f"{res.get('seconds', float('nan')):.1f}s {res.get('peak_rss_mb', float('nan')):.0f}MB "
                  + (f"success {res['success']:.2f} length {res['length']:.1f}" if "success" in res else ""),
                  flush=True)
            if res["status"] != "done" and stage in ("collect", "train-vae", "train-rbm"):
                print(res.get("trace", ""), flush=True)
                failed = True


def cmd_coverage(a: argparse.Namespace) -> None:
    """Coverage of the default collector and of its documented remedies at each size."""
    from mtrlx.data.collect import CollectConfig, collect, coverage_summary
    from mtrlx.worlds.generate import FamilyParams, generate_world
    from mtrlx.worlds.world import load_world

    runs, out = Path(a.runs), Path(a.out)
    rows = []
    default = CollectConfig()
    for size in map(int, a.sizes.split(",")):
        for marker in ("on-the-way", "behind"):
            wd = world_dir(runs, size, 2, 0, marker)
            generate_world(FamilyParams(height=size, width=size, variants=2, marker=marker, seed=0), wd, force=True)
            w = load_world(wd)
            for label, kw in (("paper (uniform walk)", dict(persistence=0.0)),
                              ("default (persistence 0.8)", dict(persistence=default.persistence)),
                              ("remedy: 4x longer walks", dict(persistence=default.persistence, max_steps=4 * w.max_steps)),
                              ("remedy: 4x more episodes", dict(persistence=default.persistence, episodes=4 * default.episodes))):
                kw = dict(kw)
                n = int(kw.pop("episodes", default.episodes))
                t0 = time.perf_counter()
                ds = collect(w, n, 0, **kw)
                cov = coverage_summary(ds, w)
                rows.append({"size": size, "placement": marker, "collector": label, "episodes": n,
                             "walk_steps": kw.get("max_steps", w.max_steps), "seconds": time.perf_counter() - t0,
                             **cov, "marker_and_good_count": round(cov["marker_and_good"] * n)})
                print(rows[-1], flush=True)
    out.mkdir(parents=True, exist_ok=True)
    _write(rows, out / "coverage.csv")


def _share(v: Any) -> float:
    """A share read back from stages.csv: NaN where the agent has no such record (or the row predates it)."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def summary(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    ev = [r for r in rows if r["stage"] == "evaluate" and r["status"] == "done"]
    ref = {(r["size"], r["variants"], r["seed"], r["agent"]): r for r in ev}
    out = []
    for r in ev:
        k = (r["size"], r["variants"], r["seed"])
        row = {"size": r["size"], "variants": r["variants"], "seed": r["seed"], "agent": r["agent"],
               "episodes": r["episodes"], "success": r["success"], "length": r["length"], "seconds": r["seconds"],
               "fallback": _share(r.get("fallback"))}
        for base in ("bayes", "oracle"):
            b = ref.get((*k, base))
            row[f"success_ratio_{base}"] = r["success"] / b["success"] if b and b["success"] else float("nan")
            row[f"length_ratio_{base}"] = r["length"] / b["length"] if b else float("nan")
        out.append(row)
    return out


def cmd_figures(a: argparse.Namespace) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    import pandas as pd

    out = Path(a.out)
    st = pd.DataFrame([r for p in sorted(out.glob("stages*.csv")) for r in _read(p)])
    st = st[st["status"] == "done"].copy()
    if "cpu_seconds" not in st:
        st["cpu_seconds"] = np.nan
    # rows run before CPU time was recorded: the VAE's own checkpoint JSON holds its CPU seconds
    for i, r in st[(st["stage"] == "train-vae") & st["cpu_seconds"].isna()].iterrows():
        js = Path(a.runs) / world_dir(Path(a.runs), r["size"], r["variants"], r["seed"], r["marker"]).name / \
            f"vae_seed{r['seed']}.json"
        if js.exists():
            st.loc[i, "cpu_seconds"] = json.loads(js.read_text())["history"].get("cpu_seconds", np.nan)
    sm = pd.DataFrame(summary(st.to_dict("records")))
    _write(sm.to_dict("records"), out / "summary.csv")
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    ax = axes[0]
    two = st[st["variants"] == 2]
    for (stage, agent), g in two.groupby(["stage", "agent"], dropna=False):
        label = stage if not isinstance(agent, str) or not agent else f"evaluate {agent}"
        m = g.dropna(subset=["cpu_seconds"]).groupby("cells")["cpu_seconds"].mean()
        if len(m) >= 2:
            ax.loglog(m.index, m.values, "o-", label=label)
    if len(two):
        c = np.array(sorted(two["cells"].unique()), dtype=float)
        ref = two[(two["stage"] == "train-vae") & (two["cells"] == c.min())]["cpu_seconds"].mean()
        if np.isfinite(ref):
            ax.loglog(c, ref * c / c.min(), "k--", label="linear in cells (from train-vae)")
    ax.set_xlabel("cells (H x W)")
    ax.set_ylabel("CPU seconds of the stage's process")
    ax.set_title("CPU time per stage, 2 variants (stages with >= 2 sizes timed)")
    ax.legend(fontsize=7)
    ax = axes[1]
    for stage in ("collect", "train-vae", "train-rbm", "quality"):
        g = two[two["stage"] == stage].groupby("cells")["peak_rss_mb"].mean()
        if len(g):
            ax.loglog(g.index, g.values, "o-", label=stage)
    ax.set_xlabel("cells (H x W)")
    ax.set_ylabel("peak resident MB (process)")
    ax.set_title("Peak memory per stage, 2 variants")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "time_vs_cells.png", dpi=120)
    plt.close(fig)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    q = st[st["stage"] == "quality"]
    for size, g in q.groupby("size"):
        m = g.groupby("variants")[["q_map_acc_min", "q_goal_acc_min", "q_informed_right"]].mean()
        axes[0].plot(m.index, m["q_goal_acc_min"], "o-", label=f"{size}x{size} goal blocks (min over variants)")
        axes[0].plot(m.index, m["q_informed_right"], "s--", label=f"{size}x{size} informed samples right")
    axes[0].set_xlabel("variants")
    axes[0].set_ylim(0, 1.05)
    axes[0].set_title("Model quality")
    axes[0].legend(fontsize=7)
    for (size, agent), g in sm.groupby(["size", "agent"]):
        if agent in ("bayes", "oracle"):
            continue
        m = g.groupby("variants")[["length_ratio_bayes", "length_ratio_oracle", "success"]].mean()
        line = axes[1].plot(m.index, m["length_ratio_bayes"], "o-", label=f"{agent} {size}x{size} / bayes")
        axes[1].plot(m.index, m["length_ratio_oracle"], ":", color=line[0].get_color(), label=f"{agent} {size}x{size} / oracle")
        axes[2].plot(m.index, m["success"], "o-", label=f"{agent} {size}x{size}")
    for ax in axes:
        ax.set_xscale("log", base=2)
        ax.set_xticks([2, 4, 8, 16], ["2", "4", "8", "16"])
    axes[1].axhline(1.0, color="k", lw=0.8)
    axes[1].set_xlabel("variants")
    axes[1].set_title("Length / bayes (solid) and / oracle (dotted)")
    axes[1].legend(fontsize=7)
    axes[2].set_xlabel("variants")
    axes[2].set_ylim(0, 1.05)
    axes[2].set_title("Success rate")
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "quality_vs_variants.png", dpi=120)
    plt.close(fig)
    tables(out, st, sm)
    print(f"wrote {out / 'summary.csv'}, {out / 'tables.md'}, {out / 'time_vs_cells.png'}, "
          f"{out / 'quality_vs_variants.png'}")


def _md(df: Any, cols: list[str]) -> str:
    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return "" if v != v else f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
        return str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(r[c]) for c in cols) + " |" for _, r in df.iterrows()]
    return "\n".join(lines)


def tables(out: Path, st: Any, sm: Any) -> None:
    """``tables.md``: every number of the figures as tables (means over the seeds that ran)."""
    import pandas as pd

    from mtrlx.io_utils import atomic_write_text

    parts = ["# Scale study tables (generated by `python benchmarks/scaling.py figures`)", ""]
    if len(st):
        parts += [f"Grid: {st['grid'].iloc[0]}", ""]
        tm = st[st["stage"] != "evaluate"].groupby(["size", "variants", "stage"], as_index=False).agg(
            seeds=("seed", "nunique"), seconds=("seconds", "mean"), cpu_seconds=("cpu_seconds", "mean"),
            peak_rss_mb=("peak_rss_mb", "mean"))
        parts += ["## Time and peak memory per stage (mean over seeds)", "", _md(tm, list(tm.columns)), ""]
        qc = [c for c in st.columns if c.startswith("q_")]
        q = st[st["stage"] == "quality"].groupby(["size", "variants"], as_index=False)[qc].mean()
        parts += ["## Model quality (models/quality.py; mean over seeds)", "", _md(q, ["size", "variants", *qc]), ""]
        cc = [c for c in st.columns if c.startswith("cov_") and c != "cov_samples"]
        cv = st[st["stage"] == "collect"].groupby(["size", "variants"], as_index=False)[cc].mean()
        parts += ["## Coverage of the training data (default collector)", "", _md(cv, ["size", "variants", *cc]), ""]
    if len(sm):
        ag = sm.groupby(["size", "variants", "agent"], as_index=False).agg(
            seeds=("seed", "nunique"), success=("success", "mean"), length=("length", "mean"),
            length_ratio_bayes=("length_ratio_bayes", "mean"), length_ratio_oracle=("length_ratio_oracle", "mean"),
            fallback_share=("fallback", "mean"), seconds=("seconds", "mean"))
        parts += ["## Agents (success, length, and length as a ratio to bayes and oracle)", "",
                  "`fallback_share`: share of mtrl-bayes's episodes whose model hypotheses were all contradicted "
                  "(record `fallback`; blank for other agents and for rows run before it was recorded).", "",
                  _md(ag, list(ag.columns)), ""]
    cov = out / "coverage.csv"
    if cov.exists():
        c = pd.read_csv(cov)
        parts += ["## Collector coverage and remedies (`python benchmarks/scaling.py coverage`, 2 variants)", "",
                  _md(c, ["size", "placement", "collector", "episodes", "walk_steps", "marker", "goal_min",
                          "marker_and_goal", "marker_and_good", "marker_and_good_count", "seconds"]), ""]
    atomic_write_text(out / "tables.md", "\n".join(parts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--sizes", default="28,56,112")
    r.add_argument("--variants", default="2,4,8,16")
    r.add_argument("--seeds", default="0,1,2")
    r.add_argument("--agents", default="oracle,bayes,mtrl0,mtrl-info,mtrl-bayes")
    r.add_argument("--marker", default="behind")
    r.add_argument("--walls", type=int, default=0)
    r.add_argument("--episodes", type=int, default=100)
    r.add_argument("--quality-episodes", type=int, default=300)
    r.add_argument("--vae-epochs", type=int, default=None)
    r.add_argument("--timeout", type=float, default=1800.0)
    r.add_argument("--note", default="")
    r.add_argument("--csv", default="stages.csv", help="another name lets a second process run beside")
    c = sub.add_parser("coverage")
    c.add_argument("--sizes", default="28,56,112")
    f = sub.add_parser("figures")
    for p in (r, c, f):
        p.add_argument("--out", default=str(ROOT / "results" / "scaling"))
        p.add_argument("--runs", default=str(ROOT / "runs" / "scaling"))
    a = ap.parse_args()
    {"run": cmd_run, "coverage": cmd_coverage, "figures": cmd_figures}[a.cmd](a)


if __name__ == "__main__":
    main()
