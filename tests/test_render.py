"""Episode figures: traces, path PNGs, bonus maps, GIFs and the ``mtrlx render`` command."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from mtrlx.analysis.render import (
    bonus_figure,
    bonus_map,
    episode_gif,
    path_figure,
    render_episode,
    run_episode,
)
from mtrlx.cli.app import app
from mtrlx.evaluate.runner import evaluate
from mtrlx.models.exact import ExactPosteriorSampler
from mtrlx.worlds.world import World, load_world

TINY_A = "..GG...\n.......\n.......\n.......\n...S...\n.......\n.......\n.......\nR.....B\n"
TINY_B = TINY_A.replace("G", "Y").replace("R.....B", "B.....R")
EXACT = {"posterior": "exact"}


@pytest.fixture(scope="module")
def tiny_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("tiny_render")
    (d / "a_green.txt").write_text(TINY_A)
    (d / "b_yellow.txt").write_text(TINY_B)
    return d


@pytest.fixture(scope="module")
def tiny(tiny_dir: Path) -> World:
    return load_world(tiny_dir, name="tiny")


def test_trace_matches_an_evaluate_episode_with_batch_size_one(tiny: World) -> None:
    t = run_episode(tiny, "mtrl-info", seed=2, episode=3, options=EXACT)
    df = evaluate(tiny, "mtrl-info", episodes=4, seed=2, batch_size=1, options=EXACT)
    row = df.iloc[3]
    assert t.steps == row["steps"] and t.outcome == row["outcome"] and t.variant == row["variant"]
    assert len(t.positions) == t.steps + 1 == len(t.masks) and len(t.actions) == t.steps
    assert t.means is not None and t.means.shape == (t.steps, 3, *tiny.shape)
    assert t.bonus is not None and t.bonus.shape == (t.steps, *tiny.shape)
    # consecutive positions differ by at most one move
    assert (np.abs(np.diff(t.positions, axis=0)).sum(1) <= 1).all()


def test_gif_has_one_frame_per_observation_and_is_reproducible(tiny: World, tmp_path: Path) -> None:
    t = run_episode(tiny, "mtrl-alpha", seed=0, options=EXACT)
    a, b = episode_gif(t, tmp_path / "a.gif", scale=4), episode_gif(t, tmp_path / "b.gif", scale=4)
    assert a.read_bytes() == b.read_bytes()
    with Image.open(a) as im:
        assert im.n_frames == t.steps + 1
        assert im.size[0] > 3 * tiny.shape[1] * 4  # three panels side by side


def test_agents_without_a_model_render_the_seen_map_only(tiny: World, tmp_path: Path) -> None:
    t = run_episode(tiny, "bayes", seed=0)
    assert t.means is None and t.bonus is None
    with Image.open(episode_gif(t, tmp_path / "b.gif", scale=4)) as im:
        assert im.size[0] == tiny.shape[1] * 4


def test_path_and_bonus_figures(tiny: World, tmp_path: Path) -> None:
    t = run_episode(tiny, "mtrl0", seed=0, options=EXACT)
    p = path_figure(t, tmp_path / "path.png")
    b = bonus_map(tiny, ExactPosteriorSampler(tiny), alpha=0.5)
    assert b.shape == tiny.shape and np.isclose(b.max(), 0.5 * np.tanh(1 + 1e-3))
    q = bonus_figure([(tiny, b), (tiny, b)], tmp_path / "bonus.png", alpha=0.5)
    for f in (p, q):
        with Image.open(f) as im:
            assert im.format == "PNG" and im.size[0] > 100
    assert path_figure(t, tmp_path / "again.png").read_bytes() == p.read_bytes()


def test_render_episode_refuses_other_suffixes(tiny: World, tmp_path: Path) -> None:
    from mtrlx.errors import MtrlxError

    with pytest.raises(MtrlxError, match=r"\.gif"):
        render_episode(tiny, "random", tmp_path / "x.jpg")


def test_cli_render(tiny_dir: Path, tmp_path: Path, runner) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "ep.gif"
    r = runner.invoke(app, ["render", "--agent", "mtrl-info", "--world", str(tiny_dir), "--out", str(out),
                            "-o", "posterior=exact", "--seed", "1", "--scale", "3"])
    assert r.exit_code == 0, r.output
    assert out.exists() and "steps" in r.output
    r = runner.invoke(app, ["render", "--agent", "mtrl-info", "--world", str(tiny_dir), "--out", str(out),
                            "-o", "nonsense=1"])
    assert r.exit_code == 2 and "no option" in r.output


def test_cli_evaluate_record(tiny_dir: Path, tmp_path: Path, runner, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.chdir(tmp_path)
    r = runner.invoke(app, ["evaluate", "--agent", "mtrl0", "--world", str(tiny_dir), "-n", "3", "--batch-size", "1",
                            "-o", "posterior=exact", "--record", "2", "--out", str(tmp_path / "e.csv")])
    assert r.exit_code == 0, r.output
    gifs = sorted((tmp_path / "results" / "figures" / "episodes").glob("*.gif"))
    assert [g.name for g in gifs] == [f"{tiny_dir.name}__mtrl0__seed0__ep{e}.gif" for e in (0, 1)]
    import pandas as pd

    steps = pd.read_csv(tmp_path / "e.csv")["steps"].tolist()
    for g, n in zip(gifs, steps[:2], strict=True):  # batch size 1: the GIF is the CSV's episode
        with Image.open(g) as im:
            assert im.n_frames == n + 1
