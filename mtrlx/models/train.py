"""Training pipeline: dataset -> VAE -> codes -> RBM, with checkpoints under ``runs/<world>/``.

By default (``RBMConfig.fit_codes = "informative"``, a project fix; "all" is the paper's) the RBM is
fitted only to the codes of *informative* samples, found from the data alone: a cell is "variable"
when samples that saw it saw it in different colours, and a sample is informative when it saw at
least one variable cell. A map that saw nothing variable (~37% of BW-H samples) is not a map of any
variant, only a blend; left in, those codes form a third cluster that drags the RBM's means off the
variants and makes the uninformed split arbitrary. Their mean code is kept to calibrate the hidden
biases (``RBMConfig.calibrate``, a project fix; off is the paper's) and the state prior
(``rbm.log_prior``, used by the "likelihood" posterior only) is set to the frequencies of the
informative codes, then, with the decoder tuned, to the posterior mean of a Dirichlet over the
states' frequencies fitted to every episode (``mtrlx.models.prior``; its parameters are the RBM
JSON's ``state_prior``).

How many states: ``state_count.count_states`` finds the fewest whole-map templates that explain
every informative sample, from the data alone; the RBM's hidden layer is sized from that count
(``rbm.hidden_layout``: one binary unit for 2 states, one softmax unit of S states for S > 2;
``RBMConfig.n_hidden`` and ``hidden`` override it) and the JSON records it as ``states_found``. The number of
variant files is never read: a user of a real task family does not have it.

The calibration's code (``RBMConfig.calibrate_at`` "start") is the encoder mean of the window the
agent sees before its first step (``start_window``), the code every episode's first plan reads.

``train_rbm_for`` also writes ``vae_tuned_seed<k>.pt``, a copy of the VAE whose decoder is fitted to
the RBM's states (``tune_decoder_to_states``): the project's "likelihood" posterior decodes with
it. ``vae_seed<k>.pt`` is never changed, so the paper's Algorithm 1 ("alg1") decodes with the VAE
as ``train-vae`` made it; one trained model serves both posteriors.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mtrlx.data.collect import Dataset, dataset_path, load_dataset
from mtrlx.errors import DataError
from mtrlx.identity import command, world_digest
from mtrlx.models.checkpoint import (
    check_world,
    load_vae,
    rbm_path,
    save_rbm,
    save_vae,
    sha256,
    tuned_vae_path,
    vae_path,
)
from mtrlx.models.rbm import (
    GaussianBernoulliRBM,
    RBMConfig,
    calibrate_hidden_bias,
    hidden_layout,
    train_rbm,
)
from mtrlx.models.state_count import count_states, prior_of_states
from mtrlx.models.state_maps import informative_mask, tune_decoder_to_states, variable_cells
from mtrlx.models.vae import MaskedConvVAE, VAEConfig, torch_threads, train_vae
from mtrlx.worlds.world import World

ProgressFn = Callable[[int, int, dict[str, float]], None]


def encode_dataset(vae: MaskedConvVAE, ds: Dataset, batch: int = 1024) -> np.ndarray:
    """Encoder means ``(N, D)`` of a dataset."""
    out = []
    with torch.no_grad():
        for lo in range(0, len(ds), batch):
            x = torch.from_numpy(ds.images[lo:lo + batch].astype(np.float32) / 255.0)
            m = torch.from_numpy(ds.masks[lo:lo + batch].astype(np.float32))
            out.append(vae.encode(x, m)[0].numpy())
    return np.concatenate(out).astype(np.float64)


def start_window(world: World) -> tuple[np.ndarray, np.ndarray]:
    """The image ``(1, 3, H, W)`` float32 and mask ``(1, H, W)`` the agent sees before its first
    step. The start cell and its window are the same in every variant the window cannot tell apart,
    so this reads the layout, not which variant is which."""
    from mtrlx.env import BatchedGridEnv

    obs, _ = BatchedGridEnv(world, 1).reset(seed=0)
    return np.asarray(obs["image"], dtype=np.float32), np.asarray(obs["mask"])


def fit_rbm_to_dataset(
    vae: MaskedConvVAE, ds: Dataset, config: RBMConfig | None = None, seed: int = 0,
    progress: ProgressFn | None = None, snapshot_epochs: tuple[int, ...] = (), *, tune_decoder: bool = True,
    start: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[GaussianBernoulliRBM, dict[str, Any]]:
    """Count the states the data need (``count_states``), encode, select the codes to fit
    (``cfg.fit_codes``), fit the RBM, set its state prior and (``cfg.calibrate``) calibrate its hidden
    biases at the start window ``start`` (image, mask; see ``start_window``) or, without it or when
    it shows a variable cell, at the uninformed maps' mean code; with ``tune_decoder`` also fit
    ``vae``'s decoder to the state means (``tune_decoder_to_states``, which modifies ``vae`` in place
    and resets the state prior to its assignment frequencies: pass a copy to keep the VAE as it was)."""
    cfg = config or RBMConfig()
    cfg.validate()
    codes = encode_dataset(vae, ds)
    info = informative_mask(ds.images, ds.masks)
    if info.sum() < 2:
        raise DataError("fewer than 2 samples show anything that differs between maps: collect more episodes")
    found = count_states(ds, info)
    fit = codes[info] if cfg.fit_codes == "informative" else codes
    units, softmax = hidden_layout(found.n_states, cfg.hidden)
    init = None
    if softmax and (cfg.n_hidden or units) == found.n_states:
        # A softmax state per state found: start each mean at the mean code of the samples whose
        # template it is (CD-1 from random means left three of quad's four on one cluster).
        zi = codes[info]
        init = np.stack([zi[found.assign == k].mean(0) if (found.assign == k).any() else zi.mean(0)
                         for k in range(found.n_states)])
    rbm, hist = train_rbm(fit, cfg, seed, progress, n_states=found.n_states, snapshot_epochs=snapshot_epochs,
                          init_means=init)
    hist["states_found"] = found.n_states
    hist["state_count"] = found.summary()
    freq = rbm.set_state_prior(codes[info])
    calib: dict[str, Any] = {"informative": int(info.sum()), "uninformative": int((~info).sum()),
                             "fit_codes": cfg.fit_codes, "calibrated": cfg.calibrate,
                             "state_frequencies": freq.tolist()}
    z0, at = (codes[~info].mean(0), "uninformed") if (~info).any() else (None, "")
    if cfg.calibrate_at == "start" and start is not None:
        img, msk = start
        # A start window that shows a cell the data see vary (BW-E's marker) is evidence, not a
        # blank: calibrating there would erase it. Then the uninformed maps' code stands in.
        if not (np.asarray(msk[0]) > 0)[variable_cells(ds.images, ds.masks)].any():
            with torch.no_grad():
                zs = vae.encode(torch.from_numpy(img), torch.from_numpy(msk.astype(np.float32)))[0].numpy()[0]
            z0, at = zs.astype(np.float64), "start"
    if cfg.calibrate and z0 is not None:
        H = rbm.states()
        # Marginal share of h_j = 1 under the templates' weights carried to the RBM's states (see
        # prior_of_states): a blank window gets the data's prior, whatever the CD fit's frequencies.
        # (A softmax unit's marginals are the state shares themselves.)
        state = rbm.state_log_posterior(codes[info]).argmax(1)
        target = prior_of_states(found, state, H.shape[0]) @ H
        shift = calibrate_hidden_bias(rbm, z0, target)
        calib.update(z_calibrated=z0.tolist(), calibrated_at=at, target=target.tolist(), bias_shift=shift.tolist())
    hist["calibration"] = calib
    if tune_decoder:
        S = rbm.n_states
        templates = None
        # The greedy start of tune_decoder_to_states is count_states's own greedy start: pass the
        # fitted templates only where another start won or the count is not a power of two.
        if found.n_states <= S and (found.start != "greedy" or found.n_states != S):
            templates = found.maps[np.arange(S) % found.n_states]
        with torch_threads(1):
            hist["decoder_tuning"] = tune_decoder_to_states(vae, rbm, ds, info, codes, templates=templates)
    hist["codes_informative"] = codes[info].tolist() if snapshot_epochs else None
    return rbm, hist


def _split_extra(world: World) -> dict[str, Any]:
    """What a model's JSON records of the split it was trained on (nothing without one): the train
    variants' names, so that ``checkpoint.check_world`` can say a model belongs to another split."""
    if not world.has_split:
        return {}
    return {"train_variants": list(world.train_world().variant_names), "held_out": list(world.test)}


def _check_dataset(ds: Dataset, world: World, path: Path) -> None:
    if len(ds) < 2:
        raise DataError(f"{path}: only {len(ds)} samples; collect more episodes")


def train_vae_for(
    runs: Path, world: World, seed: int, config: VAEConfig | None = None, progress: ProgressFn | None = None,
    *, directed: dict[str, Any] | None = None,
) -> tuple[MaskedConvVAE, dict[str, Any], Path]:
    """Train the VAE on ``runs/<world>/dataset_seed<k>.npz`` and write ``vae_seed<k>.pt/.json``; the JSON's
    ``directed`` records whether the directed round ran and why (``directed``, else the dataset's
    own record, ``mtrlx.models.directed``; None: collected without the rule). Only the world's train
    variants exist for it (``World.train_world``)."""
    split = _split_extra(world)
    world = world.train_world()
    dpath = dataset_path(runs, world.name, seed)
    ds = load_dataset(dpath, world)
    if directed is None:
        rec = ds.meta.get("directed")
        directed = dict(rec) if isinstance(rec, dict) else None
    _check_dataset(ds, world, dpath)
    cfg = config or VAEConfig()
    found = count_states(ds, informative_mask(ds.images, ds.masks)) if cfg.latent_from_states else None
    model, hist = train_vae(ds, cfg, seed, progress, n_states=found.n_states if found else None)
    if found is not None:
        hist["states_found"] = found.n_states
    out = vae_path(runs, world.name, seed)
    save_vae(model, out, history=hist, extra={
        "world": world.name, "world_digest": world_digest(world), "seed": seed, "dataset": str(dpath),
        "dataset_sha256": sha256(dpath), "samples": len(ds), "directed": directed, **split,
    })
    return model, hist, out


def train_rbm_for(
    runs: Path, world: World, seed: int, config: RBMConfig | None = None, progress: ProgressFn | None = None,
    *, tune_decoder: bool = True,
) -> tuple[GaussianBernoulliRBM, dict[str, Any], Path]:
    """Encode the dataset with ``vae_seed<k>.pt`` and fit ``rbm_seed<k>.pt/.json``; with
    ``tune_decoder`` the VAE's decoder is fitted to the RBM's state means and ``vae_seed<k>.pt``
    is written beside it as ``vae_tuned_seed<k>.pt`` (see ``tune_decoder_to_states``). Only the
    world's train variants exist for it (``World.train_world``)."""
    split = _split_extra(world)
    world = world.train_world()
    dpath = dataset_path(runs, world.name, seed)
    vp = vae_path(runs, world.name, seed)
    make = command("train-vae", world, seed, runs)
    vae, vmeta = load_vae(vp, shape=world.shape, make_cmd=make)
    check_world(vmeta, world, vp, make)
    ds = load_dataset(dpath, world)
    _check_dataset(ds, world, dpath)
    cfg = config or RBMConfig()
    rbm, hist = fit_rbm_to_dataset(vae, ds, cfg, seed, progress, tune_decoder=tune_decoder, start=start_window(world))
    hist.pop("codes_informative", None)
    extra: dict[str, Any] = {}
    if tune_decoder:
        # The tuned decoder belongs to this RBM (its state means decode to the states' maps). It goes
        # to a file of its own so that vae_seed<k>.pt stays what train-vae made: rerunning train-rbm
        # then starts from the same VAE and gives the same result, and a resumed reproduce sees the
        # VAE unchanged. The RBM's JSON names both files by sha256; the sampler loads the tuned one.
        tp = tuned_vae_path(runs, world.name, seed)
        keep = {k: v for k, v in vmeta.items() if k not in ("kind", "config", "height", "width", "history",
                                                            "format_version", "sha256", "provenance")}
        save_vae(vae, tp, history=vmeta["history"], extra={
            **keep, "tuned_from": str(vp), "tuned_from_sha256": vmeta["sha256"],
            "decoder_tuning": hist.get("decoder_tuning")})
        extra = {"tuned_vae": str(tp), "tuned_vae_sha256": sha256(tp),
                 "state_prior": (hist.get("decoder_tuning") or {}).get("state_prior")}
    out = rbm_path(runs, world.name, seed)
    cfg_used = RBMConfig.from_dict({**cfg.to_dict(), "n_hidden": rbm.n_hidden,
                                    "hidden": "softmax" if rbm.softmax else "binary"})
    save_rbm(rbm, out, config=cfg_used, history=hist, extra={
        "world": world.name, "world_digest": world_digest(world), "seed": seed, "vae": str(vp),
        "vae_sha256": vmeta["sha256"],
        "dataset_sha256": sha256(dpath), "states_found": hist["states_found"], "directed": vmeta.get("directed"),
        **extra, **split,
    })
    return rbm, hist, out


def train_models(
    runs: Path, world: World | str, seed: int, *, vae_config: VAEConfig | None = None,
    rbm_config: RBMConfig | None = None, progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """Train VAE then RBM for one (world, seed) from the collected dataset; returns paths and times."""
    from mtrlx.env import resolve_world

    w = resolve_world(world)
    _, vh, vp = train_vae_for(runs, w, seed, vae_config, progress)
    _, rh, rp = train_rbm_for(runs, w, seed, rbm_config, progress)
    return {"vae": vp, "rbm": rp, "vae_seconds": vh["seconds"], "rbm_seconds": rh["seconds"]}
