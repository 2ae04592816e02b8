"""Tasks, their stamps, and running one task (timed, memory measured, stamped).

Every step writes one output file atomically and then, beside it, a stamp ``<output>.stamp.json``
holding the hash of the step's own config, the identities of its input steps' stamps, the SHA-256
of its output, the fingerprint of the code it ran (``code_deps``: the source files the step
depends on, see ``fingerprint.py``), the digest of its world's cells (also in its config), the
package's ``code`` fingerprint and the process that ran it. A step is *fresh* when its stamp
matches (same config, same input identities, same ``code_deps``, output present and unchanged)
and is then skipped; otherwise it is redone. Its *identity* is a hash of config, inputs and output
content only, so a redone step whose output comes out byte-identical leaves everything downstream
fresh, and a changed one redoes exactly the steps downstream of it.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import resource
import socket
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mtrlx.errors import DataError, MtrlxError
from mtrlx.io_utils import atomic_write_json, file_sha256

if TYPE_CHECKING:
    from mtrlx.experiments.spec import Experiment

STAMP_SUFFIX = ".stamp.json"


@dataclass(frozen=True)
class Task:
    """One step: its kind, where it writes, its own config (hashed) and the outputs it reads.

    ``agent`` is the agent spec's label (``mtrl0[posterior=likelihood]``); the registry name and
    options are in ``config``. Paths are absolute; stamps name inputs relative to ``base`` (the
    folder the experiment was started from) so that a moved or cloned tree keeps its stamps.
    """

    step: str
    world: str
    seed: int | None
    agent: str | None
    output: Path
    config: Mapping[str, Any]
    inputs: tuple[Path, ...] = ()
    #: How the world was named (a name or a folder); not hashed, so a moved world folder with the
    #: same content does not redo anything.
    source: str = ""
    #: Fingerprint of the code the step runs (``fingerprint.step_deps``); "" disables the check.
    code_deps: str = field(default="", compare=False)
    base: str = field(default="", compare=False)

    @property
    def stamp_path(self) -> Path:
        return stamp_path(self.output)

    def label(self) -> str:
        parts = [self.step, self.world]
        if self.seed is not None:
            parts.append(f"seed {self.seed}")
        if self.agent:
            parts.append(self.agent)
        if self.step in ("figures", "ablation"):  # several figures can share world, seed and agent
            parts.append(self.output.name)
        return " ".join(parts)

    def key(self, p: Path) -> str:
        """How a path is named in stamps: relative to ``base`` where it lies under it."""
        if self.base:
            try:
                return Path(p).relative_to(self.base).as_posix()
            except ValueError:
                pass
        return str(p)


StepFn = Callable[[Task, "Experiment"], "dict[str, Any] | None"]
Progress = Callable[[dict[str, Any]], None]


@dataclass
class RunContext:
    """What a task needs besides itself, shipped to whichever process runs it."""

    config: Experiment
    steps: Mapping[str, StepFn]
    threads: int = 1
    provenance: Mapping[str, Any] = field(default_factory=dict)
    code: str = ""


# ----------------------------------------------------------------------------- hashing and stamps


def hash_json(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def stamp_path(output: Path) -> Path:
    return Path(output).with_name(Path(output).name + STAMP_SUFFIX)


def read_stamp(output: Path) -> dict[str, Any] | None:
    """The stamp beside ``output``, or ``None`` when it is missing or unreadable (then the step reruns)."""
    p = stamp_path(output)
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return d if isinstance(d, dict) else None


def input_identities(task: Task) -> dict[str, str]:
    out = {}
    for p in task.inputs:
        st = read_stamp(p)
        if st is None or "identity" not in st or not Path(p).exists():
            raise DataError(f"{p}: input of step '{task.label()}' is missing or has no stamp")
        out[task.key(p)] = st["identity"]
    return out


def is_fresh(task: Task) -> bool:
    """Whether ``task``'s output is up to date: same config, inputs and code, output unchanged."""
    st = read_stamp(task.output)
    if st is None or not task.output.exists():
        return False
    if task.code_deps and st.get("code_deps") != task.code_deps:
        return False
    try:
        inputs = input_identities(task)
    except DataError:
        return False
    return (
        st.get("config_hash") == hash_json(task.config)
        and st.get("inputs") == inputs
        and st.get("output_sha256") == file_sha256(task.output)
    )


def skippable(task: Task, config: Experiment, tracked: frozenset[Path] = frozenset()) -> bool:
    """Fresh and not forced (``force``), nor a committed output under ``fresh``."""
    if task.step in config.force or "all" in config.force:
        return False
    if config.fresh and task.output in tracked:
        return False
    return is_fresh(task)


def _base_record(task: Task) -> dict[str, Any]:
    return {"step": task.step, "world": task.world, "seed": task.seed, "agent": task.agent or "",
            "output": str(task.output), "pid": os.getpid()}


def skip_record(task: Task, code: str = "") -> dict[str, Any]:
    """The record of a fresh task; its stamp's ``code`` is brought up to the current tree's (the
    output is what this code makes: its own sources are unchanged)."""
    st = read_stamp(task.output) or {}
    if code and st and st.get("code") != code:
        atomic_write_json(task.stamp_path, {**st, "code": code})
    return {**_base_record(task), "status": "skipped", "seconds": 0.0, "peak_rss_mb": float("nan"),
            "original_seconds": st.get("seconds", float("nan")),
            "original_peak_rss_mb": st.get("peak_rss_mb", float("nan"))}


# ----------------------------------------------------------------------------- running one step


def worker_identity() -> dict[str, Any]:
    """Which process ran a task: pid, host and, inside a Dask worker, its name and address."""
    out: dict[str, Any] = {"pid": os.getpid(), "host": socket.gethostname()}
    try:
        from distributed import get_worker

        w = get_worker()
        out.update(dask_worker=str(w.name), dask_address=str(w.address))
    except (ImportError, ValueError):  # not in a Dask worker
        pass
    return out


def execute(task: Task, ctx: RunContext) -> dict[str, Any]:
    """Run ``task`` (the caller decided it is not fresh), stamp it and return its timing record.

    Runs in whichever process the executor picked; reads inputs and writes the output and stamp
    through the (shared) file system.
    """
    set_threads(ctx.threads)
    inputs = input_identities(task)
    # A stale stamp must not survive a half-done rerun: removed first, written last.
    with contextlib.suppress(FileNotFoundError):
        task.stamp_path.unlink()
    fn = ctx.steps[task.step]
    t0 = time.perf_counter()
    with PeakRSS() as mem:
        info = fn(task, ctx.config)
    seconds = time.perf_counter() - t0
    if not task.output.exists():
        raise MtrlxError(f"{task.output}: step '{task.label()}' finished without writing its output")
    config_hash = hash_json(task.config)
    out_sha = file_sha256(task.output)
    who = worker_identity()
    stamp = {
        "step": task.step, "world": task.world, "seed": task.seed, "agent": task.agent,
        "output": task.output.name, "config": dict(task.config), "config_hash": config_hash, "inputs": inputs,
        "output_sha256": out_sha, "identity": hash_json([config_hash, inputs, out_sha]),
        "code": ctx.code, "code_deps": task.code_deps, "world_digest": task.config.get("world_digest"),
        "seconds": round(seconds, 3), "peak_rss_mb": round(mem.peak_mb, 1), "info": info or {},
        "worker": who, "provenance": dict(ctx.provenance),
    }
    atomic_write_json(task.stamp_path, stamp)
    return {**_base_record(task), "status": "done", "seconds": seconds, "peak_rss_mb": mem.peak_mb,
            "original_seconds": seconds, "original_peak_rss_mb": mem.peak_mb, "worker": who.get("dask_worker", "")}


def set_threads(n: int | None) -> None:
    # Set before any step builds a network, or torch keeps its default.
    if n is None:
        return
    import torch

    if torch.get_num_threads() != max(1, n):
        torch.set_num_threads(max(1, n))


# ----------------------------------------------------------------------------- measuring


class PeakRSS:
    """Peak resident set size of this process over a block, in MiB.

    Linux lets a process reset its own high-water mark (``echo 5 > /proc/self/clear_refs``); where
    that fails a thread samples the current RSS every 20 ms instead, and ``ru_maxrss`` is the last resort.
    """

    def __init__(self) -> None:
        self.peak_mb = float("nan")
        self._exact = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._sampled = 0.0

    @staticmethod
    def _status_kb(key: str) -> float | None:
        try:
            with open("/proc/self/status") as f:
                for line in f:
                    if line.startswith(key + ":"):
                        return float(line.split()[1])
        except OSError:
            return None
        return None

    def __enter__(self) -> PeakRSS:
        try:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")
            self._exact = self._status_kb("VmHWM") is not None
        except OSError:
            self._exact = False
        if not self._exact and self._status_kb("VmRSS") is not None:
            def sample() -> None:
                while not self._stop.wait(0.02):
                    self._sampled = max(self._sampled, self._status_kb("VmRSS") or 0.0)

            self._sampled = self._status_kb("VmRSS") or 0.0
            self._thread = threading.Thread(target=sample, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._exact:
            self.peak_mb = (self._status_kb("VmHWM") or float("nan")) / 1024
        elif self._thread is not None:
            self._stop.set()
            self._thread.join()
            self.peak_mb = max(self._sampled, self._status_kb("VmRSS") or 0.0) / 1024
        else:  # ru_maxrss is KiB on Linux, bytes on macOS; a lifetime peak, not the step's own
            rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
            self.peak_mb = rss / (1024 * 1024 if sys.platform == "darwin" else 1024)


__all__ = [
    "STAMP_SUFFIX", "PeakRSS", "Progress", "RunContext", "StepFn", "Task", "execute",
    "hash_json", "input_identities", "is_fresh", "read_stamp", "set_threads", "skip_record", "skippable",
    "stamp_path", "worker_identity",
]
