"""The built-in model ``vae-rbm``: the paper's masked VAE + Gaussian-Bernoulli RBM as a ModelPlugin.

``train`` is ``train_models`` (VAE, then the RBM on its codes, then the decoder tuned to the RBM's
states; ``mtrlx.models.train``) with ``config = {"vae": {VAEConfig fields}, "rbm": {RBMConfig
fields}}``; ``load`` is ``PosteriorSampler.load`` with the agents' ``posterior`` (``alg1`` or
``likelihood``). It has every capability: ``hypotheses`` (the decoded maps of the RBM's hidden
states), ``settle`` (the RBM's hidden probabilities) and ``jacobian`` (the encoder's).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mtrlx.data.collect import Dataset
from mtrlx.models.plugin import MapSampler, ModelPlugin
from mtrlx.models.rbm import RBMConfig
from mtrlx.models.vae import VAEConfig
from mtrlx.worlds.world import World


def train(dataset: Dataset, config: dict[str, Any], seed: int, out_dir: Path, world: World) -> dict[str, Any]:
    """``train_models`` on ``out_dir``'s dataset file (the one ``dataset`` was loaded from: the
    checkpoints record its sha256, so they read it themselves)."""
    from mtrlx.models.train import train_models

    unknown = sorted(set(config) - {"vae", "rbm"})
    if unknown:
        from mtrlx.errors import MtrlxError

        raise MtrlxError(f"model vae-rbm: unknown config key {unknown[0]!r} (keys: vae, rbm)")
    vcfg = VAEConfig.from_dict({**VAEConfig().to_dict(), **dict(config.get("vae") or {})})
    rcfg = RBMConfig.from_dict({**RBMConfig().to_dict(), **dict(config.get("rbm") or {})})
    vcfg.validate()
    rcfg.validate()
    out = train_models(Path(out_dir).parent, world, seed, vae_config=vcfg, rbm_config=rcfg)
    from mtrlx.models.checkpoint import tuned_vae_path

    files = [out["vae"], tuned_vae_path(Path(out_dir).parent, world.name, seed), out["rbm"]]
    return {"files": [str(f) for f in files], "vae_seconds": out["vae_seconds"], "rbm_seconds": out["rbm_seconds"],
            "samples": len(dataset)}


def write_train_vae_recipe(runs: Path, world: World, seed: int, vae: VAEConfig, rbm: RBMConfig) -> Path:
    """The recipe ``train`` writes, for ``mtrlx train-vae`` (the design card's command for this model,
    which trains through the same ``train_models`` steps with a progress bar each)."""
    from mtrlx.models.checkpoint import rbm_path, tuned_vae_path, vae_path
    from mtrlx.models.plugin import write_recipe

    files = [vae_path(runs, world.name, seed), tuned_vae_path(runs, world.name, seed), rbm_path(runs, world.name, seed)]
    r = write_recipe("vae-rbm", world, seed, runs, {"vae": vae.to_dict(), "rbm": rbm.to_dict()},
                     {"files": [str(f) for f in files], "command": "train-vae"})
    return Path(r["recipe"])


def load(out_dir: Path, world: World, seed: int, posterior: str | None) -> MapSampler:
    from mtrlx.models.sampler import PosteriorSampler

    return PosteriorSampler.load(Path(out_dir).parent, world, seed, posterior=posterior or "likelihood")


PLUGIN = ModelPlugin(
    name="vae-rbm",
    description="The paper's masked VAE + Gaussian-Bernoulli RBM (Algorithm 1); train-vae trains it too.",
    train=train,
    load=load,
    defaults={"vae": VAEConfig().to_dict(), "rbm": RBMConfig().to_dict()},
    capabilities=frozenset({"hypotheses", "settle", "jacobian"}),
    posteriors=("alg1", "likelihood", "vae"),
)
