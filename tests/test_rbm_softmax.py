"""The softmax hidden layer: free state means where binary units force a parallelogram, exact
calibration of the state shares, save/load, and Algorithm 1 (untuned VAE) fair on four variants."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from conftest import WORLDS

from mtrlx.data.collect import collect
from mtrlx.models.checkpoint import load_rbm, save_rbm
from mtrlx.models.quality import classify_maps
from mtrlx.models.rbm import RBMConfig, calibrate_hidden_bias, hidden_layout, train_rbm
from mtrlx.models.sampler import PosteriorSampler
from mtrlx.models.state_count import count_states
from mtrlx.models.state_maps import informative_mask
from mtrlx.models.train import fit_rbm_to_dataset, start_window
from mtrlx.models.vae import VAEConfig, train_vae
from mtrlx.worlds.world import load_world

# Four clusters on a tetrahedron's corners: no parallelogram b, b + w1, b + w2, b + w1 + w2 fits them.
CENTRES = 2.5 * np.array([[1.0, 1.0, 1.0], [1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0]])


def _codes(n: int = 100, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.concatenate([c + 0.1 * rng.standard_normal((n, 3)) for c in CENTRES])


def _nearest(means: np.ndarray) -> np.ndarray:
    return np.sqrt(((means[:, None] - CENTRES[None]) ** 2).sum(-1)).min(1)


def test_layout_follows_the_states_found() -> None:
    assert hidden_layout(2) == (1, False)  # the paper's one binary unit
    assert hidden_layout(4) == (4, True) and hidden_layout(16) == (16, True) and hidden_layout(3) == (3, True)
    assert hidden_layout(4, "binary") == (2, False) and hidden_layout(2, "softmax") == (2, True)


def test_softmax_means_land_on_four_clusters_binary_ones_cannot() -> None:
    codes = _codes()
    soft, _ = train_rbm(codes, RBMConfig(epochs=40), seed=0, n_states=4)
    assert soft.softmax and soft.n_states == 4
    assert _nearest(soft.state_means()).max() < 0.3  # every state on a cluster...
    assert len({int(i) for i in np.sqrt(((soft.state_means()[:, None] - CENTRES) ** 2).sum(-1)).argmin(1)}) == 4
    binary, _ = train_rbm(codes, RBMConfig(epochs=40, hidden="binary"), seed=0, n_states=4)
    assert not binary.softmax and binary.n_states == 4
    assert _nearest(binary.state_means()).max() > 1.0  # ...a parallelogram leaves one far off
    # The exact mixture likelihood says the same.
    assert soft.log_likelihood(codes).mean() > binary.log_likelihood(codes).mean() + 1.0


def test_softmax_calibration_gives_the_target_shares_exactly_and_round_trips(tmp_path: Path) -> None:
    rbm, hist = train_rbm(_codes(), RBMConfig(epochs=20), seed=1, n_states=4)
    target = np.array([0.1, 0.2, 0.3, 0.4])
    z0 = np.zeros(3)
    calibrate_hidden_bias(rbm, z0, target)
    assert np.allclose(rbm.hidden_probs(z0[None])[0], target)
    assert np.allclose(np.exp(rbm.state_log_posterior(z0[None]))[0], target)
    draws = rbm.sample_hidden(np.tile(target, (20000, 1)), np.random.default_rng(0))
    assert (draws.sum(1) == 1).all() and np.allclose(draws.mean(0), target, atol=0.015)
    path = tmp_path / "rbm.pt"
    save_rbm(rbm, path, config=RBMConfig(n_hidden=4, hidden="softmax"), history=hist)
    back, meta = load_rbm(path)
    assert back.softmax and meta["softmax"] is True and back.n_states == 4
    assert np.array_equal(back.state_means(), rbm.state_means())
    assert np.array_equal(back.hidden_probs(_codes(5)), rbm.hidden_probs(_codes(5)))


def test_algorithm_1_draws_every_variant_at_the_start_of_four() -> None:
    """quad, 4 variants: with the default latent dimension and hidden layer (4 and a
    4-way softmax unit, both from the states found in the data) Algorithm 1 as written (the VAE as train-vae made it, h ~ p(h | z), decode b + W h)
    draws each variant at the start window at about its prior share, one state per variant. (With
    the paper's 2 dimensions and 2 binary units, quad's start windows drew one variant never.)"""
    world = load_world(WORLDS / "quad")  # the start window shows no marker
    ds = collect(world, 1000, 0)
    found = count_states(ds, informative_mask(ds.images, ds.masks))
    assert found.n_states == 4
    vae, _ = train_vae(ds, VAEConfig(), seed=0, n_states=found.n_states)
    assert vae.config.latent_dim == 4  # the latent follows the states found (VAEConfig.latent_for)
    rbm, hist = fit_rbm_to_dataset(vae, ds, RBMConfig(), seed=0, tune_decoder=False, start=start_window(world))
    assert hist["states_found"] == 4 and rbm.softmax and rbm.n_states == 4
    s = PosteriorSampler(vae, rbm, posterior="alg1")
    variant, frac = classify_maps(world, s.state_maps())
    assert sorted(variant.tolist()) == [0, 1, 2, 3] and frac.min() >= 0.5  # a state per variant
    img, msk = start_window(world)
    draws = s.sample(img, msk, 2000, np.random.default_rng(0))[0]
    shares = np.bincount(classify_maps(world, draws)[0], minlength=4) / 2000
    assert shares.min() >= 0.15, shares


def test_em_fit_recovers_means_and_unequal_weights() -> None:
    rng = np.random.default_rng(3)
    sizes = (240, 120, 40)
    codes = np.concatenate([c + 0.15 * rng.standard_normal((n, 3)) for c, n in zip(CENTRES[:3], sizes, strict=True)])
    rbm, _ = train_rbm(codes, RBMConfig(epochs=40), seed=0, n_states=3)
    assert rbm.softmax and _nearest(rbm.state_means()).max() < 0.1
    order = np.sqrt(((rbm.state_means()[:, None] - CENTRES[None, :3]) ** 2).sum(-1)).argmin(1)
    prior = np.exp(rbm.state_log_prior())
    assert np.allclose(prior[np.argsort(order)], np.array(sizes) / sum(sizes), atol=0.02), prior
    cd, _ = train_rbm(codes, RBMConfig(epochs=40, fit="cd"), seed=0, n_states=3)  # the paper's CD, kept
    assert cd.softmax and cd.log_likelihood(codes).mean() <= rbm.log_likelihood(codes).mean() + 1e-6
