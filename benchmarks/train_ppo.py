"""Train a PPO policy (Stable-Baselines3) on ``flexbench/SingleLink-v0`` and save it for the
``policy`` controller (docs/rl.md).

    pip install torch==2.13.0      # a CPU torch first (docs/rl.md), else pip pulls a multi-GB CUDA build
    pip install -e ".[rl]"
    python benchmarks/train_ppo.py --timesteps 200000 --out results/ppo/ppo_single_link.zip

then run it on a suite beside the built-in controllers::

    flexbench run paper --controllers policy,composite \\
        --param 'policy.policy="/abs/path/results/ppo/ppo_single_link.zip"' --out results/ppo-run

The defaults are Stable-Baselines3's own PPO defaults (MlpPolicy, two layers of 64, n_steps 2048,
batch 64, 10 epochs, gamma 0.99, GAE 0.95, learning rate 3e-4, log std 0); the flags change them.
No observation normalisation: the saved ``.zip`` is the whole policy, which the ``policy``
controller loads as it is (a VecNormalize's statistics would not travel with it); the
observation's entries are O(0.1-1) here. ``--norm-reward`` divides the rewards PPO learns from by
a running estimate of the discounted return's standard deviation (``VecNormalize(norm_obs=False,
norm_reward=True)``): the observations stay raw, so the saved model is used as it is as well; the
printed returns are the environment's own. ``--max-seconds`` stops the training at a wall time.
Each finished training episode prints its return (the stochastic policy's); at the end one episode
of the deterministic policy (the one the ``policy`` controller runs) is rolled out on ``--eval-seed``
beside the zero policy. Torch runs on ``--threads`` threads (default 1: small networks gain nothing
from more). Not run in CI: the tests use the environment and the controller with small numpy
policies (tests/rl_policies.py).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def rollout(env, act, seed: int) -> tuple[float, int]:
    """Return and length of one episode of ``act(obs) -> action`` from ``reset(seed=seed)``."""
    obs, _ = env.reset(seed=seed)
    total, steps, done = 0.0, 0, False
    while not done:
        obs, r, terminated, truncated, _ = env.step(act(obs))
        total += float(r)
        steps += 1
        done = terminated or truncated
    return total, steps


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="flexbench/SingleLink-v0", help="a registered flexbench environment id")
    p.add_argument("--timesteps", type=int, default=200_000, help="environment steps of training")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="results/ppo/ppo_single_link.zip", help="where to save the model (.zip)")
    p.add_argument("--n-steps", type=int, default=2048, help="steps per rollout (PPO's n_steps)")
    p.add_argument("--batch-size", type=int, default=64, help="minibatch size")
    p.add_argument("--n-epochs", type=int, default=10, help="passes over each rollout")
    p.add_argument("--gamma", type=float, default=0.99, help="discount per control step (1 ms)")
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--learning-rate", type=float, default=3e-4)
    p.add_argument("--ent-coef", type=float, default=0.0)
    p.add_argument("--log-std-init", type=float, default=0.0, help="initial log std of the Gaussian actions")
    p.add_argument("--sde-sample-freq", type=int, default=None,
                   help="explore with gSDE (state-dependent noise), drawing its noise matrix every this many "
                        "steps (-1: once per rollout); default: independent Gaussian noise at every step")
    p.add_argument("--net-arch", default="64,64", help="hidden layer sizes of the policy and value networks")
    p.add_argument("--norm-reward", action="store_true",
                   help="train on rewards scaled by a running std of the discounted return (VecNormalize, "
                        "observations untouched)")
    p.add_argument("--max-seconds", type=float, default=None,
                   help="stop training after this many seconds of wall time (at a step; default: no limit)")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--eval-seed", type=int, default=0, help="episode seed of the final deterministic rollout")
    p.add_argument("--verbose", type=int, default=0, help="Stable-Baselines3's verbosity (1: its tables)")
    args = p.parse_args(argv)

    import importlib

    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    importlib.import_module("flexbench.envs.arm_env")  # registers the ids

    torch.set_num_threads(args.threads)
    net_arch = [int(s) for s in args.net_arch.split(",") if s.strip()]
    t0 = time.perf_counter()

    class EpisodeLog(BaseCallback):
        """Prints each finished training episode's return (SB3's Monitor puts it in ``info``)."""

        def __init__(self) -> None:
            super().__init__()
            self.returns: list[float] = []

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", ()):
                ep = info.get("episode")
                if ep is not None:
                    self.returns.append(float(ep["r"]))
                    print(f"episode {len(self.returns)}: return {ep['r']:.1f}, {ep['l']} steps, "
                          f"{self.num_timesteps} steps in {time.perf_counter() - t0:.0f} s", flush=True)
            if args.max_seconds is not None and time.perf_counter() - t0 > args.max_seconds:
                print(f"stopping: {args.max_seconds:g} s of wall time reached", flush=True)
                return False
            return True

    env = DummyVecEnv([lambda: Monitor(gym.make(args.env))])
    if args.norm_reward:
        env = VecNormalize(env, norm_obs=False, norm_reward=True, gamma=args.gamma)
    model = PPO("MlpPolicy", env, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=args.n_epochs,
                gamma=args.gamma, gae_lambda=args.gae_lambda, learning_rate=args.learning_rate,
                ent_coef=args.ent_coef, use_sde=args.sde_sample_freq is not None,
                sde_sample_freq=-1 if args.sde_sample_freq is None else args.sde_sample_freq,
                policy_kwargs={"log_std_init": args.log_std_init, "net_arch": net_arch},
                seed=args.seed, device="cpu", verbose=args.verbose)
    log = EpisodeLog()
    model.learn(total_timesteps=args.timesteps, callback=log)
    train_s = time.perf_counter() - t0
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(out)
    last = log.returns[-5:]
    print(f"trained {model.num_timesteps} steps in {train_s:.0f} s ({model.num_timesteps / train_s:.0f} steps/s); "
          f"saved {out}")
    if last:
        print(f"training return (stochastic policy), mean of the last {len(last)} episodes: {np.mean(last):.1f}")

    eval_env = gym.make(args.env).unwrapped
    r_det, n_det = rollout(eval_env, lambda o: model.predict(o[None], deterministic=True)[0][0], args.eval_seed)
    zero = np.zeros(eval_env.action_space.shape, np.float32)
    r_zero, n_zero = rollout(eval_env, lambda o: zero, args.eval_seed)
    print(f"episode seed {args.eval_seed}: deterministic policy return {r_det:.1f} ({n_det} steps); "
          f"zero policy {r_zero:.1f} ({n_zero} steps)")
    print(f'evaluate: flexbench run paper --controllers policy,composite --param \'policy.policy="{out.resolve()}"\'')
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
