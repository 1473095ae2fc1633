"""Drawn figures saved side by side: each figure's files (:func:`flexbench.report.figures.save`: PNG,
SVG and PDF) written in a worker process of a small local pool, several figures at once
(:class:`Saver`).

Saving is most of a figure's cost (laying it out and rendering it three times, the PDF's font
subsetting); drawing it (making its artists and caption) is cheap and stays with the caller, which
needs the caption. A figure travels to its worker pickled (matplotlib figures pickle with their
data), and the files are the same bytes as :func:`save` writes in the caller's process
(tests/test_saving.py).
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import pickle
from collections.abc import Sequence
from pathlib import Path

from .figures import Drawn, close, save

__all__ = ["save_all", "save_figures", "Saver"]


def _save_pickled(blob: bytes, fig_dir: str) -> list[Path]:
    return save(pickle.loads(blob), Path(fig_dir))


class Saver:
    """Drawn figures saved by a pool of workers: :meth:`submit` hands each to a worker of a pool
    started at the first one, :meth:`results` waits for them. A context manager (its pool ends with
    it). Draw the figures before the first :meth:`submit`: one drawn after the pool has forked can be
    laid out differently in its SVG and PDF (matplotlib's per-process state; seen in 1 of 7 paper
    runs), so its bytes would depend on the timing.

    Parameters
    ----------
    fig_dir : Path
    jobs : int, optional
        Worker processes (default: the machine's cores); with one each figure is saved at once, here.
    """

    def __init__(self, fig_dir: Path, jobs: int | None = None) -> None:
        self.fig_dir = Path(fig_dir)
        self.jobs = jobs if jobs is not None else os.cpu_count() or 1
        self._pool: cf.ProcessPoolExecutor | None = None
        self._pending: list[tuple[bytes | None, object]] = []     # (pickled figure, future), or (None, result)

    def submit(self, drawn: Drawn) -> None:
        """Save ``drawn`` (as :func:`save` does) and close it; its result comes from :meth:`results`."""
        if self.jobs <= 1:
            self._pending.append((None, _attempt(save, drawn, self.fig_dir)))
            return
        blob = pickle.dumps(drawn, protocol=pickle.HIGHEST_PROTOCOL)
        close(drawn)
        if self._pool is None:
            from ..executors import worker_pool

            self._pool = worker_pool(self.jobs)
        try:
            self._pending.append((blob, self._pool.submit(_save_pickled, blob, str(self.fig_dir))))
        except cf.process.BrokenProcessPool:         # a worker died since: this figure is saved here
            self._pending.append((None, _attempt(_save_pickled, blob, str(self.fig_dir))))

    def results(self) -> list[list[Path] | Exception]:
        """Per figure submitted since the last call, in order: its files, or the exception its saving
        raised (the other figures are saved all the same)."""
        pending, self._pending = self._pending, []
        results: list[list[Path] | Exception] = []
        for blob, fut in pending:
            if blob is None:
                results.append(fut)          # type: ignore[arg-type]
                continue
            try:
                results.append(fut.result())  # type: ignore[attr-defined]
            except cf.process.BrokenProcessPool:     # a worker died: this figure is saved here
                results.append(_attempt(_save_pickled, blob, str(self.fig_dir)))
            except Exception as exc:  # noqa: BLE001  (the figure's saving raised in the worker)
                results.append(exc)
        return results

    def close(self) -> None:
        """End the pool (the figures not collected yet are still saved)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __enter__(self) -> Saver:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def save_all(drawns: Sequence[Drawn], fig_dir: Path, jobs: int | None = None) -> list[list[Path] | Exception]:
    """Save every figure of ``drawns`` into ``fig_dir`` (each as :func:`save` does) and close it.

    Parameters
    ----------
    drawns : sequence of Drawn
    fig_dir : Path
    jobs : int, optional
        Worker processes (default: the machine's cores); at most one per figure. With one (or one
        figure) the figures are saved here, one after the other.

    Returns
    -------
    list
        Per figure, in order: its files (as :func:`save` returns them), or the exception its saving
        raised (the other figures are saved all the same).
    """
    with Saver(fig_dir, min(len(drawns), jobs if jobs is not None else os.cpu_count() or 1)) as saver:
        for d in drawns:
            saver.submit(d)
        return saver.results()


def save_figures(drawns: Sequence[Drawn], fig_dir: Path, jobs: int | None = None) -> list[list[Path]]:
    """:func:`save_all`, raising the first failure (after every figure was attempted)."""
    results = save_all(drawns, fig_dir, jobs)
    for res in results:
        if isinstance(res, Exception):
            raise res
    return results  # type: ignore[return-value]


def _attempt(fn, *args) -> list[Path] | Exception:
    try:
        return fn(*args)
    except Exception as exc:  # noqa: BLE001  (returned to the caller, which states it)
        return exc
