"""Executors: where a suite's episodes run. One small interface, so another engine can be added.

``Executor.run(fn, tasks)`` yields ``(task, result)`` pairs as the tasks finish, in any order (and
``(None, None)`` now and then while nothing finishes, so that the caller can show progress); the
caller puts rows back in the suite's canonical order, so results never depend on the executor or
the number of workers. A worker process that dies (``os._exit``, a crash in C code) or a task that
raises yields ``(task, WorkerCrash(...))`` for that task and the others go on.

* ``process`` (the default, also for one worker): a local pool of worker processes. Workers die
  with their parent: a parent-death signal (Linux) and a watchdog thread on the parent's pid.
* ``serial``: one task after the other, in the tasks' order, in one worker process (a controller that
  ends its process is recorded, as with ``process``).
* ``ray``: Ray remote tasks on a cluster or a local Ray instance.
"""

from __future__ import annotations

import concurrent.futures as cf
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Protocol

from . import stepcount
from .errors import FlexbenchError, ScenarioError

__all__ = ["DEFAULT_BATCH", "Executor", "SerialExecutor", "ProcessExecutor", "RayExecutor", "WorkerCrash", "make_executor",
           "EXECUTORS", "pool_context", "worker_pool"]

EXECUTORS = ("process", "serial", "ray")
#: Default episodes per unit of work (``--batch``, :func:`flexbench.tasks.make_batches`); the
#: measurement behind it is in docs/performance.md.
DEFAULT_BATCH = 32


@dataclass
class WorkerCrash:
    """The result of a task whose worker process died, or whose function raised."""

    message: str


class Executor(Protocol):
    """Runs ``fn(task)`` for every task; yields ``(task, result)`` as they finish."""

    jobs: int

    def run(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[tuple[Any, Any]]:
        ...

    def running(self) -> tuple[int, float]:
        """``(tasks running now, seconds the oldest of them has run)``."""
        ...

    def steps(self) -> int | None:
        """Episode-steps its workers have counted so far (:mod:`flexbench.stepcount`), or None when
        it cannot tell (then only finished tasks show progress)."""
        ...

    def close(self) -> None:
        ...


def _failure(exc: BaseException) -> WorkerCrash:
    return WorkerCrash(f"the episode's worker raised {type(exc).__name__}: {' '.join(str(exc).split())[:300]}")


def _set_parent_death_signal() -> None:
    """Ask Linux to SIGKILL this process when its parent dies (prctl PR_SET_PDEATHSIG)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)   # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _watch_parent(pid: int, period: float = 0.5) -> None:
    """Exit this worker when the process ``pid`` is gone (a fork server in between, or no prctl)."""

    def watch() -> None:
        while True:
            time.sleep(period)
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                os._exit(1)
            except PermissionError:   # pid reused by someone else's process: the parent is gone
                os._exit(1)

    threading.Thread(target=watch, name="flexbench-parent-watchdog", daemon=True).start()


#: The last scan of :func:`_openblas_calls` per kind, with ``len(sys.modules)`` at that time: a new
#: library comes with an import, and the scan (the process's memory map) costs milliseconds.
_OPENBLAS_CALLS: dict[str, tuple[int, list]] = {}


def _openblas_calls(kind: str) -> list:
    """``openblas_<kind>_num_threads`` of every OpenBLAS loaded in this process (numpy's and scipy's
    each bring one), as ctypes functions; empty off Linux."""
    if not sys.platform.startswith("linux"):
        return []
    cached = _OPENBLAS_CALLS.get(kind)
    if cached is not None and cached[0] == len(sys.modules):
        return cached[1]
    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower() and line.rstrip().endswith(".so")}
    except OSError:
        return []
    found = []
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for sym in (f"scipy_openblas_{kind}_num_threads64_", f"scipy_openblas_{kind}_num_threads",
                    f"openblas_{kind}_num_threads64_", f"openblas_{kind}_num_threads"):
            fn = getattr(lib, sym, None)
            if fn is not None:
                found.append(fn)
                break
    _OPENBLAS_CALLS[kind] = (len(sys.modules), found)
    return found


def limit_blas_threads(n: int = 1) -> int:
    """Set the thread count of every OpenBLAS already loaded in this process (numpy's and scipy's);
    returns how many were set. A forked worker inherits its parent's BLAS thread pools, which the
    ``*_NUM_THREADS`` variables no longer change; tiny LAPACK calls (an LQR design's Riccati solve)
    run ~10x slower on a busy machine with threads that wait for a core."""
    setters = _openblas_calls("set")
    for fn in setters:
        fn(int(n))
    return len(setters)


def blas_threads() -> list[int]:
    """The thread count of every OpenBLAS loaded in this process (empty off Linux)."""
    return [int(fn()) for fn in _openblas_calls("get")]


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Every loaded OpenBLAS on one thread inside the block, its count restored after. For a
    controller's set-up LAPACK (a Riccati solve) in a process that has more: after a threaded call
    OpenBLAS's idle threads spin before they sleep, taking a core from the control steps that follow."""
    setters, before = _openblas_calls("set"), blas_threads()
    if len(before) != len(setters):
        before = []
    for fn in setters:
        fn(1)
    try:
        yield
    finally:
        for fn, k in zip(setters, before):
            fn(int(k))


def _worker_init(parent_pid: int, counter=None) -> None:
    # Episode-steps done, for the parent's progress display (flexbench.stepcount).
    stepcount.share(counter)
    # One thread per worker: the cores are the pool's, not BLAS's.
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    limit_blas_threads(1)
    # The parent handles the user's Ctrl-C and stops the workers (SIGTERM ends one quietly); a
    # worker must not raise the parent's KeyboardInterrupt handler inherited through fork.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _set_parent_death_signal()
    if os.getppid() != parent_pid and not _alive(parent_pid):
        os._exit(1)               # the parent died before the signal was armed
    _watch_parent(parent_pid)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def pool_context():
    """The multiprocessing context of a local pool: ``fork`` when this process runs a single thread
    (workers start at once, with the modules already imported), else a fork server (``spawn`` off
    POSIX): forking a process with threads is unsafe."""
    if os.name != "posix":
        return multiprocessing.get_context("spawn")
    return multiprocessing.get_context("fork" if threading.active_count() == 1 else "forkserver")


def worker_pool(workers: int, ctx=None, counter=None) -> cf.ProcessPoolExecutor:
    """A pool of ``workers`` processes set up as the process executor's are: one BLAS thread each,
    the user's Ctrl-C left to this process, ended when this process dies; ``counter``: a
    ``ctx.Value("q")`` that the workers add their episode-steps to (:func:`flexbench.stepcount.share`)."""
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx or pool_context(), initializer=_worker_init,
                                  initargs=(os.getpid(), counter))


class ProcessExecutor:
    """A local process pool of ``jobs`` workers (one worker isolates episodes from the run too),
    started as :func:`pool_context` says."""

    #: Seconds without a finished task after which :meth:`run` yields a heartbeat ``(None, None)``.
    heartbeat = 0.5

    def __init__(self, jobs: int) -> None:
        self.jobs = max(1, int(jobs))
        self._ctx = pool_context()
        self._counter = self._ctx.Value("q", 0)      # episode-steps of every pool of this executor
        self._pool: cf.ProcessPoolExecutor | None = None
        self._window = 4 * self.jobs            # tasks submitted ahead of the results
        self._in_flight: dict[cf.Future, Any] = {}
        self._since: dict[cf.Future, float] = {}

    def _new_pool(self, workers: int) -> cf.ProcessPoolExecutor:
        return worker_pool(workers, self._ctx, self._counter)

    def steps(self) -> int:
        with self._counter.get_lock():
            return self._counter.value

    def running(self) -> tuple[int, float]:
        now = time.monotonic()
        ages = []
        for fut in list(self._in_flight):
            if fut.running():
                ages.append(now - self._since.setdefault(fut, now))
        return len(ages), max(ages, default=0.0)

    def run(self, fn, tasks):
        queue = deque(tasks)
        window = self._window
        while queue:
            self._pool = pool = self._new_pool(self.jobs)
            self._in_flight = in_flight = {}
            self._since = {}
            suspects: list[Any] = []
            try:
                broken = False
                while (queue or in_flight) and not suspects and not broken:
                    while queue and len(in_flight) < window:
                        t = queue.popleft()
                        try:
                            in_flight[pool.submit(fn, t)] = t
                        except cf.process.BrokenProcessPool:   # a worker died since the last wait
                            queue.appendleft(t)
                            broken = True
                            break
                    if broken:
                        break
                    done, _ = cf.wait(in_flight, timeout=self.heartbeat, return_when=cf.FIRST_COMPLETED)
                    if not done:
                        yield None, None          # a heartbeat: nothing finished for a while
                    for fut in done:
                        t = in_flight.pop(fut)
                        self._since.pop(fut, None)
                        try:
                            result = fut.result()
                        except cf.process.BrokenProcessPool:
                            suspects.append(t)
                            continue
                        except Exception as exc:  # noqa: BLE001  (the task's function raised)
                            result = _failure(exc)
                        yield t, result
            except BaseException:
                # Interrupted: stop at once (the episodes in flight are lost; their rows are not written).
                self._abandon(pool)
                raise
            else:
                pool.shutdown(wait=True, cancel_futures=True)
            finally:
                self._pool = None
            if suspects or broken:
                # A worker died and took the pool with it, and every task in flight. Run those one
                # by one in fresh one-worker pools: the task that kills its worker is marked, the
                # others give their results; then the queue goes on in a new pool.
                pending = suspects + list(in_flight.values())
                self._in_flight = {}
                for t in pending:
                    yield t, self._isolated(fn, t)

    @staticmethod
    def _abandon(pool: cf.ProcessPoolExecutor) -> None:
        """Shut a pool down without waiting for its tasks: its workers are terminated."""
        processes = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            if p.is_alive():
                p.terminate()
        for p in processes:
            p.join(timeout=5)

    def _isolated(self, fn, task):
        pool = self._new_pool(1)
        try:
            fut = pool.submit(fn, task)
            self._in_flight = {fut: task}
            return fut.result()
        except cf.process.BrokenProcessPool:
            return WorkerCrash("worker process crashed while running this episode (it exited or was killed)")
        except Exception as exc:  # noqa: BLE001
            return _failure(exc)
        finally:
            self._in_flight = {}
            self._abandon(pool)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


class SerialExecutor(ProcessExecutor):
    """One task after the other, in the order given, in one worker process: a task that ends its
    process (``os._exit``, a signal, the kernel's OOM killer) is recorded as the process executor
    records it, and the run goes on."""

    def __init__(self) -> None:
        super().__init__(1)
        self._window = 1


#: How long ``--address`` may take to answer a TCP connection (s) before the run is refused.
RAY_CONNECT_TIMEOUT = 5.0


def _check_ray_address(address: str) -> None:
    """Refuse a ``host:port`` where nothing accepts a connection within :data:`RAY_CONNECT_TIMEOUT`
    (``ray.init`` itself retries for minutes). ``auto`` and other forms are left to Ray."""
    import socket

    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        return
    try:
        with socket.create_connection((host.strip("[]") or "127.0.0.1", int(port)), timeout=RAY_CONNECT_TIMEOUT):
            pass
    except (OSError, ValueError, OverflowError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc) or type(exc).__name__
        raise ScenarioError(f"--address {address}: no Ray cluster answers there ({reason}, within "
                            f"{RAY_CONNECT_TIMEOUT:g} s); start one with `ray start --head` or leave --address out") from None


class RayExecutor:
    """Tasks as Ray remote functions, on the cluster at ``address`` or on a local Ray instance."""

    def __init__(self, jobs: int, address: str | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise ScenarioError("--executor ray needs Ray: pip install 'flexbench[ray]'") from None
        self._ray = ray
        self.jobs = max(1, int(jobs))
        self._refs: dict[Any, Any] = {}
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            try:
                if address:
                    _check_ray_address(address)
                    ray.init(address=address, **kwargs)
                else:
                    ray.init(num_cpus=self.jobs, **kwargs)
            except FlexbenchError:
                raise
            except Exception as exc:  # noqa: BLE001  (Ray's own errors: one line, not its traceback)
                where = f"--address {address}" if address else "--executor ray"
                raise ScenarioError(f"{where}: Ray did not start: {' '.join(str(exc).split())[:300]}") from None
            self._owns = True
        else:
            self._owns = False

    def running(self) -> tuple[int, float]:
        return min(len(self._refs), self.jobs), 0.0

    def steps(self) -> None:
        return None                 # remote workers count for themselves only

    def run(self, fn, tasks):
        ray = self._ray
        remote = ray.remote(max_retries=0)(fn)
        pending = list(tasks)
        self._refs = refs = {}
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
    if name == "serial":
        return SerialExecutor()
    if name == "process":
        return ProcessExecutor(jobs)
    if name == "ray":
        return RayExecutor(jobs, address)
    raise ScenarioError(f"--executor {name!r}: allowed: {', '.join(EXECUTORS)}")
