"""What a site is made of: run directories and datasheet directories, read from their files only.

A run directory (``results.json``: ``flexbench run``) gives its rows, the per-scenario aggregates
(:func:`flexbench.report.aggregate`: mean and 95 % half-width over the seeds) and, when its scenarios
have families (a leaderboard run), the standings with 95 % intervals: the Wilson interval of each
success rate and, for both scores, the board's own bootstrap intervals (``leaderboard.csv``'s
``robustness_ci_low/high`` and ``performance_ci_low/high``, written by ``flexbench leaderboard``
from the same results) when the directory has them; otherwise the normal-approximation interval
of the robustness score (the mean of the families' rates, ``1.96 sqrt(sum p_f (1 - p_f) / n_f) /
F``) and the Student-t interval of the performance score over the nominal episodes. A datasheet directory (``datasheet.csv``: ``flexbench datasheet``)
gives its rows. Both give their figures (``figures/*.png`` with their SVG and PDF).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FlexbenchError, ResultsError
from ..report import aggregate
from ..report.aggregate import t95
from ..report.leaderboard import CSV_NAME, leaderboard_of
from ..results import read_rows
from ..scores import NOMINAL, episode_performance

__all__ = ["RunSource", "DatasheetSource", "Standings", "read_sources", "wilson", "BOOTSTRAP", "NORMAL"]


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a success rate k/n (Wilson 1927): ``(low, high)``."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return c - h, c + h


#: Where the standings' score intervals come from.
BOOTSTRAP, NORMAL = "bootstrap", "normal"


@dataclass
class Standings:
    """A leaderboard run's standings with their 95 % intervals ``(low, high)`` of both scores.

    ``source`` is :data:`BOOTSTRAP` (leaderboard.csv's intervals) or :data:`NORMAL` (the normal and
    Student-t approximations of this module, when the directory has no leaderboard.csv of these
    results)."""

    table: list
    families: list[str]
    robustness_ci: dict[str, tuple[float, float]]
    performance_ci: dict[str, tuple[float, float]]
    source: str = NORMAL


@dataclass
class RunSource:
    path: Path
    meta: dict
    rows: list[dict]
    aggregates: list[dict]
    standings: Standings | None
    figures: list[Path] = field(default_factory=list)

    @property
    def name(self) -> str:
        return str(self.meta.get("suite", self.path.name))


@dataclass
class DatasheetSource:
    path: Path
    rows: list[dict]
    figures: list[Path] = field(default_factory=list)


def _figures(path: Path) -> list[Path]:
    return sorted((path / "figures").glob("*.png")) if (path / "figures").is_dir() else []


def _board_intervals(path: Path, table: list) -> tuple[dict, dict] | None:
    """The bootstrap intervals of ``path/leaderboard.csv`` when it is the board of these standings
    (the same controllers with the same scores), else None."""
    p = path / CSV_NAME
    cols = ("controller", "robustness_score", "performance_score", "robustness_ci_low", "robustness_ci_high",
            "performance_ci_low", "performance_ci_high")
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            rows = {r.get("controller"): r for r in csv.DictReader(fh)}
        values = {c: [float(r[k]) for k in cols[1:]] for c, r in rows.items()}
    except (OSError, UnicodeDecodeError, csv.Error, KeyError, TypeError, ValueError):
        return None                     # no board, or one of an older flexbench: the approximations
    if set(values) != {s.controller for s in table}:
        return None
    for s in table:
        rob, perf = values[s.controller][:2]
        if not (math.isclose(rob, s.robustness, abs_tol=1e-12) and math.isclose(perf, s.performance, abs_tol=1e-12)):
            return None                 # a board of other results (re-run since): not these intervals
    return ({c: (v[2], v[3]) for c, v in values.items()}, {c: (v[4], v[5]) for c, v in values.items()})


def _standings(path: Path, join=()) -> Standings | None:
    try:
        meta, table, families, scales, rows = leaderboard_of(path, join)
    except FlexbenchError:
        return None                     # not a leaderboard run: the site shows its aggregates only
    board = _board_intervals(path, table)
    if board is not None:
        return Standings(table, families, board[0], board[1], BOOTSTRAP)
    rob, perf = {}, {}
    for s in table:
        var = 0.0
        for f in families:
            k, n = s.families.get(f, (0, 0))
            if n:
                p = k / n
                var += p * (1 - p) / n
        h = 1.96 * math.sqrt(var) / max(len(families), 1)
        rob[s.controller] = (s.robustness - h, s.robustness + h)
        vals = [episode_performance(r, scales[r["scenario"]]) for r in rows
                if r["controller"] == s.controller and r["family"] == NOMINAL]
        n = len(vals)
        h = t95(n) * float(np.std(vals, ddof=1)) / math.sqrt(n) if n > 1 else math.nan
        perf[s.controller] = (s.performance - h, s.performance + h)
    return Standings(table, families, rob, perf, NORMAL)


def _run(path: Path, join=()) -> RunSource:
    if join:                            # the joined board's controllers and rows (flexbench leaderboard --join)
        meta, _, _, _, rows = leaderboard_of(path, join)
    else:
        meta, rows = read_rows(path)
    return RunSource(path, meta, rows, aggregate(rows), _standings(path, join), _figures(path))


def _datasheet(path: Path) -> DatasheetSource:
    p = path / "datasheet.csv"
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ResultsError(f"{p}: unreadable ({' '.join(str(exc).split())})") from None
    if not rows or not {"controller", "pose", "delay_margin_s"} <= set(rows[0]):
        raise ResultsError(f"{p}: not a datasheet of `flexbench datasheet` (no rows with controller, pose, "
                           "delay_margin_s)")
    return DatasheetSource(path, rows, _figures(path))


def read_sources(dirs: list[Path], join=()) -> tuple[list[RunSource], list[DatasheetSource]]:
    """The run and datasheet directories among ``dirs`` (each must be one or the other); ``join``: finished
    runs whose controllers join each run's leaderboard (as ``flexbench leaderboard --join``)."""
    runs, sheets = [], []
    for d in dirs:
        if (d / "results.json").is_file():
            runs.append(_run(d, join))
        elif (d / "datasheet.csv").is_file():
            sheets.append(_datasheet(d))
        else:
            raise ResultsError(f"{d}: neither a run directory (results.json) nor a datasheet directory "
                               "(datasheet.csv); give directories written by `flexbench run` or `flexbench datasheet`")
    if not runs and not sheets:
        raise ResultsError("flexbench site: give at least one run or datasheet directory")
    return runs, sheets
