"""How closely the joint-torque sensor's readings match the physics, effect by effect (the single
link driven open loop over 2 s, tests/test_drive_sensors.py).

    python benchmarks/drive_sensor_error.py

For each effect: the largest difference between ``tau_j`` and the torque that accelerates the link,
``J_l theta'' + B_l theta' + (m g l/2) sin(theta)`` (theta'' a central difference of the recorded
speed), beside the same for the linear reading ``k (phi - theta)``; and the largest difference
between ``tau_j_dot`` and the central difference of ``tau_j`` (away from the curve's kinks), beside
the same for ``k (phi' - theta')``. The Dahl cases at the timesteps 1, 0.5 and 0.25 ms.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from test_drive_sensors import (B_L, EFFECTS, J_L, MGL, TORQUE, central_difference_error, linear,  # noqa: E402
                                run, u_strong)

for effect, (overrides, theta0, kinks) in EFFECTS.items():
    for h in ((1e-3, 5e-4, 2.5e-4) if "hysteresis" in effect else (1e-3,)):
        out = run(overrides, TORQUE, N=int(round(2.0 / h)), theta0=theta0, u=u_strong, h=h)
        th, w = out.qpos[:, 0], out.qvel[:, 0]
        drive = J_L * (w[2:] - w[:-2]) / (2 * h) + B_L * w[1:-1] + MGL * np.sin(th[1:-1])
        err_tau = np.abs(out.y[1:-1, 2] - drive).max()
        lin_tau = np.abs(linear(out)[0][1:-1] - drive).max()
        err_rate, lin_rate = central_difference_error(out, kinks, h)
        print(f"{effect:17s} h = {h * 1e3:4.2f} ms: tau_j {err_tau:.1e} N m (linear {lin_tau:.1e}), "
              f"tau_j_dot {err_rate:.1e} N m/s (linear {lin_rate:.1e})")
