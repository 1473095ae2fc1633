"""Speed on the 7-joint Panda (14 degrees of freedom), measured in one run and printed as ratios.

    python benchmarks/panda_speed.py

1. The plant's ``mj_step`` (RK4 at 0.25 ms, 7 links + 7 rotors) and the harness's sampled-data loop
   with a zero-torque controller over the bare loop of the same physics (4 ``mj_step`` per 1 ms
   control period; :func:`speed.harness_overhead`, gravity off so that zero torque holds the arm).
2. Each built-in controller's cost per control step at B = 1 and per episode-step at B = 64 on the
   ``seven-link`` suite's ``joint`` scenario cut to ``DURATION`` s (the harness's ``compute_us_mean``:
   the controller's own time per step, set-up excluded), with the suite's parameters
   (:func:`speed.controller_batch_cost`), in µs and in the Panda's ``mj_step``s of item 1.
3. Batched Monte Carlo on two workers (:func:`speed.throughput`, B = 64): episode-steps/s of
   ``pd-gravity`` and of the stochastic scheme (``stochastic-model``) against the bare batched
   physics (a zero-torque BatchController in the same batches); target >= 0.7x.

Episodes are cut to ``DURATION`` = 0.3 s (300 control steps) so that the whole script finishes on a loaded
machine (a run with 1 s episodes did not in 25 min); item 3 runs before item 2, whose lines are printed
one controller at a time; the load average is printed before and after.

    python benchmarks/panda_speed.py --interleave [CONTROLLER]

times item 3's bare physics and CONTROLLER (default ``pd-gravity``) in turn instead (physics, it, physics; one worker,
three rounds), each round's ratio against the mean of the physics around it: how much the load moves it.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from speed import controller_batch_cost, harness_overhead, throughput  # noqa: E402

from flexbench.controllers import registry  # noqa: E402
from flexbench.loading import load_suite  # noqa: E402


#: Episode length of items 2 and 3 (s).
DURATION = 0.3


def seven_link(duration: float = DURATION):
    """The seven-link suite's ``joint`` scenario cut to ``duration`` s, and its controller specs keyed
    by the registry name they run (``stochastic`` -> the suite's ``stochastic-model``)."""
    suite = load_suite("seven-link")
    scen = next(s for s in suite.scenarios if s.name == "joint")
    specs = {(c.controller or c.name): c for c in suite.controllers}
    return dataclasses.replace(scen, duration=duration), specs


def interleaved_rounds(rounds: int = 3, name: str = "pd-gravity") -> None:
    """Item 3's two rates timed in turn, ``rounds`` times (see the module docstring); ``name`` the
    controller (a registry name of the suite's specs, default pd-gravity)."""
    scen, specs = seven_link()
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    for r in range(rounds):
        z = throughput("zero-batch", 64, 64, scenario=scen, workers=1)
        p = throughput(specs[name], 64, 64, scenario=scen, workers=1)
        z2 = throughput("zero-batch", 64, 64, scenario=scen, workers=1)
        print(f"round {r}: physics {z:,.0f}  {name} {p:,.0f}  physics {z2:,.0f} episode-steps/s: "
              f"ratio {p / ((z + z2) / 2):.3f}", flush=True)


def main() -> None:
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    h = harness_overhead(n_steps=500, pairs=31, model="panda", substeps=4, gravity=False)
    step_us = h["bare_us"] / 4
    print(f"1. panda mj_step: {step_us:.2f} us (bare 1 ms period {h['bare_us']:.2f} us = 4 steps); "
          f"harness loop {h['harness_us']:.2f} us per period: ratio {h['ratio']:.3f} "
          f"(quartiles of 31 pairs {h['ratio_q1']:.3f}-{h['ratio_q3']:.3f})", flush=True)
    scen, specs = seven_link()
    phys = throughput("zero-batch", 64, 64, scenario=scen)
    print(f"3. batched Monte Carlo, B = 64, 2 workers: bare physics {phys:,.0f} episode-steps/s", flush=True)
    for name in ("pd-gravity", "stochastic"):
        rate = throughput(specs[name], 64, 64, scenario=scen)
        print(f"   {specs[name].name:18s} {rate:10,.0f} episode-steps/s = {rate / phys:.3f} x the physics", flush=True)
    print(f"2. controller cost on seven-link 'joint' ({DURATION} s), us per step and in panda mj_steps "
          f"({step_us:.2f} us):")
    print(f"   {'controller':24s} {'B=1 us':>8s} {'mj_steps':>8s} {'B=64 us':>8s} {'mj_steps':>8s} {'ok/64':>6s}")
    # one controller at a time, each line printed when it is measured (the slowest take minutes under load)
    for name in sorted(n for n in registry() if n not in ("zero-batch", "policy", "remote")):
        for _, (one, batched, ok) in controller_batch_cost(64, scenario=scen, specs=specs, names=[name]).items():
            print(f"   {name:24s} {one:8.1f} {one / step_us:8.2f} {batched:8.2f} {batched / step_us:8.2f} {ok:6d}",
                  flush=True)
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))


if __name__ == "__main__":
    if sys.argv[1:2] == ["--interleave"]:
        interleaved_rounds(name=sys.argv[2] if len(sys.argv) > 2 else "pd-gravity")
    else:
        main()
