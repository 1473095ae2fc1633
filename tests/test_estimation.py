"""Estimation: discretisation against scipy's expm and Van Loan, the lean EKF update against
filterpy's stock update (tests/oracles.py), the EKF against the steady-state discrete Kalman filter (scipy DARE,
python-control dlqe) and its consistency on simulated data (NEES / NIS), the process Jacobians
against closed forms and finite differences, the shaping filter's validation, files and spectrum,
and the dirty derivative's frequency response."""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.stats
from filterpy.kalman import ExtendedKalmanFilter

from flexbench.arm import ArmOverrides
from flexbench.errors import IdentificationError
from flexbench.estimation import DirtyDerivative, ShapingFilter, discretize
from flexbench.estimation.ekf import BatchEKF
from flexbench.estimation.process import ElasticInput, ElasticProcess, RigidInput, RigidShapingProcess
from flexbench.estimation.shaping import fast_transfer, model_psd
from flexbench.nominal import NominalBatch, NominalModel

from oracles import ContinuousDiscreteEKF
from single_link_params import ALPHA0, ALPHA1, B_L, B_M, BETA0, C_G, J_L, J_M


# -- discretize ---------------------------------------------------------------------------------------


def van_loan(A, S, dt):
    """F, Gamma from exp([[A, I], [0, 0]] dt), Q_d by Van Loan: exp([[-A, S], [0, A^T]] dt)."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:] = A * dt, np.eye(n) * dt
    E = scipy.linalg.expm(M)
    C = np.zeros((2 * n, 2 * n))
    C[:n, :n], C[:n, n:], C[n:, n:] = -A * dt, S * dt, A.T * dt
    V = scipy.linalg.expm(C)
    F = V[n:, n:].T
    return E[:n, :n], E[:n, n:], F @ V[:n, n:]


def _random_system(rng, n, scale, stiff=False):
    A = rng.normal(size=(n, n)) * scale
    if stiff:
        A -= np.diag(rng.uniform(0.5, 1.0, n)) * scale * 20     # fast stable modes
    G = rng.normal(size=(n, n))
    return A, G @ G.T + 0.1 * np.eye(n)


def _rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def q_truncation_bound(A, dt):
    """Relative truncation bound of discretize's 4th-order Q_d series after its halvings:
    sum_{k>=4} (2a)^k / (k+1)!, a = ||A h||_1 at the step h actually summed (||[[A, I]] h|| <= 0.5)."""
    n = A.shape[0]
    h = dt
    while np.abs(np.block([[A * h, np.eye(n) * h], [np.zeros((n, 2 * n))]])).sum(axis=0).max() > 0.5:
        h /= 2
    x = 2 * np.abs(A * h).sum(axis=0).max()
    return sum(x**k / math.factorial(k + 1) for k in range(4, 30))


@pytest.mark.parametrize("n", [1, 2, 4])
@pytest.mark.parametrize("scale,stiff", [(0.5, False), (5.0, False), (50.0, False), (40.0, True), (500.0, True)])
def test_discretize_matches_expm_and_van_loan(n, scale, stiff):
    rng = np.random.default_rng(int(scale * 10) + n + 100 * stiff)
    dt = 1e-3
    A, S = _random_system(rng, n, scale, stiff)
    F, Gamma, Q = discretize(A, S, dt)
    F_r, G_r, Q_r = van_loan(A, S, dt)
    assert _rel(F, F_r) < 1e-12
    assert _rel(Gamma, G_r) < 1e-12
    # Q_d: a 4th-order series; relative truncation O(||A h||^4 / 120) at the halved step h
    bound = q_truncation_bound(A, dt)
    err = _rel(Q, Q_r)
    assert err < max(2 * bound, 1e-12), (err, bound)
    assert err < (1e-9 if np.abs(A).max() * dt < 0.01 else 5e-3), err     # measured <= 2.5e-3
    np.testing.assert_allclose(Q, Q.T, rtol=1e-14, atol=0)
    assert np.all(np.linalg.eigvalsh(0.5 * (Q + Q.T)) > 0)


def test_discretize_small_norm_is_very_accurate():
    rng = np.random.default_rng(1)
    A, S = _random_system(rng, 3, 1.0)
    F, Gamma, Q = discretize(A, S, 1e-3)
    F_r, G_r, Q_r = van_loan(A, S, 1e-3)
    assert _rel(F, F_r) < 1e-14 and _rel(Gamma, G_r) < 1e-14 and _rel(Q, Q_r) < 1e-12


def test_discretize_long_step_halving():
    # norm * dt >> 0.5: halving and doubling back must still be exact for F and Gamma
    A = np.array([[0.0, 1.0], [-400.0, -2.0]])   # 20 rad/s oscillator
    S = np.diag([0.0, 3.0])
    for dt in (0.01, 0.1, 0.7):
        F, Gamma, Q = discretize(A, S, dt)
        F_r, G_r, Q_r = van_loan(A, S, dt)
        assert _rel(F, F_r) < 1e-11 and _rel(Gamma, G_r) < 1e-11
        assert _rel(Q, Q_r) < max(2 * q_truncation_bound(A, dt), 1e-12)


def test_discretize_zero_matrix():
    F, Gamma, Q = discretize(np.zeros((2, 2)), np.eye(2), 0.5)
    np.testing.assert_array_equal(F, np.eye(2))
    np.testing.assert_allclose(Gamma, 0.5 * np.eye(2), rtol=1e-15)
    np.testing.assert_allclose(Q, 0.5 * np.eye(2), rtol=1e-15)


def test_discretize_a_stack_row_by_row():
    """A stack (B, n, n) whose rows need different numbers of halvings and terms: each row is exactly
    (bit for bit) its own discretisation, so an episode's filter does not depend on its batch."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 4, 4)) * np.array([1e-3, 1.0, 1.0, 30.0, 900.0, 0.0])[:, None, None]
    S = np.einsum("bij,bkj->bik", A, A) + np.eye(4)
    for dt in (1e-3, 0.1):
        F, Gamma, Q = discretize(A, S, dt)
        for b in range(len(A)):
            for got, want in zip((F[b], Gamma[b], Q[b]), discretize(A[b], S[b], dt)):
                np.testing.assert_array_equal(got, want)
        F_r, G_r, _ = van_loan(A[4], S[4], dt)
        assert _rel(F[4], F_r) < 1e-11 and _rel(Gamma[4], G_r) < 1e-11


# -- a tiny linear process ------------------------------------------------------------------------------


class LinearProcess:
    """x' = A x + G w: a damped oscillator (or any LTI system)."""

    def __init__(self, A, G, S):
        self.A = np.asarray(A, float)
        self.dim = self.A.shape[0]
        self.noise_input = np.asarray(G, float)
        self.noise_intensity = np.asarray(S, float)

    def derivative(self, x, u):
        return self.A @ x

    def jacobian(self, x, u):
        return self.A.copy()


class PendulumProcess:
    """A nonlinear 2-state process (pendulum), for the predict checks."""

    dim = 2
    noise_input = np.array([[0.0], [1.0]])
    noise_intensity = np.array([[0.5]])

    def derivative(self, x, u):
        return np.array([x[1], -9.0 * math.sin(x[0]) - 0.3 * x[1] + u])

    def jacobian(self, x, u):
        return np.array([[0.0, 1.0], [-9.0 * math.cos(x[0]), -0.3]])


def oscillator(w=6.0, z=0.1, q=2.0):
    A = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    return LinearProcess(A, np.array([[0.0], [1.0]]), np.array([[q]]))


def _spd(rng, n):
    M = rng.normal(size=(n, n))
    return M @ M.T + 0.5 * np.eye(n)


# -- the controllers' EKF (BatchEKF) against filterpy's stock EKF (tests/oracles.py) ----------------------


class Batched:
    """A process of one episode as a BatchProcess of B = 1 (for BatchEKF)."""

    def __init__(self, proc):
        self.proc = proc
        self.dim = proc.dim
        self.noise_input = proc.noise_input
        self.noise_intensity = proc.noise_intensity[None]

    def derivative(self, x, u):
        return self.proc.derivative(x[0], u)[None]

    def jacobian(self, x, u):
        return self.proc.jacobian(x[0], u)[None]


def one_episode_ekf(proc, H, R, dt, x0, P0, jacobian_period=50):
    """The controllers' filter (BatchEKF) on one episode."""
    return BatchEKF(Batched(proc), H, np.asarray(R)[None], dt, np.asarray(x0)[None], np.asarray(P0)[None],
                    jacobian_period)


H_CASES = {
    "select-1": np.array([[1.0, 0.0, 0.0, 0.0]]),
    "select-2": np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]),
    "select-2-unordered": np.array([[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 0.0]]),
    "select-3": np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]),
    "general-1": np.array([[1.0, 0.5, 0.0, -0.2]]),
    "general-2": np.array([[1.0, 0.0, 0.3, 0.0], [0.0, 2.0, 0.0, 1.0]]),
}


@pytest.mark.parametrize("case", list(H_CASES))
def test_lean_update_equals_filterpy_stock(case):
    """BatchEKF's update (specialised to selections, closed-form 2 x 2 inverse) equals filterpy's
    stock Joseph-form update and the textbook Kalman update written out here."""
    H = H_CASES[case]
    rng = np.random.default_rng(len(case))
    A = rng.normal(size=(4, 4))
    proc = LinearProcess(A, np.eye(4), np.eye(4) * 0.1)
    dz = H.shape[0]
    R = _spd(rng, dz) * 1e-2
    for trial in range(3):
        x0, P0 = rng.normal(size=4), _spd(rng, 4)
        lean = one_episode_ekf(proc, H, R, 1e-2, x0, P0)
        stock = ContinuousDiscreteEKF(proc, H, R, 1e-2, x0, P0)
        z = rng.normal(size=dz)
        y_lean = lean.correct(z[None])[0]
        y_stock = stock.correct(z)
        for a, b, what in ((lean.x[0], stock.x[:, 0], "x"), (lean.P[0], stock.P, "P"), (lean.K[0], stock.K, "K"),
                           (lean.S[0], stock.S, "S"), (y_lean, y_stock, "y")):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(b).max()), err_msg=what)
        assert lean.x.shape == (1, 4) and y_lean.shape == (dz,)
        # the textbook Kalman update, written out here
        S = H @ P0 @ H.T + R
        K = P0 @ H.T @ np.linalg.inv(S)
        np.testing.assert_allclose(lean.x[0], x0 + K @ (z - H @ x0), rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(lean.P[0], (np.eye(4) - K @ H) @ P0, rtol=1e-10, atol=1e-12)


def test_lean_update_sequence_equals_stock_over_many_steps():
    proc = oscillator()
    H = np.array([[1.0, 0.0]])
    R = np.array([[1e-4]])
    lean = one_episode_ekf(proc, H, R, 1e-3, np.zeros(2), np.eye(2) * 0.1, jacobian_period=7)
    stock = ContinuousDiscreteEKF(proc, H, R, 1e-3, np.zeros(2), np.eye(2) * 0.1, jacobian_period=7)
    rng = np.random.default_rng(2)
    for _ in range(300):
        z = rng.normal(size=1) * 1e-2
        lean.correct(z[None])
        stock.correct(z)
        lean.propagate(None)
        stock.propagate(None)
    np.testing.assert_allclose(lean.x[0], stock.x[:, 0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(lean.P[0], stock.P, rtol=1e-9, atol=1e-15)


def test_predict_is_the_local_linearisation(monkeypatch):
    """One predict of the controllers' filter and of the filterpy reference: x + Gamma f(x) (not
    filterpy's linear F x + B u), F P F^T + Q, close to the true nonlinear flow."""
    def trap(*a, **k):
        raise AssertionError("predict_update must never be called")

    monkeypatch.setattr(ExtendedKalmanFilter, "predict_update", trap)
    proc = PendulumProcess()
    dt = 0.01
    x0 = np.array([1.2, -0.5])
    P0 = np.diag([0.1, 0.2])
    H, R = np.array([[1.0, 0.0]]), np.array([[1e-3]])
    ref = ContinuousDiscreteEKF(proc, H, R, dt, x0, P0, jacobian_period=1)
    ekf = one_episode_ekf(proc, H, R, dt, x0, P0, jacobian_period=1)
    u = 0.7
    ref.propagate(u)
    ekf.propagate(u)
    A = proc.jacobian(x0, u)
    F, Gamma, Q = discretize(A, proc.noise_input @ proc.noise_intensity @ proc.noise_input.T, dt)
    for x, P in ((ref.x[:, 0], ref.P), (ekf.x[0], ekf.P[0])):
        np.testing.assert_allclose(x, x0 + Gamma @ proc.derivative(x0, u), rtol=1e-13)
        assert np.abs(x - F @ x0).max() > 1e-3
        np.testing.assert_allclose(P, F @ P0 @ F.T + Q, rtol=1e-12)
    np.testing.assert_allclose(ref.x_prior, ref.x)
    # and close to the true nonlinear flow over one step (local linearisation is 2nd-order accurate)
    sol = scipy.integrate.solve_ivp(lambda t, x: proc.derivative(x, u), (0, dt), x0, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ekf.x[0], sol.y[:, -1], atol=1e-6)


def test_jacobian_period_holds_linearisation():
    proc = PendulumProcess()
    ekf = one_episode_ekf(proc, np.array([[1.0, 0.0]]), np.array([[1e-3]]), 0.01, np.array([0.3, 0.0]),
                          np.eye(2) * 0.1, jacobian_period=3)
    Fs = []
    for _ in range(6):
        ekf.propagate(0.0)
        Fs.append(ekf.F.copy())
    np.testing.assert_array_equal(Fs[0], Fs[1])
    np.testing.assert_array_equal(Fs[0], Fs[2])
    assert not np.array_equal(Fs[2], Fs[3])      # refreshed at the 4th sample
    np.testing.assert_array_equal(Fs[3], Fs[5])


# -- known case: LTI process --------------------------------------------------------------------------


@pytest.mark.parametrize("w,z,q,r,dt", [(6.0, 0.1, 2.0, 1e-4, 1e-3), (20.0, 0.03, 50.0, 1e-6, 1e-3),
                                        (2.0, 0.5, 1.0, 1e-2, 1e-2)])
def test_ekf_covariance_converges_to_steady_state_kalman(w, z, q, r, dt):
    proc = oscillator(w, z, q)
    H = np.array([[1.0, 0.0]])
    R = np.array([[r]])
    F_r, _, Q_r = van_loan(proc.A, proc.noise_input @ proc.noise_intensity @ proc.noise_input.T, dt)
    P_prior = scipy.linalg.solve_discrete_are(F_r.T, H.T, Q_r, R)
    L, P_dlqe, _ = control.dlqe(F_r, np.eye(2), H, Q_r, R)
    np.testing.assert_allclose(P_dlqe, P_prior, rtol=1e-8)
    K_ss = P_prior @ H.T / (H @ P_prior @ H.T + R)
    P_post = P_prior - K_ss @ H @ P_prior
    ekf = one_episode_ekf(proc, H, R, dt, np.zeros(2), np.eye(2), jacobian_period=50)
    K_prev = None
    for _ in range(200000):
        ekf.correct(np.zeros((1, 1)))
        if K_prev is not None and np.allclose(ekf.K[0], K_prev, rtol=1e-13, atol=0):
            break
        K_prev = ekf.K[0].copy()
        ekf.propagate(None)
    else:
        pytest.fail("the Riccati recursion did not settle")
    # the EKF's Q_d is the 4th-order series: agreement to its truncation (measured <= 1.8e-6)
    tol = 1e-5
    np.testing.assert_allclose(ekf.P[0], P_post, rtol=tol)
    np.testing.assert_allclose(ekf.K[0], K_ss, rtol=tol)
    ekf.propagate(None)
    np.testing.assert_allclose(ekf.P[0], P_prior, rtol=tol)
    # dlqe's L is the predictor gain F K
    np.testing.assert_allclose(np.asarray(L), F_r @ K_ss, rtol=tol)


def test_ekf_is_consistent_on_simulated_data():
    """Estimation errors on a simulated oscillator match the filter's covariance: NEES averages 2
    (the state dimension) and the normalised innovations are chi-square(1) distributed."""
    w, z, q, r, dt = 8.0, 0.05, 20.0, 1e-4, 1e-3
    proc = oscillator(w, z, q)
    H = np.array([[1.0, 0.0]])
    R = np.array([[r]])
    F_r, _, Q_r = van_loan(proc.A, proc.noise_input @ proc.noise_intensity @ proc.noise_input.T, dt)
    rng = np.random.default_rng(12345)
    N, runs = 2000, 12
    Lq = np.linalg.cholesky(Q_r)
    nees, nis = [], []
    for _ in range(runs):
        P0 = np.diag([1e-3, 1e-1])
        x = rng.multivariate_normal(np.zeros(2), P0)
        ekf = one_episode_ekf(proc, H, R, dt, np.zeros(2), P0, jacobian_period=100)
        for k in range(N):
            zk = H @ x + math.sqrt(r) * rng.standard_normal(1)
            innov = ekf.correct(zk[None])[0]
            nis.append(float(innov @ np.linalg.solve(ekf.S[0], innov)))
            err = x - ekf.state[0]
            nees.append(float(err @ np.linalg.solve(ekf.P[0], err)))
            ekf.propagate(None)
            x = F_r @ x + Lq @ rng.standard_normal(2)
    nees, nis = np.array(nees), np.array(nis)
    # NIS is white for the optimal filter: the sum is chi-square with N runs dof (99.9 % band)
    dof = nis.size
    lo, hi = scipy.stats.chi2.ppf([0.0005, 0.9995], dof)
    assert lo < nis.sum() < hi, (nis.mean(), lo / dof, hi / dof)
    # NEES is correlated in time; a looser band on its mean around dim_x = 2
    assert 1.85 < nees.mean() < 2.15, nees.mean()
    # and its distribution is chi-square(2): the fraction beyond the 95 % point is ~5 %
    frac = np.mean(nees > scipy.stats.chi2.ppf(0.95, 2))
    assert 0.035 < frac < 0.065, frac


# -- the batched EKF against filterpy, step by step ----------------------------------------------------


class One:
    """Episode ``b`` of a batched process, with per-episode shapes (for filterpy's EKF)."""

    def __init__(self, proc, b=0):
        self.proc, self.b = proc, b
        self.dim = proc.dim
        self.noise_input = proc.noise_input
        self.noise_intensity = proc.noise_intensity[b]

    def _x(self, x):
        X = np.zeros((self.proc.noise_intensity.shape[0], self.dim))
        X[self.b] = x
        return X

    def _u(self, u):
        B = self.proc.noise_intensity.shape[0]
        fields = {k: (None if v is None else np.repeat(np.atleast_2d(v), B, axis=0))
                  for k, v in vars(u).items()}
        return type(u)(**fields)

    def derivative(self, x, u):
        return self.proc.derivative(self._x(x), self._u(u))[self.b]

    def jacobian(self, x, u):
        return self.proc.jacobian(self._x(x), self._u(u))[self.b]


@pytest.mark.parametrize("kind", ["rigid", "stochastic", "composite-theta", "composite-theta+phi"])
def test_batched_ekf_equals_filterpy_step_by_step(kind):
    """Three episodes with different nominal stiffness (and shaping filters, noise levels) in one
    BatchEKF: every row equals filterpy's ExtendedKalmanFilter (tests/oracles.py, filterpy's stock
    update) run alone on that episode, at every predict and every update."""
    models = [NominalModel.build("two_link", ArmOverrides(eps=e)) for e in (0.01, 0.02, 0.006)]
    nb = NominalBatch(models)
    n, B = 2, 3
    rng = np.random.default_rng(21)
    if kind == "rigid":
        proc = RigidShapingProcess(nb, None, 1e-3)
        H = np.hstack([np.eye(n), np.zeros((n, n))])
    elif kind == "stochastic":
        sfs = [ShapingFilter((12.0 + b, 39.0), (0.03, 0.016 + 0.01 * b), (0.05, 1e4), (54.0, 2500.0 - b))
               for b in range(B)]
        proc = RigidShapingProcess(nb, sfs, 1e-6)
        H = np.hstack([np.eye(n), np.zeros((n, 3 * n))])
    else:
        proc = ElasticProcess(nb, 1e-6, 1e-6)
        H = np.hstack([np.eye(n), np.zeros((n, 3 * n))])
        if kind.endswith("+phi"):
            H = np.vstack([H, np.hstack([np.zeros((n, 2 * n)), np.eye(n), np.zeros((n, n))])])
    dim, dz = proc.dim, H.shape[0]
    R = np.stack([np.eye(dz) * s**2 for s in (1e-4, 3e-4, 1e-3)])
    x0 = rng.normal(size=(B, dim)) * 0.1
    P0 = np.stack([np.eye(dim) * 1e-3 * (b + 1) for b in range(B)])
    dt = 1e-3
    batch = BatchEKF(proc, H, R, dt, x0, P0, jacobian_period=7)
    refs = [ContinuousDiscreteEKF(One(proc, b), H, R[b], dt, x0[b], P0[b], jacobian_period=7)
            for b in range(B)]
    for k in range(60):
        z = batch.x @ H.T + rng.normal(size=(B, dz)) * 1e-3
        y = batch.correct(z)
        for b, ref in enumerate(refs):
            yb = ref.correct(z[b])
            np.testing.assert_allclose(y[b], yb, rtol=1e-9, atol=1e-10)
            np.testing.assert_allclose(batch.x[b], ref.x[:, 0], rtol=1e-9, atol=1e-10)
            np.testing.assert_allclose(batch.P[b], ref.P, rtol=1e-8, atol=1e-10 * np.abs(ref.P).max())
        if kind == "rigid" or kind == "stochastic":
            u = RigidInput(rng.normal(size=(B, n)), rng.normal(size=(B, n)))
        else:
            u = ElasticInput(rng.normal(size=(B, n)))
        batch.propagate(u)
        for b, ref in enumerate(refs):
            ub = type(u)(**{f: (None if v is None else v[b]) for f, v in vars(u).items()})
            ref.propagate(ub)
            np.testing.assert_allclose(batch.x[b], ref.x[:, 0], rtol=1e-9, atol=1e-10)
            np.testing.assert_allclose(batch.P[b], ref.P, rtol=1e-8, atol=1e-10 * np.abs(ref.P).max())
    # the rows really are different filters
    assert np.abs(batch.P[0] - batch.P[2]).max() > 1e-6


# -- process Jacobians -----------------------------------------------------------------------------------


def _central_jacobian(f, x, h):
    cols = []
    for j in range(len(x)):
        e = np.zeros(len(x))
        e[j] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.array(cols).T


@pytest.mark.parametrize("theta,theta_dot,tau", [(0.0, 0.0, 0.0), (0.7, -1.3, 2.0), (2.5, 0.4, -5.0),
                                                 (-1.9, 3.0, 10.0)])
def test_rigid_shaping_jacobian_single_link_closed_form(single, theta, theta_dot, tau):
    sf = ShapingFilter((19.0,), (0.03,), (50.0,), (80.0,))
    batched = RigidShapingProcess(NominalBatch([single]), [sf], 1e-3)
    proc = One(batched)
    x = np.array([theta, theta_dot, 0.2, -3.0])
    u = RigidInput(np.array([tau]), np.array([0.5]))
    A = proc.jacobian(x, u)
    np.testing.assert_allclose(A[1, :2], [ALPHA1 * math.cos(theta), ALPHA0], atol=1e-5)
    # the rest of (24): kinematics, xi in theta'', the shaping filter
    expected = np.array([[0, 1, 0, 0],
                         [np.nan, np.nan, 1, 0],
                         [0, 0, 0, 1],
                         [0, 0, -19.0**2, -2 * 0.03 * 19.0]])
    mask = ~np.isnan(expected)
    np.testing.assert_allclose(A[mask], expected[mask], rtol=1e-14)
    # the derivative itself is the closed form of Section V plus xi
    f = proc.derivative(x, u)
    acc = ALPHA0 * theta_dot + ALPHA1 * math.sin(theta) + BETA0 * tau
    np.testing.assert_allclose(f, [theta_dot, acc + 0.2, -3.0, -19.0**2 * 0.2 + 2 * 0.03 * 19.0 * 3.0 + 80.0 * 0.5],
                               rtol=1e-12, atol=1e-12)
    # given accel is used as is
    f2 = batched.derivative(x[None], RigidInput(np.array([[tau]]), np.array([[0.5]]), accel=np.array([[7.0]])))[0]
    assert f2[1] == pytest.approx(7.2, rel=1e-14)


@pytest.mark.parametrize("theta,theta_dot,tau", [(0.0, 0.0, 0.0), (0.3, 0.0, 1.4), (0.7, -1.3, 2.0),
                                                 (2.5, 0.4, -5.0), (-1.9, 3.0, 10.0)])
def test_nominal_rigid_jacobian_is_the_batch_scheme_and_the_closed_form(single, two, theta, theta_dot, tau):
    """One finite-difference scheme: NominalModel's Jacobian (the identification's) is NominalBatch's,
    and on the single link it is the closed form da/d(theta, theta') = [ALPHA1 cos theta, ALPHA0]
    (measured <= 4e-11; MuJoCo's forward differences, the scheme before, were off by up to 1.6e-8)."""
    J = single.rigid_acceleration_jacobian(np.array([theta]), np.array([theta_dot]), np.array([tau]))
    np.testing.assert_allclose(J[0], [ALPHA1 * math.cos(theta), ALPHA0], rtol=0, atol=2e-10)
    x = np.array([theta, -0.5 * theta]), np.array([theta_dot, 1.0]), np.array([tau, -tau])
    np.testing.assert_array_equal(two.rigid_acceleration_jacobian(*x),
                                  NominalBatch([two]).rigid_acceleration_jacobian(*(v[None] for v in x))[0])
    np.testing.assert_array_equal(two.link_acceleration_jacobian(*x),
                                  NominalBatch([two]).link_acceleration_jacobian(*(v[None] for v in x))[0])


def test_rigid_process_without_shaping(single):
    proc = One(RigidShapingProcess(NominalBatch([single]), None, 2e-3))
    assert proc.dim == 2
    np.testing.assert_array_equal(proc.noise_input, [[0.0], [1.0]])
    np.testing.assert_array_equal(proc.noise_intensity, [[2e-3]])
    A = proc.jacobian(np.array([0.4, 0.1]), RigidInput(np.zeros(1), np.zeros(1)))
    np.testing.assert_allclose(A, [[0, 1], [ALPHA1 * math.cos(0.4), ALPHA0]], atol=1e-5)


def test_rigid_shaping_jacobian_two_link_vs_central_differences(two):
    sf = ShapingFilter((12.0, 39.0), (0.03, 0.016), (0.05, 1e4), (54.0, 2500.0))
    proc = One(RigidShapingProcess(NominalBatch([two]), [sf], 1e-3))
    rng = np.random.default_rng(4)
    for _ in range(4):
        th, thd, tau = rng.uniform(-2, 2, 2), rng.uniform(-2, 2, 2), rng.uniform(-10, 10, 2)
        x = np.r_[th, thd, rng.normal(size=4)]
        u = RigidInput(tau, rng.normal(size=2))
        A = proc.jacobian(x, u)

        def acc(s):
            return two.rigid_acceleration(s[:2], s[2:], tau)

        J = _central_jacobian(acc, np.r_[th, thd], 1e-6)
        np.testing.assert_allclose(A[2:4, :4], J, rtol=1e-4, atol=2e-5 * max(1.0, np.abs(J).max()))
        # the whole Jacobian against differences of the derivative (accel evaluated inside)
        Jf = _central_jacobian(lambda s: proc.derivative(s, u), x, 1e-6)
        np.testing.assert_allclose(A, Jf, rtol=1e-4, atol=2e-5 * max(1.0, np.abs(Jf).max()))


@pytest.mark.parametrize("model", ["single_link", "two_link"])
def test_elastic_process_jacobian_vs_central_differences(model, single, two):
    nom = single if model == "single_link" else two
    n = nom.n
    proc = One(ElasticProcess(NominalBatch([nom]), 1e-6, 1e-6))
    rng = np.random.default_rng(8 + n)
    for _ in range(4):
        th = rng.uniform(-2, 2, n)
        x = np.r_[th, rng.uniform(-2, 2, n), th + rng.uniform(-0.05, 0.05, n), rng.uniform(-2, 2, n)]
        u = ElasticInput(rng.uniform(-10, 10, n))
        A = proc.jacobian(x, u)
        Jf = _central_jacobian(lambda s: proc.derivative(s, u), x, 1e-6)
        scale = np.abs(Jf).max()
        np.testing.assert_allclose(A, Jf, rtol=1e-5, atol=1e-6 * scale)
    if n == 1:
        # the derivative is the single-link ODE
        th, thd, ph, phd = 0.4, -0.3, 0.45, 0.2
        k = 100.0
        f = proc.derivative(np.array([th, thd, ph, phd]), ElasticInput(np.array([3.0])))
        psi = k * (ph - th)
        np.testing.assert_allclose(f, [thd, (psi - B_L * thd - C_G * math.sin(th)) / J_L, phd,
                                       (3.0 - B_M * phd - psi) / J_M], rtol=1e-12)


@pytest.mark.parametrize("kind", ["elastic", "elastic-given-accel", "rigid-shaping", "rigid"])
@pytest.mark.parametrize("model", ["single_link", "two_link"])
def test_affine_form_equals_the_derivative_and_its_propagation(kind, model, single, two):
    # f = L x + E [inputs]: the form BatchEKF propagates in one product, against derivative(); and one
    # propagate() of the fused form against x + Gamma f with the same Gamma, F, Q.
    nom = single if model == "single_link" else two
    n, B = nom.n, 3
    batch = NominalBatch([nom] * B)
    rng = np.random.default_rng(21 + n)
    th = rng.uniform(-2, 2, (B, n))
    if kind.startswith("elastic"):
        proc = ElasticProcess(batch, 1e-6, 1e-6)
        x = np.concatenate([th, rng.uniform(-2, 2, (B, n)), th + rng.uniform(-0.05, 0.05, (B, n)),
                            rng.uniform(-2, 2, (B, n))], axis=1)
        u = ElasticInput(rng.uniform(-10, 10, (B, n)), rng.normal(size=(B, n)) if kind.endswith("accel") else None)
    else:
        sf = [ShapingFilter((12.0,) * n, (0.03,) * n, (50.0,) * n, (80.0,) * n)] * B
        proc = RigidShapingProcess(batch, sf if kind == "rigid-shaping" else None, 1e-3)
        x = np.concatenate([th, rng.uniform(-2, 2, (B, proc.dim - n))], axis=1)
        u = RigidInput(rng.uniform(-10, 10, (B, n)), rng.normal(size=(B, n)))
    v = np.concatenate(proc.inputs(x, u), axis=1)
    f = np.matmul(proc.linear, x[..., None])[..., 0] + np.matmul(proc.input_matrix, v[..., None])[..., 0]
    np.testing.assert_allclose(f, proc.derivative(x, u), rtol=1e-13, atol=1e-12)
    H = np.eye(proc.dim)[:1]
    ekf = BatchEKF(proc, H, np.full((B, 1, 1), 1e-8), 1e-3, x, np.broadcast_to(np.eye(proc.dim) * 1e-4,
                                                                               (B, proc.dim, proc.dim)))
    ekf.propagate(u)
    expected = x + np.matmul(ekf.Gamma, proc.derivative(x, u)[..., None])[..., 0]
    np.testing.assert_allclose(ekf.x, expected, rtol=1e-13, atol=1e-13)


# -- the shaping filter ----------------------------------------------------------------------------------


@pytest.mark.parametrize("kw,match", [
    (dict(omega_n=(0.0,), zeta=(0.1,), q=(1.0,), b=(1.0,)), "omega_n .*must be > 0"),
    (dict(omega_n=(-3.0,), zeta=(0.1,), q=(1.0,), b=(1.0,)), "omega_n .*must be > 0"),
    (dict(omega_n=(10.0,), zeta=(-0.1,), q=(1.0,), b=(1.0,)), "zeta .*must be >= 0"),
    (dict(omega_n=(10.0,), zeta=(0.1,), q=(0.0,), b=(1.0,)), "q .*must be > 0"),
    (dict(omega_n=(10.0,), zeta=(0.1,), q=(-1.0,), b=(1.0,)), "q .*must be > 0"),
    (dict(omega_n=(10.0,), zeta=(0.1,), q=(1.0,), b=(0.0,)), "b .*must be nonzero"),
    (dict(omega_n=(10.0,), zeta=(float("nan"),), q=(1.0,), b=(1.0,)), "zeta .*not finite"),
    (dict(omega_n=(float("inf"),), zeta=(0.1,), q=(1.0,), b=(1.0,)), "omega_n .*not finite"),
    (dict(omega_n=(10.0, 20.0), zeta=(0.1,), q=(1.0, 1.0), b=(1.0, 1.0)), "zeta has 1 values, omega_n has 2"),
    (dict(omega_n=(10.0,), zeta=(0.1,), q=(1.0, 2.0), b=(1.0,)), "q has 2 values, omega_n has 1"),
    (dict(omega_n=(), zeta=(), q=(), b=()), "has 0 values"),
])
def test_shaping_filter_validation(kw, match):
    with pytest.raises(IdentificationError, match=match) as info:
        ShapingFilter(**kw)
    assert "\n" not in str(info.value)


def test_shaping_filter_accepts_scalars():
    sf = ShapingFilter(10.0, 0.2, 3.0, -5.0)      # scalars become 1-tuples
    assert sf.n == 1 and sf.omega_n == (10.0,) and sf.b == (-5.0,)


def test_shaping_filter_scalar_entries_besides_omega_n():
    sf = ShapingFilter((10.0,), 0.2, 3.0, -5.0)
    assert sf.n == 1 and sf.zeta == (0.2,) and sf.q == (3.0,) and sf.b == (-5.0,)


def test_shaping_filter_matrices():
    sf2 = ShapingFilter((10.0, 20.0), (0.1, 0.0), (1.0, 2.0), (3.0, 4.0))
    np.testing.assert_array_equal(sf2.Lambda_a, np.diag([2.0, 0.0]))
    np.testing.assert_array_equal(sf2.Lambda_b, np.diag([100.0, 400.0]))
    np.testing.assert_array_equal(sf2.B, np.diag([3.0, 4.0]))


def test_shaping_filter_round_trip(tmp_path):
    sf = ShapingFilter((19.1, 39.4), (0.029, 0.016), (51.6, 1.3e4), (81.9, -2544.3))
    d = sf.to_dict()
    assert set(d) == {"omega_n", "zeta", "q", "b"} and d["omega_n"] == [19.1, 39.4]
    assert ShapingFilter.from_dict(d) == sf
    p = tmp_path / "identify.json"
    p.write_text(json.dumps(d))
    assert ShapingFilter.from_json(p) == sf
    assert ShapingFilter.from_json(str(p)) == sf
    # numbers instead of lists for one joint, ints accepted
    assert ShapingFilter.from_dict({"omega_n": 19, "zeta": 0.03, "q": 50, "b": 80}) == \
        ShapingFilter((19.0,), (0.03,), (50.0,), (80.0,))


def test_shaping_filter_from_fast_subsystem(single):
    A_b, A_a, B = single.fast_subsystem(np.zeros(1))
    sf = ShapingFilter.from_fast_subsystem(A_b, A_a, B, 7.0)
    k = 100.0
    wn = math.sqrt(k * (1 / J_L + 1 / J_M))
    assert sf.omega_n[0] == pytest.approx(wn, rel=1e-12)
    assert sf.zeta[0] == pytest.approx(B_M / J_M / (2 * wn), rel=1e-12)
    assert sf.b[0] == pytest.approx(k / (J_L * J_M), rel=1e-12) and sf.q == (7.0,)


@pytest.mark.parametrize("content,match", [
    ('{"omega_n": [19.0], "zeta": [0.03], "q": [50.0]}', "missing key 'b'"),
    ('{"zeta": [0.03]}', "missing key 'omega_n'"),
    ('{"omega_n": [19.0], "zeta": [0.03], "q": [NaN], "b": [80.0]}', "q .*not finite"),
    ('{"omega_n": [Infinity], "zeta": [0.03], "q": [1.0], "b": [80.0]}', "omega_n .*not finite"),
    ('{"omega_n": ["19"], "zeta": [0.03], "q": [1.0], "b": [80.0]}', "must be numbers"),
    ('{"omega_n": [true], "zeta": [0.03], "q": [1.0], "b": [80.0]}', "must be numbers"),
    ('{"omega_n": [19.0], "zeta": [0.03], "q": [1.0], "b": [0]}', "b .*must be nonzero"),
    ('[1, 2, 3]', "expected a table"),
    ('{"omega_n": [19.0], "zeta": [0.03], ', "not a readable JSON file"),
    ('', "not a readable JSON file"),
])
def test_shaping_filter_bad_json(tmp_path, content, match):
    p = tmp_path / "identify.json"
    p.write_text(content)
    with pytest.raises(IdentificationError, match=match) as info:
        ShapingFilter.from_json(p)
    msg = str(info.value)
    assert "\n" not in msg and str(p) in msg


def test_shaping_filter_missing_file(tmp_path):
    p = tmp_path / "nope" / "identify.json"
    with pytest.raises(IdentificationError, match="identification file not found") as info:
        ShapingFilter.from_json(p)
    assert str(p) in str(info.value)
    with pytest.raises(IdentificationError, match="is a directory; allowed: a regular file"):
        ShapingFilter.from_json(tmp_path)          # a directory


@pytest.mark.parametrize("wn,zeta,q", [(19.0, 0.03, 50.0), (8.7, 0.066, 2.2), (39.3, 0.016, 1.3e4), (3.0, 0.7, 1.0)])
def test_model_psd_integrates_to_stationary_variance(wn, zeta, q):
    var = q / (4 * zeta * wn**3)
    f_peak = wn / (2 * np.pi)

    def psd(f):
        return model_psd(np.array([f]), wn, zeta, q, np.ones(1))[0]

    pts = [f_peak * (1 + s * zeta) for s in (-3, -1, 0, 1, 3)]
    total = 0.0
    edges = [0.0, *pts, 20 * f_peak]
    for a, b in zip(edges[:-1], edges[1:]):
        total += scipy.integrate.quad(psd, a, b, epsabs=0, epsrel=1e-11, limit=200)[0]
    total += scipy.integrate.quad(psd, 20 * f_peak, np.inf, epsabs=0, epsrel=1e-11)[0]
    assert total == pytest.approx(var, rel=1e-8)
    # and the slow response scales the PSD by |H_slow|^2
    f = np.linspace(0.1, 3 * f_peak, 7)
    H = 0.3 - 0.4j
    np.testing.assert_allclose(model_psd(f, wn, zeta, q, np.full(7, H)),
                               abs(H) ** 2 * model_psd(f, wn, zeta, q, np.ones(7)), rtol=1e-14)
    s = 2j * np.pi * f
    np.testing.assert_allclose(fast_transfer(2 * np.pi * f, wn, zeta), 1 / (s**2 + 2 * zeta * wn * s + wn**2),
                               rtol=1e-14)


# -- dirty derivative ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("cutoff_hz,f_hz,dt", [(50.0, 1.0, 1e-3), (50.0, 10.0, 1e-3), (20.0, 20.0, 1e-3),
                                               (5.0, 0.5, 1e-2)])
def test_dirty_derivative_on_sine(cutoff_hz, f_hz, dt):
    T = 1 / (2 * np.pi * cutoff_hz)
    w = 2 * np.pi * f_hz
    amp = 0.7
    N = int(round((10 * T + 3 / f_hz) / dt)) + 200
    t = np.arange(N) * dt
    x = amp * np.sin(w * t)
    dd = DirtyDerivative(1, dt, cutoff_hz)
    dd.reset(x[:1])
    out = np.array([dd(np.array([xk]))[0] for xk in x])
    # the Tustin discretisation of s / (T s + 1): s -> (2/dt) (z - 1)/(z + 1); at z = e^{j w dt}
    # that is s = j (2/dt) tan(w dt / 2)
    s_w = 1j * (2 / dt) * math.tan(w * dt / 2)
    G = s_w / (T * s_w + 1)
    steady = amp * np.imag(G * np.exp(1j * w * t))
    k0 = int(20 * T / dt) + 1                        # transient e^{-t/T} gone
    np.testing.assert_allclose(out[k0:], steady[k0:], atol=1e-9 * amp * w)
    # the continuous first-order filter: gain w / sqrt(1 + (wT)^2), lag atan(wT)
    Gc = 1j * w / (1j * w * T + 1)
    assert abs(Gc) == pytest.approx(w / math.sqrt(1 + (w * T) ** 2), rel=1e-12)
    cont = amp * np.imag(Gc * np.exp(1j * w * t))
    assert np.abs(out[k0:] - cont[k0:]).max() < 0.02 * amp * w * (1 + (w * dt) ** 2 * 20)


def test_dirty_derivative_basics():
    with pytest.raises(ValueError, match="cutoff_hz"):
        DirtyDerivative(1, 1e-3, 0.0)
    dd = DirtyDerivative(2, 1e-3, 10.0)
    # primes on the first sample: a constant gives zero rate
    for _ in range(5):
        np.testing.assert_array_equal(dd(np.array([0.3, -1.0])), 0.0)
    # a ramp: the rate converges to the slope
    dd = DirtyDerivative(1, 1e-3, 10.0)
    dd.reset(np.zeros(1))
    for k in range(1, 2000):
        r = dd(np.array([2.5 * k * 1e-3]))
    assert r[0] == pytest.approx(2.5, rel=1e-9)
