"""Claim 3 of Lee & Nam with equal tuning: the stochastic against the composite controller, seed by seed
(docs/paper.md, "Claim 3 with equal tuning").

    python benchmarks/paper_tune_claim3.py results/paper-tune-base results/paper-tune-tuned [more run dirs]

For each run directory (a ``flexbench run`` of ``paper-tune`` or ``paper-sweep`` with the controllers
composite and stochastic) and each scenario: both controllers' mean RMS error over the finished
episodes, the seeds each finished, and on how many common seeds the stochastic controller has the
lower RMS error or finished where the composite did not (the paper's "more robust", the criterion of
flexbench.report.claims.beats; docs/results.md).
The episodes of a seed share the noise (common random numbers), so the seed-by-seed count is paired.
Reads results.csv only; prints, asserts nothing.
"""

from __future__ import annotations

import csv
import math
import sys
from collections import defaultdict
from pathlib import Path


def _rows(run: Path) -> list[dict]:
    with open(run / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


def main(runs: list[str]) -> None:
    print(f"{'run':28s} {'scenario':30s} {'composite RMS':>14s} {'stochastic RMS':>15s} {'ok c/s':>8s} "
          f"{'stoch. lower':>12s}")
    for run in map(Path, runs):
        rms: dict[tuple[str, str], dict[str, float]] = defaultdict(dict)
        for r in _rows(run):
            rms[(r["scenario"], r["controller"])][r["seed"]] = (float(r["rms_error"]) if r["status"] == "ok"
                                                                else math.inf)
        for scenario in dict.fromkeys(s for s, _ in rms):
            c, s = rms.get((scenario, "composite"), {}), rms.get((scenario, "stochastic"), {})
            if not c or not s:
                continue
            mean = {}
            for k, d in (("c", c), ("s", s)):
                done = [v for v in d.values() if math.isfinite(v)]
                mean[k] = sum(done) / len(done) if done else math.nan      # NaN: none finished
            ok = f"{sum(map(math.isfinite, c.values()))}/{sum(map(math.isfinite, s.values()))}"
            common = sorted(set(c) & set(s))
            lower = sum(math.isfinite(s[k]) and s[k] < c[k] for k in common)
            print(f"{run.name:28s} {scenario:30s} {mean['c']:14.4g} {mean['s']:15.4g} {ok:>8s} "
                  f"{lower:>7d}/{len(common):<4d}")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
