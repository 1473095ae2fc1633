"""``stochastic``: the paper's scheme (Sections III-IV), slow control + EKF + LQG fast control.

The fast dynamics are modelled by the shaping filter (23) — coupled (full matrices, the elastic
modes of the arm) or per joint (the paper's diagonal form): parameter ``shaping_form`` — and the
augmented state ``x = [theta, theta', xi, xi']`` of (24) is estimated by an EKF from
``y = theta + v`` (25) alone. The fast control is ``tau_f = -K_f [xi_hat; xi_hat']`` with K_f from the
algebraic Riccati equation of the (xi, xi') subsystem (python-control ``lqr``), and the total law is
(26): ``tau = tau_s0 + E tau_s1 + tau_f``.

The shaping-filter parameters come, as in the paper, from an identification experiment on the real
arm (``shaping = "identify"``, the default: the harness runs the hammer test on the plant and hands the
controller the result), from an identification file (``shaping = "path/to/identify.json"``), or from
the nominal model's fast subsystem (``shaping = "nominal"``, an ablation: no experiment, assumed eps).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..errors import IdentificationError, ParameterError
from ..estimation.ekf import BatchEKF
from ..estimation.process import RigidInput, RigidShapingProcess
from ..estimation.shaping import CoupledShapingFilter, ShapingFilter, modal_damping
from .base import Context, register, tunable, tunable_if_given
from .fast_law import FastWeights, ModalDamping, fast_gain
from .slow import SlowController, SlowParams, measurement_covariance

__all__ = ["StochasticParams", "StochasticController", "FastLoopParams", "SHAPING_FORMS"]

#: The forms of the shaping filter (23) the controller can use.
SHAPING_FORMS = ("coupled", "per-joint")


@dataclass(frozen=True)
class FastLoopParams(SlowParams):
    """Slow-control parameters plus the fast loop's LQR weights (see :class:`FastWeights`).

    Attributes
    ----------
    q_xi : float or tuple of float
        LQR weight of the fast variable xi (1/(rad/s^2)^2), >= 0; 0: the fast control only adds damping.
    q_xi_dot : float or tuple of float
        LQR weight of its rate xi' (1/(rad/s^3)^2), >= 0: the damping the fast control adds.
    r : float or tuple of float
        LQR weight of the fast torque tau_f (1/(N m)^2), > 0 (only the ratios to q_xi, q_xi_dot matter).
    """

    q_xi: float | tuple[float, ...] = tunable(0.0, 0.0, 10.0)
    q_xi_dot: float | tuple[float, ...] = tunable(0.1, 1e-6, 10.0, log=True)
    r: float | tuple[float, ...] = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        FastWeights(self.q_xi, self.q_xi_dot, self.r)

    @property
    def weights(self) -> FastWeights:
        return FastWeights(self.q_xi, self.q_xi_dot, self.r)


@dataclass(frozen=True)
class StochasticParams(FastLoopParams):
    """Parameters of the stochastic controller.

    Attributes
    ----------
    shaping : str
        ``"identify"`` (hammer test on the plant), ``"nominal"`` (the nominal fast subsystem) or the
        path of an identification JSON file.
    shaping_form : str
        ``"per-joint"`` (default): the paper's diagonal filters, one oscillator per joint;
        ``"coupled"``: full matrices Lambda_a, Lambda_b, B, Q, the form that models the elastic modes
        of an n-link arm, each of which moves every joint. For one joint both are the same model.
    q : float or None
        Intensity of the shaping filter's white noise w in the EKF (rad^2/s^7); ``None`` takes the
        identified q (for ``shaping = "nominal"`` it must be given). Given, it replaces each q_i
        (per-joint) or Q by ``q I`` (coupled).
    q_scale : float
        Factor on q (or Q). The identified q scales with the square of the hammer impulse, so
        ``q_scale = 100`` is what a ten times harder blow would have given (a sensitivity study).
    accel_noise : float
        Intensity of the white noise on theta'' besides xi ((rad/s^2)^2 s): the slow model's error.
    shaping_damping : float
        With ``shaping = "nominal"``: a damping ratio (0 to 1) assumed in every elastic mode of the
        nominal fast subsystem besides the model's own (Lambda_a + 2 zeta Phi diag(omega) Phi^-1 on
        the modes omega, Phi of Lambda_b, :func:`~flexbench.estimation.shaping.modal_damping`). A
        model without rotor damping has Lambda_a = 0: its undamped filter is not stable (the
        EKF's stationary covariance and the separation design need a stable one); this is the
        assumption that makes it so. 0: the model's damping alone.
    fast_damping : float or None
        When given, the fast loop's LQR weights follow the damping rule per *mode* of the
        controller's own shaping filter: every mode gets this damping ratio
        (:class:`~flexbench.controllers.fast_law.ModalDamping`, q_xi = 0, torque weight ``r``); it
        replaces q_xi and q_xi_dot, which must then stay at their defaults.
    """

    shaping: str = "identify"
    shaping_form: str = "per-joint"
    q: float | None = None
    q_scale: float = tunable(1.0, 1e-3, 1e4, log=True)
    accel_noise: float = tunable(1e-6, 1e-10, 1e-1, log=True)
    shaping_damping: float = 0.0
    # Given, a damping ratio: searched in 0.05-2 (an overdamped fast loop is allowed) in place of the
    # two weights it replaces.
    fast_damping: float | None = tunable_if_given(0.05, 2.0, replaces=("q_xi", "q_xi_dot"), log=True)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.q is not None and not (math.isfinite(self.q) and self.q > 0):
            raise ParameterError(f"q = {self.q!r}: the covariance must be > 0")
        if not (math.isfinite(self.q_scale) and self.q_scale > 0):
            raise ParameterError(f"q_scale = {self.q_scale!r}: must be > 0")
        if self.shaping == "nominal" and self.q is None:
            raise ParameterError("shaping = 'nominal' needs q (the noise intensity has no nominal value)")
        if not (math.isfinite(self.shaping_damping) and 0.0 <= self.shaping_damping < 1.0):
            raise ParameterError(f"shaping_damping = {self.shaping_damping!r}: must be >= 0 and < 1")
        if self.shaping_damping and self.shaping != "nominal":
            raise ParameterError("shaping_damping is an assumption on the nominal model's modes: it needs "
                                 "shaping = 'nominal' (an identified filter has its own damping)")
        if self.shaping_form not in SHAPING_FORMS:
            raise ParameterError(f"shaping_form = {self.shaping_form!r}: allowed: {', '.join(SHAPING_FORMS)}")
        if self.fast_damping is not None:
            defaults = FastLoopParams.__dataclass_fields__
            if (self.q_xi, self.q_xi_dot) != (defaults["q_xi"].default, defaults["q_xi_dot"].default):
                raise ParameterError("fast_damping sets the fast loop's weights per mode; it replaces q_xi and "
                                     "q_xi_dot (give one or the other)")
            ModalDamping(self.fast_damping, self.r)

    @property
    def weights(self) -> FastWeights | ModalDamping:
        """The fast loop's LQR weights: per joint, or per mode when ``fast_damping`` is given."""
        if self.fast_damping is not None:
            return ModalDamping(self.fast_damping, self.r)
        return FastWeights(self.q_xi, self.q_xi_dot, self.r)


@register("stochastic")
class StochasticController(SlowController):
    """Lee & Nam's stochastic-model-based controller: slow control + EKF on (24) + LQG fast control (26)."""

    Params = StochasticParams

    def uses_identification(self) -> bool:
        return self.params.shaping == "identify"

    def check_inputs(self) -> None:
        if self.params.shaping not in ("identify", "nominal"):
            sf = ShapingFilter.from_json(self.params.shaping)     # raises IdentificationError naming the file
            if self.params.shaping_form == "coupled":
                sf.as_coupled()                                   # a file without the coupled form

    def _shaping(self, context: Context) -> ShapingFilter | CoupledShapingFilter:
        """The shaping filter this episode's EKF and fast loop use, in the form ``shaping_form``."""
        p = self.params
        if p.shaping == "identify":
            if context.identify is None:
                raise ParameterError("controllers.stochastic: shaping = 'identify' needs the identification "
                                     "experiment, which this run does not provide; give a JSON file")
            sf = context.identify()
        elif p.shaping == "nominal":
            A_b, A_a, B = context.nominal.fast_subsystem(context.ref0[0])
            if p.shaping_damping:
                A_a = A_a + modal_damping(A_b, p.shaping_damping)
            try:
                sf = ShapingFilter.from_fast_subsystem(A_b, A_a, B, p.q)
            except IdentificationError as exc:
                raise ParameterError(f"controllers.stochastic: shaping = 'nominal': {exc}"
                                     + ("" if p.shaping_damping else "; the model's elastic modes are undamped "
                                        "(no rotor damping): give shaping_damping, e.g. 0.05")) from None
        else:
            sf = ShapingFilter.from_json(p.shaping)
        if sf.n != context.n_joints:
            raise ParameterError(f"shaping filter has {sf.n} joints; the model has {context.n_joints}")
        form = sf.as_coupled() if p.shaping_form == "coupled" else sf
        if p.q is None and p.q_scale == 1.0:
            return form
        Q = p.q * np.eye(sf.n) if p.q is not None else form.Q
        Q = Q * p.q_scale
        if isinstance(form, CoupledShapingFilter):
            return dataclasses.replace(form, q=Q)
        return ShapingFilter(sf.omega_n, sf.zeta, tuple(np.diag(Q)), sf.b)

    def _init_estimator(self, contexts: Sequence[Context]) -> None:
        n, p, c0 = self.n, self.params, contexts[0]
        self.shaping = shapings = [self._shaping(c) for c in contexts]
        process = RigidShapingProcess(self.nominal, shapings, p.accel_noise)
        H = np.hstack([np.eye(n), np.zeros((n, 3 * n))])       # (25): y = theta + v
        x0 = np.stack([np.r_[c.ref0[0], np.zeros(3 * n)] for c in contexts])
        P0 = np.stack([scipy.linalg.block_diag(np.diag(np.r_[np.full(n, 1e-6), np.full(n, 1e-4)]),
                                               sf.stationary_covariance()) for sf in shapings])
        self.ekf = BatchEKF(process, H, measurement_covariance(contexts, "theta"), c0.dt, x0, P0,
                            p.jacobian_period)
        self._input = RigidInput(self._zeros, self._zeros)
        # LQR on the (xi, xi') subsystem of each episode's shaping filter (separation principle).
        self.K_f = np.stack([fast_gain(sf.Lambda_b, sf.Lambda_a, sf.B, p.weights) for sf in shapings])

    def _fast(self, tau_s: np.ndarray) -> np.ndarray:
        # tau_f = K_p xi_hat + K_v xi_hat' = -K_f [xi_hat; xi_hat']
        return -np.matmul(self.K_f, self.ekf.x[:, 2 * self.n:, None])[..., 0]

    def _fast_telemetry(self) -> dict[str, int]:
        return {"xi_hat": self.n, "xi_dot_hat": self.n}

    def _fast_signals(self) -> tuple[np.ndarray, ...]:
        x = self.ekf.x
        return (x[:, 2 * self.n:3 * self.n], x[:, 3 * self.n:])
