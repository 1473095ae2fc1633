"""Gymnasium environments over flexbench scenarios.

``flexbench/SingleLink-v0`` (the ``paper`` suite's ``nominal`` scenario) and ``flexbench/TwoLink-v0``
(the ``two-link`` suite's ``nominal`` scenario) are :class:`~flexbench.envs.arm_env.ElasticArmEnv`;
any other scenario, suite or model (``chain:N``) through its keyword arguments::

    import gymnasium as gym
    import flexbench                       # registers the ids when gymnasium is imported
    env = gym.make("flexbench/TwoLink-v0", model="chain:3")
    frames = gym.make("flexbench/SingleLink-v0", render_mode="rgb_array")   # env.render(): (480, 480, 3) uint8

Each id's ``spec.max_episode_steps`` is its scenario's ``n_steps`` (the env truncates there itself); give
``max_episode_steps=`` to ``make`` with another ``scenario=`` or ``suite=`` of a different length.

``import flexbench`` stays cheap: it registers the ids only if gymnasium is already imported
(registration is by entry-point strings; nothing of the environment is imported until ``make``).
``gym.make("flexbench.envs.arm_env:flexbench/SingleLink-v0")`` works in any import order (importing
:mod:`flexbench.envs.arm_env` registers the ids; ``"flexbench:..."`` does only when gymnasium was
imported before flexbench, since a second ``import flexbench`` does nothing). Gymnasium is in the ``gym`` and ``rl`` extras (docs/rl.md).

The observation and the action scaling are the ``policy`` controller's (:mod:`flexbench.controllers.observation`).
"""

from __future__ import annotations

import sys

__all__ = ["register_envs", "ENV_IDS", "MAX_EPISODE_STEPS"]

#: id -> keyword arguments of ElasticArmEnv.
ENV_IDS = {
    "flexbench/SingleLink-v0": {"suite": "paper", "scenario_name": "nominal"},
    "flexbench/TwoLink-v0": {"suite": "two-link", "scenario_name": "nominal"},
}
#: id -> ``spec.max_episode_steps``: the scenario's duration / control period (5 s / 1 ms), written here
#: because registration must not load the suites (tests/test_envs.py checks it against the scenario's n_steps).
MAX_EPISODE_STEPS = {"flexbench/SingleLink-v0": 5000, "flexbench/TwoLink-v0": 5000}


def register_envs() -> None:
    """Register :data:`ENV_IDS` with Gymnasium (imports gymnasium; again is a no-op)."""
    import gymnasium

    for env_id, kwargs in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="flexbench.envs.arm_env:ElasticArmEnv", kwargs=kwargs,
                               max_episode_steps=MAX_EPISODE_STEPS[env_id])


def __getattr__(name: str):
    if name == "ElasticArmEnv":
        from .arm_env import ElasticArmEnv

        return ElasticArmEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


if "gymnasium" in sys.modules:
    register_envs()
