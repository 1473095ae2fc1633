"""``mpc``: linear model-predictive tracking control on the nominal elastic model, solved with OSQP.

The model is Spong's reduced elastic model of the nominal arm (the EKF's ``ElasticProcess``),
``x = [theta, theta', phi, phi']``, linearised about the desired motion ``x_d(t)`` and its exact
feedforward ``u_ff(t)``, both from the slow law evaluated on the path (``SlowLaw`` at
``theta = theta_d``, ``theta' = theta_d'``: the motor inverse dynamics
``u_ff = J_m phi_d'' + B_m phi_d' + K (phi_d - theta_d)`` with ``phi_d = theta_d + K^-1 psi_s0``).
In the deviations ``dx = x - x_d``, ``du = tau - u_ff``::

    dx_{k+1} = F dx_k + G du_k,      F = exp(A h),  G = int_0^h exp(A s) ds B     (zero-order hold)

with ``A = df/dx`` at the current desired state (refreshed every ``relinearize`` solves, constant over
the horizon) and ``B = [0; 0; 0; J_m^-1]``; the state is augmented by the integrated tracking error
``z' = theta - theta_d`` (integral action). Every ``h = 1/rate_hz`` the controller solves the condensed
QP::

    min  sum_{k<N} (dx_k^T Q dx_k + du_k^T R du_k) + dx_N^T P_N dx_N
    s.t. |u_ff(t) + du_k| <= torque_scale * torque_limit  at the first and last control instant of
         interval k (u_ff linear along the interval)

(``Q = C^T W C`` weighs the tracking error, its rate, the spring's deflection rate and z; ``R`` the
acceleration ``du / J`` a torque gives a joint; ``P_N`` the DARE at the start pose) with one OSQP
problem per episode, warm-started from the previous plan shifted by one interval. Between solves it
applies ``tau = u_ff(t) + du_0`` at the control rate, ``u_ff`` interpolated linearly between the
interval's ends. The state is measured (all of theta, theta', phi, phi') or estimated by an EKF on
the nominal elastic model from theta and phi. Derivation and numbers: docs/controllers/mpc.md.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse

from ..arm import fast_index
from ..errors import ParameterError
from ..estimation.ekf import BatchEKF
from ..estimation.process import ElasticInput, ElasticProcess
from ..executors import one_blas_thread
from ..nominal import NominalBatch
from .base import BatchController, Context, register, tunable
from .slow import measurement_covariance
from .slow_law import SlowLaw, per_joint

__all__ = ["MPCParams", "MPCController", "zoh", "expm_batch", "Condenser", "tracking_weight"]

#: Channels of the full elastic state, in the order of x.
_STATE_CHANNELS = ("theta", "theta_dot", "phi", "phi_dot")
_STATE = ("auto", "measured", "ekf")


@dataclass(frozen=True)
class MPCParams:
    """Parameters of the MPC.

    Attributes
    ----------
    horizon : int
        Prediction horizon N in MPC steps (the horizon is ``N / rate_hz`` seconds), >= 1.
    rate_hz : float
        Rate of the QP solves (Hz): it must divide the control rate, ``1 / (rate_hz * dt)`` a whole
        number (checked at reset).
    q_theta : float or tuple of float
        Weight of the tracking error theta - theta_d (1/s^4), per joint or for all joints.
    q_theta_dot : float or tuple of float
        Weight of its rate (1/s^2).
    q_spring_dot : float or tuple of float
        Weight of the deviation of the spring's deflection rate ``(phi' - theta') - (phi_d' -
        theta_d')`` (1/s^2): damps the elastic mode.
    q_integral : float or tuple of float
        Weight of the integrated tracking error ``z = int (theta - theta_d) dt`` (1/s^6), the
        integral action that removes static offsets (a wrong stiffness or payload); 0 leaves it out.
    torque_scale : float
        Fraction of the nominal torque limit the QP may use, in (0, 1].
    state : str
        ``"auto"``: the measured state if theta, theta_dot, phi and phi_dot are all measured, else
        the EKF; ``"measured"`` requires the four channels; ``"ekf"``: the EKF from theta and phi.
    relinearize : int
        Solves between refreshes of the linear model (its Jacobian, discretisation and condensed
        Hessian) at the current desired state; 1 refreshes it at every solve. Between refreshes only
        the QP's vectors change, so OSQP does not refactorise.
    accel_noise, motor_noise : float
        Intensities of the EKF's white acceleration noise on theta'' and phi'' ((rad/s^2)^2 s).
    jacobian_period : int
        Control periods between relinearisations of the EKF.
    eps_abs, eps_rel : float
        OSQP's absolute and relative tolerances.
    max_iter : int
        OSQP's iteration limit per solve (the solver stops there; the plan it has is used).
    polish : bool
        OSQP's solution polishing (an extra KKT solve on the active set).
    """

    horizon: int = tunable(20, 2, 60, integer=True)
    rate_hz: float = 100.0
    q_theta: float | tuple[float, ...] = tunable(1e6, 1e2, 1e9, log=True)
    q_theta_dot: float | tuple[float, ...] = tunable(1e3, 1e-1, 1e6, log=True)
    q_spring_dot: float | tuple[float, ...] = tunable(1e3, 1e-1, 1e6, log=True)
    q_integral: float | tuple[float, ...] = tunable(1e7, 1e2, 1e10, log=True)
    torque_scale: float = 1.0
    state: str = "auto"
    accel_noise: float = tunable(1e-6, 1e-10, 1e-1, log=True)
    motor_noise: float = tunable(1e-6, 1e-10, 1e-1, log=True)
    relinearize: int = 5
    jacobian_period: int = 50
    eps_abs: float = 1e-5
    eps_rel: float = 1e-5
    max_iter: int = 200
    polish: bool = False

    def __post_init__(self) -> None:
        if not (isinstance(self.horizon, int) and 1 <= self.horizon <= MAX_HORIZON):
            raise ParameterError(f"horizon = {self.horizon!r}: must be a whole number from 1 to {MAX_HORIZON}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ParameterError(f"rate_hz = {self.rate_hz!r}: must be > 0")
        for name in ("q_theta", "q_theta_dot", "q_spring_dot", "q_integral"):
            v = getattr(self, name)
            for x in (v if isinstance(v, tuple) else (v,)):
                off = name == "q_integral" and x == 0          # no integral action
                if not (math.isfinite(x) and (x > 0 or off)):
                    extra = " (or 0: off)" if name == "q_integral" else ""
                    raise ParameterError(f"{name} = {v!r}: must be > 0{extra}")
        qi = self.q_integral if isinstance(self.q_integral, tuple) else (self.q_integral,)
        if 0 in qi and any(x > 0 for x in qi):
            raise ParameterError(f"q_integral = {self.q_integral!r}: 0 (off) for all joints or > 0 for all")
        if not (math.isfinite(self.torque_scale) and 0 < self.torque_scale <= 1):
            raise ParameterError(f"torque_scale = {self.torque_scale!r}: must be in (0, 1]")
        if self.state not in _STATE:
            raise ParameterError(f"state = {self.state!r}: allowed: {', '.join(_STATE)}")
        for name in ("accel_noise", "motor_noise", "eps_abs", "eps_rel"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"{name} = {v!r}: must be > 0")
        for name, top in (("relinearize", 10**9), ("jacobian_period", 10**9), ("max_iter", MAX_ITER)):
            v = getattr(self, name)
            if not (isinstance(v, int) and 1 <= v <= top):
                raise ParameterError(f"{name} = {v!r}: must be a whole number from 1 to {top}")


#: Bounds that keep a solve's memory and time finite: the horizon (MPC steps), OSQP's iterations
#: (a C int), and the condensed QP's matrices per episode (bytes; checked at load, :meth:`check_setup`).
MAX_HORIZON = 10_000
MAX_ITER = 10**6
MAX_QP_BYTES = 2**30


# -- linear-algebra parts (batched: a leading axis of episodes) ------------------------------------

#: Taylor coefficients 1/k! of exp, k = 0..12 (truncation 0.5^13/13! < 2e-14 after scaling).
_EXP_COEF = [1.0 / math.factorial(k) for k in range(13)]


def expm_batch(X: np.ndarray) -> np.ndarray:
    """Matrix exponentials of a stack, shape (B, m, m), by scaling and squaring.

    Each matrix is scaled by its own 2^-s to a 1-norm <= 0.5, its degree-12 Taylor polynomial is
    evaluated by Paterson-Stockmeyer (six products) and squared s times; rows are computed
    independently (a row's result does not depend on the other rows). Relative accuracy ~1e-14
    (tests/test_mpc.py checks it against scipy's ``expm``).
    """
    norm = np.abs(X).sum(axis=-2).max(axis=-1)                        # (B,) 1-norms
    s = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300) / 0.5))).astype(int)
    Y = X * (0.5 ** s)[:, None, None]
    m = X.shape[-1]
    eye = np.eye(m)
    Y2 = Y @ Y
    Y3 = Y2 @ Y
    Y4 = Y2 @ Y2
    c = _EXP_COEF

    def block(j: int) -> np.ndarray:
        return c[4 * j] * eye + c[4 * j + 1] * Y + c[4 * j + 2] * Y2 + c[4 * j + 3] * Y3

    E = block(0) + Y4 @ (block(1) + Y4 @ (block(2) + c[12] * Y4))
    for i in range(int(s.max(initial=0))):
        rows = s > i
        if rows.all():
            E = E @ E
        else:
            E[rows] = E[rows] @ E[rows]
    return E


def zoh(A: np.ndarray, Bc: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation of ``x' = A x + Bc u`` over ``h`` (s), for a stack of models.

    ``exp([[A, Bc], [0, 0]] h) = [[F, G], [0, I]]`` with ``F = exp(A h)``, ``G = int_0^h exp(A s) ds Bc``.

    Parameters
    ----------
    A : ndarray, shape (B, nx, nx)
    Bc : ndarray, shape (B, nx, nu)

    Returns
    -------
    F : ndarray, shape (B, nx, nx)
    G : ndarray, shape (B, nx, nu)
    """
    Bn, nx, nu = Bc.shape
    M = np.zeros((Bn, nx + nu, nx + nu))
    M[:, :nx, :nx] = A * h
    M[:, :nx, nx:] = Bc * h
    E = expm_batch(M)
    return E[:, :nx, :nx], E[:, :nx, nx:]


class Condenser:
    """The condensed QP of the finite-horizon problem, for a stack of LTI models.

    With the predictions ``dx_k = F^k dx_0 + sum_{j<k} F^(k-1-j) G du_j`` the cost
    ``sum_{k<N} (dx_k^T Q dx_k + du_k^T R du_k) + dx_N^T P_N dx_N`` is
    ``dU^T H dU + 2 dx_0^T L dU + const`` in the stacked moves ``dU = [du_0; ...; du_{N-1}]``.
    The weights are fixed at construction; :meth:`__call__` condenses a model.

    The blocks come from the model's structure rather than from the stacked prediction matrix (whose
    products are N times larger): with ``V_m = F^m G`` and the cost-to-go of a move made at step i,
    ``Pi_i = sum_{k=i}^{N-1} (F^(k-i))^T W_k F^(k-i)`` (``W_k = Q``, ``W_{N-1} = P_N``),
    ``Y_i = Pi_i G = sum_{m <= N-2-i} (F^m)^T Q V_m + (F^(N-1-i))^T P_N V_(N-1-i)`` (a suffix sum), and::

        H_ij = Y_i^T V_(i-j) + delta_ij R  (i >= j),   H_ji = H_ij^T,   L_j = (F^(j+1))^T Y_j

    Parameters
    ----------
    N : int
        Horizon (steps).
    Q : ndarray, shape (nx, nx)
    R : ndarray, shape (B, nu, nu)
    P_N : ndarray, shape (B, nx, nx)
    """

    def __init__(self, N: int, Q: np.ndarray, R: np.ndarray, P_N: np.ndarray) -> None:
        nu = R.shape[1]
        nx = Q.shape[0]
        self.N, self.nx, self.nu = N, nx, nu
        # [Q; P_N] on the left of each V_m: both weights in one product
        self._W = np.concatenate([np.broadcast_to(Q, P_N.shape), P_N], axis=1)[:, None]   # (B, 1, 2 nx, nx)
        # R on the diagonal blocks: their flat indices in H and the values (added in place: a (B, N nu,
        # N nu) temporary costs more than the product at B = 32)
        k, a, b = np.indices((N, nu, nu)).reshape(3, -1)
        self._R_index = (k * nu + a) * (N * nu) + k * nu + b
        self._R_values = np.tile(R.reshape(R.shape[0], nu * nu), N)
        # H[r, c] (block i, j; entry a, b) as a flat index into [Y_i^T V_m] laid out (N, nu, N nu):
        # block (max(i, j), |i - j|), transposed above the block diagonal.
        i, a = np.divmod(np.arange(N * nu), nu)
        I, A, J, Bc = i[:, None], a[:, None], i[None, :], a[None, :]
        lower = I >= J
        row = np.where(lower, I * nu + A, J * nu + Bc)
        col = np.abs(I - J) * nu + np.where(lower, Bc, A)
        self._H_index = row * (N * nu) + col                                 # (N nu, N nu)

    def powers(self, F: np.ndarray) -> np.ndarray:
        """``F^0 .. F^N``, shape (B, N + 1, nx, nx), by doubling (2 log2 N products)."""
        N = self.N
        P = np.empty((F.shape[0], N + 1) + F.shape[1:])
        P[:, 0] = np.eye(F.shape[-1])
        P[:, 1] = F
        m = 2
        while m <= N:                      # P_0 .. P_{m-1} known: P_m, then P_{m+j} = P_j P_m
            P[:, m] = P[:, m - 1] @ F
            cnt = min(m, N + 1 - m)
            if cnt > 1:
                P[:, m + 1:m + cnt] = P[:, 1:cnt] @ P[:, m:m + 1]
            m += cnt
        return P

    def __call__(self, F: np.ndarray, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(H, L)`` for the models ``F`` (B, nx, nx), ``G`` (B, nx, nu): shapes (B, N nu, N nu) and
        (B, nx, N nu)."""
        N, nx, nu = self.N, self.nx, self.nu
        Bn = F.shape[0]
        P = self.powers(F)
        PT = P.transpose(0, 1, 3, 2)
        V = P[:, :N] @ G[:, None]                                            # (B, N, nx, nu): F^m G
        # (F^m)^T [Q V_m, P_N V_m], (B, N, nx, 2 nu)
        WV = (self._W @ V).reshape(Bn, N, 2, nx, nu).transpose(0, 1, 3, 2, 4).reshape(Bn, N, nx, 2 * nu)
        Z = PT[:, :N] @ WV
        Y = Z[..., nu:].copy()                                               # (F^m)^T P_N V_m
        Y[:, 1:] += np.cumsum(Z[:, :N - 1, :, :nu], axis=1)                  # + sum_{m' < m} (F^m')^T Q V_m'
        Y = np.ascontiguousarray(Y[:, ::-1])      # Y_i = Pi_i G, i = 0..N-1 (BLAS needs positive strides)
        # [Y_i^T V_m] for all i, m, (B, N, nu, N nu), gathered into H
        M = Y.transpose(0, 1, 3, 2) @ V.transpose(0, 2, 1, 3).reshape(Bn, 1, nx, N * nu)
        H = M.reshape(Bn, -1)[:, self._H_index]
        H.reshape(Bn, -1)[:, self._R_index] += self._R_values
        L = (PT[:, 1:] @ Y).transpose(0, 2, 1, 3).reshape(Bn, nx, N * nu)
        return H, L


def tracking_weight(n: int, q_theta: np.ndarray, q_theta_dot: np.ndarray, q_spring_dot: np.ndarray,
                    q_integral: np.ndarray | None = None) -> np.ndarray:
    """``Q = C^T W C`` on ``dx = [dtheta, dtheta', dphi, dphi'(, z)]`` for the weights of the tracking
    error, its rate, the deflection rate ``dphi' - dtheta'`` (and the integrated error z), each shape
    (n,); returns shape (4n, 4n), or (5n, 5n) with ``q_integral``."""
    I, Z = np.eye(n), np.zeros((n, n))
    C = np.block([[I, Z, Z, Z], [Z, I, Z, Z], [Z, -I, Z, I]])
    W = np.diag(np.concatenate([q_theta, q_theta_dot, q_spring_dot]))
    Q = C.T @ W @ C
    if q_integral is None:
        return Q
    return scipy.linalg.block_diag(Q, np.diag(q_integral))


def _taylor_shift(s: Sequence[float]) -> np.ndarray:
    """Rows giving the reference ``[theta_d, ..., theta_d'''']`` at each time offset in ``s`` from its
    value now (4th-order Taylor series: the reference's derivatives beyond the 4th are unknown),
    shape (len(s), 5, 5)."""
    T = np.zeros((len(s), 5, 5))
    for m, sm in enumerate(s):
        for j in range(5):
            for i in range(j, 5):
                T[m, j, i] = sm ** (i - j) / math.factorial(i - j)
    return T


# -- the controller --------------------------------------------------------------------------------


@register("mpc")
class MPCController(BatchController):
    """Linear MPC on the nominal elastic model linearised along the desired path (OSQP, condensed).

    After :meth:`reset_batch`, :attr:`solvers` holds one OSQP problem per episode and :attr:`last`
    the matrices of the last solve (``x_d``, ``dx0``, ``A``, ``F``, ``G``, ``H``, ``L``, ``lower``,
    ``upper``, ``u_ff``; shapes in :meth:`_solve`).
    """

    Params = MPCParams

    @property
    def requires(self) -> tuple[str, ...]:  # type: ignore[override]
        return _STATE_CHANNELS if self.params.state == "measured" else ("theta", "phi")

    # -- reset ---------------------------------------------------------------------------------

    def check_setup(self, n_joints: int, dt: float, n_steps: int) -> None:
        super().check_setup(n_joints, dt, n_steps)
        self._solve_ratio(dt)
        N, n = self.params.horizon, n_joints
        nx = 5 * n
        # the condensed prediction F (N nx x nx), G (N nx x N n) and Hessian (N n x N n) of one episode
        need = 8 * (N * nx * nx + N * nx * N * n + (N * n) ** 2)
        if need > MAX_QP_BYTES:
            raise ParameterError(f"horizon = {N}: the condensed QP of {n} joint(s) needs {need / 2**30:.3g} GiB per "
                                 f"episode (at most {MAX_QP_BYTES / 2**30:g} GiB); shorten the horizon")

    def _solve_ratio(self, dt: float) -> int:
        """Control periods per QP solve (ParameterError if rate_hz does not divide the control rate)."""
        p = self.params
        ratio = 1.0 / (p.rate_hz * dt)
        r = int(round(ratio))
        if r < 1 or abs(ratio - r) > 1e-6 * r:
            raise ParameterError(f"rate_hz = {p.rate_hz!r}: must divide the control rate {1 / dt:g} Hz "
                                 f"(e.g. {1 / dt:g}, {0.5 / dt:g} or {0.1 / dt:g})")
        return r

    def reset_batch(self, contexts: Sequence[Context]) -> None:
        c0 = self.begin_batch(contexts)
        p, n, B = self.params, c0.n_joints, len(contexts)
        self.n, N = n, p.horizon
        self.ratio = r = self._solve_ratio(c0.dt)
        self.h = h = r * c0.dt
        self._last_frac = (r - 1) / r
        self.nominal = nom = NominalBatch([c.nominal for c in contexts])
        # On the path e = 0, so the slow law's gains do not enter: it is the motor inverse dynamics.
        self.law = SlowLaw(nom, np.ones(n), np.ones(n))
        self.process = ElasticProcess(nom, p.accel_noise, p.motor_noise)
        self._shift = _taylor_shift([0.0, h, 2 * h])
        q_int = per_joint(p.q_integral, n, "q_integral")
        self.integral = bool(q_int.max() > 0)
        self.nx = nx = 5 * n if self.integral else 4 * n                      # [dx (, z)]
        self._Bc = np.zeros((B, nx, n))
        self._Bc[:, 3 * n:4 * n] = (1.0 / nom.J_m)[:, :, None] * np.eye(n)    # df/dtau = [0; 0; 0; J_m^-1]
        self._dt = c0.dt
        self._eps = nom.eps
        #: Torque limit of the QP (N m), shape (B, n).
        self.limit = nom.torque_limit * p.torque_scale
        # R weighs the acceleration du_i / J_i a torque gives joint i, J_i = J_l,ii(theta_0) + J_m,i.
        theta0 = np.stack([c.ref0[0] for c in contexts])
        J = nom.link_inertia(theta0)[:, range(n), range(n)] + nom.J_m
        self.R = (1.0 / J**2)[:, :, None] * np.eye(n)                          # (B, n, n)
        self.Q = tracking_weight(n, per_joint(p.q_theta, n, "q_theta"),
                                 per_joint(p.q_theta_dot, n, "q_theta_dot"),
                                 per_joint(p.q_spring_dot, n, "q_spring_dot"), q_int if self.integral else None)
        # Terminal weight: the infinite-horizon cost-to-go (DARE) of the model at rest at the start.
        rest = np.zeros((B, 5, n))
        rest[:, 0] = theta0
        x_rest, u_rest = self._desired(rest)
        F, G = zoh(self._linearize(x_rest, u_rest), self._Bc, h)
        # (on one BLAS thread: the pool's threads would spin on past the set-up, into the steps)
        with one_blas_thread():
            self.P_N = np.stack([scipy.linalg.solve_discrete_are(F[b], G[b], self.Q, self.R[b])
                                 for b in range(B)])
        self.condenser = Condenser(N, self.Q, self.R, self.P_N)
        self._H, self._L = self.condenser(F, G)
        m = N * n
        # P = 2 H as the full upper triangle in CSC order (column by column, rows ascending), so that
        # every solve updates the same pattern.
        cols = np.concatenate([np.full(j + 1, j) for j in range(m)])
        rows = np.concatenate([np.arange(j + 1) for j in range(m)])
        self._triu = (rows, cols)
        indptr = np.r_[0, np.cumsum(np.arange(1, m + 1))]
        eye_m = scipy.sparse.identity(m, format="csc")
        import osqp          # here: a run without this controller does not pay its import (with jinja2)

        self.solvers = []
        for b in range(B):
            solver = osqp.OSQP()
            P = scipy.sparse.csc_matrix((2.0 * self._H[b][rows, cols], rows, indptr), shape=(m, m))
            lim = np.full(m, float(self.limit[b].max()))
            solver.setup(P, np.zeros(m), eye_m, -lim, lim, verbose=False, eps_abs=p.eps_abs,
                         eps_rel=p.eps_rel, max_iter=p.max_iter, polishing=p.polish, warm_starting=True)
            self.solvers.append(solver)
        #: The last plan du_0 .. du_{N-1} (N m), shape (B, N, n).
        self.plan = np.zeros((B, N, n))
        self._dual = np.zeros((B, m))
        self._z = np.zeros((B, n))                  # int (theta - theta_d) dt (rad s)
        self._e_prev = np.zeros((B, n))             # theta - theta_d at the last solve (rad)
        self._integrate = np.zeros((B, n))          # h / 2, or 0 where the first move sat on a bound
        self._frac = (np.arange(r) / r)[:, None, None]
        self._k = 0
        self._solves = 0
        self.last: dict[str, np.ndarray] = {}
        self._init_state(contexts, theta0)
        self.declare_telemetry(x_hat=4 * n, tau_ff=n, delta_u=n, tau_plan=n, at_limit=n, solve_us=1,
                               osqp_us=1, osqp_iter=1)
        sl = self.telemetry_slices
        self._tel_x = sl["x_hat"]
        self._tel_rest = slice(sl["tau_ff"].start, sl["osqp_iter"].stop)
        start = self._tel_rest.start                # the other signals, relative to tau_ff
        rel = {k: slice(v.start - start, v.stop - start) for k, v in sl.items() if k != "x_hat"}
        self._tel_ff, self._tel_du, self._tel_plan = rel["tau_ff"], rel["delta_u"], rel["tau_plan"]
        self._tel_active = rel["at_limit"]
        self._tel_info = slice(rel["solve_us"].start, rel["osqp_iter"].stop)
        #: The interval's torques (N m) and telemetry rows, one per control instant: (r, B, .).
        self._tau_seq = np.zeros((r, B, n))
        self._tel_seq = np.zeros((r, B, self._tel_rest.stop - start))
        self._solve_info = np.zeros((B, 3))         # osqp_us, osqp_iter in columns 1, 2

    def _init_state(self, contexts: Sequence[Context], theta0: np.ndarray) -> None:
        c0, p, n, nom = contexts[0], self.params, self.n, self.nominal
        entries = np.arange(c0.layout.size)
        measured = all(c0.layout.has(ch) for ch in _STATE_CHANNELS)
        self.ekf = None
        if p.state == "measured" or (p.state == "auto" and measured):
            self._x_index = fast_index(np.concatenate([entries[c0.layout.slice(ch)] for ch in _STATE_CHANNELS]))
            return
        B = len(contexts)
        I, Z = np.eye(n), np.zeros((n, n))
        H = np.block([[I, Z, Z, Z], [Z, Z, I, Z]])                              # y = [theta, phi]
        R = np.zeros((B, 2 * n, 2 * n))
        R[:, :n, :n] = measurement_covariance(contexts, "theta")
        R[:, n:, n:] = measurement_covariance(contexts, "phi")
        x0 = np.concatenate([theta0, np.zeros((B, n)), nom.rest_state(theta0), np.zeros((B, n))], axis=1)
        P0 = np.diag(np.r_[np.full(n, 1e-6), np.full(n, 1e-4), np.full(n, 1e-6), np.full(n, 1e-4)])
        self.ekf = BatchEKF(self.process, H, R, c0.dt, x0, np.broadcast_to(P0, (B, 4 * n, 4 * n)),
                            p.jacobian_period)
        self._z_index = fast_index(np.concatenate([entries[c0.layout.slice("theta")],
                                                   entries[c0.layout.slice("phi")]]))
        self._input = ElasticInput(np.zeros((B, n)))

    # -- the path -------------------------------------------------------------------------------

    def _desired(self, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """x_d = [theta_d, theta_d', phi_d, phi_d'], shape (B, 4n), and u_ff (N m), shape (B, n), at the
        reference ``ref`` (B, 5, n): the slow law on the path, phi_d = theta_d + E psi_s0."""
        law = self.law
        u_ff = law.on_path(ref)
        eps = self._eps
        x_d = np.concatenate([ref[:, 0], ref[:, 1], ref[:, 0] + eps * law.terms.psi_s0,
                              ref[:, 1] + eps * law.psi_s0_dot()], axis=1)
        return x_d, u_ff

    def _linearize(self, x_d: np.ndarray, u_ff: np.ndarray) -> np.ndarray:
        """df/dx of the elastic model at ``x_d`` (B, 4n), with the integrator ``z' = theta - theta_d``
        appended if the integral action is on: shape (B, nx, nx)."""
        A = self.process.jacobian(x_d, ElasticInput(u_ff))
        if not self.integral:
            return A
        n = self.n
        A_z = np.zeros((A.shape[0], 5 * n, 5 * n))
        A_z[:, :4 * n, :4 * n] = A
        A_z[:, 4 * n:, :n] = np.eye(n)
        return A_z

    # -- the QP ---------------------------------------------------------------------------------

    def _solve(self, x: np.ndarray, ref: np.ndarray) -> None:
        """Solve every episode's QP from the state ``x`` (B, 4n) and the reference ``ref`` (B, 5, n)."""
        p, n, N, B = self.params, self.n, self.params.horizon, self.batch_size
        # The path now and one and two intervals ahead (the reference's 4th-order Taylor series).
        refs = np.matmul(self._shift, ref[:, None])                         # (B, 3, 5, n)
        x_d, u0 = self._desired(refs[:, 0])
        u1 = self.law.on_path(refs[:, 1])
        u2 = self.law.on_path(refs[:, 2])
        dx0 = x - x_d
        if self.integral:
            # z = int (theta - theta_d) dt by the trapezoid over the last interval, held where the
            # last first move sat on a torque bound (conditional integration: no wind-up).
            e = dx0[:, :n]
            self._z += self._integrate * (self._e_prev + e)
            self._e_prev = e
            dx0 = np.concatenate([dx0, self._z], axis=1)
        refresh = self._solves % p.relinearize == 0
        self._solves += 1
        if refresh:
            # The elastic model linearised at the desired state now, held over the horizon.
            self._A = self._linearize(x_d, u0)
            self._F, self._G = zoh(self._A, self._Bc, self.h)
            self._H, self._L = self.condenser(self._F, self._G)
            # (OSQP reads the raw buffer of each vector it is given: pass C-contiguous rows)
            Px = np.ascontiguousarray(2.0 * self._H[:, self._triu[0], self._triu[1]])
        # u_ff at the interval ends k h, k = 0..N: exact at 0, h, 2h; beyond, the parabola through them.
        k = np.arange(N + 1)[None, :, None]
        d1, d2 = u1 - u0, u2 - 2 * u1 + u0
        u_ff = u0[:, None] + k * d1[:, None] + 0.5 * k * (k - 1) * d2[:, None]   # (B, N + 1, n)
        # Interval k applies du_k at its control instants k h + i dt, i = 0..r-1, on the feedforward
        # interpolated between its ends: the extremes are at i = 0 and i = r - 1.
        u_last = u_ff[:, :-1] + self._last_frac * (u_ff[:, 1:] - u_ff[:, :-1])
        lim = self.limit[:, None]
        upper = (lim - np.maximum(u_ff[:, :-1], u_last)).reshape(B, N * n)
        lower = (-lim - np.minimum(u_ff[:, :-1], u_last)).reshape(B, N * n)
        np.minimum(lower, upper, out=lower)      # the feedforward alone spans more than the range
        q = 2.0 * np.matmul(dx0[:, None], self._L)[:, 0]                      # (B, N n)
        # Warm start: the previous plan and multipliers shifted by one interval.
        plan = self.plan.reshape(B, N * n)
        x_ws = np.concatenate([plan[:, n:], plan[:, -n:]], axis=1)
        y_ws = np.concatenate([self._dual[:, n:], self._dual[:, -n:]], axis=1)
        info = self._solve_info
        for b, solver in enumerate(self.solvers):
            if refresh:
                solver.update(Px=Px[b], q=q[b], l=lower[b], u=upper[b])
            else:
                solver.update(q=q[b], l=lower[b], u=upper[b])
            solver.warm_start(x=x_ws[b], y=y_ws[b])
            res = solver.solve(raise_error=False)
            z = res.x
            if np.isfinite(z).all():
                plan[b] = z
                self._dual[b] = res.y
            else:                                 # no usable solution: keep the shifted plan
                plan[b] = x_ws[b]
            info[b, 1] = res.info.run_time * 1e6
            info[b, 2] = res.info.iter
        # The first move applies over the coming interval on the feedforward interpolated between its
        # ends: at its i-th control instant tau = u0 + (i / r) (u1 - u0) + du_0 (clipped to the limit,
        # which trims at most OSQP's tolerance). The interval's torques and telemetry, (r, B, .):
        du = plan[:, :n]
        tol = 1e-3 * self.limit
        active = ((du >= upper[:, :n] - tol) | (du <= lower[:, :n] + tol)).astype(float)
        self._integrate = (1.0 - active) * (0.5 * self.h)
        tau_ff = u0 + self._frac * (u1 - u0)                                 # (r, B, n)
        tau_plan = tau_ff + du
        lim = self.limit
        self._tau_seq = np.minimum(np.maximum(tau_plan, -lim), lim)
        tel = self._tel_seq
        tel[..., self._tel_ff] = tau_ff
        tel[..., self._tel_du] = du
        tel[..., self._tel_plan] = tau_plan
        tel[..., self._tel_active] = active
        tel[1:, :, self._tel_info] = 0.0
        tel[0, :, self._tel_info.start + 1] = info[:, 1]
        tel[0, :, self._tel_info.start + 2] = info[:, 2]
        self.last = dict(x_d=x_d, dx0=dx0, A=self._A, F=self._F, G=self._G, H=self._H, L=self._L,
                         lower=lower, upper=upper, u_ff=u_ff)

    # -- the step -------------------------------------------------------------------------------

    def step_batch(self, t: float, y: np.ndarray, ref: np.ndarray) -> np.ndarray:
        if self.ekf is None:
            x = y[:, self._x_index]
        else:
            self.ekf.correct(y[:, self._z_index])
            x = self.ekf.x
        i = self._k % self.ratio
        self._k += 1
        if i == 0:
            t0 = time.perf_counter()
            self._solve(x, ref)
            self._tel_seq[0, :, self._tel_info.start] = (time.perf_counter() - t0) * 1e6
        tau = self._tau_seq[i]
        if self.ekf is not None:
            self._input.tau = tau
            self.ekf.propagate(self._input)
        tel = self.telemetry_batch
        tel[:, self._tel_x] = x
        tel[:, self._tel_rest] = self._tel_seq[i]
        return tau
