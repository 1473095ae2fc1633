"""The products of a finished run, made from its files: the identification records, the Rerun
recording, the ``paper`` report's analysis and ``report.md`` with its figures."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .controllers.base import registry
from .errors import ResultsError, ScenarioError
from .harness import runtime_for
from .identify import IdentificationResult
from .results import atomic_write_text, file_stem, representative_series
from .rundir import RunDir
from .scenario import Scenario, Suite

__all__ = ["save_identification", "finish_run", "paper_analysis", "write_scenario_recording", "write_overlay_recording"]


def save_identification(out: Path, scenario: Scenario, shaping: dict) -> Path:
    """Write the scenario's identified shaping filter with its units, replacing a file that differs or
    cannot be read; returns its path."""
    from .report.identification import shaping_record

    d = out / "identification"
    d.mkdir(exist_ok=True)
    p = d / f"{file_stem(scenario.name)}.json"
    text = json.dumps(shaping_record(shaping, scenario=scenario.name, scenario_hash=scenario.hash()), indent=1) + "\n"
    try:
        if p.read_text() == text:
            return p
    except (OSError, UnicodeDecodeError):
        pass
    atomic_write_text(p, text)
    return p


def finish_run(suite: Suite, out: Path, rows: list[dict], *, record: bool, report: bool, decimate: int = 1,
            modes: dict | None = None, jobs: int | None = None,
            identification: IdentificationResult | None = None) -> None:
    """The report and the recording of a finished run; ``modes`` and ``identification``: the
    eigenvalues and the first scenario's identification of a ``paper`` report (see
    :func:`paper_analysis`); ``jobs``: worker processes that save the report's figures (default: the
    machine's cores)."""
    episodes = representative_series(out, rows)

    def recording() -> None:
        from .recording import ViewOptions, write_recording

        arms = {s.name: runtime_for(s).plant_arm for s in suite.scenarios}
        # the user's own controllers (plug-ins, variants of them) are never hidden by default
        mine = frozenset(c.name for c in suite.controllers if (c.target or c.name) not in registry())
        write_recording(out / f"{suite.name}.rrd", suite.name, episodes, arms,
                        scenario_order=[s.name for s in suite.scenarios], decimate=decimate,
                        view=ViewOptions(always_shown=mine))

    if report:
        from .report import write_report

        if suite.report == "paper":
            paper_analysis(suite, out, modes, identification)
        # The recording while the report's figures are saved: by workers forked once the last is
        # drawn, before the recording's native threads exist in this process.
        write_report(out, suite=suite, rows=rows, episodes=episodes, jobs=jobs, meanwhile=recording if record else None)
    elif record:
        recording()


def paper_analysis(suite: Suite, out: Path, modes: dict, identification: IdentificationResult | None = None) -> dict:
    """The physics behind the ``paper`` report, computed at run time (``flexbench report`` only reads it).

    * The closed-loop eigenvalues at rest of every controller in every scenario
      (:func:`flexbench.analysis.loop_modes`: the exact Jacobian for estimator-based controllers, the
      ERA for any other, or the reason a controller is skipped), as ``[re, im]`` pairs in 1/s.
    * When a controller identifies the plant: the identification of the first scenario (Figs. 2 and
      3), its shaping filter with units and its spectra, in ``identification/<name>.json|.npz``
      (:mod:`flexbench.report.identification`); the other scenarios' shaping-filter records get the
      same ``_meta`` with units.

    ``modes``: the eigenvalues, computed by the runner on its workers; ``identification``: the first
    scenario's, with its spectra, from the runner's identification stage
    (:func:`flexbench.runner.identify_suite`; None when no controller identifies). Written to
    ``analysis.json``; returns its content.
    """
    import re

    from .analysis import EIGENVALUE_UNITS
    from .report.identification import safe_name, save_spectra

    analysis: dict[str, Any] = {"units": {"eigenvalues": EIGENVALUE_UNITS}, "eigenvalues": modes}
    if identification is not None:
        first = suite.scenarios[0]
        json_path, npz_path = save_spectra(out / "identification", safe_name(first.name), identification,
                                           scenario=first.name, scenario_hash=first.hash())
        analysis["identification"] = {"scenario": first.name, "shaping": f"identification/{json_path.name}",
                                      "spectra": f"identification/{npz_path.name}"}
    # One [re, im] pair per line: the file stays readable at thousands of eigenvalues.
    text = re.sub(r"\[\s+(\S+),\s+(\S+)\s+\]", r"[\1, \2]", json.dumps(analysis, indent=1))
    atomic_write_text(out / "analysis.json", text + "\n")
    return analysis


def write_scenario_recording(run_dir: Path, scenario: str, decimate: int = 1) -> Path:
    """A recording of one scenario of a finished run, ``DIR/<suite>.<scenario>.rrd``, from its files."""
    from .recording import write_recording
    from .results import read_rows
    from .scenario import scenario_from_dict

    run_dir = Path(run_dir)
    with RunDir(run_dir, "run", "update", option=str(run_dir)) as rundir:
        meta, _ = read_rows(run_dir)
        known = {d["name"]: d for d in meta.get("scenarios", [])}
        if scenario not in known:
            raise ScenarioError(f"--scenario {scenario!r}: not in this run; scenarios: {', '.join(known)}")
        _, rows = read_rows(run_dir)
        episodes = representative_series(run_dir, [r for r in rows if r["scenario"] == scenario])
        try:
            arm = runtime_for(scenario_from_dict(known[scenario])).plant_arm
        except (KeyError, TypeError, ValueError) as exc:
            raise ResultsError(f"{run_dir / 'results.json'}: scenario {scenario!r} cannot be read back "
                               f"({type(exc).__name__}: {exc})") from None
        suite = str(meta.get("suite", "run"))
        path = run_dir / f"{file_stem(suite)}.{file_stem(scenario)}.rrd"
        out = write_recording(path, f"{suite}/{scenario}", episodes, {scenario: arm},
                              scenario_order=[scenario], decimate=decimate)
        rundir.record([path])
        return out


def write_overlay_recording(run_a: Path, run_b: Path, decimate: int = 1) -> Path:
    """One recording of two finished runs overlaid, the comparison made after changing a gain: every
    scenario of B (that A has too) with each controller of both runs, labelled ``<controller> (A)`` and
    ``<controller> (B)``; written to ``B/<suite>.vs.<A's directory name>.rrd`` (a file of B's run
    directory) and returned."""
    import dataclasses

    from .recording import write_recording
    from .results import read_rows
    from .scenario import scenario_from_dict

    run_a, run_b = Path(run_a), Path(run_b)
    with RunDir(run_a, "run", "update", option=str(run_a)):
        meta_a, rows_a = read_rows(run_a)
        eps_a = representative_series(run_a, rows_a)
    with RunDir(run_b, "run", "update", option=str(run_b)) as rundir:
        meta_b, rows_b = read_rows(run_b)
        known = {d["name"]: d for d in meta_b.get("scenarios", [])}
        shared = [n for n in known if any(r["scenario"] == n for r in rows_a)]
        if not shared:
            raise ScenarioError(f"{run_a} and {run_b}: no scenario in common; nothing to overlay")
        episodes = [dataclasses.replace(e, controller=f"{e.controller} ({label})")
                    for label, eps in (("A", eps_a), ("B", representative_series(run_b, rows_b)))
                    for e in eps if e.scenario in shared]
        try:
            arms = {n: runtime_for(scenario_from_dict(known[n])).plant_arm for n in shared}
        except (KeyError, TypeError, ValueError) as exc:
            raise ResultsError(f"{run_b / 'results.json'}: a scenario cannot be read back "
                               f"({type(exc).__name__}: {exc})") from None
        suite = str(meta_b.get("suite", "run"))
        path = run_b / f"{file_stem(suite)}.vs.{file_stem(run_a.resolve().name)}.rrd"
        out = write_recording(path, f"{suite}: {run_a.name} (A) vs {run_b.name} (B)", episodes, arms,
                              scenario_order=shared, decimate=decimate)
        rundir.record([path])
        return out
