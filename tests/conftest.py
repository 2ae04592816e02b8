"""Shared fixtures: a CLI runner and a writer of small world folders (keep this file small)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from typer.testing import CliRunner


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
