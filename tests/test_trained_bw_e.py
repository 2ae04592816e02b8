"""A real model, trained here in seconds, must let the paper's agents solve BW-E under either posterior.

The fixture collects random BW-E episodes and trains the VAE and the RBM as ``mtrlx train-vae`` /
``train-rbm`` do (fewer episodes and epochs than the defaults, so it takes seconds), once for the
module. Nothing is injected: a model that decodes the wrong goal colours, or a posterior that picks
the wrong hidden state, makes these agents walk into red and fails the test.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from mtrlx.data.collect import collect, dataset_path, save_dataset
from mtrlx.evaluate.runner import evaluate
from mtrlx.models.rbm import RBMConfig
from mtrlx.models.train import train_models
from mtrlx.models.vae import VAEConfig

EPISODES = 32  # per agent and posterior: "a few dozen"


@pytest.fixture(scope="module")
def bw_e_runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    runs = tmp_path_factory.mktemp("runs")
    save_dataset(collect("bw-e", 1200, 3), dataset_path(runs, "bw-e", 3))
    train_models(runs, "bw-e", 3, vae_config=VAEConfig(epochs=25), rbm_config=RBMConfig(restarts=2))
    return runs


@pytest.mark.parametrize("posterior", ["alg1", "likelihood"])
@pytest.mark.parametrize("agent", ["mtrl0", "mtrl-alpha"])
def test_paper_agents_solve_bw_e_with_a_trained_model(bw_e_runs: Path, agent: str, posterior: str) -> None:
    df = evaluate("bw-e", agent, episodes=EPISODES, seed=3, runs=bw_e_runs, batch_size=EPISODES,
                  options={"posterior": posterior})
    assert (df["posterior"] == posterior).all()
    success = (df["outcome"] == "success").mean()
    assert success >= 0.9, (agent, posterior, success, df["outcome"].value_counts().to_dict())


def test_cli_evaluate_runs_algorithm_1_by_default(bw_e_runs: Path, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from mtrlx.cli.app import app

    out = tmp_path / "e.csv"
    r = CliRunner().invoke(app, ["evaluate", "--agent", "mtrl0", "--world", "bw-e", "--seed", "3", "-n", "4",
                                 "--runs", str(bw_e_runs), "--out", str(out)])
    assert r.exit_code == 0, r.output
    df = pd.read_csv(out)
    assert (df["posterior"] == "alg1").all() and (df["persist_mode"] == "plan").all()
