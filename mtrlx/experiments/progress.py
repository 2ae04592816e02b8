"""Progress display (rich) and the timings table."""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from mtrlx.errors import MtrlxError
from mtrlx.experiments.tasks import Progress
from mtrlx.io_utils import atomic_write_text

# ----------------------------------------------------------------------------- progress


class RichProgress:
    """Prints one line per finished step (name, world, seed, agent, done/skipped, seconds, memory)
    under a bar counting all steps. Used as a context manager; ``__call__`` takes step events."""

    def __init__(self, total: int, console: Any = None, title: str = "reproduce") -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.console = console or Console(stderr=True)
        self.bar = Progress(TextColumn(f"[bold]{title}"), BarColumn(), MofNCompleteColumn(),
                            TextColumn("{task.fields[now]}"), TimeElapsedColumn(), console=self.console)
        self.task = self.bar.add_task("reproduce", total=total, now="")
        self._lock = threading.Lock()

    def __enter__(self) -> RichProgress:
        self.bar.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.bar.__exit__(*exc)

    def __call__(self, ev: dict[str, Any]) -> None:
        with self._lock:
            if ev.get("status") == "note":
                self.bar.console.print(str(ev.get("message", "")), highlight=False, soft_wrap=True)
                return
            seed = "" if ev.get("seed") is None else f"seed {ev['seed']}"
            who = Path(ev["output"]).name if ev["step"] in ("figures", "ablation") else ev.get("agent") or ""
            what = f"{ev['step']:<9} {ev['world']:<6} {seed:<7} {who:<10}"
            if str(ev["status"]).startswith("retry"):  # a worker died: the step runs again (executors.py)
                from rich.markup import escape

                self.bar.console.print(f"[yellow]{escape(what)} {ev['status']}[/]", highlight=False)
                return
            if ev["status"] == "start":
                from rich.markup import escape

                self.bar.update(self.task, now=escape(what.strip()))
                return
            from rich.markup import escape

            what = escape(what)  # agent labels hold "[...]"
            style = "green" if ev["status"] == "done" else "dim"
            mem = "" if ev.get("peak_rss_mb") != ev.get("peak_rss_mb") else f"  {ev['peak_rss_mb']:.0f} MiB"
            self.bar.console.print(f"[{style}]{what} {ev['status']:<7} {ev['seconds']:7.1f} s{mem}[/]",
                                   highlight=False)
            self.bar.advance(self.task)




TIMING_COLUMNS = ("step", "world", "seed", "agent", "status", "seconds", "peak_rss_mb", "original_seconds",
                  "original_peak_rss_mb", "pid", "output")


def write_timings(path: Path, records: Sequence[dict[str, Any]]) -> None:
    """``timings.csv``: one row per step of this run (``original_*`` = the cost when it was done,
    also for skipped steps, from their stamps) and a final ``total`` row."""
    import csv
    import io

    buf = io.StringIO()
    wr = csv.DictWriter(buf, fieldnames=list(TIMING_COLUMNS), lineterminator="\n", extrasaction="ignore")
    wr.writeheader()
    for r in records:
        row = dict(r)
        for k in ("seconds", "peak_rss_mb", "original_seconds", "original_peak_rss_mb"):
            v = row.get(k)
            row[k] = "" if v is None or v != v else f"{float(v):.3f}"
        row["seed"] = "" if row.get("seed") is None else row["seed"]
        out = str(row.get("output") or "")
        if os.path.isabs(out):  # relative to where the run started, so the file says nothing of the machine
            rel = os.path.relpath(out)
            row["output"] = out if rel.startswith("..") else rel
        wr.writerow(row)
    atomic_write_text(path, buf.getvalue())


@contextlib.contextmanager
def progress_context(progress: Progress | str | None, total: int, title: str = "reproduce",
                     ) -> Iterator[Progress | None]:
    if progress == "rich":
        with RichProgress(total, title=title) as p:
            yield p
    elif progress is None or callable(progress):
        yield progress  # type: ignore[misc]
    else:
        raise MtrlxError(f"progress must be 'rich', None or a callable, got {progress!r}")

