"""A user's interrupt (Ctrl-C, SIGTERM) versus a ``KeyboardInterrupt`` raised by controller code.

The command line installs :func:`handler` for SIGINT and SIGTERM: it marks the interrupt as the
user's (:func:`requested`) and raises ``KeyboardInterrupt``, which stops the run and keeps the finished
episodes. A ``KeyboardInterrupt`` that a controller raises itself, with no signal behind it, is that
controller's failure: the harness records its episode as ``error`` and the run goes on.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["requested", "request", "clear", "handler", "install", "deferred"]

_requested = False


def request() -> None:
    """Mark that the user asked to stop."""
    global _requested
    _requested = True


def requested() -> bool:
    """Whether the user asked to stop (a signal arrived) since the last :func:`clear`."""
    return _requested


def clear() -> None:
    global _requested
    _requested = False


def handler(signum, frame) -> None:
    """Signal handler: the user's interrupt, raised as ``KeyboardInterrupt`` where the program is, or
    at the end of the :func:`deferred` section it arrives in."""
    global _pending
    request()
    if _deferring:
        _pending = True
        return
    raise KeyboardInterrupt


_deferring = 0
_pending = False


@contextmanager
def deferred() -> Iterator[None]:
    """A section that the user's interrupt does not cut in two: a signal that arrives inside it raises
    its ``KeyboardInterrupt`` when the section ends (e.g. a journal line and the row in memory are
    both recorded, or neither)."""
    global _deferring, _pending
    _deferring += 1
    try:
        yield
    finally:
        _deferring -= 1
    if not _deferring and _pending:
        _pending = False
        raise KeyboardInterrupt


def install() -> Callable[[], None]:
    """Install :func:`handler` for SIGINT and SIGTERM (main thread only); returns a function that
    restores the previous handlers."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for s, h in previous.items():
            signal.signal(s, h)

    return restore
