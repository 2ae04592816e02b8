"""``mtrlx reproduce`` and ``mtrlx sweep``: thin wrappers over ``mtrlx.experiments``.

Both read an experiment file (``experiments/reproduce.toml`` by default for reproduce), apply
``--set KEY=VALUE`` and the shorthand options, check everything, then run the task graph on the
chosen executor.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from mtrlx.cli.base import app, console, friendly

SET_OPT = typer.Option(None, "--set", "-s", help="Override a key of the experiment file, KEY=VALUE (dotted for tables: vae.epochs=5); repeatable.")
EXECUTOR_OPT = typer.Option(None, "--executor", help="local (processes on this machine; the default) or dask (an existing Dask cluster, see --scheduler).")
SCHEDULER_OPT = typer.Option(None, "--scheduler", help="Dask scheduler address, tcp://HOST:PORT (with --executor dask; workers must share the runs/results folders).")
WORKERS_OPT = typer.Option(None, "--workers", "-j", help="Local worker processes; 0: one per CPU core (the default), 1: this process only.")
FORCE_OPT = typer.Option(None, "--force", help="Redo these kinds of step even if fresh (e.g. evaluate; all).")
FRESH_OPT = typer.Option(False, "--fresh", help="Recompute committed outputs (tracked by git) instead of reusing them.")
THREADS_OPT = typer.Option(None, "--threads", help="Torch threads per process (default 1: more only spin at this network size).")
BASE_SEED_OPT = typer.Option(None, "--seed", help="Base seed: seeds are SEED .. SEED+SEEDS-1 (default: the file's).")
EXP_RUNS_OPT = typer.Option(None, "--runs", help="Datasets and models folder (default: the file's).")
EXP_RESULTS_OPT = typer.Option(None, "--results", help="Episode CSVs, figures and the report or SWEEP.md (default: the file's).")


def _names(values: list[str] | None) -> list[str] | None:
    if not values:
        return None
    return [n.strip() for v in values for n in v.split(",") if n.strip()]


def _agents(values: list[str] | None) -> list[str] | None:
    from mtrlx.experiments.agents import split_specs

    if not values:
        return None
    return [s for v in values for s in split_specs(v)]


def _run(mode: str, experiment: str, sets: list[str] | None, values: dict[str, Any], fields: dict[str, Any]) -> None:
    from mtrlx.experiments import load_experiment, run

    exp = load_experiment(experiment, sets or (), {k: v for k, v in values.items() if v is not None},
                          **{k: v for k, v in fields.items() if v is not None})
    recs = run(exp, mode, progress="rich")
    done = sum(r["status"] == "done" for r in recs)
    main = exp.results / ("REPORT.md" if mode == "reproduce" else "SWEEP.md")
    extra = "" if mode == "reproduce" else f", table: {exp.results / 'sweep.csv'}"
    console.print(f"{done} steps done, {len(recs) - done} skipped; {mode}: {main}{extra}, "
                  f"timings: {exp.results / 'timings.csv'}", soft_wrap=True)


def _run_controls(seed: int | None, runs: Path | None, results: Path | None, workers: int | None,
                  threads: int | None, executor: str | None, scheduler: str | None, force: list[str] | None,
                  fresh: bool) -> tuple[dict[str, Any], dict[str, Any]]:
    """The options reproduce and sweep share, checked before any work, as (file values, run fields)."""
    from mtrlx.cli import checks as chk

    chk.seed("--seed", seed)
    chk.at_least("--threads", threads, 1)
    chk.at_least("--workers", workers, 0)
    chk.out_dir("--runs", runs)
    chk.out_dir("--results", results)
    if executor == "dask":  # the file's executor is checked when the executor is made, still before any task
        from mtrlx.errors import require_extra

        require_extra("dask", "--executor dask", ("distributed",))
    values = {"seed": seed, "runs": None if runs is None else str(runs),
              "results": None if results is None else str(results), "workers": workers, "threads": threads}
    fields = {"executor": executor, "scheduler": scheduler, "fresh": fresh, "force": tuple(_names(force) or ())}
    return values, fields


@app.command("reproduce")
@friendly
def reproduce_cmd(
    experiment: str | None = typer.Option(None, "--experiment", "-x", help="Experiment file or committed name (default: reproduce, i.e. experiments/reproduce.toml)."),
    quick: bool = typer.Option(False, "--quick", help="The smoke run experiments/quick.toml (1 seed, 10 episodes, short training; runs/quick, results/quick)."),
    sets: list[str] | None = SET_OPT,
    seeds: int | None = typer.Option(None, "--seeds", help="Independent seeds (collect + train + evaluate each)."),
    episodes: int | None = typer.Option(None, "--episodes", "-n", help="Evaluation episodes per seed and agent row."),
    worlds: list[str] | None = typer.Option(None, "--worlds", help="Worlds, comma-separated."),
    agents: list[str] | None = typer.Option(None, "--agents", help="Agent rows, comma-separated specs: NAME or NAME[KEY=VALUE,...]."),
    seed: int | None = BASE_SEED_OPT,
    collect_episodes: int | None = typer.Option(None, "--collect-episodes", help="Random episodes collected per seed."),
    vae_epochs: int | None = typer.Option(None, "--vae-epochs", help="VAE training epochs."),
    runs: Path | None = EXP_RUNS_OPT,
    results: Path | None = EXP_RESULTS_OPT,
    figures: bool | None = typer.Option(None, "--figures/--no-figures", help="Draw the figures (default: the file's)."),
    workers: int | None = WORKERS_OPT,
    threads: int | None = THREADS_OPT,
    executor: str | None = EXECUTOR_OPT,
    scheduler: str | None = SCHEDULER_OPT,
    force: list[str] | None = FORCE_OPT,
    fresh: bool = FRESH_OPT,
) -> None:
    """Run the experiment file (collect, train VAE and RBM, evaluate every agent row, figures, report); resumable."""
    from mtrlx.cli import checks as chk
    from mtrlx.errors import MtrlxError

    for flag, v in (("--seeds", seeds), ("--episodes", episodes), ("--collect-episodes", collect_episodes),
                    ("--vae-epochs", vae_epochs)):
        chk.at_least(flag, v, 1)
    values, fields = _run_controls(seed, runs, results, workers, threads, executor, scheduler, force, fresh)
    if quick and experiment:
        raise MtrlxError("--quick runs experiments/quick.toml; give either --quick or --experiment")
    name = "quick" if quick else (experiment or "reproduce")
    values.update({"seeds": seeds, "episodes": episodes, "worlds": _names(worlds), "agents": _agents(agents),
                   "collect.episodes": collect_episodes, "vae.epochs": vae_epochs, "figures": figures})
    _run("reproduce", name, sets, values, fields)


@app.command("sweep")
@friendly
def sweep_cmd(
    file: str = typer.Argument(..., help="Experiment file with option grids (e.g. experiments/ablations.toml)."),
    sets: list[str] | None = SET_OPT,
    seed: int | None = BASE_SEED_OPT,
    runs: Path | None = EXP_RUNS_OPT,
    results: Path | None = EXP_RESULTS_OPT,
    workers: int | None = WORKERS_OPT,
    threads: int | None = THREADS_OPT,
    executor: str | None = EXECUTOR_OPT,
    scheduler: str | None = SCHEDULER_OPT,
    force: list[str] | None = FORCE_OPT,
    fresh: bool = FRESH_OPT,
) -> None:
    """Evaluate every cell of an experiment's option grid (one model per world and seed, shared), then
    write sweep.csv (per-seed summaries), ablation figures and SWEEP.md; resumable."""

    values, fields = _run_controls(seed, runs, results, workers, threads, executor, scheduler, force, fresh)
    _run("sweep", file, sets, values, fields)
