"""Every registered world, with models trained here: ``mtrl-bayes`` at its limit ``bayes``.

For each world in the registry and model seeds 0, 1 and 2: collect 1000 random episodes and train
the VAE (15 epochs) and the RBM as ``mtrlx train-vae`` does (its other settings at their defaults;
the default 2000 episodes and 40 epochs take about four times as long, and their numbers are in
``results/worlds/``). Then ``mtrl-bayes`` with its default options and ``bayes`` play the same 200
episodes per seed. Over the seeds, ``mtrl-bayes`` must succeed in >= 99.5% of the episodes and take
at most 3% more steps than ``bayes``.

Nothing is injected: ``mtrl-bayes`` reads only the trained model and what it sees, never the
variant files, so a model that draws a wrong map (a goal missing, a goal in the wrong colour) and a
fallback that cannot recover from it both fail here. A world added to ``worlds/`` joins this test.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mtrlx.data.collect import collect, dataset_path, save_dataset
from mtrlx.evaluate.runner import evaluate
from mtrlx.models.train import train_models
from mtrlx.models.vae import VAEConfig
from mtrlx.registry import get_world, worlds

SEEDS = (0, 1, 2)
COLLECT = 1000
VAE_EPOCHS = 15
EPISODES = 200


@pytest.mark.parametrize("name", worlds.names())
def test_mtrl_bayes_reaches_the_bayes_limit_with_a_trained_model(name: str, tmp_path: Path) -> None:
    w = get_world(name)
    success, length, limit = [], [], []
    for seed in SEEDS:
        save_dataset(collect(w, COLLECT, seed), dataset_path(tmp_path, w.name, seed))
        train_models(tmp_path, w, seed, vae_config=VAEConfig(epochs=VAE_EPOCHS))
        mb = evaluate(w, "mtrl-bayes", episodes=EPISODES, seed=seed, runs=tmp_path)
        ref = evaluate(w, "bayes", episodes=EPISODES, seed=seed, runs=tmp_path)
        assert (mb["episode"] == ref["episode"]).all()  # the same episodes: variants and noise seeds
        success.append((mb["outcome"] == "success").mean())
        length.append(mb["steps"].mean())
        limit.append(ref["steps"].mean())
    ratio = float(np.mean(length) / np.mean(limit))
    detail = {"success": np.round(success, 3).tolist(), "length": np.round(length, 2).tolist(),
              "bayes": np.round(limit, 2).tolist()}
    assert np.mean(success) >= 0.995, (name, detail)
    assert ratio <= 1.03, (name, ratio, detail)
