"""Speed benchmarks, measured in one run on this machine and printed as µs/step and ratios.

    python -m flexbench.benchmarks.speed            # or: python benchmarks/speed.py
    python -m flexbench.benchmarks.speed --suites   # also the end-to-end suite timings (slower)

1. Harness overhead: a bare Python ``mj_step`` loop against the harness's sampled-data loop
   (measurement, noise, policy call, timing, recording, divergence checks) with a zero-torque
   controller, on the same model (the paper's single link, RK4 at 1 ms). Goal: ratio <= 1.5.
2. Controller cost: µs per control step of each built-in controller (the harness times every call),
   mean and p99, on the paper's nominal scenario.
3. With ``--suites``: the ``paper`` suite end to end (a fresh ``flexbench run paper``: identification,
   all episodes, figures, recording), and episodes/s of the ``paper-sweep`` suite's episode phase
   (identification and episodes, in fresh processes, report and recording excluded) at one and two
   workers.

The figures vary between machines and runs (a shared VM here); compare the ratios measured in one run.
Each timing is the best of several repetitions, interleaved so that slow phases of the machine hit
all variants alike.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from flexbench.arm import load_arm
from flexbench.controllers import Context, Controller
from flexbench.harness import run_episode
from flexbench.measurement import MeasurementSpec
from flexbench.plant import Plant
from flexbench.reference import ReferenceSpec, sample_reference
from flexbench.scenario import load_suite


class Zero(Controller):
    """Zero torque: measures the harness alone."""

    def reset(self, context: Context) -> None:
        self._u = np.zeros(context.n_joints)

    def step(self, t, y, ref):
        return self._u


def harness_overhead(n_steps: int = 5000, pairs: int = 15) -> dict:
    """µs/step of a bare ``mj_step`` loop and of the harness loop with a zero-torque controller, timed
    in back-to-back pairs; the ratio is the median of the pairs' ratios (robust to the shared
    machine's speed drifting between measurements), the µs figures the best of each."""
    arm = load_arm("single_link")
    m = arm.model
    d = mujoco.MjData(m)
    plant = Plant(arm, MeasurementSpec(("theta", "phi"), 1e-4), m.opt.timestep)
    times = np.arange(n_steps) * plant.dt
    ref = sample_reference(ReferenceSpec(), times, arm.n)
    noise = plant.draw_noise(np.random.default_rng(0), n_steps)
    zero = Zero()
    zero.reset(_ctx(plant))
    bare, loop, ratios = [], [], []
    for _ in range(pairs):
        mujoco.mj_resetData(m, d)
        t0 = time.perf_counter()
        for _ in range(n_steps):
            mujoco.mj_step(m, d)
        b = time.perf_counter() - t0
        plant.reset(np.zeros(1))
        t0 = time.perf_counter()
        plant.run(zero.step, times, ref, noise)
        h = time.perf_counter() - t0
        bare.append(b)
        loop.append(h)
        ratios.append(h / b)
    return {"bare_us": min(bare) / n_steps * 1e6, "harness_us": min(loop) / n_steps * 1e6,
            "ratio": float(np.median(ratios))}


def _ctx(plant: Plant):
    class C:
        n_joints = plant.n
    return C()


def controller_cost(repeats: int = 5) -> dict:
    """Mean and p99 controller time per step on the paper's nominal scenario: the best episode of
    ``repeats``, the controllers taken in turn so that slow phases of the machine hit all alike."""
    suite = load_suite("paper")
    scen = next(s for s in suite.scenarios if s.name == "nominal")
    best: dict[str, tuple[float, float]] = {}
    for _ in range(repeats):
        for spec in suite.controllers:
            m = run_episode(scen, spec, seed=1).metrics
            if spec.name not in best or m["compute_us_mean"] < best[spec.name][0]:
                best[spec.name] = (m["compute_us_mean"], m["compute_us_p99"])
    return best


def suite_timings(jobs_suite: str = "paper-sweep") -> dict:
    """The paper suite end to end (a fresh ``flexbench run paper`` process), and the episode phase of
    ``jobs_suite`` (identification and all episodes, with the workers' start-up; without the report
    and the recording, which run after it in one process) at one and two workers."""
    res = {}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "flexbench.cli", "run", "paper", "--out", str(Path(tmp) / "p"),
                        "--jobs", str(os.cpu_count() or 1)], check=True, capture_output=True)
        res["paper_end_to_end_s"] = time.perf_counter() - t0
        for jobs in (1, 2):
            code = ("import sys, time; from flexbench.scenario import load_suite; from flexbench.runner import run_suite; "
                    f"s = load_suite({jobs_suite!r}); t = time.perf_counter(); "
                    f"run_suite(s, {str(Path(tmp) / f'j{jobs}')!r}, jobs={jobs}, record=False, report=False); "
                    "print(s.n_episodes / (time.perf_counter() - t))")
            out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
            res[f"episodes_per_s_jobs{jobs}"] = float(out.stdout.strip().splitlines()[-1])
        res["speedup_jobs2"] = res["episodes_per_s_jobs2"] / res["episodes_per_s_jobs1"]
    return res


def _episodes(_: int) -> float:
    from flexbench.scenario import Scenario

    scen = Scenario(name="probe", measurement=MeasurementSpec(("theta", "phi"), 1e-4))
    run_episode(scen, "composite", 99)          # warm: build the runtime once
    t0 = time.perf_counter()
    for seed in range(4):
        run_episode(scen, "composite", seed)
    return time.perf_counter() - t0


def parallel_ceiling(repeats: int = 3) -> float:
    """How much two processes gain over one on this machine for this workload: the same batch of
    episodes run alone and twice at once (best of ``repeats``); 2.0 would be perfect scaling."""
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    alone, both = [], []
    for _ in range(repeats):
        with ctx.Pool(1) as pool:
            alone.append(pool.map(_episodes, [0])[0])
        with ctx.Pool(2) as pool:
            both.append(max(pool.map(_episodes, [0, 1])))
    return 2 * min(alone) / min(both)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suites", action="store_true", help="also time whole suites (about two minutes)")
    args = ap.parse_args()
    h = harness_overhead()
    print(f"bare mj_step loop        {h['bare_us']:8.2f} us/step")
    print(f"harness, zero controller {h['harness_us']:8.2f} us/step   ratio {h['ratio']:.2f} (median of paired "
          "runs; goal <= 1.5)")
    print("controller cost per control step (mean / p99, us; and the mean in bare mj_step steps, which")
    print("cancels most of the shared machine's speed changes between runs):")
    for name, (mean, p99) in controller_cost().items():
        print(f"  {name:12s} {mean:8.1f} / {p99:8.1f}   = {mean / h['bare_us']:5.2f} mj_steps")
    if args.suites:
        s = suite_timings()
        print(f"paper suite end to end   {s['paper_end_to_end_s']:8.1f} s (goal < 20 s)")
        print(f"paper-sweep episodes/s   jobs 1: {s['episodes_per_s_jobs1']:.2f}, jobs 2: "
              f"{s['episodes_per_s_jobs2']:.2f}, speed-up {s['speedup_jobs2']:.2f}x (goal >= 1.8x)")
        print(f"two processes at once    speed-up {parallel_ceiling():.2f}x for the same episodes run "
              "independently (this machine's ceiling for the workload)")


if __name__ == "__main__":
    main()
