"""Closed-loop eigenvalues of plant + controller, linearised at rest, for any controller.

The sampled-data closed loop at rest at the start pose, with the reference held there and no noise,
is a map ``z_{k+1} = Phi(z_k)`` of the plant state ``x = [qpos, qvel]`` and the controller's internal
state ``c``. Its eigenvalues ``mu`` near the rest point, as continuous-time equivalents
``lambda = log(mu) / dt`` (1/s), say *why* a controller oscillates or diverges (e.g. the elastic
mode pushed into the right half-plane). Two methods:

``jacobian`` (:func:`closed_loop_eigenvalues`)
    For controllers whose whole internal state is an estimator's mean (``controller.ekf``: rigid,
    slow, composite, stochastic): the Jacobian of Phi in ``z = [qpos, qvel, x_prior]`` by central
    differences of one control step. Exact up to the finite differences, but it needs the state.

``era`` (:func:`era_eigenvalues`)
    For any controller, its internal state unknown: the Eigensystem Realization Algorithm (Juang &
    Pappa 1985; Ho & Kalman 1966) on the responses of the plant state to small perturbations of the
    plant state. Around the settled rest point the loop is ``z_{k+1} = A z_k``; perturbing the plant
    state by ``dx`` sets ``z_0 = B dx`` with ``B = [I; 0]``, and the plant state read out is
    ``x_k = C z_k`` with ``C = [I, 0]``. Central differences over ``+-h`` perturbations of each
    plant coordinate (each run from a deep copy of the settled controller) give the Markov parameters
    ``Y_j = C A^(s j) B`` at every ``s``-th control instant; the block Hankel matrices
    ``H0 = [Y_(i+j)]`` and ``H1 = [Y_(i+j+1)]`` factor as ``H0 = O R`` and ``H1 = O A^s R``, so with the
    SVD ``H0 = U S V^T`` truncated to the order ``r`` (the singular values above ``rtol * S_1``) the
    realised ``A_r = S^(-1/2) U^T H1 V S^(-1/2)`` has the eigenvalues ``mu^s`` of the modes the
    perturbations excite and the plant state shows — the ones that matter.

:func:`loop_modes` picks the Jacobian where it applies and the ERA otherwise, and says why when a
controller cannot be linearised (it cannot be deep-copied, it fails or diverges at rest, it does not
stay at rest, or it is not smooth there: its responses to small perturbations are not linear in them).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np

from .controllers.base import Context, make_controller
from .harness import runtime_for
from .scenario import ControllerSpec, Scenario
from .sim import run_loop

__all__ = ["closed_loop_eigenvalues", "era_eigenvalues", "loop_modes", "dominant_modes", "EraResult",
           "LoopModes", "NotLinearisable", "EIGENVALUE_UNITS"]

#: Units of every eigenvalue this module returns (continuous-time equivalents of the sampled loop's).
EIGENVALUE_UNITS = "1/s"


class NotLinearisable(ValueError):
    """The closed loop of a controller cannot be linearised at rest; the message says why."""


def _sorted(lam: np.ndarray) -> np.ndarray:
    """Eigenvalues largest real part first, the positive imaginary part first within a pair."""
    lam = np.asarray(lam, dtype=complex)
    return lam[np.lexsort((-lam.imag, -np.round(lam.real, 9)))]


def _models_in(obj) -> list[mujoco.MjModel]:
    """The MuJoCo models that ``obj`` holds, through its attributes and containers (numpy arrays,
    MjData and plain values are not searched)."""
    found: list[mujoco.MjModel] = []
    seen: set[int] = set()
    todo = [obj]
    while todo:
        x = todo.pop()
        if id(x) in seen or x is None or isinstance(x, (np.ndarray, str, bytes, int, float, complex, mujoco.MjData)):
            continue
        seen.add(id(x))
        if isinstance(x, mujoco.MjModel):
            found.append(x)
        elif isinstance(x, dict):
            todo.extend(x.values())
        elif isinstance(x, (list, tuple, set, frozenset)):
            todo.extend(x)
        else:
            todo.extend(getattr(x, "__dict__", {}).values())
            todo.extend(getattr(x, k) for k in getattr(type(x), "__slots__", ()) if hasattr(x, k))
    return found


def _copies_of(controller):
    """A function returning deep copies of ``controller`` that share its MuJoCo models: a step
    changes its state (arrays, estimators, MjData) but not the compiled models, whose copying was
    half the cost of a copy (the Jacobian copies the controller twice per column)."""
    shared = {id(m): m for m in _models_in(controller)}
    return lambda: copy.deepcopy(controller, dict(shared))


class _RestLoop:
    """The sampled loop of one scenario and controller, settled at rest at the start pose.

    Attributes
    ----------
    plant : Plant
        A private copy of the scenario's plant, at the settled rest state.
    controller : Controller
        The controller after settling (copy it before stepping it further).
    x0 : ndarray, shape (nq + nv,)
        The settled plant state ``[qpos, qvel]``.
    """

    def __init__(self, scenario: Scenario, controller: ControllerSpec, settle: float) -> None:
        rt = runtime_for(scenario)
        self.plant = plant = copy.deepcopy(rt.plant)
        arm = plant.arm
        theta0 = np.array(rt.ref[0, 0])
        self.ref = np.zeros_like(rt.ref[0])      # theta_d held at the start pose, derivatives zero
        self.ref[0] = theta0
        self.n_settle = int(round(settle / plant.dt))
        plant.reset(theta0)
        self.controller = make_controller(controller.target, controller.param_dict)
        ctx = Context(nominal=copy.deepcopy(rt.nominal), dt=plant.dt, layout=plant.layout, n_joints=arm.n,
                      rng=np.random.default_rng(0), n_steps=self.n_settle + 10**6, ref0=self.ref.copy(),
                      identify=lambda: rt.identification().shaping)
        try:
            self.controller.reset(ctx)
        except Exception as exc:  # noqa: BLE001  (a user's controller may raise anything)
            raise NotLinearisable(f"reset failed ({type(exc).__name__}: {exc})") from None
        self.name = controller.name
        self.t = 0.0
        if self.n_settle:
            self.controller, states = self.run(self.controller, self.state(), self.n_settle, copy_first=False)
            self.t += self.n_settle * plant.dt
            self.x0 = states[-1]
        else:
            self.x0 = self.state()

    def state(self) -> np.ndarray:
        d = self.plant.data
        return np.r_[d.qpos, d.qvel]

    def run(self, controller, x: np.ndarray, n_steps: int, copy_first: bool = True):
        """Run the noise-free loop for ``n_steps`` control periods from plant state ``x``.

        Returns the controller after the run and the plant states at the control instants 1..n_steps,
        shape (n_steps, nq + nv). The plant's own sampled loop (:func:`flexbench.sim.run_loop`) does the stepping,
        so delay and saturation are those of the episodes.
        """
        plant = self.plant
        if copy_first:
            try:
                controller = copy.deepcopy(controller)
            except Exception as exc:  # noqa: BLE001
                raise NotLinearisable(f"the controller cannot be deep-copied ({type(exc).__name__}: {exc})") from None
        m, d = plant.model, plant.data
        d.qpos[:] = x[:m.nq]
        d.qvel[:] = x[m.nq:]
        mujoco.mj_forward(m, d)
        times = self.t + np.arange(n_steps) * plant.dt
        ref = np.broadcast_to(self.ref, (n_steps,) + self.ref.shape)
        out = run_loop(plant, controller.step, times, ref, np.zeros((n_steps, plant.layout.size)))
        if out.status != "ok":
            raise NotLinearisable(f"the loop {out.status} near rest: {out.message}")
        # run_loop keeps the states at the instants 0..n_steps-1; the last one is in the plant's data.
        return controller, np.r_[np.c_[out.qpos, out.qvel][1:], self.state()[None]]


def closed_loop_eigenvalues(scenario: Scenario, controller: ControllerSpec, settle: float = 3.0,
                            h: float = 1e-7) -> np.ndarray:
    """Closed-loop eigenvalues at rest by the exact Jacobian of one step (1/s), largest real part first.

    Parameters
    ----------
    scenario : Scenario
        Plant, nominal model and rates (the reference is held at its start).
    controller : ControllerSpec
        A controller with an ``ekf`` attribute after reset (rigid, slow, composite, stochastic) whose
        internal state is the estimator's mean ``ekf.x``.
    settle : float
        Time the loop runs at rest first, so that the estimator's covariance settles (s).
    h : float
        Perturbation of the finite differences (rad, rad/s and the estimator's units).

    Returns
    -------
    ndarray of complex, shape (nq + nv + dim_x,)

    Raises
    ------
    TypeError
        When the controller has no estimator state (use :func:`era_eigenvalues`).
    """
    rt = runtime_for(scenario)
    plant = copy.deepcopy(rt.plant)
    m, d, arm = plant.model, plant.data, plant.arm
    ctrl = make_controller(controller.target, controller.param_dict)
    theta0 = np.array(rt.ref[0, 0])
    ref = np.zeros_like(rt.ref[0])
    ref[0] = theta0
    plant.reset(theta0)
    ctx = Context(nominal=copy.deepcopy(rt.nominal), dt=plant.dt, layout=plant.layout, n_joints=arm.n,
                  rng=np.random.default_rng(0), n_steps=int(settle / plant.dt) + 10, ref0=ref.copy(),
                  identify=lambda: rt.identification().shaping)
    ctrl.reset(ctx)
    if getattr(ctrl, "ekf", None) is None:
        raise TypeError(f"controller {controller.name!r} has no estimator state to linearise")
    nq, nv = m.nq, m.nv

    def one_step(c) -> None:
        y = plant.measure()
        u = c.step(0.0, y, ref)
        d.ctrl[:] = u
        mujoco.mj_step(m, d, plant.n_sub)

    for _ in range(int(round(settle / plant.dt))):
        one_step(ctrl)
    z0 = np.r_[d.qpos, d.qvel, ctrl.ekf.x[0]]
    snapshot = _copies_of(copy.deepcopy(ctrl))

    def phi(z: np.ndarray) -> np.ndarray:
        c = snapshot()
        d.qpos[:] = z[:nq]
        d.qvel[:] = z[nq:nq + nv]
        d.time = 0.0
        c.ekf.x = z[None, nq + nv:].copy()
        one_step(c)
        return np.r_[d.qpos, d.qvel, c.ekf.x[0]]

    dim = len(z0)
    J = np.empty((dim, dim))
    for j in range(dim):
        e = np.zeros(dim)
        e[j] = h
        J[:, j] = (phi(z0 + e) - phi(z0 - e)) / (2 * h)
    mu = np.linalg.eigvals(J).astype(complex)
    return _sorted(np.log(mu) / plant.dt)


@dataclass(frozen=True)
class EraResult:
    """The ERA realisation of a closed loop at rest.

    Attributes
    ----------
    eigenvalues : ndarray of complex, shape (order,)
        Continuous-time equivalents ``log(mu) / (s dt)`` (1/s), largest real part first.
    order : int
        Realised order: singular values of H0 above ``rtol`` times the largest.
    singular_values : ndarray, shape (k,)
        The singular values of H0 relative to the largest (the order shows as the drop).
    nonlinearity : float
        Largest departure of the responses from linear ones, relative to the response: of the
        responses to ``+-h`` from mirror images, and of those to ``+-4h`` from four times those to
        ``+-h`` (over the first fifth of the horizon); O(h) for a smooth loop.
    drift : float
        Largest change of the unperturbed plant state over the horizon (rad, rad/s): 0 at rest.
    sample_period : float
        Time between the Markov parameters, ``s dt`` (s).
    """

    eigenvalues: np.ndarray
    order: int
    singular_values: np.ndarray
    nonlinearity: float
    drift: float
    sample_period: float


def era_eigenvalues(scenario: Scenario, controller: ControllerSpec, *, settle: float = 3.0,
                    horizon: float = 1.5, sample_period: float = 0.005, h: float = 1e-6, rtol: float = 1e-7,
                    max_nonlinearity: float = 1e-3, max_drift: float = 1e-4) -> EraResult:
    """Closed-loop eigenvalues at rest of any controller, by the Eigensystem Realization Algorithm.

    Parameters
    ----------
    scenario : Scenario
        Plant, nominal model and rates (the reference is held at its start).
    controller : ControllerSpec
        Any controller; its internal state is never read.
    settle : float
        Time the loop runs at rest before it is perturbed (s), so that estimators settle.
    horizon : float
        Length of each perturbation response (s); long enough for the dominant modes to show.
    sample_period : float
        Time between Markov parameters (s), rounded to whole control periods; the realised modes are
        resolved up to ``pi / sample_period`` rad/s (faster ones decay within a few samples).
    h : float
        Perturbation of each plant coordinate (rad or rad/s).
    rtol : float
        Singular values of the Hankel matrix below ``rtol`` times the largest are noise (the
        finite differences are good to about 1e-10 relative).
    max_nonlinearity, max_drift : float
        Limits of :attr:`EraResult.nonlinearity` and :attr:`EraResult.drift` beyond which the loop
        is not linearisable at rest (not smooth; not at rest).

    Returns
    -------
    EraResult

    Raises
    ------
    NotLinearisable
        The controller fails at reset or near rest, the loop diverges, the controller cannot be
        deep-copied, or the loop is not smooth or not at rest.
    """
    loop = _RestLoop(scenario, controller, settle)
    dt = loop.plant.dt
    stride = max(1, int(round(sample_period / dt)))
    n_samples = max(4, int(round(horizon / (stride * dt))))
    n_steps = n_samples * stride
    x0 = loop.x0
    nx = len(x0)
    _, rest = loop.run(loop.controller, x0, n_steps)
    drift = float(np.abs(rest - x0).max())
    if not drift <= max_drift:
        raise NotLinearisable(f"the loop is not at rest after {loop.n_settle * dt:g} s: its state moves by "
                              f"{drift:.2g} over {n_steps * dt:g} s")
    # Markov parameters Y[j] = C A^(stride j) B, shape (n_samples + 1, nx, nx); Y[0] = I.
    Y = np.empty((n_samples + 1, nx, nx))
    Y[0] = np.eye(nx)
    nonlinearity = 0.0
    n_check = max(stride, n_steps // 5)     # a kink shows at once: check the start of each response
    for j in range(nx):
        e = np.zeros(nx)
        e[j] = h
        _, xp = loop.run(loop.controller, x0 + e, n_steps)
        _, xm = loop.run(loop.controller, x0 - e, n_steps)
        diff = xp - xm
        Y[1:, :, j] = diff[stride - 1::stride] / (2 * h)
        scale = np.abs(diff).max()
        if scale == 0:
            continue
        # A smooth loop answers +-h with mirror images (even-order terms O(h)) and 4h with four times
        # the answer to h (odd-order terms O(h^2)); a relay, a dead band or a switch does neither.
        _, xp4 = loop.run(loop.controller, x0 + 4 * e, n_check)
        _, xm4 = loop.run(loop.controller, x0 - 4 * e, n_check)
        nonlinearity = max(nonlinearity, float(np.abs(xp + xm - 2 * rest).max() / scale),
                           float(np.abs((xp4 - xm4) / 4 - diff[:n_check]).max() / scale))
    if not nonlinearity <= max_nonlinearity:
        raise NotLinearisable(f"the loop is not smooth at rest: its responses to perturbations of {h:g} and "
                              f"{4 * h:g} depart from linear ones by {nonlinearity:.1%}")
    r = n_samples // 2                   # block rows = block columns
    # the block Hankel matrices H0[i, k] = Y[i + k], H1[i, k] = Y[i + k + 1] (blocks nx x nx), by one
    # gather (np.block of r x r blocks: the same matrix, ten times slower)
    ik = np.add.outer(np.arange(r), np.arange(r))
    H0, H1 = (Y[ik + s].transpose(0, 2, 1, 3).reshape(r * nx, r * nx) for s in (0, 1))
    U, S, Vt = np.linalg.svd(H0)
    rel = S / S[0]
    order = int(np.sum(rel > rtol))
    root = np.diag(S[:order] ** -0.5)
    A = root @ U[:, :order].T @ H1 @ Vt[:order].T @ root
    mu = np.linalg.eigvals(A).astype(complex)
    lam = np.log(mu) / (stride * dt)
    return EraResult(_sorted(lam), order, rel[:max(order + 4, 12)], nonlinearity, drift, stride * dt)


@dataclass(frozen=True)
class LoopModes:
    """The closed-loop eigenvalues of one controller in one scenario, or why there are none.

    Attributes
    ----------
    method : str
        ``"jacobian"``, ``"era"`` or ``"skipped"``.
    eigenvalues : ndarray of complex, shape (k,)
        1/s, largest real part first; empty when skipped.
    reason : str
        Why the controller was skipped (empty otherwise).
    order : int or None
        The ERA's realised order.
    """

    method: str
    eigenvalues: np.ndarray
    reason: str = ""
    order: int | None = None

    def to_json(self) -> dict:
        """Plain numbers for analysis.json: eigenvalues as ``[re, im]`` pairs in 1/s."""
        out: dict = {"method": self.method,
                     "eigenvalues": [[float(z.real), float(z.imag)] for z in self.eigenvalues]}
        if self.order is not None:
            out["order"] = self.order
        if self.reason:
            out["reason"] = self.reason
        return out


def loop_modes(scenario: Scenario, controller: ControllerSpec, settle: float = 1.0, **era_options) -> LoopModes:
    """The closed-loop eigenvalues of ``controller`` at rest by the best method that applies.

    The exact Jacobian for estimator-based controllers, the ERA for every other; a controller that
    cannot be linearised is ``skipped`` with the reason. Never raises for a controller's fault.

    Parameters
    ----------
    settle : float
        Time the loop runs at rest first (s).
    **era_options
        Passed to :func:`era_eigenvalues`.
    """
    try:
        probe = _RestLoop(scenario, controller, 0.0).controller
        if getattr(probe, "ekf", None) is not None:
            return LoopModes("jacobian", closed_loop_eigenvalues(scenario, controller, settle=settle))
        res = era_eigenvalues(scenario, controller, settle=settle, **era_options)
        return LoopModes("era", res.eigenvalues, order=res.order)
    except NotLinearisable as exc:
        return LoopModes("skipped", np.zeros(0, dtype=complex), reason=str(exc))
    except Exception as exc:  # noqa: BLE001  (an analysis that fails is reported, not fatal)
        return LoopModes("skipped", np.zeros(0, dtype=complex), reason=f"{type(exc).__name__}: {exc}")


def dominant_modes(lam: np.ndarray, k: int = 4) -> list[str]:
    """The ``k`` eigenvalues with the largest real part as text, one per conjugate pair."""
    from .report.labels import format_eigenvalues

    return format_eigenvalues(np.asarray(lam, dtype=complex), k)
