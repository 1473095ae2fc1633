"""Controllers built on Spong's slow control: ``rigid`` (tau_s0 alone) and ``slow`` (tau_s0 + E tau_s1).

Both estimate (theta, theta') from the measured link angle with a Kalman filter on the nominal
rigid model (the same EKF class and process model as the stochastic controller, without the
shaping filter), or use measured link rates when the scenario provides ``theta_dot``.
:class:`SlowController` is also the base of the composite and the stochastic controller, which add a
fast control and replace the estimator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..estimation.ekf import ContinuousDiscreteEKF
from ..estimation.process import RigidInput, RigidShapingProcess
from .base import Context, Controller, register
from .slow_law import SlowLaw, check_hurwitz, per_joint

__all__ = ["SlowParams", "SlowController", "RigidController", "measurement_covariance"]

#: Measurement noise floor (rad) used when a channel is declared noise-free, to keep S invertible.
NOISE_FLOOR = 1e-7


@dataclass(frozen=True)
class SlowParams:
    """Parameters of the slow control and its state estimator.

    Attributes
    ----------
    lp, lv : float or tuple of float
        Gains L_p (1/s^2) and L_v (1/s) of ``e'' + L_v e' + L_p e = 0``, per joint or for all joints;
        each ``s^2 + lv s + lp`` must be Hurwitz (lp > 0, lv > 0).
    accel_noise : float
        Intensity of the white acceleration noise on theta'' in the estimator ((rad/s^2)^2 s): how
        much the estimator distrusts the rigid model.
    jacobian_period : int
        Control periods between relinearisations of the estimator.
    stock_update : bool
        Use filterpy's generic EKF update instead of the specialised linear one (same numbers, slower).
    """

    lp: float | tuple[float, ...] = 16.0
    lv: float | tuple[float, ...] = 8.0
    accel_noise: float = 1e-3
    jacobian_period: int = 50
    stock_update: bool = False

    def __post_init__(self) -> None:
        lp = self.lp if isinstance(self.lp, tuple) else (self.lp,)
        lv = self.lv if isinstance(self.lv, tuple) else (self.lv,)
        if isinstance(self.lp, tuple) and isinstance(self.lv, tuple) and len(lp) != len(lv):
            raise ParameterError(f"lp has {len(lp)} values and lv {len(lv)}")
        check_hurwitz(*np.broadcast_arrays(np.asarray(lp, float), np.asarray(lv, float)), where="lp, lv")
        if not (math.isfinite(self.accel_noise) and self.accel_noise > 0):
            raise ParameterError(f"accel_noise = {self.accel_noise!r}: the covariance must be > 0")
        if self.jacobian_period < 1:
            raise ParameterError(f"jacobian_period = {self.jacobian_period!r}: must be >= 1")


def measurement_covariance(context: Context, channel: str) -> np.ndarray:
    """R for the entries of ``channel``: the declared noise variance (floored), shape (n, n)."""
    std = max(context.layout.std(channel), NOISE_FLOOR)
    return np.eye(context.n_joints) * std**2


@register("slow")
class SlowController(Controller):
    """Spong's slow control tau_s = tau_s0 + E tau_s1 ((17) + (21)) on estimated (theta, theta')."""

    Params = SlowParams
    requires = ("theta",)
    #: Add the corrective term E tau_s1.
    corrective = True

    def reset(self, context: Context) -> None:
        self.check_channels(context.layout)
        p, n = self.params, context.n_joints
        self.n = n
        self.nominal = context.nominal
        self.law = SlowLaw(context.nominal, per_joint(p.lp, n, "lp"), per_joint(p.lv, n, "lv"),
                           corrective=self.corrective)
        self._theta = context.layout.slice("theta")
        self._zeros = np.zeros(n)
        self._init_estimator(context)
        self._init_telemetry()

    # -- estimator (overridden by the composite and stochastic controllers) -------------------

    def _init_estimator(self, context: Context) -> None:
        n, p = self.n, self.params
        self._rate = context.layout.slice("theta_dot") if context.layout.has("theta_dot") else None
        if self._rate is not None:
            self.ekf = None
            return
        process = RigidShapingProcess(context.nominal, None, p.accel_noise)
        H = np.hstack([np.eye(n), np.zeros((n, n))])
        x0 = np.r_[context.ref0[0], np.zeros(n)]
        P0 = np.diag(np.r_[np.full(n, 1e-6), np.full(n, 1e-4)])
        self.ekf = ContinuousDiscreteEKF(process, H, measurement_covariance(context, "theta"), context.dt,
                                         x0, P0, p.jacobian_period, p.stock_update)
        self._input = RigidInput(self._zeros, self._zeros)

    def _correct(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """State estimate (theta, theta') after the measurement ``y``."""
        if self.ekf is None:
            return y[self._theta], y[self._rate]
        self._innovation = self.ekf.correct(y[self._theta])
        x = self.ekf.state
        return x[:self.n], x[self.n:2 * self.n]

    def _fast(self, tau_s: np.ndarray) -> np.ndarray:
        """Fast control tau_f (zero for the slow controllers)."""
        return self._zeros

    def _propagate(self, tau: np.ndarray, tau_f: np.ndarray) -> None:
        """Advance the estimator over the coming period, given this period's torques."""
        if self.ekf is not None:
            u = self._input
            u.tau_s0, u.tau_f, u.accel = self.law.terms.tau_s0, tau_f, self.law.terms.v
            self.ekf.propagate(u)

    # -- telemetry -----------------------------------------------------------------------------

    def _init_telemetry(self) -> None:
        n = self.n
        dim = self.ekf.dim_x if self.ekf is not None else 0
        nz = self.ekf.dim_z if self.ekf is not None else 0
        # Signals in the order _signals() returns them: one concatenation per step fills the buffer.
        self.declare_telemetry(theta_hat=n, theta_dot_hat=n, **self._fast_telemetry(), tau_s0=n,
                               eps_tau_s1=n, tau_f=n, P_diag=dim, innovation=nz)
        self._innovation = np.zeros(nz)

    def _fast_telemetry(self) -> dict[str, int]:
        """Widths of the fast-variable estimates in the telemetry (none for the slow controllers)."""
        return {}

    def _fast_signals(self) -> tuple[np.ndarray, ...]:
        return ()

    def _record(self, theta: np.ndarray, theta_dot: np.ndarray, tau_f: np.ndarray) -> None:
        terms = self.law.terms
        parts = (theta, theta_dot, *self._fast_signals(), terms.tau_s0, terms.eps_tau_s1, tau_f)
        if self.ekf is not None:
            parts += (self.ekf.P.diagonal(), self._innovation)
        np.concatenate(parts, out=self.telemetry)

    # -- the control law -----------------------------------------------------------------------

    def step(self, t: float, y: np.ndarray, ref: np.ndarray) -> np.ndarray:
        theta, theta_dot = self._correct(y)
        tau_s = self.law(theta, theta_dot, ref)
        tau_f = self._fast(tau_s)
        tau = tau_s + tau_f
        self._propagate(tau, tau_f)
        self._record(theta, theta_dot, tau_f)
        return tau


@register("rigid")
class RigidController(SlowController):
    """Computed torque on the rigid model, elasticity ignored: tau = tau_s0 of (17).

    The motor inertia and damping are lumped into the link's: ``(J_l + J_m) v + n + B_m theta'``.
    """

    corrective = False
