"""The task graph of an experiment: one chain per (world, seed), then figures and the report."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ..collect import CollectConfig
from .spec import MODEL_AGENTS, ReproduceConfig
from .tasks import STEP_VERSIONS, Task

# ----------------------------------------------------------------------------- planning


def world_digest(world: Any) -> str:
    """A hash of everything in a world that changes episodes (its variant maps, weights, limits)."""
    import numpy as np

    h = hashlib.sha256()
    for a in (world.variants, np.asarray(world.weights, dtype=np.float64), np.asarray(world.start),
              np.asarray(world.offsets)):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(json.dumps([list(world.variant_names), int(world.max_steps)]).encode())
    return h.hexdigest()


def needs_models(agent: str, options: Mapping[str, Any] | None = None) -> bool:
    """Whether an agent plans with the trained models of its seed.

    ``posterior="exact"`` (the model agents' diagnostic: the exact posterior over the world's own
    variants) needs none; otherwise the agent class's ``needs_models`` (a bool, or a callable taking
    the options) says so, and the built-in ``MODEL_AGENTS`` list does when the class does not.
    """
    opts = dict(options or {})
    if opts.get("posterior") == "exact":
        return False
    try:
        from ..registry import agents

        flag = getattr(agents.get(agent), "needs_models", None)
    except Exception:  # an agent that cannot be imported fails later, at its evaluate step, with its own error
        flag = None
    if callable(flag):
        return bool(flag(opts))
    if flag is not None:
        return bool(flag)
    return agent in MODEL_AGENTS


def _model_configs(config: ReproduceConfig) -> tuple[dict[str, Any], dict[str, Any]]:
    """The VAE and RBM configs as plain dicts (the trainers' defaults with the overrides applied)."""
    vae: dict[str, Any] = dict(config.vae)
    if config.vae_epochs is not None:
        vae["epochs"] = config.vae_epochs
    rbm: dict[str, Any] = dict(config.rbm)
    try:
        from ..models.vae import VAEConfig

        vae = VAEConfig.from_dict({**VAEConfig().to_dict(), **vae}).to_dict()
    except ImportError:  # models not built yet: hash the overrides alone
        pass
    try:
        from ..models.rbm import RBMConfig

        if hasattr(RBMConfig, "from_dict"):
            rbm = RBMConfig.from_dict({**RBMConfig().to_dict(), **rbm}).to_dict()
        else:
            rbm = asdict(RBMConfig(**rbm))
    except ImportError:
        pass
    return vae, rbm


#: Model figures: the Jacobian bonus at the start of every world; on ``PATH_WORLD`` the path of one
#: episode for each of ``PATH_AGENTS`` and an animation for each of ``GIF_AGENTS`` (the paper's figures).
PATH_WORLD = "bw-h"
PATH_AGENTS = ("mtrl0", "mtrl-alpha", "mtrl-info")
GIF_AGENTS = ("mtrl-alpha", "mtrl-info")


def _figure_tasks(
    config: ReproduceConfig, wname: str, w: str, digest: str, models: Mapping[str, bool], runs: Path, results: Path,
) -> list[Task]:
    """The figure steps of one world; model figures use the models of the first seed."""
    figs = results / "figures"
    k = config.seed
    mods = (runs / w / f"rbm_seed{k}.pt", runs / w / f"vae_seed{k}.pt")
    base = {"v": STEP_VERSIONS["figures"], "world": w, "world_digest": digest}
    out = [Task("figures", w, None, None, figs / f"{w}_variants.png", {**base, "kind": "variants"}, source=wname)]
    if any(models.values()):
        out.append(Task("figures", w, k, None, figs / f"bonus_{w}.png",
                        {**base, "kind": "bonus", "seed": k, "alpha": _alpha(config)}, mods, wname))
    path_world = PATH_WORLD if PATH_WORLD in config.worlds else config.worlds[-1]
    if wname == path_world:
        for kind, agents in (("path", PATH_AGENTS), ("gif", GIF_AGENTS)):
            for a in agents:
                if a not in config.agents:
                    continue
                name = f"path_{w}_{a}.png" if kind == "path" else f"episode_{w}_{a}.gif"
                out.append(Task("figures", w, k, a, figs / name, {
                    **base, "kind": kind, "agent": a, "seed": k, "episode": 0,
                    "options": dict(config.agent_options.get(a, {}))}, mods if models.get(a) else (), wname))
    return out


def _alpha(config: ReproduceConfig) -> float | None:
    a = config.agent_options.get("mtrl-alpha", {}).get("alpha")
    return None if a is None else float(a)


def episodes_csv_path(results: Path, world: str, agent: str, seed: int) -> Path:
    return Path(results) / "episodes" / f"{world}__{agent}__seed{seed}.csv"


def plan(config: ReproduceConfig) -> tuple[list[list[Task]], list[Task]]:
    """The per-(world, seed) chains and the final tasks (figures, report) of ``config``."""
    from ..registry import get_world

    config.validate()
    runs, results = Path(config.runs), Path(config.results)
    vae_cfg, rbm_cfg = _model_configs(config)
    if config.batch_size is None:
        from ..evaluate import DEFAULT_BATCH_SIZE

        batch_size = DEFAULT_BATCH_SIZE
    else:
        batch_size = config.batch_size
    models = {a: needs_models(a, config.agent_options.get(a)) for a in config.agents}
    train = any(models.values())
    chains: list[list[Task]] = []
    finals: list[Task] = []
    eval_outputs: list[Path] = []
    for wname in config.worlds:
        world = get_world(wname)
        w, digest = world.name, world_digest(world)
        n_collect = config.collect_episodes or CollectConfig.episodes
        for k in config.seed_list():
            chain: list[Task] = []
            ds = runs / w / f"dataset_seed{k}.npz"
            vae = runs / w / f"vae_seed{k}.pt"
            rbm = runs / w / f"rbm_seed{k}.pt"
            if train:
                chain.append(Task("collect", w, k, None, ds, {
                    "v": STEP_VERSIONS["collect"], "world": w, "world_digest": digest, "episodes": n_collect,
                    "persistence": CollectConfig.persistence, "seed": k}, source=wname))
                chain.append(Task("train-vae", w, k, None, vae, {
                    "v": STEP_VERSIONS["train-vae"], "world": w, "seed": k, "vae": vae_cfg}, (ds,), wname))
                chain.append(Task("train-rbm", w, k, None, rbm, {
                    "v": STEP_VERSIONS["train-rbm"], "world": w, "seed": k, "rbm": rbm_cfg}, (vae, ds), wname))
            for a in config.agents:
                out = episodes_csv_path(results, w, a, k)
                eval_outputs.append(out)
                chain.append(Task("evaluate", w, k, a, out, {
                    "v": STEP_VERSIONS["evaluate"], "world": w, "world_digest": digest, "agent": a, "seed": k,
                    "episodes": config.episodes, "batch_size": batch_size,
                    "options": dict(config.agent_options.get(a, {}))},
                    (rbm, vae) if models[a] else (), wname))
            chains.append(chain)
        if config.figures:
            finals.extend(_figure_tasks(config, wname, w, digest, models, runs, results))
    fig_outputs = tuple(t.output for t in finals)
    finals.append(Task("report", "all", None, None, results / "REPORT.md", {
        "v": STEP_VERSIONS["report"], "files": [str(p) for p in eval_outputs]},
        tuple(eval_outputs) + fig_outputs + (results / "provenance.json",)))
    return chains, finals


