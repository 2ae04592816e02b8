"""What every ``mtrlx`` command shares: the Typer app, the consoles, ``friendly`` (project errors as
one line, exit code 2), the progress bar and the common options. The commands live in ``cli.py``
(worlds, agents, report, reproduce), ``cli_models.py`` (collect, training, model figures) and
``cli_eval.py`` (evaluate, render).
"""

from __future__ import annotations

import functools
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
