"""Train a linear policy by augmented random search (ARS V2-t: Mania, Guy & Recht, "Simple random
search of static linear policies is competitive for reinforcement learning", NeurIPS 2018) on a
flexbench environment, with numpy only, and write it as an importable module for the ``policy``
controller (docs/rl.md).

    python benchmarks/train_ars.py --iterations 20 --out results/ars_single_link.py
    # then, in a suite: [params.policy] policy = "ars_single_link:policy", PYTHONPATH=results

The policy is ``a = clip(W (o - mu) / sigma, -1, 1)`` with ``mu``, ``sigma`` the running mean and
standard deviation of the observations visited during training (frozen in the written module).
Each pair of rollouts ``W +/- nu delta`` runs on the same episode seed (common random numbers).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np


def rollout(env, W, mu, sigma, seed, stats=None):
    """Return of one episode of the linear policy; accumulates observations into ``stats``."""
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        if stats is not None:
            stats.append(obs)
        a = np.clip(W @ ((obs - mu) / sigma), -1.0, 1.0)
        obs, r, term, trunc, _ = env.step(a)
        total += r
        done = term or trunc
    return total


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suite", default="paper")
    p.add_argument("--scenario", default="nominal")
    p.add_argument("--duration", type=float, default=3.0, help="training episode length (s)")
    p.add_argument("--iterations", type=int, default=20)
    p.add_argument("--directions", type=int, default=8)
    p.add_argument("--top", type=int, default=4)
    p.add_argument("--step", type=float, default=0.02, help="ARS step size alpha")
    p.add_argument("--noise", type=float, default=0.03, help="exploration nu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="results/ars_single_link.py")
    args = p.parse_args(argv)

    from flexbench.envs.arm_env import ElasticArmEnv, resolve_scenario

    s = resolve_scenario(None, args.suite, args.scenario, None)
    env = ElasticArmEnv(dataclasses.replace(s, duration=args.duration))
    rng = np.random.default_rng(args.seed)
    n_obs, n = env.observation_space.shape[0], env.action_space.shape[0]
    W = np.zeros((n, n_obs))
    mu, sigma = np.zeros(n_obs), np.ones(n_obs)
    seen: list[np.ndarray] = []
    t0 = time.perf_counter()
    for it in range(args.iterations):
        deltas = rng.standard_normal((args.directions, n, n_obs))
        seeds = rng.integers(0, 2**31, args.directions)
        r_plus = np.array([rollout(env, W + args.noise * d, mu, sigma, int(sd), seen) for d, sd in zip(deltas, seeds)])
        r_minus = np.array([rollout(env, W - args.noise * d, mu, sigma, int(sd), seen) for d, sd in zip(deltas, seeds)])
        top = np.argsort(np.maximum(r_plus, r_minus))[::-1][:args.top]
        spread = np.concatenate([r_plus[top], r_minus[top]]).std() or 1.0
        W = W + args.step / (args.top * spread) * np.tensordot(r_plus[top] - r_minus[top], deltas[top], axes=1)
        X = np.array(seen)
        mu, sigma = X.mean(axis=0), np.maximum(X.std(axis=0), 1e-6)
        seen = seen[-200_000:]
        ret = rollout(env, W, mu, sigma, 10**6 + it)
        print(f"iteration {it + 1}: return {ret:.1f} ({time.perf_counter() - t0:.0f} s)", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    arr = lambda a: np.array2string(a, separator=", ", precision=17, max_line_width=100, threshold=10**6)  # noqa: E731
    out.write_text(
        f'"""A linear policy trained by benchmarks/train_ars.py ({args.iterations} iterations, '
        f'{args.suite}/{args.scenario}, {args.duration} s episodes, seed {args.seed})."""\n\n'
        "import numpy as np\n\n"
        f"W = np.array({arr(W)})\nMU = np.array({arr(mu)})\nSIGMA = np.array({arr(sigma)})\n\n\n"
        "def policy(obs):\n    return np.clip((np.asarray(obs) - MU) / SIGMA @ W.T, -1.0, 1.0)\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
