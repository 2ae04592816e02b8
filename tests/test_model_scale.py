"""The generative model beyond the paper's worlds (issue 20): told nothing but the grid.

Worlds are generated here (``mtrlx.worlds.generate``), never registered, so nothing in the model can
be a rule fitted to ``worlds/``. Budgets are small (1000 episodes, 15 VAE epochs); the default
commands' numbers are in ``results/scaling/quality_v2.md``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mtrlx.data.collect import collect, dataset_path, save_dataset, walk_steps
from mtrlx.models.checkpoint import rbm_path
from mtrlx.models.quality import classify_maps, measure
from mtrlx.models.sampler import PosteriorSampler
from mtrlx.models.state_count import count_states, unconfirmed_cells
from mtrlx.models.state_maps import informative_mask
from mtrlx.models.train import train_models
from mtrlx.models.vae import VAEConfig
from mtrlx.registry import get_world
from mtrlx.worlds.generate import FamilyParams, generate_world
from mtrlx.worlds.world import World, load_world

COLLECT = 1000
VAE_EPOCHS = 15


def _generated(tmp_path: Path, size: int, variants: int, marker: str, seed: int) -> World:
    out = tmp_path / f"gen{size}-v{variants}-{marker}-s{seed}"
    generate_world(FamilyParams(height=size, width=size, variants=variants, marker=marker, seed=seed), out)
    return load_world(out)


def test_walk_rule_keeps_the_paper_worlds_and_grows_with_the_grid(tmp_path: Path) -> None:
    for name in ("bw-e", "bw-h", "quad"):
        w = get_world(name)
        assert walk_steps(w) == w.max_steps  # the paper's data are unchanged by the rule
    big = _generated(tmp_path, 112, 2, "behind", 0)
    assert walk_steps(big) == 4 * big.max_steps  # f = sqrt(112 * 112 / 784) = 4, no walls
    ds = collect(big, 4, 0)
    assert ds.meta["walk_steps"] == 4 * big.max_steps and ds.lengths.max() <= 4 * big.max_steps


@pytest.mark.parametrize(("size", "variants", "marker", "seed", "data_seed"), [
    (28, 8, "side", 3, 3), (28, 16, "behind", 0, 0), (56, 4, "on-the-way", 6, 6), (56, 8, "behind", 7, 7),
    # the EM from a grown template set landed worse than the set itself and the count stopped at 15
    (28, 16, "side", 3, 0)])
def test_states_are_counted_from_the_data(tmp_path: Path, size: int, variants: int, marker: str, seed: int,
                                          data_seed: int) -> None:
    """The count reads only the collected maps; it must equal the number of variant files."""
    w = _generated(tmp_path, size, variants, marker, seed)
    ds = collect(w, 2000, data_seed)
    found = count_states(ds, informative_mask(ds.images, ds.masks))
    assert found.n_states == variants, found.summary()


def test_unconfirmed_cells_are_those_no_sample_of_that_template_alone_saw() -> None:
    """Two templates that differ on cells 0 and 2 (cell 1 is shared). A sample that saw only the
    shared cell fits both and confirms nothing; one that saw cell 0 (or 2) fits one template alone
    and confirms that cell for it."""
    A, B, X, P, Q = 1, 2, 3, 4, 5
    templates = np.array([[[A, X, P]], [[B, X, Q]]])
    o = np.array([[[A, 0, 0]], [[0, 0, Q]], [[0, X, 0]]])
    s = np.array([[[1, 0, 0]], [[0, 0, 1]], [[0, 1, 0]]], dtype=bool)
    assert unconfirmed_cells(o, s, templates) == [1, 1]  # template 0 lacks cell 2, template 1 cell 0
    o2, s2 = np.concatenate([o, [[[A, 0, P]]]]), np.concatenate([s, [[[1, 0, 1]]]])
    assert unconfirmed_cells(o2, s2, templates) == [0, 1]
    assert unconfirmed_cells(o2[:, :, :1], s2[:, :, :1], templates[:1, :, :1]) == [0]  # one template: nothing decisive


def test_the_paper_world_data_confirm_every_state(tmp_path: Path) -> None:
    """BW-H's random data show each variant's marker with its goal often: no state rests on a guess,
    so ``train-rbm`` does not suggest a directed round there."""
    ds = collect(get_world("bw-h"), 1000, 0)
    found = count_states(ds, informative_mask(ds.images, ds.masks))
    assert found.n_states == 2 and found.unconfirmed == [0, 0]
    assert found.summary()["unconfirmed_cells"] == [0, 0]


@pytest.mark.parametrize(("size", "variants", "marker", "seed"), [(56, 4, "behind", 0), (28, 8, "behind", 0)])
def test_generated_world_model_meets_the_quality_targets(
    tmp_path: Path, size: int, variants: int, marker: str, seed: int,
) -> None:
    """Default collection rule and RBM, small VAE budget: the likelihood posterior draws every
    variant right, the uninformed shares are fair and the model holds V states it found itself."""
    w = _generated(tmp_path, size, variants, marker, seed)
    save_dataset(collect(w, COLLECT, seed), dataset_path(tmp_path, w.name, seed))
    train_models(tmp_path, w, seed, vae_config=VAEConfig(epochs=VAE_EPOCHS))
    meta = json.loads(rbm_path(tmp_path, w.name, seed).with_suffix(".json").read_text())
    assert meta["states_found"] == variants
    sampler = PosteriorSampler.load(tmp_path, w, seed, posterior="likelihood")
    q = measure(sampler, w, seed, episodes=500, states_found=meta["states_found"])
    detail = q.to_dict()
    for key in ("map_acc_min", "goal_acc_min", "marker_acc_min", "informed_right"):
        assert detail[key] >= 0.99, (key, detail)
    # A window that shows nothing decisive gets the prior (Bayes' rule), and the prior is the data's
    # own mixing weights, fair within 0.05. The shares are counts of 10 draws per held-out map, so
    # they are held to the prior within their sampling error (3 standard errors), not to 1 / V.
    state_variant, _ = classify_maps(w, sampler.state_maps())
    prior = np.bincount(state_variant, weights=np.exp(sampler.rbm.log_prior.numpy()), minlength=variants)
    assert np.abs(prior - 1 / variants).max() <= 0.05, (prior, detail)
    for key, n in (("uninformed_shares", detail["uninformed_n"]), ("start_shares", 200)):
        shares = np.array([float(s) for s in detail[key].split()])
        if n == 0 or np.isnan(shares).all():
            continue
        tol = 0.01 + 3 * np.sqrt(prior * (1 - prior) / (10 * n))
        assert (np.abs(shares - prior) <= tol).all(), (key, shares, prior, tol, detail)


def test_alg1_start_shares_on_bw_h_are_fair(tmp_path: Path) -> None:
    """The paper's posterior, calibrated at the start-window code: the window every episode starts
    with gives each variant >= 0.4 on every seed (uncalibrated or calibrated at the uninformed maps'
    mean code, seeds went 1.00 / 0.00)."""
    w = get_world("bw-h")
    mins = []
    for seed in (0, 1, 2):
        save_dataset(collect(w, COLLECT, seed), dataset_path(tmp_path, w.name, seed))
        train_models(tmp_path, w, seed, vae_config=VAEConfig(epochs=VAE_EPOCHS))
        meta = json.loads(rbm_path(tmp_path, w.name, seed).with_suffix(".json").read_text())
        assert meta["history"]["calibration"]["calibrated_at"] == "start"
        q = measure(PosteriorSampler.load(tmp_path, w, seed, posterior="alg1"), w, seed, episodes=200)
        mins.append(q.start_share_min)
    assert min(mins) >= 0.4, mins


def test_train_rbm_names_the_thin_states_and_the_round_that_fills_them(capsys: pytest.CaptureFixture[str]) -> None:
    from mtrlx.cli.models import thin_data_hint

    w = get_world("quad")
    thin_data_hint(Path("runs"), w, 3, {"states_found": 4, "unconfirmed_cells": [0, 0, 0, 0]})
    assert capsys.readouterr().out == ""  # nothing unconfirmed: nothing said
    thin_data_hint(Path("/tmp/r"), w, 3, {"states_found": 4, "unconfirmed_cells": [0, 5, 0, 2]})
    out = " ".join(capsys.readouterr().out.split())
    assert "2 of 4 states rest on guesses at 7 cells" in out
    assert "mtrlx collect --world quad --seed 3 --runs /tmp/r --explore 1000" in out
