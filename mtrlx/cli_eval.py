"""Episode commands: ``evaluate`` and ``render``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from .cli_base import RUNS_OPT, SEED_OPT, app, console, friendly, progress_bar

# ============================================================================ evaluate / render


@app.command("evaluate")
@friendly
def evaluate_cmd(
    agent: str = typer.Option(..., "--agent", "-a", help="Agent name (see `mtrlx agents list`)."),
    world: str = typer.Option(..., "--world", "-w", help="World name or folder."),
    episodes: int = typer.Option(500, "--episodes", "-n", help="Episodes to run."),
    seed: int = SEED_OPT,
    epsilon: float | None = typer.Option(None, "--epsilon", help="Exploration noise (agent default: 0.1)."),
    persist: int | None = typer.Option(None, "--persist", help="Replan every this many steps (tau)."),
    samples: int | None = typer.Option(None, "--samples", help="Posterior samples K (model agents)."),
    alpha: float | None = typer.Option(None, "--alpha", help="Exploration bonus scale (bonus agents)."),
    bonus_mode: str | None = typer.Option(None, "--bonus-mode", help="mtrl-alpha: max(R, B) or R + B (max|add)."),
    bonus_cells: str | None = typer.Option(None, "--bonus-cells", help="mtrl-alpha: bonus on unseen or all cells."),
    option: list[str] | None = typer.Option(None, "--option", "-o", help="Any other agent option, KEY=VALUE."),
    batch_size: int = typer.Option(100, "--batch-size", help="Episodes stepped together (part of the seed)."),
    out: Path | None = typer.Option(
        None, "--out", help="Episode CSV (default: results/episodes/<world>__<agent>__seed<k>.csv)."
    ),
    runs: Path = RUNS_OPT,
    record: int = typer.Option(0, "--record", help="Also write GIFs of the first N episodes (replayed one at a time)."),
) -> None:
    """Run an agent for many episodes; write the per-episode CSV and print a summary."""
    from .evaluate import episodes_path, evaluate, parse_options, summarize, summary_table, write_csv
    from .registry import get_world

    opts: dict[str, Any] = {}
    for k, v in (("epsilon", epsilon), ("persist", persist), ("samples", samples), ("alpha", alpha),
                 ("bonus_mode", bonus_mode), ("bonus_cells", bonus_cells)):
        if v is not None:  # only what was given: an agent's defaults stay its own
            opts[k] = v
    opts.update(parse_options(option or []))
    w = get_world(world)
    path = out or episodes_path(Path("results"), w.name, agent, seed)
    with progress_bar() as prog:
        task = prog.add_task(f"evaluate {agent} on {w.name}", total=episodes, status="")
        df = evaluate(
            w, agent, episodes=episodes, seed=seed, runs=runs, batch_size=batch_size, options=opts,
            progress=lambda n: prog.advance(task, n),
        )
    write_csv(df, path)
    console.print(summary_table(summarize(df)))
    console.print(f"wrote {path}")
    if record > 0:  # mtrlx.render: same env seeds; agent draws match the CSV only with --batch-size 1
        from .render import render_episode

        for e in range(min(record, episodes)):
            gif = Path("results/figures/episodes") / f"{w.name}__{agent}__seed{seed}__ep{e}.gif"
            s = render_episode(w, agent, gif, seed=seed, episode=e, runs=runs, options=opts)
            console.print(f"wrote {gif}: {s['steps']} steps, {s['outcome']}")


@app.command("render")
@friendly
def render_cmd(
    agent: str = typer.Option(..., "--agent", "-a", help="Agent name (see `mtrlx agents list`)."),
    world: str = typer.Option(..., "--world", "-w", help="World name or folder."),
    out: Path = typer.Option(..., "--out", help="A .gif (seen map | samples' mean | bonus, animated) or .png (path)."),
    seed: int = SEED_OPT,
    episode: int = typer.Option(0, "--episode", "-e", help="Episode index (as in `evaluate --batch-size 1`)."),
    option: list[str] | None = typer.Option(None, "--option", "-o", help="Agent option, KEY=VALUE."),
    scale: int = typer.Option(8, "--scale", help="Pixels per cell in the GIF."),
    runs: Path = RUNS_OPT,
) -> None:
    """Play one episode and draw it: an animated GIF or the path on the map."""
    from .evaluate import parse_options
    from .render import render_episode

    opts: dict[str, Any] = {}
    opts.update(parse_options(option or []))
    s = render_episode(world, agent, out, seed=seed, episode=episode, runs=runs, options=opts, scale=scale)
    console.print(f"wrote {out}: {s['world']} {s['agent']} variant {s['variant']}, {s['steps']} steps, {s['outcome']}")
