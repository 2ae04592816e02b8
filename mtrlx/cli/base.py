"""What every ``mtrlx`` command shares: the Typer app, the consoles, ``friendly`` (project errors as
one line, exit code 2), the progress bar and the common options. The commands live in
:mod:`mtrlx.cli.app` (worlds, agents, report), :mod:`mtrlx.cli.models` (collect, training, model
figures), :mod:`mtrlx.cli.evaluate` (evaluate, render), :mod:`mtrlx.cli.experiments` (reproduce,
sweep), :mod:`mtrlx.cli.learned` (train-policy) and :mod:`mtrlx.cli.plugins` (train, models).
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any, TypeVar

import typer
from rich.console import Console
from rich.markup import escape
from typer.core import TyperGroup

from mtrlx.errors import MtrlxError

try:  # typer >= 0.2x carries its own copy of click; older versions use the click package
    from typer._click import exceptions as _cx
except ImportError:  # pragma: no cover
    from click import exceptions as _cx  # type: ignore[no-redef]


class OneLineErrors(TyperGroup):
    """Click's usage errors (a value that is not a number, an unknown option) as one line on
    stderr with exit code 2, like the project's own errors, instead of usage + a boxed panel."""

    def main(self, args: Sequence[str] | None = None, prog_name: str | None = None,
             complete_var: str | None = None, standalone_mode: bool = True, windows_expand_args: bool = True,
             **extra: Any) -> Any:
        try:
            rv = super().main(args, prog_name, complete_var, False, windows_expand_args, **extra)
        except _cx.NoArgsIsHelpError:  # the help was printed already
            rv = 2
        except _cx.UsageError as e:
            where = f" (see `{e.ctx.command_path} --help`)" if e.ctx is not None else ""
            err_console.print(f"[bold red]error:[/] {escape(e.format_message())}{escape(where)}",
                              highlight=False, soft_wrap=True)
            rv = e.exit_code
        except _cx.ClickException as e:
            err_console.print(f"[bold red]error:[/] {escape(e.format_message())}", highlight=False, soft_wrap=True)
            rv = e.exit_code
        except typer.Abort:
            err_console.print("[bold red]aborted[/]")
            rv = 1
        if not standalone_mode:
            return rv
        sys.exit(rv if isinstance(rv, int) else 0)


app = typer.Typer(
    cls=OneLineErrors, add_completion=False, no_args_is_help=True,
    help="mtrlx: multi-task RL with deep generative models. Collect, train, evaluate, reproduce the paper.",
)
worlds_app = typer.Typer(no_args_is_help=True, help="List, show, export and generate worlds.")
agents_app = typer.Typer(no_args_is_help=True, help="List agents.")
app.add_typer(worlds_app, name="worlds")
app.add_typer(agents_app, name="agents")



class _Console(Console):
    """A rich console that does not wrap lines where its output is not a terminal: piped or
    redirected, rich would break them at 80 columns ("434\nMiB"), which no reader of a file wants."""

    def print(self, *objects: Any, soft_wrap: bool | None = None, **kwargs: Any) -> None:
        if soft_wrap is None and not self.is_terminal:
            soft_wrap = True
        super().print(*objects, soft_wrap=soft_wrap, **kwargs)


def _no_flag_type() -> None:
    """Typer's help shows a ``<bool>`` type beside a plain flag (``--version``, ``--no-rbm``), which
    takes no value: such a flag shows none."""
    option: Any = getattr(typer.core, "TyperOption", None)
    shown = getattr(option, "display_type_rich", None)
    if option is None or shown is None or getattr(shown, "_plain_flags", False):
        return

    def display_type_rich(self: Any, ctx: Any) -> str | None:
        if getattr(self, "is_flag", False) and not getattr(self, "count", False):
            return None
        return shown(self, ctx)

    display_type_rich._plain_flags = True  # type: ignore[attr-defined]
    option.display_type_rich = display_type_rich


_no_flag_type()
console = _Console()
err_console = _Console(stderr=True)
F = TypeVar("F", bound=Callable[..., Any])

RUNS_OPT = typer.Option(Path("runs"), "--runs", help="Folder of collected data and trained models.")
WORLD_HELP = "World name or folder (default bw-h; `mtrlx worlds list` shows the names)."
#: The per-world commands with a default world (collect, train-vae, train-rbm, train, model-quality, model-figures).
WORLD_OPT = typer.Option("bw-h", "--world", "-w", help=WORLD_HELP)
#: The per-world commands that run an agent name both (evaluate, render, train-policy).
AGENT_OPT = typer.Option(..., "--agent", "-a", help="Agent name (see `mtrlx agents list`).")
WORLD_REQUIRED_OPT = typer.Option(..., "--world", "-w", help="World name or folder (`mtrlx worlds list`).")
SEED_OPT = typer.Option(0, "--seed", help="Random seed (>= 0); the same seed gives the same output.")
THREADS_OPT = typer.Option(
    None, "--threads", help="Torch threads (default: $MTRLX_THREADS, else 1: the networks are so small "
    "that more threads only spin).")


def _version(value: bool) -> None:
    if value:
        from mtrlx import __version__

        console.print(f"mtrlx {__version__}", highlight=False)
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version and exit."),
) -> None:
    """mtrlx: multi-task RL with deep generative models. Collect, train, evaluate, reproduce the paper."""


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


class LazyProgress:
    """A progress bar (on stderr) that is drawn only once the work reports progress, so that an
    error found while loading inputs is printed alone, never under a bar at 0/N."""

    def __init__(self, description: str, total: float | None, status: str = "") -> None:
        self.description, self.total, self.status = description, total, status
        self._prog: Any = None
        self._task: Any = None

    def __enter__(self) -> LazyProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._prog is not None:
            self._prog.stop()

    def _bar(self) -> Any:
        if self._prog is None:
            self._prog = progress_bar()
            self._prog.start()
            self._task = self._prog.add_task(self.description, total=self.total, status=self.status)
        return self._prog

    def advance(self, n: float = 1) -> None:
        self._bar().advance(self._task, n)

    def update(self, **fields: Any) -> None:
        self._bar().update(self._task, **fields)


def epoch_progress(bar: LazyProgress, key: str) -> Callable[[int, int, dict[str, float]], None]:
    """A trainer's ``progress(done, total, values)`` shown on ``bar`` with ``values[key]`` as status."""

    def cb(done: int, total: int, vals: dict[str, float]) -> None:
        bar.update(completed=done, total=total, status=f"{key} {vals.get(key, float('nan')):.3f}")

    return cb


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run a block with ``n`` torch threads without importing torch for commands that never use it:
    set ``OMP_NUM_THREADS`` (read when torch starts its thread pool) and, if torch is already
    imported, its thread count (restored afterwards)."""
    old_env = os.environ.get("OMP_NUM_THREADS")
    os.environ["OMP_NUM_THREADS"] = str(n)
    torch = sys.modules.get("torch")
    old = torch.get_num_threads() if torch is not None else None
    if torch is not None:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if old is not None and torch is not None:
            torch.set_num_threads(old)
        if old_env is None:
            os.environ.pop("OMP_NUM_THREADS", None)
        else:
            os.environ["OMP_NUM_THREADS"] = old_env


def table_text(table: Any) -> str:
    """A rich ``Table`` as plain text: columns padded to their widest cell, nothing cut or wrapped."""
    from rich.text import Text

    def plain(x: Any) -> str:
        # Markup only where a closing tag shows it is meant ("[red]...[/]"): "[lo, hi]" is text.
        if isinstance(x, Text):
            return x.plain
        return Text.from_markup(str(x)).plain if "[/" in str(x) else str(x)

    cols = [[plain(c.header), *(plain(x) for x in c.cells)] for c in table.columns]
    if not cols:
        return ""
    widths = [max(len(v) for v in col) for col in cols]
    rows = zip(*cols, strict=True)
    lines = ["  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)).rstrip() for row in rows]
    if table.title:
        lines.insert(0, plain(table.title))
    if table.caption:
        lines.append(plain(table.caption))
    return "\n".join(lines)


def print_table(table: Any) -> None:
    """A table on stdout readable at any width: drawn by rich in a terminal wide enough for it,
    else (a pipe, a CI log, a narrow terminal) as plain text with every number whole."""
    from rich.measure import Measurement

    if console.is_terminal and Measurement.get(console, console.options, table).maximum <= console.width:
        console.print(table)
    else:
        console.print(table_text(table), markup=False, highlight=False, soft_wrap=True)


def wrote(paths: Iterable[Path | str], note: str = "") -> None:
    """The last line of a command: every file it wrote, on one line."""
    ps = [str(p) for p in paths]
    text = f"wrote {', '.join(ps)}" if ps else "wrote nothing"
    console.print(text + (f" {note}" if note else ""), markup=False, highlight=False, soft_wrap=True)
