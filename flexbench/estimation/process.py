"""Process models for the EKF: the paper's augmented rigid + shaping-filter model (24), and the
nominal elastic model (Spong's reduced model) used by the composite controller's observer.

Both evaluate the nominal model (never the plant) and give the continuous-time ``f(x, u)`` and its
Jacobian for :class:`~flexbench.estimation.ekf.ContinuousDiscreteEKF`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..nominal import NominalModel
from .shaping import ShapingFilter

__all__ = ["RigidShapingProcess", "RigidInput", "ElasticProcess", "ElasticInput"]


@dataclass
class RigidInput:
    """Input of :class:`RigidShapingProcess` over one sample.

    Attributes
    ----------
    tau_s0 : ndarray, shape (n,)
        Reduced-order slow control (N m): the torque the rigid model sees.
    tau_f : ndarray, shape (n,)
        Fast control (N m), entering the shaping filter through b.
    accel : ndarray or None, shape (n,)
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
        xi''    = -Lambda_b xi - Lambda_a xi' + B tau_f + w

    Parameters
    ----------
    nominal : NominalModel
    shaping : ShapingFilter or None
        None gives the rigid model alone (2n states), the slow controllers' velocity estimator.
    accel_intensity : float
        Intensity of the white acceleration noise on theta'' ((rad/s^2)^2 s): the rigid model's error.
    """

    def __init__(self, nominal: NominalModel, shaping: ShapingFilter | None, accel_intensity: float) -> None:
        n = nominal.n
        self.nominal = nominal
        self.n = n
        self.shaping = shaping
        self.dim = 4 * n if shaping is not None else 2 * n
        if shaping is not None:
            if shaping.n != n:
                raise ValueError(f"shaping filter has {shaping.n} joints, the model {n}")
            self._La, self._Lb, self._B = shaping.Lambda_a, shaping.Lambda_b, shaping.B
            # the diagonals, for the per-sample derivative (elementwise is cheaper than matmul)
            self._la, self._lb, self._b = np.diag(self._La).copy(), np.diag(self._Lb).copy(), np.diag(self._B).copy()
            self.noise_input = np.zeros((self.dim, 2 * n))
            self.noise_input[n:2 * n, :n] = np.eye(n)
            self.noise_input[3 * n:, n:] = np.eye(n)
            self.noise_intensity = np.diag(np.r_[np.full(n, accel_intensity), shaping.q])
        else:
            self.noise_input = np.zeros((self.dim, n))
            self.noise_input[n:, :] = np.eye(n)
            self.noise_intensity = np.eye(n) * accel_intensity
        self._linear = self.jacobian_linear_part()

    def jacobian_linear_part(self) -> np.ndarray:
        """The Jacobian without the rigid model's block (constant), shape (dim, dim)."""
        n = self.n
        A = np.zeros((self.dim, self.dim))
        A[:n, n:2 * n] = np.eye(n)
        if self.shaping is not None:
            A[n:2 * n, 2 * n:3 * n] = np.eye(n)
            A[2 * n:3 * n, 3 * n:] = np.eye(n)
            A[3 * n:, 2 * n:3 * n] = -self._Lb
            A[3 * n:, 3 * n:] = -self._La
        return A

    def derivative(self, x: np.ndarray, u: RigidInput) -> np.ndarray:
        n = self.n
        accel = u.accel
        if accel is None:
            accel = self.nominal.rigid_acceleration(x[:n], x[n:2 * n], u.tau_s0)
        f = self._linear @ x           # the state-linear part: kinematics, xi in theta'', the filter
        f[n:2 * n] += accel
        if self.shaping is not None:
            f[3 * n:] += self._b * u.tau_f
        return f

    def jacobian(self, x: np.ndarray, u: RigidInput) -> np.ndarray:
        n = self.n
        A = self._linear.copy()
        A[n:2 * n, :2 * n] = self.nominal.rigid_acceleration_jacobian(x[:n], x[n:2 * n], u.tau_s0)
        return A


@dataclass
class ElasticInput:
    """Input of :class:`ElasticProcess` over one sample.

    Attributes
    ----------
    tau : ndarray, shape (n,)
        Motor torque (N m).
    link_accel : ndarray or None, shape (n,)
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
    nominal : NominalModel
    accel_intensity, motor_intensity : float
        Intensities of white acceleration noise on theta'' and on phi'' ((rad/s^2)^2 s).
    """

    def __init__(self, nominal: NominalModel, accel_intensity: float, motor_intensity: float) -> None:
        n = nominal.n
        self.nominal = nominal
        self.n = n
        self.dim = 4 * n
        self.noise_input = np.zeros((4 * n, 2 * n))
        self.noise_input[n:2 * n, :n] = np.eye(n)
        self.noise_input[3 * n:, n:] = np.eye(n)
        self.noise_intensity = np.diag(np.r_[np.full(n, accel_intensity), np.full(n, motor_intensity)])
        self._K, self._Jm_inv, self._Bm = nominal.K, 1.0 / nominal.J_m, nominal.B_m
        # The state-linear part of f: kinematics and the motor rows (the link rows are nonlinear).
        L = np.zeros((4 * n, 4 * n))
        L[:n, n:2 * n] = np.eye(n)
        L[2 * n:3 * n, 3 * n:] = np.eye(n)
        L[3 * n:, :n] = np.diag(self._Jm_inv * self._K)
        L[3 * n:, 2 * n:3 * n] = -np.diag(self._Jm_inv * self._K)
        L[3 * n:, 3 * n:] = -np.diag(self._Jm_inv * self._Bm)
        self._linear = L

    def derivative(self, x: np.ndarray, u: ElasticInput) -> np.ndarray:
        n = self.n
        f = self._linear @ x
        if u.link_accel is not None:
            f[n:2 * n] = u.link_accel
        else:
            f[n:2 * n] = self.nominal.link_acceleration(x[:n], x[n:2 * n], self._K * (x[2 * n:3 * n] - x[:n]))
        f[3 * n:] += self._Jm_inv * u.tau
        return f

    def jacobian(self, x: np.ndarray, u: ElasticInput) -> np.ndarray:
        n = self.n
        theta, theta_dot, phi = x[:n], x[n:2 * n], x[2 * n:3 * n]
        A = self._linear.copy()
        # Link rows: d/d(theta, theta') of J_l^-1 (psi - n) at fixed psi by central differences, plus
        # the spring's own dependence on theta and phi: d psi/d theta = -K, d psi/d phi = +K.
        psi = self._K * (phi - theta)
        A[n:2 * n, :2 * n] = self.nominal.link_acceleration_jacobian(theta, theta_dot, psi)
        JK = np.linalg.solve(self.nominal.link_inertia(theta), np.diag(self._K))
        A[n:2 * n, :n] -= JK
        A[n:2 * n, 2 * n:3 * n] = JK
        return A
