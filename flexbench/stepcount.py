"""Episode-steps done, counted while episodes run: what a long command's progress display shows
during a batch, before any of its episodes has finished.

The sampled-data loops (:mod:`flexbench.sim.loop`) call :func:`add` once per block of control
periods they finish (:data:`flexbench.sim.guards.BLOCK`, never per step) with the episode-steps of
that block. A worker process of a local pool adds them to a counter shared with its parent as well
(:func:`share`, called by the pool's initializer), which the parent reads for its display
(:meth:`flexbench.executors.ProcessExecutor.steps`). Counting reads nothing of a loop's state and
changes nothing it computes.

A unit of work adds exactly its planned episode-steps by the time it ends (:func:`unit`): an episode
that ends early (diverged, failed), or a batch whose episodes ran again on their own, is made up
for when its unit returns, so that the count of finished units is exact.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["add", "local", "share", "unit"]

_local = 0
_shared = None          # a multiprocessing Value("q") shared with the parent, in a pool's worker


def add(n: int) -> None:
    """Count ``n`` episode-steps done (a loop's finished block: its control periods x episodes)."""
    global _local
    _local += n
    if _shared is not None:
        with _shared.get_lock():
            _shared.value += n


def local() -> int:
    """Episode-steps counted in this process so far."""
    return _local


def share(counter) -> None:
    """Add this process's counts to ``counter`` too (a ``multiprocessing.Value("q")`` of the parent's
    pool), from now on; None stops it."""
    global _shared
    _shared = counter


@contextmanager
def unit(planned: int) -> Iterator[None]:
    """Around a unit of work of ``planned`` episode-steps: when it ends (even by raising), what its
    loops counted is made up to ``planned`` exactly."""
    start = _local
    try:
        yield
    finally:
        add(planned - (_local - start))
