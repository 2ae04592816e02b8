"""VariBAD (mtrlx.learned.varibad): its belief separates the variants of a world that needs memory and
its policy then solves it, a run resumes bit for bit, a policy of a changed world is refused in one
line, and ``train-policy --algo varibad`` / ``evaluate --agent varibad`` work from the CLI."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

pytest.importorskip("torch", reason="needs torch")

import torch

from mtrlx.cli.app import app
from mtrlx.errors import MtrlxError
from mtrlx.evaluate.runner import evaluate
from mtrlx.learned.rl2 import NO_ACTION
from mtrlx.learned.rl2_env import RL2Env
from mtrlx.learned.runs import RunConfig, run_paths, run_to_end
from mtrlx.learned.varibad import VariBADConfig, VariBADTrainer, load_varibad_policy
from mtrlx.learned.varibad_net import reward_class
from mtrlx.worlds.world import load_world

TINY = dict(num_envs=64, n_steps=16, n_minibatches=2, hidden=32, learning_rate=3e-3, latent=4, vae_batch=32,
            vae_buffer=512)


def _tmaze(tmp_path: Path) -> Path:
    """The T-maze of tests/test_rl2.py: the green marker left or right of the start names the blue end
    of the bottom corridor; at the junction both variants look the same (green seen, same window), so
    a policy without memory of where the marker was succeeds about half the time."""
    d = tmp_path / "tmaze"
    d.mkdir()
    corridor = "#####.#####\n" * 4
    (d / "a.txt").write_text("###G.S..###\n" + corridor + "B.........R\n")
    (d / "b.txt").write_text("###..S.G###\n" + corridor + "R.........B\n")
    (d / "world.toml").write_text("max_steps = 15\n")
    return d


def _junction_beliefs(tr: VariBADTrainer) -> torch.Tensor:
    """``(2, latent)`` encoder means of the two variants after walking south to the junction."""
    env = RL2Env(tr.world, 2, seed=0)
    env.reset()
    env.env.reset_episodes(np.arange(2), np.array([0, 1]))
    env.present[:] = False
    env._observe()
    h = torch.zeros(2, tr.cfg.hidden)
    prev = torch.full((2,), NO_ACTION)
    start = torch.ones(2)
    with torch.no_grad():
        for _ in range(6):
            w, p, pr = (torch.from_numpy(x) for x in env.observation())
            h = tr.net.enc_step(tr.net.enc_embed(w, p, pr, prev, torch.zeros(2, dtype=torch.bool)), h, start)
            start = torch.zeros(2)
            prev = torch.tensor([1, 1])
            env.step(np.array([1, 1]))
        mu, _ = tr.net.belief(h)
    return mu


def test_reward_classes() -> None:
    assert reward_class(np.array([0.0, -0.2, -1.0, 1.0, 0.0])).tolist() == [0, 1, 2, 3, 0]


def test_belief_separates_the_variants_and_the_policy_uses_it(tmp_path: Path) -> None:
    torch.set_num_threads(1)  # as train-policy runs: the float sums, hence the run, are then fixed
    world = load_world(_tmaze(tmp_path))
    # (measured: the encoder's means at the junction part by ~2.5-4 after ~30-45k steps; the training
    # success leaves the memoryless 0.5 at ~65k and passes 0.9 by ~90-120k, depending on the float
    # sums of the machine: trained until it does, at most 250k steps)
    tr = VariBADTrainer(world, VariBADConfig(steps=250_000, vae_updates=8, vae_lr=3e-3, **TINY))
    before = _junction_beliefs(tr)
    assert float((before[0] - before[1]).abs().max()) < 0.5  # an untrained encoder barely tells them apart
    window: list[float] = []
    while tr.steps < 250_000 and not (tr.steps >= 60_000 and min(window[-3:], default=0.0) >= 0.9):
        tr.update()
        if tr.updates % 5 == 0:
            window.append(tr.take_stats()["success"])
    assert tr.steps < 250_000, f"training success stayed at {window[-3:]}"
    after = _junction_beliefs(tr)
    assert float((after[0] - after[1]).abs().max()) > 1.0
    out = tmp_path / "runs" / "tmaze" / "policy_varibad_seed0.zip"
    rec = tr.save_policy(out, 0.0)
    assert rec["config"]["algo"] == "varibad" and rec["world_digest"]
    with zipfile.ZipFile(out) as z:  # the decoders are not needed to act
        assert "map_dec" not in z.read("policy.pt").decode("latin-1")
    df = evaluate(world, "varibad", episodes=200, seed=0, runs=tmp_path / "runs", options={"epsilon": 0.0})
    assert (df["outcome"] == "success").mean() == 1.0 and df["steps"].mean() < 10.5  # 10 is optimal


def _weights(path: Path) -> bytes:
    with zipfile.ZipFile(path) as z:
        return z.read("policy.pt")


def test_interrupted_run_resumes_bit_for_bit(tmp_path: Path) -> None:
    world = load_world(_tmaze(tmp_path))
    run = RunConfig(max_steps=6 * 1024, eval_every=2048, eval_every_early=1024, early_until=2048,
                    checkpoint_every=2048, log_every=1024)
    hyper = dict(TINY, vae_batch=8)  # ELBO steps from the second update on

    def ev(path: Path) -> dict[str, float]:
        torch.rand(3)  # moves the global generators: the run must put them back
        np.random.rand(3)
        return {"episodes": 1.0, "success": 0.0, "return": 0.0, "length": 1.0}

    whole, parts = tmp_path / "whole", tmp_path / "parts"
    run_to_end(world, "varibad", 0, run, hyper, whole, ev, echo=lambda s: None)
    r = run_to_end(world, "varibad", 0, run, hyper, parts, ev, echo=lambda s: None, stop_after_steps=1024)
    assert r == {"reason": "paused", "steps": 1024}
    run_to_end(world, "varibad", 0, run, hyper, parts, ev, echo=lambda s: None, stop_after_steps=3072)
    lines: list[str] = []
    run_to_end(world, "varibad", 0, run, hyper, parts, ev, echo=lines.append)
    assert "resuming" in lines[0]
    a, b = run_paths(whole, "tmaze", "varibad", 0), run_paths(parts, "tmaze", "varibad", 0)
    for n in (1024, 2048, 4096, 6144):
        assert _weights(a["policies"] / f"steps{n}.zip") == _weights(b["policies"] / f"steps{n}.zip")
    assert json.loads(a["done"].read_text())["steps"] == 6144
    log = a["log"].read_text()
    assert "nan" not in log.splitlines()[-2].split(",")[6]  # training success logged


def test_bad_settings_and_changed_world_are_one_line(tmp_path: Path) -> None:
    with pytest.raises(MtrlxError, match="latent must be >= 1"):
        VariBADConfig(latent=0).check()
    with pytest.raises(MtrlxError, match="unknown varibad setting"):
        VariBADConfig.from_dict({"latnet": 3})
    d = _tmaze(tmp_path)
    runs = tmp_path / "runs"
    r = CliRunner().invoke(app, ["train-policy", "--algo", "varibad", "--world", str(d), "--steps", "1024",
                                 "--num-envs", "64", "--runs", str(runs)])
    assert r.exit_code == 0, r.output
    pol = runs / "tmaze" / "policy_varibad_seed0.zip"
    assert pol.is_file() and pol.with_suffix(".json").is_file()
    net, rec = load_varibad_policy(pol, load_world(d))
    assert rec["trained_steps"] >= 1024 and not net.training
    ok = CliRunner().invoke(app, ["evaluate", "--agent", "varibad", "--world", str(d), "-n", "8", "--runs", str(runs),
                                  "--out", str(tmp_path / "e.csv")])
    assert ok.exit_code == 0, ok.output
    CliRunner().invoke(app, ["evaluate", "--agent", "varibad", "--world", str(d), "-n", "8", "--runs",
                                     str(runs), "--out", str(tmp_path / "e2.csv")])
    assert (tmp_path / "e.csv").read_bytes() == (tmp_path / "e2.csv").read_bytes()  # same seed, same bytes
    (d / "world.toml").write_text("max_steps = 31\n")
    r = CliRunner().invoke(app, ["evaluate", "--agent", "varibad", "--world", str(d), "-n", "4", "--runs", str(runs),
                                 "--out", str(tmp_path / "e3.csv")])
    assert r.exit_code == 2 and "world changed" in r.output and len(r.output.strip().splitlines()) <= 3
    r = CliRunner().invoke(app, ["evaluate", "--agent", "varibad", "--world", str(d), "-n", "4", "--runs",
                                 str(tmp_path / "none"), "--out", str(tmp_path / "e4.csv")])
    assert r.exit_code == 2 and "train-policy --algo varibad" in r.output
