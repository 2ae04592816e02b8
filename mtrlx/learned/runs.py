"""A learned baseline run to the end: experiment file, checkpoints, evaluations, logs, resume.

One run is one command (``mtrlx train-policy --config experiments/learning.toml --algo A --world W
--seed K --runs R``). The experiment file holds the stopping rule (table ``[run]``) and each
algorithm's hyper-parameters (``[ppo]``: ``train.TrainConfig``, ``[rl2]``: ``rl2.RL2Config``,
``[varibad]``: ``varibad.VariBADConfig``). The
run trains update by update and

* every ``eval_every`` steps (``eval_every_early`` up to ``early_until``) writes the policy (``<R>/<W>/<algo>_seed<K>/policies/steps<N>.zip``,
  the latest also as ``<R>/<W>/policy_<algo>_seed<K>.zip``, where ``--agent <algo> --runs R``
  finds it) and evaluates it with the ``evaluator`` it was given (``eval_episodes`` episodes at
  ``epsilon``, like any agent; the CLI passes ``mtrlx.evaluate``, an outer layer); it stops once the
  success rate reaches ``target_success`` (and, if ``target_length`` > 0, the mean length is at
  most that) or after ``max_steps``;
* every ``checkpoint_every`` steps writes ``checkpoint.zip`` (the trainer's whole state: weights,
  optimizer, random generators, the env's episodes): a run started again with the same command
  resumes from it and continues bit for bit (evaluations do not touch the training's generators:
  their state is put back after each one);
* logs ``log.csv`` (one row per progress line and per evaluation: steps, training wall and CPU
  seconds, steps/s, success, return, length), prints the same lines, and writes TensorBoard events
  when ``tensorboard`` is importable; ``done.json`` when it has ended (why, and at how many steps).

Times are the training's alone (evaluations excluded), so they compare with the model agents' cost.
"""

from __future__ import annotations

import csv
import io
import json
import math
import random
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from mtrlx.errors import MtrlxError
from mtrlx.identity import train_digest
from mtrlx.io_utils import atomic_write_json, atomic_write_text, provenance, read_bounded
from mtrlx.learned.ckpt import read_zip, write_zip
from mtrlx.worlds.world import World

RUN_ALGOS = ("ppo", "rl2", "varibad")
LOG_COLUMNS = ("kind", "steps", "train_seconds", "cpu_seconds", "steps_per_s", "episodes", "success", "return",
               "length")
Evaluator = Callable[[Path], dict[str, float]]
_CKPT_NAMES = ("state.json", "state.pt")


@dataclass
class RunConfig:
    """Table ``[run]`` of the experiment file: when to log, evaluate, checkpoint and stop."""

    max_steps: int = 10_000_000
    target_success: float = 0.95
    target_length: float = 0.0  # > 0: the stop also needs a mean evaluation length at most this
    eval_episodes: int = 200
    epsilon: float = 0.1
    eval_every: int = 500_000
    eval_every_early: int = 100_000  # finer while the curve rises: the model agents use ~300k steps
    early_until: int = 1_000_000
    checkpoint_every: int = 1_000_000
    log_every: int = 100_000

    def check(self, where: str) -> None:
        for k in ("max_steps", "eval_episodes", "eval_every", "eval_every_early", "checkpoint_every", "log_every"):
            if int(getattr(self, k)) < 1:
                raise MtrlxError(f"{where}: [run] {k} must be >= 1, got {getattr(self, k)}")
        if not (0.0 <= self.target_success <= 1.0 and 0.0 <= self.epsilon <= 1.0):
            raise MtrlxError(f"{where}: [run] target_success and epsilon must be in [0, 1]")
        if not (self.target_length >= 0.0 and math.isfinite(self.target_length)):
            raise MtrlxError(f"{where}: [run] target_length must be a finite number >= 0 (0: none)")


class Trainer(Protocol):
    algo: str
    steps_per_update: int

    @property
    def steps(self) -> int: ...
    def update(self) -> None: ...
    def take_stats(self) -> dict[str, float]: ...
    def state(self) -> tuple[dict[str, Any], dict[str, Any]]: ...
    def load_state(self, tensors: dict[str, Any], values: dict[str, Any]) -> None: ...
    def save_policy(self, path: Path, train_seconds: float) -> dict[str, Any]: ...


def _typed(cls: Any, table: Any, where: str) -> Any:
    """``cls(**table)`` with each value checked against its field's default's type (one line if not)."""
    if not isinstance(table, dict):
        raise MtrlxError(f"{where}: must be a table")
    known = {f.name: f for f in fields(cls)}
    out: dict[str, Any] = {}
    for k, v in table.items():
        if k not in known:
            raise MtrlxError(f"{where}: unknown setting {k!r} (known: {', '.join(sorted(known))})")
        want = type(getattr(cls(), k))
        ok = (isinstance(v, bool) if want is bool else isinstance(v, want) and not isinstance(v, bool)) or (
            want is float and isinstance(v, int) and not isinstance(v, bool))
        if not ok:
            raise MtrlxError(f"{where}: {k} must be a {want.__name__}, got {v!r}")
        out[k] = want(v)
    return cls(**out)


def read_experiment(path: Path, algo: str) -> tuple[RunConfig, dict[str, Any]]:
    """``(RunConfig, the algorithm's hyper-parameter table)`` from an experiment file."""
    from mtrlx.io_utils import read_toml_bounded

    if algo not in RUN_ALGOS:
        raise MtrlxError(f"--config runs algo {' or '.join(RUN_ALGOS)}, got {algo!r} (recurrent-ppo: one-shot only)")
    data = read_toml_bounded(path)
    base = data.pop("extends", None)
    if base is not None:  # a variant of another file: its tables, these values on top
        if not isinstance(base, str) or not (Path(path).parent / base).is_file():
            raise MtrlxError(f"{path}: extends: no such file {base!r} beside it")
        parent = read_toml_bounded(Path(path).parent / base)
        parent.pop("extends", None)  # one level: enough for a variant, and no cycle to guard
        for k, v in data.items():
            parent[k] = {**parent[k], **v} if isinstance(v, dict) and isinstance(parent.get(k), dict) else v
        data = parent
    unknown = sorted(set(data) - {"run", *RUN_ALGOS, "description"})
    if unknown:
        raise MtrlxError(f"{path}: unknown table(s) {', '.join(unknown)} (known: run, {', '.join(RUN_ALGOS)})")
    run = _typed(RunConfig, data.get("run", {}), f"{path}: [run]")
    run.check(str(path))
    hyper = data.get(algo, {})
    if not isinstance(hyper, dict):
        raise MtrlxError(f"{path}: [{algo}] must be a table")
    return run, dict(hyper)


def make_trainer(world: World, algo: str, hyper: dict[str, Any], seed: int, where: str) -> Trainer:
    """The trainer for ``algo`` with the file's hyper-parameters (``steps`` and ``seed`` are the run's)."""
    hyper = {k: v for k, v in hyper.items() if k not in ("steps", "seed", "algo")}
    world = world.train_world()  # a trainer never sees a held-out variant
    if algo == "rl2":
        from mtrlx.learned.rl2 import RL2Config, RL2Trainer

        cfg = _typed(RL2Config, {**hyper, "seed": seed}, f"{where}: [rl2]")
        cfg.check()
        return RL2Trainer(world, cfg)
    if algo == "varibad":
        from mtrlx.learned.varibad import VariBADConfig, VariBADTrainer

        vcfg = _typed(VariBADConfig, {**hyper, "seed": seed}, f"{where}: [varibad]")
        vcfg.check()
        return VariBADTrainer(world, vcfg)
    from mtrlx.learned.ppo_run import PPOTrainer
    from mtrlx.learned.train import TrainConfig

    tcfg = _typed(TrainConfig, {**hyper, "seed": seed}, f"{where}: [ppo]")
    tcfg.check()
    return PPOTrainer(world, tcfg)


def run_paths(runs: Path, world: str, algo: str, seed: int) -> dict[str, Path]:
    d = Path(runs) / world / f"{algo}_seed{seed}"
    return {"dir": d, "checkpoint": d / "checkpoint.zip", "log": d / "log.csv", "done": d / "done.json",
            "policies": d / "policies", "policy": Path(runs) / world / f"policy_{algo}_seed{seed}.zip"}


def _every(n: int, per: int) -> int:
    return max(1, round(n / per))  # in whole updates


class _Log:
    """``log.csv`` (rewritten whole: small), the terminal, and TensorBoard when it is installed."""

    def __init__(self, path: Path, label: str, echo: Callable[[str], None], keep_until: int) -> None:
        self.path, self.label, self.echo = path, label, echo
        self.rows: list[dict[str, Any]] = []
        if path.is_file():  # resumed: rows past the checkpoint are redone (a fresh run keeps none)
            text = read_bounded(path, 64 * 1024 * 1024, "MTRLX_MAX_CSV_BYTES", what="run log").decode()
            self.rows = [r for r in csv.DictReader(io.StringIO(text)) if int(r["steps"]) <= keep_until]
        self.tb: Any = None
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(path.parent / "tb"))
        except ImportError:  # optional extra: the CSV is the record
            pass

    def add(self, kind: str, steps: int, secs: float, cpu: float, sps: float, st: dict[str, float]) -> None:
        row = {"kind": kind, "steps": steps, "train_seconds": round(secs, 3), "cpu_seconds": round(cpu, 3),
               "steps_per_s": round(sps, 1), "episodes": int(st["episodes"]),
               **{k: round(float(st[k]), 4) for k in ("success", "return", "length")}}
        self.rows.append(row)
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=LOG_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(self.rows)
        atomic_write_text(self.path, buf.getvalue())
        what = "eval " if kind == "eval" else ""
        self.echo(f"{self.label} {steps:>10,} steps  {sps:>7,.0f} steps/s  {what}success {st['success']:.3f}  "
                  f"return {st['return']:+.3f}  length {st['length']:.1f}  ({int(st['episodes'])} episodes)")
        if self.tb is not None:
            for k in ("success", "return", "length"):
                if math.isfinite(float(st[k])):
                    self.tb.add_scalar(f"{kind}/{k}", float(st[k]), steps)
            self.tb.add_scalar("train/steps_per_s", sps, steps)
            self.tb.flush()


def _rng_states() -> tuple[Any, Any, Any]:
    import torch

    return torch.get_rng_state(), np.random.get_state(), random.getstate()


def _put_rng_states(s: tuple[Any, Any, Any]) -> None:
    import torch

    torch.set_rng_state(s[0])
    np.random.set_state(s[1])
    random.setstate(s[2])


def run_to_end(world: World, algo: str, seed: int, run: RunConfig, hyper: dict[str, Any], runs: Path,
               evaluator: Evaluator, *, echo: Callable[[str], None] = print, where: str = "experiment",
               stop_after_steps: int | None = None) -> dict[str, Any]:
    """Train (or resume) one run until the target success or ``max_steps``; the ``done.json`` record.

    ``stop_after_steps`` pauses the run at the first update boundary at or past it: a checkpoint is
    written there and the process returns without ``done.json`` (the queue's passes, and the resume
    test: the same as an interruption just after a checkpoint).
    """
    import torch

    torch.set_num_threads(1)  # one thread: small batches, and the machine is shared
    p = run_paths(runs, world.name, algo, seed)
    if p["done"].is_file():
        done = json.loads(read_bounded(p["done"], 1 << 20, "MTRLX_MAX_FILE_BYTES", what="run record"))
        echo(f"{p['dir']}: already finished ({done.get('reason')} at {done.get('steps'):,} steps)")
        return dict(done)
    trainer = make_trainer(world, algo, hyper, seed, where)
    identity = {"algo": algo, "seed": seed, "world": world.name, "world_digest": train_digest(world),
                "run": asdict(run), "hyper": _config_of(trainer)}
    secs = cpu = 0.0
    keep: int | None = None
    if p["checkpoint"].is_file():
        meta, tensors = read_zip(p["checkpoint"], _CKPT_NAMES, what="run checkpoint")
        # The stopping rule and the evaluation schedule do not change the training: a run may be
        # continued under another [run] table (e.g. a finished one, past its target).
        if _training(meta.get("identity")) != _training(json.loads(json.dumps(identity))):
            raise MtrlxError(f"{p['checkpoint']}: a run with other settings or another world; delete "
                             f"{p['dir']} or use another --runs to start afresh")
        trainer.load_state(tensors, meta["trainer"])
        secs, cpu = float(meta["train_seconds"]), float(meta["cpu_seconds"])
        keep = trainer.steps
        echo(f"resuming {p['dir']} from its checkpoint at {trainer.steps:,} steps")
    label = f"{world.name} {algo} seed {seed}:"
    log = _Log(p["log"], label, echo, keep if keep is not None else -1)
    spu = trainer.steps_per_update
    ev_u, ck_u, lg_u = _every(run.eval_every, spu), _every(run.checkpoint_every, spu), _every(run.log_every, spu)
    early_u = _every(run.eval_every_early, spu)
    reason = ""
    last = log.rows[-1] if keep is not None and log.rows else None
    if last is not None and last["kind"] == "eval" and int(last["steps"]) == trainer.steps:
        # resumed under a new stopping rule that the checkpoint's own evaluation already meets
        reason = _stop_reason(run, {k: float(last[k]) for k in ("success", "length")})
    last_t, last_steps = secs, trainer.steps
    while not reason:
        t0, c0 = time.perf_counter(), time.process_time()
        trainer.update()
        secs += time.perf_counter() - t0
        cpu += time.process_time() - c0
        u = trainer.steps // spu
        final = trainer.steps >= run.max_steps
        if u % lg_u == 0:
            sps = (trainer.steps - last_steps) / max(secs - last_t, 1e-9)
            log.add("train", trainer.steps, secs, cpu, sps, trainer.take_stats())
            last_t, last_steps = secs, trainer.steps
        early = trainer.steps <= run.early_until
        if final or (u % early_u == 0 if early else u % ev_u == 0):
            pol = p["policies"] / f"steps{trainer.steps}.zip"
            trainer.save_policy(pol, secs)
            trainer.save_policy(p["policy"], secs)
            saved = _rng_states()
            st = evaluator(pol)
            _put_rng_states(saved)  # the evaluation must not move the training's generators
            log.add("eval", trainer.steps, secs, cpu, float("nan"), st)
            reason = _stop_reason(run, st)
            if not reason and final:
                reason = f"max_steps {run.max_steps:,} reached"
        pause = stop_after_steps is not None and trainer.steps >= stop_after_steps and not reason
        if u % ck_u == 0 or reason or pause:
            tensors, values = trainer.state()
            write_zip(p["checkpoint"], {"identity": identity, "trainer": values, "train_seconds": secs,
                                        "cpu_seconds": cpu, "provenance": provenance()}, tensors, _CKPT_NAMES)
        if pause:
            echo(f"{label} paused at {trainer.steps:,} steps (checkpoint written; the same command resumes)")
            return {"reason": "paused", "steps": trainer.steps}
    done = {"reason": reason, "steps": trainer.steps, "train_seconds": round(secs, 3), "cpu_seconds": round(cpu, 3),
            "policy": str(p["policy"])}
    atomic_write_json(p["done"], done)
    echo(f"{label} done: {reason} ({trainer.steps:,} steps, {secs:.0f} s of training)")
    return done


def _stop_reason(run: RunConfig, st: dict[str, float]) -> str:
    if st["success"] >= run.target_success and (not run.target_length or st["length"] <= run.target_length):
        return f"success {st['success']:.3f} >= {run.target_success}" + (
            f", length {st['length']:.1f} <= {run.target_length}" if run.target_length else "")
    return ""


def _training(identity: Any) -> Any:
    return {k: v for k, v in identity.items() if k != "run"} if isinstance(identity, dict) else identity


def _config_of(trainer: Any) -> dict[str, Any]:
    cfg = trainer.cfg
    return {k: v for k, v in asdict(cfg).items()}
