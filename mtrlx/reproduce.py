"""The whole experiment in one resumable call: collect → train-vae → train-rbm → evaluate → figures → report.

``reproduce(ReproduceConfig(...))`` plans one chain of steps per (world, seed) and runs the chains
one after another or, with several workers (default: one per CPU core), in parallel processes through joblib. Seeds are
``config.seed + i`` for ``i < config.seeds``; a seed's collect, training and evaluation all use
it, and every agent of a (world, seed) is evaluated on the same episodes (common random numbers).

Resumability: every step writes one output file atomically and then, beside it, a stamp
``<output>.stamp.json`` holding the hash of the step's own config, the identities of its input
steps' stamps and the SHA-256 of its output. A step whose stamp matches (same config, same input
identities, output present and unchanged) is skipped; otherwise it is redone, and since its
identity then changes, so are the steps downstream of it, and only those. An interrupted run keeps
every finished output (a half-done step leaves nothing: its temp file is removed or ignored) and
a rerun picks up at the first unfinished step.

Costs: each step's wall time and peak resident memory (the process's high-water mark, reset at the
start of the step through ``/proc/self/clear_refs`` where Linux allows it, otherwise sampled) go
into ``results/timings.csv`` and the step's stamp; ``benchmarks/reproduce_timing.py`` prints them.

The step functions are looked up in ``STEPS`` (or the ``steps=`` argument), so tests can replace
them with fast fakes; a step function is ``fn(task: Task, config: ReproduceConfig) -> dict | None``
and must write ``task.output`` atomically (the returned dict is stored in the stamp as ``info``).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import resource
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .collect import CollectConfig
from .errors import DataError, MtrlxError
from .io_utils import atomic_write_json, atomic_write_text, file_sha256, provenance

DEFAULT_WORLDS: tuple[str, ...] = ("bw-e", "bw-h")
DEFAULT_AGENTS: tuple[str, ...] = ("random", "oracle", "strl", "mtrl0", "mtrl-alpha", "mtrl-info", "bayes")
#: Agents that plan with the VAE + RBM of their seed (so their evaluation depends on training).
MODEL_AGENTS: frozenset[str] = frozenset({"mtrl0", "mtrl-alpha", "mtrl-info"})
STAMP_SUFFIX = ".stamp.json"
#: Bump to force every step of that kind to be redone after a change of its output format.
STEP_VERSIONS: dict[str, int] = {"collect": 1, "train-vae": 1, "train-rbm": 1, "evaluate": 1, "figures": 1,
                                 "report": 1}


@dataclass
class ReproduceConfig:
    """Everything ``reproduce`` needs; the CLI builds one from its options.

    Attributes:
        worlds: world names (or folders) to run.
        agents: agent names to evaluate; training is skipped when none of them needs the models.
        seeds: number of independent seeds (collect + train + evaluate each), ``seed .. seed+seeds-1``.
        seed: base seed offset.
        episodes: evaluation episodes per (world, agent, seed).
        collect_episodes: random episodes collected per seed; ``None`` uses the collector's default
            (``CollectConfig.episodes``, the same for every world; why it is not the paper's 400 is
            said there).
        vae_epochs: VAE training epochs; ``None`` uses ``VAEConfig``'s default.
        vae: other ``VAEConfig`` fields to override.
        rbm: ``RBMConfig`` fields to override.
        agent_options: per agent, options passed to its constructor (and recorded in its CSV).
        batch_size: evaluation episodes stepped together; ``None`` uses ``mtrlx evaluate``'s default,
            so that both give the same CSV for the same seed (it regroups the agents' random draws).
        workers: parallel processes (joblib, loky backend), one (world, seed) chain at a time each;
            0 means one per CPU core (at most one per chain). 1 runs everything in this process.
        threads: torch threads per process (default 1). The networks are tiny and the batches
            small, so extra threads mostly spin: on the 2-core box, with other jobs running, one
            Jacobian call took 0.71 s with 2 threads and 0.01 s with 1, and 5 VAE epochs 22 s
            against 0.4 s. Parallelism comes from ``workers``; one thread also keeps the trained
            weights independent of the number of workers.
        runs: folder of datasets and checkpoints.
        results: folder of episode CSVs, figures, tables and the report.
        figures: draw the figures.
        quick: marks a smoke run (see ``ReproduceConfig.quick_preset``); recorded in provenance.
        force: kinds of step to redo even when fresh (``"evaluate"``, ...; ``"all"`` for every
            step), e.g. after a change of an agent's code, which the stamps cannot see. Steps
            downstream of a redone one follow only if its output changed.
    """

    worlds: tuple[str, ...] = DEFAULT_WORLDS
    agents: tuple[str, ...] = DEFAULT_AGENTS
    seeds: int = 5
    seed: int = 0
    episodes: int = 500
    collect_episodes: int | None = None
    vae_epochs: int | None = None
    vae: dict[str, Any] = field(default_factory=dict)
    rbm: dict[str, Any] = field(default_factory=dict)
    agent_options: dict[str, dict[str, Any]] = field(default_factory=dict)
    batch_size: int | None = None
    workers: int = 0
    threads: int = 1
    runs: Path = Path("runs")
    results: Path = Path("results")
    figures: bool = True
    quick: bool = False
    force: tuple[str, ...] = ()

    #: What ``--quick`` sets (before any option given explicitly): a smoke run of about a minute.
    QUICK = {"seeds": 1, "episodes": 10, "collect_episodes": 400, "vae_epochs": 30, "rbm": {"epochs": 20}}

    @classmethod
    def quick_preset(cls, **overrides: Any) -> ReproduceConfig:
        kw: dict[str, Any] = {k: (dict(v) if isinstance(v, dict) else v) for k, v in cls.QUICK.items()}
        kw["quick"] = True
        kw.update(overrides)
        return cls(**kw)

    def seed_list(self) -> list[int]:
        return [self.seed + i for i in range(self.seeds)]

    def validate(self) -> None:
        if self.seeds < 1:
            raise MtrlxError(f"--seeds must be >= 1, got {self.seeds}")
        if self.episodes < 1:
            raise MtrlxError(f"--episodes must be >= 1, got {self.episodes}")
        if self.threads < 1:
            raise MtrlxError(f"--threads must be >= 1, got {self.threads}")
        if self.workers < 0:
            raise MtrlxError(f"--workers must be >= 0 (0: one per CPU core), got {self.workers}")
        if self.collect_episodes is not None and self.collect_episodes < 1:
            raise MtrlxError(f"collect episodes must be >= 1, got {self.collect_episodes}")
        if not self.worlds:
            raise MtrlxError("no worlds given")
        if not self.agents:
            raise MtrlxError("no agents given")
        bad = sorted(set(self.force) - set(STEP_VERSIONS) - {"all"})
        if bad:
            raise MtrlxError(f"unknown step {', '.join(bad)} to force (steps: {', '.join(STEP_VERSIONS)}, all)")
        for name, items in (("world", self.worlds), ("agent", self.agents)):
            dup = sorted({x for x in items if list(items).count(x) > 1})
            if dup:
                raise MtrlxError(f"{name} given twice: {', '.join(dup)}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["runs"], d["results"] = str(self.runs), str(self.results)
        d["worlds"], d["agents"], d["force"] = list(self.worlds), list(self.agents), list(self.force)
        return d


@dataclass(frozen=True)
class Task:
    """One step: its kind, where it writes, its own config (hashed) and the outputs it reads."""

    step: str
    world: str
    seed: int | None
    agent: str | None
    output: Path
    config: Mapping[str, Any]
    inputs: tuple[Path, ...] = ()
    #: How the world was named on the command line (a name or a folder); not hashed, so a moved
    #: world folder with the same content does not redo anything.
    source: str = ""

    @property
    def stamp_path(self) -> Path:
        return stamp_path(self.output)

    def label(self) -> str:
        parts = [self.step, self.world]
        if self.seed is not None:
            parts.append(f"seed {self.seed}")
        if self.agent:
            parts.append(self.agent)
        if self.step == "figures":  # several figures can share world, seed and agent
            parts.append(self.output.name)
        return " ".join(parts)


StepFn = Callable[[Task, ReproduceConfig], "dict[str, Any] | None"]
Progress = Callable[[dict[str, Any]], None]


# ----------------------------------------------------------------------------- hashing and stamps


def _hash_json(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()




def stamp_path(output: Path) -> Path:
    return Path(output).with_name(Path(output).name + STAMP_SUFFIX)


def read_stamp(output: Path) -> dict[str, Any] | None:
    """The stamp beside ``output``, or ``None`` when it is missing or unreadable (then the step reruns)."""
    p = stamp_path(output)
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return d if isinstance(d, dict) else None


def _input_identities(task: Task) -> dict[str, str]:
    out = {}
    for p in task.inputs:
        st = read_stamp(p)
        if st is None or "identity" not in st or not Path(p).exists():
            raise DataError(f"{p}: input of step '{task.label()}' is missing or has no stamp")
        out[str(p)] = st["identity"]
    return out


def is_fresh(task: Task) -> bool:
    """Whether ``task``'s output is up to date: same config, same inputs, output unchanged."""
    st = read_stamp(task.output)
    if st is None or not task.output.exists():
        return False
    try:
        inputs = _input_identities(task)
    except DataError:
        return False
    return (
        st.get("config_hash") == _hash_json(task.config)
        and st.get("inputs") == inputs
        and st.get("output_sha256") == file_sha256(task.output)
    )


# ----------------------------------------------------------------------------- measuring


class _PeakRSS:
    """Peak resident set size of this process over a block, in MiB.

    Linux lets a process reset its own high-water mark (``echo 5 > /proc/self/clear_refs``); where
    that fails a thread samples the current RSS every 20 ms instead, and ``ru_maxrss`` is the last resort.
    """

    def __init__(self) -> None:
        self.peak_mb = float("nan")
        self._exact = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._sampled = 0.0

    @staticmethod
    def _status_kb(key: str) -> float | None:
        try:
            with open("/proc/self/status") as f:
                for line in f:
                    if line.startswith(key + ":"):
                        return float(line.split()[1])
        except OSError:
            return None
        return None

    def __enter__(self) -> _PeakRSS:
        try:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")
            self._exact = self._status_kb("VmHWM") is not None
        except OSError:
            self._exact = False
        if not self._exact and self._status_kb("VmRSS") is not None:
            def sample() -> None:
                while not self._stop.wait(0.02):
                    self._sampled = max(self._sampled, self._status_kb("VmRSS") or 0.0)

            self._sampled = self._status_kb("VmRSS") or 0.0
            self._thread = threading.Thread(target=sample, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._exact:
            self.peak_mb = (self._status_kb("VmHWM") or float("nan")) / 1024
        elif self._thread is not None:
            self._stop.set()
            self._thread.join()
            self.peak_mb = max(self._sampled, self._status_kb("VmRSS") or 0.0) / 1024
        else:  # ru_maxrss is KiB on Linux, bytes on macOS; a lifetime peak, not the step's own
            rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
            self.peak_mb = rss / (1024 * 1024 if sys.platform == "darwin" else 1024)


# ----------------------------------------------------------------------------- running one step


def run_task(task: Task, config: ReproduceConfig, steps: Mapping[str, StepFn], progress: Progress | None) -> dict[str, Any]:
    """Run ``task`` unless it is fresh; write its stamp; return its timing record."""
    base = {"step": task.step, "world": task.world, "seed": task.seed, "agent": task.agent or "",
            "output": str(task.output), "pid": os.getpid()}
    if _skippable(task, config):
        st = read_stamp(task.output) or {}
        rec = {**base, "status": "skipped", "seconds": 0.0, "peak_rss_mb": float("nan"),
               "original_seconds": st.get("seconds", float("nan")),
               "original_peak_rss_mb": st.get("peak_rss_mb", float("nan"))}
        if progress:
            progress(rec)
        return rec
    if progress:
        progress({**base, "status": "start"})
    inputs = _input_identities(task)
    # A stale stamp must not survive a half-done rerun: removed first, written last.
    with contextlib.suppress(FileNotFoundError):
        task.stamp_path.unlink()
    fn = steps[task.step]
    t0 = time.perf_counter()
    with _PeakRSS() as mem:
        info = fn(task, config)
    seconds = time.perf_counter() - t0
    if not task.output.exists():
        raise MtrlxError(f"{task.output}: step '{task.label()}' finished without writing its output")
    config_hash = _hash_json(task.config)
    out_sha = file_sha256(task.output)
    stamp = {
        "step": task.step, "world": task.world, "seed": task.seed, "agent": task.agent,
        "output": task.output.name, "config": task.config, "config_hash": config_hash, "inputs": inputs,
        "output_sha256": out_sha, "identity": _hash_json([config_hash, inputs, out_sha]),
        "seconds": round(seconds, 3), "peak_rss_mb": round(mem.peak_mb, 1), "info": info or {},
        "provenance": provenance(),
    }
    atomic_write_json(task.stamp_path, stamp)
    rec = {**base, "status": "done", "seconds": seconds, "peak_rss_mb": mem.peak_mb,
           "original_seconds": seconds, "original_peak_rss_mb": mem.peak_mb}
    if progress:
        progress(rec)
    return rec


def _set_threads(n: int | None) -> None:
    # Imports torch if needed: set before any step builds a network, or it keeps its default.
    if n is None:
        return
    try:
        import torch

        torch.set_num_threads(max(1, n))
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


@contextlib.contextmanager
def _threads(n: int) -> Iterator[None]:
    """Torch threads set to ``n`` for a block run in this process, the caller's count restored after."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(max(1, n))
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _run_chain(
    chain: Sequence[Task], config: ReproduceConfig, steps: Mapping[str, StepFn], progress: Progress | None,
    threads: int | None,
) -> list[dict[str, Any]]:
    _set_threads(threads)
    return [run_task(t, config, steps, progress) for t in chain]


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
        from .registry import agents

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
        from .models.vae import VAEConfig

        vae = VAEConfig.from_dict({**VAEConfig().to_dict(), **vae}).to_dict()
    except ImportError:  # models not built yet: hash the overrides alone
        pass
    try:
        from .models.rbm import RBMConfig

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
    from .registry import get_world

    config.validate()
    runs, results = Path(config.runs), Path(config.results)
    vae_cfg, rbm_cfg = _model_configs(config)
    if config.batch_size is None:
        from .evaluate import DEFAULT_BATCH_SIZE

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


# ----------------------------------------------------------------------------- the real steps


def _world(task: Task) -> Any:
    from .registry import get_world

    return get_world(task.source or task.world)


def step_collect(task: Task, config: ReproduceConfig) -> dict[str, Any]:
    from .collect import collect, save_dataset

    ds = collect(_world(task), int(task.config["episodes"]), int(task.seed or 0))
    save_dataset(ds, task.output)
    return {"episodes": len(ds), "mean_length": float(ds.lengths.mean())}


def step_train_vae(task: Task, config: ReproduceConfig) -> dict[str, Any]:
    from .models.train import train_vae_for
    from .models.vae import VAEConfig

    _, hist, out = train_vae_for(Path(config.runs), _world(task), int(task.seed or 0),
                                 VAEConfig.from_dict(dict(task.config["vae"])))
    _same_path(out, task)
    return {"train_seconds": hist.get("seconds"), "final_loss": (hist.get("loss") or [None])[-1]}


def step_train_rbm(task: Task, config: ReproduceConfig) -> dict[str, Any]:
    from .models.rbm import RBMConfig
    from .models.train import train_rbm_for

    _, hist, out = train_rbm_for(Path(config.runs), _world(task), int(task.seed or 0),
                                 RBMConfig.from_dict(dict(task.config["rbm"])))
    _same_path(out, task)
    return {"train_seconds": hist.get("seconds"), "calibration": hist.get("calibration")}


def _same_path(out: Path, task: Task) -> None:
    # The trainers name their own files; the plan must agree or the stamps would watch the wrong file.
    if Path(out).resolve() != task.output.resolve():
        raise MtrlxError(f"{out}: trainer wrote a different file than planned ({task.output})")


def step_evaluate(task: Task, config: ReproduceConfig) -> dict[str, Any]:
    from .evaluate import evaluate, write_csv

    c = task.config
    df = evaluate(_world(task), str(task.agent), episodes=int(c["episodes"]), seed=int(task.seed or 0),
                  runs=Path(config.runs), batch_size=int(c["batch_size"]), options=dict(c["options"]))
    write_csv(df, task.output)
    o = df["outcome"]
    return {"success_rate": float((o == "success").mean()), "mean_steps": float(df["steps"].mean())}


def step_figures(task: Task, config: ReproduceConfig) -> dict[str, Any]:
    c = task.config
    w = _world(task)
    kind = c.get("kind", "variants")
    if kind == "variants":
        from .figures import world_figure

        world_figure(w, list(range(w.n_variants)), task.output)
        return {}
    from . import render

    if kind == "bonus":
        from .agents.mtrl import MTRLAlphaAgent, load_sampler

        alpha = float(MTRLAlphaAgent.defaults["alpha"] if c.get("alpha") is None else c["alpha"])
        b = render.bonus_map(w, load_sampler(w, Path(config.runs), int(c["seed"]), "model"), alpha)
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


def step_report(task: Task, config: ReproduceConfig) -> dict[str, Any]:
    from .report import report

    files = [Path(p) for p in task.config["files"]]
    r = report(Path(config.results) / "episodes", Path(config.results), files=files,
               provenance_path=Path(config.results) / "provenance.json")
    return {"rows": len(r.summary)}


#: Step name -> function; ``reproduce(steps=...)`` replaces entries (tests inject fast fakes).
STEPS: dict[str, StepFn] = {
    "collect": step_collect, "train-vae": step_train_vae, "train-rbm": step_train_rbm,
    "evaluate": step_evaluate, "figures": step_figures, "report": step_report,
}


# ----------------------------------------------------------------------------- progress


class RichProgress:
    """Prints one line per finished step (name, world, seed, agent, done/skipped, seconds, memory)
    under a bar counting all steps. Used as a context manager; ``__call__`` takes step events."""

    def __init__(self, total: int, console: Any = None) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.console = console or Console(stderr=True)
        self.bar = Progress(TextColumn("[bold]reproduce"), BarColumn(), MofNCompleteColumn(),
                            TextColumn("{task.fields[now]}"), TimeElapsedColumn(), console=self.console)
        self.task = self.bar.add_task("reproduce", total=total, now="")
        self._lock = threading.Lock()

    def __enter__(self) -> RichProgress:
        self.bar.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.bar.__exit__(*exc)

    def __call__(self, ev: dict[str, Any]) -> None:
        with self._lock:
            seed = "" if ev.get("seed") is None else f"seed {ev['seed']}"
            who = Path(ev["output"]).name if ev["step"] == "figures" else ev.get("agent") or ""
            what = f"{ev['step']:<9} {ev['world']:<6} {seed:<7} {who:<10}"
            if ev["status"] == "start":
                self.bar.update(self.task, now=what.strip())
                return
            style = "green" if ev["status"] == "done" else "dim"
            mem = "" if ev.get("peak_rss_mb") != ev.get("peak_rss_mb") else f"  {ev['peak_rss_mb']:.0f} MiB"
            self.bar.console.print(f"[{style}]{what} {ev['status']:<7} {ev['seconds']:7.1f} s{mem}[/]",
                                   highlight=False)
            self.bar.advance(self.task)


# ----------------------------------------------------------------------------- the entry point


TIMING_COLUMNS = ("step", "world", "seed", "agent", "status", "seconds", "peak_rss_mb", "original_seconds",
                  "original_peak_rss_mb", "pid", "output")


def write_timings(path: Path, records: Sequence[dict[str, Any]]) -> None:
    """``timings.csv``: one row per step of this run (``original_*`` = the cost when it was done,
    also for skipped steps, from their stamps) and a final ``total`` row."""
    import csv
    import io

    buf = io.StringIO()
    wr = csv.DictWriter(buf, fieldnames=list(TIMING_COLUMNS), lineterminator="\n", extrasaction="ignore")
    wr.writeheader()
    for r in records:
        row = dict(r)
        for k in ("seconds", "peak_rss_mb", "original_seconds", "original_peak_rss_mb"):
            v = row.get(k)
            row[k] = "" if v is None or v != v else f"{float(v):.3f}"
        row["seed"] = "" if row.get("seed") is None else row["seed"]
        wr.writerow(row)
    atomic_write_text(path, buf.getvalue())


@contextlib.contextmanager
def _progress_context(progress: Progress | str | None, total: int) -> Iterator[Progress | None]:
    if progress == "rich":
        with RichProgress(total) as p:
            yield p
    elif progress is None or callable(progress):
        yield progress  # type: ignore[misc]
    else:
        raise MtrlxError(f"progress must be 'rich', None or a callable, got {progress!r}")


def write_provenance(config: ReproduceConfig, chains: Sequence[Sequence[Task]]) -> Path:
    """``results/provenance.json``: the config, seeds, world digests, software, and the commits that
    produced the outputs (steps skipped in this run were made earlier, maybe by other code)."""
    made_by: dict[str, set[str]] = {}
    for chain in chains:
        for t in chain:
            st = read_stamp(t.output) or {}
            commit = str((st.get("provenance") or {}).get("git_commit", "unknown"))
            made_by.setdefault(t.step, set()).add(commit)
    worlds = {}
    for chain in chains:
        for t in chain:
            if "world_digest" in t.config:
                worlds[t.world] = t.config["world_digest"]
    prov = {
        "config": config.to_dict(), "seeds": config.seed_list(), "world_digests": worlds,
        "software": provenance(), "outputs_made_by_commit": {k: sorted(v) for k, v in sorted(made_by.items())},
        "step_configs": _step_configs(chains),
    }
    path = Path(config.results) / "provenance.json"
    # Rewritten only when its content changes, so an unchanged rerun leaves the report's input as it was.
    text = json.dumps(prov, indent=2, sort_keys=True, default=str) + "\n"
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        atomic_write_text(path, text)
    _stamp_static(path)
    return path


def _step_configs(chains: Sequence[Sequence[Task]]) -> dict[str, Any]:
    """One config per kind of step (seed and agent removed), to show which settings made the numbers."""
    out: dict[str, Any] = {}
    for chain in chains:
        for t in chain:
            c = {k: v for k, v in t.config.items() if k not in ("seed", "world_digest")}
            key = t.step if t.step != "evaluate" else f"evaluate {t.agent}"
            key = f"{key} ({t.world})"
            out.setdefault(key, c)
    return out


def _stamp_static(path: Path) -> None:
    """A stamp for a file written outside the step machinery (its identity is its content hash)."""
    sha = file_sha256(path)
    st = read_stamp(path)
    if st is None or st.get("output_sha256") != sha:
        atomic_write_json(stamp_path(path), {"output": path.name, "output_sha256": sha, "identity": sha,
                                             "config_hash": "", "inputs": {}})


def reproduce(
    config: ReproduceConfig, progress: Progress | str | None = "rich", *, steps: Mapping[str, StepFn] | None = None,
) -> list[dict[str, Any]]:
    """Run (or resume) the whole experiment of ``config``; return the timing records of this run.

    ``progress`` is ``"rich"`` (a bar and one line per step on stderr), ``None`` (silent) or a
    callable receiving step events (dicts with ``step, world, seed, agent, status`` and, once
    finished, ``seconds``, ``peak_rss_mb``). ``steps`` overrides entries of ``STEPS``.
    Writes ``results/timings.csv`` (also when interrupted: the finished steps are in it) and
    ``results/provenance.json``.
    """
    table: dict[str, StepFn] = {**STEPS, **(steps or {})}
    chains, finals = plan(config)
    results = Path(config.results)
    results.mkdir(parents=True, exist_ok=True)
    records: list[dict[str, Any]] = []
    total = sum(len(c) for c in chains) + len(finals)
    t0 = time.perf_counter()
    try:
        with _progress_context(progress, total) as prog:
            # Chains with nothing to do are skipped here, so a finished run resumes without subprocesses.
            todo = [c for c in chains if not all(_skippable(t, config) for t in c)]
            with _threads(config.threads):
                for chain in chains:
                    if chain not in todo:
                        records.extend(run_task(t, config, table, prog) for t in chain)
            workers = n_workers(config, len(todo))
            if workers <= 1:
                with _threads(config.threads):
                    for chain in todo:
                        for t in chain:
                            records.append(run_task(t, config, table, prog))
            else:
                _run_parallel(todo, config, table, prog, workers, records)
            write_provenance(config, chains)
            with _threads(config.threads):
                for t in finals:
                    records.append(run_task(t, config, table, prog))
    finally:
        wall = time.perf_counter() - t0
        peak = max([r["peak_rss_mb"] for r in records if r.get("peak_rss_mb") == r.get("peak_rss_mb")]
                   + [resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024])
        total_rec = {"step": "total", "world": "", "seed": None, "agent": "", "status":
                     "done" if len(records) == total else f"interrupted ({len(records)}/{total} steps)",
                     "seconds": wall, "peak_rss_mb": peak,
                     "original_seconds": sum(r.get("original_seconds") or 0.0 for r in records),
                     "original_peak_rss_mb": float("nan"), "pid": os.getpid(), "output": ""}
        write_timings(results / "timings.csv", records + [total_rec])
    return records


def _skippable(task: Task, config: ReproduceConfig) -> bool:
    return not (task.step in config.force or "all" in config.force) and is_fresh(task)


def n_workers(config: ReproduceConfig, n_chains: int) -> int:
    """Processes to use: ``config.workers`` (0: the CPU cores), never more than there are chains."""
    w = config.workers or (os.cpu_count() or 1)
    return max(1, min(w, n_chains))


def _run_parallel(
    chains: Sequence[Sequence[Task]], config: ReproduceConfig, table: Mapping[str, StepFn], prog: Progress | None,
    workers: int, records: list[dict[str, Any]],
) -> None:
    """Chains in ``workers`` joblib (loky) processes; every finished step's record is appended to
    ``records`` as it happens (so an interrupted run still times what it finished)."""
    import multiprocessing
    import queue as queue_mod

    from joblib import Parallel, delayed

    threads = config.threads

    # The workers' step events come back through a manager queue: the parent shows them as they
    # happen and keeps every finished step's record, also of a chain that is interrupted midway.
    with multiprocessing.Manager() as mgr:
        queue = mgr.Queue()
        stop = threading.Event()

        def drain() -> None:
            while True:
                try:
                    ev = queue.get(timeout=0.1)
                except queue_mod.Empty:
                    if stop.is_set():
                        return
                    continue
                except (OSError, EOFError):  # the manager went away (e.g. Ctrl-C reached it too)
                    return
                if ev.get("status") != "start":
                    records.append(ev)
                if prog is not None:
                    prog(ev)

        th = threading.Thread(target=drain, daemon=True)
        th.start()
        try:
            # Unordered: results are consumed as chains end (joblib >= 1.4; older: in order).
            try:
                par = Parallel(n_jobs=workers, backend="loky", return_as="generator_unordered")
            except ValueError:  # pragma: no cover - joblib 1.3
                par = Parallel(n_jobs=workers, backend="loky", return_as="generator")
            for _ in par(delayed(_run_chain)(c, config, table, queue.put, threads) for c in chains):
                pass
        finally:
            stop.set()
            th.join()


__all__ = [
    "DEFAULT_AGENTS", "DEFAULT_WORLDS", "MODEL_AGENTS", "STEPS", "ReproduceConfig",
    "RichProgress", "Task", "is_fresh", "plan", "read_stamp", "reproduce", "run_task",
    "stamp_path", "write_timings",
]
