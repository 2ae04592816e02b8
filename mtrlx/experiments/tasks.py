"""Tasks, their stamps, and running one task (timed, memory measured, stamped).

Every step writes one output file atomically and then, beside it, a stamp ``<output>.stamp.json``
holding the hash of the step's own config, the identities of its input steps' stamps and the
SHA-256 of its output. A step whose stamp matches (same config, same input identities, output
present and unchanged) is skipped; otherwise it is redone, and since its identity then changes, so
are the steps downstream of it, and only those.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import resource
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import DataError, MtrlxError
from ..io_utils import atomic_write_json, file_sha256, provenance

if TYPE_CHECKING:
    from .spec import ReproduceConfig


STAMP_SUFFIX = ".stamp.json"
#: Bump to force every step of that kind to be redone after a change of its output format.
STEP_VERSIONS: dict[str, int] = {"collect": 1, "train-vae": 1, "train-rbm": 1, "evaluate": 1, "figures": 1,
                                 "report": 1}



@dataclass(frozen=True)
class Task:
    """One step: its kind, where it writes, its own config (hashed) and the outputs it reads."""

    step: str
    world: str
    seed: int | None
    agent: str | None
    output: Path
    config: Mapping[str, Any]
    inputs: tuple[Path, ...] = ()
    #: How the world was named on the command line (a name or a folder); not hashed, so a moved
    #: world folder with the same content does not redo anything.
    source: str = ""

    @property
    def stamp_path(self) -> Path:
        return stamp_path(self.output)

    def label(self) -> str:
        parts = [self.step, self.world]
        if self.seed is not None:
            parts.append(f"seed {self.seed}")
        if self.agent:
            parts.append(self.agent)
        if self.step == "figures":  # several figures can share world, seed and agent
            parts.append(self.output.name)
        return " ".join(parts)


StepFn = Callable[[Task, "ReproduceConfig"], "dict[str, Any] | None"]
Progress = Callable[[dict[str, Any]], None]


# ----------------------------------------------------------------------------- hashing and stamps


def _hash_json(obj: Any) -> str:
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


def _input_identities(task: Task) -> dict[str, str]:
    out = {}
    for p in task.inputs:
        st = read_stamp(p)
        if st is None or "identity" not in st or not Path(p).exists():
            raise DataError(f"{p}: input of step '{task.label()}' is missing or has no stamp")
        out[str(p)] = st["identity"]
    return out


def is_fresh(task: Task) -> bool:
    """Whether ``task``'s output is up to date: same config, same inputs, output unchanged."""
    st = read_stamp(task.output)
    if st is None or not task.output.exists():
        return False
    try:
        inputs = _input_identities(task)
    except DataError:
        return False
    return (
        st.get("config_hash") == _hash_json(task.config)
        and st.get("inputs") == inputs
        and st.get("output_sha256") == file_sha256(task.output)
    )


def _skippable(task: Task, config: ReproduceConfig) -> bool:
    return not (task.step in config.force or "all" in config.force) and is_fresh(task)


# ----------------------------------------------------------------------------- measuring


class _PeakRSS:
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

    def __enter__(self) -> _PeakRSS:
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


# ----------------------------------------------------------------------------- running one step


def run_task(task: Task, config: ReproduceConfig, steps: Mapping[str, StepFn], progress: Progress | None) -> dict[str, Any]:
    """Run ``task`` unless it is fresh; write its stamp; return its timing record."""
    base = {"step": task.step, "world": task.world, "seed": task.seed, "agent": task.agent or "",
            "output": str(task.output), "pid": os.getpid()}
    if _skippable(task, config):
        st = read_stamp(task.output) or {}
        rec = {**base, "status": "skipped", "seconds": 0.0, "peak_rss_mb": float("nan"),
               "original_seconds": st.get("seconds", float("nan")),
               "original_peak_rss_mb": st.get("peak_rss_mb", float("nan"))}
        if progress:
            progress(rec)
        return rec
    if progress:
        progress({**base, "status": "start"})
    inputs = _input_identities(task)
    # A stale stamp must not survive a half-done rerun: removed first, written last.
    with contextlib.suppress(FileNotFoundError):
        task.stamp_path.unlink()
    fn = steps[task.step]
    t0 = time.perf_counter()
    with _PeakRSS() as mem:
        info = fn(task, config)
    seconds = time.perf_counter() - t0
    if not task.output.exists():
        raise MtrlxError(f"{task.output}: step '{task.label()}' finished without writing its output")
    config_hash = _hash_json(task.config)
    out_sha = file_sha256(task.output)
    stamp = {
        "step": task.step, "world": task.world, "seed": task.seed, "agent": task.agent,
        "output": task.output.name, "config": task.config, "config_hash": config_hash, "inputs": inputs,
        "output_sha256": out_sha, "identity": _hash_json([config_hash, inputs, out_sha]),
        "seconds": round(seconds, 3), "peak_rss_mb": round(mem.peak_mb, 1), "info": info or {},
        "provenance": provenance(),
    }
    atomic_write_json(task.stamp_path, stamp)
    rec = {**base, "status": "done", "seconds": seconds, "peak_rss_mb": mem.peak_mb,
           "original_seconds": seconds, "original_peak_rss_mb": mem.peak_mb}
    if progress:
        progress(rec)
    return rec


def _set_threads(n: int | None) -> None:
    # Imports torch if needed: set before any step builds a network, or it keeps its default.
    if n is None:
        return
    try:
        import torch

        torch.set_num_threads(max(1, n))
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


@contextlib.contextmanager
def _threads(n: int) -> Iterator[None]:
    """Torch threads set to ``n`` for a block run in this process, the caller's count restored after."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(max(1, n))
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _run_chain(
    chain: Sequence[Task], config: ReproduceConfig, steps: Mapping[str, StepFn], progress: Progress | None,
    threads: int | None,
) -> list[dict[str, Any]]:
    _set_threads(threads)
    return [run_task(t, config, steps, progress) for t in chain]


