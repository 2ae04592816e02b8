"""The task graph of an experiment: one chain per (world, seed), then the final tasks.

``plan(exp, mode)`` returns ``(chains, finals)``. A chain is collect → train-vae → train-rbm (only
when some agent plans with the models) → one evaluate per agent row, so each (world, seed) model is
trained once and shared by every row, option cells of a sweep included. The finals of
``mode="reproduce"`` are the figures and the report; of ``mode="sweep"`` the tidy per-seed table,
one ablation figure per swept option and ``SWEEP.md``. Every task carries its ``code_deps``
fingerprint and, where it reads a world, the digest of the world's cells in its config.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mtrlx.data.collect import CollectConfig
from mtrlx.experiments import fingerprint as fp
from mtrlx.experiments.agents import AgentSpec, agent_class
from mtrlx.experiments.spec import MODEL_AGENTS, STEP_VERSIONS, Experiment
from mtrlx.experiments.tasks import StepFn, Task
from mtrlx.identity import world_digest

#: Modules each kind of step runs (besides the step function's own file); see fingerprint.py.
STEP_MODULES: dict[str, tuple[str, ...]] = {
    "collect": ("mtrlx.data.collect",),
    "train-vae": ("mtrlx.models.train", "mtrlx.models.vae"),
    "train-rbm": ("mtrlx.models.train", "mtrlx.models.rbm"),
    "train-model": ("mtrlx.models.plugin",),  # + the plugin's train and load (see _Planner.deps)
    "evaluate": ("mtrlx.evaluate.runner",),
    "figures": ("mtrlx.analysis.render",),  # bonus, path and gif figures (render draws them)
    "figures variants": ("mtrlx.analysis.figures",),
    "report": ("mtrlx.analysis.report",),
    "sweep-table": ("mtrlx.experiments.ablation",),
    "ablation": ("mtrlx.experiments.ablation",),
    "sweep-report": ("mtrlx.experiments.ablation",),
}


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
        flag = getattr(agent_class(agent), "needs_models", None)
    except Exception:  # an agent that cannot be imported fails later, at its evaluate step, with its own error
        flag = None
    if callable(flag):
        return bool(flag(opts))
    if flag is not None:
        return bool(flag)
    return agent in MODEL_AGENTS


def _model_configs(exp: Experiment) -> tuple[dict[str, Any], dict[str, Any]]:
    """The VAE and RBM configs as plain dicts (the trainers' defaults with the overrides applied)."""
    from mtrlx.models.rbm import RBMConfig
    from mtrlx.models.vae import VAEConfig

    vae = VAEConfig.from_dict({**VAEConfig().to_dict(), **exp.vae}).to_dict()
    rbm = RBMConfig.from_dict({**RBMConfig().to_dict(), **exp.rbm}).to_dict()
    return vae, rbm


#: Model figures: the Jacobian bonus at the start of every world; on ``PATH_WORLD`` the path of one
#: episode for each of ``PATH_AGENTS`` and an animation for each of ``GIF_AGENTS`` (the paper's figures).
PATH_WORLD = "bw-h"
PATH_AGENTS = ("mtrl0", "mtrl-alpha", "mtrl-info")
GIF_AGENTS = ("mtrl-alpha", "mtrl-info")


def episodes_csv_path(results: Path, world: str, agent: str, seed: int) -> Path:
    """``<results>/episodes/<world>__<agent label>__seed<k>.csv``."""
    return Path(results) / "episodes" / f"{world}__{agent}__seed{seed}.csv"


class _Planner:
    def __init__(self, exp: Experiment, steps: Mapping[str, StepFn]) -> None:
        self.exp = exp
        self.steps = steps
        self.base = str(Path.cwd())
        self.runs = Path(exp.runs).absolute()
        self.results = Path(exp.results).absolute()
        self._deps: dict[Any, str] = {}

    def deps(self, step: str, agent: str | None = None, kind: str = "") -> str:
        key = (step, agent, kind)
        if key not in self._deps:
            extra: list[Any] = [agent_class(agent)] if agent else []
            if step == "train-model":  # kind is the model's name
                from mtrlx.models.plugin import get_model

                extra = [get_model(kind).train, get_model(kind).load]
            roots = STEP_MODULES.get(f"{step} {kind}", STEP_MODULES.get(step, ()))
            self._deps[key] = fp.step_deps(self.steps.get(step), roots, extra)
        return self._deps[key]

    def task(self, step: str, world: str, seed: int | None, agent: AgentSpec | None, output: Path,
             config: dict[str, Any], inputs: tuple[Path, ...] = (), source: str = "") -> Task:
        return Task(step, world, seed, agent.label if agent else None, output,
                    {"v": STEP_VERSIONS.get(step, 1), **config}, inputs, source,
                    code_deps=self.deps(step, agent.name if agent else None, str(config.get("kind", ""))),
                    base=self.base)


def plan(exp: Experiment, mode: str = "reproduce", steps: Mapping[str, StepFn] | None = None,
         ) -> tuple[list[list[Task]], list[Task]]:
    """The per-(world, seed) chains and the final tasks of ``exp``."""
    from mtrlx.experiments.steps import STEPS
    from mtrlx.models.plugin import DEFAULT_MODEL, get_model, recipe_path
    from mtrlx.registry import get_world

    if mode not in ("reproduce", "sweep"):
        raise ValueError(f"mode must be 'reproduce' or 'sweep', got {mode!r}")
    exp.validate()
    fp.clear_caches()  # sources may have changed since the last plan in this process
    P = _Planner(exp, {**STEPS, **(steps or {})})
    vae_cfg, rbm_cfg = _model_configs(exp)
    if exp.batch_size is None:
        from mtrlx.evaluate.runner import DEFAULT_BATCH_SIZE

        batch_size = DEFAULT_BATCH_SIZE
    else:
        batch_size = exp.batch_size
    specs = exp.specs
    models = {s: needs_models(s.name, s.opts) for s in specs}
    # Model agents train the model their ``model`` option names: the built-in VAE + RBM as the two
    # steps train-vae and train-rbm, a plugin model as one train-model step (mtrlx.models.plugin).
    model_of = {s: str(s.opts.get("model", DEFAULT_MODEL)) for s in specs if models[s]}
    builtin = {s: models[s] and model_of[s] == DEFAULT_MODEL for s in specs}
    plugins = sorted({m for m in model_of.values() if m != DEFAULT_MODEL})
    train = any(builtin.values())
    chains: list[list[Task]] = []
    finals: list[Task] = []
    eval_outputs: list[Path] = []
    for wname in exp.worlds:
        world = get_world(wname)
        w, digest = world.name, world_digest(world)
        n_collect = exp.collect_episodes or CollectConfig.episodes
        for k in exp.seed_list():
            chain: list[Task] = []
            ds = P.runs / w / f"dataset_seed{k}.npz"
            vae = P.runs / w / f"vae_seed{k}.pt"
            rbm = P.runs / w / f"rbm_seed{k}.pt"
            if train or plugins:
                chain.append(P.task("collect", w, k, None, ds, {
                    "world": w, "world_digest": digest, "episodes": n_collect,
                    "persistence": CollectConfig.persistence, "seed": k, "directed": exp.collect_directed},
                    source=wname))
            recipes = {m: recipe_path(P.runs, w, m, k) for m in plugins}
            for m in plugins:  # the stamp covers the model's name and config
                chain.append(P.task("train-model", w, k, None, recipes[m], {
                    "world": w, "seed": k, "model": m, "config": dict(get_model(m).defaults), "kind": m}, (ds,), wname))
            if train:
                chain.append(P.task("train-vae", w, k, None, vae, {
                    "world": w, "seed": k, "vae": vae_cfg}, (ds,), wname))
                chain.append(P.task("train-rbm", w, k, None, rbm, {
                    "world": w, "seed": k, "rbm": rbm_cfg}, (vae, ds), wname))
            for s in specs:
                out = episodes_csv_path(P.results, w, s.label, k)
                eval_outputs.append(out)
                chain.append(P.task("evaluate", w, k, s, out, {
                    "world": w, "world_digest": digest, "agent": s.name, "seed": k,
                    "episodes": exp.episodes, "batch_size": batch_size, "options": s.opts},
                    (rbm, vae) if builtin[s] else (recipes[model_of[s]],) if models[s] else (), wname))
            chains.append(chain)
        if exp.figures and mode == "reproduce":
            finals.extend(_figure_tasks(P, wname, w, digest, builtin))
    if mode == "sweep":
        finals.extend(_sweep_tasks(P, eval_outputs))
        return chains, finals
    fig_outputs = tuple(t.output for t in finals)
    finals.append(P.task("report", "all", None, None, P.results / "REPORT.md", {
        "files": [p.relative_to(P.results).as_posix() for p in eval_outputs]},
        tuple(eval_outputs) + fig_outputs + (P.results / "provenance.json",)))
    return chains, finals


def _figure_tasks(P: _Planner, wname: str, w: str, digest: str, models: Mapping[AgentSpec, bool]) -> list[Task]:
    """The figure steps of one world; model figures use the models of the first seed."""
    exp = P.exp
    figs = P.results / "figures"
    k = exp.seed
    mods = (P.runs / w / f"rbm_seed{k}.pt", P.runs / w / f"vae_seed{k}.pt")
    base = {"world": w, "world_digest": digest}
    out = [P.task("figures", w, None, None, figs / f"{w}_variants.png", {**base, "kind": "variants"}, source=wname)]
    plain = {s.name: s for s in exp.specs if not s.options}  # figures show each agent as it is by default
    if any(models.values()):
        alpha = plain["mtrl-alpha"].opts.get("alpha") if "mtrl-alpha" in plain else None
        out.append(P.task("figures", w, k, None, figs / f"bonus_{w}.png",
                          {**base, "kind": "bonus", "seed": k, "alpha": alpha}, mods, wname))
    path_world = PATH_WORLD if PATH_WORLD in exp.worlds else exp.worlds[-1]
    if wname == path_world:
        for kind, agents in (("path", PATH_AGENTS), ("gif", GIF_AGENTS)):
            for a in agents:
                s = plain.get(a)
                if s is None:
                    continue
                name = f"path_{w}_{a}.png" if kind == "path" else f"episode_{w}_{a}.gif"
                out.append(P.task("figures", w, k, s, figs / name, {
                    **base, "kind": kind, "agent": a, "seed": k, "episode": 0, "options": s.opts},
                    mods if models.get(s) else (), wname))
    return out


def _sweep_tasks(P: _Planner, eval_outputs: list[Path]) -> list[Task]:
    """The tidy table, one ablation figure per swept option, and SWEEP.md."""
    exp = P.exp
    rel = [p.relative_to(P.results).as_posix() for p in eval_outputs]
    table = P.results / "sweep.csv"
    out = [P.task("sweep-table", "all", None, None, table, {"files": rel}, tuple(eval_outputs))]
    swept = sorted({k for s in exp.specs for k in s.swept})
    rows = {s.label: {"agent": s.name, "options": s.opts, "swept": list(s.swept)} for s in exp.specs}
    figs = []
    for opt in swept:
        if not exp.figures:
            break
        f = P.results / "figures" / f"ablation_{opt}.png"
        figs.append(f)
        out.append(P.task("ablation", "all", None, None, f, {"option": opt, "rows": rows}, (table,)))
    out.append(P.task("sweep-report", "all", None, None, P.results / "SWEEP.md",
                      {"swept": swept, "rows": rows, "name": exp.name, "figures": [f.name for f in figs]},
                      (table, *figs)))
    return out


__all__ = ["GIF_AGENTS", "PATH_AGENTS", "PATH_WORLD", "STEP_MODULES", "episodes_csv_path", "needs_models", "plan",
           "world_digest"]
