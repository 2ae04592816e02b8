"""The ``mtrlx`` command line: thin Typer wrappers over importable functions.

Every command catches the project's own errors and prints them as one line, exit code 2. This
module holds ``worlds`` and ``agents`` and ``report``; shared pieces are in :mod:`mtrlx.cli.base`,
the model commands in :mod:`mtrlx.cli.models`, evaluate/render in :mod:`mtrlx.cli.evaluate`,
reproduce/sweep in :mod:`mtrlx.cli.experiments`, train-policy in :mod:`mtrlx.cli.learned` and
train/models in :mod:`mtrlx.cli.plugins` (imported here so that they register on ``app``).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import typer
from rich.markup import escape

from mtrlx.cli import checks as chk
from mtrlx.cli.base import (
    SEED_OPT,
    agents_app,
    app,
    console,
    err_console,
    friendly,
    print_table,
    worlds_app,
    wrote,
)
from mtrlx.errors import MtrlxError

# ============================================================================ worlds


@worlds_app.command("list")
@friendly
def worlds_list() -> None:
    """List the registered worlds."""
    from rich.table import Table

    from mtrlx.registry import get_world, worlds

    t = Table("name", "size", "variants", "start", "description")
    for name in worlds.names():
        try:
            w = get_world(name)
            t.add_row(name, f"{w.shape[0]}x{w.shape[1]}", ", ".join(w.variant_names), str(w.start), w.description)
        except MtrlxError as e:
            t.add_row(name, "-", "-", "-", f"[red]{escape(str(e))}[/]")
    print_table(t)


@worlds_app.command("show")
@friendly
def worlds_show(
    name: str = typer.Argument(..., help="World name or folder."),
    variant: str | None = typer.Option(None, "--variant", "-v", help="Variant index or name (default: all)."),
    png: Path | None = typer.Option(None, "--png", help="Also write an upscaled PNG like the paper's figure."),
    scale: int = typer.Option(16, "--scale", help="Pixels per cell in the PNG."),
) -> None:
    """Draw a world's variants in the terminal in colour."""
    from mtrlx.analysis.figures import draw_world_terminal, world_figure
    from mtrlx.registry import get_world

    chk.at_least("--scale", scale, 1)
    chk.out_file("--png", png, (".png",))
    w = get_world(name)
    vs = _variant_indices(w, variant)
    for v in vs:
        console.print(f"[bold]{w.name}[/] variant {v} ({w.variant_names[v]})")
        if console.is_terminal:
            console.print(draw_world_terminal(w.variants[v]))
        else:  # a pipe keeps no colours: the world file's own characters, one row per line
            from mtrlx.worlds.world import CHARS

            console.print("\n".join("".join(CHARS[c] for c in row) for row in w.variants[v]), markup=False,
                          highlight=False, soft_wrap=True)
    if png is not None:
        world_figure(w, vs, png, scale=scale)
        wrote([png])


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
    fmt: str = typer.Option("png", "--format", "-f", help="png, txt (a file per variant) or grids (one variants.grids file)."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Destination folder (default: <name>-<format>)."),
) -> None:
    """Write a world's variants in another file format (into a folder of its own)."""
    from mtrlx.registry import get_world
    from mtrlx.worlds.world import export_world

    if fmt not in ("png", "txt", "ascii", "grids"):
        raise MtrlxError(f"--format: unknown export format {fmt!r} (known: png, txt, grids)")
    chk.out_dir("--out", out)
    w = get_world(name)
    dest = out or Path(f"{w.name}-{fmt}")
    chk.out_dir("--out", dest)
    if w.path is not None and dest.resolve() == w.path:
        raise MtrlxError(f"{dest}: refusing to export into the world's own folder (one stem in both forms is refused)")
    files = export_world(w, dest, fmt)
    wrote([*files, dest / "world.toml"])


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
    goals: int | None = typer.Option(None, "--goals", help="Goal blocks, 2..variants (default: one per variant)."),
    max_steps: int | None = typer.Option(None, "--max-steps", help="Episode limit (default: 200 x (H + W) / 56)."),
    seed: int = SEED_OPT,
    force: bool = typer.Option(False, "--force", help="Replace the world files already in --out."),
    factors: int | None = typer.Option(None, "--factors", help="A compositional family of K independent binary factors, 2^K variants (2..4); default size 28 x 40."),
    test: int = typer.Option(0, "--test", help="With --factors: combinations held out (world.toml test), every pair of factor values kept in training; with --layouts: layouts held out, every marker site in both colours kept in training."),
    layouts: int | None = typer.Option(None, "--layouts", help="A family of N layouts (mtrlx.worlds.layouts), each its own walls and marker site, one variants.grids file; --test M holds M out."),
) -> None:
    """Generate a world of the marker-goals family (mtrlx.worlds.generate) or, with --factors, a
    compositional family (mtrlx.worlds.compose): checked, reproducible."""
    from mtrlx.worlds.generate import FamilyParams, generate_world

    chk.seed("--seed", seed)
    chk.out_dir("--out", out)
    if layouts is not None:
        if factors is not None:
            raise MtrlxError("--layouts and --factors are two families; give one")
        from mtrlx.worlds.layouts import LayoutParams, generate_layouts, write_family

        lp = LayoutParams(height=height or size, width=width or size, layouts=layouts, test=test, seed=seed)
        fam = generate_layouts(lp)
        files = write_family(fam, out, force=force)
        console.print(f"wrote {out}: {lp.height}x{lp.width}, {layouts} layouts ({test} held out), {len(files)} files")
        return
    if factors is not None:
        from mtrlx.agents.floors import generate_compositional
        from mtrlx.worlds.compose import ComposeParams

        cp = ComposeParams(height=height or (size if size != 28 else 28), width=width or (size if size != 28 else 40),
                           factors=factors, test=test, seed=seed)
        files, eff = generate_compositional(cp, out, force=force)
        console.print(f"wrote {out}: {cp.height}x{cp.width}, {2**factors} variants ({test} held out), "
                      f"{len(files)} files; bayes floors (epsilon 0) {min(eff['floors'].values())}.."
                      f"{max(eff['floors'].values())} steps, every factor changes some floor")
        return
    if test:
        raise MtrlxError("--test needs --factors or --layouts (the held-out variants of a family)")
    p = FamilyParams(height=height or size, width=width or size, variants=variants, marker=marker, walls=walls,
                     goal_size=goal_size, goals=goals, max_steps=max_steps, seed=seed)
    files = generate_world(p, out, force=force)
    console.print(f"wrote {out}: {p.height}x{p.width}, {p.variants} variants, {len(files)} files")


# ============================================================================ agents


@agents_app.command("list")
@friendly
def agents_list() -> None:
    """List the registered agents."""
    from rich.table import Table

    from mtrlx.registry import agents

    t = Table("name", "description")
    for name in agents.names():
        try:
            obj = agents.get(name)
            doc = (obj.__doc__ or "").strip().splitlines()[0] if obj.__doc__ else ""
        except Exception as e:  # listing must not die on one broken agent
            doc = f"[red]unavailable: {e}[/]"
        t.add_row(name, escape(doc) if not doc.startswith("[red]") else doc)
    print_table(t)



# Imported for their commands' registration on ``app``, in the order help lists them.
# isort: off
from mtrlx.cli import models as cli_models  # noqa: E402, F401
from mtrlx.cli import evaluate as cli_eval  # noqa: E402, F401
from mtrlx.cli import plugins as cli_plugins  # noqa: E402, F401
# isort: on

# ============================================================================ report


@app.command("report")
@friendly
def report_cmd(
    episodes_dir: Path = typer.Option(Path("results/episodes"), "--episodes-dir", help="Folder of per-episode CSVs."),
    out: Path = typer.Option(Path("results"), "--out", help="Folder for the tables, summary.csv and REPORT.md."),
    seed: int = typer.Option(0, "--seed", help="Seed of the report's one random statistic, the aggregate's stratified bootstrap (fixed: byte-reproducible)."),
) -> None:
    """Tables, summary with 95% intervals over seeds (skewness-corrected t), claims and REPORT.md from the episode CSVs."""
    from mtrlx.analysis.report import report

    chk.seed("--seed", seed)
    chk.in_dir("--episodes-dir", episodes_dir)
    if not episodes_dir.exists():
        raise MtrlxError(f"{episodes_dir}: no such episodes folder (make it with `mtrlx evaluate` or `mtrlx reproduce`)")
    chk.out_dir("--out", out)
    r = report(episodes_dir, out, bootstrap_seed=seed)
    print_table(_report_table(r.summary))
    wrote(r.written)


def _report_table(summary: Any) -> Any:
    """The paper's two tables in one: per agent spec and world, the mean final reward and the mean
    length with their 95% intervals over seeds, as ``summary.csv`` and the README print them."""
    from rich.table import Table
    from rich.text import Text

    from mtrlx.evaluate.runner import format_cell

    rows = {(r["world"], r["agent"]): r for r in summary.to_dict("records")}
    worlds = list(dict.fromkeys(summary["world"]))
    table = Table(title="mean final reward and episode length, 95% interval over seeds (summary.csv)")
    table.add_column("agent")
    for w in worlds:
        table.add_column(f"{w} reward", justify="right")
        table.add_column(f"{w} length", justify="right")
    for spec in dict.fromkeys(summary["agent"]):
        cells = []
        for w in worlds:
            r = rows.get((w, spec))
            cells += [format_cell(r, "final_reward", 2), format_cell(r, "length", 1)] if r is not None else ["–", "–"]
        table.add_row(Text(str(spec)), *cells)  # Text: "[posterior=...]" is not markup
    return table


# ``reproduce`` and ``sweep`` live in cli_experiments.py.
# isort: off
from mtrlx.cli import experiments as cli_experiments  # noqa: E402, F401
from mtrlx.cli import learned as cli_learned  # noqa: E402, F401  (train-policy)
# isort: on


def main() -> None:
    try:
        app()
    except MtrlxError as e:  # errors raised outside a command body (e.g. option callbacks)
        err_console.print(f"[bold red]error:[/] {escape(str(e))}", highlight=False, soft_wrap=True)
        sys.exit(2)


if __name__ == "__main__":
    main()
