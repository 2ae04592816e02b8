"""``train-policy``: the learned model-free baselines (mtrlx.learned; needs the ``[rl]`` extra).

Two modes. Without ``--config``: train ``--steps`` once and write ``runs/<world>/policy_<algo>_seed<k>.zip``.
With ``--config FILE`` (an experiment file such as ``experiments/learning.toml``): run to the end
(``mtrlx.learned.runs.run_to_end``: evaluations, checkpoints, logs), resuming from the run's
checkpoint when there is one; flags given on the line replace the file's values.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import typer

from mtrlx.cli import checks as chk
from mtrlx.cli.base import RUNS_OPT, SEED_OPT, LazyProgress, app, err_console, friendly, wrote
from mtrlx.errors import MtrlxError, require_extra

ALGO_NAMES = ("ppo", "rl2", "recurrent-ppo", "varibad")
#: the algorithms of the project's own torch loops (no Stable-Baselines3)
TORCH_ALGOS = ("rl2", "varibad")


@app.command("train-policy")
@friendly
def train_policy_cmd(
    algo: str = typer.Option("ppo", "--algo", help="ppo, rl2, recurrent-ppo or varibad."),
    world: str = typer.Option(..., "--world", "-w", help="World name or folder."),
    steps: int = typer.Option(None, "--steps", help="Env steps of training (default 1000000, rounded up to whole updates of 32 steps x --num-envs; with --config: the file's max_steps)."),
    seed: int = SEED_OPT,
    bonus: str = typer.Option(None, "--bonus", help="Exploration bonus: none, count (positions) or count-map (ppo only). Default count."),
    beta: float = typer.Option(None, "--beta", help="Bonus scale: beta / sqrt(visits). Default 0.1."),
    num_envs: int = typer.Option(None, "--num-envs", help="Episodes stepped together. Default 256."),
    layout: str = typer.Option(None, "--obs", help="Observation: compact (crop + memory) or full map (ppo only)."),
    config: Path = typer.Option(None, "--config", help="Experiment file: run to the end with checkpoints (resumes)."),
    pause_at: int = typer.Option(None, "--pause-at", help="With --config: stop (resumably, checkpoint written) once this many env steps are trained."),
    runs: Path = RUNS_OPT,
) -> None:
    """Train a PPO / RL² / RecurrentPPO / VariBAD policy; writes runs/<world>/policy_<algo>_seed<k>.zip and a .json recipe."""
    from mtrlx.learned.features import LAYOUTS

    if algo not in ALGO_NAMES:
        raise MtrlxError(f"--algo must be one of {', '.join(ALGO_NAMES)}, got {algo!r}")
    chk.seed("--seed", seed)
    chk.at_least("--steps", steps, 1)
    chk.at_least("--num-envs", num_envs, 1)
    chk.at_least("--pause-at", pause_at, 1)
    if pause_at is not None and config is None:
        raise MtrlxError("--pause-at needs --config (a run to the end is what can be paused and resumed)")
    if beta is not None and not (beta >= 0 and beta < float("inf")):
        raise MtrlxError(f"--beta must be a finite number >= 0, got {beta}")
    if layout is not None and layout not in LAYOUTS:
        raise MtrlxError(f"--obs must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    if algo in TORCH_ALGOS and layout == "full":
        raise MtrlxError(f"--obs full is for ppo; {algo} reads the compact observation")
    chk.out_dir("--runs", runs)
    given: dict[str, Any] = {k: v for k, v in (("bonus", bonus), ("beta", beta), ("num_envs", num_envs),
                                                ("layout", layout)) if v is not None}
    if algo in TORCH_ALGOS:
        given.pop("layout", None)
    if algo not in TORCH_ALGOS:  # rl2 and varibad are the project's own loops on torch alone
        require_extra("rl", f"train-policy --algo {algo}", ("stable_baselines3", "sb3_contrib"))
    from mtrlx.registry import get_world

    if config is not None:
        _run_to_end(algo, world, seed, steps, given, config, runs, pause_at)
        return
    cfg: Any
    if algo == "rl2":
        from mtrlx.learned.rl2 import RL2Config

        cfg = RL2Config(steps=steps or 1_000_000, seed=seed, **given)
    elif algo == "varibad":
        from mtrlx.learned.varibad import VariBADConfig

        cfg = VariBADConfig(steps=steps or 1_000_000, seed=seed, **given)
    else:
        from mtrlx.learned.train import TrainConfig

        cfg = TrainConfig(algo=algo, steps=steps or 1_000_000, seed=seed, **given)
    cfg.check()
    w = get_world(world)
    from mtrlx.learned.train import policy_path

    out = policy_path(runs, w.name, algo, seed)
    chk.out_file("--runs", out)
    # PPO (SB3's and RL²'s) trains whole updates of n_steps x num_envs env steps: a count between
    # two is rounded up, and said so, rather than trained past in silence
    per = cfg.n_steps * cfg.num_envs
    whole = -(-cfg.steps // per) * per
    if whole != cfg.steps:
        err_console.print(f"note: {cfg.steps:,} steps rounded up to {whole:,}, {whole // per} whole "
                          f"update{'s' if whole // per != 1 else ''} of {cfg.n_steps} steps x {cfg.num_envs} "
                          "episodes (--num-envs)", markup=False, highlight=False, soft_wrap=True)
        cfg = replace(cfg, steps=whole)
    with LazyProgress(f"train-policy {algo} {w.name} seed {seed}", cfg.steps) as bar:
        if algo == "rl2":
            from mtrlx.io_utils import atomic_write_json
            from mtrlx.learned.rl2 import train_rl2

            rec = train_rl2(w, cfg, out, progress=bar.advance)
            atomic_write_json(out.with_suffix(".json"), rec)
        elif algo == "varibad":
            from mtrlx.io_utils import atomic_write_json
            from mtrlx.learned.varibad import train_varibad

            rec = train_varibad(w, cfg, out, progress=bar.advance)
            atomic_write_json(out.with_suffix(".json"), rec)
        else:
            from mtrlx.learned import train as train_mod

            rec = train_mod.train_policy(w, cfg, out, progress=bar.advance)
    wrote([out, out.with_suffix(".json")], f"({rec['trained_steps']:,} steps in {rec['train_seconds']:.1f} s)")


def _run_to_end(algo: str, world: str, seed: int, steps: int | None, given: dict[str, Any], config: Path,
                runs: Path, pause_at: int | None) -> None:
    from mtrlx.learned.runs import make_trainer, read_experiment, run_paths, run_to_end
    from mtrlx.registry import get_world

    if not config.is_file():
        raise MtrlxError(f"--config {config}: no such experiment file")
    run, hyper = read_experiment(config, algo)
    if steps is not None:
        run.max_steps = steps
    hyper.update(given)
    w = get_world(world)
    make_trainer(w, algo, hyper, seed, str(config))  # every setting checked before any file is written
    chk.out_file("--runs", run_paths(runs, w.name, algo, seed)["checkpoint"])

    def evaluator(path: Path) -> dict[str, float]:
        from mtrlx.evaluate.runner import evaluate

        # the stopping rule sees the train variants only: stopping on held-out episodes would be
        # choosing the policy by its test score
        df = evaluate(w, algo, episodes=run.eval_episodes, seed=seed, runs=runs,
                      split="train" if w.test else "all", options={"policy": str(path), "epsilon": run.epsilon})
        return {"episodes": float(len(df)), "success": float((df["outcome"] == "success").mean()),
                "return": float(df["return"].mean()), "length": float(df["steps"].mean())}

    run_to_end(w, algo, seed, run, hyper, runs, evaluator, echo=lambda s: print(s, flush=True),
               where=str(config), stop_after_steps=pause_at)
