"""The fast control shared by the composite and the stochastic controller: an LQR on a second-order
fast subsystem in the coordinates xi (the link acceleration the rigid model misses, rad/s^2).

    xi'' = -A_b xi - A_a xi' + B tau_f,      tau_f = -K_f [xi; xi']

Both controllers design K_f with the same weights on their own fast model: the composite on the
nominal elastic model's fast subsystem (11) (assumed eps), the stochastic one on the identified
shaping filter (23). The paper's ``tau_f = K_v xi_hat' + K_p xi_hat`` is ``K_p = -K_f[:, :n]``,
``K_v = -K_f[:, n:]``.

Two kinds of weights: :class:`FastWeights`, given per joint (a weight on each xi_i'), and
:class:`ModalDamping`, the damping rule applied per *mode* of the model the gain is designed on
(for a coupled model the joints' coordinates mix the modes, and per-joint weights no longer set
each mode's damping).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..errors import ParameterError

__all__ = ["FastWeights", "ModalDamping", "fast_gain", "fast_closed_loop_poles", "damping_weight", "fast_modes"]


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

    def matrices(self, A_b: np.ndarray, A_a: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Q, R)`` of the LQR of the fast model ``(A_b, A_a, B)``: :meth:`diag` (the model is not used)."""
        return self.diag(A_b.shape[0])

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


def fast_modes(A_b: np.ndarray, A_a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Modal form of a fast model: ``A_b = Phi diag(omega^2) Phi^-1`` and the damping ratios
    ``zeta_k = (Phi^-1 A_a Phi)_kk / (2 omega_k)`` (exact when A_a is diagonal in the same basis:
    per-joint filters, and the coupled filters the identification builds).

    Returns
    -------
    omega : ndarray, shape (n,)
        rad/s, slowest first.
    zeta : ndarray, shape (n,)
    Phi : ndarray, shape (n, n)
        Real eigenvectors of A_b, columns scaled to a largest entry of +1.

    Raises
    ------
    ParameterError
        A_b has complex or non-positive eigenvalues (no oscillatory modal form).
    """
    w2, Phi = np.linalg.eig(A_b)
    if np.abs(w2.imag).max() > 1e-9 * np.abs(w2).max() or w2.real.min() <= 0:
        raise ParameterError(f"the fast model's A_b has eigenvalues {w2.tolist()}: no modal form with real "
                             "positive omega^2")
    order = np.argsort(w2.real)
    w2, Phi = w2.real[order], Phi.real[:, order]
    Phi = Phi / Phi[np.argmax(np.abs(Phi), axis=0), range(len(w2))]
    omega = np.sqrt(w2)
    zeta = np.diag(np.linalg.solve(Phi, A_a @ Phi)) / (2 * omega)
    return omega, zeta, Phi


@dataclass(frozen=True)
class ModalDamping:
    """LQR weights that give every mode of the fast model the damping ratio ``zeta`` (q_xi = 0).

    In modal coordinates ``eta = Phi^-1 xi`` (:func:`fast_modes`) mode k is
    ``eta_k'' = -omega_k^2 eta_k - 2 zeta_k omega_k eta_k' + l_k^T tau_f`` with ``l_k^T`` row k of
    ``Phi^-1 B``; with the torque weight R = diag(r) it is the one-joint problem of
    :class:`FastWeights` with ``b^2 / r = l_k^T R^-1 l_k``, so ``q_k = damping_weight(omega_k, zeta_k,
    sqrt(l_k^T R^-1 l_k), zeta)`` on ``eta_k'^2``, i.e. the weight ``Phi^-T diag(q_k) Phi^-1`` on xi'.
    Exact for modes that the inputs do not couple (per-joint filters: the rule of :func:`damping_weight`
    per joint); for a coupled model the shared inputs couple the modes' designs (tests measure it).

    Attributes
    ----------
    zeta : float
        Target damping ratio of every mode, > 0.
    r : float or tuple of float
        Torque weights (1/(N m)^2), one number or one per joint, > 0.
    """

    zeta: float
    r: float | tuple[float, ...] = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.zeta) and self.zeta > 0):
            raise ParameterError(f"fast_damping = {self.zeta!r}: must be > 0")
        FastWeights(0.0, 0.0, self.r)

    def matrices(self, A_b: np.ndarray, A_a: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Q, R)`` of the LQR, shapes (2n, 2n) and (n, n)."""
        n = A_b.shape[0]
        _, R = FastWeights(0.0, 0.0, self.r).diag(n)
        omega, zeta0, Phi = fast_modes(A_b, A_a)
        Phi_inv = np.linalg.inv(Phi)
        L = Phi_inv @ B
        b = np.sqrt(np.einsum("ki,ij,kj->k", L, np.linalg.inv(R), L))
        q = np.array([damping_weight(omega[k], zeta0[k], b[k], self.zeta) for k in range(n)])
        Q = np.zeros((2 * n, 2 * n))
        Q[n:, n:] = Phi_inv.T @ np.diag(q) @ Phi_inv
        return Q, R


def fast_gain(A_b: np.ndarray, A_a: np.ndarray, B: np.ndarray, weights: FastWeights | ModalDamping) -> np.ndarray:
    """LQR gain of the fast subsystem: the stabilising solution X of the continuous algebraic Riccati
    equation (SciPy's ``solve_continuous_are``) and ``K_f = R^-1 B^T X``, the computation of
    python-control's ``lqr`` without slycot, bit for bit (tests/test_controllers.py), without
    importing python-control (its import, with matplotlib and scipy.signal, was a third of the
    start-up of ``flexbench run``) and the same whether or not slycot is installed.

    Parameters
    ----------
    A_b, A_a, B : ndarray, shape (n, n)
        Full matrices (a coupled model) or diagonal ones (per joint).
    weights : FastWeights or ModalDamping

    Returns
    -------
    K_f : ndarray, shape (n, 2n)
        ``tau_f = -K_f [xi; xi']`` (N m per rad/s^2 and per rad/s^3).
    """
    n = A_b.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-A_b, -A_a]])
    Bf = np.vstack([np.zeros((n, n)), B])
    Q, R = weights.matrices(A_b, A_a, B)
    X = scipy.linalg.solve_continuous_are(A, Bf, Q, R)
    return np.linalg.solve(R, Bf.T @ X)


def fast_closed_loop_poles(A_b: np.ndarray, A_a: np.ndarray, B: np.ndarray, K_f: np.ndarray) -> np.ndarray:
    """Eigenvalues of the fast subsystem under ``tau_f = -K_f [xi; xi']`` (1/s)."""
    n = A_b.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-A_b, -A_a]])
    Bf = np.vstack([np.zeros((n, n)), B])
    return np.linalg.eigvals(A - Bf @ K_f)
