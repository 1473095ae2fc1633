"""A run's results as one Markdown table: controllers x scenarios, the mean of a metric over each
cell's finished episodes (``(k/n ok)`` where some did not finish), and the count of each status.

    python benchmarks/suite_table.py RUN_DIR/results.csv [METRIC]      # METRIC: default rms_error
"""

from __future__ import annotations

import csv
import sys
from collections import Counter, defaultdict


def short(scenario: str) -> str:
    """A column label: ``eps-ratio[eps_ratio=0.5]`` -> ``ε 0.5`` and the like."""
    for prefix, label in (("eps-ratio[eps_ratio=", "ε "), ("noise[noise_std=", "σ "),
                          ("payload[payload_change=", "payload ")):
        if scenario.startswith(prefix):
            return label + scenario[len(prefix):].rstrip("]")
    return scenario


def table(rows: list[dict], metric: str) -> list[str]:
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    values, counts = defaultdict(list), defaultdict(lambda: [0, 0])
    for r in rows:
        key = (r["controller"], r["scenario"])
        counts[key][1] += 1
        if r["status"] == "ok":
            counts[key][0] += 1
            values[key].append(float(r[metric]))
    out = ["| controller | " + " | ".join(short(s) for s in scenarios) + " |",
           "|---|" + "---|" * len(scenarios)]
    for c in controllers:
        cells = []
        for s in scenarios:
            v, (ok, n) = values[(c, s)], counts[(c, s)]
            text = f"{sum(v) / len(v):.3g}" if v else "—"
            cells.append(text if ok == n else f"{text} ({ok}/{n} ok)")
        out.append(f"| `{c}` | " + " | ".join(cells) + " |")
    return out


def main(argv: list[str]) -> int:
    if not 1 <= len(argv) <= 2:
        print(__doc__.strip().splitlines()[-1].strip(), file=sys.stderr)
        return 2
    with open(argv[0], newline="") as f:
        rows = list(csv.DictReader(f))
    print("\n".join(table(rows, argv[1] if len(argv) == 2 else "rms_error")))
    print(f"\nstatuses: {dict(Counter(r['status'] for r in rows))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
