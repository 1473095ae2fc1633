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
With the defaults alone PPO did not learn to track here (docs/rl.md, attempts 1-3). What did
(attempt 4, docs/rl.md: rms error 0.053 rad on ``paper``/``nominal`` after 14 minutes)::

    python benchmarks/train_ppo.py --timesteps 3000000 --action-repeat 10 --action-scale 0.3 \\
        --features error --norm-obs --norm-reward --gamma 0.99 --log-std-init -1 --batch-size 256 \\
        --max-seconds 840 --out results/ppo/a4.zip --export results/ppo/a4_policy.py
    PYTHONPATH=results/ppo flexbench run paper --controllers policy,composite,pd-gravity \\
        --param 'policy.policy="a4_policy:policy"' --out results/ppo-run4

Training-only wrapper (``TrainWrapper``), each part a flag:

* ``--action-repeat K`` holds each action for K control steps (one decision every K ms; the
  training reward is the sum of the K steps' rewards, so the printed returns stay the
  environment's), and ``--gamma`` is per decision: K = 10 and gamma 0.99 is a ~1 s horizon.
  ``--timesteps`` and the printed step counts are then decisions. The deployed policy is not
  repeated: the ``policy`` controller calls it every control step (1 ms) on that step's
  observation; the script's last lines evaluate both ways.
* ``--action-scale s``: the environment's action is ``s * clip(a, -1, 1)``, a torque range of
  +-s tau_max (0.3: +-15 N m for the single link's 50 N m), so that the exploration noise is in
  proportion to the torques the task needs (about 10 N m at most).
* ``--features error``: the policy's inputs are the tracking errors ``theta_d - theta``,
  ``theta_d - phi`` and their rates beside the reference, computed from the raw observation
  (benchmarks/ppo_export.py); ``raw`` (default) is the observation itself.
* ``--norm-obs``: VecNormalize's running normalisation of the inputs (clipped at 10).
* ``--norm-reward`` scales the rewards PPO learns from by a running estimate of the discounted
  return's standard deviation (VecNormalize); ``--reward-scale`` multiplies them by a constant.
* ``--episode-seconds``: shorter (or longer) training episodes; the evaluation is the scenario's.

A saved ``.zip`` carries none of the features, normalisation statistics or action scale, so these
flags need ``--export PATH.py``: the deterministic policy written as a numpy module (weights,
frozen normalisation, features and action scale folded in; benchmarks/ppo_export.py), a pure
function of the raw observation, run with ``--param 'policy.policy="module:policy"'`` and the
module's folder on ``PYTHONPATH``. Without them (the defaults) the ``.zip`` is the whole policy,
which the ``policy`` controller loads as it is; ``--action-repeat`` and ``--norm-reward`` alone
keep it so. ``--max-seconds`` stops the training at a wall time (the rollout in progress is not
trained on). Each finished training episode prints its return (the stochastic policy's, in the
environment's own reward); at the end the deterministic policy is rolled out on ``--eval-seed``
beside the zero policy: with the actions held K steps as trained and, with ``--export``, the
written module acting every control step as the ``policy`` controller runs it (its return and rms
tracking error). Torch runs on ``--threads`` threads (default 1: small networks gain nothing from
more). Not run in CI: the tests use the environment and the controller with small numpy policies
(tests/rl_policies.py).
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
    p.add_argument("--timesteps", type=int, default=200_000,
                   help="PPO timesteps of training: environment steps, or decisions with --action-repeat")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="results/ppo/ppo_single_link.zip", help="where to save the model (.zip)")
    p.add_argument("--n-steps", type=int, default=2048, help="steps per rollout (PPO's n_steps)")
    p.add_argument("--batch-size", type=int, default=64, help="minibatch size")
    p.add_argument("--n-epochs", type=int, default=10, help="passes over each rollout")
    p.add_argument("--gamma", type=float, default=0.99,
                   help="discount per decision (a control step, 1 ms, or --action-repeat of them)")
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--learning-rate", type=float, default=3e-4)
    p.add_argument("--ent-coef", type=float, default=0.0)
    p.add_argument("--log-std-init", type=float, default=0.0, help="initial log std of the Gaussian actions")
    p.add_argument("--sde-sample-freq", type=int, default=None,
                   help="explore with gSDE (state-dependent noise), drawing its noise matrix every this many "
                        "steps (-1: once per rollout); default: independent Gaussian noise at every step")
    p.add_argument("--net-arch", default="64,64", help="hidden layer sizes of the policy and value networks")
    p.add_argument("--norm-reward", action="store_true",
                   help="train on rewards scaled by a running std of the discounted return (VecNormalize; "
                        "the observations untouched unless --norm-obs)")
    p.add_argument("--max-seconds", type=float, default=None,
                   help="stop training after this many seconds of wall time (at a step; default: no limit)")
    p.add_argument("--action-repeat", type=int, default=1,
                   help="training only: hold each action for this many control steps (one decision per K ms; "
                        "--gamma is then per decision); the deployed policy still acts every step")
    p.add_argument("--action-scale", type=float, default=1.0,
                   help="the environment's action is this times the policy's clip(a, -1, 1): a torque range of "
                        "+-scale*tau_max (needs --export)")
    p.add_argument("--features", choices=("raw", "error"), default="raw",
                   help="the policy's inputs: the raw observation, or the tracking errors theta_d - theta, "
                        "theta_d - phi and their rates beside the reference (benchmarks/ppo_export.py; needs --export)")
    p.add_argument("--norm-obs", action="store_true",
                   help="normalise the policy's inputs by running statistics (VecNormalize, clipped at 10), "
                        "frozen into the exported module (needs --export)")
    p.add_argument("--reward-scale", type=float, default=1.0, help="training rewards are the environment's times this")
    p.add_argument("--episode-seconds", type=float, default=None,
                   help="training episode length (s); default: the scenario's (the evaluation is always the scenario's)")
    p.add_argument("--export", default=None,
                   help="also write the deterministic policy as a numpy module (.py) for the policy controller, "
                        "with the features, normalisation and action scale folded in (benchmarks/ppo_export.py)")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--eval-seed", type=int, default=0, help="episode seed of the final deterministic rollout")
    p.add_argument("--verbose", type=int, default=0, help="Stable-Baselines3's verbosity (1: its tables)")
    args = p.parse_args(argv)
    if args.action_repeat < 1:
        p.error("--action-repeat must be >= 1")
    if not 0 < args.action_scale <= 1:
        p.error("--action-scale must be in (0, 1]")
    needs_export = args.features != "raw" or args.norm_obs or args.action_scale != 1.0
    if needs_export and args.export is None:
        p.error("--features error, --norm-obs and --action-scale change what the saved .zip means: "
                "give --export PATH.py (the policy for the policy controller)")

    import dataclasses
    import importlib

    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    arm_env = importlib.import_module("flexbench.envs.arm_env")  # registers the ids
    try:
        import ppo_export                      # run as a script: benchmarks/ is on sys.path
    except ImportError:
        from benchmarks import ppo_export

    class TrainWrapper(gym.Wrapper):
        """Training only: features of the observation, the action scaled, each action held
        ``repeat`` control steps (the reward the sum of theirs, times ``reward_scale``)."""

        def __init__(self, env, repeat: int, scale: float, kind: str, reward_scale: float) -> None:
            super().__init__(env)
            self.repeat, self.scale, self.kind, self.reward_scale = repeat, scale, kind, reward_scale
            self.action_space = gym.spaces.Box(-1.0, 1.0, env.action_space.shape, np.float32)

        def reset(self, **kwargs):
            obs, info = self.env.reset(**kwargs)
            return ppo_export.features(obs, self.kind), info

        def step(self, action):
            a = (self.scale * np.clip(np.asarray(action, dtype=float), -1.0, 1.0)).astype(np.float32)
            total = 0.0
            for _ in range(self.repeat):
                obs, r, terminated, truncated, info = self.env.step(a)
                total += float(r)
                if terminated or truncated:
                    break
            return ppo_export.features(obs, self.kind), self.reward_scale * total, terminated, truncated, info

    def make_env(seconds: float | None = None):
        env = gym.make(args.env).unwrapped
        if seconds is not None:
            env = arm_env.ElasticArmEnv(dataclasses.replace(env.scenario, duration=seconds),
                                        torque_weight=env.torque_weight)
        return env

    torch.set_num_threads(args.threads)
    net_arch = [int(s) for s in args.net_arch.split(",") if s.strip()]
    unit = "steps" if args.action_repeat == 1 else f"decisions of {args.action_repeat} steps"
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
                          f"{self.num_timesteps} {unit} in {time.perf_counter() - t0:.0f} s", flush=True)
            if args.max_seconds is not None and time.perf_counter() - t0 > args.max_seconds:
                print(f"stopping: {args.max_seconds:g} s of wall time reached", flush=True)
                return False
            return True

    # Monitor inside the wrapper: the episode returns it reports are the environment's own
    env = DummyVecEnv([lambda: TrainWrapper(Monitor(make_env(args.episode_seconds)), args.action_repeat,
                                            args.action_scale, args.features, args.reward_scale)])
    vecnorm = None
    if args.norm_reward or args.norm_obs:
        env = vecnorm = VecNormalize(env, norm_obs=args.norm_obs, norm_reward=args.norm_reward, gamma=args.gamma,
                                     clip_obs=10.0)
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
    print(f"trained {model.num_timesteps} {unit} in {train_s:.0f} s ({model.num_timesteps / train_s:.0f}/s); "
          f"saved {out}")
    if last:
        print(f"training return (stochastic policy), mean of the last {len(last)} episodes: {np.mean(last):.1f}")

    eval_env = make_env()
    zero = np.zeros(eval_env.action_space.shape, np.float32)
    r_zero, n_zero = rollout(eval_env, lambda o: zero, args.eval_seed)
    if vecnorm is not None:
        vecnorm.training = False
    normalise = (lambda x: vecnorm.normalize_obs(x)) if args.norm_obs else (lambda x: x)
    if not needs_export and args.action_repeat == 1:
        r_det, n_det = rollout(eval_env, lambda o: model.predict(o[None], deterministic=True)[0][0], args.eval_seed)
        print(f"episode seed {args.eval_seed}: deterministic policy return {r_det:.1f} ({n_det} steps); "
              f"zero policy {r_zero:.1f} ({n_zero} steps)")
    else:
        # as trained: the actions held args.action_repeat steps
        train_view = TrainWrapper(eval_env, args.action_repeat, args.action_scale, args.features, 1.0)
        r_rep, n_rep = rollout(train_view, lambda x: model.predict(normalise(x[None]), deterministic=True)[0][0],
                               args.eval_seed)
        print(f"episode seed {args.eval_seed}: deterministic policy, actions held {args.action_repeat} steps "
              f"(as trained): return {r_rep:.1f} ({n_rep} decisions); zero policy {r_zero:.1f} ({n_zero} steps)")
    if args.export is not None:
        mean = var = None
        if args.norm_obs:
            mean, var = vecnorm.obs_rms.mean, vecnorm.obs_rms.var
        note = (f"PPO policy trained by benchmarks/train_ppo.py on {args.env} ({model.num_timesteps} decisions of "
                f"{args.action_repeat} control steps, {train_s:.0f} s, seed {args.seed}, features {args.features!r}, "
                f"action scale {args.action_scale:g}{', observations normalised' if args.norm_obs else ''}).")
        mod_path = ppo_export.write_module(args.export, ppo_export.policy_layers(model), kind=args.features,
                                           mean=mean, var=var, clip_obs=10.0,
                                           eps=vecnorm.epsilon if vecnorm is not None else 1e-8,
                                           action_scale=args.action_scale, note=note)
        mod = ppo_export.load_module(mod_path)
        errs: list[float] = []

        def act(o):
            return np.asarray(mod.policy(o[None]), dtype=np.float32).reshape(-1)

        obs, _ = eval_env.reset(seed=args.eval_seed)
        r_mod, n_mod, done = 0.0, 0, False
        while not done:
            obs, r, terminated, truncated, info = eval_env.step(act(obs))
            r_mod += float(r)
            n_mod += 1
            errs.append(float(np.sum(np.asarray(info["error"]) ** 2)))
            done = terminated or truncated
        print(f"wrote {mod_path}; episode seed {args.eval_seed}, the module acting every control step "
              f"(as the policy controller runs it): return {r_mod:.1f} ({n_mod} steps), "
              f"rms error {np.sqrt(np.mean(errs)):.4f} rad")
        print(f"evaluate: PYTHONPATH={mod_path.resolve().parent} flexbench run paper --controllers "
              f"policy,composite,pd-gravity --param 'policy.policy=\"{mod_path.stem}:policy\"'")
    else:
        print(f'evaluate: flexbench run paper --controllers policy,composite --param \'policy.policy="{out.resolve()}"\'')
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
