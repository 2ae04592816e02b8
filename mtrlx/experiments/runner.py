"""The entry point: plan, run (or resume) the task graph, write provenance and timings."""

from __future__ import annotations

import json
import os
import resource
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..io_utils import atomic_write_json, atomic_write_text, file_sha256, provenance
from .executors import _run_parallel, n_workers
from .graph import plan
from .progress import _progress_context, write_timings
from .spec import ReproduceConfig
from .steps import STEPS
from .tasks import Progress, StepFn, Task, _skippable, _threads, read_stamp, run_task, stamp_path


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



