"""The fast control shared by the composite and the stochastic controller: an LQR on a second-order
fast subsystem in the coordinates xi (the link acceleration the rigid model misses, rad/s^2).

    xi'' = -A_b xi - A_a xi' + B tau_f,      tau_f = -K_f [xi; xi']

Both controllers design K_f with the same weights on their own fast model: the composite on the
nominal elastic model's fast subsystem (11) (assumed eps), the stochastic one on the identified
shaping filter (23). The paper's ``tau_f = K_v xi_hat' + K_p xi_hat`` is ``K_p = -K_f[:, :n]``,
``K_v = -K_f[:, n:]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from ..errors import ParameterError

__all__ = ["FastWeights", "fast_gain", "fast_closed_loop_poles"]


@dataclass(frozen=True)
class FastWeights:
    """LQR weights of the fast loop: ``J = int (q_xi xi^2 + q_xi_dot xi'^2 + r tau_f^2) dt`` per joint.

    Units: q_xi in 1/(rad/s^2)^2, q_xi_dot in 1/(rad/s^3)^2, r in 1/(N m)^2 (only ratios matter).
    """

    q_xi: float
    q_xi_dot: float
    r: float

    def __post_init__(self) -> None:
        for name in ("q_xi", "q_xi_dot", "r"):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0:
                raise ParameterError(f"{name} = {v!r}: must be a finite number >= 0")
        if self.r <= 0:
            raise ParameterError(f"r = {self.r!r}: the torque weight must be > 0")


def fast_gain(A_b: np.ndarray, A_a: np.ndarray, B: np.ndarray, weights: FastWeights) -> np.ndarray:
    """LQR gain of the fast subsystem (python-control ``lqr``, continuous algebraic Riccati equation).

    Parameters
    ----------
    A_b, A_a, B : ndarray, shape (n, n)
    weights : FastWeights

    Returns
    -------
    K_f : ndarray, shape (n, 2n)
        ``tau_f = -K_f [xi; xi']`` (N m per rad/s^2 and per rad/s^3).
    """
    n = A_b.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-A_b, -A_a]])
    Bf = np.vstack([np.zeros((n, n)), B])
    Q = np.diag(np.r_[np.full(n, weights.q_xi), np.full(n, weights.q_xi_dot)])
    R = np.eye(n) * weights.r
    K, _, _ = control.lqr(A, Bf, Q, R)
    return np.asarray(K)


def fast_closed_loop_poles(A_b: np.ndarray, A_a: np.ndarray, B: np.ndarray, K_f: np.ndarray) -> np.ndarray:
    """Eigenvalues of the fast subsystem under ``tau_f = -K_f [xi; xi']`` (1/s)."""
    n = A_b.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-A_b, -A_a]])
    Bf = np.vstack([np.zeros((n, n)), B])
    return np.linalg.eigvals(A - Bf @ K_f)
