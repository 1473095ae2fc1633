"""Statistics and diagnosis of the leaderboard's scores (flexbench.scores), from results rows alone:
bootstrap confidence intervals of both scores, rank groups, the critical level of each sweep and
the count of failed episodes by cause. docs/leaderboard.md gives the definitions.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .scores import (CAUSE_NAMES, NOMINAL, PERFORMANCE, SUCCESS, Criterion, Scale, episode_performance,
                     failure_causes, success)

__all__ = ["Intervals", "bootstrap_intervals", "bootstrap_replicates", "percentile_intervals", "rank_groups",
           "critical_levels", "failure_counts", "BOOTSTRAP_SAMPLES", "base_name", "SweepSide", "sweep_sides", "passes",
           "point_rates", "grid_passed"]

#: Bootstrap replicates of :func:`bootstrap_intervals`.
BOOTSTRAP_SAMPLES = 2000


@dataclass(frozen=True)
class Intervals:
    """A controller's bootstrap intervals (percentile, ``level`` two-sided)."""

    robustness: tuple[float, float]
    performance: tuple[float, float]


def base_name(scenario: str) -> str:
    """The sweep a scenario belongs to: its name before ``[`` (``link-mass[link_mass_ratio=0.5]`` ->
    ``link-mass``)."""
    return scenario.split("[", 1)[0]


def _seed_index(row: Mapping) -> int:
    v = row.get("seed_index")
    return int(v) if isinstance(v, (int, np.integer)) and not isinstance(v, bool) else int(row["seed"])


def _grids(rows: Sequence[Mapping], scales: Mapping[str, Scale], controllers: Sequence[str], seeds: list[int],
           thresholds) -> dict[str, np.ndarray]:
    """Per family: success as an array (controller, scenario, seed) of 0/1 (NaN where missing)."""
    fams: dict[str, list[str]] = {}
    for r in rows:
        if r["family"] != NOMINAL:
            fams.setdefault(r["family"], [])
            if r["scenario"] not in fams[r["family"]]:
                fams[r["family"]].append(r["scenario"])
    ci = {c: i for i, c in enumerate(controllers)}
    si = {s: i for i, s in enumerate(seeds)}
    out = {}
    for f, scen in fams.items():
        sc = {s: i for i, s in enumerate(scen)}
        g = np.full((len(controllers), len(scen), len(seeds)), np.nan)
        for r in rows:
            if r["family"] == f and r["controller"] in ci:
                g[ci[r["controller"]], sc[r["scenario"]], si[_seed_index(r)]] = success(r, scales[r["scenario"]],
                                                                                         thresholds)
        out[f] = g
    return out


def _counts(n: int, draws: np.ndarray) -> np.ndarray:
    """(B, n) how often each index was drawn in each replicate."""
    w = np.zeros((draws.shape[0], n))
    np.add.at(w, (np.arange(draws.shape[0])[:, None], draws), 1.0)
    return w


def bootstrap_intervals(rows: Sequence[Mapping], scales: Mapping[str, Scale], controllers: Sequence[str],
                        samples: int = BOOTSTRAP_SAMPLES, seed: int = 0, level: float = 0.95,
                        criteria: Sequence[Criterion] = PERFORMANCE,
                        thresholds: Mapping[str, tuple[float, str]] = SUCCESS) -> dict[str, Intervals]:
    """Percentile bootstrap intervals of each controller's robustness and performance score
    (:func:`bootstrap_replicates`)."""
    rob, perf = bootstrap_replicates(rows, scales, controllers, samples, seed, criteria, thresholds)
    return percentile_intervals(rob, perf, controllers, level)


def percentile_intervals(rob: np.ndarray, perf: np.ndarray, controllers: Sequence[str],
                         level: float = 0.95) -> dict[str, Intervals]:
    """Percentile intervals from replicates of shape (B, controllers)."""
    q = [(1 - level) / 2 * 100, (1 + level) / 2 * 100]
    out = {}
    for i, c in enumerate(controllers):
        r_lo, r_hi = np.percentile(rob[:, i], q)
        p_lo, p_hi = np.percentile(perf[:, i], q)
        out[c] = Intervals((float(r_lo), float(r_hi)), (float(p_lo), float(p_hi)))
    return out


def bootstrap_replicates(rows: Sequence[Mapping], scales: Mapping[str, Scale], controllers: Sequence[str],
                         samples: int = BOOTSTRAP_SAMPLES, seed: int = 0,
                         criteria: Sequence[Criterion] = PERFORMANCE,
                         thresholds: Mapping[str, tuple[float, str]] = SUCCESS) -> tuple[np.ndarray, np.ndarray]:
    """Bootstrap replicates of each controller's robustness and performance score, two arrays of
    shape (samples, controllers).

    Each replicate resamples, with replacement, the seeds (the same draw for every scenario and
    controller: a seed is a common random number of the suite) and, per family, the family's
    scenarios (its sweep points; the same draw for every controller), and recomputes both scores
    exactly as :func:`flexbench.scores.standings` does (equal-weight mean of the families' success
    rates; mean of the nominal episodes' performance over the drawn seeds). The draws come from
    ``numpy.random.default_rng(seed)``: the same rows give the same intervals.
    """
    seeds = sorted({_seed_index(r) for r in rows})
    rng = np.random.default_rng(seed)
    B, S = samples, len(seeds)
    w_seed = _counts(S, rng.integers(0, S, (B, S)))                      # (B, S)
    grids = _grids(rows, scales, controllers, seeds, thresholds)
    rob = np.zeros((B, len(controllers)))
    for f in sorted(grids):
        g = np.nan_to_num(grids[f], nan=0.0)                              # a missing episode counts as failed
        n_sc = g.shape[1]
        w_sc = _counts(n_sc, rng.integers(0, n_sc, (B, n_sc)))            # (B, n_sc)
        rob += np.einsum("bi,cij,bj->bc", w_sc, g, w_seed) / (n_sc * S)
    rob /= max(len(grids), 1)
    nominal = next((r["scenario"] for r in rows if r["family"] == NOMINAL), None)
    perf = np.full((len(controllers), S), np.nan)
    if nominal is not None:
        ci, si = {c: i for i, c in enumerate(controllers)}, {s: i for i, s in enumerate(seeds)}
        for r in rows:
            if r["scenario"] == nominal and r["controller"] in ci:
                perf[ci[r["controller"]], si[_seed_index(r)]] = episode_performance(r, scales[nominal], criteria,
                                                                                    thresholds)
    have = np.isfinite(perf)
    p = np.nan_to_num(perf)
    # Mean over the drawn seeds that the controller has (all of them in a finished run).
    perf_b = (w_seed @ p.T) / np.maximum(w_seed @ have.T, 1)             # (B, C)
    return rob, perf_b


def rank_groups(order: Sequence[str], intervals: Mapping[str, Intervals]) -> dict[str, int]:
    """Group 1, 2, ... down the ranking ``order`` (best first) by the robustness interval: a controller
    joins the current group when its interval overlaps the interval of the group's first (best)
    member, whom it cannot be told from, else it opens the next group and leads it."""
    out: dict[str, int] = {}
    group, leader_low = 0, math.inf
    for c in order:
        lo, hi = intervals[c].robustness
        if group == 0 or hi < leader_low:
            group += 1
            leader_low = lo
        out[c] = group
    return out


@dataclass(frozen=True)
class SweepSide:
    """One side of a sweep, its points from the mildest to the most severe.

    Attributes
    ----------
    sweep : str
        The sweep's base name (:func:`base_name`).
    key : str
        Its swept axis (``true_ratio.link_mass``, ``delay``, ...).
    side : int
        0, 1: below and above 1 for a ratio axis; 0 for any other sweep (the suite's order).
    points : tuple of (value, scenario name)
    """

    sweep: str
    key: str
    side: int
    points: tuple[tuple[object, str], ...]


def _sides(points: list[tuple[object, str]], nominal_value: float | None) -> list[list[tuple[object, str]]]:
    """A sweep's points split into the sides of the nominal value, each from mild to severe."""
    if nominal_value is None or any(not isinstance(v, (int, float)) for v, _ in points):
        return [list(points)]                                            # the suite's order
    below = sorted((p for p in points if p[0] < nominal_value), key=lambda p: -p[0])
    above = sorted((p for p in points if p[0] >= nominal_value), key=lambda p: p[0])
    return [side for side in (below, above) if side]


def sweep_sides(meta: Mapping, rows: Sequence[Mapping]) -> list[SweepSide]:
    """Every side of every one-axis sweep of the run (results.json's ``scenarios``, in the suite's
    order), the sweeps with a row (not the nominal family)."""
    in_rows = {r["scenario"] for r in rows if r["family"] != NOMINAL}
    sweeps: dict[str, list[tuple[object, str]]] = {}
    keys: dict[str, str] = {}
    for s in meta.get("scenarios", []):
        axes = tuple(tuple(a) for a in s.get("axes", ()))
        if s["name"] not in in_rows or len(axes) != 1:
            continue
        key, value = axes[0]
        sweeps.setdefault(base_name(s["name"]), []).append((value, s["name"]))
        keys[base_name(s["name"])] = key
    out = []
    for base, points in sweeps.items():
        # A ratio's sides are below and above 1; any other sweep is walked in the suite's order,
        # which the leaderboard's suites declare from mild to severe.
        ratio = keys[base].startswith("true_ratio.") or keys[base].endswith("_ratio")
        for i, side in enumerate(_sides(points, 1.0 if ratio else None)):
            out.append(SweepSide(base, keys[base], i, tuple(side)))
    return out


def passes(successes: int, episodes: int) -> bool:
    """Whether a controller passes a sweep point: at least half of its seeds succeed."""
    return episodes > 0 and successes >= episodes / 2


def point_rates(rows: Sequence[Mapping], scales: Mapping[str, Scale],
                thresholds: Mapping[str, tuple[float, str]] = SUCCESS) -> dict[tuple[str, str], tuple[int, int]]:
    """``(controller, scenario) -> (successes, episodes)`` of the rows outside the nominal family."""
    rate: dict[tuple[str, str], list[int]] = {}
    for r in rows:
        if r["family"] == NOMINAL:
            continue
        k = rate.setdefault((r["controller"], r["scenario"]), [0, 0])
        k[0] += success(r, scales[r["scenario"]], thresholds)
        k[1] += 1
    return {k: (v[0], v[1]) for k, v in rate.items()}


def grid_passed(side: SweepSide, controller: str, rates: Mapping[tuple[str, str], tuple[int, int]]) -> int:
    """How many of the side's points, walked from the mildest, the controller passes before the first
    one it fails."""
    passed = 0
    for _, s in side.points:
        if not passes(*rates.get((controller, s), (0, 0))):
            break
        passed += 1
    return passed


def critical_levels(rows: Sequence[Mapping], scales: Mapping[str, Scale], meta: Mapping,
                    thresholds: Mapping[str, tuple[float, str]] = SUCCESS,
                    refined: Mapping[tuple[str, str, int], float] | None = None) -> dict[str, dict[str, float]]:
    """Per controller and sweep: the normalised critical level, in [0, 1].

    A sweep is the set of scenarios of one base name (:func:`base_name`) with one swept axis. On each
    side of the nominal value of a ``true_ratio`` axis (1), and along any other axis in the suite's
    order (which the leaderboard's suites declare from mild to severe), the controller passes k of
    the side's n points, walked from the mildest, before the first one it fails (:func:`passes`);
    the side's level is (k + f) / n, where f in [0, 1) is where between the k-th (passed) and the
    (k+1)-th (failed) point the controller's critical level lies (``refined[(controller, sweep,
    side)]``, from the bisection of :mod:`flexbench.critical`; 0 without it, or when k is 0 or n). A
    sweep's level is the mean of its sides'. 1: every point passed; 0: the mildest already failed.
    """
    rates = point_rates(rows, scales, thresholds)
    sides = sweep_sides(meta, rows)
    out: dict[str, dict[str, float]] = {}
    for c in dict.fromkeys(r["controller"] for r in rows):
        levels: dict[str, list[float]] = {}
        for side in sides:
            k, n = grid_passed(side, c, rates), len(side.points)
            f = (refined or {}).get((c, side.sweep, side.side), 0.0) if 0 < k < n else 0.0
            levels.setdefault(side.sweep, []).append((k + f) / n)
        out[c] = {sweep: float(np.mean(v)) for sweep, v in levels.items()}
    return out


def failure_counts(rows: Sequence[Mapping], scales: Mapping[str, Scale],
                   thresholds: Mapping[str, tuple[float, str]] = SUCCESS) -> dict[str, dict[str, int]]:
    """Per controller, over all its episodes: how many failed for each cause of
    :data:`flexbench.scores.CAUSE_NAMES` (an episode that exceeds several thresholds counts under each)."""
    out: dict[str, dict[str, int]] = {}
    for r in rows:
        per = out.setdefault(r["controller"], dict.fromkeys(CAUSE_NAMES, 0))
        for cause in failure_causes(r, scales[r["scenario"]], thresholds):
            per[cause] = per.get(cause, 0) + 1
    return out
