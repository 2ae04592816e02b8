"""The directed collection round (``mtrlx collect --explore``): where the model is unsure, it looks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from mtrlx.agents.explore import append_datasets, directed_collect, disputed_cells
from mtrlx.cli import app
from mtrlx.data.collect import collect, coverage_summary, dataset_path, load_dataset
from mtrlx.worlds.generate import FamilyParams, generate_world
from mtrlx.worlds.world import load_world


def _world(tmp_path: Path, size: int = 28, variants: int = 4, marker: str = "behind", seed: int = 2):
    folder = tmp_path / f"gen{size}-v{variants}"
    generate_world(FamilyParams(height=size, width=size, variants=variants, marker=marker, seed=seed), folder)
    return load_world(folder)


def test_directed_walks_see_marker_and_good_goal_where_random_walks_rarely_do(tmp_path: Path) -> None:
    world = _world(tmp_path)
    hyp = np.stack([world.cells(v) for v in range(world.n_variants)])  # a right model's hypotheses
    assert disputed_cells(hyp).sum() == world.distinguishing_mask().sum()
    directed = directed_collect(world, hyp, 200, 0)
    rand = collect(world, 200, 0)
    d, r = coverage_summary(directed, world), coverage_summary(rand, world)
    assert d["marker_and_good"] >= 0.95 and d["goal_min"] >= 0.95, d
    assert d["marker_and_good"] > r["marker_and_good"] + 0.4, (d, r)
    # A goal ends a walk; the directed walker never steps onto one it has seen.
    assert (directed.outcomes == 0).mean() >= 0.95
    # Same seed, same bytes; the batch size does not change an episode.
    again = directed_collect(world, hyp, 200, 0, batch_size=64)
    assert np.array_equal(directed.images, again.images) and np.array_equal(directed.lengths, again.lengths)
    other = directed_collect(world, hyp, 200, 1)
    assert not np.array_equal(directed.images, other.images)


def test_no_disagreement_means_the_unseen_rest(tmp_path: Path) -> None:
    world = _world(tmp_path, variants=2)
    one = np.stack([world.cells(0)] * 2)  # a model that draws one map twice: nothing disputed
    assert not disputed_cells(one).any()
    ds, rand = directed_collect(world, one, 40, 0), collect(world, 40, 0)
    # It walks to unseen cells rather than wander: more of the map seen than by random walks.
    assert ds.masks.mean() > rand.masks.mean() + 0.1, (ds.masks.mean(), rand.masks.mean())


def test_append_keeps_both_rounds_in_order() -> None:
    a = collect("bw-e", 5, 0)
    b = collect("bw-e", 3, 1)
    both = append_datasets(a, b)
    assert len(both) == 8 and np.array_equal(both.images[5:], b.images)
    assert len(both.meta["rounds"]) == 2 and "then" in both.meta["collector"]


def test_cli_explore_appends_then_refuses_until_retrained(tmp_path: Path) -> None:
    runs, world = tmp_path / "runs", _world(tmp_path, variants=2)
    cli = CliRunner()
    for args in (["collect", "--world", str(world.path), "--runs", str(runs), "--episodes", "300"],
                 ["train-vae", "--world", str(world.path), "--runs", str(runs), "--epochs", "3"]):
        r = cli.invoke(app, args)
        assert r.exit_code == 0, r.output
    explore = ["collect", "--world", str(world.path), "--runs", str(runs), "--explore", "40"]
    r = cli.invoke(app, explore)
    assert r.exit_code == 0 and "retrain" in r.output, r.output
    ds = load_dataset(dataset_path(runs, world.name, 0), world)
    assert len(ds) == 340 and [k["config"]["episodes"] for k in ds.meta["rounds"]] == [300, 40]
    r = cli.invoke(app, explore)  # the model was trained on the 300: stale now
    assert r.exit_code != 0 and "trained on another dataset" in r.output and "Traceback" not in r.output
    assert json.loads(json.dumps(ds.meta))["rounds"][1]["collector"].startswith("directed")
