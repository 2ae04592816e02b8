"""The design card's commands as typed (collect, train-vae, evaluate, report), on a small world given by
path: byte-identical reruns, stale models refused with a hint that works when copied, output that
survives a pipe."""

from __future__ import annotations

import hashlib
import shlex
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mtrlx.cli.app import app

TOY_A = """\
..........
...GGGG...
..........
..........
....S.....
..........
..........
..........
RR......BB
RR......BB
"""
TOY_B = TOY_A.replace("G", "Y").replace("RR", "xx").replace("BB", "RR").replace("xx", "BB")


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _run(runner: CliRunner, *args: str) -> str:
    r = runner.invoke(app, list(args))
    assert r.exit_code == 0, (args, r.stdout, r.stderr, r.exception)
    lines = r.stdout.strip().splitlines()
    assert lines and lines[-1].startswith("wrote "), r.stdout  # the last line names the files written
    return r.stdout


@pytest.fixture
def toy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "toy"
    folder.mkdir()
    (folder / "a_green.txt").write_text(TOY_A)
    (folder / "b_yellow.txt").write_text(TOY_B)
    (folder / "world.toml").write_text("max_steps = 12\n")
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    return folder


def test_design_card_sequence_reruns_byte_identical(toy: Path, runner: CliRunner) -> None:
    w = str(toy)
    r = runner.invoke(app, ["evaluate", "--agent", "mtrl0", "--world", w, "--episodes", "5"])
    # A world given by path: the hint names the path (a copied `--world toy` would be an unknown name).
    assert r.exit_code == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert f"mtrlx collect --world {shlex.quote(w)}" in r.stderr and f"mtrlx train-vae --world {shlex.quote(w)}" in r.stderr
    _run(runner, "collect", "--world", w, "--episodes", "300")
    out = _run(runner, "train-vae", "--world", w, "--epochs", "4")
    models = [Path("runs/toy") / n for n in ("vae_seed0.pt", "vae_tuned_seed0.pt", "rbm_seed0.pt")]
    assert all(str(p) in out for p in models)  # train-vae fits the RBM too
    csv = Path("results/episodes/toy__mtrl-alpha__seed0.csv")
    ev = _run(runner, "evaluate", "--agent", "mtrl-alpha", "--world", w, "--episodes", "20", "--batch-size", "7")
    # Not a terminal: a plain table, every number whole (rich would cut it at 80 columns).
    header, row = ev.splitlines()[:2]
    assert "┃" not in ev and "…" not in ev and header.split()[:3] == ["world", "agent", "episodes"]
    assert row.split()[:3] == ["toy", "mtrl-alpha", "20"] and len(row) > 100  # wider than a cut table
    _run(runner, "report")
    assert Path("results/table_reward.csv").exists()
    before = {p: _sha(p) for p in [*models, csv]}
    for p in models:  # no temp file name inside the zip: names depend on nothing but the weights
        assert all(n.startswith("archive/") for n in zipfile.ZipFile(p).namelist())
    _run(runner, "train-vae", "--world", w, "--epochs", "4")
    _run(runner, "evaluate", "--agent", "mtrl-alpha", "--world", w, "--episodes", "20", "--batch-size", "7")
    assert {p: _sha(p) for p in before} == before

    # One cell of the world changes: its models are refused with the command that retrains them.
    (toy / "a_green.txt").write_text(TOY_A.replace("..........\n", "#.........\n", 1))
    r = runner.invoke(app, ["evaluate", "--agent", "mtrl0", "--world", w, "--episodes", "5"])
    assert r.exit_code == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "changed" in r.stderr and f"mtrlx train-vae --world {shlex.quote(w)} --seed 0" in r.stderr
    r = runner.invoke(app, ["train-rbm", "--world", w])  # the VAE is stale too: refitting the RBM is refused
    assert r.exit_code == 2 and "train-vae" in r.stderr
    _run(runner, "collect", "--world", w, "--episodes", "300")
    _run(runner, "train-vae", "--world", w, "--epochs", "4")
    _run(runner, "evaluate", "--agent", "mtrl0", "--world", w, "--episodes", "5")


def test_train_missing_fits_only_what_is_missing(toy: Path, runner: CliRunner) -> None:
    w = str(toy)
    _run(runner, "collect", "--world", w, "--episodes", "300")
    _run(runner, "train-vae", "--world", w, "--epochs", "3", "--no-rbm")
    vae = Path("runs/toy/vae_seed0.pt")
    sha = _sha(vae)
    r = runner.invoke(app, ["evaluate", "--agent", "mtrl0", "--world", w, "--episodes", "4"])
    assert r.exit_code == 2 and "rbm" in r.stderr and f"mtrlx train-rbm --world {shlex.quote(w)}" in r.stderr
    out = _run(runner, "evaluate", "--agent", "mtrl0", "--world", w, "--episodes", "4", "--train-missing")
    assert _sha(vae) == sha and Path("runs/toy/rbm_seed0.pt").exists() and "toy__mtrl0__seed0.csv" in out


def test_render_without_out_and_plain_tables(toy: Path, runner: CliRunner) -> None:
    out = _run(runner, "render", "--agent", "random", "--world", str(toy))
    gif = Path("results/figures/episodes/toy__random__seed0__ep0.gif")
    assert gif.exists() and out.strip().splitlines()[-1] == f"wrote {gif}"
    r = runner.invoke(app, ["agents", "list"])
    assert r.exit_code == 0 and "mtrl-alpha" in r.stdout and "│" not in r.stdout


def test_world_ref_names_a_path_world_by_its_path(toy: Path) -> None:
    from mtrlx.identity import command, world_digest, world_ref
    from mtrlx.registry import get_world
    from mtrlx.worlds.world import load_world

    assert world_ref(get_world("bw-h")) == "bw-h"
    w = load_world(toy)
    assert Path(world_ref(w)).resolve() == toy.resolve()
    assert command("train-vae", w, 3, Path("elsewhere")).endswith("--seed 3 --runs elsewhere")
    d = world_digest(w)
    (toy / "b_yellow.txt").write_text(TOY_B.replace("....S.....", "....S....#"))
    assert world_digest(load_world(toy)) != d


def test_gym_make_with_module_prefix_in_a_fresh_interpreter() -> None:
    code = ("import gymnasium as gym; e = gym.make('mtrlx:mtrlx/BW-H-v0'); o, i = e.reset(seed=0); "
            "print(sorted(o), o['image'].shape, o['mask'].shape, o['position'].shape, sorted(i))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "['image', 'mask', 'position'] (3, 28, 28) (28, 28) (2,) ['steps', 'variant', 'variant_name']"


def test_loss_curve_figure_from_stored_history(tmp_path: Path) -> None:
    from mtrlx.errors import DataError
    from mtrlx.models.plots import loss_curve_figure

    meta = {"history": {"epochs": [1, 2, 3], "loss": [9.0, 5.0, 4.0], "rec": [8.0, 4.0, 3.0], "kl": [1.0] * 3}}
    p = loss_curve_figure(meta, tmp_path / "loss.png")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(DataError):
        loss_curve_figure({"history": {"loss": []}}, tmp_path / "none.png")
