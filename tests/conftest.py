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


QUAD_BASE = """\
RR......RR
RR......RR
..........
...XXXX...
..........
....S.....
..........
..........
RR......RR
RR......RR
"""


def _quad_variant(marker: str, corner: int) -> str:
    rows = [list(r) for r in QUAD_BASE.splitlines()]
    r0, c0 = [(0, 0), (0, 8), (8, 0), (8, 8)][corner]
    for r in range(r0, r0 + 2):
        for c in range(c0, c0 + 2):
            rows[r][c] = "B"
    return "\n".join("".join(r) for r in rows).replace("X", marker) + "\n"


def quad_toy(tmp_path: Path) -> Path:
    """A 10 x 10 world of four variants: the marker's colour (green, yellow, cyan, magenta) says
    which corner is blue; the other three are red."""
    folder = tmp_path / "quadtoy"
    folder.mkdir()
    for i, m in enumerate("GYCM"):
        (folder / f"{chr(97 + i)}_{m}.txt").write_text(_quad_variant(m, i))
    (folder / "world.toml").write_text("max_steps = 20\n")
    return folder


@pytest.fixture
def env_worlds(monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, ...]]:
    """The variant names of every BatchedGridEnv built while the test runs (the train-only guards)."""
    from mtrlx.env import batched

    seen: list[tuple[str, ...]] = []
    orig = batched.BatchedGridEnv.__init__

    def spy(self, world, *a, **k):  # type: ignore[no-untyped-def]
        orig(self, world, *a, **k)
        seen.append(tuple(self.world.variant_names))

    monkeypatch.setattr(batched.BatchedGridEnv, "__init__", spy)
    return seen
