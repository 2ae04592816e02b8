"""A right model by default (issue 36): the directed round runs where the data alone say they are
thin, on every default path that trains; ``--directed off`` turns it off; the model JSON says
whether it ran and why; where the rule does not fire the data are the random round's bytes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mtrlx.data.collect import collect, dataset_path, load_dataset, save_dataset
from mtrlx.models.checkpoint import json_path, rbm_path, vae_path
from mtrlx.models.directed import DIRECTED_EPISODES, collect_for_training, decide, ensure_directed
from mtrlx.models.ensure import ensure_models
from mtrlx.models.state_maps import informative_mask
from mtrlx.models.vae import VAEConfig
from mtrlx.registry import get_world
from mtrlx.worlds.world import CHARS, World


def three() -> World:
    """11 x 9, three variants: the marker (row 0) names which of three goals (row 10) is blue. 40
    random walks of 30 steps leave a state unconfirmed (80 do not)."""
    maps = []
    for k, m in enumerate("GYC"):
        g = [list(".........") for _ in range(11)]
        g[5][4], g[0][4] = "S", m
        for j, c in enumerate((0, 4, 8)):
            g[10][c] = "B" if j == k else "R"
        maps.append(np.array([[CHARS.index(ch) for ch in r] for r in g], dtype=np.int8))
    return World("three", np.stack(maps), ("g", "y", "c"), np.ones(3) / 3, (5, 4), max_steps=30)


def test_thin_data_get_the_round_and_the_model_json_says_why(tmp_path: Path) -> None:
    w = three()
    made = ensure_models(tmp_path, w, 0, episodes=40, vae_config=VAEConfig(epochs=2))
    ds = load_dataset(dataset_path(tmp_path, w.name, 0), w)
    assert len(ds) == 40 + DIRECTED_EPISODES and dataset_path(tmp_path, w.name, 0) in made
    rec = ds.meta["directed"]
    assert rec["ran"] and rec["mode"] == "auto" and "rest on guesses" in rec["reason"]
    assert sum(rec["unconfirmed_cells"]) > 0
    for p in (vae_path(tmp_path, w.name, 0), rbm_path(tmp_path, w.name, 0)):
        assert json.loads(json_path(p).read_text())["directed"] == rec
    # the round went where the variants differ: nearly every one of its samples saw a varying cell,
    # and the data it leaves are no longer thin
    info = informative_mask(ds.images, ds.masks)
    assert info[40:].mean() > 0.95 and info[40:].mean() > info[:40].mean()
    assert not decide(ds, "auto")[0]


def test_off_keeps_the_random_round_and_says_so(tmp_path: Path) -> None:
    w = three()
    ensure_models(tmp_path, w, 0, episodes=40, vae_config=VAEConfig(epochs=1), directed="off")
    ds = load_dataset(dataset_path(tmp_path, w.name, 0), w)
    assert len(ds) == 40 and np.array_equal(ds.images, collect(w, 40, 0).images)
    rec = json.loads(json_path(rbm_path(tmp_path, w.name, 0)).read_text())["directed"]
    assert rec["ran"] is False and "off" in rec["reason"]


def test_where_the_rule_does_not_fire_the_data_are_the_random_bytes() -> None:
    w = get_world("bw-e")
    ds, rand = collect_for_training(w, 300, 4), collect(w, 300, 4)
    for field in ("images", "masks", "variants", "lengths", "outcomes"):
        assert np.array_equal(getattr(ds, field), getattr(rand, field))
    assert ds.meta["directed"]["ran"] is False and ds.meta["directed"]["unconfirmed_cells"] == [0, 0]


def test_a_dataset_from_collect_gets_the_round_before_training_once(tmp_path: Path) -> None:
    w = three()
    path = dataset_path(tmp_path, w.name, 0)
    save_dataset(collect(w, 40, 0), path)  # `mtrlx collect`: no record yet
    rec, rewritten = ensure_directed(tmp_path, w, 0)
    assert rewritten and rec["ran"] and len(load_dataset(path, w)) == 40 + DIRECTED_EPISODES
    before = path.read_bytes()
    rec2, rewritten2 = ensure_directed(tmp_path, w, 0)
    assert not rewritten2 and rec2 == rec and path.read_bytes() == before  # one round, kept
