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

__all__ = ["FastWeights", "fast_gain", "fast_closed_loop_poles", "damping_weight"]


@dataclass(frozen=True)
class FastWeights:
    """LQR weights of the fast loop: ``J = int sum_i (q_xi_i xi_i^2 + q_xi_dot_i xi_i'^2 + r_i tau_f,i^2) dt``.

    Each weight is one number for all joints or one per joint. Units: q_xi in 1/(rad/s^2)^2,
    q_xi_dot in 1/(rad/s^3)^2, r in 1/(N m)^2 (only ratios matter). With q_xi = 0 the fast control
    only adds damping; for one joint of natural frequency omega, damping ratio zeta_0 and gain b it
    brings the damping ratio to ``zeta = sqrt(zeta_0^2 + b^2 q_xi_dot / (4 omega^2 r))``
    (:func:`damping_weight` inverts this).
    """

    q_xi: float | tuple[float, ...]
    q_xi_dot: float | tuple[float, ...]
    r: float | tuple[float, ...]

    def __post_init__(self) -> None:
        for name in ("q_xi", "q_xi_dot", "r"):
            v = getattr(self, name)
            for x in (v if isinstance(v, tuple) else (v,)):
                if not math.isfinite(x) or x < 0:
                    raise ParameterError(f"{name} = {v!r}: must be finite numbers >= 0")
                if name == "r" and x <= 0:
                    raise ParameterError(f"r = {v!r}: the torque weight must be > 0")

    def diag(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(Q, R)`` of the LQR for n joints, shapes (2n, 2n) and (n, n)."""
        vals = []
        for name in ("q_xi", "q_xi_dot", "r"):
            v = getattr(self, name)
            if isinstance(v, tuple) and len(v) != n:
                raise ParameterError(f"{name}: {len(v)} values for a model with {n} joints")
            vals.append(np.broadcast_to(np.asarray(v, dtype=float), (n,)))
        return np.diag(np.r_[vals[0], vals[1]]), np.diag(vals[2])


def damping_weight(omega: float, zeta0: float, b: float, zeta: float, r: float = 1.0) -> float:
    """The q_xi_dot (with q_xi = 0) that gives one joint's fast loop the damping ratio ``zeta``."""
    return max(0.0, (2 * zeta * omega) ** 2 - (2 * zeta0 * omega) ** 2) * r / b**2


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
    Q, R = weights.diag(n)
    K, _, _ = control.lqr(A, Bf, Q, R)
    return np.asarray(K)


def fast_closed_loop_poles(A_b: np.ndarray, A_a: np.ndarray, B: np.ndarray, K_f: np.ndarray) -> np.ndarray:
    """Eigenvalues of the fast subsystem under ``tau_f = -K_f [xi; xi']`` (1/s)."""
    n = A_b.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-A_b, -A_a]])
    Bf = np.vstack([np.zeros((n, n)), B])
    return np.linalg.eigvals(A - Bf @ K_f)
