"""Model-plugin commands: ``mtrlx train --model NAME`` and ``mtrlx models list`` (the models registry,
``mtrlx.models.plugin``)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from mtrlx.cli.base import RUNS_OPT, SEED_OPT, WORLD_OPT, app, console, friendly, print_table
from mtrlx.errors import MtrlxError

models_app = typer.Typer(no_args_is_help=True, help="List generative models (built-in and plugins).")
app.add_typer(models_app, name="models")


def parse_config(items: list[str]) -> dict[str, object]:
    """``KEY=VALUE`` pairs; VALUE is JSON where it parses (numbers, true, {"epochs": 5}), else a string."""
    out: dict[str, object] = {}
    for it in items:
        key, eq, val = it.partition("=")
        if not eq or not key.strip():
            raise MtrlxError(f"--config {it!r}: expected KEY=VALUE")
        try:
            out[key.strip()] = json.loads(val)
        except json.JSONDecodeError:
            out[key.strip()] = val
    return out


@app.command("train")
@friendly
def train_cmd(
    model: str = typer.Option("vae-rbm", "--model", "-m", help="Model name (`mtrlx models list`); default the built-in VAE + RBM."),
    world: str = WORLD_OPT,
    seed: int = SEED_OPT,
    runs: Path = RUNS_OPT,
    config: list[str] | None = typer.Option(None, "--config", "-c", help="Model config KEY=VALUE (JSON values), over its defaults."),
) -> None:
    """Train a generative model on RUNS/<world>/dataset_seed<k>.npz; writes its files and a recipe JSON."""
    from mtrlx.cli import checks as chk
    from mtrlx.models.plugin import get_model, train_model
    from mtrlx.registry import get_world

    chk.seed("--seed", seed)
    chk.out_dir("--runs", runs)
    cfg = parse_config(config or [])
    get_model(model)  # an unknown or broken model fails before the world is read
    w = get_world(world)
    r = train_model(model, w, seed, runs, cfg)
    for f in [*r["files"], r["recipe"]]:
        console.print(f"wrote {f}")


@models_app.command("list")
@friendly
def models_list() -> None:
    """List the registered models with their capabilities (a broken plugin shows as a row of its own)."""
    from rich.table import Table

    from mtrlx.registry import models, plugin_errors

    t = Table("name", "capabilities", "posteriors", "description")
    for name in models.names():
        try:
            from mtrlx.models.plugin import get_model

            p = get_model(name)
            t.add_row(name, ", ".join(sorted(p.capabilities)) or "-", ", ".join(p.posteriors) or "-", p.description)
        except MtrlxError as e:  # a listing must not die on one broken model
            t.add_row(name, "-", "-", f"[red]unavailable: {e}[/]")
    for name, err in plugin_errors().items():
        t.add_row(f"({name})", "-", "-", f"[red]{err}[/]")
    print_table(t)  # boxed in a terminal, plain text in a pipe
