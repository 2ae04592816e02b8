"""Shared fixtures and helpers: a CLI runner, a writer of small world folders, the repository's paths and
``play`` (an agent run on a batched env to the end). Test files import the helpers with
``from conftest import play, WORLDS`` (pytest puts this folder on the path). Keep this file small."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mtrlx.env import BatchedGridEnv
from mtrlx.worlds.world import World

REPO = Path(__file__).resolve().parent.parent
WORLDS = REPO / "worlds"


def play(agent: object, world: World, episodes: int, seed: int = 0) -> BatchedGridEnv:
    """Run ``agent`` on ``episodes`` parallel episodes of ``world`` until all end; the env holds the outcome."""
    env = BatchedGridEnv(world, episodes)
    obs, info = env.reset(seed=seed)
    agent.reset(episodes, np.random.default_rng(seed))  # type: ignore[attr-defined]
    while not env.done.all():
        obs, *_, info = env.step(agent.act(obs, info, ~env.done))  # type: ignore[attr-defined]
    return env


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()


@pytest.fixture
def make_world(tmp_path: Path) -> Callable[..., Path]:
    """``make_world({"a.txt": "S.B\\n", "world.toml": "..."}, name="w")`` writes a world folder.

    ``str`` values are written as text, ``bytes`` as raw bytes.
    """
    counter = iter(range(10**6))

    def make(files: dict[str, str | bytes], name: str | None = None) -> Path:
        folder = tmp_path / (name or f"world{next(counter)}")
        folder.mkdir(parents=True)
        for fname, content in files.items():
            p = folder / fname
            if isinstance(content, bytes):
                p.write_bytes(content)
            else:
                p.write_text(content)
        return folder

    return make
