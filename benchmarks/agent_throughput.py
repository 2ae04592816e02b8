"""Agent and value-iteration throughput on BW-H.

    python benchmarks/agent_throughput.py [--readme]
    python benchmarks/agent_throughput.py --agents mtrl0,mtrl-alpha --batch 256 --baseline main [--readme]

* decisions/s and episodes/s of every registered agent for batch sizes 1 and 256 (env stepping
  included: this is what `mtrlx evaluate` costs); agents whose trained models are missing are
  skipped with the reason;
* value iteration (maps x sweeps per second, 28 x 28, 40 sweeps) of ``planning.value_iteration``
  (numpy, cache-blocked; and torch) beside a plain per-map loop (``planning.naive.value_iteration_loop``:
  Python loop over maps, numpy within a map), measured in the same run.

``--baseline REV`` also measures the agents as the git revision REV has them (its ``mtrlx`` package,
extracted with ``git archive`` into a temporary folder), each timing in a fresh process, the two
versions alternating, so before and after share the same machine and load; it writes both versions'
episode CSVs and reports whether they are byte-identical. ``--threads`` sets torch's threads (1, as
``mtrlx reproduce``'s workers; the model agents' Jacobian pass is several times slower with 2 threads
on a loaded 2-core machine).

``--readme`` replaces the "## Agent throughput" section of benchmarks/README.md (creating the file or
the section if missing) with the figures measured.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numpy as np

from mtrlx.errors import MtrlxError
from mtrlx.evaluate.runner import evaluate, make_agent
from mtrlx.planning import naive
from mtrlx.planning import valueiter as planning
from mtrlx.registry import agents, get_world

T = TypeVar("T")
SECTION = "## Agent throughput"
README = Path(__file__).resolve().parent / "README.md"


def best_time(fn: Callable[[], T], repeats: int) -> tuple[float, T]:
    """Best wall time of ``repeats`` runs (the machine is shared) and the last result."""
    best = float("inf")
    out = fn()  # warm run (imports, caches), not timed
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def bench_agents(
    world_name: str, runs: Path, quick: bool, repeats: int, names: list[str] | None = None
) -> tuple[list[tuple], list[str]]:
    w = get_world(world_name)
    rows, skipped = [], []
    for name in names or agents.names():
        try:
            make_agent(w, name, runs=runs, seed=0, options=None)
        except (MtrlxError, ImportError) as e:  # models not trained (DataError) or not built yet
            skipped.append(f"{name}: {type(e).__name__}: {e}")
            continue
        for B, episodes in ((1, 4 if quick else 20), (256, 64 if quick else 256)):
            dt, df = best_time(
                lambda B=B, n=episodes, a=name: evaluate(w, a, episodes=n, seed=0, runs=runs, batch_size=B),  # type: ignore[misc]
                repeats,
            )
            rows.append((name, B, episodes, int(df["steps"].sum()) / dt, episodes / dt, float(df["steps"].mean())))
    return rows, skipped


# ----------------------------------------------------------------------------- before / after


def child(args: argparse.Namespace) -> None:
    """One timing in this process (the ``mtrlx`` on PYTHONPATH): best of ``repeats`` after a warm run."""
    import torch

    torch.set_num_threads(args.threads)
    w = get_world(args.world)
    evaluate(w, args.agents, episodes=2, seed=0, runs=args.runs, batch_size=2)  # warm: imports, caches
    dt, df = float("inf"), None
    for _ in range(max(1, args.repeats)):
        t0 = time.perf_counter()
        df = evaluate(w, args.agents, episodes=args.episodes, seed=0, runs=args.runs, batch_size=args.batch)
        dt = min(dt, time.perf_counter() - t0)
    assert df is not None
    df.to_csv(args.csv, index=False)
    print(json.dumps({"seconds": dt, "steps": int(df["steps"].sum()), "length": float(df["steps"].mean())}))


def run_child(pythonpath: Path, agent: str, B: int, episodes: int, a: argparse.Namespace, csv: Path) -> dict:
    cmd = [sys.executable, __file__, "--child", "--world", a.world, "--runs", str(a.runs), "--agents", agent,
           "--batch", str(B), "--episodes", str(episodes), "--repeats", "1", "--threads", str(a.threads),
           "--csv", str(csv)]
    env = {**os.environ, "PYTHONPATH": str(pythonpath)}
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return dict(json.loads(out.strip().splitlines()[-1]))


def bench_baseline(a: argparse.Namespace) -> list[tuple]:
    """Rows (agent, B, episodes, baseline dec/s, current dec/s, speed-up, identical CSV)."""
    repo = Path(__file__).resolve().parent.parent
    rows = []
    with tempfile.TemporaryDirectory(prefix="mtrlx-baseline-") as tmp:
        base = Path(tmp) / "base"
        base.mkdir()
        archive = subprocess.run(["git", "-C", str(repo), "archive", a.baseline, "mtrlx"], check=True, capture_output=True)
        subprocess.run(["tar", "-x", "-C", str(base)], input=archive.stdout, check=True)
        for agent in a.agents.split(","):
            for B in a.batch_sizes:
                episodes = a.episodes or max(B, 20)
                best = {"before": float("inf"), "after": float("inf")}
                steps = 0
                csvs = {k: Path(tmp) / f"{agent}-{B}-{k}.csv" for k in best}
                for _ in range(max(1, a.repeats)):  # alternate, so both see the same load
                    for key, path in (("before", base), ("after", repo)):
                        res = run_child(path, agent, B, episodes, a, csvs[key])
                        best[key] = min(best[key], res["seconds"])
                        steps = res["steps"]
                same = csvs["before"].read_bytes() == csvs["after"].read_bytes()
                dps_b, dps_a = steps / best["before"], steps / best["after"]
                rows.append((agent, B, episodes, dps_b, dps_a, dps_a / dps_b, same))
    return rows


def render_baseline(rows: list[tuple], a: argparse.Namespace, cmd: str) -> str:
    rev = subprocess.run(["git", "rev-parse", "--short", a.baseline], capture_output=True, text=True).stdout.strip()
    lines = [
        f"Before ({a.baseline} = {rev}) and after (this tree), measured by `{cmd}` in one run, alternating, "
        f"each timing a fresh process (best of {a.repeats}), torch threads {a.threads}, {a.world}, seed 0; load "
        f"average {os.getloadavg()[0]:.1f} when it finished ({os.cpu_count()} cores, shared):",
        "",
        "| agent | B | episodes | before decisions/s | after decisions/s | speed-up | identical episode CSV |",
        "|---|---|---|---|---|---|---|",
    ]
    for agent, B, n, before, after, x, same in rows:
        lines.append(f"| {agent} | {B} | {n} | {before:,.0f} | {after:,.0f} | {x:.1f}x | {'yes' if same else 'NO'} |")
    return "\n".join(lines) + "\n"


def bench_vi(n_maps: int, n_loop: int, repeats: int) -> list[tuple[str, int, float, float]]:
    w = get_world("bw-h")
    rng = np.random.default_rng(0)
    cells = np.stack([w.cells(v) for v in range(w.n_variants)])[rng.integers(0, w.n_variants, n_maps)]
    cells[rng.random(cells.shape) < 0.05] = 2  # some walls so that bumps are exercised
    mdp = planning.mdp_from_cells(cells)
    def numpy_vi(m: planning.MDP) -> np.ndarray:
        return planning.value_iteration(*m, backend="numpy")

    def torch_vi(m: planning.MDP) -> np.ndarray:
        return planning.value_iteration(*m, backend="torch")

    def loop_vi(m: planning.MDP) -> np.ndarray:
        return naive.value_iteration_loop(*m)

    cases: list[tuple[str, Callable[[planning.MDP], np.ndarray], int]] = [
        ("value_iteration (numpy, blocked)", numpy_vi, n_maps),
        ("value_iteration (torch)", torch_vi, n_maps),
        ("per-map loop (numpy)", loop_vi, n_loop),
    ]
    out = []
    for label, fn, n in cases:
        sub = planning.MDP(*(x[:n] for x in mdp))
        dt, _ = best_time(lambda fn=fn, sub=sub: fn(sub), repeats)  # type: ignore[misc]
        out.append((label, n, n * planning.ITERS / dt, dt))
    return out


def render(agent_rows: list[tuple], skipped: list[str], vi_rows: list[tuple], cmd: str, repeats: int) -> str:
    import torch

    lines = [
        SECTION,
        "",
        "```bash",
        "python benchmarks/agent_throughput.py [--world bw-h] [--runs runs] [--repeats 3] [--threads 1] [--readme]",
        "python benchmarks/agent_throughput.py --agents mtrl0,mtrl-alpha --baseline REV [--batch 256] [--readme]",
        "```",
        "",
        f"Measured by `{cmd}` on {platform.machine()} with {os.cpu_count()} cores (shared: load average "
        f"{os.getloadavg()[0]:.1f} when it finished; best of {repeats} runs), BW-H, default options, seed 0, "
        f"torch threads {torch.get_num_threads()}. "
        "Decisions/s counts agent steps including the "
        "env's (what `mtrlx evaluate` costs); B is the number of episodes stepped together.",
        "",
        "| agent | B | episodes | decisions/s | episodes/s | mean length |",
        "|---|---|---|---|---|---|",
    ]
    for name, B, n, dps, eps, length in agent_rows:
        lines.append(f"| {name} | {B} | {n} | {dps:,.0f} | {eps:,.2f} | {length:.1f} |")
    if skipped:
        lines += ["", "Skipped (models not trained or not available):", ""] + [f"- {s}" for s in skipped]
    lines += [
        "",
        f"Value iteration, 28 x 28 maps, {planning.ITERS} sweeps (maps x sweeps per second):",
        "",
        "| implementation | maps | maps x sweeps / s | seconds |",
        "|---|---|---|---|",
    ]
    for label, n, rate, dt in vi_rows:
        lines.append(f"| {label} | {n} | {rate:,.0f} | {dt:.3f} |")
    rates = {label: rate for label, _, rate, _ in vi_rows}
    batched, torch_rate, loop = (rates[k] for k in (vi_rows[0][0], vi_rows[1][0], vi_rows[2][0]))
    lines += [
        "",
        f"The batched numpy sweep is {batched / loop:.1f}x the per-map loop and {batched / torch_rate:.1f}x torch "
        "here: the sweep is memory-bound, so running all 40 sweeps on a cache-sized block of maps "
        "(`planning.VI_BLOCK_CELLS`) beats threads; numpy is the default backend.",
    ]
    return "\n".join(lines) + "\n"


def write_readme(section: str) -> None:
    text = README.read_text() if README.exists() else "# Benchmarks\n"
    if SECTION in text:
        start = text.index(SECTION)
        nxt = text.find("\n## ", start + len(SECTION))
        text = text[:start] + section.rstrip("\n") + "\n\n" + (text[nxt + 1 :] if nxt >= 0 else "")
    else:
        text = text.rstrip("\n") + "\n\n" + section
    from mtrlx.io_utils import atomic_write_text

    atomic_write_text(README, text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", default="bw-h")
    ap.add_argument("--runs", type=Path, default=Path("runs"))
    ap.add_argument("--maps", type=int, default=5000, help="maps for the batched value iteration")
    ap.add_argument("--loop-maps", type=int, default=500, help="maps for the per-map loop baseline")
    ap.add_argument("--quick", action="store_true", help="fewer episodes (a smoke run)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per figure; the best is kept")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1: as mtrlx reproduce's workers)")
    ap.add_argument("--agents", default="", help="comma-separated agents (default: every registered one)")
    ap.add_argument("--baseline", default="", help="also time the agents at this git revision (before/after)")
    ap.add_argument("--batch", type=int, nargs="*", dest="batch_sizes", default=[256], help="B for --baseline")
    ap.add_argument("--episodes", type=int, default=0, help="episodes per timing for --baseline (default max(B, 20))")
    ap.add_argument("--readme", action="store_true", help="write the figures into benchmarks/README.md")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--csv", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        args.batch = args.batch_sizes[0]
        child(args)
        return
    import torch

    torch.set_num_threads(args.threads)
    cmd = "python benchmarks/agent_throughput.py" + "".join(
        f" {a}" for a in sys.argv[1:] if a != "--readme"
    ) + (" --readme" if args.readme else "")
    names = [n for n in args.agents.split(",") if n] or None
    agent_rows, skipped = bench_agents(args.world, args.runs, args.quick, args.repeats, names)
    vi_rows = bench_vi(args.maps, args.loop_maps, args.repeats)
    section = render(agent_rows, skipped, vi_rows, cmd, args.repeats)
    if args.baseline:
        section += "\n" + render_baseline(bench_baseline(args), args, cmd)
    print(section)
    if args.readme:
        write_readme(section)
        print(f"wrote {README}")


if __name__ == "__main__":
    main()
