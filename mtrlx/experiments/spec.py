"""Experiment files: TOML in, a checked ``Experiment`` out (worlds, agents, seeds, episodes, models, folders).

An experiment file (read with the standard library's ``tomllib``) holds::

    extends = "reproduce.toml"        # optional: start from another file (relative to this one)
    worlds = ["bw-e", "bw-h"]         # names or folders
    seeds = 5                         # seeds seed .. seed + seeds - 1
    seed = 0
    episodes = 500                    # evaluation episodes per (world, agent, seed)
    epsilon = 0.1                     # optional: for every agent that has an epsilon option
    agents = ["strl", "mtrl0", "mtrl0 [posterior=likelihood]",
              {name = "mtrl-alpha", vary = {alpha = [0.01, 0.03, 0.1]}}]
    runs = "runs"                     # datasets and models
    results = "results"               # episode CSVs, figures, tables
    [collect]  episodes = 2000        # random episodes collected per seed
               directed = "auto"      # the directed round where the data are thin (auto | off | always)
    [vae]      epochs = 40            # any VAEConfig field
    [rbm]      epochs = 60            # any RBMConfig field

An agent entry is a spec string (``NAME`` or ``NAME [KEY=VALUE,...]``) or a table with ``name``
(a spec string), ``options`` (fixed options), ``vary`` (option -> values, one option at a time, the
others fixed) and ``grid`` (option -> values, every combination). ``--set KEY=VALUE`` overrides a
key (dotted for tables: ``vae.epochs=5``; lists as ``a,b`` or TOML ``["a", "b"]``). Everything is
checked before any work: one line naming the file and the key, exit 2.
"""

from __future__ import annotations

import copy
import itertools
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from mtrlx.errors import MtrlxError
from mtrlx.experiments.agents import AgentSpec, resolve, split_specs
from mtrlx.experiments.files import EXPERIMENTS_DIR, find_experiment, read_toml

DEFAULT_WORLDS: tuple[str, ...] = ("bw-e", "bw-h")
#: The default reproduction's rows (issue 8): the paper's three as written, the same two with the
#: likelihood posterior, the project's agent and the references. ``experiments/reproduce.toml``
#: lists the same rows; this tuple is the Python API's default.
DEFAULT_AGENTS: tuple[str, ...] = (
    "strl", "mtrl0", "mtrl-alpha", "mtrl0 [posterior=likelihood]", "mtrl-alpha [posterior=likelihood]",
    "mtrl-info", "mtrl-bayes", "bayes", "oracle", "random",
)
#: Agents that plan with the VAE + RBM of their seed (so their evaluation depends on training).
MODEL_AGENTS: frozenset[str] = frozenset({"mtrl0", "mtrl-alpha", "mtrl-info", "mtrl-bayes"})
EXECUTORS = ("local", "dask")
#: Bump to force every step of that kind to be redone after a change of its output format.
STEP_VERSIONS: dict[str, int] = {"collect": 1, "train-vae": 1, "train-rbm": 1, "train-model": 1, "evaluate": 1, "figures": 1,
                                 "report": 1, "sweep-table": 1, "ablation": 1, "sweep-report": 1}
#: Committed experiment files live here (``mtrlx reproduce`` runs ``reproduce.toml``).
_TOP_KEYS = {
    "name", "description", "extends", "worlds", "seeds", "seed", "episodes", "epsilon", "agents", "batch_size",
    "runs", "results", "figures", "threads", "workers", "quick", "executor", "scheduler", "collect", "vae", "rbm",
}
#: Fields of ``Experiment`` that change how a run goes, never what it computes.
_RUN_ONLY = frozenset({"workers", "executor", "scheduler", "fresh", "force"})
_AGENT_KEYS = {"name", "options", "vary", "grid"}
_LIST_KEYS = {"worlds", "agents"}
_INT_RANGES = {"seeds": (1, 10_000), "seed": (0, 2**31 - 1), "episodes": (1, 10_000_000), "batch_size": (1, 1_000_000),
               "threads": (1, 1024), "workers": (0, 4096)}


@dataclass
class Experiment:
    """A checked experiment (``load_experiment`` builds one from a file; tests build them directly).

    ``agents`` are agent specs (strings are parsed by ``check``). ``collect_episodes`` ``None``
    is the collector's default; ``vae`` / ``rbm`` override the trainers' configs. ``workers`` 0 is
    one per CPU core; ``threads`` is torch threads per process (1: at this network size more
    threads only spin, and one keeps the weights independent of the number of workers). ``force``
    names kinds of step to redo although fresh (``all`` for every one); ``fresh`` redoes outputs
    that git tracks (committed results are not reused). ``executor`` ``dask`` needs ``scheduler``.
    """

    worlds: tuple[str, ...] = DEFAULT_WORLDS
    agents: tuple[Any, ...] = DEFAULT_AGENTS
    seeds: int = 5
    seed: int = 0
    episodes: int = 500
    collect_episodes: int | None = None
    collect_directed: str = "auto"
    vae: dict[str, Any] = field(default_factory=dict)
    rbm: dict[str, Any] = field(default_factory=dict)
    batch_size: int | None = None
    workers: int = 0
    threads: int = 1
    runs: Path = Path("runs")
    results: Path = Path("results")
    figures: bool = True
    quick: bool = False
    force: tuple[str, ...] = ()
    fresh: bool = False
    executor: str = "local"
    scheduler: str | None = None
    name: str = "experiment"
    source: str = ""

    @classmethod
    def quick_preset(cls, **overrides: Any) -> Experiment:
        """The committed ``experiments/quick.toml`` (a smoke run of about a minute), then ``overrides``."""
        return replace(load_experiment("quick"), **overrides)

    def seed_list(self) -> list[int]:
        return [self.seed + i for i in range(self.seeds)]

    @property
    def specs(self) -> tuple[AgentSpec, ...]:
        return tuple(a if isinstance(a, AgentSpec) else AgentSpec.parse(str(a)) for a in self.agents)

    def validate(self) -> None:
        """Check every value (``MtrlxError`` naming the source and key); resolve the agent specs."""
        where = f"{self.source}: " if self.source else ""
        for key, (lo, hi) in _INT_RANGES.items():
            v = getattr(self, key)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise MtrlxError(f"{where}{key}: must be an integer in [{lo}, {hi}], got {v!r}")
        if self.collect_episodes is not None and (
                isinstance(self.collect_episodes, bool) or not isinstance(self.collect_episodes, int)
                or not 1 <= self.collect_episodes <= 10_000_000):
            raise MtrlxError(f"{where}collect.episodes: must be an integer >= 1, got {self.collect_episodes!r}")
        from mtrlx.models.directed import DIRECTED_MODES

        if self.collect_directed not in DIRECTED_MODES:
            raise MtrlxError(f"{where}collect.directed: must be one of {', '.join(DIRECTED_MODES)}, "
                             f"got {self.collect_directed!r}")
        if not self.worlds:
            raise MtrlxError(f"{where}worlds: no worlds given")
        if not self.agents:
            raise MtrlxError(f"{where}agents: no agents given")
        bad = sorted(set(self.force) - set(STEP_VERSIONS) - {"all"})
        if bad:
            raise MtrlxError(f"unknown step {', '.join(bad)} to force (steps: {', '.join(STEP_VERSIONS)}, all)")
        if self.executor not in EXECUTORS:
            raise MtrlxError(f"{where}executor: must be one of {', '.join(EXECUTORS)}, got {self.executor!r}")
        if self.executor == "dask" and not self.scheduler:
            raise MtrlxError(f"{where}executor dask needs a scheduler address (--scheduler tcp://HOST:PORT)")
        dup = sorted({x for x in self.worlds if list(self.worlds).count(x) > 1})
        if dup:
            raise MtrlxError(f"{where}worlds: world given twice: {', '.join(dup)}")
        _check_model_config(self.vae, self.rbm, where)
        from mtrlx.registry import get_world

        for i, w in enumerate(self.worlds):
            try:
                get_world(w)
            except MtrlxError as e:
                raise MtrlxError(f"{where}worlds[{i}]: {e}") from None
        specs: list[AgentSpec] = []
        for i, spec in enumerate(self.specs):
            try:
                r = resolve(spec)
            except MtrlxError as e:
                raise MtrlxError(f"{where}agents[{i}] ({spec.display}): {e}") from None
            if any(r.identity() == s.identity() for s in specs) and not r.swept:
                raise MtrlxError(f"{where}agents[{i}]: agent given twice: {r.display}")
            specs.append(r)
        self.agents = tuple(_merge_duplicates(specs))

    def to_dict(self) -> dict[str, Any]:
        """The settings that decide the results (not how or where they ran: workers, executor, ...)."""
        d: dict[str, Any] = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in _RUN_ONLY}
        d["runs"], d["results"] = str(self.runs), str(self.results)
        d["worlds"] = list(self.worlds)
        d["agents"] = [s.display for s in self.specs]
        return d


#: The old name (``mtrlx.experiments.reproduce.ReproduceConfig``).
ReproduceConfig = Experiment


def _merge_duplicates(specs: Sequence[AgentSpec]) -> list[AgentSpec]:
    """Rows that resolve to the same run (a swept value equal to the default) become one, keeping
    the union of what they sweep."""
    out: dict[Any, AgentSpec] = {}
    for s in specs:
        key = s.identity()
        if key in out:
            prev = out[key]
            out[key] = AgentSpec(s.name, s.options, tuple(dict.fromkeys(prev.swept + s.swept)))
        else:
            out[key] = s
    return list(out.values())


def _check_model_config(vae: Mapping[str, Any], rbm: Mapping[str, Any], where: str) -> None:
    from mtrlx.models.rbm import RBMConfig
    from mtrlx.models.vae import VAEConfig

    for key, cls, given in (("vae", VAEConfig, vae), ("rbm", RBMConfig, rbm)):
        try:
            cfg = cls.from_dict({**cls().to_dict(), **dict(given)})  # type: ignore[attr-defined]
            if hasattr(cfg, "validate"):
                cfg.validate()
        except MtrlxError as e:
            raise MtrlxError(f"{where}{key}: {e}") from None
        except (TypeError, ValueError) as e:
            raise MtrlxError(f"{where}{key}: bad value ({e})") from None
        for k, v in given.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool) and (not math.isfinite(v) or v < 0):
                raise MtrlxError(f"{where}{key}.{k}: must be a finite number >= 0, got {v!r}")
        if int(dict(given).get("epochs", 1)) < 1:
            raise MtrlxError(f"{where}{key}.epochs: must be >= 1, got {given['epochs']!r}")



def apply_sets(data: dict[str, Any], sets: Sequence[str] = (), values: Mapping[str, Any] | None = None,
               ) -> dict[str, Any]:
    """``--set KEY=VALUE`` overrides (dotted keys reach into tables; a value is read as TOML, else
    as a plain string), then ``values`` (key -> value already typed, e.g. from CLI options)."""
    try:
        import tomllib
    except ImportError:  # pragma: no cover
        import tomli as tomllib  # type: ignore[no-redef]

    pairs: list[tuple[str, Any]] = []
    for item in sets:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise MtrlxError(f"--set expects KEY=VALUE, got {item!r}")
        try:
            value: Any = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        pairs.append((key.strip(), value))
    pairs.extend((values or {}).items())
    out = copy.deepcopy(data)
    for key, value in pairs:
        parts = key.split(".")
        if parts[0] in _LIST_KEYS and isinstance(value, (str, tuple)):
            value = split_specs(value) if parts[0] == "agents" and isinstance(value, str) else (
                list(value) if isinstance(value, tuple) else [v.strip() for v in value.split(",") if v.strip()])
        node = out
        for p in parts[:-1]:
            if not isinstance(node.setdefault(p, {}), dict):
                raise MtrlxError(f"--set {key}: {p} is not a table")
            node = node[p]
        node[parts[-1]] = value
    return out


def from_dict(data: Mapping[str, Any], source: str = "") -> Experiment:
    """An ``Experiment`` from a file's table (checked: unknown keys, types, values)."""
    where = f"{source}: " if source else ""
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise MtrlxError(f"{where}{unknown[0]}: unknown key (known: {', '.join(sorted(_TOP_KEYS))})")
    kw: dict[str, Any] = {"source": source}
    for key in ("seeds", "seed", "episodes", "batch_size", "threads", "workers"):
        if key in data:
            kw[key] = data[key]
    for key in ("figures", "quick"):
        if key in data:
            if not isinstance(data[key], bool):
                raise MtrlxError(f"{where}{key}: must be true or false, got {data[key]!r}")
            kw[key] = data[key]
    for key in ("runs", "results", "executor", "scheduler", "name"):
        if key in data:
            if not isinstance(data[key], str) or not data[key]:
                raise MtrlxError(f"{where}{key}: must be a non-empty string, got {data[key]!r}")
            kw[key] = Path(data[key]) if key in ("runs", "results") else data[key]
    if "worlds" in data:
        w = data["worlds"]
        if not isinstance(w, list) or not all(isinstance(x, str) for x in w):
            raise MtrlxError(f"{where}worlds: must be a list of world names or folders, got {w!r}")
        kw["worlds"] = tuple(w)
    for key in ("collect", "vae", "rbm"):
        if key in data and not isinstance(data[key], dict):
            raise MtrlxError(f"{where}{key}: must be a table, got {data[key]!r}")
    collect = dict(data.get("collect", {}))
    extra = sorted(set(collect) - {"episodes", "directed"})
    if extra:
        raise MtrlxError(f"{where}collect.{extra[0]}: unknown key (known: episodes, directed)")
    if "episodes" in collect:
        kw["collect_episodes"] = collect["episodes"]
    if "directed" in collect:
        kw["collect_directed"] = collect["directed"]
    kw["vae"], kw["rbm"] = dict(data.get("vae", {})), dict(data.get("rbm", {}))
    eps = data.get("epsilon")
    if eps is not None and (isinstance(eps, bool) or not isinstance(eps, (int, float)) or not 0 <= eps <= 1):
        raise MtrlxError(f"{where}epsilon: must be a number in [0, 1], got {eps!r}")
    if "agents" in data:
        kw["agents"] = tuple(expand_agents(data["agents"], where, None if eps is None else float(eps)))
    elif eps is not None:
        kw["agents"] = tuple(AgentSpec.make(s.name, {"epsilon": float(eps), **s.opts})
                             for s in expand_agents(list(DEFAULT_AGENTS), where, None))
    return Experiment(**kw)


def expand_agents(entries: Any, where: str = "", epsilon: float | None = None) -> list[AgentSpec]:
    """The rows of an ``agents`` list: each entry's fixed options, then its ``vary`` / ``grid`` cells."""
    if not isinstance(entries, list):
        raise MtrlxError(f"{where}agents: must be a list, got {entries!r}")
    out: list[AgentSpec] = []
    for i, e in enumerate(entries):
        at = f"{where}agents[{i}]"
        if isinstance(e, str):
            e = {"name": e}
        if not isinstance(e, dict):
            raise MtrlxError(f"{at}: must be a spec string or a table, got {e!r}")
        unknown = sorted(set(e) - _AGENT_KEYS)
        if unknown:
            raise MtrlxError(f"{at}.{unknown[0]}: unknown key (known: {', '.join(sorted(_AGENT_KEYS))})")
        if not isinstance(e.get("name"), str):
            raise MtrlxError(f"{at}.name: an agent spec string is required")
        try:
            base = AgentSpec.parse(e["name"])
        except MtrlxError as err:
            raise MtrlxError(f"{at}.name: {err}") from None
        fixed = base.opts
        if "epsilon" in _agent_defaults(base.name, at) and epsilon is not None:
            fixed.setdefault("epsilon", epsilon)
        for key in ("options", "vary", "grid"):
            if key in e and not isinstance(e[key], dict):
                raise MtrlxError(f"{at}.{key}: must be a table, got {e[key]!r}")
        fixed.update(e.get("options", {}))
        axes: dict[str, list[Any]] = {}
        for key in ("vary", "grid"):
            for k, vals in e.get(key, {}).items():
                if not isinstance(vals, list) or not vals:
                    raise MtrlxError(f"{at}.{key}.{k}: must be a non-empty list of values, got {vals!r}")
                if k in axes or k in e.get("options", {}):
                    raise MtrlxError(f"{at}.{key}.{k}: option given twice")
                axes[k] = vals
        vary, grid = dict(e.get("vary", {})), dict(e.get("grid", {}))
        combos = [dict(zip(grid, vs, strict=True)) for vs in itertools.product(*grid.values())] if grid else [{}]
        for combo in combos:
            cells = [({**combo, k: v}, (*grid, k)) for k, vals in vary.items() for v in vals] if vary \
                else [(combo, tuple(grid))]
            for opts, swept in cells:
                out.append(AgentSpec.make(base.name, {**fixed, **opts}, swept))
    return out


def _agent_defaults(name: str, at: str) -> dict[str, Any]:
    from mtrlx.experiments.agents import agent_class

    try:
        d = getattr(agent_class(name), "defaults", None)
    except MtrlxError as e:
        raise MtrlxError(f"{at}: {e}") from None
    return d if isinstance(d, dict) else {}


def load_experiment(name: str | os.PathLike[str] = "reproduce", sets: Sequence[str] = (),
                    values: Mapping[str, Any] | None = None, **overrides: Any) -> Experiment:
    """Read an experiment file, apply ``--set`` items and ``values`` (file keys), then keyword
    ``overrides`` (``Experiment`` fields), and check it all."""
    path = find_experiment(name)
    data = read_toml(path)
    if sets or values:
        data = apply_sets(data, sets, values)
    try:  # errors and provenance name the file as the user would type it
        source = Path(path).resolve().relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        source = str(path)
    exp = from_dict(data, source)
    if "name" not in data:
        exp.name = path.stem
    if overrides:
        exp = replace(exp, **overrides)
    exp.validate()
    return exp


__all__ = [
    "STEP_VERSIONS",
    "DEFAULT_AGENTS", "DEFAULT_WORLDS", "EXPERIMENTS_DIR", "Experiment", "MODEL_AGENTS", "ReproduceConfig",
    "apply_sets", "expand_agents", "find_experiment", "from_dict", "load_experiment", "read_toml",
]
