"""`mtrlx worlds list/show/export` and `mtrlx agents list` through the Typer app."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from mtrlx.analysis.figures import LABEL_HEIGHT
from mtrlx.cli.app import app
from mtrlx.worlds.world import load_world


def test_worlds_list(runner: CliRunner) -> None:
    res = runner.invoke(app, ["worlds", "list"])
    assert res.exit_code == 0, res.output
    for name in ("bw-e", "bw-h", "quad"):
        assert name in res.stdout
    assert "28x28" in res.stdout and "(7, 14)" in res.stdout


@pytest.mark.parametrize("variants,scale", [(["--variant", "0"], 16), ([], 20)])
def test_worlds_show_png(variants: list[str], scale: int, runner: CliRunner, tmp_path: Path) -> None:
    out = tmp_path / "fig" / "out.png"
    res = runner.invoke(app, ["worlds", "show", "bw-h", *variants, "--png", str(out), "--scale", str(scale)])
    assert res.exit_code == 0, res.output
    assert "a_green" in res.stdout and ("b_yellow" in res.stdout) == (not variants)
    assert out.exists() and not list(out.parent.glob("*.tmp"))
    n = 1 if variants else 2
    with Image.open(out) as im:
        assert im.format == "PNG"
        # scale pixels per cell, variants side by side with a 2-cell gap
        assert im.size == ((28 * n + 2 * (n - 1)) * scale, 28 * scale + LABEL_HEIGHT)  # + variant names
        px = np.asarray(im.convert("RGB"))
    # cell (7, 14) of bw-h is the start: white in the figure (interior pixel, off the grid lines)
    assert (px[7 * scale + scale // 2, 14 * scale + scale // 2] == 255).all()
    # The figure shows the map's colours: some pure green (marker), red and blue (goals).
    for colour in ((0, 255, 0), (255, 0, 0), (0, 0, 255)):
        assert (px == colour).all(-1).any(), colour


def test_worlds_show_variant_by_name_and_folder(runner: CliRunner, make_world: Callable[..., Path]) -> None:
    res = runner.invoke(app, ["worlds", "show", "quad", "--variant", "c_cyan"])
    assert res.exit_code == 0 and "variant 2 (c_cyan)" in res.stdout
    folder = make_world({"v.txt": "#.......B\n.S.......\n"}, name="tiny")
    res = runner.invoke(app, ["worlds", "show", str(folder)])
    assert res.exit_code == 0 and "tiny variant 0 (v)" in res.stdout
    res = runner.invoke(app, ["worlds", "show", "bw-h", "--variant", "5"])
    assert res.exit_code == 2 and "has no variant '5' (variants: a_green, b_yellow)" in res.stderr


def test_unknown_world(runner: CliRunner) -> None:
    for cmd in (["worlds", "show", "x"], ["worlds", "export", "x"], ["collect", "--world", "x"]):
        res = runner.invoke(app, cmd)
        assert res.exit_code == 2, cmd
        msg = res.stderr.strip()
        assert msg.startswith("error: unknown world 'x' (known: ") and "bw-e, bw-h" in msg and "\n" not in msg
        assert "Traceback" not in res.output


def test_error_messages_are_not_rich_markup(runner: CliRunner, make_world: Callable[..., Path]) -> None:
    # A message quoting "[...]" is printed literally, not swallowed as rich markup.
    folder = make_world({"a.txt": "S.B\n[b]\n"}, name="[bold]w[/]")
    res = runner.invoke(app, ["worlds", "show", str(folder)])
    assert res.exit_code == 2 and "unknown cell character '['" in res.stderr
    assert f"{folder / 'a.txt'}:2:1:" in res.stderr


def test_worlds_export_default_dest_and_txt(runner: CliRunner, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["worlds", "export", "bw-e"])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in (tmp_path / "bw-e-png").iterdir()) == ["a_green.png", "b_yellow.png", "world.toml"]
    res = runner.invoke(app, ["worlds", "export", "bw-e", "--format", "gif", "--out", "x"])
    assert res.exit_code == 2 and "unknown export format 'gif'" in res.stderr
    a = load_world(tmp_path / "bw-e-png")
    assert a.name == "bw-e-png" and a.start == (0, 14)


def test_agents_list(runner: CliRunner) -> None:
    res = runner.invoke(app, ["agents", "list"])
    assert res.exit_code == 0, res.output
    for name in ("random", "oracle", "strl", "mtrl0", "mtrl-alpha", "mtrl-info", "bayes"):
        assert name in res.stdout


def test_help_runs(runner: CliRunner) -> None:
    for cmd in ([], ["worlds"], ["worlds", "show", "--help"], ["collect", "--help"]):
        res = runner.invoke(app, cmd)
        assert res.exit_code in (0, 2) and "Traceback" not in res.output
        assert "Usage" in res.output
