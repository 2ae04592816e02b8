"""One registry per kind (worlds, agents, models), with entry-point plugins looked up lazily.

A plugin package declares, in its ``pyproject.toml``::

    [project.entry-points."mtrlx.worlds"]
    my-maze = "my_pkg:maze_folder"        # a function returning a folder path (or a World)

    [project.entry-points."mtrlx.agents"]
    my-agent = "my_pkg.agents:MyAgent"   # a class or factory: MyAgent(world, **options)

    [project.entry-points."mtrlx.models"]
    my-model = "my_pkg.models:PLUGIN"    # a mtrlx.models.plugin.ModelPlugin (or a factory of one)

or a single ``mtrlx.plugins`` entry point whose target is a function ``register(registries)`` that
calls ``registries.worlds.add(...)`` and friends. Entry points are only loaded when a name is not
found among the built-ins, or when a listing is asked for. A plugin that fails to load is recorded
(:func:`plugin_errors`): listings show it in a row of its own beside the others, and asking for a
name it would have provided is one line naming the plugin and its entry point.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from importlib import metadata
from pathlib import Path
from typing import Any, Generic, TypeVar

from mtrlx.errors import RegistryError, WorldError

T = TypeVar("T")


class Registry(Generic[T]):
    """Name -> object (usually a factory). Unknown names are answered with the known ones."""

    def __init__(self, kind: str, group: str) -> None:
        self.kind = kind
        self.group = group
        self._items: dict[str, T] = {}
        self._lazy: dict[str, str] = {}  # name -> "module:attr", imported on first use
        self._plugins_loaded = False

    def add(self, name: str, obj: T | None = None) -> Any:
        """Register ``obj`` under ``name``; usable as a decorator when ``obj`` is omitted."""
        if obj is None:

            def deco(o: T) -> T:
                self._items[name] = o
                return o

            return deco
        self._items[name] = obj
        return obj

    def add_lazy(self, name: str, target: str) -> None:
        """Register ``"package.module:attr"`` to be imported only when ``name`` is used."""
        self._lazy[name] = target

    def _load_plugins(self) -> None:
        if self._plugins_loaded:
            return
        self._plugins_loaded = True
        for ep in _entry_points(self.group):
            if ep.name not in self._items and ep.name not in self._lazy:
                self._lazy[ep.name] = ep.value
        _load_plugin_hooks()

    def _resolve(self, name: str) -> T | None:
        if name in self._items:
            return self._items[name]
        if name in self._lazy:
            import importlib

            target = self._lazy[name]
            mod, _, attr = target.partition(":")
            try:
                obj: Any = importlib.import_module(mod.strip())
                for part in attr.strip().split(".") if attr.strip() else []:
                    obj = getattr(obj, part)
            except (ImportError, AttributeError) as e:
                # A broken plugin (or a missing optional dependency) is the user's to fix: one line.
                raise RegistryError(f"{self.kind} {name!r}: cannot load {target} (entry point {self.group}; "
                                    f"{type(e).__name__}: {e})") from None
            self._items[name] = obj
            return obj
        return None

    def get(self, name: str) -> T:
        obj = self._resolve(name)
        if obj is None:
            self._load_plugins()
            obj = self._resolve(name)
        if obj is None:
            known = ", ".join(self.names()) or "none"
            broken = "".join(f"; {e}" for e in _plugin_errors.values())
            raise RegistryError(f"unknown {self.kind} {name!r} (known: {known}){broken}")
        return obj

    def target(self, name: str) -> str:
        """Where ``name`` comes from: its entry point ``group: name = module:attr``, or "built-in"."""
        if name in self._lazy:
            return f"entry point {self.group}: {name} = {self._lazy[name]}"
        return "built-in"

    def names(self) -> list[str]:
        self._load_plugins()
        return sorted(set(self._items) | set(self._lazy))

    def __contains__(self, name: str) -> bool:
        return name in self.names()

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())


_hooks_loaded = False
#: ``mtrlx.plugins`` entry point name -> the one-line error it failed with.
_plugin_errors: dict[str, str] = {}


def plugin_errors() -> dict[str, str]:
    """The ``mtrlx.plugins`` hooks that failed to load (after loading them), name -> one line."""
    _load_plugin_hooks()
    return dict(_plugin_errors)


def _load_plugin_hooks() -> None:
    """Call every ``mtrlx.plugins`` ``register(registries)`` once, whichever registry asks first
    (each of the three registries used to call them again)."""
    global _hooks_loaded
    if _hooks_loaded:
        return
    _hooks_loaded = True
    _plugin_errors.clear()
    for ep in _entry_points("mtrlx.plugins"):
        try:
            ep.load()(REGISTRIES)
        except Exception as e:  # a broken plugin must not break the tool, nor hide the others
            import warnings

            msg = (f"plugin {ep.name!r} (entry point mtrlx.plugins: {ep.name} = {ep.value}) failed to load "
                   f"({type(e).__name__}: {e})")
            _plugin_errors[ep.name] = msg
            warnings.warn(f"mtrlx plugin {ep.name!r} failed to load: {e}", stacklevel=3)


def _entry_points(group: str) -> list[metadata.EntryPoint]:
    try:
        return list(metadata.entry_points(group=group))
    except Exception:  # pragma: no cover - broken metadata
        return []


class _Registries:
    def __init__(self) -> None:
        self.worlds: Registry[Callable[[], Any]] = Registry("world", "mtrlx.worlds")
        self.agents: Registry[Callable[..., Any]] = Registry("agent", "mtrlx.agents")
        self.models: Registry[Callable[..., Any]] = Registry("model", "mtrlx.models")


REGISTRIES = _Registries()
worlds = REGISTRIES.worlds
agents = REGISTRIES.agents
models = REGISTRIES.models


# ----------------------------------------------------------------------------- worlds


def world_dirs() -> list[Path]:
    """Folders searched for worlds: $MTRLX_WORLDS (os.pathsep-separated), ./worlds, then the committed
    worlds (the installed package's copy, or the checkout's ``worlds/``)."""
    dirs = [Path(p) for p in os.environ.get("MTRLX_WORLDS", "").split(os.pathsep) if p]
    dirs.append(Path.cwd() / "worlds")
    from mtrlx.io_utils import builtin_dir

    builtin = builtin_dir("worlds")
    if builtin is not None:
        dirs.append(builtin)
    out: list[Path] = []
    for d in dirs:
        if d.is_dir() and d.resolve() not in [o.resolve() for o in out]:
            out.append(d)
    return out


def _register_folder_worlds() -> None:
    for d in world_dirs():
        for sub in sorted(d.iterdir()):
            if sub.is_dir() and sub.name not in worlds._items and any(
                p.suffix.lower() in (".txt", ".png") for p in sub.iterdir()
            ):
                worlds.add(sub.name, _folder_factory(sub))


def _folder_factory(folder: Path) -> Callable[[], Path]:
    def factory() -> Path:
        return folder

    return factory


_register_folder_worlds()


def get_world(name_or_path: str | os.PathLike[str]) -> Any:
    """A World by registered name or by folder path."""
    from mtrlx.worlds.world import World, load_world

    p = Path(name_or_path)
    s = str(name_or_path)
    if p.is_dir():
        return load_world(p)
    # Anything spelled like a path is a path: say what is wrong with it rather than "unknown world".
    if os.sep in s or "/" in s or s.startswith("."):
        if not p.exists():
            raise WorldError(f"{p}: no such world folder")
        raise WorldError(f"{p}: not a world folder (a world is a folder of variant files)")
    target = worlds.get(s)()
    if isinstance(target, World):
        return target
    return load_world(Path(target), name=s)


# ----------------------------------------------------------------------------- agents / models
# Built-ins are registered lazily so that listing them does not import torch.
_BUILTIN_AGENTS = {
    "random": "mtrlx.agents.simple:RandomAgent",
    "oracle": "mtrlx.agents.simple:OracleAgent",
    "strl": "mtrlx.agents.strl:STRLAgent",
    "mtrl0": "mtrlx.agents.mtrl:MTRL0Agent",
    "mtrl-alpha": "mtrlx.agents.mtrl:MTRLAlphaAgent",
    "mtrl-info": "mtrlx.agents.info:MTRLInfoAgent",
    "bayes": "mtrlx.agents.bayes:BayesAgent",
    "mtrl-bayes": "mtrlx.agents.mtrl_bayes:MTRLBayesAgent",
    # learned model-free baselines: need the [rl] extra (stable-baselines3, sb3-contrib)
    "ppo": "mtrlx.learned.agents:PPOAgent",
    "recurrent-ppo": "mtrlx.learned.agents:RecurrentPPOAgent",
    "rl2": "mtrlx.learned.agents:RL2Agent",
    "varibad": "mtrlx.learned.agents:VariBADAgent",
}
for _n, _t in _BUILTIN_AGENTS.items():
    agents.add_lazy(_n, _t)

# Each entry is a mtrlx.models.plugin.ModelPlugin (the contract in that module).
_BUILTIN_MODELS = {
    "vae-rbm": "mtrlx.models.builtin:PLUGIN",
}
for _n, _t in _BUILTIN_MODELS.items():
    models.add_lazy(_n, _t)
