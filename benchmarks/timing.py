"""Timing helpers shared by the speed scripts of ``benchmarks/``."""

from __future__ import annotations

import time

import mujoco

from flexbench.arm import load_arm


def bare_mj_step_us(n: int = 5000) -> float:
    """µs per ``mj_step`` of the paper's single link (RK4, 1 ms) in a bare Python loop of ``n`` steps:
    the yardstick that the scripts divide controller costs by, measured in the same run."""
    m = load_arm("single_link").model
    d = mujoco.MjData(m)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    return (time.perf_counter() - t0) / n * 1e6
