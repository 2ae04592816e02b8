"""The real steps: collect, train-vae, train-rbm, train-model (plugin models), evaluate, figures, report.

A step function is ``fn(task, config) -> dict | None``; it must write ``task.output`` atomically
(the returned dict is stored in the stamp as ``info``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mtrlx.errors import MtrlxError
from mtrlx.experiments.spec import Experiment
from mtrlx.experiments.tasks import StepFn, Task

# ----------------------------------------------------------------------------- the real steps


def _world(task: Task) -> Any:
    from mtrlx.registry import get_world

    return get_world(task.source or task.world)


def step_collect(task: Task, config: Experiment) -> dict[str, Any]:
    """The random round, then the directed round where the data are thin (``mtrlx.models.directed``;
    ``[collect] directed``)."""
    from mtrlx.data.collect import save_dataset
    from mtrlx.models.directed import collect_for_training

    ds = collect_for_training(_world(task), int(task.config["episodes"]), int(task.seed or 0),
                              directed=str(task.config.get("directed", "auto")))
    save_dataset(ds, task.output)
    return {"episodes": len(ds), "mean_length": float(ds.lengths.mean()), "directed": ds.meta.get("directed")}


def step_train_vae(task: Task, config: Experiment) -> dict[str, Any]:
    from mtrlx.models.train import train_vae_for
    from mtrlx.models.vae import VAEConfig

    _, hist, out = train_vae_for(Path(config.runs), _world(task), int(task.seed or 0),
                                 VAEConfig.from_dict(dict(task.config["vae"])))
    _same_path(out, task)
    return {"train_seconds": hist.get("seconds"), "final_loss": (hist.get("loss") or [None])[-1]}


def step_train_rbm(task: Task, config: Experiment) -> dict[str, Any]:
    from mtrlx.models.rbm import RBMConfig
    from mtrlx.models.train import train_rbm_for

    _, hist, out = train_rbm_for(Path(config.runs), _world(task), int(task.seed or 0),
                                 RBMConfig.from_dict(dict(task.config["rbm"])))
    _same_path(out, task)
    return {"train_seconds": hist.get("seconds"), "calibration": hist.get("calibration")}


def step_train_model(task: Task, config: Experiment) -> dict[str, Any]:
    """A plugin model (``mtrlx.models.plugin``): its trainer, then its recipe JSON (``task.output``)."""
    from mtrlx.models.plugin import train_model

    c = task.config
    r = train_model(str(c["model"]), _world(task), int(task.seed or 0), Path(config.runs), dict(c["config"]))
    _same_path(Path(r["recipe"]), task)
    return {"files": r["files"], "info": r["info"]}


def _same_path(out: Path, task: Task) -> None:
    # The trainers name their own files; the plan must agree or the stamps would watch the wrong file.
    if Path(out).resolve() != task.output.resolve():
        raise MtrlxError(f"{out}: trainer wrote a different file than planned ({task.output})")


def step_evaluate(task: Task, config: Experiment) -> dict[str, Any]:
    from mtrlx.evaluate.runner import evaluate, write_csv

    c = task.config
    df = evaluate(_world(task), str(c["agent"]), episodes=int(c["episodes"]), seed=int(task.seed or 0),
                  runs=Path(config.runs), batch_size=int(c["batch_size"]), options=dict(c["options"]))
    write_csv(df, task.output)
    o = df["outcome"]
    return {"success_rate": float((o == "success").mean()), "mean_steps": float(df["steps"].mean())}


def step_figures(task: Task, config: Experiment) -> dict[str, Any]:
    c = task.config
    w = _world(task)
    kind = c.get("kind", "variants")
    if kind == "variants":
        from mtrlx.analysis.figures import world_figure

        world_figure(w, list(range(w.n_variants)), task.output)
        return {}
    from mtrlx.analysis import render

    if kind == "bonus":
        from mtrlx.agents.mtrl import MTRLAlphaAgent, load_sampler

        alpha = float(MTRLAlphaAgent.defaults["alpha"] if c.get("alpha") is None else c["alpha"])
        b = render.bonus_map(w, load_sampler(w, Path(config.runs), int(c["seed"]), "alg1"), alpha)
        render.bonus_figure([(w, b)], task.output, alpha=alpha)
        return {"max_bonus": float(b.max())}
    trace = render.run_episode(w, str(c["agent"]), seed=int(c["seed"]), episode=int(c["episode"]),
                               runs=Path(config.runs), options=dict(c.get("options") or {}))
    if kind == "path":
        render.path_figure(trace, task.output)
    elif kind == "gif":
        render.episode_gif(trace, task.output)
    else:
        raise MtrlxError(f"unknown figure kind {kind!r}")
    return dict(trace.summary())


def step_report(task: Task, config: Experiment) -> dict[str, Any]:
    from mtrlx.analysis.report import report

    files = [Path(config.results) / p for p in task.config["files"]]
    r = report(Path(config.results) / "episodes", Path(config.results), files=files,
               provenance_path=Path(config.results) / "provenance.json")
    return {"rows": len(r.summary)}


def step_sweep_table(task: Task, config: Experiment) -> dict[str, Any]:
    from mtrlx.experiments.ablation import write_sweep_table

    df = write_sweep_table([Path(config.results) / p for p in task.config["files"]], task.output)
    return {"rows": len(df)}


def step_ablation(task: Task, config: Experiment) -> dict[str, Any]:
    from mtrlx.experiments.ablation import ablation_figure

    return ablation_figure(task.inputs[0], str(task.config["option"]), dict(task.config["rows"]), task.output)


def step_sweep_report(task: Task, config: Experiment) -> dict[str, Any]:
    from mtrlx.experiments.ablation import write_sweep_report

    c = task.config
    write_sweep_report(task.inputs[0], task.output, name=str(c["name"]), swept=list(c["swept"]),
                       rows=dict(c["rows"]), figures=list(c["figures"]))
    return {}


#: Step name -> function; ``reproduce(steps=...)`` replaces entries (tests inject fast fakes).
STEPS: dict[str, StepFn] = {
    "collect": step_collect, "train-vae": step_train_vae, "train-rbm": step_train_rbm,
    "train-model": step_train_model,
    "evaluate": step_evaluate, "figures": step_figures, "report": step_report,
    "sweep-table": step_sweep_table, "ablation": step_ablation, "sweep-report": step_sweep_report,
}

