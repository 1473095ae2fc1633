"""The sizes a board's drive family is scaled to: the nominal scenario's episode of pd-gravity.

    python benchmarks/drive_board_sizes.py leaderboard-two-link

Per joint: the torque limit, the spring stiffness k, the rotor's inertia and damping, the largest
spring deflection |phi - theta| and motor speed of the episode, the reference's peak speed and the
largest applied torque (the comments above the suite's drive sweeps quote these).
"""

from __future__ import annotations

import sys

import numpy as np

from flexbench.harness import run_episode, runtime_for
from flexbench.loading import load_suite
from flexbench.reference import sample_reference

suite = load_suite(sys.argv[1] if len(sys.argv) > 1 else "leaderboard", controllers=["pd-gravity"])
scenario = next(s for s in suite.scenarios if s.name == "nominal")
ep = run_episode(scenario, suite.controllers[0], 0)
arm = runtime_for(scenario).plant.arm
m = arm.model
ref = sample_reference(scenario.reference, ep.t, ep.theta.shape[1])
fmt = lambda a: " / ".join(f"{v:.3g}" for v in np.atleast_1d(a))  # noqa: E731
print(f"{suite.name}: nominal, pd-gravity, status {ep.status}")
print(f"  torque limit           {fmt(arm.torque_limit)} N m")
print(f"  k                      {fmt(arm.stiffness)} N m/rad")
print(f"  rotor damping          {fmt(m.dof_damping[arm.phi_dof])} N m s/rad")
print(f"  rotor inertia (M_ii)   {fmt(m.dof_M0[arm.phi_dof])} kg m^2")
print(f"  max |phi - theta|      {fmt(np.abs(ep.phi - ep.theta).max(axis=0))} rad")
print(f"  reference peak speed   {fmt(np.abs(ref[:, 1]).max(axis=0))} rad/s")
print(f"  max |phi'|             {fmt(np.abs(ep.phi_dot).max(axis=0))} rad/s")
print(f"  max |tau|              {fmt(np.abs(ep.tau).max(axis=0))} N m")
