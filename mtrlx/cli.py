"""The ``mtrlx`` command line: thin Typer wrappers over importable functions.

Every command catches the project's own errors and prints them as one line, exit code 2.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, Optional, TypeVar

import typer
from rich.console import Console

from .errors import MtrlxError

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__.splitlines()[0])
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
            err_console.print(f"[bold red]error:[/] {e}", highlight=False, soft_wrap=True)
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
    variant: Optional[str] = typer.Option(None, "--variant", "-v", help="Variant index or name (default: all)."),
    png: Optional[Path] = typer.Option(None, "--png", help="Also write an upscaled PNG like the paper's figure."),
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
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Destination folder (default: <name>-<format>)."),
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
    episodes: int = typer.Option(400, "--episodes", "-n", help="Random episodes to collect."),
    seed: int = SEED_OPT,
    runs: Path = RUNS_OPT,
    out: Optional[Path] = typer.Option(None, "--out", help="Dataset file (default: RUNS/<world>/dataset_seed<k>.npz)."),
) -> None:
    """Collect end-of-episode seen maps with the random collector (epsilon = 1)."""
    from .collect import collect, dataset_path, save_dataset
    from .registry import get_world

    w = get_world(world)
    path = out or dataset_path(runs, w.name, seed)
    with progress_bar() as prog:
        task = prog.add_task(f"collect {w.name}", total=episodes, status="")
        ds = collect(w, episodes, seed, progress=lambda n: prog.advance(task, n))
    save_dataset(ds, path)
    console.print(
        f"wrote {path}: {len(ds)} episodes, mean length {ds.lengths.mean():.1f}, "
        f"variants {dict(zip(w.variant_names, map(int, (ds.variants[:, None] == range(w.n_variants)).sum(0))))}"
    )


# ============================================================================ models (train-vae, train-rbm)
# ============================================================================ evaluate / render
# ============================================================================ report / reproduce


def main() -> None:
    try:
        app()
    except MtrlxError as e:  # errors raised outside a command body (e.g. option callbacks)
        err_console.print(f"[bold red]error:[/] {e}", highlight=False, soft_wrap=True)
        sys.exit(2)


if __name__ == "__main__":
    main()
