"""Disturbances of the real arm: torque noise on the motors and random pushes on the links.

Both are drawn in advance for the whole episode from the episode's own seeded streams (so a results
row's seed re-runs its episode exactly, and batched and per-episode runs meet the same draws), as
arrays over the control periods:

* torque noise ``w_k`` (N m, white, Gaussian, one value per motor and control period), added to the
  applied motor torque before the actuator's saturation;
* pushes: ``pushes`` external torques on the links, each of magnitude ``push_torque`` (N m) and
  random sign on a random joint, lasting ``push_width`` (s, rounded up to whole control periods),
  starting at uniformly random control instants of the episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ScenarioError

__all__ = ["DisturbanceSpec", "draw_disturbances"]


@dataclass(frozen=True)
class DisturbanceSpec:
    """The ``disturbance`` table of a scenario (all off by default).

    Attributes
    ----------
    torque_noise : float
        Standard deviation of the white torque noise on every motor (N m), per control period.
    pushes : int
        Number of pushes per episode.
    push_torque : float
        Magnitude of a push (N m on a link).
    push_width : float
        Duration of a push (s).
    """

    torque_noise: float = 0.0
    pushes: int = 0
    push_torque: float = 0.0
    push_width: float = 0.05

    def __post_init__(self) -> None:
        for key in ("torque_noise", "push_torque"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                raise ScenarioError(f"disturbance.{key} = {v!r}: must be a finite number >= 0 (N m)")
        if isinstance(self.pushes, bool) or not isinstance(self.pushes, int) or not 0 <= self.pushes <= 10_000:
            raise ScenarioError(f"disturbance.pushes = {self.pushes!r}: must be an integer from 0 to 10000")
        w = self.push_width
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (math.isfinite(w) and w > 0):
            raise ScenarioError(f"disturbance.push_width = {w!r}: must be a number of seconds > 0")

    @property
    def active(self) -> bool:
        return self.torque_noise > 0 or (self.pushes > 0 and self.push_torque > 0)


def draw_disturbances(spec: DisturbanceSpec, rng_torque: np.random.Generator, rng_push: np.random.Generator,
                      n_steps: int, n_joints: int, dt: float) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The torque noise and the push torques of one episode.

    Parameters
    ----------
    spec : DisturbanceSpec
    rng_torque, rng_push : numpy.random.Generator
        The episode's streams for each.
    n_steps : int
        Control periods.
    n_joints : int
    dt : float
        Control period (s).

    Returns
    -------
    W : ndarray, shape (n_steps, n_joints), or None
        Torque noise on the motors (N m); None when off.
    P : ndarray, shape (n_steps, n_joints), or None
        External torque on the links (N m); None when off.
    """
    W = rng_torque.standard_normal((n_steps, n_joints)) * spec.torque_noise if spec.torque_noise > 0 else None
    P = None
    if spec.pushes > 0 and spec.push_torque > 0:
        P = np.zeros((n_steps, n_joints))
        width = max(1, int(math.ceil(spec.push_width / dt - 1e-9)))
        starts = rng_push.integers(0, n_steps, size=spec.pushes)
        joints = rng_push.integers(0, n_joints, size=spec.pushes)
        signs = rng_push.choice([-1.0, 1.0], size=spec.pushes)
        for k, j, sgn in zip(starts, joints, signs):
            P[k:k + width, j] += sgn * spec.push_torque
    return W, P
