"""Agent and value-iteration throughput on BW-H.

    python benchmarks/agent_throughput.py [--readme]

* decisions/s and episodes/s of every registered agent for batch sizes 1 and 256 (env stepping
  included: this is what `mtrlx evaluate` costs); agents whose trained models are missing are
  skipped with the reason;
* value iteration (maps x sweeps per second, 28 x 28, 40 sweeps) of ``planning.value_iteration``
  (numpy, cache-blocked; and torch) beside a plain per-map loop (``planning.value_iteration_loop``:
  Python loop over maps, numpy within a map), measured in the same run.

``--readme`` replaces the "## Agent throughput" section of benchmarks/README.md (creating the file or
the section if missing) with the figures measured.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numpy as np

from mtrlx import planning
from mtrlx.errors import MtrlxError
from mtrlx.evaluate import evaluate, make_agent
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


def bench_agents(world_name: str, runs: Path, quick: bool, repeats: int) -> tuple[list[tuple], list[str]]:
    w = get_world(world_name)
    rows, skipped = [], []
    for name in agents.names():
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
        return planning.value_iteration_loop(*m)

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
    lines = [
        SECTION,
        "",
        "```bash",
        "python benchmarks/agent_throughput.py [--world bw-h] [--runs runs] [--repeats 3] [--readme]",
        "```",
        "",
        f"Measured by `{cmd}` on {platform.machine()} with {os.cpu_count()} cores (shared: load average "
        f"{os.getloadavg()[0]:.1f} when it finished; best of {repeats} runs), BW-H, default options, seed 0. "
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
        text = text[:start] + section + (text[nxt + 1 :] if nxt >= 0 else "")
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
    ap.add_argument("--readme", action="store_true", help="write the figures into benchmarks/README.md")
    args = ap.parse_args()
    agent_rows, skipped = bench_agents(args.world, args.runs, args.quick, args.repeats)
    vi_rows = bench_vi(args.maps, args.loop_maps, args.repeats)
    cmd = "python benchmarks/agent_throughput.py" + (" --readme" if args.readme else "")
    section = render(agent_rows, skipped, vi_rows, cmd, args.repeats)
    print(section)
    if args.readme:
        write_readme(section)
        print(f"wrote {README}")


if __name__ == "__main__":
    main()
