"""``report.md`` of a run directory: tables, the paper's claims, and every figure with its caption.

``write_report(out)`` reads ``results.json``, the stored series, ``analysis.json`` and the stored
identification spectra of a run directory and never re-runs physics. It regenerates every figure it
links (PNG, SVG and PDF in ``figures/``), each followed by a caption; a figure it would link but
cannot draw (its input missing or unreadable) is stated in report.md with the reason instead.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..errors import FlexbenchError
from ..results import RESULT_METRICS, atomic_write_text, read_analysis, read_rows, representative_series
from .aggregate import aggregate, controllers_in_order
from .claims import dominant_text, growth_rate, paper_claims, paper_sweep_table
from .identification import SpectraError, load_spectra, safe_name

__all__ = ["write_report", "metrics_table", "MissingInput", "MAX_SCENARIO_FIGURES"]

_SHOWN = ("rms_error", "max_error", "max_error_after_motion", "residual_oscillation", "peak_torque",
          "compute_us_mean")
#: Shown after those where the scenario's episodes have them (a model with a tip site).
_SHOWN_TIP = ("tip_rms_error", "tip_residual_vibration")
#: Suites with more scenarios get no per-scenario figures (the Rerun recording has every series).
MAX_SCENARIO_FIGURES = 12
_METHODS = {"jacobian": "exact Jacobian", "era": "ERA", "skipped": "—"}


class MissingInput(Exception):
    """The input of a figure is missing or unreadable; the message says which and why."""


def metrics_table(aggs: Sequence[dict], scenario: str) -> str:
    """The markdown table of one scenario: finished episodes and mean ± 95 % CI of the main metrics."""
    from .labels import fmt

    mine = [a for a in aggs if a["scenario"] == scenario]
    shown = _SHOWN + tuple(m for m in _SHOWN_TIP if any(math.isfinite(a.get(f"{m}_mean", math.nan)) for a in mine))
    lines = ["| controller | finished | " + " | ".join(f"{m} ({RESULT_METRICS[m]})" for m in shown) + " |",
             "|---|---|" + "---|" * len(shown)]
    for a in mine:
        cells = []
        for m in shown:
            mean, ci = a[f"{m}_mean"], a[f"{m}_ci95"]
            cells.append(fmt(mean) + (f" ± {fmt(ci, 2)}" if math.isfinite(ci) else ""))
        status = f"{a['n_ok']}/{a['n']}"
        if a["frac_diverged"]:
            status += f" ({a['frac_diverged']:.0%} diverged)"
        if a["frac_error"]:
            status += f" ({a['frac_error']:.0%} error)"
        lines.append(f"| {a['controller']} | {status} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


class _Report:
    """The lines of report.md, and the figures it links: drawn as they are added, saved together
    when :meth:`flush` is called (:class:`flexbench.report.saving.Saver`: its workers forked once the
    last one is drawn, so that the files are the bytes of the one-process save)."""

    #: Figures drawn and not yet saved at most (each holds its data until it is saved).
    PENDING = 32

    def __init__(self, out: Path, jobs: int | None = None) -> None:
        self.out = out
        self.fig_dir = out / "figures"
        self.jobs = jobs
        self.lines: list[str] = []
        self._pending: list[tuple[int, str, object]] = []      # (index in lines, label, Drawn)

    def add(self, *lines: str) -> None:
        self.lines.extend(lines)

    def _missing_line(self, label: str, reason: str) -> str:
        return f"*{label}: not drawn — {reason}.*\n"

    def missing(self, label: str, reason: str) -> None:
        """State in the report that figure ``label`` is not drawn, and why."""
        self.add(self._missing_line(label, reason))

    def figure(self, label: str, draw: Callable[[], object]) -> None:
        """Draw and link a figure with its caption (saved by :meth:`flush`), or state why it is not there.

        Parameters
        ----------
        label : str
            Its name in the text, e.g. ``"Fig. 4"``.
        draw : callable () -> Drawn
            Raises :class:`MissingInput` when its input is missing or unreadable.
        """
        from .figures import FORMATS

        try:
            drawn = draw()
        except FlexbenchError:
            raise
        except MissingInput as exc:
            self.missing(label, str(exc))
            return
        except Exception as exc:  # noqa: BLE001  (a figure that fails is stated, the rest of the report stands)
            self.missing(label, f"drawing failed ({type(exc).__name__}: {exc})")
            return
        stem = f"figures/{drawn.name}"
        others = ", ".join(f"[{ext.upper()}]({stem}.{ext})" for ext in FORMATS[1:])
        self._pending.append((len(self.lines), label, drawn))
        self.add(f"![{label}]({stem}.png)\n\n*{label}.* {drawn.caption} ({others})\n")
        if len(self._pending) >= self.PENDING:
            self.flush()

    def flush(self, meanwhile: Callable[[], object] | None = None) -> Exception | None:
        """Save the figures drawn since the last flush; a figure whose saving failed is stated instead.
        ``meanwhile`` runs while the workers save them; returns the exception it raised, if any."""
        from .saving import Saver

        pending, self._pending = self._pending, []
        failed = None
        with Saver(self.fig_dir, min(len(pending), self.jobs if self.jobs is not None else os.cpu_count() or 1)) as saver:
            for _, _, drawn in pending:
                saver.submit(drawn)
            if meanwhile is not None:
                try:
                    meanwhile()
                except Exception as exc:  # noqa: BLE001  (raised once report.md is written, as if called after)
                    failed = exc
            results = saver.results()
        for (i, label, _), res in zip(pending, results):
            if isinstance(res, FlexbenchError):
                raise res
            if isinstance(res, Exception):
                self.lines[i] = self._missing_line(label, f"drawing failed ({type(res).__name__}: {res})")
        return failed


def _episodes_of(episodes: Sequence, scenario: str, controllers: Sequence[str]) -> list:
    """The stored episodes of ``scenario`` and ``controllers``, in that order."""
    eps = [e for e in episodes if e.scenario == scenario]
    return [e for c in controllers for e in eps if e.controller == c]


def _need(episodes: list, scenario: str, controllers: Sequence[str]) -> list:
    have = {e.controller for e in episodes}
    missing = [c for c in controllers if c not in have]
    if missing:
        raise MissingInput(f"no stored series of {', '.join(f'`{c}`' for c in missing)} in scenario `{scenario}`")
    return episodes


def _torque_limits(meta: dict, scenario: str) -> np.ndarray | None:
    """The plant's torque limits (N m) from its model (compiled, not simulated); None if unreadable."""
    from ..arm import load_arm
    from ..scenario import scenario_from_dict

    for d in meta.get("scenarios", []):
        if d["name"] == scenario:
            try:
                s = scenario_from_dict(d)
                return load_arm(s.model, s.plant).torque_limit
            except Exception:  # noqa: BLE001  (a model moved or changed since the run: no limit line)
                return None
    return None


def _read_analysis(out: Path) -> tuple[dict, str]:
    """analysis.json and, when it is missing or unreadable, why (empty string when fine)."""
    # A missing file is stated in the report; an unreadable one is an error (ResultsError, exit 2).
    if not (out / "analysis.json").exists():
        return {}, "`analysis.json` is missing"
    return read_analysis(out), ""


def _scenario_hash(rows: Sequence[dict], scenario: str) -> str | None:
    return next((r.get("scenario_hash") for r in rows if r["scenario"] == scenario), None)


def _identification(out: Path, rows: Sequence[dict], analysis: dict, problem: str):
    """The stored identification that Figs. 2 and 3 show, or MissingInput."""
    if problem:
        raise MissingInput(problem)
    ident = analysis.get("identification")
    if not ident and analysis.get("identification_scenario"):      # analysis.json of an older flexbench
        raise MissingInput("this run stored no identification spectra (an older flexbench drew Figs. 2-3 at "
                           "run time only); run the suite again to store them")
    if not ident:
        raise MissingInput("no controller of this run identified the plant (analysis.json names no identification)")
    if ident.get("error"):
        raise MissingInput(f"the identification on scenario `{ident['scenario']}` failed at run time: {ident['error']}")
    path = out / ident["spectra"]
    try:
        return ident["scenario"], load_spectra(path, _scenario_hash(rows, ident["scenario"]))
    except SpectraError as exc:
        raise MissingInput(str(exc)) from None


def _eigen_table(entries: dict) -> list[str]:
    lines = ["| controller | method | dominant eigenvalues (1/s) | at rest |", "|---|---|---|---|"]
    for ctrl, entry in entries.items():
        method = "—" if isinstance(entry, list) else _METHODS.get(entry.get("method", ""), entry.get("method", "?"))
        if isinstance(entry, dict) and entry.get("order") is not None:
            method += f", order {entry['order']}"
        rate = growth_rate(entry)
        verdict = "—" if rate is None else "**growing**" if rate > 0 else "stable"
        lines.append(f"| {ctrl} | {method} | {dominant_text(entry)} | {verdict} |")
    return lines


def _growing(rows: Sequence[dict], entries: dict) -> list[str]:
    """The episodes that finished ``ok`` although their loop at rest is unstable (they grow; a longer
    episode would diverge)."""
    out = []
    for ctrl, entry in entries.items():
        rate = growth_rate(entry)
        if rate is not None and rate > 0:
            ok = [r for r in rows if r["controller"] == ctrl and r["status"] == "ok"]
            if ok:
                out.append(f"- {ctrl}: **growing** — {len(ok)} episode(s) finished ok, but the closed loop at rest "
                           f"is unstable (largest real part of its eigenvalues {rate:+.3g} 1/s: the error grows "
                           f"by e per {1 / rate:.3g} s)")
    return out


def write_report(out: Path, *, suite=None, rows: Sequence[dict] | None = None, episodes: Sequence | None = None,
                 jobs: int | None = None, meanwhile: Callable[[], object] | None = None) -> Path:
    """Write ``out/report.md`` and the figures it links (``out/figures/*.png|svg|pdf``).

    Parameters
    ----------
    out : Path
        A run directory.
    suite : Suite, optional
        Unused (the report reads the files); kept for callers that pass it.
    rows, episodes : optional
        The results rows and stored episodes when the caller has them already; read from ``out``
        otherwise.
    jobs : int, optional
        Worker processes that save the figures (default: the machine's cores; 1: in this process).
    meanwhile : callable, optional
        Called once every figure is drawn, while the workers save them (the run's recording).

    Returns
    -------
    Path
        ``out/report.md``.
    """
    out = Path(out)
    meta, file_rows = read_rows(out)
    rows = list(rows) if rows is not None else file_rows
    if episodes is None:
        episodes = representative_series(out, rows)
    aggs = aggregate(rows)
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    title = meta.get("suite", out.name)
    rep = _Report(out, jobs)
    _write_sections(rep, out, rows, episodes, meta, aggs, scenarios, title)
    failed = rep.flush(meanwhile)
    path = out / "report.md"
    atomic_write_text(path, "\n".join(rep.lines))
    if failed is not None:
        raise failed
    return path


def _write_sections(rep: _Report, out: Path, rows, episodes, meta, aggs, scenarios, title) -> None:
    rep.add(f"# flexbench report: {title}", "")
    if meta.get("description"):
        rep.add(meta["description"], "")
    rep.add(f"Suite file `{meta.get('source', '?')}`, suite hash `{meta.get('suite_hash', '?')}`, seed "
            f"{meta.get('seed', '?')}, {meta.get('seeds', '?')} seed(s) per scenario and controller; "
            f"flexbench {meta.get('flexbench_version', '?')}, MuJoCo {meta.get('mujoco_version', '?')}"
            + (f", commit {meta['git_commit']}" if meta.get("git_commit") else "") + ".",
            "", "Regenerate with `flexbench report " + str(out) + "` (reads the results files only).", "")
    analysis, analysis_problem = _read_analysis(out)
    if meta.get("report") == "paper":
        _paper_section(rep, rows, episodes, meta, analysis, analysis_problem)
    if meta.get("report") == "paper-sweep":
        rep.add("## The paper's claims across ε and seeds", "",
                "Fraction of seeds for which each claim holds (criteria as for the `paper` suite, "
                "docs/results.md): claims 1 and 2 with the right ε assumed, claim 3 with ε "
                "under-estimated by the Fig. 6 ratio (assumed/true = 0.75).", "",
                paper_sweep_table(rows, meta), "")
    from .figures import iter_robustness_figures
    from .leaderboard import params_text, success_judge

    rep.add(*params_text(meta))
    judge, upper = success_judge(meta, rows)
    for k, drawn in enumerate(iter_robustness_figures(rows, judge, upper)):
        if k == 0:
            rep.add("## Robustness curves", "")
        rep.figure(drawn.label, lambda d=drawn: d)
    figures_per_scenario = len(scenarios) <= MAX_SCENARIO_FIGURES
    if not figures_per_scenario:
        rep.add(f"Tracking and torque figures are drawn for suites of up to {MAX_SCENARIO_FIGURES} scenarios; "
                f"this one has {len(scenarios)} (`flexbench view` shows every stored series).", "")
    for s in scenarios:
        _scenario_section(rep, s, rows, aggs, episodes, meta, analysis, figures_per_scenario)
    rep.add("Metrics: docs/results.md. Mean over the finished episodes, ± the 95 % confidence half-width "
            "when there are several seeds.", "")


def _paper_section(rep: _Report, rows, episodes, meta, analysis: dict, analysis_problem: str) -> None:
    from .figures import identification_figures, tracking_figure

    rep.add("## The paper's claims", "")
    if analysis_problem:
        rep.add(f"*No closed-loop eigenvalues: {analysis_problem} (`flexbench run` writes it).*", "")
    figs = {1: ("Fig. 4", "nominal", ["slow"], "slow control only, ε = 0.01"),
            2: ("Fig. 5", "nominal", ["composite", "stochastic"], "composite and stochastic control, ε = 0.01"),
            3: ("Fig. 6", "mismatch", ["composite", "stochastic"],
                "composite and stochastic control, ε = 0.015 assumed, true ε = 0.02")}
    names = {1: "fig4_slow", 2: "fig5_composite_stochastic", 3: "fig6_mismatch"}
    for c in paper_claims(rows, episodes, meta, analysis):
        rep.add(f"**Claim {c.number}** — {c.text}", "", f"*Verdict: {c.verdict}.* {c.evidence}", "")
        label, scen, ctrls, what = figs[c.number]
        rep.figure(label, lambda scen=scen, ctrls=ctrls, n=names[c.number], what=what: tracking_figure(
            _need(_episodes_of(episodes, scen, ctrls), scen, ctrls), n, what))
    rep.add("Why, and under which conditions claim 3 holds: docs/paper.md (`flexbench run paper-sweep`, "
            "`python benchmarks/eigen_sensitivity.py`).", "")
    rep.add("## Identification on the plant (hammer test)", "")
    try:
        scen, result = _identification(rep.out, rows, analysis, analysis_problem)
        drawn = identification_figures(result, what=f"scenario `{scen}`")
    except MissingInput as exc:
        for label in ("Fig. 2", "Fig. 3"):
            rep.missing(label, str(exc))
        return
    for label, d in zip(("Fig. 2", "Fig. 3"), drawn):
        rep.figure(label, lambda d=d: d)


def _scenario_section(rep: _Report, s: str, rows, aggs, episodes, meta, analysis: dict, figures: bool) -> None:
    from .figures import torque_figure, tracking_figure

    rep.add(f"## Scenario `{s}`", "", metrics_table(aggs, s), "")
    failed = [r for r in rows if r["scenario"] == s and r["status"] != "ok"]
    for r in failed[:10]:
        rep.add(f"- {r['controller']} seed {r['seed']}: **{r['status']}** — {r['message']}")
    if failed:
        rep.add("")
    entries = analysis.get("eigenvalues", {}).get(s)
    growing = _growing([r for r in rows if r["scenario"] == s], entries or {})
    if growing:
        rep.add(*growing, "")
    if entries:
        rep.add("Closed-loop eigenvalues at rest, largest real part first (1/s; continuous-time equivalents of "
                "the sampled loop of plant and controller linearised at rest, `flexbench.analysis`: the exact "
                "Jacobian for estimator-based controllers, the ERA from plant-state perturbations for the others):",
                "", *_eigen_table(entries), "")
    if not figures:
        return
    eps = _episodes_of(episodes, s, controllers_in_order(rows))
    stem = safe_name(s)

    def need_any():
        if not eps:
            raise MissingInput(f"no stored series in scenario `{s}`")
        return eps

    rep.figure(f"Tracking, `{s}`", lambda: tracking_figure(need_any(), f"tracking_{stem}", f"scenario `{s}`"))
    rep.figure(f"Torque and deflection, `{s}`",
               lambda: torque_figure(need_any(), f"torque_{stem}", _torque_limits(meta, s), f"scenario `{s}`"))
