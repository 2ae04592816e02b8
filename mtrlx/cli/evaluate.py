"""Episode commands: ``evaluate`` and ``render``.

Both build the agent (which loads its models) before drawing anything, so a missing or stale model
is one line naming the command that makes it; ``evaluate --train-missing`` makes it instead.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from mtrlx.cli import checks as chk
from mtrlx.cli.base import (
    AGENT_OPT,
    RUNS_OPT,
    SEED_OPT,
    THREADS_OPT,
    WORLD_REQUIRED_OPT,
    LazyProgress,
    app,
    console,
    friendly,
    print_table,
    torch_threads,
    wrote,
)
from mtrlx.errors import DataError

#: as ``mtrlx.cli.models.DIRECTED_OPT`` (not imported from there: the command modules register in app's order)
DIRECTED_OPT = typer.Option(
    "auto", "--directed", help="With --train-missing: the directed collection round before training, auto (where the "
    "data's own rule says they are thin), off or always (mtrlx.models.directed).")

OPTION_HELP = "Any other agent option, KEY=VALUE (repeatable; `mtrlx agents list` names the agents)."


def gif_path(world: str, agent: str, seed: int, episode: int) -> Path:
    """Where ``render`` (without ``--out``) and ``evaluate --record`` put an episode's animation."""
    return Path("results/figures/episodes") / f"{world}__{agent}__seed{seed}__ep{episode}.gif"


def _agent_options(option: list[str] | None, **given: Any) -> dict[str, Any]:
    from mtrlx.evaluate.runner import parse_options

    opts = {k: v for k, v in given.items() if v is not None}  # only what was given: defaults stay the agent's
    opts.update(parse_options(option or []))
    return opts


def build_agent(w: Any, agent: str, *, runs: Path, seed: int, options: dict[str, Any], train_missing: bool = False,
                made: list[Path] | None = None, directed: str = "auto") -> Any:
    """The registry agent (its option checks and model loading run here); with ``train_missing``
    the models it lacks are collected and trained with the defaults first (``ensure_models``), and
    the files that wrote are appended to ``made`` (the command's last line names them too)."""
    from mtrlx.evaluate.runner import make_agent

    try:
        return make_agent(w, agent, runs=runs, seed=seed, options=options)
    except DataError as e:
        if not train_missing:
            if _models_missing(runs, w.name, seed):
                raise DataError(f"{e}; or rerun with --train-missing") from None
            raise
        from mtrlx.cli.models import ensure_models

        new = ensure_models(runs, w, seed, directed)
        if not new:  # nothing was missing: the fault is another one (stale or damaged model)
            raise
        if made is not None:
            made.extend(new)
        return make_agent(w, agent, runs=runs, seed=seed, options=options)


def _models_missing(runs: Path, world: str, seed: int) -> bool:
    from mtrlx.models.checkpoint import rbm_path, tuned_vae_path, vae_path

    return not all(p.exists() for p in (vae_path(runs, world, seed), rbm_path(runs, world, seed),
                                        tuned_vae_path(runs, world, seed)))


@app.command("evaluate")
@friendly
def evaluate_cmd(
    agent: str = AGENT_OPT,
    world: str = WORLD_REQUIRED_OPT,
    episodes: int = typer.Option(500, "--episodes", "-n", help="Episodes to run."),
    seed: int = SEED_OPT,
    epsilon: float | None = typer.Option(None, "--epsilon", help="Exploration noise in [0, 1] (agent default: 0.1)."),
    persist: int | None = typer.Option(None, "--persist", help="Replan every this many steps, tau (agent default: 3)."),
    samples: int | None = typer.Option(None, "--samples", help="Posterior samples K (model agents; default 10)."),
    alpha: float | None = typer.Option(None, "--alpha", help="Exploration bonus scale, >= 0 (bonus agents)."),
    bonus_mode: str | None = typer.Option(None, "--bonus-mode", help="mtrl-alpha: max(R, B) or R + B (max|add)."),
    bonus_cells: str | None = typer.Option(None, "--bonus-cells", help="mtrl-alpha: bonus on unseen or all cells."),
    option: list[str] | None = typer.Option(None, "--option", "-o", help=OPTION_HELP),
    batch_size: int = typer.Option(100, "--batch-size", help="Episodes stepped together (part of the seed)."),
    out: Path | None = typer.Option(
        None, "--out", help="Episode CSV (default: results/episodes/<world>__<agent spec>__seed<k>.csv, e.g. mtrl0[posterior=likelihood])."
    ),
    runs: Path = RUNS_OPT,
    record: int = typer.Option(0, "--record", help="Also write GIFs of the first N episodes (replayed one at a time)."),
    train_missing: bool = typer.Option(
        False, "--train-missing", help="Collect and train the models a model agent lacks (default settings) first."),
    directed: str = DIRECTED_OPT,
    threads: int | None = THREADS_OPT,
    explain: bool = typer.Option(False, "--explain", help="Print the full legend of the intervals under the summary."),
    split: str = typer.Option("all", "--split", help="Variants the episodes draw from: all, train or test (world.toml test)."),
) -> None:
    """Run an agent for many episodes; write the per-episode CSV and print a summary."""
    from mtrlx.evaluate.runner import episodes_path, evaluate, summarize, summary_table, write_csv
    from mtrlx.models.directed import check_mode
    from mtrlx.registry import get_world

    check_mode("--directed", directed)
    chk.seed("--seed", seed)
    chk.at_least("--episodes", episodes, 1)
    chk.probability("--epsilon", epsilon)
    chk.at_least("--persist", persist, 1)
    chk.at_least("--samples", samples, 1)
    chk.at_least("--alpha", alpha, 0)
    chk.at_least("--batch-size", batch_size, 1)
    chk.at_least("--record", record, 0)
    chk.in_dir("--runs", runs)
    if train_missing:
        chk.out_dir("--runs", runs)
    chk.out_file("--out", out, (".csv",))
    chk.one_of("--split", split, ("all", "train", "test"))
    n = chk.threads_from_env(threads)
    opts = _agent_options(option, epsilon=epsilon, persist=persist, samples=samples, alpha=alpha,
                          bonus_mode=bonus_mode, bonus_cells=bonus_cells)
    w = get_world(world)
    w.split_weights(split)  # --split test on a world without a split: one line, before any work
    # Named like reproduce's files: options that differ from the agent's defaults are part of the
    # name (mtrl0[posterior=likelihood]), so a variant never overwrites the default run's CSV.
    from mtrlx.experiments.agents import AgentSpec, resolve

    label = resolve(AgentSpec.make(agent, opts)).label
    path = out or episodes_path(Path("results"), w.name, label, seed, split)
    chk.out_file("--out", path)
    with torch_threads(n):
        trained: list[Path] = []
        ag = build_agent(w, agent, runs=runs, seed=seed, options=opts, train_missing=train_missing, made=trained,
                         directed=directed)
        with LazyProgress(f"evaluate {agent} on {w.name}", episodes) as bar:
            df = evaluate(w, agent, episodes=episodes, seed=seed, runs=runs, batch_size=batch_size, options=opts,
                          progress=bar.advance, agent=ag, split=split)
        write_csv(df, path)
        written = [*trained, path]
        if record > 0:  # mtrlx.analysis.render: same env seeds; agent draws match the CSV only with --batch-size 1
            from mtrlx.analysis.render import render_episode

            for e in range(min(record, episodes)):
                gif = gif_path(w.name, agent, seed, e)
                render_episode(w, agent, gif, seed=seed, episode=e, runs=runs, options=opts)
                written.append(gif)
    print_table(summary_table(summarize(df), explain=explain))
    wrote(written)


@app.command("render")
@friendly
def render_cmd(
    agent: str = AGENT_OPT,
    world: str = WORLD_REQUIRED_OPT,
    out: Path | None = typer.Option(
        None, "--out", help="A .gif (seen map | samples' mean | bonus, animated) or .png (path on the map); default "
        "results/figures/episodes/<world>__<agent>__seed<k>__ep<e>.gif."),
    seed: int = SEED_OPT,
    episode: int = typer.Option(0, "--episode", "-e", help="Episode index, >= 0 (as in `evaluate --batch-size 1`)."),
    option: list[str] | None = typer.Option(None, "--option", "-o", help=OPTION_HELP),
    scale: int = typer.Option(8, "--scale", help="Pixels per cell in the GIF."),
    runs: Path = RUNS_OPT,
    threads: int | None = THREADS_OPT,
) -> None:
    """Play one episode and draw it: an animated GIF or the path on the map."""
    from mtrlx.analysis.render import render_episode
    from mtrlx.registry import get_world

    chk.seed("--seed", seed)
    chk.at_least("--episode", episode, 0)
    chk.at_least("--scale", scale, 1)
    chk.in_dir("--runs", runs)
    chk.out_file("--out", out, (".gif", ".png"))
    n = chk.threads_from_env(threads)
    opts = _agent_options(option)
    w = get_world(world)
    dest = out or gif_path(w.name, agent, seed, episode)
    with torch_threads(n):
        ag = build_agent(w, agent, runs=runs, seed=seed, options=opts)  # its faults before any drawing
        s = render_episode(w, agent, dest, seed=seed, episode=episode, runs=runs, options=opts, scale=scale, agent=ag)
    console.print(f"{s['world']} {s['agent']} variant {s['variant']}: {s['steps']} steps, {s['outcome']}",
                  highlight=False)
    wrote([dest])
