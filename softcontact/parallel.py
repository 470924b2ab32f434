"""Where the per-log work of a stage runs: in this process, on a local process pool, or on a
Dask cluster.

A stage describes its work as one picklable task per log and one module-level function that
does a task (reads the log, computes, writes that log's partition into the stage's staging
folder) and returns a small result. :func:`run_each` runs that same function everywhere and
yields the results in task order, so the output does not depend on where it ran. A stage
with more than one round of tasks (estimate: its logs, then the run's second
classification) runs them on one :class:`Runner`, whose workers keep what they built in the
first round.

A task whose function raises, or whose worker process dies (a crash, the OOM killer), does
not stop the run: its result is ``crashed(task, reason)``, the stage's one-line failure for
that log. After a pool dies, the tasks that were in flight are run again one at a time, so
only the log that kills its worker fails.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

from softcontact.errors import UsageError

if TYPE_CHECKING:
    from concurrent.futures import Future, ProcessPoolExecutor

__all__ = ["SERIAL", "Runner", "Workers", "default_workers", "run_each"]

T = TypeVar("T")
R = TypeVar("R")

#: ``--dask`` value that starts a LocalCluster instead of connecting to a scheduler.
DASK_LOCAL = "local"
_DASK_HINT = "--dask needs the dask extra: pip install 'softcontact[dask]'"


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class Workers:
    """Where the per-log tasks run.

    ``n`` processes of a local pool (1: in this process); with ``dask`` set, the Dask
    scheduler at that address, or with ``"local"`` a LocalCluster of ``n`` workers.
    """

    n: int = 1
    dask: str | None = None

    def __post_init__(self) -> None:
        if self.n < 1:
            raise UsageError(f"--workers must be at least 1 (got {self.n})")

    @classmethod
    def from_options(cls, workers: int | None, dask: str | None) -> Workers:
        """The CLI's ``--workers`` (default: every core) and ``--dask``."""
        return cls(default_workers() if workers is None else workers, dask or None)


SERIAL = Workers()


def run_each(
    fn: Callable[[T], R],
    tasks: Sequence[T],
    workers: Workers,
    crashed: Callable[[T, str], R],
) -> Iterator[R]:
    """``fn(task)`` for every task, yielded in task order (see the module docstring), on
    workers started for these tasks alone (:class:`Runner` keeps them for more).

    Use it closed (``contextlib.closing``): closing stops the workers.
    """
    with Runner(workers) as runner:
        yield from runner.each(fn, tasks, crashed)


class Runner:
    """Where a stage's tasks run, kept open across its rounds of tasks: a local pool's
    worker processes, and what each has built for its logs (the estimator's model tables),
    serve every round, and a Dask client stays connected. A context manager; leaving it
    stops the workers."""

    def __init__(self, workers: Workers) -> None:
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None
        self._size = 0
        self._dask_stack: contextlib.ExitStack | None = None
        self._client: Any = None

    def __enter__(self) -> Runner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the pool's workers (each round has collected its tasks) and leave Dask."""
        self._drop_pool()
        if self._dask_stack is not None:
            self._dask_stack.close()
            self._dask_stack = self._client = None

    def each(
        self, fn: Callable[[T], R], tasks: Sequence[T], crashed: Callable[[T, str], R]
    ) -> Iterator[R]:
        """``fn(task)`` for every task, yielded in task order; a task that raises, or whose
        worker dies, yields ``crashed(task, reason)``. Closed before its end, it stops the
        pool's workers (a next round starts new ones)."""
        if not tasks:
            return
        if self.workers.dask:
            yield from _dask(self._dask_client(), fn, tasks, crashed)
        elif self.workers.n == 1 or (len(tasks) == 1 and self._pool is None):
            for task in tasks:
                yield _guarded(fn, task, crashed)
        else:
            yield from self._pooled(fn, tasks, crashed)

    def _live_pool(self, n: int) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool, self._size = _new_pool(n), n
        return self._pool

    def _drop_pool(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def _pooled(
        self, fn: Callable[[T], R], tasks: Sequence[T], crashed: Callable[[T, str], R]
    ) -> Iterator[R]:
        from concurrent.futures.process import BrokenProcessPool

        n = self._size if self._pool is not None else min(self.workers.n, len(tasks))
        pending = deque(range(len(tasks)))
        window: deque[tuple[int, Future]] = deque()
        try:
            while pending or window:
                pool = self._live_pool(n)
                try:
                    while pending and len(window) < 2 * n:
                        window.append((pending[0], _submit(pool, fn, tasks[pending[0]])))
                        pending.popleft()
                except BrokenProcessPool:  # it broke since the last result: the window shows why
                    if not window:
                        self._drop_pool()
                        yield _alone(fn, tasks[pending.popleft()], crashed)
                        continue
                i, fut = window.popleft()
                outcome = _outcome(fut, tasks[i], crashed)
                if outcome is not _BROKEN:
                    yield outcome
                    continue
                # The pool died: the tasks in flight are retried alone, so that only the log
                # that kills its worker fails.
                in_flight = [(i, fut), *window]
                window.clear()
                self._drop_pool()
                for j, f in in_flight:
                    got = _outcome(f, tasks[j], crashed)
                    yield _alone(fn, tasks[j], crashed) if got is _BROKEN else got
        except BaseException:  # an interrupt, or the consumer closing the generator
            if self._pool is not None:
                _stop(self._pool)
                self._pool = None
            raise

    def _dask_client(self) -> Any:
        if self._client is None:
            self._dask_stack = contextlib.ExitStack()
            try:
                self._client = _dask_connect(self._dask_stack, self.workers)
            except BaseException:
                self._dask_stack.close()
                self._dask_stack = None
                raise
        return self._client


def _reason(exc: BaseException) -> str:
    text = " ".join(str(exc).split())[:200]
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _guarded(fn: Callable[[T], R], task: T, crashed: Callable[[T, str], R]) -> R:
    try:
        return fn(task)
    except Exception as exc:
        return crashed(task, f"failed in the worker ({_reason(exc)})")


def _worker_init(parent: int) -> None:
    # Ctrl-C reaches the whole process group: the parent alone decides, and stops the pool.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # A pool's workers hold their own task queue open, so they would outlive a parent that
    # was killed (SIGKILL, the OOM killer) and wait for work for ever: they leave with it.
    threading.Thread(target=_leave_with, args=(parent,), daemon=True).start()


def _leave_with(parent: int) -> None:
    from softcontact.io.stagefolder import pid_alive

    while pid_alive(parent):
        time.sleep(1.0)
    os._exit(1)


def _new_pool(n: int) -> ProcessPoolExecutor:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    ctx = multiprocessing.get_context("forkserver")
    # The server imports the heavy modules once; each worker is a cheap fork of it.
    ctx.set_forkserver_preload(["softcontact.ingest.commands", "softcontact.estimate.commands"])
    return ProcessPoolExecutor(n, mp_context=ctx, initializer=_worker_init, initargs=(os.getpid(),))


def _submit(pool: ProcessPoolExecutor, fn: Callable[[T], R], task: T) -> Future:
    """``pool.submit``, which may start a worker: a signal that arrives meanwhile is handled
    once the worker is up, so that the stop can reach it. (Cut short, the start would leave
    a worker that nobody knows of, which fails after this process exits and prints a
    traceback.)"""
    with _signals_deferred():
        return pool.submit(fn, task)


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield  # only the main thread receives signals
        return
    got: list[int] = []
    sigs = (signal.SIGINT, signal.SIGTERM)
    old = {s: signal.signal(s, lambda signum, _frame: got.append(signum)) for s in sigs}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        if got:
            signal.raise_signal(got[0])  # now, to the handler it was meant for


def _stop(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now: its work is being thrown away (the staging folder goes with it), so
    waiting for the logs in flight would only delay the exit."""
    workers = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for w in workers:
        w.terminate()
    for w in workers:
        w.join(timeout=2.0)


_BROKEN: Any = object()


def _outcome(fut: Future, task: T, crashed: Callable[[T, str], R]) -> R:
    from concurrent.futures.process import BrokenProcessPool

    try:
        return fut.result()
    except BrokenProcessPool:
        return _BROKEN
    except Exception as exc:
        return crashed(task, f"failed in the worker ({_reason(exc)})")


def _alone(fn: Callable[[T], R], task: T, crashed: Callable[[T, str], R]) -> R:
    pool = _new_pool(1)
    try:
        got = _outcome(_submit(pool, fn, task), task, crashed)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    if got is _BROKEN:
        return crashed(task, "its worker process died (crashed or was killed)")
    return got


def _dask_connect(stack: contextlib.ExitStack, workers: Workers) -> Any:
    """A Dask client on ``stack``: of a LocalCluster started there (``--dask local``), or
    connected to the scheduler at ``workers.dask``."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise UsageError(_DASK_HINT) from None
    if workers.dask == DASK_LOCAL:
        import logging

        cluster = stack.enter_context(
            LocalCluster(
                n_workers=workers.n,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=":0",
                silence_logs=logging.ERROR,
            )
        )
        return stack.enter_context(Client(cluster))
    try:
        return stack.enter_context(Client(workers.dask, timeout="10s"))
    except (OSError, TimeoutError) as exc:
        raise UsageError(
            f"--dask {workers.dask}: cannot reach the scheduler ({_reason(exc)})"
        ) from None


def _dask(
    client: Any, fn: Callable[[T], R], tasks: Sequence[T], crashed: Callable[[T, str], R]
) -> Iterator[R]:
    futures = client.map(fn, list(tasks), pure=False)
    try:
        for task, fut in zip(tasks, futures, strict=True):
            try:
                yield fut.result()
            except Exception as exc:  # the task raised, or killed its workers
                yield crashed(task, f"failed in the worker ({_reason(exc)})")
    finally:
        client.cancel(futures)
