"""Compare the results.csv of two run directories column by column, the wall-clock and provenance
columns aside (they differ between runs of the same seeds by design):

    python benchmarks/same_results.py DIR_A DIR_B

Prints the rows and columns compared and how many cells differ (exit 1 if any does), and for each
column that differs how many cells and the largest relative difference |a - b| / max(|a|, |b|)
(inf: text, such as a status); used to show that a change of the code leaves every result as it was,
or by how much it changes them (docs/performance.md).
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

#: Columns that differ between two runs of the same suite and seeds (time, the code's identity).
SKIP = {"compute_us_mean", "compute_us_p99", "realtime_margin", "wall_time", "git_commit", "flexbench_version"}


def rows(d: str) -> list[dict]:
    with open(Path(d) / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


def main(a_dir: str, b_dir: str) -> int:
    a, b = rows(a_dir), rows(b_dir)
    if len(a) != len(b) or (a and set(a[0]) != set(b[0])):
        print(f"{a_dir} vs {b_dir}: {len(a)} and {len(b)} rows, columns "
              f"{sorted(set(a[0]) ^ set(b[0])) if a and b else '-'} differ")
        return 1
    cols = [c for c in (a[0] if a else {}) if c not in SKIP]
    diff = [(i, c, ra[c], rb[c]) for i, (ra, rb) in enumerate(zip(a, b)) for c in cols if ra[c] != rb[c]]
    print(f"{a_dir} vs {b_dir}: {len(a)} rows x {len(cols)} columns compared, {len(diff)} differ")
    for i, c, x, y in diff[:5]:
        print(f"  row {i + 1}, {c}: {x} vs {y}")
    by_column: dict[str, list[float]] = {}
    for _, c, x, y in diff:
        by_column.setdefault(c, []).append(relative(x, y))
    for c, rel in by_column.items():
        print(f"  column {c}: {len(rel)} cells differ, largest relative difference {max(rel):.1e}")
    return 1 if diff else 0


def relative(x: str, y: str) -> float:
    """|x - y| / max(|x|, |y|) of two cells (inf for text or a value against none)."""
    try:
        u, v = float(x), float(y)
    except ValueError:
        return float("inf")
    scale = max(abs(u), abs(v))
    return abs(u - v) / scale if scale > 0 else 0.0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    sys.exit(main(sys.argv[1], sys.argv[2]))
