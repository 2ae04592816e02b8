"""Where tasks run. One scheduling loop (``run_graph``) for every executor:

- ``InlineExecutor``: this process, one task after another (``--workers 1``);
- ``ProcessExecutor``: local worker processes (joblib's loky, ``--workers N``; 0 = one per core);
- ``DaskExecutor``: an existing Dask distributed cluster (``--executor dask --scheduler
  tcp://HOST:PORT``). Workers read inputs and write outputs through a file system they share with
  this process (the runs and results folders); only tasks and small timing records travel.

The loop walks the task graph in plan order. A task becomes ready when the tasks making its
inputs have finished; the parent then checks its stamp: a fresh task is skipped on the spot (a
finished experiment resumes without starting any worker), any other is submitted. A task's
output is the same bytes whichever process runs it (its config fixes its seeds; one torch thread),
so every executor gives the same CSVs. On a failure no new task is submitted, the running ones
finish (their outputs and stamps are kept) and the first error is raised. On a Dask cluster a
worker that dies mid-task loses only that task: the scheduler reruns it elsewhere (outputs are
written atomically, so the dead attempt left nothing), and a task that raises is retried
``DASK_RETRIES`` times. Locally, a worker process that dies (killed, out of memory) breaks the pool:
every task that was running in it is submitted again to a fresh pool, up to ``LOCAL_RETRIES`` times
each; a task that raises an ordinary error is not retried (it would raise again).
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import uuid
from collections.abc import Callable, Sequence
from typing import Any

from mtrlx.errors import MtrlxError, require_extra
from mtrlx.experiments.tasks import Progress, RunContext, Task, execute, skip_record, skippable
from mtrlx.io_utils import remove_partial

DASK_RETRIES = 2
LOCAL_RETRIES = 2


class InlineExecutor:
    """Runs each task in this process when it is submitted."""

    name = "inline"
    retries = 0

    def lost_worker(self, error: BaseException) -> bool:
        return False

    def submit(self, task: Task, ctx: RunContext) -> cf.Future[dict[str, Any]]:
        f: cf.Future[dict[str, Any]] = cf.Future()
        try:
            f.set_result(execute(task, ctx))
        except Exception as e:  # KeyboardInterrupt and the like propagate at once
            f.set_exception(e)
        return f

    def wait(self, futures: Sequence[Any]) -> list[Any]:
        return [f for f in futures if f.done()]

    def close(self, cancel: bool = False) -> None:
        pass


class ProcessExecutor:
    """Tasks in ``workers`` local processes (loky: reused between runs, cloudpickle for functions)."""

    name = "local"
    retries = LOCAL_RETRIES

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.pool: Any = None  # started on the first task that is not fresh

    def lost_worker(self, error: BaseException) -> bool:
        """Whether ``error`` says the task's worker died (not that the task raised); the next
        ``submit`` then starts a fresh pool."""
        from concurrent.futures.process import BrokenProcessPool  # loky's TerminatedWorkerError is one

        from joblib.externals.loky.process_executor import ShutdownExecutorError

        if isinstance(error, BrokenProcessPool):
            if self.pool is not None:
                # The broken pool fails its futures before it has killed the other workers; one of
                # them still writing would leave its temp file after the retry's remove_partial.
                self.pool.shutdown(wait=True, kill_workers=True)
                self.pool = None
            return True
        # The tasks that pool had not finished: lost with it, not failed.
        return isinstance(error, ShutdownExecutorError)

    def submit(self, task: Task, ctx: RunContext) -> cf.Future[dict[str, Any]]:
        if self.pool is None:
            from joblib.externals.loky import get_reusable_executor

            self.pool = get_reusable_executor(max_workers=self.workers, timeout=60)
        return self.pool.submit(execute, task, ctx)

    def wait(self, futures: Sequence[Any]) -> list[Any]:
        done, _ = cf.wait(futures, return_when=cf.FIRST_COMPLETED)
        return list(done)

    def close(self, cancel: bool = False) -> None:
        if cancel and self.pool is not None:  # an interrupt: stop the workers too (temp files are removed)
            self.pool.shutdown(wait=False, kill_workers=True)


class DaskExecutor:
    """Tasks on an existing Dask distributed cluster (``pip install -e ".[dask]"``)."""

    name = "dask"
    retries = 0  # the scheduler retries (``retries`` below is its count)

    def lost_worker(self, error: BaseException) -> bool:
        return False

    def __init__(self, scheduler: str, retries: int = DASK_RETRIES) -> None:
        require_extra("dask", "--executor dask", ("distributed",))
        from distributed import Client

        try:
            self.client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as e:
            raise MtrlxError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({e})") from None
        self.retries = retries
        self.run_id = uuid.uuid4().hex[:8]

    def submit(self, task: Task, ctx: RunContext) -> Any:
        # Readable on the dashboard: the task's label, then what makes the key unique.
        key = f"mtrlx {task.label()} ({self.run_id}-{uuid.uuid4().hex[:8]})"
        return self.client.submit(execute, task, ctx, key=key, pure=False, retries=self.retries)

    def wait(self, futures: Sequence[Any]) -> list[Any]:
        from distributed import wait

        done, _ = wait(list(futures), return_when="FIRST_COMPLETED")
        return list(done)

    def close(self, cancel: bool = False) -> None:
        self.client.close()


Executor = InlineExecutor | ProcessExecutor | DaskExecutor


def make_executor(kind: str, workers: int, n_tasks: int, scheduler: str | None = None) -> Executor:
    """``local`` with ``workers`` processes (0: one per core, never more than tasks; 1: inline), or ``dask``."""
    if kind == "dask":
        if not scheduler:
            raise MtrlxError("--executor dask needs --scheduler tcp://HOST:PORT")
        return DaskExecutor(scheduler)
    if kind != "local":
        raise MtrlxError(f"unknown executor {kind!r} (known: local, dask)")
    w = max(1, min(workers or (os.cpu_count() or 1), n_tasks))
    return InlineExecutor() if w <= 1 else ProcessExecutor(w)


def run_graph(
    tasks: Sequence[Task], ctx: RunContext, executor: Executor, progress: Progress | None,
    records: list[dict[str, Any]], tracked: frozenset[Any] = frozenset(),
    on_skip: Callable[[Task], None] | None = None,
) -> None:
    """Run (or skip) every task of ``tasks`` once its inputs are made; append records as they finish."""
    producers = {t.output: i for i, t in enumerate(tasks)}
    deps = [{producers[p] for p in t.inputs if p in producers} for t in tasks]
    pending = list(range(len(tasks)))
    finished: set[int] = set()
    running: dict[Any, int] = {}
    attempts = [0] * len(tasks)
    error: BaseException | None = None

    def emit(rec: dict[str, Any]) -> None:
        if progress is not None:
            progress(rec)

    def collect(f: Any) -> BaseException | None:
        i = running.pop(f)
        try:
            rec = f.result()
        except Exception as e:
            if error is None and executor.lost_worker(e) and attempts[i] < executor.retries:
                attempts[i] += 1
                t = tasks[i]
                emit({"step": t.step, "world": t.world, "seed": t.seed, "agent": t.agent or "",
                      "output": str(t.output), "status": f"retry {attempts[i]} (worker died)"})
                remove_partial(t.output)  # the dead worker's half-written temp file, if any
                running[executor.submit(t, ctx)] = i
                return None
            return e
        records.append(rec)
        finished.add(i)
        emit(rec)
        return None

    try:
        while pending or running:
            progressed = True
            while error is None and progressed:
                progressed = False
                for i in [i for i in pending if deps[i] <= finished]:
                    pending.remove(i)
                    t = tasks[i]
                    if skippable(t, ctx.config, tracked):
                        rec = skip_record(t, ctx.code)
                        records.append(rec)
                        finished.add(i)
                        if on_skip is not None:
                            on_skip(t)
                        emit(rec)
                        progressed = True
                    else:
                        emit({"step": t.step, "world": t.world, "seed": t.seed, "agent": t.agent or "",
                              "output": str(t.output), "status": "start"})
                        f = executor.submit(t, ctx)
                        running[f] = i
                        if isinstance(executor, InlineExecutor):  # ran already: one task after another
                            error = collect(f) or error
                            progressed = True
                            break
            if not running:
                break
            for f in executor.wait(list(running)):
                error = collect(f) or error
    except BaseException:
        # Keep the records of what finished (an inline task ran when it was submitted).
        for f in list(running):
            if f.done() and not f.cancelled() and f.exception() is None:
                records.append(f.result())
        executor.close(cancel=True)
        raise
    if error is not None:
        raise error


__all__ = ["DASK_RETRIES", "LOCAL_RETRIES", "DaskExecutor", "Executor", "InlineExecutor", "ProcessExecutor", "make_executor",
           "run_graph"]
