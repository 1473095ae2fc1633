"""``leaderboard.md`` and ``leaderboard.csv`` of a finished run: one line per controller with its
robustness and performance scores (:mod:`flexbench.scores`), each family's success rate and the
nominal metrics, and two figures (:mod:`flexbench.report.leaderboard_figures`).

``write_leaderboard(out)`` reads ``results.json`` only and never re-runs physics. The protocol,
the criterion and the formulas: docs/leaderboard.md.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError, ResultsError
from ..files import read_text
from ..metrics import METRICS
from ..results import atomic_write_text, read_rows
from ..score_stats import Intervals, bootstrap_intervals, critical_levels, failure_counts, rank_groups
from ..scores import (CAUSE_NAMES, FALLBACKS, NOMINAL, NOMINAL_METRICS, PERFORMANCE, SUCCESS, Scale, Standing,
                      performance_terms, scenario_scale, standings, success)
from .labels import fmt, metric_label, plain

__all__ = ["write_leaderboard", "leaderboard_of", "scales_of", "success_judge", "Diagnosis", "diagnosis",
           "standings_text", "params_text", "csv_text", "markdown_text", "CSV_NAME", "MD_NAME",
           "score_text", "read_refined", "CRITICAL_FILE"]

CSV_NAME, MD_NAME = "leaderboard.csv", "leaderboard.md"
#: The bisection of the critical levels (flexbench.critical), in the run directory.
CRITICAL_FILE = "critical.json"


def score_text(x: float) -> str:
    """A score or success rate in [0, 1] as the markdown table writes it: three decimals."""
    return f"{x:.3f}" if math.isfinite(x) else "—"


def _check_finished(meta: dict, rows: Sequence[dict], where: Path) -> None:
    """Every scenario x controller of the run has its seeds' rows (a finished run)."""
    seeds = meta.get("seeds")
    scenarios = [s["name"] for s in meta.get("scenarios", [])]
    controllers = [c.get("name") if isinstance(c, dict) else c for c in meta.get("controllers", [])]
    if not isinstance(seeds, int) or not scenarios or not controllers:
        raise ResultsError(f"{where}: results.json does not say which scenarios, controllers and seeds the run "
                           "has (not a results file of `flexbench run`)")
    have: dict[tuple[str, str], int] = {}
    for i, r in enumerate(rows):
        k = (r["scenario"], r["controller"])
        for key, value, known in (("scenario", k[0], scenarios), ("controller", k[1], controllers)):
            if value not in known:
                raise ResultsError(f"{where}: row {i + 1}: {key} {value!r} is not one of the run's {key}s in "
                                   f"results.json ({', '.join(map(str, known))})")
        have[k] = have.get(k, 0) + 1
    expected = len(scenarios) * len(controllers) * seeds
    missing = [(s, c) for s in scenarios for c in controllers if have.get((s, c), 0) < seeds]
    if missing:
        s, c = missing[0]
        raise ResultsError(f"{where}: the run is not finished ({len(rows)} of {expected} episodes; e.g. none or "
                           f"too few of scenario {s!r} with {c!r}); complete it with `flexbench run SUITE --resume "
                           f"{where}`")


def scales_of(meta: dict, rows: Sequence[dict]) -> dict[str, Scale]:
    """The :class:`~flexbench.scores.Scale` of every scenario of the rows."""
    by_name = {s["name"]: s for s in meta.get("scenarios", [])}
    first: dict[str, dict] = {}
    for r in rows:
        first.setdefault(r["scenario"], r)
    out = {}
    for name, r in first.items():
        if name not in by_name:
            raise ResultsError(f"scenario {name!r} of the rows is not in results.json's list of scenarios")
        n = r.get("n_joints")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ResultsError(f"scenario {name!r}: the rows have no joint count (n_joints = {n!r})")
        limit = r.get("torque_limit_true")
        if isinstance(limit, str):      # one value per joint, "a;b"
            try:
                limit = max(float(x) for x in limit.split(";"))
            except ValueError:
                raise ResultsError(f"scenario {name!r}: torque_limit_true = {limit!r} is not a number") from None
        if limit is not None and (isinstance(limit, bool) or not isinstance(limit, (int, float))):
            raise ResultsError(f"scenario {name!r}: torque_limit_true = {limit!r} is not a number")
        out[name] = scenario_scale(by_name[name], n, None if limit is None else float(limit))
    return out


def success_judge(meta: dict, rows: Sequence[dict]):
    """``(judge, upper)`` for the sweep figures: ``judge(row)`` the leaderboard's success criterion
    (:func:`flexbench.scores.success`) and ``upper`` the physical bound of peak torque (the largest
    torque limit of the run); ``(None, None)`` when a scenario has no scale (a path that never comes
    to rest, a model that cannot be read)."""
    try:
        scales = scales_of(meta, rows)
    except ResultsError:
        return None, None
    return (lambda r: success(r, scales[r["scenario"]])), {"peak_torque": max(s.torque_limit for s in scales.values())}


def _joined(out: Path, meta: dict, rows: list[dict], other: Path) -> tuple[dict, list[dict]]:
    """The rows and meta of ``out`` with those of ``other``, a finished run of the same scenarios and
    seeds with other controllers (a user's controller run alone, joined to the shipped board)."""
    o_meta, o_rows = read_rows(other)
    _check_finished(o_meta, o_rows, other)

    def key(m: dict) -> list:
        return [(s["name"], json.dumps(s, sort_keys=True)) for s in m.get("scenarios", [])], m.get("seeds"), m.get("seed")

    if key(o_meta) != key(meta):
        raise ResultsError(f"--join {other}: not a run of the same scenarios and seeds as {out} (run the same suite "
                           "with the same --seed)")
    mine = {c.get("name") if isinstance(c, dict) else c for c in meta.get("controllers", [])}
    theirs = [c for c in o_meta.get("controllers", [])]
    clash = sorted(mine & {c.get("name") if isinstance(c, dict) else c for c in theirs})
    if clash:
        raise ResultsError(f"--join {other}: controller {clash[0]!r} is in both runs")
    return {**meta, "controllers": list(meta["controllers"]) + theirs,
            "joined": list(meta.get("joined", [])) + [str(other)]}, rows + o_rows


def leaderboard_of(out: Path, join: Sequence[Path] = ()) -> tuple[dict, list[Standing], list[str], dict[str, Scale],
                                                                 list[dict]]:
    """``(meta, standings, families, scales, rows)`` of a finished run directory (with the controllers
    of the finished runs ``join`` of the same scenarios and seeds).

    Raises :class:`ResultsError` (one line) for a directory without results, an unfinished run,
    rows without a ``family`` column or without the ``torque_smoothness`` metric, no nominal scenario.
    """
    out = Path(out)
    meta, rows = read_rows(out)
    if not rows:
        raise ResultsError(f"{out}: results.json has no rows")
    for other in join:
        meta, rows = _joined(out, meta, rows, Path(other))
    needed = (("family",) + tuple(c.column for c in PERFORMANCE)
              + tuple(c.per for c in PERFORMANCE if c.per not in ("|d|", "torque_limit"))
              + tuple(c for c in SUCCESS if c not in FALLBACKS) + ("n_joints",))
    missing = [c for c in needed if any(c not in r for r in rows)]
    if missing:
        what = ("give every scenario a family (family = \"nominal\" or a perturbation family; docs/leaderboard.md)"
                if missing[0] == "family" else "the run is from an older flexbench; run the suite again")
        raise ResultsError(f"{out}: the rows have no {missing[0]!r} column: {what}")
    _check_finished(meta, rows, out)
    scales = scales_of(meta, rows)
    controllers = [c.get("name") if isinstance(c, dict) else c for c in meta["controllers"]]
    table = standings(rows, scales, controllers)
    families = list(dict.fromkeys(r["family"] for r in rows if r["family"] != NOMINAL))
    return meta, table, families, scales, rows


def read_refined(out: Path, meta: Mapping) -> tuple[dict[tuple[str, str, int], float] | None, str]:
    """The bisected fractions of ``out/critical.json`` as flexbench.score_stats.critical_levels takes
    them, and a line saying where the critical levels come from; ``None`` (the grid) when there is
    no file, or it is of another run (suite hash) or lacks a controller of the board."""
    path = Path(out) / CRITICAL_FILE
    if not path.is_file():
        return None, "on the suite's grid (no bisection: `flexbench leaderboard DIR --bisect`)"
    try:
        data = json.loads(read_text(path, "results"))
        brackets = data["brackets"]
        refined = {(b["controller"], b["sweep"], int(b["side"])): float(b["fraction"]) for b in brackets}
        steps = int(data["steps"])
    except (InputError, ValueError, KeyError, TypeError) as exc:
        raise ResultsError(f"{path}: not a bisection of the critical level ({type(exc).__name__}); delete it or "
                           "run `flexbench leaderboard DIR --bisect` again") from None
    names = [c["name"] if isinstance(c, dict) else c for c in meta.get("controllers", [])]
    if data.get("suite_hash") != meta.get("suite_hash") or not set(names) <= set(data.get("controllers", [])):
        return None, (f"on the suite's grid ({CRITICAL_FILE} is of another run or lacks a controller of this "
                      "board: `flexbench leaderboard DIR --bisect` again)")
    return refined, (f"bisected between the grid points, {steps} steps ({CRITICAL_FILE}: {data.get('episodes', '?')} "
                     "extra episodes)")


@dataclass(frozen=True)
class Diagnosis:
    """What the leaderboard says beyond the scores (:mod:`flexbench.score_stats`).

    Attributes
    ----------
    intervals : dict
        Controller -> bootstrap 95 % :class:`~flexbench.score_stats.Intervals` of both scores.
    groups : dict
        Controller -> rank group (overlapping robustness intervals share one).
    levels : dict
        Controller -> sweep -> normalised critical level.
    fails : dict
        Controller -> cause -> failed episodes.
    terms : dict
        Controller -> criterion -> mean term ``tanh(π w c / norm)`` over the nominal episodes that finished.
    levels_from : str
        Where the critical levels come from (the grid, or the bisection of critical.json).
    """

    intervals: dict[str, Intervals]
    groups: dict[str, int]
    levels: dict[str, dict[str, float]]
    fails: dict[str, dict[str, int]]
    terms: dict[str, dict[str, float]]
    levels_from: str = "on the suite's grid"

    def critical_level(self, controller: str) -> float:
        """The controller's mean over the sweeps of the normalised critical level."""
        v = list(self.levels.get(controller, {}).values())
        return float(sum(v) / len(v)) if v else float("nan")


def diagnosis(meta: dict, table: Sequence[Standing], scales: dict[str, Scale], rows: Sequence[dict],
              refined: Mapping[tuple[str, str, int], float] | None = None,
              levels_from: str = "on the suite's grid") -> Diagnosis:
    """The :class:`Diagnosis` of a leaderboard (from its rows alone, and the bisected fractions
    ``refined`` of :func:`read_refined` when given; deterministic)."""
    order = [s.controller for s in table]
    intervals = bootstrap_intervals(rows, scales, order)
    nominal = next(r["scenario"] for r in rows if r["family"] == NOMINAL)
    terms: dict[str, dict[str, float]] = {}
    for c in order:
        per = [performance_terms(r, scales[nominal]) for r in rows
               if r["controller"] == c and r["scenario"] == nominal and r["status"] == "ok"]
        terms[c] = {k.name: (float(sum(t[k.name] for t in per) / len(per)) if per else float("nan"))
                    for k in PERFORMANCE}
    return Diagnosis(intervals, rank_groups(order, intervals), critical_levels(rows, scales, meta, refined=refined),
                     failure_counts(rows, scales), terms, levels_from)


def _columns(families: Sequence[str]) -> list[str]:
    return (["rank", "controller", "robustness_score", "performance_score", "robustness_ci_low", "robustness_ci_high",
             "performance_ci_low", "performance_ci_high", "rank_group", "critical_level"]
            + [f"fail_{c}" for c in CAUSE_NAMES] + [f"family_{f}" for f in families]
            + ["nominal_success"] + [f"nominal_{m}" for m in NOMINAL_METRICS] + [f"term_{c.name}" for c in PERFORMANCE])


def csv_text(table: Sequence[Standing], families: Sequence[str], diag: Diagnosis) -> str:
    """``leaderboard.csv``: the columns of the markdown table at full precision (``nan`` where undefined)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_columns(families))

    def num(x: float) -> str:
        return repr(float(x)) if math.isfinite(x) else "nan"

    for s in table:
        ok, n = s.nominal_success
        iv = diag.intervals[s.controller]
        w.writerow([s.rank, s.controller, num(s.robustness), num(s.performance), num(iv.robustness[0]),
                    num(iv.robustness[1]), num(iv.performance[0]), num(iv.performance[1]), diag.groups[s.controller],
                    num(diag.critical_level(s.controller))]
                   + [diag.fails.get(s.controller, {}).get(c, 0) for c in CAUSE_NAMES]
                   + [num(s.family_rate(f)) for f in families] + [num(ok / n if n else float("nan"))]
                   + [num(s.nominal[m]) for m in NOMINAL_METRICS]
                   + [num(diag.terms[s.controller][c.name]) for c in PERFORMANCE])
    return buf.getvalue()


def _criterion_text(scale: Scale) -> str:
    parts = []
    for column, (fraction, per) in SUCCESS.items():
        unit = METRICS[column]
        limit = fraction * scale.of(per)
        name = plain(metric_label(column)).rsplit(" (", 1)[0]
        if per == "1":
            parts.append(f"{name} ≤ {fraction:g}")
            continue
        rel = "|d|" if per == "|d|" else "the torque limit"
        parts.append(f"{name} ≤ {fraction:g} × {rel} ({fmt(limit)} {unit})")
    return "status `ok`, " + ", ".join(parts)


def _fallback_text(rows: Sequence[dict]) -> str:
    """What leaderboard.md says of rows from runs before a column of the criterion (``FALLBACKS``)."""
    old = [c for c in FALLBACKS if c in SUCCESS and any(c not in r for r in rows)]
    return "".join(f" {sum(c not in r for r in rows)} rows have no `{c}` (a run before it): for them "
                   "the peak command is compared with the largest motor limit, the criterion of then (the "
                   "same where the motors' limits are equal)." for c in old)


def _performance_text(scale: Scale, row: dict) -> str:
    terms = []
    for c in PERFORMANCE:
        rel = {"|d|": "|d|", "torque_limit": "the torque limit"}.get(c.per, f"`{c.per}`")
        unit = METRICS[c.column]
        terms.append(f"{c.name} = `{c.column}` (w = {c.weight:g}, norm = {c.norm:g} × {rel} = "
                     f"{fmt(c.norm * scale.of(c.per, row))} {unit})")
    return "; ".join(terms)


def _interval_text(iv: tuple[float, float]) -> str:
    return f"[{iv[0]:.3f}, {iv[1]:.3f}]"


def params_text(meta: dict) -> list[str]:
    """Lines of markdown: each controller's parameters as the run used them, and where each came
    from (results.json's ``controllers``: ``params`` and, from this flexbench on, ``params_from``)."""
    lines = ["## Parameters", "",
             "Each controller's parameters as the run used them (results.json, `controllers`); a key not "
             "listed under a source is the controller's default.", ""]
    for c in meta.get("controllers", []):
        if not isinstance(c, dict):
            continue
        params = c.get("params") or {}
        origin = c.get("params_from") or {}
        by_src: dict[str, list[str]] = {}
        for k in sorted(params):
            by_src.setdefault(origin.get(k, "default" if origin else "?"), []).append(f"{k} = {params[k]!r}")
        text = "; ".join(f"{src}: {', '.join(v)}" for src, v in by_src.items()) or "defaults"
        lines.append(f"- `{c.get('name')}` — {text}")
    lines.append("")
    return lines


def markdown_text(meta: dict, table: Sequence[Standing], families: Sequence[str], scales: dict[str, Scale],
                  rows: Sequence[dict], out: Path, figures: Sequence[tuple[str, str, str]], diag: Diagnosis) -> str:
    """The text of ``leaderboard.md``.

    Parameters
    ----------
    figures : sequence of (label, stem, caption)
        The figures, as saved in ``figures/<stem>.png|svg|pdf``.
    """
    nominal = next(r["scenario"] for r in rows if r["family"] == NOMINAL)
    scale = scales[nominal]
    n_scen = {f: len({r["scenario"] for r in rows if r["family"] == f}) for f in families}
    lines = [f"# flexbench leaderboard: {meta.get('suite', out.name)}", ""]
    lines += [f"Suite file `{meta.get('source', '?')}`, suite hash `{meta.get('suite_hash', '?')}`, seed "
              f"{meta.get('seed', '?')}, {meta.get('seeds', '?')} seed(s) per scenario and controller, "
              f"{len(rows)} episodes; flexbench {meta.get('flexbench_version', '?')}, MuJoCo "
              f"{meta.get('mujoco_version', '?')}" + (f", commit {meta['git_commit']}" if meta.get("git_commit")
                                                       else "") + ".", "",
              f"Regenerate with `flexbench leaderboard {out}"
              + "".join(f" --join {j}" for j in meta.get("joined", [])) + "` (reads results.json only). Protocol, "
              "criterion and formulas: docs/leaderboard.md.", ""]
    lines += ["**Success of an episode**: " + _criterion_text(scale)
              + f" (nominal scenario `{nominal}`: |d| = {fmt(scale.displacement)} rad, torque limit "
              f"{fmt(scale.torque_limit)} N m; every scenario is judged against its own |d| and limit)."
              + _fallback_text(rows), "",
              f"**Robustness** = the mean, with equal weights, of the {len(families)} families' success rates ("
              + ", ".join(f"`{f}` {n_scen[f]} scenario(s)" for f in families) + "). "
              f"**Performance** = the mean over the episodes of `{nominal}` of success × [1 − (1/n) Σ tanh(π w_i "
              f"c_i / norm_i)], n = {len(PERFORMANCE)}: "
              + _performance_text(scale, next(r for r in rows if r["scenario"] == nominal)) + ".", "",
              "Sorted by robustness, ties by performance, then in the order of the suite. Brackets: bootstrap "
              "95 % intervals (seeds and sweep points resampled); controllers whose robustness intervals overlap "
              "share a rank group. Critical level: the mean over the sweeps of the fraction of each sweep's "
              "points, from the mildest, passed before the first failed one (1 = all), "
              f"{diag.levels_from}.", ""]
    head = (["rank", "group", "controller", "robustness", "performance", "critical level"]
            + [f"`{f}`" for f in families]
            + ["nominal success"]
            # a metric's name may hold |tau_i|: escaped, or the pipe would split the cell
            + [plain(metric_label(m, short=True)).replace("|", "\\|") for m in NOMINAL_METRICS])
    lines += ["## Standings", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in table:
        ok, n = s.nominal_success
        iv = diag.intervals[s.controller]
        cells = ([str(s.rank), str(diag.groups[s.controller]), s.controller,
                  f"{score_text(s.robustness)} {_interval_text(iv.robustness)}",
                  f"{score_text(s.performance)} {_interval_text(iv.performance)}",
                  score_text(diag.critical_level(s.controller))]
                 + [score_text(s.family_rate(f)) for f in families] + [score_text(ok / n if n else float("nan"))]
                 + [fmt(s.nominal[m]) for m in NOMINAL_METRICS])
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"Family columns: the fraction of the controller's episodes of the family that succeeded; "
              f"nominal columns: the fraction of `{nominal}`'s episodes that succeeded, and the mean of each "
              "metric over those that finished (docs/results.md).", ""]
    lines += ["## Performance terms", "",
              f"Mean over `{nominal}`'s finished episodes of each criterion's term tanh(π w c / norm) (0: "
              "perfect, 1: the criterion's share used up); performance = success × (1 − mean of the terms).", "",
              "| controller | " + " | ".join(c.name for c in PERFORMANCE) + " |", "|---|" + "---|" * len(PERFORMANCE)]
    for s in table:
        lines.append(f"| {s.controller} | " + " | ".join(score_text(diag.terms[s.controller][c.name])
                                                        for c in PERFORMANCE) + " |")
    lines += ["", "## Failures by cause", "",
              "Episodes (all scenarios, nominal included) that failed the success criterion, by cause: `status` "
              "did not finish; `band` outside the settling band after the motion; `ringing` residual oscillation at "
              "the elastic modes above its threshold; `saturation` commanded torque above its threshold. An episode "
              "that fails several thresholds counts under each.", "",
              "| controller | episodes | " + " | ".join(CAUSE_NAMES) + " |", "|---|---|" + "---|" * len(CAUSE_NAMES)]
    n_ep = {c: sum(1 for r in rows if r["controller"] == c) for c in (s.controller for s in table)}
    for s in table:
        f = diag.fails.get(s.controller, {})
        lines.append(f"| {s.controller} | {n_ep[s.controller]} | "
                     + " | ".join(str(f.get(c, 0)) for c in CAUSE_NAMES) + " |")
    sweeps = list(dict.fromkeys(k for s in table for k in diag.levels.get(s.controller, {})))
    if sweeps:
        lines += ["", "## Critical level per sweep", "",
                  "The fraction of the sweep's points, walked from the mildest (on each side of 1 for a ratio, then "
                  "the mean of the sides), that the controller passed (at least half of its seeds succeed) before "
                  "the first point it failed, plus where between that point and the last passed one the controller "
                  "still passes (the bisection's fraction of the step); " + diag.levels_from + ".", "",
                  "| sweep | " + " | ".join(s.controller for s in table) + " |", "|---|" + "---|" * len(table)]
        for sw in sweeps:
            lines.append(f"| `{sw}` | " + " | ".join(f"{diag.levels[s.controller].get(sw, float('nan')):.2f}"
                                                    for s in table) + " |")
    lines.append("")
    lines += params_text(meta)
    for label, stem, caption in figures:
        lines += [f"![{label}](figures/{stem}.png)", "",
                  f"*{label}.* {caption} ([SVG](figures/{stem}.svg), [PDF](figures/{stem}.pdf))", ""]
    lines += ["## Per family", "",
              "Successes / episodes of each scenario and controller; the scenarios of a family vary one "
              "perturbation at a time, from mild to severe.", ""]
    ctrls = [s.controller for s in table]
    wins: dict[tuple[str, str], list[int]] = {}
    for r in rows:
        k = wins.setdefault((r["scenario"], r["controller"]), [0, 0])
        k[0] += success(r, scales[r["scenario"]])
        k[1] += 1
    for f in families:
        scen = list(dict.fromkeys(r["scenario"] for r in rows if r["family"] == f))
        lines += [f"### `{f}`", "", "| scenario | " + " | ".join(ctrls) + " |", "|---|" + "---|" * len(ctrls)]
        for sc in scen:
            cells = ["{}/{}".format(*wins.get((sc, c), (0, 0))) for c in ctrls]
            lines.append(f"| `{sc}` | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def write_leaderboard(out: Path, echo=None, join: Sequence[Path] = ()) -> list[Path]:
    """Write ``out/leaderboard.md``, ``out/leaderboard.csv`` and the two figures
    (``out/figures/leaderboard_scores.*``, ``out/figures/leaderboard_families.*``).

    ``echo`` (callable taking a str, optional) receives the standings with their intervals.

    Returns
    -------
    list of Path
        Every file written.
    """
    from .leaderboard_figures import failures_figure, families_figure, scores_figure
    from .saving import save_figures

    out = Path(out)
    meta, table, families, scales, rows = leaderboard_of(out, join)
    refined, levels_from = read_refined(out, meta)
    diag = diagnosis(meta, table, scales, rows, refined, levels_from)
    if echo is not None:
        echo(standings_text(table, diag))
    written: list[Path] = []
    figs = []
    drawns = [scores_figure(table, families, diag.intervals), families_figure(table, families),
              failures_figure(table, diag.fails, CAUSE_NAMES)]
    for drawn, paths in zip(drawns, save_figures(drawns, out / "figures")):
        written += paths
        figs.append((drawn.label, drawn.name, drawn.caption))
    csv_path, md_path = out / CSV_NAME, out / MD_NAME
    atomic_write_text(csv_path, csv_text(table, families, diag))
    atomic_write_text(md_path, markdown_text(meta, table, families, scales, rows, out, figs, diag))
    return [md_path, csv_path, *written]


def standings_text(table: Sequence[Standing], diag: Diagnosis) -> str:
    """The standings with their intervals, as ``flexbench leaderboard`` prints them."""
    lines = [f"{'rank':>4} {'group':>5}  {'controller':<24} {'robustness [95 % CI]':<28} performance [95 % CI]"]
    for s in table:
        iv = diag.intervals[s.controller]
        lines.append(f"{s.rank:>4} {diag.groups[s.controller]:>5}  {s.controller:<24} "
                     f"{score_text(s.robustness)} {_interval_text(iv.robustness):<22} "
                     f"{score_text(s.performance)} {_interval_text(iv.performance)}")
    return "\n".join(lines)
