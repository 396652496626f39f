"""Pluggable executors for campaign runs: one interface, three engines.

``make_executor(kind, workers, address)`` returns a context manager with
``imap_unordered(fn, items)`` yielding ``(item, fn(item))`` as runs finish:

- ``local``: ``concurrent.futures.ProcessPoolExecutor`` (spawned processes: no inherited
  threads or locks, the same start method on every platform; each worker exits when the
  campaign process dies, `watch_parent`);
- ``inline``: this process, one run after another (debugging, profiling, tiny tests);
- ``dask``: Dask distributed (optional extra ``cluster``): ``Client(address)`` for an existing
  scheduler, or a ``LocalCluster`` of ``workers`` single-threaded worker processes.

``fn`` must be a picklable top-level function (the campaign's run function). An exception
raised by ``fn`` itself (not one it turns into a record) is re-raised as ExecutorError, after
the results already yielded have been consumed, so a campaign keeps every finished run.
"""
from __future__ import annotations

import multiprocessing
import os
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Callable, Iterable, Iterator

from kinorrt.errors import KinorrtError


class ExecutorError(KinorrtError, RuntimeError):
    """A run could not be executed (worker died, cluster unreachable, ...)."""


PARENT_POLL = 0.5     # seconds between a worker's checks that its parent is alive


def _exit_when_orphaned(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_POLL)
    os._exit(1)          # the campaign process died (even by SIGKILL): stop, unflushed


def watch_parent(parent: int) -> None:
    """Worker initializer: a daemon thread ends the worker when its parent process is gone
    (then the pool's resource tracker, whose last users were the workers, exits too)."""
    threading.Thread(target=_exit_when_orphaned, args=(parent,), daemon=True,
                     name="kinorrt-parent-watch").start()


class InlineExecutor:
    def __init__(self, workers: int = 1, address: str = ""):
        self.workers = 1

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def imap_unordered(self, fn: Callable, items: Iterable) -> Iterator[tuple[Any, Any]]:
        for item in items:
            yield item, fn(item)


class LocalExecutor:
    """Worker processes on this machine. At most 2 * workers runs are queued at once, so a
    Ctrl-C does not leave a long backlog to cancel."""

    def __init__(self, workers: int, address: str = ""):
        self.workers = max(1, int(workers))
        self.pool: ProcessPoolExecutor | None = None

    def __enter__(self):
        self.pool = ProcessPoolExecutor(max_workers=self.workers,
                                        mp_context=multiprocessing.get_context("spawn"),
                                        initializer=watch_parent, initargs=(os.getpid(),))
        return self

    def __exit__(self, exc_type, *exc):
        self.pool.shutdown(wait=exc_type is None, cancel_futures=True)
        return False

    def imap_unordered(self, fn: Callable, items: Iterable) -> Iterator[tuple[Any, Any]]:
        pending = {}
        it = iter(items)
        while True:
            while len(pending) < 2 * self.workers:
                try:
                    item = next(it)
                except StopIteration:
                    break
                pending[self.pool.submit(fn, item)] = item
            if not pending:
                return
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                item = pending.pop(fut)
                try:
                    result = fut.result()
                except Exception as exc:
                    raise ExecutorError(f"run {item!r} failed in a worker: {exc!r}; finished "
                                        f"runs are saved, rerun with --resume") from exc
                yield item, result


class DaskExecutor:
    """Dask distributed: the same run function on a cluster's workers."""

    def __init__(self, workers: int, address: str = ""):
        try:
            import distributed  # noqa: F401
        except ImportError as exc:
            raise ExecutorError("executor 'dask' needs the optional extra: "
                                "pip install 'kinorrt[cluster]'") from exc
        self.workers = max(1, int(workers))
        self.address = address
        self.cluster = None
        self.client = None

    def __enter__(self):
        from distributed import Client, LocalCluster
        try:
            if self.address:
                self.client = Client(self.address, timeout="30s")
            else:
                self.cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1,
                                            processes=True, dashboard_address=None)
                self.client = Client(self.cluster)
        except (OSError, TimeoutError) as exc:
            self.__exit__(None)
            raise ExecutorError(f"cannot reach the Dask scheduler at {self.address!r}: "
                                f"{exc}") from exc
        return self

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False

    def imap_unordered(self, fn: Callable, items: Iterable) -> Iterator[tuple[Any, Any]]:
        from distributed import as_completed
        items = list(items)
        futures = {}
        for item in items:
            futures[self.client.submit(fn, item, pure=False)] = item
        try:
            for fut in as_completed(list(futures)):
                item = futures[fut]
                if fut.status != "finished":
                    raise ExecutorError(f"run {item!r} failed on the cluster: "
                                        f"{fut.exception()!r}; finished runs are saved, rerun "
                                        f"with --resume")
                yield item, fut.result()
        finally:
            self.client.cancel([f for f in futures if not f.done()])


ENGINES = {"local": LocalExecutor, "inline": InlineExecutor, "dask": DaskExecutor}


def make_executor(kind: str, workers: int, address: str = ""):
    if kind not in ENGINES:
        raise ExecutorError(f"unknown executor {kind!r}; known: {sorted(ENGINES)}")
    return ENGINES[kind](workers, address)
