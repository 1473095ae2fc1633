"""A Gymnasium environment over a flexbench scenario: the true arm, its sensors and disturbances, a
reference to track; the agent sees only :mod:`flexbench.controllers.observation`'s observation.

One episode is one of the harness's episodes (:func:`flexbench.harness.run_episode`) with the
agent in the controller's place: the same plant (:class:`~flexbench.sim.Plant`, stepped by
:class:`~flexbench.sim.Stepper`: the sampled-data loop driven from outside), the same reference,
and for ``reset(seed=s)`` the same
measurement noise, torque noise and pushes as the harness's episode of seed ``s``
(:func:`~flexbench.harness.episode_streams`). A policy run by the ``policy`` controller on that
scenario and seed therefore moves the arm exactly as it does here.

Reward of the step from instant k to k + 1 (``a_k`` the action, ``e = theta - theta_d`` the true
tracking error in rad at k + 1, summed over joints)::

    r_k = -( |e_{k+1}|^2 + torque_weight * |a_k|^2 )

An episode is truncated after the scenario's ``n_steps`` actions (its duration; the observation
after the last action is noise-free: the harness draws noise for ``n_steps`` instants only) and
terminated when the plant diverges (``|theta| > theta_bound``, a non-finite state, runaway
velocities); the errors of the reward are bounded by ``theta_bound`` there, and the final
observation is made finite. ``info`` holds ``t`` (s), ``tau`` (the commanded torque, N m), ``error``
(rad), the reward's two terms ``reward_tracking`` = -|e|^2 and ``reward_torque`` = -torque_weight |a|^2
and, at a divergence, ``status`` and ``message``.

Rendering (:mod:`flexbench.envs.render`): ``render_mode="rgb_array"`` makes :meth:`~ElasticArmEnv.render`
return the arm seen along the joints' axis as an RGB array (``height`` x ``width`` x 3, uint8), the
reference pose ``theta_d`` as a translucent ghost, drawn offscreen (``MUJOCO_GL``: egl by default
without a display); ``render_mode="human"`` shows MuJoCo's viewer window, updated at every step (a
display is needed; an instance's ``metadata["render_modes"]`` lists ``"human"`` only where one exists).
``metadata["render_fps"]`` is one frame per control period, 1/dt.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np

from ..controllers.observation import Observer, action_to_torque
from ..controllers.observation import torque_scale as _torque_scale
from ..disturbance import draw_disturbances
from ..errors import ParameterError
from ..harness import episode_streams, runtime_for
from ..loading import load_suite
from .render import FrameRenderer, HumanViewer, has_display
from ..reference import sample_reference
from ..scenario import Scenario
from ..sim import Plant, Stepper
from ..validation import validate_scenario

__all__ = ["ElasticArmEnv"]


def resolve_scenario(scenario: Scenario | None, suite: str | None, scenario_name: str | None,
                     model: str | None) -> Scenario:
    """The scenario of the environment: given, or ``scenario_name`` (default: the first) of ``suite``
    (a built-in suite name or a TOML path), with its model replaced by ``model`` if given."""
    if scenario is None:
        if suite is None:
            scenario = Scenario(name="default")
        else:
            loaded = load_suite(suite)
            names = [s.name for s in loaded.scenarios]
            if scenario_name is None:
                scenario = loaded.scenarios[0]
            elif scenario_name in names:
                scenario = loaded.scenarios[names.index(scenario_name)]
            else:
                raise ParameterError(f"scenario_name = {scenario_name!r}: suite {suite!r} has "
                                     f"{', '.join(names)}")
    elif not isinstance(scenario, Scenario):
        raise ParameterError(f"scenario = {scenario!r}: expected a flexbench Scenario (or give suite=)")
    if model is not None and model != scenario.model:
        scenario = dataclasses.replace(scenario, model=model)
        validate_scenario(scenario, f"model = {model!r}")
    return scenario


class ElasticArmEnv(gym.Env):
    """Track a scenario's reference with normalised motor torques.

    Parameters
    ----------
    scenario : Scenario, optional
        The scenario (truth, assumed parameters, sensors, rates, reference, disturbances).
    suite : str, optional
        Instead of ``scenario``: a built-in suite name or TOML path ...
    scenario_name : str, optional
        ... and the name of one of its scenarios (default: the first).
    model : str, optional
        Replace the scenario's model: a shipped model name or ``chain:N``.
    torque_weight : float
        Weight of ``|a|^2`` in the reward (>= 0).
    torque_scale : float or tuple of float, optional
        tau_max per motor (N m); default: the assumed arm's torque limit.
    render_mode : {None, "rgb_array", "human"}
        None: no frames; ``"rgb_array"``: :meth:`render` returns the arm's frame; ``"human"``: MuJoCo's
        viewer window, updated at every step (needs a display). ``flexbench view`` shows recordings of runs.
    width, height : int
        Size of an ``rgb_array`` frame (pixels; at most the model's offscreen buffer, 640 x 480 by default).

    Attributes
    ----------
    observation_space : Box, shape (2 n_y + 3 n,), float64
    action_space : Box [-1, 1]^n, float32
    scenario : Scenario
    """

    #: ``render_fps`` of the registered scenarios (1 ms control period); an instance has its own 1/dt.
    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 1000}

    def __init__(self, scenario: Scenario | None = None, *, suite: str | None = None,
                 scenario_name: str | None = None, model: str | None = None, torque_weight: float = 1e-3,
                 torque_scale: float | tuple[float, ...] | None = None, render_mode: str | None = None,
                 width: int = 480, height: int = 480) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ParameterError(f"render_mode = {render_mode!r}: must be None, "
                                 + " or ".join(repr(m) for m in self.metadata["render_modes"]))
        if not (isinstance(torque_weight, (int, float)) and np.isfinite(torque_weight) and torque_weight >= 0):
            raise ParameterError(f"torque_weight = {torque_weight!r}: must be a number >= 0")
        s = resolve_scenario(scenario, suite, scenario_name, model)
        self.scenario = s
        rt = runtime_for(s)                        # the scenario's arms, as the harness builds them
        arm = rt.plant_arm                         # the truth: only the plant holds it
        # a plant of its own (its own MjData): the harness's episodes in this process use rt.plant
        self.plant = Plant(arm, s.measurement, s.control_period, s.delay, s.theta_bound, s.measurement_delay)
        self.n = arm.n
        self.dt = self.plant.dt
        self.n_steps = s.n_steps
        # theta_d at the n_steps instants of the harness's episode, and one more (after the last action)
        self.times = np.arange(self.n_steps + 1) * self.dt
        self.ref = sample_reference(s.reference, self.times, self.n)
        self.scale = _torque_scale(rt.nominal.arm.torque_limit, torque_scale)
        self.torque_weight = float(torque_weight)
        self.observer = Observer(self.plant.layout, self.n, self.dt)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.observer.size,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.n,), np.float32)
        fps = 1.0 / self.dt
        # the modes this instance can draw (Gymnasium's checker tries each): "human" only with a display
        modes = [m for m in self.metadata["render_modes"] if m != "human" or has_display()]
        self.metadata = {**self.metadata, "render_modes": modes,
                         "render_fps": round(fps) if abs(fps - round(fps)) < 1e-9 * fps else fps}
        self.render_mode = render_mode
        self._frames = (width, height)
        self._renderer: FrameRenderer | None = None
        self._viewer = HumanViewer() if render_mode == "human" else None   # no display: one line now
        if render_mode == "rgb_array":
            FrameRenderer.check_size(self.plant.model, width, height)
        self._theta = arm.theta_qpos
        self._phi = arm.phi_qpos
        self._k = 0
        self._noise = self._W = self._P = None
        self._loop: Stepper | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode at rest on the reference's start; ``seed`` is the harness's episode seed.

        Without a seed the episode seed is drawn from the environment's generator
        (itself seeded by the last ``reset(seed=...)``).
        """
        super().reset(seed=seed)
        episode_seed = seed if seed is not None else int(self.np_random.integers(0, 2**63 - 1))
        noise_rng, _, torque_rng, push_rng = episode_streams(episode_seed)
        self._noise = self.plant.sensors.draw_noise(noise_rng, self.n_steps)
        self._W, self._P = draw_disturbances(self.scenario.disturbance, torque_rng, push_rng, self.n_steps,
                                             self.n, self.dt)
        self.plant.reset(self.ref[0, 0])
        self._loop = Stepper(self.plant, self.n_steps)
        self.observer.reset()
        self._k = 0
        return self._observe(), {"t": 0.0, "episode_seed": episode_seed}

    def _observe(self) -> np.ndarray:
        y = self._loop.observe(self._noise[self._k])
        return self.observer(y[None], self.ref[self._k][None])[0]

    def step(self, action):
        k = self._k
        if self._noise is None or k >= self.n_steps:
            raise RuntimeError("call reset() before step() (and after the episode ends)")
        tau = action_to_torque(action, self.scale)
        bad = self._loop.advance(tau, None if self._W is None else self._W[k],
                                None if self._P is None else self._P[k], t=float(self.times[k]))
        self._k = k + 1
        bound = self.scenario.theta_bound
        e = self.plant.data.qpos[self._theta] - self.ref[k + 1, 0]
        if bad is not None:
            e = np.clip(np.nan_to_num(e, nan=bound, posinf=bound, neginf=-bound), -bound, bound)
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        tracking, effort = float(e @ e), float(self.torque_weight * (a @ a))
        reward = -(tracking + effort)
        terminated = bad is not None
        truncated = not terminated and self._k == self.n_steps
        info = {"t": float(self.times[k + 1]), "tau": tau, "error": e,
                "reward_tracking": -tracking, "reward_torque": -effort}     # the reward's two terms
        if terminated:
            info["status"], info["message"] = bad[0], bad[1]
            obs = np.nan_to_num(self._observe(), nan=0.0, posinf=0.0, neginf=0.0)
            self._noise = None
        else:
            obs = self._observe() if self._k < self.n_steps else self._final_observation()
        if self._viewer is not None:
            self.render()
        return obs, reward, terminated, truncated, info

    def render(self):
        """The arm now: an RGB array (height, width, 3) uint8 with ``render_mode="rgb_array"``; the viewer
        window updated with ``"human"`` (returns None); None without a render mode."""
        if self.render_mode == "human":
            self._viewer.render(self.plant.model, self.plant.data)
            return None
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = FrameRenderer(self.plant.model, *self._frames, ghost_qpos=self._reference_pose)
        return self._renderer.render(self.plant.data.qpos)

    def _reference_pose(self, qpos: np.ndarray) -> None:
        # the ghost: links and motors at theta_d of the current instant (springs unloaded)
        theta_d = self.ref[min(self._k, self.n_steps), 0]
        qpos[self._theta] = theta_d
        qpos[self._phi] = theta_d

    def close(self) -> None:
        for r in (self._renderer, self._viewer):
            if r is not None:
                r.close()
        self._renderer = self._viewer = None

    def _final_observation(self) -> np.ndarray:
        # after the last action: no noise sample is drawn for instant n_steps (the harness draws n_steps)
        y = self._loop.observe(np.zeros(self.plant.layout.size))
        return self.observer(y[None], self.ref[self._k][None])[0]

from . import register_envs as _register  # noqa: E402  (importing the environment registers the ids)
_register()
