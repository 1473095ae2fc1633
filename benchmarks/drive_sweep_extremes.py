"""A board's drive sweeps at their first and last points, one episode each with one controller: a quick
look that the ranges run and grade (the criterion's metrics per point) before a whole board is run.

    python benchmarks/drive_sweep_extremes.py leaderboard-seven-link pd-gravity

Per point: status, the largest error after the motion (rad), the residual oscillation (rad), the peak
command over its motor's limit (the saturation criterion's ``torque_cmd_ratio``), and the wall time.
"""

from __future__ import annotations

import sys
import time

from flexbench.harness import run_episode
from flexbench.loading import load_suite

suite_name, controller = (sys.argv[1:3] + ["leaderboard-seven-link", "pd-gravity"][len(sys.argv[1:3]):])
suite = load_suite(suite_name, controllers=[controller])
sweeps: dict[str, list] = {}
for s in suite.scenarios:
    if s.family == "drive":
        sweeps.setdefault(s.name.split("[")[0], []).append(s)
print(f"{suite_name}, {controller}: {len(sweeps)} drive sweeps")
for points in sweeps.values():
    for s in (points[0], points[-1]):
        t0 = time.perf_counter()
        ep = run_episode(s, suite.controllers[0], 0)
        m = ep.metrics
        print(f"{s.name[:60]:60s} {ep.status:9s} after {m['max_error_after_motion']:.3g}  ringing "
              f"{m['residual_oscillation']:.3g}  cmd/limit {m['torque_cmd_ratio']:.3g}  {time.perf_counter() - t0:.1f} s",
              flush=True)
