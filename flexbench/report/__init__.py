"""Reports from results alone: aggregates, the paper's claims, figures and ``report.md``.

The report reads a run directory's files (``results.json``, the stored series, ``analysis.json``,
the identification spectra) and never re-runs physics. One concept per module:

* :mod:`~flexbench.report.aggregate` — statistics per scenario and controller over the seeds;
* :mod:`~flexbench.report.claims` — the paper's three claims, their criteria and verdicts;
* :mod:`~flexbench.report.labels` — human names with units, number and eigenvalue formats;
* :mod:`~flexbench.report.identification` — the identification records (shaping filter, spectra);
* :mod:`~flexbench.report.figures` — the figures (the only matplotlib user, imported on first use);
* :mod:`~flexbench.report.saving` — figures saved side by side in worker processes (the same bytes);
* :mod:`~flexbench.report.markdown` — ``report.md`` with every figure and its caption.
"""

from .aggregate import aggregate
from .claims import CRITERIA, Claim, paper_claims, paper_sweep_table
from .figures import (Drawn, identification_figures, robustness_figures, save, torque_figure,
                      tracking_figure)
from .markdown import metrics_table, write_report

__all__ = ["aggregate", "paper_claims", "paper_sweep_table", "write_report", "CRITERIA", "Claim",
           "identification_figures", "robustness_figures", "tracking_figure", "torque_figure", "Drawn",
           "save", "metrics_table"]
