"""Train a PPO policy (Stable-Baselines3) on ``flexbench/SingleLink-v0`` and save it for the
``policy`` controller (docs/rl.md).

    pip install -e ".[rl]"
    python benchmarks/train_ppo.py --timesteps 200000 --out results/ppo_single_link.zip

then run it on a suite beside the built-in controllers (a suite TOML with
``[params.policy] policy = "results/ppo_single_link.zip"``, docs/rl.md). Not run in CI: the tests
use the environment and the controller with small numpy policies (tests/rl_policies.py).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="flexbench/SingleLink-v0", help="a registered flexbench environment id")
    p.add_argument("--timesteps", type=int, default=200_000, help="environment steps of training")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="results/ppo_single_link.zip", help="where to save the model (.zip)")
    args = p.parse_args(argv)

    import gymnasium as gym
    from stable_baselines3 import PPO

    import flexbench  # noqa: F401  (registers the ids: gymnasium is imported)

    env = gym.make(args.env)
    model = PPO("MlpPolicy", env, seed=args.seed, device="cpu", verbose=1)
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.timesteps)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(out)
    print(f"trained {args.timesteps} steps in {time.perf_counter() - t0:.0f} s; saved {out}")
    print(f'evaluate: a suite with [params.policy] policy = "{out.resolve()}", then flexbench run SUITE')
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
