"""Models: VAE, RBM, posterior sampler, checkpoints (small data, still asserting learning)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import quad_toy

from mtrlx.data.collect import collect, dataset_path, save_dataset
from mtrlx.errors import DataError, MtrlxError
from mtrlx.models.checkpoint import load_vae, rbm_path, tuned_vae_path, vae_path
from mtrlx.models.quality import classify_maps, measure
from mtrlx.models.rbm import RBMConfig, hidden_for_states, hidden_states, train_rbm
from mtrlx.models.sampler import PosteriorSampler
from mtrlx.models.state_maps import informative_mask
from mtrlx.models.train import fit_rbm_to_dataset, train_models, train_rbm_for
from mtrlx.models.vae import MaskedConvVAE, VAEConfig, train_vae
from mtrlx.worlds.world import load_world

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
TOY_CFG = VAEConfig(epochs=40, lr=1e-2, batch_size=64)


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("toy") / "toy"
    folder.mkdir()
    (folder / "a_green.txt").write_text(TOY_A)
    (folder / "b_yellow.txt").write_text(TOY_B)
    (folder / "world.toml").write_text("max_steps = 12\n")
    world = load_world(folder)
    ds = collect(world, 400, 0)
    return world, ds


@pytest.fixture(scope="module")
def toy_models(toy):
    """(tuned VAE, RBM, VAE history, RBM history, VAE as train_vae made it)."""
    world, ds = toy
    vae, hist = train_vae(ds, TOY_CFG, seed=0)
    untuned = copy.deepcopy(vae)
    rbm, rhist = fit_rbm_to_dataset(vae, ds, RBMConfig(), seed=0)
    return vae, rbm, hist, rhist, untuned


def test_vae_shapes_any_size() -> None:
    for h, w in ((28, 28), (12, 12), (9, 13), (5, 7)):
        m = MaskedConvVAE(h, w, VAEConfig(decoder="hybrid"))
        mu, ls = m.encode(torch.zeros(3, 3, h, w), torch.zeros(3, h, w))
        assert mu.shape == ls.shape == (3, 2)
        assert m.decode(mu).shape == (3, 3, h, w)


def test_paper_preset_is_the_papers_network() -> None:
    cfg = VAEConfig.paper()
    assert (cfg.lr, cfg.epochs, cfg.batch_size, cfg.latent_dim, cfg.recon_sigma) == (1e-4, 120, 128, 2, 0.1)
    m = MaskedConvVAE(28, 28, cfg)
    convs = [c for c in m.enc_conv if isinstance(c, torch.nn.Conv2d)]
    assert [(c.out_channels, c.kernel_size, c.stride) for c in convs] == [(64, (5, 5), (1, 1)), (128, (5, 5), (1, 1))]
    assert sum(isinstance(c, torch.nn.MaxPool2d) for c in m.enc_conv) == 2 and m.sizes[-1] == (7, 7)
    assert m.enc_fc.out_features == 64 and m.enc_mu.out_features == 2
    # the mirrored decoder: dense 64, dense 128 x 7 x 7, then 5x5 convs 128 -> 64 -> 3; no dense shortcut
    assert m.dec_fc1.out_features == 64 and m.dec_fc2.out_features == 128 * 7 * 7 and not m.use_dense
    assert [(c.in_channels, c.out_channels, c.kernel_size) for c in m.dec_convs] == [(128, 64, (5, 5)), (64, 3, (5, 5))]
    assert VAEConfig.original().decoder == "dense"  # the original encoder only, as its docstring says


def test_vae_separates_toy_variants(toy, toy_models) -> None:
    world, ds = toy
    vae, rbm, hist, _, _ = toy_models
    assert hist["loss"][-1] < hist["loss"][0] / 3
    # (alg1 on this 40-epoch toy model decodes both goal corners alike at the state means: the
    # likelihood posterior's tuned decoder is what fixes that; BW-E's alg1 is tested on a real model)
    sampler = PosteriorSampler(vae, rbm)
    maps = sampler.state_maps()
    var, frac = classify_maps(world, maps)
    assert sorted(var.tolist()) == [0, 1] and (frac > 0.95).all()
    q = measure(sampler, world, seed=0, episodes=300)
    assert q.informed_right > 0.97 and q.map_acc_min > 0.97


def test_rbm_recovers_two_clusters() -> None:
    rng = np.random.default_rng(0)
    centres = np.array([[-2.0, 0.5], [1.5, -1.0]])
    lab = rng.random(600) < 0.3
    codes = centres[lab.astype(int)] + 0.1 * rng.standard_normal((600, 2))
    rbm, hist = train_rbm(codes, RBMConfig(), seed=0, n_states=2)
    means = rbm.state_means()
    d = np.linalg.norm(means[:, None] - centres[None], axis=-1)
    assert d.min(1).max() < 0.3 and sorted(d.argmin(1).tolist()) == [0, 1]
    freq = rbm.set_state_prior(codes)
    assert abs(freq[d[:, 1].argmin()] - lab.mean()) < 0.01
    assert hist["log_likelihood"][-1] >= hist["log_likelihood"][0]


def test_hidden_for_states_and_states() -> None:
    assert [hidden_for_states(v) for v in (1, 2, 3, 4, 5, 8, 9)] == [1, 1, 2, 2, 3, 3, 4]
    assert hidden_states(2).tolist() == [[0, 0], [1, 0], [0, 1], [1, 1]]


def test_same_seed_same_weights(toy) -> None:
    _, ds = toy
    cfg = VAEConfig(epochs=2)
    a, _ = train_vae(ds, cfg, seed=3)
    b, _ = train_vae(ds, cfg, seed=3)
    c, _ = train_vae(ds, cfg, seed=4)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)
    r1, _ = train_rbm(np.random.default_rng(0).standard_normal((100, 2)), RBMConfig(epochs=3), seed=1)
    r2, _ = train_rbm(np.random.default_rng(0).standard_normal((100, 2)), RBMConfig(epochs=3), seed=1)
    assert all(torch.equal(r1.state_dict()[k], r2.state_dict()[k]) for k in r1.state_dict())


def test_sampler_api(toy, toy_models) -> None:
    world, ds = toy
    vae, rbm, _, _, untuned = toy_models
    s = PosteriorSampler(vae, rbm)
    img, msk = ds.float_images()[:7], ds.masks[:7]
    H, W = world.shape
    assert s.encode(img, msk).shape == (7, 2)
    hp = s.hidden_probs(img, msk)
    assert hp.shape == (7, 1) and ((hp >= 0) & (hp <= 1)).all()
    out = s.sample(img, msk, 5, np.random.default_rng(1))
    assert out.shape == (7, 5, 3, H, W) and out.dtype == np.float32
    again = s.sample(img, msk, 5, np.random.default_rng(1))
    assert np.array_equal(out, again)
    kept = s.sample(img, msk, 5, np.random.default_rng(1), keep_seen=True)
    assert np.array_equal(kept[:, 0][np.broadcast_to(msk[:, None] > 0, img.shape)],
                          img[np.broadcast_to(msk[:, None] > 0, img.shape)])
    alg1 = PosteriorSampler(untuned, rbm, posterior="alg1")
    assert alg1.sample(img, msk, 3, np.random.default_rng(0)).shape == (7, 3, 3, H, W)
    for post in (s, alg1):
        cells, prior = post.hypotheses()
        assert cells.shape == (2, H, W) and prior.shape == (2,) and abs(prior.sum() - 1) < 1e-9
        np.testing.assert_array_equal(cells, post.state_cells())
    np.testing.assert_allclose(s.hypotheses()[1], np.exp(rbm.log_prior.numpy()), rtol=1e-9)
    np.testing.assert_allclose(alg1.hypotheses()[1], np.exp(rbm.state_log_prior()), rtol=1e-9)
    with pytest.raises(MtrlxError, match="alg1, likelihood, vae"):
        PosteriorSampler(vae, rbm, posterior="rbm")


def test_alg1_samples_come_from_the_encoder_and_p_h_given_z(toy, toy_models) -> None:
    """Algorithm 1 as written: the encoder's mean decides p(h | z), p(h | z) decides the draws, and
    the draws decode with the untuned VAE. Injected encoders and RBMs must change the samples."""
    world, ds = toy
    vae, rbm, _, _, untuned = toy_models
    img, msk = ds.float_images()[:40], ds.masks[:40]
    alg1 = PosteriorSampler(untuned, rbm, posterior="alg1")
    # the maps are the untuned decoder's, at the MAP latents b + W h
    with torch.no_grad():
        want = untuned.decode(torch.from_numpy(rbm.state_means().astype(np.float32))).numpy()
    np.testing.assert_array_equal(alg1.state_maps(), want)
    # the draws follow p(h | z) of the encoder mean: each sample's hidden state is a Bernoulli draw
    p = rbm.hidden_probs(alg1.encode(img, msk))[:, 0]
    idx = alg1.sample_states(img, msk, 400, np.random.default_rng(0))
    np.testing.assert_allclose(idx.mean(1), p, atol=0.08)
    # an injected encoder that always answers state 1's mean: every draw is state 1, whatever the input
    calls = []

    class FixedEncoder:
        def __init__(self, z: np.ndarray) -> None:
            self.z = torch.from_numpy(z.astype(np.float32))

        def __call__(self, x: torch.Tensor, m: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            calls.append(x.shape[0])
            return self.z.expand(x.shape[0], -1), torch.zeros(x.shape[0], self.z.shape[0])

    means = rbm.state_means()
    for state in (0, 1):
        enc_vae = copy.deepcopy(untuned)
        enc_vae.encode = FixedEncoder(means[state])  # type: ignore[method-assign]
        got = PosteriorSampler(enc_vae, rbm, posterior="alg1").sample_states(img, msk, 5, np.random.default_rng(1))
        assert (got == state).all()
    assert calls == [40, 40]
    # an injected RBM whose hidden bias says "always state 1" (then 0): the draws follow it ...
    for state, shift in ((1, 1e3), (0, -1e3)):
        r = copy.deepcopy(rbm)
        W, b, c = r.params()
        r.set_params(W, b, c + shift)
        got = PosteriorSampler(untuned, r, posterior="alg1").sample_states(img, msk, 5, np.random.default_rng(1))
        assert (got == state).all()
        # ... while the likelihood posterior, which never reads p(h | z), is unchanged
        base = PosteriorSampler(vae, rbm).sample_states(img, msk, 5, np.random.default_rng(1))
        np.testing.assert_array_equal(PosteriorSampler(vae, r).sample_states(img, msk, 5, np.random.default_rng(1)), base)


def test_vae_posterior_decodes_the_encoders_own_draws(toy, toy_models) -> None:
    """``posterior="vae"`` and ``conditional_cells``: z ~ N(mu, sigma^2) of the encoder given the partial
    map, decoded by the VAE as train_vae made it (not the tuned copy, not limited to the states'
    maps); seeded by the caller's rng; an encoder that answers another latent changes the draws."""
    world, ds = toy
    vae, rbm, _, _, untuned = toy_models
    img, msk = ds.float_images()[:6], ds.masks[:6]
    s = PosteriorSampler(untuned, rbm, posterior="vae")
    out = s.sample(img, msk, 4, np.random.default_rng(5))
    assert out.shape == (6, 4, 3, *world.shape)
    np.testing.assert_array_equal(out, s.sample(img, msk, 4, np.random.default_rng(5)))
    with torch.no_grad():
        mu, logsig = untuned.encode(torch.from_numpy(img), torch.from_numpy(msk.astype(np.float32)))
        eps = torch.from_numpy(np.random.default_rng(5).standard_normal((6, 4, mu.shape[1])).astype(np.float32))
        want = untuned.decode((mu[:, None] + eps * logsig.exp()[:, None]).reshape(-1, mu.shape[1])).numpy()
    np.testing.assert_allclose(out.reshape(want.shape), want, rtol=1e-6, atol=1e-6)
    # the draws are the encoder's: a fixed encoder far from every state gives maps no state decodes to
    far = copy.deepcopy(untuned)
    far.encode = lambda x, m: (torch.full((x.shape[0], mu.shape[1]), 6.0), torch.full((x.shape[0], mu.shape[1]), -9.0))  # type: ignore[method-assign]
    moved = PosteriorSampler(far, rbm, posterior="vae").sample(img, msk, 2, np.random.default_rng(5))
    assert not np.allclose(moved, out[:, :2])
    # the likelihood sampler keeps the tuned decoder for its states and draws particles with the base VAE
    lik = PosteriorSampler(vae, rbm, base_vae=untuned)
    cells = lik.conditional_cells(img[0], msk[0], 3, np.random.default_rng(5))
    from mtrlx.worlds.world import EMPTY, START, rgb_to_cells

    expect = rgb_to_cells(s.sample(img[:1], msk[:1], 3, np.random.default_rng(5))[0])
    expect[expect == START] = EMPTY
    assert cells.shape == (3, *world.shape)
    np.testing.assert_array_equal(cells, expect)
    # what the states answer (settling, hypotheses) is alg1's
    np.testing.assert_array_equal(s.hidden_probs(img, msk), PosteriorSampler(untuned, rbm, posterior="alg1").hidden_probs(img, msk))


def test_paper_literal_rbm_fit_is_reachable(toy, toy_models) -> None:
    """fit_codes="all" and calibrate=False give the paper's RBM: fitted on every code, no bias shift."""
    world, ds = toy
    _, rbm, _, rhist, untuned = toy_models
    assert rhist["calibration"]["calibrated"] and "bias_shift" in rhist["calibration"]
    cfg = RBMConfig(fit_codes="all", calibrate=False)
    plain, hist = fit_rbm_to_dataset(copy.deepcopy(untuned), ds, cfg, seed=0, tune_decoder=False)
    cal = hist["calibration"]
    assert cal["fit_codes"] == "all" and not cal["calibrated"] and "bias_shift" not in cal
    # all codes against the informative ones: another fit; calibration then moves the hidden bias only
    uncal, _ = fit_rbm_to_dataset(copy.deepcopy(untuned), ds, RBMConfig(calibrate=False), seed=0,
                                  tune_decoder=False)
    assert not np.allclose(plain.params()[0], uncal.params()[0])
    np.testing.assert_array_equal(uncal.params()[0], rbm.params()[0])
    assert not np.allclose(uncal.params()[2], rbm.params()[2])
    with pytest.raises(MtrlxError, match="fit_codes"):
        RBMConfig(fit_codes="some").validate()


def test_jacobian_matches_autograd(toy, toy_models) -> None:
    _, ds = toy
    vae, rbm, _, _, _ = toy_models
    s = PosteriorSampler(vae, rbm)
    img, msk = ds.float_images()[:4], ds.masks[:4]
    J = s.jacobian_norm(img, msk)
    x = torch.from_numpy(img[1:2])
    m = torch.from_numpy(msk[1:2].astype(np.float32))
    full = torch.autograd.functional.jacobian(lambda xx: vae.encode(xx, m)[0], x)  # (1, D, 1, 3, H, W)
    ref = full.pow(2).sum((0, 1, 2, 3)).sqrt().numpy()
    assert J.shape == (4, *img.shape[2:])
    np.testing.assert_allclose(J[1], ref, rtol=1e-4, atol=1e-6)


def test_informative_mask_from_data(toy) -> None:
    world, ds = toy
    info = informative_mask(ds.images, ds.masks)
    diff = world.distinguishing_mask()
    truth = ((ds.masks > 0) & diff).any((1, 2))
    assert np.array_equal(info, truth)


def test_save_load_round_trip_and_faults(toy, tmp_path: Path) -> None:
    world, ds = toy
    runs = tmp_path / "runs"
    with pytest.raises(DataError, match="mtrlx collect"):
        PosteriorSampler.load(runs, world.name, 0)
    save_dataset(ds, dataset_path(runs, world.name, 0))
    with pytest.raises(DataError, match="mtrlx train-vae"):
        PosteriorSampler.load(runs, world.name, 0)
    train_models(runs, world, 0, vae_config=VAEConfig(epochs=3), rbm_config=RBMConfig(epochs=3, restarts=1))
    s = PosteriorSampler.load(runs, world.name, 0)
    img, msk = ds.float_images()[:6], ds.masks[:6]
    # the likelihood sampler's VAE is the one train-rbm tuned; vae_seed0.pt stays as train-vae wrote
    # it and is alg1's; tuning changed the decoder only, so both have the same encoder
    vae2, _ = load_vae(tuned_vae_path(runs, world.name, 0))
    vae1, _ = load_vae(vae_path(runs, world.name, 0))
    assert all(torch.equal(v, vae2.state_dict()[k]) for k, v in s.vae.state_dict().items())
    a = PosteriorSampler.load(runs, world.name, 0, posterior="alg1")
    assert a.posterior == "alg1" and all(torch.equal(v, vae1.state_dict()[k]) for k, v in a.vae.state_dict().items())
    diff = [k for k, v in vae1.state_dict().items() if not torch.equal(v, vae2.state_dict()[k])]
    assert diff and all(k.startswith("dec_") for k in diff)
    np.testing.assert_array_equal(a.jacobian_norm(img, msk), s.jacobian_norm(img, msk))
    before = vae_path(runs, world.name, 0).read_bytes()
    train_rbm_for(runs, world, 0, RBMConfig(epochs=3, restarts=1))
    assert vae_path(runs, world.name, 0).read_bytes() == before
    s2 = PosteriorSampler.load(runs, world.name, 0)
    np.testing.assert_array_equal(s.encode(img, msk), s2.encode(img, msk))
    np.testing.assert_array_equal(s.sample(img, msk, 4, np.random.default_rng(0)),
                                  s2.sample(img, msk, 4, np.random.default_rng(0)))
    # truncated checkpoint
    vp = vae_path(runs, world.name, 0)
    data = vp.read_bytes()
    vp.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError, match="truncated"):
        PosteriorSampler.load(runs, world.name, 0)
    vp.write_bytes(data)
    # corrupt JSON
    rj = rbm_path(runs, world.name, 0).with_suffix(".json")
    text = rj.read_text()
    rj.write_text(text[:20])
    with pytest.raises(DataError, match="rbm"):
        PosteriorSampler.load(runs, world.name, 0)
    rj.write_text(text)
    # a missing RBM (the VAE is sound) names the command that refits it, under either posterior
    rbm_path(runs, world.name, 0).unlink()
    for post in ("alg1", "likelihood"):
        with pytest.raises(DataError, match=f"mtrlx train-rbm --world {world.name} --seed 0 --runs {runs}"):
            PosteriorSampler.load(runs, world.name, 0, posterior=post)


def test_quality_rows_report_the_three_posteriors_side_by_side(toy, tmp_path: Path) -> None:
    from mtrlx.models.quality import quality_rows

    world, ds = toy
    runs = tmp_path / "runs"
    save_dataset(ds, dataset_path(runs, world.name, 0))
    train_models(runs, world, 0, vae_config=TOY_CFG, rbm_config=RBMConfig(restarts=1))
    rows = quality_rows(runs, world, [0], train=False, episodes=200)
    assert [r["posterior"] for r in rows] == ["alg1", "likelihood", "exact"]
    exact = rows[2]
    assert exact["informed_right"] == 1.0 and exact["map_acc_min"] == 1.0  # the ceiling, and a check of measure
    assert rows[1]["informed_right"] > 0.97  # the likelihood posterior with its tuned decoder
    assert rows[0]["informed_right"] != rows[1]["informed_right"]  # alg1 is measured on its own maps


def test_cli_train_commands(toy, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from mtrlx.cli.app import app

    world, ds = toy
    runs = tmp_path / "runs"
    r = CliRunner().invoke(app, ["train-vae", "--world", str(world.path), "--runs", str(runs), "--epochs", "2"])
    assert r.exit_code == 2 and "mtrlx collect" in r.output
    save_dataset(ds, dataset_path(runs, world.name, 0))
    r = CliRunner().invoke(app, ["train-rbm", "--world", str(world.path), "--runs", str(runs)])
    assert r.exit_code == 2 and "train-vae" in r.output
    r = CliRunner().invoke(app, ["train-vae", "--world", str(world.path), "--runs", str(runs), "--epochs", "2"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(app, ["train-rbm", "--world", str(world.path), "--runs", str(runs), "--epochs", "2"])
    assert r.exit_code == 0, r.output
    assert PosteriorSampler.load(runs, world.name, 0).n_hidden == 1
    cfg = json.loads(rbm_path(runs, world.name, 0).with_suffix(".json").read_text())["config"]
    assert (cfg["fit_codes"], cfg["calibrate"]) == ("informative", True)
    r = CliRunner().invoke(app, ["train-rbm", "--world", str(world.path), "--runs", str(runs), "--epochs", "2",
                                 "--fit-codes", "all", "--no-calibrate"])
    assert r.exit_code == 0, r.output
    meta = json.loads(rbm_path(runs, world.name, 0).with_suffix(".json").read_text())
    assert (meta["config"]["fit_codes"], meta["config"]["calibrate"]) == ("all", False)
    assert "bias_shift" not in meta["history"]["calibration"]
    r = CliRunner().invoke(app, ["train-rbm", "--world", str(world.path), "--runs", str(runs), "--fit-codes", "x"])
    assert r.exit_code == 2 and "fit_codes" in r.output


def test_decoder_tuning_gives_every_state_a_variant(tmp_path: Path) -> None:
    """Four variants, two binary hidden units (the paper's kind): the state means are a parallelogram
    the VAE's clusters need not follow; after tuning, the four decoded state maps are exactly the four variants (on every
    cell) and the uninformed start window gets a fair share of each."""
    world = load_world(quad_toy(tmp_path))
    ds = collect(world, 600, 0)
    vae, _ = train_vae(ds, VAEConfig(epochs=10, lr=1e-2, batch_size=64), seed=0)
    rbm, rhist = fit_rbm_to_dataset(vae, ds, RBMConfig(epochs=20, restarts=1, hidden="binary"), seed=0)
    assert rbm.n_hidden == 2 and not rbm.softmax and rhist["decoder_tuning"]["em_converged"]
    s = PosteriorSampler(vae, rbm)
    cells = s.state_cells()
    truth = np.stack([world.cells(v) for v in range(4)])
    match = (cells[:, None] == truth[None]).all((2, 3))  # (state, variant)
    assert match.sum(0).tolist() == [1, 1, 1, 1] and match.sum(1).tolist() == [1, 1, 1, 1]
    prior = np.exp(rbm.log_prior.numpy())
    assert np.all(np.abs(prior - 0.25) < 0.1)
    # the prior is the recorded Dirichlet posterior's mean, fitted to every episode
    sp = rhist["decoder_tuning"]["state_prior"]
    assert sp["episodes"] == len(ds) and len(sp["alpha"]) == 4 and sp["concentration"] > 0
    assert np.allclose(prior, sp["mean"], rtol=1e-9)


def test_classification_em_separates_a_goal_that_tied_samples_voted_away() -> None:
    """Four variants, marker in cell 0, goal k + 1 blue in variant k. Most samples see one goal and
    no marker (tied between states); a few see everything. Started at the hard EM's fixed point
    (measured on steps4: the magenta state drawn with no blue goal), the per-cell EM recovers it."""
    from mtrlx.models.state_maps import _classification_em
    from mtrlx.worlds.cells import BLUE, CYAN, GREEN, MAGENTA, RED, YELLOW

    markers = [GREEN, YELLOW, CYAN, MAGENTA]
    truth = np.array([[[markers[k]] + [BLUE if j == k else RED for j in range(4)]] for k in range(4)])  # (4, 1, 5)
    obs, seen = [], []
    for k in range(4):
        for j in range(4):
            for _ in range(25):  # one goal seen, no marker
                m = np.zeros((1, 5), dtype=bool)
                m[0, j + 1] = True
                obs.append(truth[k]), seen.append(m)
        for _ in range(3):  # marker and every goal
            obs.append(truth[k]), seen.append(np.ones((1, 5), dtype=bool))
    obs_a, seen_a = np.stack(obs), np.stack(seen)
    stuck = truth.copy()
    stuck[3, 0, 4] = RED  # magenta's goal red: the majority of its tied votes
    maps, resp, iters, ok = _classification_em(obs_a, seen_a, stuck, np.ones((1, 5), dtype=bool), 9, 200)
    assert ok and (maps == truth).all(), (maps, iters)
    assert np.allclose(resp.mean(0), 0.25, atol=0.02)


def test_mixing_weights_are_the_maximum_likelihood_not_equal_shares() -> None:
    """Decisive samples 60 / 20 / 20 of three states, and 200 samples that states 0 and 1 explain
    equally (150 of them came from 0, 50 from 1, as the prior says they would): the ML weights find
    the true frequencies; giving each tied sample half to each state would say 0.53 / 0.40."""
    from mtrlx.models.state_maps import _mixing_weights

    mism = np.vstack([np.tile([0, 5, 5], (60, 1)), np.tile([5, 0, 5], (20, 1)), np.tile([5, 5, 0], (20, 1)),
                      np.tile([0, 0, 5], (200, 1))])
    pi = _mixing_weights(mism)
    assert pi.sum() == pytest.approx(1.0)
    assert np.allclose(pi, [210 / 300, 70 / 300, 20 / 300], atol=0.03), pi
