"""Executors: where a suite's episodes run. One small interface, so another engine can be added.

``Executor.run(fn, tasks)`` yields ``(task, result)`` pairs as the tasks finish, in any order; the
caller puts rows back in the suite's canonical order, so results never depend on the executor or
the number of workers. A worker process that dies yields ``(task, WorkerCrash(...))`` for its task
and the others go on.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import threading
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, Protocol

from .errors import ScenarioError

__all__ = ["Executor", "SerialExecutor", "ProcessExecutor", "RayExecutor", "WorkerCrash", "make_executor",
           "EXECUTORS"]

EXECUTORS = ("process", "serial", "ray")


@dataclass
class WorkerCrash:
    """The result of a task whose worker process died."""

    message: str


class Executor(Protocol):
    """Runs ``fn(task)`` for every task; yields ``(task, result)`` as they finish."""

    jobs: int

    def run(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[tuple[Any, Any]]:
        ...

    def close(self) -> None:
        ...


class SerialExecutor:
    """In this process, one task after the other."""

    jobs = 1

    def run(self, fn, tasks):
        for task in tasks:
            yield task, fn(task)

    def close(self) -> None:
        pass


def _worker_init() -> None:
    # One thread per worker: the cores are the pool's, not BLAS's.
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"


class ProcessExecutor:
    """A local process pool of ``jobs`` workers.

    Workers are forked when this process runs a single thread (they start at once, with the modules
    already imported), else started by a fork server (``spawn`` off POSIX): forking a process with
    threads is unsafe.
    """

    def __init__(self, jobs: int) -> None:
        self.jobs = max(1, int(jobs))
        if os.name != "posix":
            method = "spawn"
        else:
            method = "fork" if threading.active_count() == 1 else "forkserver"
        self._ctx = multiprocessing.get_context(method)
        self._pool: cf.ProcessPoolExecutor | None = None

    def _new_pool(self, workers: int) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(max_workers=workers, mp_context=self._ctx, initializer=_worker_init)

    def run(self, fn, tasks):
        queue = deque(tasks)
        window = 4 * self.jobs
        while queue:
            self._pool = pool = self._new_pool(self.jobs)
            in_flight: dict[cf.Future, Any] = {}
            suspects: list[Any] = []
            try:
                while (queue or in_flight) and not suspects:
                    while queue and len(in_flight) < window:
                        t = queue.popleft()
                        in_flight[pool.submit(fn, t)] = t
                    done, _ = cf.wait(in_flight, return_when=cf.FIRST_COMPLETED)
                    for fut in done:
                        t = in_flight.pop(fut)
                        try:
                            result = fut.result()
                        except cf.process.BrokenProcessPool:
                            suspects.append(t)
                            continue
                        yield t, result
            finally:
                pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None
            if suspects:
                # A worker died and took the pool with it, and every task in flight. Run those one
                # by one in fresh one-worker pools: the task that kills its worker is marked, the
                # others give their results; then the queue goes on in a new pool.
                for t in suspects + list(in_flight.values()):
                    yield t, self._isolated(fn, t)

    def _isolated(self, fn, task):
        pool = self._new_pool(1)
        try:
            return pool.submit(fn, task).result()
        except cf.process.BrokenProcessPool:
            return WorkerCrash("worker process crashed while running this episode")
        finally:
            pool.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor:
    """Tasks as Ray remote functions, on the cluster at ``address`` or on a local Ray instance."""

    def __init__(self, jobs: int, address: str | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise ScenarioError("--executor ray needs Ray: pip install 'flexbench[ray]'") from None
        self._ray = ray
        self.jobs = max(1, int(jobs))
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address:
                ray.init(address=address, **kwargs)
            else:
                ray.init(num_cpus=self.jobs, **kwargs)
            self._owns = True
        else:
            self._owns = False

    def run(self, fn, tasks):
        ray = self._ray
        remote = ray.remote(max_retries=0)(fn)
        pending = list(tasks)
        refs: dict[Any, Any] = {}
        window = 4 * self.jobs
        while pending or refs:
            while pending and len(refs) < window:
                t = pending.pop(0)
                refs[remote.remote(t)] = t
            done, _ = ray.wait(list(refs), num_returns=1)
            for r in done:
                t = refs.pop(r)
                try:
                    yield t, ray.get(r)
                except ray.exceptions.RayError as exc:
                    yield t, WorkerCrash(f"Ray worker failed: {type(exc).__name__}")

    def close(self) -> None:
        if self._owns:
            self._ray.shutdown()


def make_executor(name: str, jobs: int, address: str | None = None) -> Executor:
    """An executor by name: ``process`` (default), ``serial`` or ``ray``."""
    if name == "serial" or (name == "process" and jobs <= 1):
        return SerialExecutor()
    if name == "process":
        return ProcessExecutor(jobs)
    if name == "ray":
        return RayExecutor(jobs, address)
    raise ScenarioError(f"--executor {name!r}: allowed: {', '.join(EXECUTORS)}")
