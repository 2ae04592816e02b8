"""The ``mtrlx`` command line: thin Typer wrappers over importable functions.

Every command catches the project's own errors and prints them as one line, exit code 2.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import typer
from rich.console import Console
from rich.markup import escape

from .errors import MtrlxError

app = typer.Typer(
    add_completion=False, no_args_is_help=True,
    help="mtrlx: multi-task RL with deep generative models. Collect, train, evaluate, reproduce the paper.",
)
worlds_app = typer.Typer(no_args_is_help=True, help="List, show and export worlds.")
agents_app = typer.Typer(no_args_is_help=True, help="List agents.")
app.add_typer(worlds_app, name="worlds")
app.add_typer(agents_app, name="agents")

console = Console()
err_console = Console(stderr=True)
F = TypeVar("F", bound=Callable[..., Any])

RUNS_OPT = typer.Option(Path("runs"), "--runs", help="Folder of collected data and trained models.")
SEED_OPT = typer.Option(0, "--seed", help="Random seed; the same seed gives the same output.")


def friendly(fn: F) -> F:
    """Turn project errors (and a few user-caused OS errors) into one line on stderr and exit code 2."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except MtrlxError as e:
            # escape: messages quote file contents and paths, which may hold "[...]" rich markup
            err_console.print(f"[bold red]error:[/] {escape(str(e))}", highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            err_console.print("[bold red]interrupted[/] (finished outputs are kept; rerun to resume)")
            raise typer.Exit(130) from None

    return wrapper  # type: ignore[return-value]


def progress_bar() -> Any:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"), TimeElapsedColumn(), console=err_console, transient=False,
    )


# ============================================================================ worlds


@worlds_app.command("list")
@friendly
def worlds_list() -> None:
    """List the registered worlds."""
    from rich.table import Table

    from .registry import get_world, worlds

    t = Table("name", "size", "variants", "start", "description")
    for name in worlds.names():
        try:
            w = get_world(name)
            t.add_row(name, f"{w.shape[0]}x{w.shape[1]}", ", ".join(w.variant_names), str(w.start), w.description)
        except MtrlxError as e:
            t.add_row(name, "-", "-", "-", f"[red]{e}[/]")
    console.print(t)


@worlds_app.command("show")
@friendly
def worlds_show(
    name: str = typer.Argument(..., help="World name or folder."),
    variant: str | None = typer.Option(None, "--variant", "-v", help="Variant index or name (default: all)."),
    png: Path | None = typer.Option(None, "--png", help="Also write an upscaled PNG like the paper's figure."),
    scale: int = typer.Option(16, "--scale", help="Pixels per cell in the PNG."),
) -> None:
    """Draw a world's variants in the terminal in colour."""
    from .figures import draw_world_terminal, world_figure
    from .registry import get_world

    w = get_world(name)
    vs = _variant_indices(w, variant)
    for v in vs:
        console.print(f"[bold]{w.name}[/] variant {v} ({w.variant_names[v]})")
        console.print(draw_world_terminal(w.variants[v]))
    if png is not None:
        world_figure(w, vs, png, scale=scale)
        console.print(f"wrote {png}")


def _variant_indices(w: Any, variant: str | None) -> list[int]:
    if variant is None:
        return list(range(w.n_variants))
    if variant.isdigit() and int(variant) < w.n_variants:
        return [int(variant)]
    if variant in w.variant_names:
        return [w.variant_names.index(variant)]
    raise MtrlxError(f"world {w.name} has no variant {variant!r} (variants: {', '.join(w.variant_names)})")


@worlds_app.command("export")
@friendly
def worlds_export(
    name: str = typer.Argument(..., help="World name or folder."),
    fmt: str = typer.Option("png", "--format", "-f", help="png or txt."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Destination folder (default: <name>-<format>)."),
) -> None:
    """Write a world's variants in another file format (into a folder of its own)."""
    from .registry import get_world
    from .world import export_world

    w = get_world(name)
    dest = out or Path(f"{w.name}-{fmt}")
    if w.path is not None and dest.resolve() == w.path:
        raise MtrlxError(f"{dest}: refusing to export into the world's own folder (one stem in both forms is refused)")
    for p in export_world(w, dest, fmt):
        console.print(f"wrote {p}")


@worlds_app.command("generate")
@friendly
def worlds_generate(
    out: Path = typer.Option(..., "--out", "-o", help="World folder to write (refused if it holds world files, unless --force)."),
    size: int = typer.Option(28, "--size", help="Height and width (28, 56, 112, ...); --height/--width override."),
    height: int | None = typer.Option(None, "--height", help="Rows (default: --size)."),
    width: int | None = typer.Option(None, "--width", help="Columns (default: --size)."),
    variants: int = typer.Option(2, "--variants", "-V", help="Variants, 2..16 (one goal block per variant)."),
    marker: str = typer.Option("on-the-way", "--marker", help="Marker placement: on-the-way, behind or side."),
    walls: int = typer.Option(0, "--walls", help="Interior walls with doorways (0: none; -1: one per 28 rows)."),
    goal_size: int | None = typer.Option(None, "--goal-size", help="Goal block side (default: 3 per 28 cells)."),
    max_steps: int | None = typer.Option(None, "--max-steps", help="Episode limit (default: 200 x (H + W) / 56)."),
    seed: int = SEED_OPT,
    force: bool = typer.Option(False, "--force", help="Replace the world files already in --out."),
) -> None:
    """Generate a world of the marker-goals family (mtrlx.generate): checked, reproducible, any size."""
    from .generate import FamilyParams, generate_world

    p = FamilyParams(height=height or size, width=width or size, variants=variants, marker=marker, walls=walls,
                     goal_size=goal_size, max_steps=max_steps, seed=seed)
    files = generate_world(p, out, force=force)
    console.print(f"wrote {out}: {p.height}x{p.width}, {p.variants} variants, {len(files)} files")


# ============================================================================ agents


@agents_app.command("list")
@friendly
def agents_list() -> None:
    """List the registered agents."""
    from rich.table import Table

    from .registry import agents

    t = Table("name", "description")
    for name in agents.names():
        try:
            obj = agents.get(name)
            doc = (obj.__doc__ or "").strip().splitlines()[0] if obj.__doc__ else ""
        except Exception as e:  # listing must not die on one broken agent
            doc = f"[red]unavailable: {e}[/]"
        t.add_row(name, doc)
    console.print(t)


# ============================================================================ collect


@app.command("collect")
@friendly
def collect_cmd(
    world: str = typer.Option("bw-h", "--world", "-w", help="World name or folder."),
    episodes: int | None = typer.Option(None, "--episodes", "-n", help="Random episodes to collect (default: CollectConfig.episodes)."),
    seed: int = SEED_OPT,
    runs: Path = RUNS_OPT,
    out: Path | None = typer.Option(None, "--out", help="Dataset file (default: RUNS/<world>/dataset_seed<k>.npz)."),
    persistence: float | None = typer.Option(
        None, "--persistence", help="Probability of repeating the last action (0: the paper's uniform walk; "
        "default: CollectConfig.persistence)."),
) -> None:
    """Collect end-of-episode seen maps with the random collector (random actions, never off the grid)."""
    from .collect import CollectConfig, collect, dataset_path, save_dataset
    from .registry import get_world

    w = get_world(world)
    episodes = episodes if episodes is not None else CollectConfig().episodes
    pers = persistence if persistence is not None else CollectConfig().persistence
    path = out or dataset_path(runs, w.name, seed)
    with progress_bar() as prog:
        task = prog.add_task(f"collect {w.name}", total=episodes, status="")
        ds = collect(w, episodes, seed, persistence=pers, progress=lambda n: prog.advance(task, n))
    save_dataset(ds, path)
    console.print(
        f"wrote {path}: {len(ds)} episodes, mean length {ds.lengths.mean():.1f}, "
        f"variants {dict(zip(w.variant_names, map(int, (ds.variants[:, None] == range(w.n_variants)).sum(0)), strict=True))}"
    )


# ============================================================================ models (train-vae, train-rbm)


def _epoch_progress(prog: Any, task: Any, key: str) -> Callable[[int, int, dict[str, float]], None]:
    def cb(done: int, total: int, vals: dict[str, float]) -> None:
        prog.update(task, completed=done, total=total, status=f"{key} {vals.get(key, float('nan')):.3f}")

    return cb


@app.command("train-vae")
@friendly
def train_vae_cmd(
    world: str = typer.Option("bw-h", "--world", "-w", help="World name or folder."),
    seed: int = SEED_OPT,
    runs: Path = RUNS_OPT,
    epochs: int | None = typer.Option(None, "--epochs", help="Training epochs (default: VAEConfig.epochs)."),
    lr: float | None = typer.Option(None, "--lr", help="Adam learning rate."),
    batch_size: int | None = typer.Option(None, "--batch-size", help="Minibatch size."),
    latent_dim: int | None = typer.Option(None, "--latent-dim", help="Latent dimension."),
    recon_sigma: float | None = typer.Option(None, "--recon-sigma", help="Reconstruction sigma."),
) -> None:
    """Train the masked VAE on RUNS/<world>/dataset_seed<k>.npz; writes vae_seed<k>.pt/.json."""
    from dataclasses import replace

    from .models.train import train_vae_for
    from .models.vae import VAEConfig
    from .registry import get_world

    w = get_world(world)
    over: dict[str, Any] = {k: v for k, v in dict(epochs=epochs, lr=lr, batch_size=batch_size, latent_dim=latent_dim,
                                                  recon_sigma=recon_sigma).items() if v is not None}
    cfg = replace(VAEConfig(), **over)
    cfg.validate()
    with progress_bar() as prog:
        task = prog.add_task(f"train-vae {w.name} seed {seed}", total=cfg.epochs, status="")
        _, hist, path = train_vae_for(runs, w, seed, cfg, _epoch_progress(prog, task, "loss"))
    console.print(f"wrote {path}: final loss {hist['loss'][-1]:.2f} in {hist['seconds']:.1f}s")


@app.command("train-rbm")
@friendly
def train_rbm_cmd(
    world: str = typer.Option("bw-h", "--world", "-w", help="World name or folder."),
    seed: int = SEED_OPT,
    runs: Path = RUNS_OPT,
    epochs: int | None = typer.Option(None, "--epochs", help="CD epochs per restart (default: RBMConfig.epochs)."),
    lr: float | None = typer.Option(None, "--lr", help="CD learning rate."),
    sigma: float | None = typer.Option(None, "--sigma", help="Fixed visible sigma."),
    n_hidden: int | None = typer.Option(None, "--hidden", help="Hidden units (default: ceil(log2(variants)))."),
    k: int | None = typer.Option(None, "--cd-k", help="Gibbs steps of CD-k."),
    restarts: int | None = typer.Option(None, "--restarts", help="Independent fits; the best likelihood is kept."),
) -> None:
    """Fit the RBM to the VAE's codes of the dataset; writes rbm_seed<k>.pt/.json."""
    from dataclasses import replace

    from .models.rbm import RBMConfig
    from .models.train import train_rbm_for
    from .registry import get_world

    w = get_world(world)
    over: dict[str, Any] = {kk: v for kk, v in dict(epochs=epochs, lr=lr, sigma=sigma, n_hidden=n_hidden, k=k,
                                                    restarts=restarts).items() if v is not None}
    cfg = replace(RBMConfig(), **over)
    cfg.validate()
    with progress_bar() as prog:
        task = prog.add_task(f"train-rbm {w.name} seed {seed}", total=cfg.epochs * cfg.restarts, status="")
        _, hist, path = train_rbm_for(runs, w, seed, cfg, _epoch_progress(prog, task, "loglik"))
    cal = hist["calibration"]
    console.print(
        f"wrote {path}: log-likelihood {hist['log_likelihood'][-1]:.3f} (restart {hist['best_restart']}), "
        f"{cal['informative']} informative / {cal['uninformative']} uninformative codes, "
        f"state frequencies {[round(f, 3) for f in cal['state_frequencies']]}, {hist['seconds']:.1f}s"
    )


@app.command("model-quality")
@friendly
def model_quality_cmd(
    world: str = typer.Option("bw-h", "--world", "-w", help="World name or folder."),
    seeds: list[int] = typer.Option([0, 1, 2], "--seeds", help="Seeds to measure (repeat the option or list them)."),
    runs: Path = RUNS_OPT,
    train: bool = typer.Option(True, "--train/--no-train", help="Collect and train missing models with the defaults."),
    out: Path = typer.Option(Path("results/models/quality.csv"), "--out", help="CSV to merge the rows into."),
) -> None:
    """Measure decoded-map accuracy and informed/uninformed posteriors of trained models."""
    from rich.table import Table

    from .models.quality import quality_rows, write_quality_csv
    from .registry import get_world

    w = get_world(world)
    rows = quality_rows(runs, w, list(seeds), train=train)
    write_quality_csv(rows, out)
    cols = ["world", "seed", "posterior", "map_acc_min", "goal_acc_min", "marker_acc_min", "informed_right",
            "uninformed_pure", "uninformed_shares", "start_pure", "start_shares", "vae_seconds", "rbm_seconds"]
    t = Table(*cols)
    for r in rows:
        t.add_row(*[f"{r[c]:.3f}" if isinstance(r.get(c), float) else str(r.get(c, "")) for c in cols])
    console.print(t)
    console.print(f"wrote {out}")


@app.command("model-figures")
@friendly
def model_figures_cmd(
    world: str = typer.Option("bw-e", "--world", "-w", help="World name or folder."),
    seed: int = SEED_OPT,
    runs: Path = RUNS_OPT,
    out: Path = typer.Option(Path("results/figures"), "--out", help="Folder for the PNGs."),
) -> None:
    """Draw VAE reconstructions after 30/60/90/120 epochs and the RBM fit at several epochs."""
    from .collect import dataset_path, load_dataset
    from .models.checkpoint import load_vae, vae_path
    from .models.plots import rbm_figure, reconstruction_figure
    from .registry import get_world

    w = get_world(world)
    ds = load_dataset(dataset_path(runs, w.name, seed), w)
    p1 = out / f"vae_reconstructions_{w.name}.png"
    reconstruction_figure(w, ds, p1, seed=seed)
    console.print(f"wrote {p1}")
    vae, _ = load_vae(vae_path(runs, w.name, seed), shape=w.shape, make_cmd=f"mtrlx train-vae --world {w.name}")
    p2 = out / f"rbm_fit_{w.name}.png"
    rbm_figure(w, ds, vae, p2, seed=seed)
    console.print(f"wrote {p2}")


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

# ============================================================================ report / reproduce


def _names(values: list[str] | None) -> tuple[str, ...] | None:
    """``--worlds a,b`` or ``--worlds a --worlds b`` -> ("a", "b")."""
    if not values:
        return None
    return tuple(n.strip() for v in values for n in v.split(",") if n.strip())


@app.command("report")
@friendly
def report_cmd(
    episodes_dir: Path = typer.Option(Path("results/episodes"), "--episodes-dir", help="Folder of per-episode CSVs."),
    out: Path = typer.Option(Path("results"), "--out", help="Folder for the tables, summary.csv and REPORT.md."),
    seed: int = typer.Option(0, "--seed", help="Bootstrap seed (fixed, so the output is byte-reproducible)."),
) -> None:
    """Tables, summary with 95% bootstrap intervals over seeds, and REPORT.md from the episode CSVs."""
    from .report import report

    r = report(episodes_dir, out, bootstrap_seed=seed)
    console.print(r.table_reward.round(3).to_string())
    for p in r.written:
        console.print(f"wrote {p}")


@app.command("reproduce")
@friendly
def reproduce_cmd(
    seeds: int | None = typer.Option(None, "--seeds", help="Independent seeds (collect + train + evaluate each); default 5."),
    episodes: int | None = typer.Option(None, "--episodes", "-n", help="Evaluation episodes per seed and agent; default 500."),
    worlds: list[str] | None = typer.Option(None, "--worlds", help="Worlds, comma-separated; default bw-e,bw-h."),
    agents: list[str] | None = typer.Option(None, "--agents", help="Agents, comma-separated; default all seven."),
    quick: bool = typer.Option(False, "--quick", help="Smoke run (1 seed, 10 episodes, 30 VAE epochs, well under a minute) into runs/quick and results/quick."),
    workers: int = typer.Option(0, "--workers", "-j", help="Parallel processes (joblib), one (world, seed) at a time each; 0: one per CPU core, 1: no subprocesses."),
    runs: Path | None = typer.Option(None, "--runs", help="Datasets and models (default ./runs; --quick: ./runs/quick)."),
    results: Path | None = typer.Option(None, "--results", help="Episode CSVs, figures, report (default ./results; --quick: ./results/quick)."),
    seed: int = typer.Option(0, "--seed", help="Base seed: seeds are SEED .. SEED+SEEDS-1."),
    collect_episodes: int | None = typer.Option(None, "--collect-episodes", help="Random episodes collected per seed (default: the collector's, CollectConfig.episodes)."),
    vae_epochs: int | None = typer.Option(None, "--vae-epochs", help="VAE training epochs (default: the VAE config's)."),
    threads: int | None = typer.Option(None, "--threads", help="Torch threads per process (default 1: more only spin at this network size)."),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Draw the figures."),
    force: list[str] | None = typer.Option(None, "--force", help="Redo these kinds of step even if fresh (e.g. evaluate; all)."),
) -> None:
    """Run the whole experiment (collect, train VAE and RBM, evaluate every agent, figures, report); resumable."""
    from .reproduce import ReproduceConfig, reproduce

    given: dict[str, Any] = {k: v for k, v in dict(
        seeds=seeds, episodes=episodes, worlds=_names(worlds), agents=_names(agents),
        collect_episodes=collect_episodes, vae_epochs=vae_epochs, threads=threads, force=_names(force),
    ).items() if v is not None}
    given.update(workers=workers, seed=seed, figures=figures)
    # A smoke run goes to folders of its own so it never overwrites a full run's results.
    given["runs"] = runs or (Path("runs/quick") if quick else Path("runs"))
    given["results"] = results or (Path("results/quick") if quick else Path("results"))
    cfg = ReproduceConfig.quick_preset(**given) if quick else ReproduceConfig(**given)
    recs = reproduce(cfg, progress="rich")
    done = sum(r["status"] == "done" for r in recs)
    console.print(f"{done} steps done, {len(recs) - done} skipped; report: {cfg.results / 'REPORT.md'}, "
                  f"timings: {cfg.results / 'timings.csv'}")


def main() -> None:
    try:
        app()
    except MtrlxError as e:  # errors raised outside a command body (e.g. option callbacks)
        err_console.print(f"[bold red]error:[/] {escape(str(e))}", highlight=False, soft_wrap=True)
        sys.exit(2)


if __name__ == "__main__":
    main()
