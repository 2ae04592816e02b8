"""mtrlx.learned: the SB3 VecEnv adapter, train-policy on a tiny world, evaluate of a saved policy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

# The `rl` extra; CI installs every extra, so this skips only on a machine without it.
pytest.importorskip("stable_baselines3", reason="needs the `rl` extra: pip install -e '.[rl]'")
pytest.importorskip("sb3_contrib", reason="needs the `rl` extra: pip install -e '.[rl]'")

from mtrlx.cli.app import app
from mtrlx.env import BatchedGridEnv, GridWorldEnv
from mtrlx.evaluate.runner import evaluate
from mtrlx.learned.features import FeatureSpec, featurize, seen_categories
from mtrlx.learned.train import TrainConfig, load_policy, train_policy
from mtrlx.learned.vecenv import FeatureGridEnv, GridVecEnv
from mtrlx.worlds.world import load_world


def _tiny(tmp_path: Path) -> Path:
    # 7 x 7, blue goal two rows below the start (in view at reset), red next to it.
    d = tmp_path / "tiny"
    d.mkdir()
    (d / "a.txt").write_text("...S...\n.......\n..R.B..\n.......\n.......\n.......\n.......\n")
    (d / "world.toml").write_text("max_steps = 30\n")
    return d


def test_vecenv_shapes_episode_info_and_autoreset() -> None:
    v = GridVecEnv("bw-e", 8, seed=3)
    obs = v.reset()
    assert obs.shape == (8, v.spec.size) and obs.dtype == np.float32
    assert v.observation_space.contains(obs[0])
    rng = np.random.default_rng(0)
    done_seen = 0
    for _ in range(210):  # past max_steps 200: every episode has ended at least once
        obs, rew, dones, infos = v.step(rng.integers(0, 4, 8))
        assert obs.shape == (8, v.spec.size) and rew.shape == dones.shape == (8,)
        for i in np.flatnonzero(dones):
            info = infos[i]
            done_seen += 1
            assert set(info["episode"]) == {"r", "l", "t"} and 1 <= info["episode"]["l"] <= 200
            assert info["terminal_observation"].shape == (v.spec.size,)
            if info["TimeLimit.truncated"]:
                assert info["episode"]["l"] == 200 and not info["is_success"]
            # auto-reset: the returned observation is the new episode's first (agent back at the start)
            assert v.env.t[i] == 0 and tuple(v.env.pos[i]) == v.world.start
    assert done_seen >= 8


def test_vecenv_same_seed_same_rollout_and_matches_gridworld() -> None:
    def roll(seed: int) -> tuple[np.ndarray, np.ndarray]:
        v = GridVecEnv("bw-h", 16, seed=seed, bonus="count")
        o = [v.reset()]
        r = []
        rng = np.random.default_rng(1)
        for _ in range(250):
            ob, rew, _, _ = v.step(rng.integers(0, 4, 16))
            o.append(ob)
            r.append(rew)
        return np.stack(o), np.stack(r)

    a, b, c = roll(5), roll(5), roll(6)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])
    # first episodes are GridWorldEnv's with seed s + i
    v = GridVecEnv("bw-h", 4, seed=5)
    first = v.reset()
    for i in range(4):
        e = FeatureGridEnv("bw-h")
        assert np.array_equal(e.reset(seed=5 + i)[0], first[i])


def test_features_from_colours_equal_features_from_cells() -> None:
    env = BatchedGridEnv("bw-e", 32)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(40):
        obs, *_ = env.step(rng.integers(0, 4, 32))
    cats = seen_categories(obs["image"], obs["mask"])
    assert np.array_equal(cats, np.where(env.seen, env.true_cells() + 1, 0))
    v = GridVecEnv("bw-e", 32)
    v.env = env
    assert np.array_equal(v._features(slice(None)), featurize(obs, FeatureSpec(28, 28)))


def test_sb3_checks() -> None:
    from stable_baselines3.common.env_checker import check_env
    from stable_baselines3.common.vec_env import VecCheckNan

    check_env(FeatureGridEnv("bw-e"), warn=True)
    v = VecCheckNan(GridVecEnv("bw-e", 4), raise_exception=True)
    v.reset()
    for _ in range(5):
        v.step(np.zeros(4, dtype=np.int64))
    assert GridWorldEnv("bw-e").observation_space is not None


def test_train_policy_learns_tiny_world_and_evaluate_runs_it(tmp_path: Path) -> None:
    world = _tiny(tmp_path)
    runs = tmp_path / "runs"
    r = CliRunner().invoke(app, ["train-policy", "--world", str(world), "--steps", "16384", "--seed", "0", "--bonus", "none",
                                 "--num-envs", "64", "--runs", str(runs)])
    assert r.exit_code == 0, r.output
    pol = runs / "tiny" / "policy_ppo_seed0.zip"
    assert pol.is_file() and (runs / "tiny" / "policy_ppo_seed0.json").is_file()
    df = evaluate(load_world(world), "ppo", episodes=100, seed=0, runs=runs)
    assert (df["outcome"] == "success").mean() >= 0.9
    assert df["steps"].mean() < 5  # 3 steps is optimal
    r = CliRunner().invoke(app, ["evaluate", "--agent", "ppo", "--world", str(world), "-n", "50", "--runs",
                                 str(runs), "--out", str(tmp_path / "e.csv")])
    assert r.exit_code == 0, r.output
    policy, recipe = load_policy(pol, load_world(world))
    assert recipe["config"]["algo"] == "ppo" and recipe["trained_steps"] >= 16384


def test_missing_policy_names_the_command(tmp_path: Path) -> None:
    r = CliRunner().invoke(app, ["evaluate", "--agent", "ppo", "--world", "bw-e", "-n", "5", "--runs",
                                 str(tmp_path), "--out", str(tmp_path / "e.csv")])
    assert r.exit_code == 2
    assert "mtrlx train-policy --algo ppo --world bw-e --seed 0" in r.output


def test_recurrent_ppo_trains_and_evaluates(tmp_path: Path) -> None:
    world = load_world(_tiny(tmp_path))
    out = tmp_path / "runs" / "tiny" / "policy_recurrent-ppo_seed0.zip"
    train_policy(world, TrainConfig(algo="recurrent-ppo", steps=1024, num_envs=32, n_steps=16, batch_size=256,
                                    n_epochs=1, hidden=16), out)
    df = evaluate(world, "recurrent-ppo", episodes=20, seed=0, runs=tmp_path / "runs", batch_size=10)
    assert len(df) == 20


def test_bad_bonus_is_one_line(tmp_path: Path) -> None:
    r = CliRunner().invoke(app, ["train-policy", "--world", "bw-e", "--bonus", "rnd", "--runs", str(tmp_path)])
    assert r.exit_code == 2 and "bonus must be one of" in r.output


@pytest.mark.parametrize("bonus", ["count", "count-map"])
def test_bonus_decays_with_visits(bonus: str) -> None:
    v = GridVecEnv("bw-e", 4, bonus=bonus, beta=1.0)
    v.reset()
    r1 = v.step(np.zeros(4, dtype=np.int64))[1]  # north from row 0: a bump (-0.2) on the start cell
    r2 = v.step(np.zeros(4, dtype=np.int64))[1]
    assert np.all(r2 < r1) and np.all(r1 > 0)
