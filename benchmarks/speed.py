"""Speed benchmarks, measured in one run on this machine and printed as µs/step and ratios.

    python benchmarks/speed.py
    python benchmarks/speed.py --suites   # also the end-to-end suite timings (slower)
    python benchmarks/speed.py --paper [--paper-baseline DIR]   # only item 5 (a few minutes)

1. Harness overhead: a bare Python ``mj_step`` loop against the harness's sampled-data loop
   (measurement, noise, policy call, timing, recording, divergence checks) with a zero-torque
   controller, on the same model (the paper's single link, RK4 at 1 ms). Goal: ratio <= 1.5.
2. Controller cost: µs per control step of each built-in controller (the harness times every call),
   mean and p99, on the paper's nominal scenario.
3. Batched Monte Carlo (:mod:`flexbench.batch`), on two worker processes: episode-steps/s of the paper's
   ``stochastic`` controller batched (B = 64) against per-episode (target >= 100k batched); the
   physics-only limit (the same batch with a zero-torque BatchController); a scan of the batch size;
   every built-in controller's cost per control step at B = 1 and per episode-step at B = 64.
4. With ``--suites``: the ``robustness`` suite end to end (episode phase, 2 workers) at ``--batch 1``
   and the default batch, and the ``paper`` suite end to end (a fresh ``flexbench run paper``: identification,
   all episodes, figures, recording), and episodes/s of the ``paper-sweep`` suite's episode phase
   (identification and episodes, in fresh processes, report and recording excluded) at one and two
   workers.
5. With ``--paper`` (alone): ``flexbench run paper`` end to end, wall and CPU seconds (min and median
   of interleaved rounds in fresh processes), split into the episode phase (the same command with
   ``--no-report --no-recording``) and the products (the difference); optionally against another
   source tree in the same rounds. And the cost of the progress counter (:mod:`flexbench.stepcount`):
   a batch with the counter shared against none.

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
from flexbench.batch import run_batch
from flexbench.controllers import Context, Controller
from flexbench.controllers.base import (
    BatchController,
    make_controller,
    register,
    registry,
)
from flexbench.executors import DEFAULT_BATCH
from flexbench.harness import run_episode
from flexbench.measurement import MeasurementSpec
from flexbench.sim import Plant, run_loop
from flexbench.reference import ReferenceSpec, sample_reference
from flexbench.loading import load_suite


class Zero(Controller):
    """Zero torque: measures the harness alone."""

    def reset(self, context: Context) -> None:
        self._u = np.zeros(context.n_joints)

    def step(self, t, y, ref):
        return self._u


@register("zero-batch")
class ZeroBatch(BatchController):
    """Zero torque for B episodes: the physics-only limit of a batch."""

    def reset_batch(self, contexts) -> None:
        self.begin_batch(contexts)
        self._u = np.zeros((len(contexts), contexts[0].n_joints))

    def step_batch(self, t, y, ref):
        return self._u


def _nominal(duration: float):
    import dataclasses

    suite = load_suite("paper")
    scen = next(s for s in suite.scenarios if s.name == "nominal")
    return dataclasses.replace(scen, duration=duration), {c.name: c for c in suite.controllers}


def _throughput_worker(job) -> tuple[float, int]:
    """One worker's share: ``episodes`` episodes of ``spec`` in batches of ``B`` (B = 1: per episode);
    returns (seconds, episode-steps). The scenario's runtime and identification are built first, and
    one batch of B is run before the clock starts: it compiles the nominal models' batched
    inverse-dynamics model for B episodes, once per process and batch shape (a Monte Carlo of many
    batches pays it once)."""
    from flexbench.executors import limit_blas_threads

    limit_blas_threads(1)                                   # as the runner's workers
    spec, B, episodes, scen, offset = job
    run_episode(scen, spec, 10_000 + offset)                # warm: runtime, identification
    if B > 1:
        run_batch([scen] * B, spec, list(range(20_000 + offset, 20_000 + offset + B)))   # warm: batch model
    t0 = time.perf_counter()
    for start in range(0, episodes, B):
        seeds = list(range(offset + start, offset + min(start + B, episodes)))
        if B == 1:
            run_episode(scen, spec, seeds[0])
        else:
            run_batch([scen] * len(seeds), spec, seeds)
    return time.perf_counter() - t0, episodes * scen.n_steps


def throughput(spec, B: int, episodes: int, duration: float = 2.0, workers: int = 2, scenario=None) -> float:
    """Episode-steps/s of ``spec`` on ``workers`` forked processes, each running ``episodes`` episodes
    in batches of ``B`` (the slower worker decides), on ``scenario`` (default: the paper's nominal
    scenario cut to ``duration``)."""
    import multiprocessing

    scen = scenario if scenario is not None else _nominal(duration)[0]
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(workers) as pool:
        res = pool.map(_throughput_worker, [(spec, B, episodes, scen, 1000 * w) for w in range(workers)])
    return sum(n for _, n in res) / max(t for t, _ in res)


def batched_benchmarks(B: int = 64) -> dict:
    """The batch figures of item 3 of the module docstring."""
    _, specs = _nominal(1.0)
    stoch = specs["stochastic"]
    out = {"per_episode": throughput(stoch, 1, 8), "batched": throughput(stoch, B, B),
           "physics": throughput("zero-batch", B, B), "physics_per_episode": throughput("zero-batch", 1, 16)}
    out["scan"] = {b: throughput(stoch, b, max(b, 16)) for b in (1, 8, 32, 64, 128)}
    return out


def controller_batch_cost(B: int = 64, duration: float = 1.0, scenario=None, specs=None, names=None) -> dict:
    """Every built-in controller's mean cost per control step (µs) at B = 1 (the per-episode path) and
    per episode-step in a batch of B, on ``scenario`` with the controller specs ``specs`` (name ->
    ControllerSpec; default: the paper's nominal scenario cut to ``duration`` and its specs); only the
    controllers ``names`` when given."""
    import dataclasses

    base, specs = (scenario, specs or {}) if scenario is not None else _nominal(duration)
    res = {}
    # `policy` and `remote` run a trained policy or a client process given as a parameter: nothing to
    # time without one (benchmarks/remote_latency.py times the remote round trip)
    for name in sorted(n for n in registry() if n not in ("zero-batch", "policy", "remote")
                       and (names is None or n in names)):
        spec = specs.get(name, name)
        # the channels the controller needs besides the paper's theta and phi (tau_j for torque-passivity)
        need = tuple(c for c in make_controller(name).requires if c not in base.measurement.channels)
        scen = base if not need else dataclasses.replace(base, measurement=dataclasses.replace(
            base.measurement, channels=base.measurement.channels + need,
            noise_std=base.measurement.noise_std + (base.measurement.noise_std[0],) * len(need),
            counts_per_rev=0))
        run_episode(scen, spec, 0)                                  # warm
        one = min(run_episode(scen, spec, s).metrics["compute_us_mean"] for s in (1, 2))
        eps = run_batch([scen] * B, spec, list(range(B)))
        ok = sum(e.status == "ok" for e in eps)
        res[name] = (one, float(np.mean([e.metrics["compute_us_mean"] for e in eps])), ok)
    return res


def robustness_timing(batch: int, seeds: int | None = None) -> float:
    """Seconds of the ``robustness`` suite's episode phase (identification and episodes, 2 workers,
    no report or recording) in a fresh process at ``--batch batch``."""
    code = ("import sys, time, dataclasses; from flexbench.loading import load_suite; "
            "from flexbench.runner import evaluate_suite; s = load_suite('robustness'); "
            + (f"s = dataclasses.replace(s, seeds={seeds}); " if seeds else "")
            + f"t = time.perf_counter(); evaluate_suite(s, jobs=2, batch={batch}); print(time.perf_counter() - t)")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def harness_overhead(n_steps: int = 5000, pairs: int = 15, model: str = "single_link", substeps: int = 1,
                     gravity: bool = True) -> dict:
    """µs/step of a bare ``mj_step`` loop and of the harness loop with a zero-torque controller, timed
    in back-to-back pairs; the ratio is the median of the pairs' ratios (robust to the shared
    machine's speed drifting between measurements), the µs figures the best of each. A control
    period is ``substeps`` physics steps of ``model`` (the bare loop steps as many); the µs are per
    control period. ``gravity = False`` switches it off (the same arithmetic per step): an arm that
    zero torque cannot hold (the Panda) then stays at rest, and the harness runs every period instead
    of stopping at the divergence bound."""
    arm = load_arm(model)
    m = arm.model
    if not gravity:
        m.opt.gravity[:] = 0.0
    d = mujoco.MjData(m)
    plant = Plant(arm, MeasurementSpec(("theta", "phi"), 1e-4), substeps * m.opt.timestep)
    times = np.arange(n_steps) * plant.dt
    ref = sample_reference(ReferenceSpec(), times, arm.n)
    noise = plant.sensors.draw_noise(np.random.default_rng(0), n_steps)
    zero = Zero()
    zero.reset(_ctx(plant))
    def time_bare() -> float:
        mujoco.mj_resetData(m, d)
        t0 = time.perf_counter()
        for _ in range(n_steps):
            mujoco.mj_step(m, d, substeps)
        return time.perf_counter() - t0

    def time_harness() -> float:
        plant.reset(np.zeros(arm.n))
        t0 = time.perf_counter()
        run = run_loop(plant, zero.step, times, ref, noise)
        h = time.perf_counter() - t0
        assert run.status == "ok" and run.n_samples == n_steps, (run.status, run.message)
        return h

    bare, loop, ratios = [], [], []
    for k in range(pairs):
        # the order alternates between pairs, so that neither loop always runs first
        if k % 2:
            h = time_harness()
            b = time_bare()
        else:
            b = time_bare()
            h = time_harness()
        bare.append(b)
        loop.append(h)
        ratios.append(h / b)
    q1, q3 = np.percentile(ratios, [25, 75])
    return {"bare_us": min(bare) / n_steps * 1e6, "harness_us": min(loop) / n_steps * 1e6,
            "ratio": float(np.median(ratios)), "ratio_q1": float(q1), "ratio_q3": float(q3)}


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
            code = ("import sys, time; from flexbench.loading import load_suite; from flexbench.runner import run_suite; "
                    f"s = load_suite({jobs_suite!r}); t = time.perf_counter(); "
                    f"run_suite(s, {str(Path(tmp) / f'j{jobs}')!r}, jobs={jobs}, record=False, report=False); "
                    "print(s.n_episodes / (time.perf_counter() - t))")
            out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
            res[f"episodes_per_s_jobs{jobs}"] = float(out.stdout.strip().splitlines()[-1])
        res["speedup_jobs2"] = res["episodes_per_s_jobs2"] / res["episodes_per_s_jobs1"]
    return res


def _timed_run(args: list[str], env: dict | None = None, cwd: str | None = None) -> tuple[float, float]:
    """Wall and CPU seconds (user + system of the process and every worker it waited for) of
    ``flexbench ARGS`` in a fresh process."""
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    # From an empty directory (``cwd``): `python -m` puts the working directory before PYTHONPATH, so
    # run from a checkout it would time that checkout whatever tree PYTHONPATH names.
    subprocess.run([sys.executable, "-m", "flexbench.cli", *args], check=True, capture_output=True, env=env, cwd=cwd)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def paper_timing(repeats: int = 5, baseline: str | None = None) -> dict:
    """``flexbench run paper`` end to end (2 workers, a fresh process and output directory each time:
    identification, episodes, eigenvalue analysis, figures, report, recording) and its split: the
    episode phase is the same command with ``--no-report --no-recording`` (start-up, identification,
    episodes, results files), the products the difference. ``repeats`` interleaved rounds; wall and
    CPU seconds, each as (min, median). ``baseline``: the source tree of another flexbench (``git
    archive main | tar -x -C DIR``), timed in the same rounds through PYTHONPATH."""
    import statistics

    trees = {"this": None} | ({"baseline": baseline} if baseline else {})
    runs: dict[tuple[str, str], list[tuple[float, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        cwd = Path(tmp) / "cwd"
        cwd.mkdir()
        for r in range(repeats):
            for tree, src in trees.items():
                env = {**os.environ, "PYTHONPATH": src or str(Path(__file__).resolve().parents[1])}
                for kind, extra in (("full", []), ("episodes", ["--no-report", "--no-recording"])):
                    out = Path(tmp) / f"{tree}-{kind}-{r}"
                    runs.setdefault((tree, kind), []).append(
                        _timed_run(["run", "paper", "--out", str(out), "--jobs", "2", *extra], env, cwd))
    res = {}
    for (tree, kind), ts in runs.items():
        for i, what in enumerate(("wall", "cpu")):
            xs = [t[i] for t in ts]
            res[f"{tree}_{kind}_{what}"] = (min(xs), statistics.median(xs))
    for tree in trees:
        for what in ("wall", "cpu"):
            full, ep = res[f"{tree}_full_{what}"], res[f"{tree}_episodes_{what}"]
            res[f"{tree}_products_{what}"] = (full[0] - ep[0], full[1] - ep[1])
    return res


def print_paper_timing(res: dict) -> None:
    trees = sorted({k.split("_")[0] for k in res}, key=lambda t: t != "this")
    for tree in trees:
        print(f"flexbench run paper ({tree}), 2 workers, min / median of the rounds (s):")
        for kind in ("full", "episodes", "products"):
            (wmin, wmed), (cmin, cmed) = res[f"{tree}_{kind}_wall"], res[f"{tree}_{kind}_cpu"]
            label = {"full": "end to end", "episodes": "episode phase (--no-report --no-recording)",
                     "products": "products (the difference)"}[kind]
            print(f"  {label:44s} wall {wmin:6.2f} / {wmed:6.2f}   cpu {cmin:6.2f} / {cmed:6.2f}")
    if "baseline" in trees:
        for what in ("wall", "cpu"):
            a, b = res[f"baseline_full_{what}"], res[f"this_full_{what}"]
            print(f"  end to end {what}: baseline / this = {a[0] / b[0]:.2f}x (min), {a[1] / b[1]:.2f}x (median)")


def _batch_seconds(share: bool, B: int, scen, spec) -> float:
    """Seconds of one batch of ``B`` episodes in this process, the step counter shared (as in a
    pool's worker) or not."""
    import multiprocessing

    from flexbench import stepcount

    stepcount.share(multiprocessing.get_context("fork").Value("q", 0) if share else None)
    try:
        t0 = time.perf_counter()
        run_batch([scen] * B, spec, list(range(B)))
        return time.perf_counter() - t0
    finally:
        stepcount.share(None)


def progress_cost(rounds: int = 9, B: int = 32, duration: float = 2.0) -> dict:
    """What counting episode-steps for the progress display costs (:mod:`flexbench.stepcount`): a
    batch of the paper's ``stochastic`` controller with the counter shared with a parent (a lock and
    an add per block of control periods) against none, interleaved, best of ``rounds``; also the cost
    of one ``add`` call."""
    import timeit

    from flexbench import stepcount

    scen, specs = _nominal(duration)
    spec = specs["stochastic"]
    _batch_seconds(False, B, scen, spec)                       # warm: runtime, batch model
    on, off, off2 = [], [], []          # off2: the same as off, again (the noise of the comparison)
    for r in range(rounds):
        order = [(on, True), (off, False), (off2, False)]
        for times, share in order[r % 3:] + order[:r % 3]:          # rotate which goes first
            times.append(_batch_seconds(share, B, scen, spec))
    import multiprocessing

    stepcount.share(multiprocessing.get_context("fork").Value("q", 0))
    try:
        n = 20_000
        add_us = min(timeit.repeat(lambda: stepcount.add(1), number=n, repeat=5)) / n * 1e6
    finally:
        stepcount.share(None)
    from flexbench.sim.guards import BLOCK

    import statistics

    blocks = -(-scen.n_steps // BLOCK)
    return {"off_s": min(off), "on_s": min(on), "ratio": min(on) / min(off),
            "paired": statistics.median(a / b for a, b in zip(on, off)),
            "noise": statistics.median(a / b for a, b in zip(off2, off)), "add_us": add_us, "blocks": blocks,
            "episode_steps": B * scen.n_steps, "bound": blocks * add_us * 1e-6 / min(off)}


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
    ap.add_argument("--robustness-seeds", type=int, help="with --suites: seeds of the robustness suite "
                    "(default: its 24)")
    ap.add_argument("--batch", type=int, default=64, help="batch size of the batched figures (default 64)")
    ap.add_argument("--paper", action="store_true", help="only `flexbench run paper` end to end and its split, "
                    "and the cost of the progress counter")
    ap.add_argument("--paper-rounds", type=int, default=5, help="with --paper: interleaved rounds (default 5)")
    ap.add_argument("--paper-baseline", metavar="DIR", help="with --paper: also time the flexbench source tree in "
                    "DIR in the same rounds (e.g. `git archive main | tar -x -C DIR`)")
    args = ap.parse_args()
    if args.paper:
        c = progress_cost()
        print(f"progress counter: batch of 32 stochastic episodes {c['off_s']:.3f} s without, {c['on_s']:.3f} s "
              f"with the shared counter (best of each) = {c['ratio']:.3f}x, median of paired rounds "
              f"{c['paired']:.3f}x (without against without: {c['noise']:.3f}x); one add {c['add_us']:.2f} us, "
              f"{c['blocks']} per batch of "
              f"{c['episode_steps']:,} episode-steps: {c['bound']:.1e} of its time")
        print_paper_timing(paper_timing(args.paper_rounds, args.paper_baseline))
        return
    h = harness_overhead()
    print(f"bare mj_step loop        {h['bare_us']:8.2f} us/step")
    print(f"harness, zero controller {h['harness_us']:8.2f} us/step   ratio {h['ratio']:.2f} (median of paired "
          "runs; goal <= 1.5)")
    print("controller cost per control step (mean / p99, us; and the mean in bare mj_step steps, which")
    print("cancels most of the shared machine's speed changes between runs):")
    for name, (mean, p99) in controller_cost().items():
        print(f"  {name:12s} {mean:8.1f} / {p99:8.1f}   = {mean / h['bare_us']:5.2f} mj_steps")
    B = args.batch
    b = batched_benchmarks(B)
    print("batched Monte Carlo, 2 worker processes, paper nominal scenario (episode-steps/s):")
    print(f"  stochastic per episode  {b['per_episode']:10.0f}")
    print(f"  stochastic B = {B:<4d}     {b['batched']:10.0f}   = {b['batched'] / b['per_episode']:.2f}x per episode "
          "(target >= 100k)")
    print(f"  physics only, B = {B:<4d}  {b['physics']:10.0f}   (zero-torque batch; per episode "
          f"{b['physics_per_episode']:.0f}); stochastic reaches {b['batched'] / b['physics']:.0%} of it")
    print("  batch-size scan (stochastic): " + ", ".join(f"B={k}: {v:.0f}" for k, v in b["scan"].items()))
    print(f"controller cost (us per control step at B = 1 / per episode-step at B = {B}; episodes ok of {B}):")
    for name, (one, per, ok) in controller_batch_cost(B).items():
        print(f"  {name:24s} {one:8.1f} / {per:8.2f}   = {one / per:5.1f}x   ({ok} ok)")
    if args.suites:
        per = robustness_timing(1, args.robustness_seeds)
        bat = robustness_timing(DEFAULT_BATCH, args.robustness_seeds)
        seeds = f", {args.robustness_seeds} seeds" if args.robustness_seeds else ""
        print(f"robustness suite episode phase (2 workers{seeds}): "
              f"--batch 1 {per:.1f} s, --batch {DEFAULT_BATCH} {bat:.1f} s = {per / bat:.2f}x (target >= 4x)")
        s = suite_timings()
        print(f"paper suite end to end   {s['paper_end_to_end_s']:8.1f} s (goal < 20 s)")
        print(f"paper-sweep episodes/s   jobs 1: {s['episodes_per_s_jobs1']:.2f}, jobs 2: "
              f"{s['episodes_per_s_jobs2']:.2f}, speed-up {s['speedup_jobs2']:.2f}x (goal >= 1.8x)")
        print(f"two processes at once    speed-up {parallel_ceiling():.2f}x for the same episodes run "
              "independently (this machine's ceiling for the workload)")


if __name__ == "__main__":
    main()
