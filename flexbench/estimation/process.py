"""Process models for the EKF, for B episodes at once: the paper's augmented rigid + shaping-filter
model (24), and the nominal elastic model (Spong's reduced model) of the composite controller.

Both evaluate the nominal models (never the plant) through a
:class:`~flexbench.nominal.NominalBatch` and give the continuous-time ``f(x, u)``, shape (B, dim),
and its Jacobian, shape (B, dim, dim), for :class:`~flexbench.estimation.ekf.BatchEKF`. Row ``b``
is episode ``b``; B = 1 is one episode.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..nominal import NominalBatch
from .shaping import ShapingFilter

__all__ = ["RigidShapingProcess", "RigidInput", "ElasticProcess", "ElasticInput"]


def _mv(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product: (B, m, k) @ (B, k) -> (B, m)."""
    return np.matmul(M, x[..., None])[..., 0]


def _affine(process, x: np.ndarray, u) -> np.ndarray:
    """``f = L x + E v`` of a process with ``linear`` (L), ``input_matrix`` (E) and ``inputs`` (the parts
    of v): the one place its derivative is formed, shape (B, dim)."""
    v = np.concatenate(process.inputs(x, u), axis=1)
    return _mv(process.linear, x) + _mv(process.input_matrix, v)


@dataclass
class RigidInput:
    """Input of :class:`RigidShapingProcess` over one sample, each shape (B, n).

    Attributes
    ----------
    tau_s0 : ndarray
        Reduced-order slow control (N m): the torque the rigid model sees.
    tau_f : ndarray
        Fast control (N m), entering the shaping filter through B.
    accel : ndarray or None
        The rigid model's acceleration under ``tau_s0`` at the current estimate (rad/s^2), if the
        caller has it already (the slow law computes exactly this value); else it is evaluated.
    """

    tau_s0: np.ndarray
    tau_f: np.ndarray
    accel: np.ndarray | None = None


class RigidShapingProcess:
    """The augmented model (24): ``x = [theta, theta', xi, xi']`` (or ``[theta, theta']`` alone).

    ::

        theta'' = a(theta, theta', tau_s0) + xi        (a: rigid model; the E-term is zero by (21))
        xi''    = -Lambda_b xi - Lambda_a xi' + B tau_f + w,    E[w w^T] = Q_w delta

    Parameters
    ----------
    nominal : NominalBatch
    shaping : sequence of ShapingFilter, or None
        One per episode; None gives the rigid model alone (2n states), the slow controllers'
        velocity estimator. A filter may be per joint (diagonal) or coupled (full matrices).
    accel_intensity : float
        Intensity of the white acceleration noise on theta'' ((rad/s^2)^2 s): the rigid model's error.
    """

    def __init__(self, nominal: NominalBatch, shaping: Sequence[ShapingFilter] | None,
                 accel_intensity: float) -> None:
        n, B = nominal.n, nominal.size
        self.nominal = nominal
        self.n = n
        self.shaping = None if shaping is None else tuple(shaping)
        self.dim = 4 * n if shaping is not None else 2 * n
        L = np.zeros((B, self.dim, self.dim))
        L[:, :n, n:2 * n] = np.eye(n)
        if self.shaping is not None:
            if len(self.shaping) != B or any(sf.n != n for sf in self.shaping):
                raise ValueError(f"need one shaping filter of {n} joints per episode ({B})")
            B_f = np.stack([sf.B for sf in self.shaping])                    # (B, n, n)
            L[:, n:2 * n, 2 * n:3 * n] = np.eye(n)
            L[:, 2 * n:3 * n, 3 * n:] = np.eye(n)
            L[:, 3 * n:, 2 * n:3 * n] = -np.stack([sf.Lambda_b for sf in self.shaping])
            L[:, 3 * n:, 3 * n:] = -np.stack([sf.Lambda_a for sf in self.shaping])
            self.noise_input = np.zeros((self.dim, 2 * n))
            self.noise_input[n:2 * n, :n] = np.eye(n)
            self.noise_input[3 * n:, n:] = np.eye(n)
            S = np.zeros((B, 2 * n, 2 * n))
            S[:, :n, :n] = np.eye(n) * accel_intensity
            S[:, n:, n:] = np.stack([sf.Q for sf in self.shaping])
            self.noise_intensity = S
        else:
            self.noise_input = np.zeros((self.dim, n))
            self.noise_input[n:, :] = np.eye(n)
            self.noise_intensity = np.broadcast_to(np.eye(n) * accel_intensity, (B, n, n)).copy()
        #: The state-linear part of f (kinematics, xi in theta'', the filter), shape (B, dim, dim).
        self.linear = L
        #: E of ``f = L x + E [a; tau_f]`` (:meth:`inputs`): a enters theta'', B tau_f enters xi''.
        E = np.zeros((B, self.dim, 2 * n if self.shaping is not None else n))
        E[:, n:2 * n, :n] = np.eye(n)
        if self.shaping is not None:
            E[:, 3 * n:, n:] = B_f
        self.input_matrix = E

    def inputs(self, x: np.ndarray, u: RigidInput) -> tuple[np.ndarray, ...]:
        """The rigid model's acceleration a (rad/s^2) and, with a filter, the fast control tau_f (N m)."""
        n = self.n
        accel = u.accel
        if accel is None:
            accel = self.nominal.rigid_acceleration(x[:, :n], x[:, n:2 * n], u.tau_s0)
        return (accel, u.tau_f) if self.shaping is not None else (accel,)

    def derivative(self, x: np.ndarray, u: RigidInput) -> np.ndarray:
        return _affine(self, x, u)

    def jacobian(self, x: np.ndarray, u: RigidInput) -> np.ndarray:
        n = self.n
        A = self.linear.copy()
        A[:, n:2 * n, :2 * n] = self.nominal.rigid_acceleration_jacobian(x[:, :n], x[:, n:2 * n], u.tau_s0)
        return A


@dataclass
class ElasticInput:
    """Input of :class:`ElasticProcess` over one sample, each shape (B, n).

    Attributes
    ----------
    tau : ndarray
        Motor torque (N m).
    link_accel : ndarray or None
        theta'' of the nominal links at the current estimate, if the caller has it already; else
        it is evaluated.
    """

    tau: np.ndarray
    link_accel: np.ndarray | None = None


class ElasticProcess:
    """The nominal elastic model, ``x = [theta, theta', phi, phi']``, input the motor torque tau::

        theta'' = J_l(theta)^-1 (K (phi - theta) - n(theta, theta'))
        phi''   = J_m^-1 (tau - B_m phi' - K (phi - theta))

    Parameters
    ----------
    nominal : NominalBatch
    accel_intensity, motor_intensity : float
        Intensities of white acceleration noise on theta'' and on phi'' ((rad/s^2)^2 s).
    """

    def __init__(self, nominal: NominalBatch, accel_intensity: float, motor_intensity: float) -> None:
        n, B = nominal.n, nominal.size
        self.nominal = nominal
        self.n = n
        self.dim = 4 * n
        self.noise_input = np.zeros((4 * n, 2 * n))
        self.noise_input[n:2 * n, :n] = np.eye(n)
        self.noise_input[3 * n:, n:] = np.eye(n)
        S = np.diag(np.r_[np.full(n, accel_intensity), np.full(n, motor_intensity)])
        self.noise_intensity = np.broadcast_to(S, (B, 2 * n, 2 * n)).copy()
        K, Jm_inv, Bm = nominal.K, 1.0 / nominal.J_m, nominal.B_m
        self._K = K
        # The state-linear part of f: kinematics and the motor rows (the link rows are nonlinear).
        diag = lambda v: v[:, :, None] * np.eye(n)  # noqa: E731  (B, n) -> (B, n, n)
        L = np.zeros((B, 4 * n, 4 * n))
        L[:, :n, n:2 * n] = np.eye(n)
        L[:, 2 * n:3 * n, 3 * n:] = np.eye(n)
        L[:, 3 * n:, :n] = diag(Jm_inv * K)
        L[:, 3 * n:, 2 * n:3 * n] = -diag(Jm_inv * K)
        L[:, 3 * n:, 3 * n:] = -diag(Jm_inv * Bm)
        self.linear = L
        self._diag_K = diag(K)
        #: E of ``f = L x + E [theta''; tau]`` (:meth:`inputs`): the link acceleration is theta'',
        #: the torque enters phi'' through J_m^-1. (The link rows of L are zero.)
        E = np.zeros((B, 4 * n, 2 * n))
        E[:, n:2 * n, :n] = np.eye(n)
        E[:, 3 * n:, n:] = diag(Jm_inv)
        self.input_matrix = E

    def inputs(self, x: np.ndarray, u: ElasticInput) -> tuple[np.ndarray, np.ndarray]:
        """The links' acceleration at x (rad/s^2; ``u.link_accel`` if given) and the torque (N m)."""
        n = self.n
        a = u.link_accel
        if a is None:
            psi = self._K * (x[:, 2 * n:3 * n] - x[:, :n])
            a = self.nominal.link_acceleration(x[:, :n], x[:, n:2 * n], psi)
        return a, u.tau

    def derivative(self, x: np.ndarray, u: ElasticInput) -> np.ndarray:
        return _affine(self, x, u)

    def jacobian(self, x: np.ndarray, u: ElasticInput) -> np.ndarray:
        n = self.n
        theta, theta_dot, phi = x[:, :n], x[:, n:2 * n], x[:, 2 * n:3 * n]
        A = self.linear.copy()
        # Link rows: d/d(theta, theta') of J_l^-1 (psi - n) at fixed psi, plus the spring's own
        # dependence on theta and phi: d psi/d theta = -K, d psi/d phi = +K.
        psi = self._K * (phi - theta)
        A[:, n:2 * n, :2 * n] = self.nominal.link_acceleration_jacobian(theta, theta_dot, psi)
        JK = np.linalg.solve(self.nominal.link_inertia(theta), self._diag_K)
        A[:, n:2 * n, :n] -= JK
        A[:, n:2 * n, 2 * n:3 * n] = JK
        return A
