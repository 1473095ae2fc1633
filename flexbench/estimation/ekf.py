"""A continuous-discrete extended Kalman filter built on filterpy.

The process is continuous, ``x' = f(x, u) + G w`` with white ``w`` of intensity ``S_w``
(``E[w(t) w(s)^T] = S_w delta(t - s)``); measurements are linear and sampled, ``z_k = H x_k + v_k``,
``cov(v_k) = R``. Over one sample the filter linearises the process about the current estimate
(``A = df/dx``) and propagates the mean by the local-linearisation step
``x_{k+1} = x_k + Gamma f(x_k, u_k)`` with ``Gamma = int_0^dt exp(A s) ds`` (exact for linear
processes), the covariance with ``F = exp(A dt)`` and the Van Loan ``Q_d``. ``A``, ``F``,
``Gamma`` and ``Q_d`` are refreshed every ``jacobian_period`` samples: they change slowly at the
control rate, and refreshing costs several model evaluations.

filterpy's own ``predict_x`` is linear; this class overrides it (never call ``predict_update``,
which bypasses ``predict_x``; see docs/api-notes).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
import scipy.linalg
from filterpy.kalman import ExtendedKalmanFilter

__all__ = ["Process", "ContinuousDiscreteEKF", "discretize"]


class Process(Protocol):
    """A continuous-time process model for :class:`ContinuousDiscreteEKF`."""

    #: State dimension.
    dim: int
    #: Noise input matrix G, shape (dim, n_w).
    noise_input: np.ndarray
    #: Noise intensity S_w, shape (n_w, n_w).
    noise_intensity: np.ndarray

    def derivative(self, x: np.ndarray, u: Any) -> np.ndarray:
        """f(x, u), shape (dim,)."""

    def jacobian(self, x: np.ndarray, u: Any) -> np.ndarray:
        """df/dx at (x, u), shape (dim, dim)."""


def discretize(A: np.ndarray, S: np.ndarray, dt: float, rtol: float = 1e-13,
               max_terms: int = 30) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discretise ``x' = A x + w`` (``w`` white, intensity ``S``) over ``dt``.

    Power series, summed until the terms fall below ``rtol`` relative to the sums (``A dt`` is small
    at control rates: a few terms reach machine precision); ``tests/test_estimation.py`` checks them
    against scipy's ``expm`` and the Van Loan method.

    Returns
    -------
    F : ndarray, shape (n, n)
        ``exp(A dt)``.
    Gamma : ndarray, shape (n, n)
        ``int_0^dt exp(A s) ds``.
    Q_d : ndarray, shape (n, n)
        ``int_0^dt exp(A s) S exp(A^T s) ds``.
    """
    n = A.shape[0]
    if np.abs(A).sum(axis=0).max() * dt > 1.0:   # too large for the series: exact block exponentials
        E1 = scipy.linalg.expm(np.block([[A, np.eye(n)], [np.zeros((n, n)), np.zeros((n, n))]]) * dt)
        E2 = scipy.linalg.expm(np.block([[-A, S], [np.zeros((n, n)), A.T]]) * dt)
        Q_d = E2[n:, n:].T @ E2[:n, n:]
        return E1[:n, :n], E1[:n, n:], 0.5 * (Q_d + Q_d.T)
    Adt = A * dt
    term = np.eye(n)              # (A dt)^k / k!
    F = np.eye(n)
    Gamma = np.eye(n) * dt        # dt sum_k (A dt)^k / (k+1)!
    L = np.array(S, dtype=float)  # L^k(S), L(X) = A X + X A^T: the derivatives of the Q integrand
    coef = dt                     # dt^(k+1) / (k+1)!
    Q_d = L * dt
    for k in range(1, max_terms):
        term = term @ Adt / k
        F += term
        Gamma += term * (dt / (k + 1))
        L = A @ L + L @ A.T
        coef *= dt / (k + 1)
        Q_d += coef * L
        if np.abs(term).max() < rtol and coef * np.abs(L).max() <= rtol * np.abs(Q_d).max():
            break
    return F, Gamma, 0.5 * (Q_d + Q_d.T)


class ContinuousDiscreteEKF(ExtendedKalmanFilter):
    """filterpy EKF with a continuous-time nonlinear process and a linear measurement.

    Parameters
    ----------
    process : Process
    H : ndarray, shape (dim_z, dim)
        Measurement matrix.
    R : ndarray, shape (dim_z, dim_z)
        Measurement noise covariance.
    dt : float
        Sample period (s).
    x0 : ndarray, shape (dim,)
    P0 : ndarray, shape (dim, dim)
    jacobian_period : int
        Refresh the linearisation every this many samples.
    stock_update : bool
        Use filterpy's generic ``update`` instead of the specialised linear one (same result, slower).
    """

    def __init__(self, process: Process, H: np.ndarray, R: np.ndarray, dt: float, x0: np.ndarray,
                 P0: np.ndarray, jacobian_period: int = 20, stock_update: bool = False) -> None:
        H = np.atleast_2d(np.asarray(H, dtype=float))
        super().__init__(dim_x=process.dim, dim_z=H.shape[0])
        self.process = process
        self.dt = float(dt)
        self.H = H
        self.R = np.atleast_2d(np.asarray(R, dtype=float))
        self.x = np.asarray(x0, dtype=float).reshape(-1, 1)
        self.P = np.asarray(P0, dtype=float).copy()
        self.jacobian_period = max(1, int(jacobian_period))
        self._S = process.noise_input @ process.noise_intensity @ process.noise_input.T
        self._Gamma = np.eye(process.dim) * dt
        self._count = 0
        self._HJ = lambda x: H   # noqa: E731  (bound once: filterpy calls these every update)
        self._Hx = lambda x: H @ x  # noqa: E731
        self._HT = H.T.copy()
        self.stock_update = stock_update

    def predict_x(self, u: Any = 0) -> None:
        """Propagate the mean over one sample (local linearisation, see module docstring)."""
        x = self.x[:, 0]
        self.x = (x + self._Gamma @ self.process.derivative(x, u)).reshape(-1, 1)

    def relinearize(self, u: Any) -> None:
        """Recompute F, Gamma and Q from the process Jacobian at the current estimate."""
        A = self.process.jacobian(self.x[:, 0], u)
        self.F, self._Gamma, self.Q = discretize(A, self._S, self.dt)

    def propagate(self, u: Any) -> None:
        """Prior for the next sample given the input ``u`` held over this one."""
        if self._count % self.jacobian_period == 0:
            self.relinearize(u)
        self._count += 1
        self.predict(u)

    def correct(self, z: np.ndarray) -> np.ndarray:
        """Posterior given the measurement ``z``, shape (dim_z,); returns the innovation, (dim_z,).

        With ``stock_update`` this is filterpy's ``update``; otherwise the same Joseph-form update,
        specialised to the linear measurement (no per-call Jacobian callbacks, deepcopy of z or
        scipy inverse of a 1x1 matrix). Both set ``x, P, K, S, SI, y, x_post, P_post`` alike
        (tests/test_estimation.py checks they agree).
        """
        if self.stock_update:
            self.update(z.reshape(-1, 1), self._HJ, self._Hx)
            return self.y[:, 0]
        H, R, P = self.H, self.R, self.P
        PHT = P @ self._HT
        S = H @ PHT + R
        SI = 1.0 / S if S.shape == (1, 1) else np.linalg.inv(S)
        K = PHT @ SI
        y = z.reshape(-1, 1) - H @ self.x
        self.x = self.x + K @ y
        I_KH = self._I - K @ H
        self.P = I_KH @ P @ I_KH.T + K @ R @ K.T
        self.K, self.S, self.SI, self.y = K, S, SI, y
        self.x_post = self.x
        self.P_post = self.P
        return y[:, 0]

    @property
    def state(self) -> np.ndarray:
        """The current estimate, shape (dim,) (a view)."""
        return self.x[:, 0]
