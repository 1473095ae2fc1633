"""Drawn figures saved side by side: each figure's files (:func:`flexbench.report.figures.save`: PNG,
SVG and PDF) written in a worker process of a small local pool, several figures at once.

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

__all__ = ["save_all", "save_figures"]


def _save_pickled(blob: bytes, fig_dir: str) -> list[Path]:
    return save(pickle.loads(blob), Path(fig_dir))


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
    jobs = min(len(drawns), jobs if jobs is not None else os.cpu_count() or 1)
    if jobs <= 1:
        return [_attempt(save, d, fig_dir) for d in drawns]
    from ..executors import worker_pool

    blobs = []
    for d in drawns:
        blobs.append(pickle.dumps(d, protocol=pickle.HIGHEST_PROTOCOL))
        close(d)
    results: list[list[Path] | Exception] = []
    with worker_pool(jobs) as pool:
        futures = [pool.submit(_save_pickled, b, str(fig_dir)) for b in blobs]
        for b, fut in zip(blobs, futures):
            try:
                results.append(fut.result())
            except cf.process.BrokenProcessPool:     # a worker died: this figure is saved here
                results.append(_attempt(_save_pickled, b, str(fig_dir)))
            except Exception as exc:  # noqa: BLE001  (the figure's saving raised in the worker)
                results.append(exc)
    return results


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
