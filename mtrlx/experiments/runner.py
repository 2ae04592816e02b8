"""The entry points: plan, run (or resume) the task graph on an executor, write provenance and timings.

``reproduce(exp)`` and ``sweep(exp)`` are the same machinery (``run(exp, mode)``): the same chains
of collect → train → evaluate, the same stamps, the same executors; they differ in the final tasks
(``graph.plan``). Provenance (software versions, git commit) is read once, before anything is
written, so the outputs a run rewrites cannot make the tree it runs from look modified.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from mtrlx.experiments.executors import make_executor, run_graph
from mtrlx.experiments.fingerprint import tree_fingerprint
from mtrlx.experiments.graph import plan
from mtrlx.experiments.progress import progress_context, write_timings
from mtrlx.experiments.spec import Experiment
from mtrlx.experiments.steps import STEPS
from mtrlx.experiments.tasks import Progress, RunContext, StepFn, Task, read_stamp, stamp_path
from mtrlx.io_utils import atomic_write_json, atomic_write_text, file_sha256, provenance


def write_provenance(config: Experiment, chains: Sequence[Sequence[Task]], software: Mapping[str, Any] | None = None,
                     ) -> Path:
    """``results/provenance.json``: the config, seeds, world digests, software, and the commits and
    code fingerprints that produced the outputs (steps skipped in this run were made earlier)."""
    made_by: dict[str, set[str]] = {}
    codes: set[str] = set()
    for chain in chains:
        for t in chain:
            st = read_stamp(t.output) or {}
            commit = str((st.get("provenance") or {}).get("git_commit", "unknown"))
            made_by.setdefault(t.step, set()).add(commit)
            codes.add(str(st.get("code", "unknown")))
    worlds = {}
    for chain in chains:
        for t in chain:
            if "world_digest" in t.config:
                worlds[t.world] = t.config["world_digest"]
    prov = {
        "config": config.to_dict(), "seeds": config.seed_list(), "world_digests": worlds,
        "software": dict(software) if software is not None else provenance(),
        "outputs_made_by_commit": {k: sorted(v) for k, v in sorted(made_by.items())},
        "outputs_code": sorted(codes), "step_configs": _step_configs(chains),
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


def tracked_files(paths: Sequence[Path]) -> frozenset[Path]:
    """Which of ``paths`` git tracks (committed outputs); empty outside a git work tree."""
    if not paths:
        return frozenset()
    top = Path(paths[0]).parent
    while not top.exists():
        top = top.parent
    try:
        root = subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=top, capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        out = subprocess.run(["git", "ls-files", "-z", "--", *(str(p) for p in paths)], cwd=root,
                             capture_output=True, text=True, timeout=30, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return frozenset()
    return frozenset((Path(root) / f).absolute() for f in out.split("\0") if f)


def _reuse_note(reused: Sequence[Task], tracked: frozenset[Path]) -> str | None:
    """One line naming the committed outputs a run reuses (a fresh clone's reproduce relies on them)."""
    mine = [t for t in reused if t.output in tracked]
    if not mine:
        return None
    by_step: dict[str, int] = {}
    for t in mine:
        by_step[t.step] = by_step.get(t.step, 0) + 1
    commits = sorted({str(((read_stamp(t.output) or {}).get("provenance") or {}).get("git_commit", "?"))[:12]
                      for t in mine})
    parts = ", ".join(f"{n} {step}" for step, n in sorted(by_step.items()))
    folder = os.path.commonpath([str(t.output.parent) for t in mine])
    return (f"reusing {len(mine)} committed outputs under {os.path.relpath(folder)} ({parts}; made by commit "
            f"{', '.join(commits)}); --fresh recomputes them")


def _torch_threads() -> int:
    import sys

    torch = sys.modules.get("torch")
    return int(torch.get_num_threads()) if torch is not None else 0


def run(
    exp: Experiment, mode: str = "reproduce", progress: Progress | str | None = "rich", *,
    steps: Mapping[str, StepFn] | None = None,
) -> list[dict[str, Any]]:
    """Run (or resume) ``exp``; return the timing records of this run.

    ``mode`` ``reproduce`` ends with figures and the report, ``sweep`` with the sweep table,
    ablation figures and ``SWEEP.md``. ``progress`` is ``"rich"`` (a bar and one line per step on
    stderr), ``None`` (silent) or a callable receiving step events (dicts with ``step, world, seed,
    agent, status`` and, once finished, ``seconds``, ``peak_rss_mb``; ``status`` ``note`` carries a
    ``message``). ``steps`` overrides entries of ``STEPS``. Writes ``timings.csv`` (also when
    interrupted: the finished steps are in it) and ``provenance.json`` into the results folder.
    """
    software = provenance()  # before any output is (re)written: see the module docstring
    table: dict[str, StepFn] = {**STEPS, **(steps or {})}
    chains, finals = plan(exp, mode, table)
    results = Path(exp.results)
    results.mkdir(parents=True, exist_ok=True)
    # Workers may run elsewhere: every path they see is absolute (the tasks' already are).
    ctx = RunContext(replace(exp, runs=Path(exp.runs).absolute(), results=results.absolute()), table,
                     exp.threads, software, tree_fingerprint())
    graph = [t for c in chains for t in c]
    last = [t for t in finals if t.step in ("report", "sweep-report")]
    first = [t for t in finals if t not in last]
    tracked = tracked_files([t.output for t in graph + finals])
    records: list[dict[str, Any]] = []
    reused: list[Task] = []
    total = len(graph) + len(finals)
    t0 = time.perf_counter()
    executor = None
    torch_threads = _torch_threads()  # inline tasks set one thread; the caller's count comes back after
    try:
        with progress_context(progress, total, mode) as prog:
            executor = make_executor(exp.executor, exp.workers, total, exp.scheduler)
            run_graph(graph + first, ctx, executor, prog, records, tracked, reused.append)
            write_provenance(exp, chains, software)
            run_graph(last, ctx, executor, prog, records, tracked, reused.append)
            note = _reuse_note(reused, tracked)
            if note and prog is not None:
                prog({"status": "note", "message": note})
    finally:
        if executor is not None:
            executor.close()
        if torch_threads:
            import torch

            torch.set_num_threads(torch_threads)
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


def reproduce(exp: Experiment, progress: Progress | str | None = "rich", *,
              steps: Mapping[str, StepFn] | None = None) -> list[dict[str, Any]]:
    """``run(exp, "reproduce", ...)``: the experiment with its figures and report."""
    return run(exp, "reproduce", progress, steps=steps)


def sweep(exp: Experiment, progress: Progress | str | None = "rich", *,
          steps: Mapping[str, StepFn] | None = None) -> list[dict[str, Any]]:
    """``run(exp, "sweep", ...)``: every cell of the grid, the tidy table and the ablation figures."""
    return run(exp, "sweep", progress, steps=steps)
