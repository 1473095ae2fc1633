"""Desired paths: rest-to-rest polynomials, sampled with their derivatives up to the snap.

The paper's path (Section V) is the quintic
``theta_d(t) = theta_d0 + d (6 s^5 - 15 s^4 + 10 s^3)``, ``s = t / t_m``, held after ``t_m``.
Its velocity and acceleration vanish at both ends but its jerk jumps there, and the corrective
control (21) feeds the jerk and the snap forward. The ``order = 7`` and ``order = 9`` paths make the
jerk, and also the snap, continuous: the rest-to-rest polynomial of order ``2r + 1`` with the first
``r`` derivatives zero at both ends is ``s^(r+1) sum_j C(r+j, j) (1-s)^j``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import Polynomial

from .errors import ScenarioError

__all__ = ["ReferenceSpec", "rest_to_rest_polynomial", "sample_reference", "N_DERIV"]

#: Rows of a sampled reference: theta_d and its first four time derivatives.
N_DERIV = 5

_KINDS = {"quintic": 5, "septic": 7, "nonic": 9}


def rest_to_rest_polynomial(order: int) -> Polynomial:
    """The normalised rest-to-rest polynomial p(s) on [0, 1] of odd ``order`` (p(0)=0, p(1)=1)."""
    if order < 3 or order % 2 == 0:
        raise ValueError("order must be odd and >= 3")
    r = (order - 1) // 2
    one_minus_s = Polynomial([1.0, -1.0])
    body = sum((math.comb(r + j, j) * one_minus_s**j for j in range(r + 1)), Polynomial([0.0]))
    return Polynomial([0.0] * (r + 1) + [1.0]) * body


@dataclass(frozen=True)
class ReferenceSpec:
    """A rest-to-rest motion of every joint.

    Attributes
    ----------
    kind : str
        ``"quintic"`` (the paper's), ``"septic"`` (continuous jerk) or ``"nonic"`` (continuous snap).
    theta0 : float or tuple of float
        Start angle theta_d0 per joint (rad); one value for all joints or one per joint.
    d : float or tuple of float
        Displacement per joint (rad).
    t_m : float
        Duration of the motion (s).
    t_start : float
        Time at which the motion starts (s); the path holds theta0 before it.
    """

    kind: str = "quintic"
    theta0: float | tuple[float, ...] = 0.0
    d: float | tuple[float, ...] = 1.0
    t_m: float = 2.0
    t_start: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ScenarioError(f"reference.kind = {self.kind!r}: allowed: {', '.join(_KINDS)}")
        if not (math.isfinite(self.t_m) and self.t_m > 0):
            raise ScenarioError(f"reference.t_m = {self.t_m!r}: must be > 0")
        if not (math.isfinite(self.t_start) and self.t_start >= 0):
            raise ScenarioError(f"reference.t_start = {self.t_start!r}: must be >= 0")
        for key in ("theta0", "d"):
            v = getattr(self, key)
            vals = v if isinstance(v, tuple) else (v,)
            if not vals or not all(math.isfinite(x) for x in vals):
                raise ScenarioError(f"reference.{key} = {v!r}: must be finite numbers")

    @property
    def t_end(self) -> float:
        """Time at which the motion ends (s)."""
        return self.t_start + self.t_m

    def per_joint(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(theta0, d)`` broadcast to ``n`` joints, each shape (n,)."""
        out = []
        for key in ("theta0", "d"):
            v = getattr(self, key)
            if isinstance(v, tuple):
                if len(v) != n:
                    raise ScenarioError(f"reference.{key}: {len(v)} values for a model with {n} joints")
                out.append(np.asarray(v, dtype=float))
            else:
                out.append(np.full(n, float(v)))
        return out[0], out[1]


def sample_reference(spec: ReferenceSpec, times: np.ndarray, n_joints: int) -> np.ndarray:
    """Sample the path and its derivatives.

    Parameters
    ----------
    spec : ReferenceSpec
    times : ndarray, shape (n_steps,)
        Sample times (s).
    n_joints : int

    Returns
    -------
    ref : ndarray, shape (n_steps, 5, n_joints)
        ``ref[k, j]`` is the j-th time derivative of theta_d at ``times[k]`` (rad/s^j).
    """
    theta0, d = spec.per_joint(n_joints)
    p = rest_to_rest_polynomial(_KINDS[spec.kind])
    s = np.clip((np.asarray(times, dtype=float) - spec.t_start) / spec.t_m, 0.0, 1.0)
    moving = (times > spec.t_start) & (times < spec.t_end)
    shape = np.zeros((len(s), N_DERIV))
    shape[:, 0] = p(s)
    dp = p
    for j in range(1, N_DERIV):
        dp = dp.deriv()
        shape[:, j] = np.where(moving, dp(s), 0.0) / spec.t_m**j
    ref = shape[:, :, None] * d[None, None, :]
    ref[:, 0, :] += theta0
    return ref
