"""Wall time and peak memory of ``mtrlx reproduce`` and each of its steps, as a table.

    python benchmarks/reproduce_timing.py                      # print results/timings.csv
    python benchmarks/reproduce_timing.py --timings results/quick/timings.csv
    python benchmarks/reproduce_timing.py --run --quick        # run a config first, then print
    python benchmarks/reproduce_timing.py --run --seeds 5 --workers 2 --results /tmp/bench
    python benchmarks/reproduce_timing.py --run --experiment experiments/ablations.toml --set episodes=20

The timings come from ``reproduce`` itself (``results/timings.csv``): per step its wall seconds
and the process's peak resident memory during the step. A step skipped by the resume logic shows
0 s in this run and, under ``when done``, what it cost when it was made (from its stamp), so the
cost of a full run can be read off a resumed one too.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd
from rich.console import Console
from rich.table import Table


def _num(x: object, fmt: str = "{:.1f}") -> str:
    try:
        v = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return ""
    return "" if v != v else fmt.format(v)


def print_timings(path: Path, console: Console, *, per_step: bool = True) -> None:
    if not path.exists():
        console.print(f"[red]{path}: not found (run `mtrlx reproduce` or pass --run)[/]")
        raise SystemExit(2)
    df = pd.read_csv(path, keep_default_na=False, dtype={"seed": str, "agent": str})
    for c in ("seconds", "peak_rss_mb", "original_seconds", "original_peak_rss_mb"):
        df[c] = pd.to_numeric(df[c], errors="coerce")
    total = df[df["step"] == "total"]
    steps = df[df["step"] != "total"]
    if per_step:
        t = Table("step", "world", "seed", "agent", "status", "seconds", "peak RSS MiB", "when done: s",
                  title=f"steps ({path})")
        for r in steps.itertuples():
            t.add_row(r.step, r.world, r.seed, r.agent, r.status, _num(r.seconds), _num(r.peak_rss_mb, "{:.0f}"),
                      _num(r.original_seconds))
        console.print(t)
    agg = steps.groupby("step", sort=False).agg(
        n=("step", "size"), done=("status", lambda s: int((s == "done").sum())), seconds=("seconds", "sum"),
        mean=("seconds", "mean"), cost=("original_seconds", "sum"), peak=("peak_rss_mb", "max"))
    t = Table("step", "count", "done", "seconds (this run)", "mean s", "seconds when done", "max peak RSS MiB",
              title="per kind of step")
    for r in agg.itertuples():
        t.add_row(str(r.Index), str(int(r.n)), str(int(r.done)), _num(r.seconds), _num(r.mean), _num(r.cost),
                  _num(r.peak, "{:.0f}"))
    console.print(t)
    if len(total):
        r = total.iloc[-1]
        console.print(
            f"total: {_num(r['seconds'])} s wall this run ({r['status']}), {_num(r['original_seconds'])} s of "
            f"step time when done, peak RSS {_num(r['peak_rss_mb'], '{:.0f}')} MiB (largest of any step / the parent)"
        )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timings", type=Path, default=None, help="timings.csv to print (default RESULTS/timings.csv)")
    ap.add_argument("--run", action="store_true", help="run the experiment with the options below first")
    ap.add_argument("--experiment", default=None, help="experiment file or name (default: reproduce; --quick: quick)")
    ap.add_argument("--set", action="append", default=[], help="KEY=VALUE override of the experiment file")
    ap.add_argument("--sweep", action="store_true", help="run it as `mtrlx sweep` (sweep table and figures)")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seeds", type=int)
    ap.add_argument("--episodes", type=int)
    ap.add_argument("--workers", type=int, default=0, help="0: one per CPU core (reproduce's default)")
    ap.add_argument("--threads", type=int)
    ap.add_argument("--seed", type=int)
    ap.add_argument("--runs", type=Path)
    ap.add_argument("--results", type=Path)
    ap.add_argument("--summary-only", action="store_true", help="only the per-kind table")
    a = ap.parse_args(argv)
    console = Console()
    results = a.results
    if a.run:
        from mtrlx.errors import MtrlxError
        from mtrlx.experiments import load_experiment, run

        values = {k: v for k, v in dict(seeds=a.seeds, episodes=a.episodes, threads=a.threads, seed=a.seed,
                                        workers=a.workers, runs=a.runs and str(a.runs),
                                        results=a.results and str(a.results)).items() if v is not None}
        try:
            exp = load_experiment(a.experiment or ("quick" if a.quick else "reproduce"), a.set, values)
            run(exp, "sweep" if a.sweep else "reproduce", progress="rich")
        except MtrlxError as e:
            console.print(f"[red]error:[/] {e}")
            sys.exit(2)
        results = exp.results
    results = results or (Path("results/quick") if a.quick else Path("results"))
    print_timings(a.timings or results / "timings.csv", console, per_step=not a.summary_only)


if __name__ == "__main__":
    main()
