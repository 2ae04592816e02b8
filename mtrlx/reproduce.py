"""Compatibility shim: the reproduction machinery lives in ``mtrlx.experiments``."""

from __future__ import annotations

from .experiments import *  # noqa: F403
from .experiments import __all__  # noqa: F401
