"""Model commands: ``collect``, ``train-vae`` (VAE, then the RBM on its codes), ``train-rbm``,
``model-quality``, ``model-figures``.

Every per-world command defaults to ``bw-h`` (the paper's harder world, the one the README's first
``evaluate`` uses), so ``mtrlx collect``, ``mtrlx train-vae``, ``mtrlx evaluate --agent mtrl-alpha
--world bw-h`` work in that order with no other flag; ``mtrlx reproduce`` runs both paper worlds.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from mtrlx.cli import checks as chk
from mtrlx.cli.base import (
    RUNS_OPT,
    SEED_OPT,
    THREADS_OPT,
    WORLD_OPT,
    LazyProgress,
    app,
    console,
    epoch_progress,
    friendly,
    print_table,
    torch_threads,
    wrote,
)
from mtrlx.data.collect import CollectConfig

#: ``--directed``: the directed round where the data alone say they are thin (mtrlx.models.directed).
DIRECTED_OPT = typer.Option(
    "auto", "--directed", help="Directed collection round before training: auto (where the data's own rule says "
    "they are thin: some state rests on cells no sample confirms), off, or always (mtrlx.models.directed).")

# The numbers in the help below are the configs' defaults; tests/test_cli_flags.py checks they agree.


@app.command("collect")
@friendly
def collect_cmd(
    world: str = WORLD_OPT,
    episodes: int = typer.Option(CollectConfig.episodes, "--episodes", "-n", help="Random episodes to collect."),
    seed: int = SEED_OPT,
    runs: Path = RUNS_OPT,
    out: Path | None = typer.Option(None, "--out", help="Dataset file (default: RUNS/<world>/dataset_seed<k>.npz)."),
    persistence: float = typer.Option(
        CollectConfig.persistence, "--persistence",
        help="Probability of repeating the last action, in [0, 1) (0: the paper's uniform walk)."),
    max_steps: int | None = typer.Option(
        None, "--max-steps", help="Steps per collection walk (default: the world's max_steps x max(1, sqrt(free cells "
        "/ 784)), mtrlx.data.collect.walk_steps); longer walks cover large worlds better."),
    explore: int = typer.Option(
        0, "--explore", help="Instead: append N directed episodes to RUNS/<world>/dataset_seed<k>.npz, walks to "
        "the cells where the model trained on it disagrees with itself (mtrlx.agents.explore); retrain after."),
) -> None:
    """Collect end-of-episode seen maps with the random collector (random actions, never off the grid),
    or (--explore N) a directed round aimed by the trained model."""
    from mtrlx.data.collect import collect, dataset_path, save_dataset
    from mtrlx.registry import get_world

    if explore:
        chk.seed("--seed", seed)
        chk.at_least("--explore", explore, 1)
        chk.probability("--persistence", persistence, below_one=True)
        from mtrlx.agents.explore import explore_round
        from mtrlx.identity import command

        wx = get_world(world)
        path, ds = explore_round(runs, wx, seed, explore, persistence=persistence, max_steps=max_steps)
        wrote([path], f"({len(ds)} episodes, {explore} of them directed; now retrain: "
                      f"`{command('train-vae', wx, seed, runs)}`)")
        return

    chk.seed("--seed", seed)
    chk.at_least("--episodes", episodes, 1)
    chk.probability("--persistence", persistence, below_one=True)
    chk.at_least("--max-steps", max_steps, 1)
    chk.out_dir("--runs", runs)
    chk.out_file("--out", out, (".npz",))
    w = get_world(world)
    path = out or dataset_path(runs, w.name, seed)
    chk.out_file("--runs", path)
    with LazyProgress(f"collect {w.name}", episodes) as bar:
        ds = collect(w, episodes, seed, persistence=persistence, max_steps=max_steps, progress=bar.advance)
    save_dataset(ds, path)
    # the dataset's indices are the train variants' (World.train_world): held-out ones never appear
    counts = {name: int((ds.variants == v).sum()) for v, name in enumerate(w.train_world().variant_names)}
    wrote([path], f"({len(ds)} episodes, mean length {ds.lengths.mean():.1f}, variants {counts})")


# ============================================================================ train-vae, train-rbm


def _vae_config(**over: Any) -> Any:
    from dataclasses import replace

    from mtrlx.models.vae import VAEConfig

    cfg = replace(VAEConfig(), **{k: v for k, v in over.items() if v is not None})
    cfg.validate()
    return cfg


def _rbm_config(**over: Any) -> Any:
    from dataclasses import replace

    from mtrlx.models.rbm import RBMConfig

    cfg = replace(RBMConfig(), **{k: v for k, v in over.items() if v is not None})
    cfg.validate()
    return cfg


def _fit_rbm(runs: Path, w: Any, seed: int, cfg: Any) -> tuple[dict[str, Any], Path]:
    from mtrlx.models.train import train_rbm_for

    with LazyProgress(f"train-rbm {w.name} seed {seed}", cfg.epochs * cfg.restarts) as bar:
        _, hist, path = train_rbm_for(runs, w, seed, cfg, epoch_progress(bar, "loglik"))
    cal = hist["calibration"]
    console.print(
        f"rbm: log-likelihood {hist['log_likelihood'][-1]:.3f} (restart {hist['best_restart']}), "
        f"{hist['states_found']} states found in the data, "
        f"{cal['informative']} informative / {cal['uninformative']} uninformative codes, "
        f"state frequencies {[round(f, 3) for f in cal['state_frequencies']]}, {hist['seconds']:.1f}s",
        highlight=False, soft_wrap=True)
    from mtrlx.models.checkpoint import json_path

    ran = bool((json.loads(json_path(path).read_text()).get("directed") or {}).get("ran"))
    thin_data_hint(runs, w, seed, hist["state_count"], ran)
    return hist, path


def directed_line(record: dict[str, Any] | None) -> None:
    """One line where the directed round ran (what and why)."""
    if record and record.get("ran") and "episodes" in record:
        console.print(f"directed round: {record['episodes']} episodes appended to the dataset ({record['reason']}; "
                      f"{record.get('round_cpu_s', 0):.1f}s)", highlight=False, soft_wrap=True)


def thin_data_hint(runs: Path, w: Any, seed: int, state_count: dict[str, Any], ran: bool = False) -> None:
    """Where the data leave some state's cells unconfirmed (``state_count.unconfirmed_cells``), say
    so and name the directed round that gathers them (a further one, where one already ran)."""
    thin = [n for n in state_count.get("unconfirmed_cells", []) if n]
    if not thin:
        return
    from mtrlx.identity import command

    console.print(
        f"rbm: {len(thin)} of {state_count['states_found']} states rest on guesses at {sum(thin)} cells where they "
        "differ from another state (no sample that fits that state alone saw them: the data are thin there); a "
        f"{'further ' if ran else ''}directed round gathers them: "
        f"`{command('collect', w, seed, runs, '--explore 1000')}`, then train-vae",
        highlight=False, soft_wrap=True)


def _model_files(runs: Path, world: str, seed: int, rbm: bool) -> list[Path]:
    from mtrlx.models.checkpoint import rbm_path, tuned_vae_path, vae_path

    out = [vae_path(runs, world, seed)]
    if rbm:
        out += [tuned_vae_path(runs, world, seed), rbm_path(runs, world, seed)]
    return [q for p in out for q in (p, p.with_suffix(".json")) if q.exists()]


@app.command("train-vae")
@friendly
def train_vae_cmd(
    world: str = WORLD_OPT,
    seed: int = SEED_OPT,
    runs: Path = RUNS_OPT,
    epochs: int | None = typer.Option(None, "--epochs", help="Training epochs (default: 40)."),
    lr: float | None = typer.Option(None, "--lr", help="Adam learning rate (default: 0.003)."),
    batch_size: int | None = typer.Option(None, "--batch-size", help="Minibatch size (default: 128)."),
    latent_dim: int | None = typer.Option(None, "--latent-dim", help="Latent dimension (default: 2). Not given: the number of states the data show where that is more than 2."),
    recon_sigma: float | None = typer.Option(None, "--recon-sigma", help="Reconstruction sigma (default: 0.1)."),
    rbm: bool = typer.Option(True, "--rbm/--no-rbm", help="Then fit the RBM to the new VAE (as `train-rbm` does)."),
    directed: str = DIRECTED_OPT,
    threads: int | None = THREADS_OPT,
) -> None:
    """Train the masked VAE on RUNS/<world>/dataset_seed<k>.npz (first appending the directed round
    where the data are thin, --directed), then fit the RBM to its codes (the sampler needs both);
    writes vae_seed<k>.pt, vae_tuned_seed<k>.pt, rbm_seed<k>.pt (+ .json)."""
    from mtrlx.models.directed import check_mode, ensure_directed
    from mtrlx.models.train import train_vae_for
    from mtrlx.registry import get_world

    check_mode("--directed", directed)
    chk.seed("--seed", seed)
    for flag, v in (("--epochs", epochs), ("--batch-size", batch_size), ("--latent-dim", latent_dim)):
        chk.at_least(flag, v, 1)
    chk.positive("--lr", lr)
    chk.positive("--recon-sigma", recon_sigma)
    chk.out_dir("--runs", runs)
    n = chk.threads_from_env(threads)
    w = get_world(world)
    with torch_threads(n):
        cfg = _vae_config(epochs=epochs, lr=lr, batch_size=batch_size, latent_dim=latent_dim, recon_sigma=recon_sigma,
                          latent_from_states=None if latent_dim is None else False)
        rcfg = _rbm_config() if rbm else None
        record, _ = ensure_directed(runs, w, seed, directed)
        directed_line(record)
        with LazyProgress(f"train-vae {w.name} seed {seed}", cfg.epochs) as bar:
            _, hist, _ = train_vae_for(runs, w, seed, cfg, epoch_progress(bar, "loss"), directed=record)
        console.print(f"vae: final loss {hist['loss'][-1]:.2f} in {hist['seconds']:.1f}s", highlight=False)
        if rcfg is not None:
            _fit_rbm(runs, w, seed, rcfg)
    made = _model_files(runs, w.name, seed, rbm)
    if rcfg is not None:  # the model vae-rbm, trained as `mtrlx train` trains it: same recipe
        from mtrlx.models.builtin import write_train_vae_recipe

        made.append(write_train_vae_recipe(runs, w, seed, cfg, rcfg))
    wrote(made)


@app.command("train-rbm")
@friendly
def train_rbm_cmd(
    world: str = WORLD_OPT,
    seed: int = SEED_OPT,
    runs: Path = RUNS_OPT,
    epochs: int | None = typer.Option(None, "--epochs", help="CD epochs per restart (default: 60)."),
    lr: float | None = typer.Option(None, "--lr", help="CD learning rate (default: 0.05)."),
    sigma: float | None = typer.Option(None, "--sigma", help="Fixed visible sigma (default: 0.3)."),
    n_hidden: int | None = typer.Option(None, "--hidden", help="Hidden units (default: from the states found in the data, see --hidden-kind)."),
    hidden_kind: str | None = typer.Option(None, "--hidden-kind", help="auto (default: one binary unit for 2 states found, one S-way softmax unit for S > 2), binary (ceil(log2 S) units, the paper's kind) or softmax."),
    k: int | None = typer.Option(None, "--cd-k", help="Gibbs steps of CD-k (default: 1)."),
    restarts: int | None = typer.Option(None, "--restarts", help="Independent fits; the best likelihood is kept (default: 4)."),
    fit_codes: str | None = typer.Option(None, "--fit-codes", help="informative (default) or all (paper)."),
    no_calibrate: bool = typer.Option(False, "--no-calibrate", help="Keep the CD fit's hidden biases (paper)."),
    threads: int | None = THREADS_OPT,
) -> None:
    """Refit only the RBM to the codes of the VAE in RUNS/<world>/vae_seed<k>.pt (`train-vae` already
    fits one); writes rbm_seed<k>.pt and vae_tuned_seed<k>.pt (+ .json)."""
    from mtrlx.registry import get_world

    chk.seed("--seed", seed)
    for flag, v in (("--epochs", epochs), ("--hidden", n_hidden), ("--cd-k", k), ("--restarts", restarts)):
        chk.at_least(flag, v, 1)
    chk.positive("--lr", lr)
    chk.positive("--sigma", sigma)
    chk.out_dir("--runs", runs)
    n = chk.threads_from_env(threads)
    w = get_world(world)
    with torch_threads(n):
        cfg = _rbm_config(epochs=epochs, lr=lr, sigma=sigma, n_hidden=n_hidden, hidden=hidden_kind, k=k, restarts=restarts,
                          fit_codes=fit_codes, calibrate=False if no_calibrate else None)
        _fit_rbm(runs, w, seed, cfg)
    wrote([p for p in _model_files(runs, w.name, seed, True) if "vae_seed" not in p.name])


def ensure_models(runs: Path, world: Any, seed: int, directed: str = "auto") -> list[Path]:
    """``mtrlx.models.ensure.ensure_models`` with the command line's progress bars."""
    from mtrlx.models.checkpoint import json_path, rbm_path
    from mtrlx.models.ensure import ensure_models as ensure

    made = ensure(runs, world, seed, bar=LazyProgress, directed=directed)
    rp = rbm_path(runs, world.name, seed)
    if rp in made:
        meta = json.loads(json_path(rp).read_text())
        directed_line(meta.get("directed"))
        thin_data_hint(runs, world, seed, meta["history"]["state_count"], bool((meta.get("directed") or {}).get("ran")))
    return made


# ============================================================================ model quality and figures


@app.command("model-quality")
@friendly
def model_quality_cmd(
    world: str = WORLD_OPT,
    seeds: list[int] = typer.Option([0, 1, 2], "--seeds", help="Seeds to measure (repeat the option)."),
    runs: Path = RUNS_OPT,
    train: bool = typer.Option(True, "--train/--no-train", help="Collect and train missing models with the defaults."),
    out: Path = typer.Option(Path("results/models/quality.csv"), "--out", help="CSV to merge the rows into."),
    directed: str = DIRECTED_OPT,
    threads: int | None = THREADS_OPT,
) -> None:
    """Measure decoded-map accuracy and informed/uninformed posteriors of trained models."""
    from rich.table import Table

    from mtrlx.models.directed import check_mode
    from mtrlx.models.quality import quality_rows, write_quality_csv
    from mtrlx.registry import get_world

    check_mode("--directed", directed)
    chk.seeds("--seeds", seeds)
    chk.out_dir("--runs", runs)
    chk.out_file("--out", out, (".csv",))
    n = chk.threads_from_env(threads)
    w = get_world(world)
    with torch_threads(n):
        rows = quality_rows(runs, w, list(seeds), train=train, directed=directed)
    write_quality_csv(rows, out)
    cols = ["world", "seed", "posterior", "states_found", "n_variants", "variants_scored", "map_acc_min", "goal_acc_min", "marker_acc_min", "informed_right",
            "uninformed_pure", "uninformed_shares", "start_pure", "start_shares", "vae_seconds", "rbm_seconds"]
    t = Table(*cols)
    for r in rows:
        t.add_row(*[f"{r[c]:.3f}" if isinstance(r.get(c), float) else str(r.get(c, "")) for c in cols])
    print_table(t)
    wrote([out])


@app.command("model-figures")
@friendly
def model_figures_cmd(
    world: str = WORLD_OPT,
    seed: int = SEED_OPT,
    runs: Path = RUNS_OPT,
    out: Path = typer.Option(Path("results/figures"), "--out", help="Folder for the PNGs."),
    threads: int | None = THREADS_OPT,
) -> None:
    """The VAE's training curve (from vae_seed<k>.json), its reconstructions after 30/60/90/120 epochs
    and the RBM fit at several epochs."""
    from mtrlx.data.collect import dataset_path, load_dataset
    from mtrlx.identity import command
    from mtrlx.models.checkpoint import load_vae, vae_path
    from mtrlx.models.plots import loss_curve_figure, rbm_figure, reconstruction_figure
    from mtrlx.registry import get_world

    chk.seed("--seed", seed)
    chk.in_dir("--runs", runs)
    chk.out_dir("--out", out)
    n = chk.threads_from_env(threads)
    w = get_world(world)
    with torch_threads(n):
        ds = load_dataset(dataset_path(runs, w.name, seed), w)
        vae, meta = load_vae(vae_path(runs, w.name, seed), shape=w.shape, make_cmd=command("train-vae", w, seed, runs))
        p0 = loss_curve_figure(meta, out / f"vae_loss_{w.name}.png", title=f"{w.name} seed {seed}")
        p1 = out / f"vae_reconstructions_{w.name}.png"
        reconstruction_figure(w, ds, p1, seed=seed)
        p2 = out / f"rbm_fit_{w.name}.png"
        rbm_figure(w, ds, vae, p2, seed=seed)
    wrote([p0, p1, p2])
