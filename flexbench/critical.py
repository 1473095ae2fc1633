"""The critical level of each sweep, located by bisection between the suite's grid points
(``flexbench leaderboard DIR --bisect``; docs/leaderboard.md, "Statistics and diagnosis").

On the grid a controller passes k of a sweep side's n points, walked from the mildest, then fails
point k+1 (flexbench.score_stats.critical_levels). Its critical level lies between those two points;
:data:`BISECTION_STEPS` halvings of that interval locate it to 1/2^steps of the step between them:

    finished run (results.json) -> per controller and sweep side with 0 < k < n: the bracket
        (last passed, first failed grid point), f in [lo, hi] = [0, 1]
    step 1..N: the level at the middle fraction of every open bracket (geometric between positive
        values, an integer rounded for an integer axis), one scenario each, run with the board's
        seeds (the same episodes as a grid point's would be) -> passed (at least half the seeds
        succeed): lo = middle, else hi = middle
    -> DIR/critical.json: f = lo of every bracket and every level run (its successes and episodes)

A level is a scenario built from the failed grid point's stored scenario with the swept axis set
to the level (flexbench.sweeps.apply_point), so only that axis differs. The extra episodes are only
those levels; they depend only on the run's scenarios, controllers and seeds, so critical.json is
the same for any ``--jobs``. A level whose identification experiment fails (a controller that
needs one cannot run there) counts as failed. ``flexbench leaderboard`` uses it when it belongs to the run (the same
suite hash and controllers) and falls back to the grid otherwise.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from .errors import IdentificationError, ResultsError
from .report.leaderboard import CRITICAL_FILE, leaderboard_of
from .results import atomic_write_text
from .scenario import ControllerSpec, Suite, scenario_from_dict
from .score_stats import SweepSide, grid_passed, passes, point_rates, sweep_sides
from .scores import Scale, success
from .sweeps import apply_point

__all__ = ["BISECTION_STEPS", "CRITICAL_FILE", "Bracket", "Bisection", "level_at", "bisect_bracket", "brackets_of",
           "bisect_run"]

#: Halvings of the interval between the last passed and the first failed grid point: the critical
#: level to 1/8 of a grid step (the grids' steps are x1.25 to x2.5, so to 3-12 % of the level).
BISECTION_STEPS = 3


@dataclass(frozen=True)
class Bracket:
    """The interval of one controller's critical level on one sweep side.

    Attributes
    ----------
    controller : str
    side : SweepSide
    k : int
        Grid points passed from the mildest (0 < k < n).
    low, high : number
        The axis values of the last passed and the first failed grid point.
    failed : str
        The first failed grid point's scenario (the levels are built from it).
    """

    controller: str
    side: SweepSide
    k: int
    low: float
    high: float
    failed: str


def level_at(low: float, high: float, f: float) -> float | int:
    """The axis value at fraction ``f`` from ``low`` to ``high``: linear and rounded to an integer when
    both are integers (delays, encoder counts), else geometric between positive values (the grids
    are close to geometric), else linear."""
    if isinstance(low, int) and isinstance(high, int) and not isinstance(low, bool):
        return int(round(low + f * (high - low)))
    if low > 0 and high > 0:
        return float(math.exp(math.log(low) + f * (math.log(high) - math.log(low))))
    return float(low + f * (high - low))


class Bisection:
    """The bisection of ``[low (passed), high (failed)]``: the fraction ``[lo, hi]`` between them
    that holds the critical level, halved by each :meth:`tell`."""

    def __init__(self, low: float, high: float) -> None:
        self.low, self.high = low, high
        self.lo, self.hi = 0.0, 1.0
        self.seen: dict[float | int, bool] = {low: True, high: False}

    def level(self) -> float | int:
        """The next level to try: the middle of the fraction."""
        return level_at(self.low, self.high, (self.lo + self.hi) / 2)

    def known(self) -> bool | None:
        """The outcome of :meth:`level` when it is known (an end of the bracket, or a level tried
        before: an integer axis rounds onto them), else None (it has to be run)."""
        return self.seen.get(self.level())

    def tell(self, passed: bool) -> None:
        self.seen[self.level()] = passed
        mid = (self.lo + self.hi) / 2
        self.lo, self.hi = (mid, self.hi) if passed else (self.lo, mid)


def bisect_bracket(low: float, high: float, steps: int,
                   passes_at: Callable[[float | int], bool]) -> tuple[float, list[tuple[float | int, bool]]]:
    """Bisect ``[low (passed), high (failed)]`` in ``steps`` halvings of the fraction between them.

    Returns ``(f, tried)``: f in [0, 1) the fraction of the largest level found passed (0: only
    ``low``), and the levels run with their outcome, in order. A level that rounds onto an end or
    a level run before (an integer axis) takes its known outcome without calling ``passes_at``.
    """
    b = Bisection(low, high)
    tried: list[tuple[float | int, bool]] = []
    for _ in range(steps):
        ok = b.known()
        if ok is None:
            v = b.level()
            ok = passes_at(v)
            tried.append((v, ok))
        b.tell(ok)
    return b.lo, tried


def brackets_of(meta: Mapping, rows: Sequence[Mapping], scales: Mapping[str, Scale]) -> list[Bracket]:
    """Every (controller, sweep side) whose critical level lies strictly inside the grid, in the
    order of the run's controllers and sweeps."""
    rates = point_rates(rows, scales)
    controllers = [c["name"] if isinstance(c, dict) else c for c in meta.get("controllers", [])]
    out = []
    for c in controllers:
        for side in sweep_sides(meta, rows):
            k = grid_passed(side, c, rates)
            if 0 < k < len(side.points):
                (a, _), (b, failed) = side.points[k - 1], side.points[k]
                if isinstance(a, (int, float)) and isinstance(b, (int, float)):
                    out.append(Bracket(c, side, k, a, b, failed))
    return out


def _level_scenario(stored: Mapping, base: str, key: str, value: float | int):
    """The stored scenario of a grid point with its swept axis set to ``value``."""
    raw = {k: v for k, v in stored.items() if k not in ("name", "axes")}
    raw["name"] = base
    for table in ("plant", "nominal"):      # unset overrides are None in results.json; absent for apply_point
        raw[table] = {k: v for k, v in (stored.get(table) or {}).items() if v is not None}
    return scenario_from_dict(apply_point(raw, ((key, value),), f"scenario {base!r}"))


def _evaluate(suite: Suite, jobs: int, executor: str) -> list[dict]:
    """The rows of ``suite``; when a level's identification experiment fails (a controller that
    needs it cannot run there), each scenario alone, and one that cannot be identified gives rows of
    status ``unidentified`` for its seeds: the level counts as failed, as an episode that errs would."""
    from .runner import evaluate_suite

    try:
        return evaluate_suite(suite, jobs=jobs, executor=executor)
    except IdentificationError:
        rows = []
        for s in suite.scenarios:
            one = dataclasses.replace(suite, scenarios=(s,))
            try:
                rows += evaluate_suite(one, jobs=jobs, executor=executor)
            except IdentificationError:
                rows += [{"scenario": s.name, "status": "unidentified"} for _ in range(suite.seeds)]
        return rows


def bisect_run(out: Path, *, steps: int = BISECTION_STEPS, jobs: int = 1, executor: str = "process",
               progress: Callable[[str], None] | None = None) -> Path:
    """Bisect every bracket of the finished run in ``out`` and write ``out/critical.json``.

    Parameters
    ----------
    out : Path
        A finished leaderboard run (flexbench.report.leaderboard.leaderboard_of checks it).
    steps : int
        Halvings per bracket (>= 1; default :data:`BISECTION_STEPS`).
    jobs, executor
        As for :func:`flexbench.runner.evaluate_suite`; they do not change the result.
    progress : callable, optional
        Receives one line per step.
    """
    if isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= 10:
        raise ResultsError(f"--bisect {steps!r}: must be a whole number of steps from 1 to 10")
    out = Path(out)
    meta, _, _, scales, rows = leaderboard_of(out)
    stored = {s["name"]: s for s in meta["scenarios"]}
    specs = {c["name"]: ControllerSpec(c["name"], c.get("params") or {}) for c in meta["controllers"]}
    brackets = brackets_of(meta, rows, scales)
    state = [Bisection(b.low, b.high) for b in brackets]
    tried: dict[int, list[dict]] = {i: [] for i in range(len(brackets))}
    n_episodes = 0
    for step in range(steps):
        todo: dict[str, list[tuple[int, float | int]]] = {}
        for i, b in enumerate(brackets):
            known = state[i].known()
            if known is not None:           # an integer axis: an end or a level already run
                state[i].tell(known)
            else:
                todo.setdefault(b.controller, []).append((i, state[i].level()))
        for c, levels in todo.items():
            scen, name_of, scale_of = {}, {}, {}
            for i, v in levels:
                b = brackets[i]
                sc = _level_scenario(stored[b.failed], b.side.sweep, b.side.key, v)
                scen.setdefault(sc.name, sc)
                name_of[i] = sc.name
                # The grid point's scale: a level changes one axis, never |d| or the torque limit.
                scale_of[sc.name] = scales[b.failed]
            suite = Suite(name=f"{meta.get('suite', 'run')}-critical", description="bisection of the critical level",
                          source=str(meta.get("source", "")), scenarios=tuple(scen.values()), controllers=(specs[c],),
                          seed=int(meta["seed"]), seeds=int(meta["seeds"]))
            rate: dict[str, list[int]] = {}
            for r in _evaluate(suite, jobs, executor):
                k = rate.setdefault(r["scenario"], [0, 0])
                k[0] += r["status"] != "unidentified" and success(r, scale_of[r["scenario"]])
                k[1] += 1
                n_episodes += r["status"] != "unidentified"
            for i, v in levels:
                ok_n, n = rate[name_of[i]]
                ok = passes(ok_n, n)
                state[i].tell(ok)
                tried[i].append({"level": v, "scenario": name_of[i], "successes": ok_n, "episodes": n, "passed": ok})
        if progress:
            progress(f"bisection step {step + 1}/{steps}: {sum(len(v) for v in todo.values())} levels, "
                     f"{n_episodes} episodes so far")
    data = {"suite": meta.get("suite"), "suite_hash": meta.get("suite_hash"), "steps": steps,
            "controllers": list(specs), "episodes": n_episodes,
            "brackets": [{"controller": b.controller, "sweep": b.side.sweep, "side": b.side.side, "key": b.side.key,
                          "passed_points": b.k, "points": len(b.side.points), "low": b.low, "high": b.high,
                          "fraction": state[i].lo, "tried": tried[i]} for i, b in enumerate(brackets)]}
    path = out / CRITICAL_FILE
    atomic_write_text(path, json.dumps(data, indent=1) + "\n")
    return path
