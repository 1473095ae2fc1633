"""The Gymnasium environment (flexbench.envs): Gymnasium's checker, seeded determinism, and the same
episode as the harness's (the plant stepped from outside equals Plant.run, bit for bit)."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import flexbench  # noqa: E402,F401  (registers the ids: gymnasium is imported)
from flexbench.arm import ArmOverrides  # noqa: E402
from flexbench.disturbance import DisturbanceSpec  # noqa: E402
from flexbench.envs.arm_env import ElasticArmEnv  # noqa: E402
from flexbench.errors import ParameterError, ScenarioError  # noqa: E402
from flexbench.harness import run_episode  # noqa: E402
from flexbench.measurement import MeasurementSpec  # noqa: E402
from flexbench.reference import ReferenceSpec  # noqa: E402
from flexbench.scenario import ControllerSpec, Scenario  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

from rl_policies import single_link_pd, two_link_pd  # noqa: E402


def _check(env):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # the only complaint allowed: the observation Box is unbounded (measurements and rates are)
    others = [str(w.message) for w in caught if "infinity" not in str(w.message)]
    assert others == []


@pytest.mark.parametrize("env_id,n", [("flexbench/SingleLink-v0", 1), ("flexbench/TwoLink-v0", 2)])
def test_registered_envs_pass_gymnasiums_checker(env_id, n):
    env = gym.make(env_id)
    _check(env)
    assert env.action_space.shape == (n,) and np.all(env.action_space.low == -1)
    # [y, dy/dt, theta_d, theta_d', theta_d'']: y = (theta, phi) per joint
    assert env.observation_space.shape == (2 * 2 * n + 3 * n,)


def test_any_model_chain():
    env = gym.make("flexbench/SingleLink-v0", model="chain:2")
    _check(env)
    assert env.action_space.shape == (2,) and env.observation_space.shape == (14,)
    np.testing.assert_array_equal(env.unwrapped.scale, [100.0, 100.0])   # the chain's torque limit
    with pytest.raises(ScenarioError, match="reference.theta0: 2 values for a model with 3 joints"):
        gym.make("flexbench/TwoLink-v0", model="chain:3")


def _rollout(env, seed, policy, n_steps):
    obs, _ = env.reset(seed=seed)
    O, R = [obs], []
    for _ in range(n_steps):
        obs, r, term, trunc, _ = env.step(policy(obs))
        O.append(obs)
        R.append(r)
    return np.array(O), np.array(R)


def test_seeded_resets_are_deterministic():
    env = gym.make("flexbench/TwoLink-v0")
    a = _rollout(env, 7, two_link_pd, 200)
    b = _rollout(env, 7, two_link_pd, 200)
    c = _rollout(env, 8, two_link_pd, 200)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])              # other noise
    # an unseeded reset after a seeded one: drawn from the seeded generator, so reproducible
    env.reset(seed=3)
    o1, i1 = env.reset()
    env.reset(seed=3)
    o2, i2 = env.reset()
    np.testing.assert_array_equal(o1, o2)
    assert i1["episode_seed"] == i2["episode_seed"] != 3


def _hostile_scenario(model: str, n: int) -> Scenario:
    """Delays, torque noise, pushes, encoder quantization and a wrong assumed eps: every path of the
    plant's loop."""
    return Scenario(
        name="hostile", model=model, duration=0.6, delay=2, measurement_delay=1,
        plant=ArmOverrides(eps=0.02), nominal=ArmOverrides(eps=0.015),
        measurement=MeasurementSpec(channels=("theta", "phi"), noise_std=1e-3, counts_per_rev=2**16),
        disturbance=DisturbanceSpec(torque_noise=0.5, pushes=2, push_torque=5.0, push_width=0.05),
        reference=ReferenceSpec(theta0=(0.0,) * n, d=(1.0, 0.5)[:n], t_m=0.4))


@pytest.mark.parametrize("model,policy", [("single_link", "single_link_pd"), ("two_link", "two_link_pd")])
def test_env_episode_equals_the_harness_episode(model, policy):
    """The env driven by a policy and the harness running the ``policy`` controller with the same
    policy and seed: the same measurements, torques and link angles, bit for bit."""
    import rl_policies

    s = _hostile_scenario(model, 1 if model == "single_link" else 2)
    seed = 11
    ep = run_episode(s, ControllerSpec("policy", {"policy": f"rl_policies:{policy}"}), seed)
    assert ep.status == "ok", ep.message
    env = ElasticArmEnv(s)
    act = getattr(rl_policies, policy)
    obs, _ = env.reset(seed=seed)
    theta, taus, ys = [], [], []
    arm = env.plant.arm
    for k in range(s.n_steps):
        theta.append(env.plant.data.qpos[arm.theta_qpos].copy())
        ys.append(obs[:env.plant.layout.size])
        a = act(obs)
        obs, r, term, trunc, info = env.step(a)
        taus.append(info["tau"])
        assert not term and trunc == (k == s.n_steps - 1)
    np.testing.assert_array_equal(np.array(ys), ep.y)
    np.testing.assert_array_equal(np.array(taus), ep.tau_cmd)
    np.testing.assert_array_equal(np.array(theta), ep.theta)
    # the reward is the true tracking error (and the torque penalty) of the next instant
    e = env.plant.data.qpos[arm.theta_qpos] - env.ref[s.n_steps, 0]
    a = np.clip(a, -1, 1)
    assert r == pytest.approx(-(float(e @ e) + 1e-3 * float(a @ a)), rel=1e-12)
    assert np.abs(ep.tau_cmd).max() > 1.0          # the policy did act (not a trivially zero run)


def test_reward_is_the_documented_one():
    env = ElasticArmEnv(Scenario(name="r", duration=0.05), torque_weight=0.5)
    env.reset(seed=0)
    a = np.array([0.6], dtype=np.float32)
    _, r, _, _, info = env.step(a)
    e = env.plant.data.qpos[env.plant.arm.theta_qpos] - env.ref[1, 0]
    assert r == pytest.approx(-(float(e @ e) + 0.5 * float(a[0]) ** 2), rel=1e-12)
    np.testing.assert_array_equal(info["tau"], [np.float64(np.float32(0.6)) * 50.0])   # tau_max 50 N m
    # out-of-range actions are clipped as the motors saturate; a NaN is refused
    _, r2, _, _, info = env.step(np.array([3.0]))
    assert info["tau"][0] == 50.0
    with pytest.raises(ValueError, match="non-finite action"):
        env.step(np.array([np.nan]))


def test_divergence_terminates_with_finite_observation():
    env = ElasticArmEnv(Scenario(name="d", duration=2.0, theta_bound=0.3))
    env.reset(seed=0)
    for k in range(2000):
        obs, r, term, trunc, info = env.step(np.array([1.0]))
        if term:
            break
    assert term and not trunc and info["status"] == "diverged" and "theta_bound" in info["message"]
    assert np.isfinite(obs).all() and np.isfinite(r)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array([0.0]))


def test_bad_arguments_are_one_line():
    with pytest.raises(ParameterError, match="scenario_name = 'nope': suite 'paper' has nominal, mismatch"):
        ElasticArmEnv(suite="paper", scenario_name="nope")
    with pytest.raises(ParameterError, match="torque_weight"):
        ElasticArmEnv(torque_weight=-1.0)
    with pytest.raises(ParameterError, match="render_mode"):
        ElasticArmEnv(render_mode="human")
    with pytest.raises(ParameterError, match="torque_scale"):
        ElasticArmEnv(torque_scale=0.0)


def test_import_flexbench_stays_cheap_and_ids_register_in_any_order():
    code = ("import sys, flexbench; assert 'gymnasium' not in sys.modules; "
            "import gymnasium as gym; "
            "env = gym.make('flexbench.envs.arm_env:flexbench/SingleLink-v0'); "
            "assert 'flexbench/TwoLink-v0' in gym.registry; print(env.observation_space.shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(7,)"


def test_the_example_of_docs_rl_runs():
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / "docs" / "rl.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 1
    scope: dict = {}
    exec(blocks[0], scope)
    assert scope["obs"].shape == (14,) and np.isfinite(scope["reward"]) and not scope["terminated"]
