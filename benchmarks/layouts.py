"""Layouts never seen in training: the model agents on the train and the held-out layouts of a family.

    nice -n 10 python benchmarks/layouts.py run --runs /tmp/layouts      # resumable, CSVs per run
    nice -n 10 python benchmarks/layouts.py run --runs /tmp/layouts-data --seeds --curve 64 --walks-per-layout 111
    python benchmarks/layouts.py report --runs /tmp/layouts --scaled /tmp/layouts-data  # .../layouts*
    python benchmarks/layouts.py unseen                                  # .../unseen_layouts/summary.md
    python benchmarks/layouts.py floor --runs /tmp/layouts               # .../layouts_floor.*: walls known

The family: ``mtrlx worlds generate --layouts 24 --test 6 --seed 5`` (28 x 28; each layout draws
its own walls with doorways and its marker site; 6 layouts, three twin pairs, held out), written to
``RUNS/worlds/lay24``. Per model seed (11, 12, 13) the default pipeline (``ensure_models``: 2000
random walks on the train layouts, the directed round where the data say they are thin,
``train-vae``, ``train-rbm``; guard: the dataset names no held-out layout), then each agent on
``--episodes`` episodes of ``--split train`` and ``--split test`` (evaluation seed = model seed, so
``x bayes`` is paired). ``bayes`` plans over all 24 files (test layouts included: the floor);
``mtrl-bayes [redraw=overlay,redraw_max=12]`` is the re-draw before 2026-12-24 (each state overlaid with
the seen map, its training walls kept, at most 12 hypotheses), ``[particles=0]`` re-draws without the particles' walls (the ablation of the
particles), ``[redraw_max=4]`` plans each re-draw over at most 4 hypotheses (the cheap end of the
cost bound); ``mtrl-info [posterior=vae]`` samples its maps from the encoder's posterior. Wall seconds per episode step are recorded per run (``timings.csv``): what a decision
costs, re-draws included.

The curve (``--curve 16 40 64 256``): families of that many layouts (8 held out each, seed 5), model
seed 11, the same agents on the test layouts, against ``oracle``, ``bayes`` (at most 62 hypotheses: up to
40 layouts) and ``bayes [walls known]`` (``walls_known_world``: the held-out layouts' walls with every
train marker-and-goals set, at any size). ``floor`` puts that floor beside ``bayes`` on the main
family's and the Done-when family's test episodes.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

OUT = ROOT / "results" / "generalisation"
SEEDS = (11, 12, 13)
REFERENCE = ("bayes", "oracle")
MODEL_AGENTS = ("mtrl-bayes", "mtrl-bayes [redraw=overlay,redraw_max=12]", "mtrl-bayes [particles=0]", "mtrl-bayes [redraw_max=4]",
                "mtrl-info", "mtrl-info [posterior=vae]")
#: Agents that sample maps and run value iteration at every replan: fewer episodes (CPU).
SAMPLING = ("mtrl-info", "mtrl-info [posterior=vae]")
CURVE = (16, 64, 256)
#: Random walks per train layout of the curve with data that grow with the family: the main family's
#: 2,000 walks over its 18 train layouts.
SCALED = 111
#: ``bayes`` told a held-out layout's walls, not its marker (``walls_known_world``): the curve's floor at
#: every size (``bayes`` over the files holds at most 62 hypotheses).
WALLS_KNOWN = "bayes [walls known]"


def family(runs: Path, n: int, test: int) -> Path:
    from mtrlx.worlds.layouts import LayoutParams, generate_layouts, write_family

    d = runs / "worlds" / f"lay{n}"
    if not (d / "world.toml").exists():
        write_family(generate_layouts(LayoutParams(height=28, width=28, layouts=n, test=test, seed=5)), d)
    return d


def _agent(world: Any, label: str, runs: Path, seed: int) -> Any:
    from mtrlx.agents.bayes import BayesAgent
    from mtrlx.evaluate.runner import make_agent

    if label == WALLS_KNOWN:
        return BayesAgent(walls_known_world(world), seed=seed)

    name, _, opt = label.partition(" [")
    options = dict(kv.split("=") for kv in opt.rstrip("]").split(",")) if opt else {}
    return make_agent(world, name, runs=runs, seed=seed,
                      options={k: int(v) if v.isdigit() else v for k, v in options.items()})


def _play(w: Any, label: str, runs: Path, seed: int, split: str, n: int, out: Path, timings: list[dict]) -> None:
    from mtrlx.evaluate.runner import evaluate, write_csv

    if out.exists():
        return
    agent = _agent(w, label, runs, seed)
    t0 = time.process_time()
    df = evaluate(w, label.split(" ")[0], episodes=n, seed=seed, runs=runs, split=split, agent=agent)
    cpu = time.process_time() - t0
    df.insert(1, "label", label)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_csv(df, out)
    timings.append({"world": w.name, "agent": label, "seed": seed, "split": split, "episodes": n,
                    "steps": int(df["steps"].sum()), "cpu_s": round(cpu, 2),
                    "ms_per_step": round(1000 * cpu / max(1, int(df["steps"].sum())), 3),
                    "redraw_builds": int(getattr(agent, "planner_builds", 0))})


def _trained(runs: Path, w: Any, seed: int, walks_per_layout: int | None = None) -> float:
    from mtrlx.data.collect import dataset_path, load_dataset
    from mtrlx.models.ensure import ensure_models

    t0 = time.time()
    walks = None if walks_per_layout is None else walks_per_layout * (w.n_variants - len(w.test))
    ensure_models(runs, w, seed, episodes=walks)
    ds = load_dataset(dataset_path(runs, w.name, seed), w)
    # the guard of every run: nothing trained on a held-out layout
    assert not set(ds.meta["variant_names"]) & set(w.test), "training data hold a test layout"
    assert len(ds.meta["variant_names"]) == w.n_variants - len(w.test)
    return time.time() - t0


def run(runs: Path, episodes: int, sample_episodes: int, seeds: tuple[int, ...], curve: tuple[int, ...],
        walks_per_layout: int | None = None) -> None:
    from mtrlx.io_utils import atomic_write_text
    from mtrlx.worlds.world import load_world

    jobs: list[tuple[Path, tuple[int, ...], tuple[str, ...], tuple[str, ...]]] = [
        (family(runs, 24, 6), seeds, REFERENCE + MODEL_AGENTS, ("train", "test"))]
    jobs += [(family(runs, n, 8), (11,), (("bayes",) if n <= 62 else ()) + ("oracle", WALLS_KNOWN, "mtrl-bayes"),
              ("test",)) for n in curve]
    for folder, ss, labels, splits in jobs:
        w = load_world(folder, name=folder.name)
        for seed in ss:
            # one timings file per (world, seed): runs of other seeds may write theirs at the same time
            tpath = runs / "timings" / f"{w.name}_seed{seed}.csv"
            old = pd.read_csv(tpath) if tpath.exists() else pd.DataFrame()
            timings: list[dict] = []
            train_s = _trained(runs, w, seed, walks_per_layout)
            if train_s > 1.0:  # 0 where the models were already there: the first run's figure stays
                timings.append({"world": w.name, "agent": "(train: collect + directed + train-vae + train-rbm)",
                                "seed": seed, "split": "train", "wall_s": round(train_s, 1)})
            for label in labels:
                for split in splits:
                    p = runs / "episodes" / f"{w.name}__{label.replace(' ', '_')}__seed{seed}_{split}.csv"
                    _play(w, label, runs, seed, split, sample_episodes if label in SAMPLING else episodes, p,
                          timings)
            print(f"{w.name} seed {seed} done", flush=True)
            if timings:
                tpath.parent.mkdir(parents=True, exist_ok=True)
                atomic_write_text(tpath, pd.concat([old, pd.DataFrame(timings)], ignore_index=True).to_csv(index=False))


def report(runs: Path, scaled: Path | None = None) -> None:
    from generalisation import markdown, table

    from mtrlx.io_utils import atomic_write_text

    t = table(runs, "lay24__*.csv")
    t = t[t["agent"] != WALLS_KNOWN].reset_index(drop=True)  # a floor: layouts_floor.md has it
    OUT.mkdir(parents=True, exist_ok=True)
    atomic_write_text(OUT / "layouts.csv", t.to_csv(index=False))
    c = curve_table(runs)
    if scaled is not None and (scaled / "episodes").exists():  # the curve with data that grow with the family
        c = pd.concat([c.assign(walks="2,000"), curve_table(scaled, main=False).assign(walks=f"{SCALED} per layout")],
                      ignore_index=True)
    parts = [pd.read_csv(f) for f in sorted((runs / "timings").glob("*.csv"))]
    tm = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()
    cost = _cost(tm)
    md = [markdown(t), "", "How the gap changes with the number of training layouts (model seed 11, test layouts):", "",
          _curve_md(c), "", "What a decision and a training run cost (CPU seconds on the loaded 2-core machine):", "",
          cost]
    atomic_write_text(OUT / "layouts.md", "\n".join(md) + "\n")
    if not c.empty:
        atomic_write_text(OUT / "layouts_curve.csv", c.to_csv(index=False))
    figure(t, c, OUT / "layouts.png")
    _provenance(OUT / "layouts_provenance.json", runs, {"seeds": sorted({int(x) for x in tm.get("seed", [])}),
                                                       "worlds": sorted(set(t["world"]))})
    print("\n".join(md))


def _provenance(path: Path, runs: Path, what: dict[str, Any]) -> None:
    """Where the files beside it came from: the command, its runs folder, the package versions and
    git commit of the report (the episode CSVs carry each run's agent options and seeds)."""
    import json

    from mtrlx.io_utils import atomic_write_text, provenance

    atomic_write_text(path, json.dumps({"command": " ".join(["python", *sys.argv]), "runs": str(runs), **what,
                                        **provenance()}, indent=2, sort_keys=True) + "\n")


def curve_table(runs: Path, main: bool = True) -> pd.DataFrame:
    rows = []
    held = {24: 6}  # the main family joins the curve at its own split; the curve's families hold out 8
    done = {int(f.name.split("__")[0][3:]) for f in (runs / "episodes").glob("lay*__oracle__seed11_test.csv")}
    for n in sorted(done | ({24} if main else set())):
        def mean(label: str, what: str, n: int = n) -> float:
            p = runs / "episodes" / f"lay{n}__{label}__seed11_test.csv"
            if not p.exists():
                return float("nan")
            d = pd.read_csv(p)
            return float((d["outcome"] == "success").mean() if what == "success" else d["steps"].mean())

        if np.isnan(mean("oracle", "steps")):
            continue
        rows.append({"layouts": n, "train_layouts": n - held.get(n, 8), "oracle": mean("oracle", "steps"),
                     "bayes": mean("bayes", "steps"), "walls_known": mean(WALLS_KNOWN.replace(" ", "_"), "steps"),
                     "mtrl_bayes": mean("mtrl-bayes", "steps"), "mtrl_bayes_success": mean("mtrl-bayes", "success")})
    c = pd.DataFrame(rows)
    if not c.empty:
        c["x_oracle"] = (c["mtrl_bayes"] / c["oracle"]).round(4)
        c["x_bayes"] = (c["mtrl_bayes"] / c["bayes"]).round(4)
        c["x_walls_known"] = (c["mtrl_bayes"] / c["walls_known"]).round(4)
    return c.round(3)


def _curve_md(c: pd.DataFrame) -> str:
    if c.empty:
        return "(not run: `run --curve`)"
    walks = "walks" in c.columns
    out = ["| layouts (train) |" + (" random walks |" if walks else "") + " oracle | bayes | bayes told the walls | "
           "mtrl-bayes | success | x oracle | x bayes | x bayes told the walls |",
           "|---|" + ("---|" if walks else "") + "---|---|---|---|---|---|---|---|"]
    f = lambda v, nd, none="–": none if np.isnan(v) else f"{v:.{nd}f}"  # noqa: E731
    for r in c.itertuples():
        w = f" {r.walks} |" if walks else ""
        out.append(f"| {r.layouts} ({r.train_layouts}) |{w} {r.oracle:.1f} | {f(r.bayes, 1)} | {f(r.walls_known, 1)} | "
                   f"{r.mtrl_bayes:.1f} | {r.mtrl_bayes_success:.3f} | {r.x_oracle:.3f} | "
                   f"{f(r.x_bayes, 3, '– (bayes holds 62 hypotheses)')} | {f(r.x_walls_known, 3)} |")
    return "\n".join(out)


def _cost(tm: pd.DataFrame) -> str:
    if tm.empty:
        return "(no timings)"
    out = ["| world | agent | split | runs | ms per step (mean) | re-draw planners built per episode | train wall s (mean) |",
           "|---|---|---|---|---|---|---|"]
    for (w, a, s), g in tm.groupby(["world", "agent", "split"], sort=False):
        ms = g["ms_per_step"].mean() if "ms_per_step" in g and g["ms_per_step"].notna().any() else np.nan
        builds = (g["redraw_builds"] / g["episodes"]).mean() if "redraw_builds" in g and g["episodes"].notna().any() else np.nan
        tr = g["wall_s"][g["wall_s"] > 1].mean() if "wall_s" in g and (g["wall_s"] > 1).any() else np.nan
        if pd.isna(ms) and pd.isna(tr):
            continue  # a training row of models that were already there: nothing measured
        f = lambda v, nd: "–" if pd.isna(v) else f"{v:.{nd}f}"  # noqa: E731
        out.append(f"| {w} | {a} | {s} | {len(g)} | {f(ms, 2)} | {f(builds, 2)} | {f(tr, 0)} |")
    return "\n".join(out)


def figure(t: pd.DataFrame, c: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mtrlx.io_utils import atomic_path

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    g = t[t["agent"] != "bayes"]
    agents = list(dict.fromkeys(g["agent"]))
    x = np.arange(len(agents))
    ax = axes[0]
    for j, (split, colour) in enumerate((("train", "#4c72b0"), ("test", "#dd8452"))):
        s = g[g["split"] == split].set_index("agent").reindex(agents)
        val = s["x_bayes"].to_numpy(float)
        err = np.abs(np.vstack([val - s["x_bayes_lo"].to_numpy(float), s["x_bayes_hi"].to_numpy(float) - val]))
        ax.bar(x + (j - 0.5) * 0.38, val, 0.38, yerr=np.nan_to_num(err), color=colour, label=f"{split} layouts", capsize=2)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(x, [a.replace(" [", "\n[").replace(",", ",\n") for a in agents], fontsize=6, rotation=25)
    ax.set_ylabel("mean length / bayes (paired)")
    ax.set_title("lay24: train vs held-out layouts, 3 model seeds (95% intervals)", fontsize=8)
    ax.legend(fontsize=7)
    ax = axes[1]
    if not c.empty:
        base = c[c["walks"] == "2,000"] if "walks" in c.columns else c
        ax.plot(base["train_layouts"], base["x_oracle"], "o-", label="mtrl-bayes / oracle (test layouts)")
        ax.plot(base["train_layouts"], base["x_walls_known"], "s-", label="mtrl-bayes / bayes told the walls")
        if "walks" in c.columns and len(base) < len(c):
            more = c[c["walks"] != "2,000"]
            ax.plot(more["train_layouts"], more["x_walls_known"], "D", color="C2",
                    label=f"... with {SCALED} walks per train layout")
        ax.set_xscale("log", base=2)
        ticks = sorted(set(c["train_layouts"].tolist()))
        ax.set_xticks(ticks, [str(v) for v in ticks])
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xlabel("training layouts")
        ax.set_ylabel("mean length / reference")
        ax.legend(fontsize=7)
    ax.set_title("the gap against the number of training layouts (model seed 11)", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def walls_known_world(w: Any) -> Any:
    """The hypotheses of the floor that knows a held-out layout's walls but not its marker: each
    held-out layout's walls with every object set (marker and goals: the coloured cells) that a
    train layout shows, weighted by how many train layouts show it. ``bayes`` over them is the best
    any agent that is not told where the marker is can do, given the walls."""
    from mtrlx.worlds.cells import EMPTY, RED, START, WALL
    from mtrlx.worlds.world import World

    cells = np.stack([w.cells(v) for v in range(w.n_variants)])
    test = [w.variant_names.index(t) for t in w.test]
    objects: dict[bytes, list[Any]] = {}
    for u in (v for v in range(w.n_variants) if v not in test):
        o = np.where(cells[u] >= RED, cells[u], EMPTY)
        objects.setdefault(o.tobytes(), [o, 0])[1] += 1
    maps, weights, done = [], [], set()
    for v in test:
        wall = cells[v] == WALL
        if wall.tobytes() in done:
            continue
        done.add(wall.tobytes())
        for o, n in objects.values():
            if not (wall & (o != EMPTY)).any():
                m = np.where(wall, WALL, o).astype(np.int8)
                m[w.start] = START
                maps.append(m)
                weights.append(n)
    p = np.array(weights, dtype=float)
    return World(name=f"{w.name}-walls-known", variants=np.stack(maps), variant_names=tuple(f"h{i:03d}" for i in range(len(maps))),
                 weights=p / p.sum(), start=w.start, max_steps=w.max_steps, view_size=w.view_size)


def floor(runs: Path, seeds: tuple[int, ...], unseen_world: Path) -> None:
    """``layouts_floor.{csv,md}``: ``bayes`` told the held-out layout's walls (not its marker) beside
    ``bayes`` over every file, on the same test episodes (the episode CSVs of ``run``, and the
    Done-when family of ``unseen``)."""
    from mtrlx.agents.bayes import BayesAgent
    from mtrlx.evaluate.runner import evaluate, write_csv
    from mtrlx.io_utils import atomic_write_text
    from mtrlx.worlds.world import load_world

    rows = []
    cases = [(runs / "worlds" / "lay24", s, runs / "episodes" / f"lay24__bayes__seed{s}_test.csv") for s in seeds]
    done = OUT / "unseen_layouts"
    if (unseen_world / "world.toml").exists():
        cases.append((unseen_world, 11, done / "lay2026__bayes__seed11_test.csv"))
    for folder, seed, ref in cases:
        w = load_world(folder, name=folder.name)
        b = pd.read_csv(ref)
        agent = BayesAgent(walls_known_world(w), seed=seed)
        f = evaluate(w, "bayes", episodes=len(b), seed=seed, agent=agent, split="test")
        assert (f["variant"].to_numpy() == b["variant"].to_numpy()).all(), "not the same episodes"
        if ref.parent == runs / "episodes":  # the curve's floor for the main family
            f.insert(1, "label", WALLS_KNOWN)
            write_csv(f, ref.parent / ref.name.replace("__bayes__", f"__{WALLS_KNOWN.replace(' ', '_')}__"))
        d = f["steps"].to_numpy(float) - b["steps"].to_numpy(float)
        rows.append({"world": w.name, "seed": seed, "episodes": len(b), "bayes": round(b["steps"].mean(), 3),
                     "walls_known": round(f["steps"].mean(), 3), "ratio": round(f["steps"].mean() / b["steps"].mean(), 4),
                     "episodes_that_differ": int((d != 0).sum()), "hypotheses": agent.world.n_variants})
    t = pd.DataFrame(rows)
    atomic_write_text(OUT / "layouts_floor.csv", t.to_csv(index=False))
    md = ["| family | model seed | test episodes | `bayes` (every file) | `bayes` told the walls only | ratio | episodes that differ | hypotheses |",
          "|---|---|---|---|---|---|---|---|"]
    md += [f"| {r.world} | {r.seed} | {r.episodes} | {r.bayes:.2f} | {r.walls_known:.2f} | {r.ratio:.4f} | "
           f"{r.episodes_that_differ} | {r.hypotheses} |" for r in t.itertuples()]
    atomic_write_text(OUT / "layouts_floor.md", "\n".join(md) + "\n")
    print("\n".join(md))


def unseen(folder: Path) -> None:
    """The Done-when check: ``mtrl-bayes`` against ``bayes`` on the same test episodes of a family made
    for it alone (the CSVs of the commands in ``results/generalisation/README.md``), paired."""
    from mtrlx.io_utils import atomic_write_text

    b = pd.read_csv(next(folder.glob("*__bayes__*_test.csv")))
    m = pd.read_csv(next(folder.glob("*__mtrl-bayes__*_test.csv")))
    assert (b["variant"].to_numpy() == m["variant"].to_numpy()).all(), "not the same episodes"
    d = m["steps"].to_numpy(float) - b["steps"].to_numpy(float)
    half = 1.96 * d.std(ddof=1) / np.sqrt(len(d))
    rows = ["| agent | episodes | success | mean length | x bayes | paired difference (95%) | fallback |",
            "|---|---|---|---|---|---|---|",
            f"| `bayes` (every file, the test layouts included: the floor) | {len(b)} | "
            f"{(b['outcome'] == 'success').mean():.3f} | {b['steps'].mean():.2f} | 1 | | |",
            f"| `mtrl-bayes` (default) | {len(m)} | {(m['outcome'] == 'success').mean():.3f} | {m['steps'].mean():.2f} | "
            f"{m['steps'].mean() / b['steps'].mean():.3f} | {d.mean():+.2f} [{d.mean() - half:+.2f}, {d.mean() + half:+.2f}] | "
            f"{m['fallback'].mean():.3f} |"]
    text = "\n".join(rows) + "\n"
    atomic_write_text(folder / "summary.md", text)
    _provenance(folder / "provenance.json", folder, {"episodes": len(m), "seed": int(m["seed"].iloc[0])})
    print(text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("run", "report", "unseen", "floor"))
    ap.add_argument("--runs", type=Path, default=Path("runs/layouts"))
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--sample-episodes", type=int, default=40, help="episodes of mtrl-info")
    ap.add_argument("--seeds", nargs="*", type=int, default=list(SEEDS), help="model seeds (a subset, to split the work)")
    ap.add_argument("--curve", nargs="*", type=int, default=[], help="also these families (16 64 256)")
    ap.add_argument("--walks-per-layout", type=int, default=None,
                    help=f"run: random walks per train layout (default: 2,000 in all; {SCALED}: the main family's share)")
    ap.add_argument("--scaled", type=Path, default=None, help="report: the runs folder of --walks-per-layout")
    ap.add_argument("--dir", type=Path, default=OUT / "unseen_layouts", help="unseen: the folder of the two CSVs")
    ap.add_argument("--unseen-world", type=Path, default=Path("/tmp/unseen/lay2026"),
                    help="floor: the Done-when family (results/generalisation/README.md)")
    a = ap.parse_args()
    if a.what == "run":
        run(a.runs, a.episodes, a.sample_episodes, tuple(a.seeds), tuple(a.curve), a.walks_per_layout)
    elif a.what == "unseen":
        unseen(a.dir)
    elif a.what == "floor":
        floor(a.runs, tuple(a.seeds), a.unseen_world)
    else:
        report(a.runs, a.scaled)


if __name__ == "__main__":
    main()
