"""Where tasks run: in this process, or in joblib (loky) worker processes."""

from __future__ import annotations

import os
import threading
from collections.abc import Mapping, Sequence
from typing import Any

from .spec import ReproduceConfig
from .tasks import Progress, StepFn, Task, _run_chain


def n_workers(config: ReproduceConfig, n_chains: int) -> int:
    """Processes to use: ``config.workers`` (0: the CPU cores), never more than there are chains."""
    w = config.workers or (os.cpu_count() or 1)
    return max(1, min(w, n_chains))


def _run_parallel(
    chains: Sequence[Sequence[Task]], config: ReproduceConfig, table: Mapping[str, StepFn], prog: Progress | None,
    workers: int, records: list[dict[str, Any]],
) -> None:
    """Chains in ``workers`` joblib (loky) processes; every finished step's record is appended to
    ``records`` as it happens (so an interrupted run still times what it finished)."""
    import multiprocessing
    import queue as queue_mod

    from joblib import Parallel, delayed

    threads = config.threads

    # The workers' step events come back through a manager queue: the parent shows them as they
    # happen and keeps every finished step's record, also of a chain that is interrupted midway.
    with multiprocessing.Manager() as mgr:
        queue = mgr.Queue()
        stop = threading.Event()

        def drain() -> None:
            while True:
                try:
                    ev = queue.get(timeout=0.1)
                except queue_mod.Empty:
                    if stop.is_set():
                        return
                    continue
                except (OSError, EOFError):  # the manager went away (e.g. Ctrl-C reached it too)
                    return
                if ev.get("status") != "start":
                    records.append(ev)
                if prog is not None:
                    prog(ev)

        th = threading.Thread(target=drain, daemon=True)
        th.start()
        try:
            # Unordered: results are consumed as chains end (joblib >= 1.4; older: in order).
            try:
                par = Parallel(n_jobs=workers, backend="loky", return_as="generator_unordered")
            except ValueError:  # pragma: no cover - joblib 1.3
                par = Parallel(n_jobs=workers, backend="loky", return_as="generator")
            for _ in par(delayed(_run_chain)(c, config, table, queue.put, threads) for c in chains):
                pass
        finally:
            stop.set()
            th.join()
