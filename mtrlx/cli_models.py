"""Model commands: ``collect``, ``train-vae``, ``train-rbm``, ``model-quality``, ``model-figures``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer

from .cli_base import RUNS_OPT, SEED_OPT, app, console, friendly, progress_bar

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
    fit_codes: str | None = typer.Option(None, "--fit-codes", help="Codes to fit: informative (default) or all (paper)."),
    calibrate: bool | None = typer.Option(None, "--calibrate/--no-calibrate",
                                          help="Calibrate the hidden biases on the uninformed code (default) or not (paper)."),
) -> None:
    """Fit the RBM to the VAE's codes of the dataset; writes rbm_seed<k>.pt/.json."""
    from dataclasses import replace

    from .models.rbm import RBMConfig
    from .models.train import train_rbm_for
    from .registry import get_world

    w = get_world(world)
    over: dict[str, Any] = {kk: v for kk, v in dict(epochs=epochs, lr=lr, sigma=sigma, n_hidden=n_hidden, k=k,
                                                    restarts=restarts, fit_codes=fit_codes,
                                                    calibrate=calibrate).items() if v is not None}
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
