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
from ..estimation.process import ElasticInput, ElasticProcess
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
        # One channel: pass its slice of y straight on; several: gather them in order.
        entries = np.arange(context.layout.size)
        self._z_index = (self._channels[0] if len(channels) == 1
                         else np.concatenate([entries[sl] for sl in self._channels]))
        self._input = ElasticInput(np.zeros(n))
        self._lim = nom.torque_limit
        A_b, A_a, B = nom.fast_subsystem(theta0)
        self.K_f = fast_gain(A_b, A_a, B, p.weights)
        J_l0 = nom.link_inertia(theta0)
        # [psi; psi'] = K_x x with psi = K (phi - theta); xi = J_l0^-1 [psi - psi_s0; psi' - psi_s0'].
        K = np.diag(nom.K)
        K_x = np.block([[-K, np.zeros((n, n)), K, np.zeros((n, n))], [np.zeros((n, n)), -K, np.zeros((n, n)), K]])
        J_inv = np.kron(np.eye(2), np.linalg.inv(J_l0))
        self._G_x, self._G_s, self._J_l0 = J_inv @ K_x, J_inv, J_l0
        self._xi = np.zeros(2 * n)

    def _correct(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self._innovation = self.ekf.correct(y[self._z_index])
        x = self.ekf.state
        return x[:self.n], x[self.n:2 * self.n]

    def _fast(self, tau_s: np.ndarray) -> np.ndarray:
        terms = self.law.terms
        # xi = J_l0^-1 psi_f with psi_f = psi - psi_s0, and its rate from psi' - psi_s0'.
        self._xi = xi = self._G_x @ self.ekf.state - self._G_s @ np.concatenate((terms.psi_s0, self.law.psi_s0_dot()))
        return -(self.K_f @ xi)

    def _propagate(self, tau: np.ndarray, tau_f: np.ndarray) -> None:
        # The observer's model is driven by the whole motor torque (as far as the controller knows
        # it: the command clipped to the nominal torque limit). The link acceleration at the
        # estimate is J_l^-1 (psi - n) = v + J_l^-1 psi_f, with J_l and v from the slow law's own
        # evaluation at the same estimate (psi_s0 = J_l v + n), so no model call is needed here.
        u = self._input
        u.tau = np.minimum(np.maximum(tau, -self._lim), self._lim)   # np.clip is slow on tiny arrays
        psi_f = self._J_l0 @ self._xi[:self.n]
        u.link_accel = self.law.terms.v + self.nominal.solve(self.law.J_l, psi_f)
        self.ekf.propagate(u)

    def _fast_telemetry(self) -> dict[str, int]:
        return {"xi_hat": self.n, "xi_dot_hat": self.n}

    def _fast_signals(self) -> tuple[np.ndarray, ...]:
        return (self._xi,)
