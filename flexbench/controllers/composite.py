"""``composite``: slow control plus a fast control on the estimated fast variables (after Al-Ashoor et al.).

Formulation implemented (the original paper was not at hand; see docs/controllers.md):

* slow control tau_s = tau_s0 + E tau_s1, shared with ``slow``;
* the fast variable is the elastic torque's deviation from the slow manifold,
  ``psi_f = psi - psi_s0`` (with (21) the first-order manifold correction psi_s1 vanishes), and its
  rate ``psi_f' = psi' - psi_s0'``;
* psi and psi' are estimated by an EKF on the *nominal elastic* model (Spong's reduced model with
  the assumed eps), state ``[theta, theta', phi, phi']``, from the measured channels (parameter
  ``measure``, default the link angle only, as the stochastic controller);
* the fast control ``tau_f = -K_f [xi; xi']`` with ``xi = J_l^-1 psi_f`` (J_l at the start pose) and
  K_f from the same LQR weights as the stochastic controller, on the nominal fast subsystem (11).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..estimation.ekf import ContinuousDiscreteEKF
from ..estimation.process import ElasticProcess
from .base import Context, register
from .fast_law import fast_gain
from .slow import SlowController, measurement_covariance
from .stochastic import FastLoopParams

__all__ = ["CompositeParams", "CompositeController"]

_MEASURE = {"theta": ("theta",), "phi": ("phi",), "theta+phi": ("theta", "phi")}


@dataclass(frozen=True)
class CompositeParams(FastLoopParams):
    """Parameters of the composite controller.

    Attributes
    ----------
    measure : str
        Channels the observer uses: ``"theta"`` (default, same information as the stochastic
        controller), ``"phi"`` or ``"theta+phi"``.
    accel_noise, motor_noise : float
        Intensities of white acceleration noise on theta'' and phi'' in the observer ((rad/s^2)^2 s).
    """

    measure: str = "theta"
    accel_noise: float = 1e-6
    motor_noise: float = 1e-6

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.measure not in _MEASURE:
            raise ParameterError(f"measure = {self.measure!r}: allowed: {', '.join(_MEASURE)}")
        if not self.motor_noise > 0:
            raise ParameterError(f"motor_noise = {self.motor_noise!r}: the covariance must be > 0")


@register("composite")
class CompositeController(SlowController):
    """Composite control: slow control + LQR fast control on psi_f estimated with a nominal elastic EKF."""

    Params = CompositeParams

    @property
    def requires(self) -> tuple[str, ...]:  # type: ignore[override]
        return _MEASURE[self.params.measure]

    def _init_estimator(self, context: Context) -> None:
        n, p, nom = self.n, self.params, context.nominal
        channels = _MEASURE[p.measure]
        self._channels = [context.layout.slice(c) for c in channels]
        process = ElasticProcess(nom, p.accel_noise, p.motor_noise)
        rows = {"theta": np.hstack([np.eye(n), np.zeros((n, 3 * n))]),
                "phi": np.hstack([np.zeros((n, 2 * n)), np.eye(n), np.zeros((n, n))])}
        H = np.vstack([rows[c] for c in channels])
        R = np.zeros((len(channels) * n, len(channels) * n))
        for i, c in enumerate(channels):
            R[i * n:(i + 1) * n, i * n:(i + 1) * n] = measurement_covariance(context, c)
        theta0 = context.ref0[0]
        x0 = np.r_[theta0, np.zeros(n), nom.rest_state(theta0), np.zeros(n)]
        P0 = np.diag(np.r_[np.full(n, 1e-6), np.full(n, 1e-4), np.full(n, 1e-6), np.full(n, 1e-4)])
        self.ekf = ContinuousDiscreteEKF(process, H, R, context.dt, x0, P0, p.jacobian_period, p.stock_update)
        self._y = np.zeros(H.shape[0])
        self._K = nom.K
        self._lim = nom.torque_limit
        A_b, A_a, B = nom.fast_subsystem(theta0)
        self.K_f = fast_gain(A_b, A_a, B, p.weights)
        self._J_l0_inv = np.linalg.inv(nom.link_inertia(theta0))
        self._xi = np.zeros(2 * n)

    def _correct(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n, z = self.n, self._y
        for i, sl in enumerate(self._channels):
            z[i * n:(i + 1) * n] = y[sl]
        self._innovation = self.ekf.correct(z)
        x = self.ekf.state
        return x[:n], x[n:2 * n]

    def _fast(self, tau_s: np.ndarray) -> np.ndarray:
        n, x, terms = self.n, self.ekf.state, self.law.terms
        psi_f = self._K * (x[2 * n:3 * n] - x[:n]) - terms.psi_s0            # psi - psi_s0
        psi_f_dot = self._K * (x[3 * n:] - x[n:2 * n]) - terms.psi_s0_dot    # psi' - psi_s0'
        xi = self._xi
        xi[:n] = self._J_l0_inv @ psi_f
        xi[n:] = self._J_l0_inv @ psi_f_dot
        return -(self.K_f @ xi)

    def _propagate(self, tau: np.ndarray, tau_f: np.ndarray) -> None:
        # The observer's model is driven by the whole motor torque (as far as the controller knows
        # it: the command clipped to the nominal torque limit).
        self.ekf.propagate(np.clip(tau, -self._lim, self._lim))

    def _init_telemetry(self) -> None:
        n = self.n
        nz = self.ekf.dim_z
        self.tm = self.declare_telemetry(theta_hat=n, theta_dot_hat=n, xi_hat=n, xi_dot_hat=n, tau_s0=n,
                                         eps_tau_s1=n, tau_f=n, P_diag=4 * n, innovation=nz)
        self._innovation = np.zeros(nz)

    def _record(self, theta: np.ndarray, theta_dot: np.ndarray, tau_f: np.ndarray) -> None:
        super()._record(theta, theta_dot, tau_f)
        self.tm.xi_hat[:] = self._xi[:self.n]
        self.tm.xi_dot_hat[:] = self._xi[self.n:]
