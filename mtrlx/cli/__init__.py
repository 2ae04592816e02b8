"""The ``mtrlx`` command line: one module per command group, each command a thin wrapper over an
importable function of the layers below (:mod:`mtrlx.cli.app` builds the Typer app)."""

from __future__ import annotations

from mtrlx.cli.app import app, main

__all__ = ["app", "main"]
