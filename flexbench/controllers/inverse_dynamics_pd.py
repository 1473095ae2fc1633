"""``inverse-dynamics-pd``: a motor PD around the exact inverse dynamics of the path on Spong's reduced
elastic model (De Luca's lecture notes on elastic-joint robots; De Luca & Book, Springer Handbook of
Robotics, ch. 13, "Inverse dynamics").

For a path theta_d(t) of class C^4 the reduced model

    J_l(theta) theta'' + n(theta, theta') = K (phi - theta),      J_m phi'' + B_m phi' + K (phi - theta) = tau

is followed exactly by the motor path and torque

    phi_d = theta_d + K^-1 psi_d,          psi_d = J_l(theta_d) theta_d'' + n(theta_d, theta_d')
    tau_ff = J_m phi_d'' + B_m phi_d' + K (phi_d - theta_d),

and the law is ``tau = tau_ff + K_P (phi_d - phi) + K_D (phi_d' - phi')`` (motor signals only). This is
Spong's slow control evaluated on the path: at theta = theta_d, theta' = theta_d' the error e is zero,
v = theta_d'', psi_s0 = psi_d and tau_s0 + E tau_s1 = tau_ff exactly (slow_law.py), so the shared
:class:`~flexbench.controllers.slow_law.SlowLaw` computes tau_ff, psi_d and psi_d' (its gains never
act). Its central differences make psi_d', psi_d'' accurate to O(h^2), h = 0.2 ms.

The plant holds each torque over the control period that starts at the instant (zero-order hold),
which delays the applied torque by half a period on average; the feed-forward is therefore evaluated
on the path advanced by ``lead`` control periods (0.5 by default: a 5th-order Taylor step of the
reference, its 5th derivative the backward difference of the snap over the last period), while the
PD compares the motor with phi_d at the measurement instant.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..nominal import NominalBatch
from ..reference import N_DERIV
from .base import BatchController, Context, register, tunable
from .motor_pd import MotorPD, MotorPDParams
from .slow_law import SlowLaw

__all__ = ["InverseDynamicsPDParams", "InverseDynamicsPDController", "taylor_shift"]


def taylor_shift(delta: float) -> np.ndarray:
    """The (5, 6) matrix S with ``S @ [ref(t); theta_d^(5)(t)] = ref(t + delta)`` to 5th order.

    ``ref`` holds theta_d and its first four derivatives (rows), extended by the 5th derivative;
    row j of the result is ``sum_{i >= j} ref_i delta^(i-j) / (i-j)!``.
    """
    S = np.zeros((N_DERIV, N_DERIV + 1))
    for j in range(N_DERIV):
        for i in range(j, N_DERIV + 1):
            S[j, i] = delta ** (i - j) / math.factorial(i - j)
    return S


@dataclass(frozen=True)
class InverseDynamicsPDParams(MotorPDParams):
    """Gains of the motor PD (``kp``, ``kd``, ``velocity_cutoff_hz`` as in
    :class:`~flexbench.controllers.motor_pd.MotorPDParams`) and the feed-forward lead.

    Attributes
    ----------
    kd : float or tuple of float
        Motor rate gain K_D (N m s/rad), > 0; default 80 (twice the regulators': the feed-forward
        carries the motion, the PD only has to damp what the model misses; docs/controllers/
        inverse-dynamics-pd.md).
    lead : float
        How far ahead of the measurement instant the feed-forward is evaluated, in control periods,
        >= 0: 0.5 compensates the zero-order hold; 1.5 also one period of computation delay.
    """

    kd: float | tuple[float, ...] = tunable(80.0, 0.1, 1e3, log=True)
    lead: float = tunable(0.5, 0.0, 2.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.lead) and self.lead >= 0):
            raise ParameterError(f"lead = {self.lead!r}: must be a finite number >= 0 (control periods)")


@register("inverse-dynamics-pd")
class InverseDynamicsPDController(BatchController):
    """Motor PD around the exact elastic inverse dynamics of the path (reduced model)."""

    Params = InverseDynamicsPDParams
    requires = ("phi",)

    def reset_batch(self, contexts: Sequence[Context]) -> None:
        c0 = self.begin_batch(contexts)
        n, p = c0.n_joints, self.params
        self.nominal = nom = NominalBatch([c.nominal for c in contexts])
        self.pd = MotorPD(p, contexts, nom)
        delta = p.lead * c0.dt
        # ref(t + delta) = S [ref(t); theta_d^(5)] with theta_d^(5) = (snap(t) - snap(t - dt)) / dt:
        # one product with the previous snap as a 6th row, S folded accordingly
        S = taylor_shift(delta)
        S[:, N_DERIV - 1] += S[:, N_DERIV] / c0.dt
        S[:, N_DERIV] /= -c0.dt
        # On the path e = 0, so the slow law's gains never act: any Hurwitz pair will do. The law
        # takes the shifted path from the extended rows (one product for its points and the shift).
        self.law = SlowLaw(nom, np.ones(n), np.ones(n), corrective=True, path=S)
        self._ref_ext = np.zeros((len(contexts), N_DERIV + 1, n))
        self._ref_ext[:, N_DERIV] = np.stack([c.ref0[N_DERIV - 1] for c in contexts])
        # phi_d and phi_d' at t from the evaluation at t + delta: a Taylor step back of E psi,
        #   E psi(t) = E (psi - delta psi' + delta^2/2 psi''),   E psi'(t) = E (psi' - delta psi''),
        # with psi'' from the corrective term E tau_s1 = E (B_m psi' + J_m psi'') of (21): linear in
        # psi_s0, psi_s0' and E tau_s1 with per-joint coefficients (B, n), so linear in psi_s0 at the
        # slow law's three points: phi_d - theta_d and phi_d' - theta_d' are weights (B, 2, 3, n) on them
        eps, r_m = nom.eps, nom.B_m / nom.J_m
        w = self.law.point_weights()
        psi, rate, tau1 = (w[k] for k in ("psi_s0", "psi_s0_dot", "eps_tau_s1"))
        phi_psi, phi_rate, phi_tau1 = eps, -delta * eps * (1.0 + 0.5 * delta * r_m), 0.5 * delta**2 / nom.J_m
        rate_rate, rate_tau1 = eps * (1.0 + delta * r_m), -delta / nom.J_m
        W = np.stack([phi_psi[:, None] * psi + phi_rate[:, None] * rate + phi_tau1[:, None] * tau1,
                      rate_rate[:, None] * rate + rate_tau1[:, None] * tau1], axis=1)
        self._W_phi = np.ascontiguousarray(W.transpose(0, 3, 1, 2))     # (B, n, 2, 3): a product per joint
        self.declare_telemetry(phi_d=n, phi_d_dot=n, phi_dot_hat=n, tau_ff=n)

    def feedforward(self, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """tau_ff (N m), phi_d (rad) and phi_d' (rad/s) of the path, each (B, n).

        tau_ff is evaluated on the path advanced by ``lead`` control periods, phi_d and phi_d' at the
        instant of ``ref`` (B, 5, n), brought back from the advanced evaluation by a Taylor step of
        E psi (exact to O(delta^3) and O(delta^2), delta = lead * dt). Call once per control
        instant (the snap's rate is differenced between calls).
        """
        law = self.law
        ext = self._ref_ext
        ext[:, :N_DERIV] = ref
        tau_ff = law.on_path(ext)
        ext[:, N_DERIV] = ref[:, N_DERIV - 1]           # the previous snap, for the next instant
        terms = np.matmul(self._W_phi, law.points.transpose(0, 2, 1)[..., None])     # (B, n, 2, 1)
        phi = ref[:, :2] + terms[..., 0].transpose(0, 2, 1)                       # (B, 2, n)
        return tau_ff, phi[:, 0], phi[:, 1]

    def step_batch(self, t: float, y: np.ndarray, ref: np.ndarray) -> np.ndarray:
        phi, phi_dot = self.pd.measure(y)
        tau_ff, phi_d, phi_d_dot = self.feedforward(ref)
        np.concatenate((phi_d, phi_d_dot, phi_dot, tau_ff), axis=1, out=self.telemetry_batch)
        return self.pd.track(tau_ff, phi_d, phi_d_dot, phi, phi_dot)
