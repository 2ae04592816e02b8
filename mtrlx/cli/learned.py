"""``train-policy``: the learned model-free baselines (mtrlx.learned; needs the ``[rl]`` extra)."""

from __future__ import annotations

from pathlib import Path

import typer

from mtrlx.cli import checks as chk
from mtrlx.cli.base import RUNS_OPT, SEED_OPT, app, console, friendly
from mtrlx.errors import MtrlxError


@app.command("train-policy")
@friendly
def train_policy_cmd(
    algo: str = typer.Option("ppo", "--algo", help="ppo or recurrent-ppo."),
    world: str = typer.Option(..., "--world", "-w", help="World name or folder."),
    steps: int = typer.Option(1_000_000, "--steps", help="Environment steps of training."),
    seed: int = SEED_OPT,
    bonus: str = typer.Option("count", "--bonus", help="Exploration bonus: none, count (positions) or count-map."),
    beta: float = typer.Option(0.1, "--beta", help="Bonus scale: beta / sqrt(visits)."),
    num_envs: int = typer.Option(256, "--num-envs", help="Episodes stepped together."),
    layout: str = typer.Option("compact", "--obs", help="Observation: compact (crop + memory) or full map."),
    runs: Path = RUNS_OPT,
) -> None:
    """Train a PPO / RecurrentPPO policy; writes runs/<world>/policy_<algo>_seed<k>.zip and a .json recipe."""
    try:
        from mtrlx.learned.train import TrainConfig, policy_path, train_policy
    except ImportError as e:
        raise MtrlxError(f"train-policy needs the rl extra: pip install 'mtrlx[rl]' ({e})") from None
    from mtrlx.learned.features import LAYOUTS
    from mtrlx.registry import get_world

    chk.seed("--seed", seed)
    chk.at_least("--steps", steps, 1)
    chk.at_least("--num-envs", num_envs, 1)
    if not (beta >= 0 and beta < float("inf")):
        raise MtrlxError(f"--beta must be a finite number >= 0, got {beta}")
    if layout not in LAYOUTS:
        raise MtrlxError(f"--obs must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    chk.out_dir("--runs", runs)
    cfg = TrainConfig(algo=algo, steps=steps, seed=seed, bonus=bonus, beta=beta, num_envs=num_envs, layout=layout)
    cfg.check()
    w = get_world(world)
    out = policy_path(runs, w.name, algo, seed)
    chk.out_file("--runs", out)
    rec = train_policy(w, cfg, out)
    console.print(f"wrote {out} ({rec['trained_steps']} steps in {rec['train_seconds']:.1f} s)")
