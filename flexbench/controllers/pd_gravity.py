"""``pd-gravity``: motor-side PD with gravity compensation, the classic robust regulator for elastic joints.

    tau = G(theta_d) + K_p (phi_d - phi) - K_d phi',      phi_d = theta_d + K^-1 G(theta_d)

(Tomei 1991): with the motor angle fed back (collocated) and the gravity of the *desired* pose fed
forward, the equilibrium theta = theta_d is globally asymptotically stable when K_p and K dominate the
gravity gradient, whatever the joint stiffness, so it needs no elastic model beyond K. It regulates
to the moving set point theta_d(t) and does not feed the path's acceleration forward, so it lags
during the motion. phi' is measured (``phi_dot``) or estimated by a dirty derivative of phi.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..estimation.derivative import DirtyDerivative
from .base import Context, Controller, register
from .slow_law import per_joint

__all__ = ["PDGravityParams", "PDGravityController"]


@dataclass(frozen=True)
class PDGravityParams:
    """Gains of the motor-side PD.

    Attributes
    ----------
    kp : float or tuple of float
        Motor position gain K_p (N m/rad), > 0.
    kd : float or tuple of float
        Motor rate gain K_d (N m s/rad), > 0.
    velocity_cutoff_hz : float
        Bandwidth of the dirty derivative of phi when phi_dot is not measured (Hz).
    """

    kp: float | tuple[float, ...] = 100.0
    kd: float | tuple[float, ...] = 40.0
    velocity_cutoff_hz: float = 50.0

    def __post_init__(self) -> None:
        for name in ("kp", "kd"):
            v = getattr(self, name)
            for x in (v if isinstance(v, tuple) else (v,)):
                if not (math.isfinite(x) and x > 0):
                    raise ParameterError(f"{name} = {v!r}: must be > 0")
        if not self.velocity_cutoff_hz > 0:
            raise ParameterError(f"velocity_cutoff_hz = {self.velocity_cutoff_hz!r}: must be > 0")


@register("pd-gravity")
class PDGravityController(Controller):
    """Motor-side PD plus gravity compensation at the desired pose."""

    Params = PDGravityParams
    requires = ("phi",)

    def reset(self, context: Context) -> None:
        self.check_channels(context.layout)
        n, p = context.n_joints, self.params
        self.nominal = context.nominal
        self.kp = per_joint(p.kp, n, "kp")
        self.kd = per_joint(p.kd, n, "kd")
        self._phi = context.layout.slice("phi")
        self._rate = context.layout.slice("phi_dot") if context.layout.has("phi_dot") else None
        self._diff = DirtyDerivative(n, context.dt, p.velocity_cutoff_hz)
        self._diff.reset(context.nominal.rest_state(context.ref0[0]))
        self._K_inv = 1.0 / context.nominal.K
        self.tm = self.declare_telemetry(phi_d=n, phi_dot_hat=n, gravity=n)

    def step(self, t: float, y: np.ndarray, ref: np.ndarray) -> np.ndarray:
        phi = y[self._phi]
        phi_dot = y[self._rate] if self._rate is not None else self._diff(phi)
        g = self.nominal.gravity(ref[0])
        phi_d = ref[0] + self._K_inv * g
        tm = self.tm
        tm.phi_d[:] = phi_d
        tm.phi_dot_hat[:] = phi_dot
        tm.gravity[:] = g
        return g + self.kp * (phi_d - phi) - self.kd * phi_dot
