"""RL² (mtrlx.learned.rl2): its observation equals the agents' features, it learns a world that needs
memory, an interrupted run resumes bit for bit (rl2 and ppo), a policy of a changed world is refused,
and ``train-policy --config`` runs to the end from an experiment file."""

from __future__ import annotations

import importlib.util
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from mtrlx.cli.app import app
from mtrlx.evaluate.runner import evaluate
from mtrlx.learned.features import FeatureSpec, featurize_categories
from mtrlx.learned.rl2 import RL2Config, RL2Net, train_rl2
from mtrlx.learned.rl2_env import RL2Env, observe_parts
from mtrlx.learned.runs import RunConfig, run_paths, run_to_end
from mtrlx.worlds.world import load_world

# RL² is the project's own loop on torch (a core dependency); only the ppo case needs the `rl` extra.
needs_sb3 = pytest.mark.skipif(importlib.util.find_spec("stable_baselines3") is None,
                               reason="ppo needs the `rl` extra: pip install -e '.[rl]'")

TINY = dict(num_envs=64, n_steps=16, n_minibatches=2, hidden=32, learning_rate=3e-3)


def _tmaze(tmp_path: Path) -> Path:
    """A T-maze: the green marker left or right of the start says which end of the bottom corridor
    is blue. At the junction the marker is outside the 9 x 9 window and the ends are unseen, so both
    variants look the same (green seen, same window, same position); going the wrong way, seeing red
    and coming back takes 16 steps > max_steps 15, so a memoryless policy succeeds about half the time."""
    d = tmp_path / "tmaze"
    d.mkdir()
    corridor = "#####.#####\n" * 4
    (d / "a.txt").write_text("###G.S..###\n" + corridor + "B.........R\n")
    (d / "b.txt").write_text("###..S.G###\n" + corridor + "R.........B\n")
    (d / "world.toml").write_text("max_steps = 15\n")
    return d


def test_observation_is_the_agents_features() -> None:
    env = RL2Env("bw-h", 32, seed=3)
    env.reset()
    net = RL2Net(28, 28, 9, 8)
    rng = np.random.default_rng(0)
    for i in range(260):  # past max_steps: restarted episodes included
        env.step(rng.integers(0, 4, 32))
        cats = np.where(env.env.seen, env.env.true_cells().astype(np.int64) + 1, 0)
        window, present = observe_parts(cats, env.env.pos, 9)
        assert np.array_equal(window, env.window) and np.array_equal(present, env.present), i
    w, p, pr = (torch.from_numpy(x) for x in env.observation())
    prev = torch.from_numpy(rng.integers(0, 5, 32))
    x = net.encode(w, p, pr, prev).numpy()
    ref = featurize_categories(cats, env.env.pos, FeatureSpec(28, 28))
    assert np.array_equal(x[:, :ref.shape[1]], ref)
    assert np.array_equal(x[:, ref.shape[1]:], np.eye(5)[prev.numpy()][:, :4])
    # the first layer on that vector is the embed the GRU reads
    assert torch.allclose(net.embed(w, p, pr, prev), torch.relu(net.inp(torch.from_numpy(x))), atol=1e-6)


def test_rl2_learns_a_world_that_needs_memory(tmp_path: Path) -> None:
    world = load_world(_tmaze(tmp_path))
    env = RL2Env(world, 2, seed=0)
    env.reset()
    env.env.reset_episodes(np.arange(2), np.array([0, 1]))
    env.present[:] = False
    env._observe()
    for _ in range(5):
        env.step(np.array([1, 1]))  # south to the junction
    assert np.array_equal(env.window[0], env.window[1]) and np.array_equal(env.present[0], env.present[1])
    out = tmp_path / "runs" / "tmaze" / "policy_rl2_seed0.zip"
    # (measured: the training success sits at ~0.5, the memoryless optimum, until ~90k steps, then 1.0)
    rec = train_rl2(world, RL2Config(steps=130_000, bonus="none", **TINY), out)
    assert rec["world_digest"] and rec["config"]["algo"] == "rl2"
    df = evaluate(world, "rl2", episodes=200, seed=0, runs=tmp_path / "runs", options={"epsilon": 0.0})
    assert (df["outcome"] == "success").mean() == 1.0 and df["steps"].mean() < 10.5  # 10 is optimal
    df = evaluate(world, "rl2", episodes=200, seed=0, runs=tmp_path / "runs")  # epsilon 0.1, as every agent
    assert (df["outcome"] == "success").mean() >= 0.85  # (noise makes some time out)


def _weights(path: Path) -> bytes:
    with zipfile.ZipFile(path) as z:
        return z.read("policy.pt")


def _noisy_evaluator(path: Path) -> dict[str, float]:
    # moves every global generator: the run must put them back
    torch.rand(3)
    np.random.rand(3)
    return {"episodes": 1.0, "success": 0.0, "return": 0.0, "length": 1.0}


@pytest.mark.parametrize("algo", ["rl2", pytest.param("ppo", marks=needs_sb3)])
def test_interrupted_run_resumes_bit_for_bit(tmp_path: Path, algo: str) -> None:
    world = load_world(_tmaze(tmp_path))
    run = RunConfig(max_steps=6 * 1024, eval_every=2048, eval_every_early=1024, early_until=2048,
                    checkpoint_every=2048, log_every=1024)
    hyper = dict(TINY) if algo == "rl2" else dict(num_envs=64, n_steps=16, batch_size=256, n_epochs=2, hidden=16)
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    run_to_end(world, algo, 0, run, hyper, whole, _noisy_evaluator, echo=lambda s: None)
    # paused between two checkpoints (as the queue's passes do), then at a checkpoint
    r = run_to_end(world, algo, 0, run, hyper, parts, _noisy_evaluator, echo=lambda s: None, stop_after_steps=1024)
    assert r == {"reason": "paused", "steps": 1024}
    r = run_to_end(world, algo, 0, run, hyper, parts, _noisy_evaluator, echo=lambda s: None, stop_after_steps=2048)
    assert r["reason"] == "paused"
    assert not run_paths(parts, "tmaze", algo, 0)["done"].is_file()
    lines: list[str] = []
    run_to_end(world, algo, 0, run, hyper, parts, _noisy_evaluator, echo=lines.append)
    assert "resuming" in lines[0] and "2,048" in lines[0]
    a, b = run_paths(whole, "tmaze", algo, 0), run_paths(parts, "tmaze", algo, 0)
    assert _weights(a["policy"]) == _weights(b["policy"])
    for n in (1024, 2048, 4096, 6144):  # the early evaluations, then every eval_every
        assert _weights(a["policies"] / f"steps{n}.zip") == _weights(b["policies"] / f"steps{n}.zip")

    def rows(p: Path) -> list[tuple[str, ...]]:  # the log without its timings
        return [tuple(x.split(",")[i] for i in (0, 1, 5, 6, 7, 8)) for x in p.read_text().splitlines()]

    assert rows(a["log"]) == rows(b["log"]) and len(rows(a["log"])) == 1 + 6 + 4
    assert json.loads(a["done"].read_text())["steps"] == 6144


def test_changed_world_policy_is_refused_in_one_line(tmp_path: Path) -> None:
    d = _tmaze(tmp_path)
    runs = tmp_path / "runs"
    train_rl2(load_world(d), RL2Config(steps=1, bonus="none", **TINY), runs / "tmaze" / "policy_rl2_seed0.zip")
    ok = CliRunner().invoke(app, ["evaluate", "--agent", "rl2", "--world", str(d), "-n", "4", "--runs", str(runs),
                                  "--out", str(tmp_path / "e.csv")])
    assert ok.exit_code == 0, ok.output
    (d / "world.toml").write_text("max_steps = 31\n")
    r = CliRunner().invoke(app, ["evaluate", "--agent", "rl2", "--world", str(d), "-n", "4", "--runs", str(runs),
                                 "--out", str(tmp_path / "e2.csv")])
    assert r.exit_code == 2 and "world changed" in r.output and len(r.output.strip().splitlines()) <= 3
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip")
    r = CliRunner().invoke(app, ["evaluate", "--agent", "rl2", "--world", str(d), "-n", "4", "--option",
                                 f"policy={bad}", "--out", str(tmp_path / "e3.csv")])
    assert r.exit_code == 2 and "not a policy file" in r.output


def test_train_policy_config_runs_to_the_end_and_says_so_again(tmp_path: Path) -> None:
    d = _tmaze(tmp_path)
    cfg = tmp_path / "learning.toml"
    cfg.write_text("[run]\nmax_steps = 4096\neval_every = 2048\ncheckpoint_every = 2048\nlog_every = 1024\n"
                   "eval_episodes = 20\n[rl2]\nnum_envs = 64\nn_steps = 16\nn_minibatches = 2\nhidden = 16\n")
    runs = tmp_path / "runs"
    args = ["train-policy", "--config", str(cfg), "--algo", "rl2", "--world", str(d), "--runs", str(runs)]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "steps/s" in r.output and "eval success" in r.output and "done:" in r.output
    p = run_paths(runs, "tmaze", "rl2", 0)
    assert p["checkpoint"].is_file() and p["policy"].is_file() and p["done"].is_file()
    assert p["log"].read_text().splitlines()[0].startswith("kind,steps,train_seconds")
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0 and "already finished" in r.output
    # a finished run continued under another [run] table (longer, a length target too), from its checkpoint
    import shutil

    long = tmp_path / "long"
    shutil.copytree(p["dir"], long / "tmaze" / "rl2_seed0")
    (long / "tmaze" / "rl2_seed0" / "done.json").unlink()
    (tmp_path / "long.toml").write_text('extends = "learning.toml"\n[run]\nmax_steps = 6144\ntarget_success = 1.0\n'
                                        'target_length = 1.0\n')
    r = CliRunner().invoke(app, [*args[:2], str(tmp_path / "long.toml"), *args[3:-2], "--runs", str(long)])
    assert r.exit_code == 0, r.output
    assert "resuming" in r.output and "4,096" in r.output and "max_steps 6,144 reached" in r.output
    # ... and one whose checkpoint's own evaluation already meets the new rule ends there, untrained
    met = tmp_path / "met"
    shutil.copytree(p["dir"], met / "tmaze" / "rl2_seed0")
    (met / "tmaze" / "rl2_seed0" / "done.json").unlink()
    (tmp_path / "long.toml").write_text('extends = "learning.toml"\n[run]\nmax_steps = 6144\ntarget_success = 0.0\n'
                                        'target_length = 1000.0\n')
    r = CliRunner().invoke(app, [*args[:2], str(tmp_path / "long.toml"), *args[3:-2], "--runs", str(met)])
    assert r.exit_code == 0 and "done: success" in r.output and "(4,096 steps" in r.output, r.output
    cfg.write_text("[rl2]\nhidden = 'big'\n")
    r = CliRunner().invoke(app, [*args[:-2], "--runs", str(tmp_path / "r2")])
    assert r.exit_code == 2 and "hidden must be a int" in r.output
    cfg.write_text("[rl2]\nbonus = 'count-map'\n")
    r = CliRunner().invoke(app, [*args[:-2], "--runs", str(tmp_path / "r2")])
    assert r.exit_code == 2 and "bonus must be one of" in r.output
