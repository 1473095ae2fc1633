"""``flexbench compare DIR_A DIR_B``: the change of each metric between two result sets.

For every (scenario, controller) present in both runs and every metric, the mean over finished
episodes in A and in B, the difference B - A, and a flag when the difference is larger than the
two 95 % confidence half-widths combined, ``sqrt(ci_A^2 + ci_B^2)`` (several seeds are needed for a
confidence interval; with one seed per run no difference is flagged). Reads results files only.
"""

from __future__ import annotations

import math
from pathlib import Path

from .errors import ScenarioError
from .metrics import METRICS
from .report import aggregate
from .results import read_rows

__all__ = ["compare_runs", "compare_rows"]

_COMPARED = ("rms_error", "max_error", "max_error_after_motion", "residual_oscillation", "rms_torque",
             "peak_torque", "rms_deflection", "compute_us_mean")


def compare_rows(rows_a: list[dict], rows_b: list[dict]) -> list[dict]:
    """One entry per (scenario, controller, metric) found in both: means, difference, significance."""
    agg_a = {(a["scenario"], a["controller"]): a for a in aggregate(rows_a)}
    agg_b = {(b["scenario"], b["controller"]): b for b in aggregate(rows_b)}
    out = []
    for key, a in agg_a.items():
        b = agg_b.get(key)
        if b is None:
            continue
        for m in _COMPARED:
            ma, mb = a[f"{m}_mean"], b[f"{m}_mean"]
            ca, cb = a[f"{m}_ci95"], b[f"{m}_ci95"]
            diff = mb - ma
            ci = math.sqrt(ca**2 + cb**2) if math.isfinite(ca) and math.isfinite(cb) else float("nan")
            out.append({"scenario": key[0], "controller": key[1], "metric": m, "a": ma, "b": mb, "diff": diff,
                        "rel": diff / abs(ma) if ma else float("nan"), "ci": ci,
                        "significant": bool(math.isfinite(ci) and abs(diff) > ci),
                        "finished_a": f"{a['n_ok']}/{a['n']}", "finished_b": f"{b['n_ok']}/{b['n']}"})
    return out


def _f(x: float) -> str:
    return f"{x:.4g}" if math.isfinite(x) else "—"


def compare_runs(dir_a: Path, dir_b: Path) -> str:
    """A text table of the differences between two run directories."""
    meta_a, rows_a = read_rows(dir_a)
    meta_b, rows_b = read_rows(dir_b)
    entries = compare_rows(rows_a, rows_b)
    if not entries:
        raise ScenarioError(f"{dir_a} and {dir_b} have no (scenario, controller) pair in common")
    lines = [f"A = {dir_a} ({meta_a.get('suite', '?')}), B = {dir_b} ({meta_b.get('suite', '?')})",
             "diff = B - A; * = beyond the combined 95 % confidence intervals", ""]
    head = f"{'scenario':22s} {'controller':16s} {'metric':24s} {'A':>10s} {'B':>10s} {'diff':>10s} {'rel':>8s} {'±ci':>9s}"
    lines += [head, "-" * len(head)]
    for e in entries:
        rel = f"{e['rel']:+.1%}" if math.isfinite(e["rel"]) else "—"
        lines.append(f"{e['scenario'][:22]:22s} {e['controller'][:16]:16s} {e['metric']:24s} {_f(e['a']):>10s} "
                     f"{_f(e['b']):>10s} {_f(e['diff']):>10s} {rel:>8s} {_f(e['ci']):>9s}"
                     + (" *" if e["significant"] else ""))
    n_sig = sum(e["significant"] for e in entries)
    lines += ["", f"{n_sig} of {len(entries)} differences are beyond the confidence intervals "
              f"(units: {', '.join(sorted({METRICS[m] for m in _COMPARED}))})."]
    return "\n".join(lines)
