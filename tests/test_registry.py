"""Registries: built-in worlds and agents, unknown names, and entry-point plugins found lazily."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from importlib import metadata
from pathlib import Path

import pytest
from typer.testing import CliRunner

import mtrlx.registry as reg
from mtrlx.cli.app import app
from mtrlx.errors import RegistryError, WorldError
from mtrlx.worlds.world import World, load_world

BUILTIN_AGENTS = {"random", "oracle", "strl", "mtrl0", "mtrl-alpha", "mtrl-info", "bayes"}


@pytest.fixture
def fresh_registries(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[str]]:
    """Isolate the global registries; yields the list of entry-point groups looked up."""
    for r in (reg.worlds, reg.agents, reg.models):
        monkeypatch.setattr(r, "_items", dict(r._items))
        monkeypatch.setattr(r, "_lazy", dict(r._lazy))
        monkeypatch.setattr(r, "_plugins_loaded", False)
    monkeypatch.setattr(reg, "_hooks_loaded", False)
    yield []


def _fake_entry_points(monkeypatch: pytest.MonkeyPatch, calls: list[str],
                       eps: dict[str, list[metadata.EntryPoint]]) -> None:
    def fake(group: str) -> list[metadata.EntryPoint]:
        calls.append(group)
        return eps.get(group, [])

    monkeypatch.setattr(reg, "_entry_points", fake)


@pytest.fixture
def plugin_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, make_world: Callable[..., Path]) -> str:
    """An importable module (not yet imported) with a world folder factory, a World factory, an agent
    and a ``register`` hook."""
    folder = make_world({"only.txt": "S..B\n"}, name="plugmaze")
    name = "mtrlx_fake_plugin_mod"
    (tmp_path / f"{name}.py").write_text(
        "from pathlib import Path\n"
        "from mtrlx.worlds.world import load_world\n"
        f"FOLDER = Path({str(folder)!r})\n"
        "CALLS = []\n"
        "def maze_folder():\n    return FOLDER\n"
        "def maze_world():\n    return load_world(FOLDER, name='plug-world')\n"
        "class PlugAgent:\n    '''A plugged-in agent.'''\n"
        "def register(registries):\n"
        "    CALLS.append(1)\n"
        "    registries.agents.add('hooked-agent', PlugAgent)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, name, raising=False)
    return name


def test_builtin_worlds_and_agents() -> None:
    assert {"bw-e", "bw-h", "quad"} <= set(reg.worlds.names())
    assert BUILTIN_AGENTS <= set(reg.agents.names())
    assert "vae-rbm" in reg.models.names()
    assert "bw-h" in reg.worlds
    w = reg.get_world("bw-h")
    assert isinstance(w, World) and w.name == "bw-h"


def test_unknown_world_lists_known() -> None:
    with pytest.raises(RegistryError) as ei:
        reg.get_world("x")
    assert str(ei.value).startswith("unknown world 'x' (known: ") and "bw-h" in str(ei.value)
    with pytest.raises(RegistryError, match="unknown agent 'nope'"):
        reg.agents.get("nope")


def test_world_by_path(tmp_path: Path, make_world: Callable[..., Path]) -> None:
    f = make_world({"a.txt": "S.B\n"}, name="mine")
    w = reg.get_world(str(f))
    assert w.name == "mine" and w.path == f.resolve()
    with pytest.raises(WorldError, match="no such world folder"):
        reg.get_world(str(tmp_path / "absent"))


def test_world_dirs_env_var(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MTRLX_WORLDS", str(tmp_path))
    assert reg.world_dirs()[0] == tmp_path


def test_entry_point_world_found_lazily_and_listed(
    fresh_registries: list[str], plugin_module: str, monkeypatch: pytest.MonkeyPatch, runner: CliRunner
) -> None:
    calls = fresh_registries
    _fake_entry_points(monkeypatch, calls, {"mtrlx.worlds": [
        metadata.EntryPoint(name="plug-maze", value=f"{plugin_module}:maze_folder", group="mtrlx.worlds"),
        metadata.EntryPoint(name="plug-world", value=f"{plugin_module}:maze_world", group="mtrlx.worlds"),
    ]})
    # A built-in name does not consult the entry points at all.
    reg.get_world("bw-h")
    assert calls == []
    # An unknown name does; the plugin's module is imported only when its world is used.
    assert plugin_module not in sys.modules
    assert "plug-maze" in reg.worlds.names()
    assert "mtrlx.worlds" in calls
    assert plugin_module not in sys.modules
    w = reg.get_world("plug-maze")
    assert plugin_module in sys.modules
    assert w.name == "plug-maze" and w.shape == (1, 4)
    w2 = reg.get_world("plug-world")  # a factory may return a World directly
    assert w2.name == "plug-world"
    res = runner.invoke(app, ["worlds", "list"])
    assert res.exit_code == 0 and "plug-maze" in res.stdout and "plug-world" in res.stdout


def test_entry_point_found_on_first_get(
    fresh_registries: list[str], plugin_module: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    _fake_entry_points(monkeypatch, fresh_registries, {"mtrlx.worlds": [
        metadata.EntryPoint(name="plug-maze", value=f"{plugin_module}:maze_folder", group="mtrlx.worlds")]})
    assert reg.get_world("plug-maze").shape == (1, 4)


def test_plugin_hook_called_once(
    fresh_registries: list[str], plugin_module: str, monkeypatch: pytest.MonkeyPatch, runner: CliRunner
) -> None:
    _fake_entry_points(monkeypatch, fresh_registries, {"mtrlx.plugins": [
        metadata.EntryPoint(name="hook", value=f"{plugin_module}:register", group="mtrlx.plugins")]})
    assert "hooked-agent" in reg.agents.names()
    reg.worlds.names()
    reg.models.names()
    assert sys.modules[plugin_module].CALLS == [1]
    res = runner.invoke(app, ["agents", "list"])
    assert res.exit_code == 0 and "hooked-agent" in res.stdout


def test_broken_plugins_are_one_line_errors(
    fresh_registries: list[str], plugin_module: str, monkeypatch: pytest.MonkeyPatch, runner: CliRunner
) -> None:
    _fake_entry_points(monkeypatch, fresh_registries, {
        "mtrlx.worlds": [
            metadata.EntryPoint(name="gone", value="no_such_module_xyz:f", group="mtrlx.worlds"),
            metadata.EntryPoint(name="typo", value=f"{plugin_module}:nope", group="mtrlx.worlds"),
        ],
        "mtrlx.plugins": [metadata.EntryPoint(name="bad", value="no_such_module_xyz:r", group="mtrlx.plugins")],
    })
    with pytest.warns(UserWarning, match="plugin 'bad' failed"):
        names = reg.worlds.names()
    assert {"gone", "typo"} <= set(names)
    for name in ("gone", "typo"):
        res = runner.invoke(app, ["worlds", "show", name])
        assert res.exit_code == 2 and "Traceback" not in res.output
        assert res.stderr.strip().count("\n") == 0 and f"world {name!r}: cannot load" in res.stderr
    # Listing survives a broken plugin and shows the others.
    res = runner.invoke(app, ["worlds", "list"])
    assert res.exit_code == 0 and "bw-h" in res.stdout


def test_plugin_world_folder_equals_direct_load(
    fresh_registries: list[str], plugin_module: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    _fake_entry_points(monkeypatch, fresh_registries, {"mtrlx.worlds": [
        metadata.EntryPoint(name="plug-maze", value=f"{plugin_module}:maze_folder", group="mtrlx.worlds")]})
    w = reg.get_world("plug-maze")
    d = load_world(sys.modules[plugin_module].FOLDER)
    assert (w.variants == d.variants).all() and w.start == d.start
