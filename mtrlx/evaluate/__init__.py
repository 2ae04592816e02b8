"""Evaluation: run an agent for N episodes on a world and write the per-episode CSV; read such CSVs
back with checks; the interval statistics over seeds.

- :mod:`mtrlx.evaluate.runner`: :func:`evaluate`, the episode CSV's writing and its summary;
- :mod:`mtrlx.evaluate.episodes`: checked reading of episode CSVs, agent specs, code stamps;
- :mod:`mtrlx.evaluate.stats`: intervals over seeds and paired comparisons.

May import everything below it (worlds, env, data, models, planning, agents, learned) and the
registry, which finds the agents by name.
"""

from __future__ import annotations

from mtrlx.evaluate.runner import evaluate, make_agent, parse_options, summarize

__all__ = ["evaluate", "make_agent", "parse_options", "summarize"]
