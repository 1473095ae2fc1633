"""The continuous-discrete extended Kalman filter of the controllers, for B episodes at once.

:class:`BatchEKF` is the filter every built-in controller uses: B independent filters with a leading
batch axis (B = 1 is one episode). It is tested step by step against filterpy's
``ExtendedKalmanFilter`` run on each episode alone (tests/oracles.py, tests/test_estimation.py).

The process is continuous, ``x' = f(x, u) + G w`` with white ``w`` of intensity ``S_w``
(``E[w(t) w(s)^T] = S_w delta(t - s)``); measurements are linear and sampled, ``z_k = H x_k + v_k``,
``cov(v_k) = R``. Over one sample the filter linearises the process about the current estimate
(``A = df/dx``) and propagates the mean by the local-linearisation step
``x_{k+1} = x_k + Gamma f(x_k, u_k)`` with ``Gamma = int_0^dt exp(A s) ds`` (exact for linear
processes), the covariance with ``F = exp(A dt)`` and the Van Loan ``Q_d``. ``A``, ``F``,
``Gamma`` and ``Q_d`` are refreshed every ``jacobian_period`` samples: they change slowly at the
control rate, and refreshing costs several model evaluations.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from ..arm import fast_index

__all__ = ["BatchProcess", "AffineProcess", "BatchEKF", "discretize", "selection"]

_ADJUGATE_SIGNS = np.array([[1.0, -1.0], [-1.0, 1.0]])   # adj S of a 2 x 2 S is S[::-1, ::-1] times these


class BatchProcess(Protocol):
    """A continuous-time process model of B episodes for :class:`BatchEKF`."""

    #: State dimension.
    dim: int
    #: Noise input matrix G, shape (dim, n_w), the same for every episode.
    noise_input: np.ndarray
    #: Noise intensity S_w per episode, shape (B, n_w, n_w).
    noise_intensity: np.ndarray

    def derivative(self, x: np.ndarray, u: Any) -> np.ndarray:
        """f(x, u), shape (B, dim), for x of shape (B, dim)."""

    def jacobian(self, x: np.ndarray, u: Any) -> np.ndarray:
        """df/dx at (x, u), shape (B, dim, dim)."""


class AffineProcess(BatchProcess, Protocol):
    """A :class:`BatchProcess` whose ``f`` is affine in given signals: ``f(x, u) = L x + E v`` with
    ``v`` the concatenation of :meth:`inputs` (which may depend on x nonlinearly). :class:`BatchEKF`
    then propagates the mean as ``[I + Gamma L, Gamma E] [x; v]``, one product per sample."""

    #: L, shape (B, dim, dim).
    linear: np.ndarray
    #: E, shape (B, dim, m).
    input_matrix: np.ndarray

    def inputs(self, x: np.ndarray, u: Any) -> tuple[np.ndarray, ...]:
        """The parts of v, each (B, m_i), m = sum m_i."""


def selection(H: np.ndarray) -> slice | np.ndarray | None:
    """The state indices that ``H`` selects, if it only selects states in increasing order (rows of
    the identity), else None."""
    H = np.atleast_2d(H)
    if not (np.all((H == 0) | (H == 1)) and np.all(H.sum(axis=1) == 1)):
        return None
    cols = np.argmax(H, axis=1)
    if len(set(cols)) != len(cols) or np.any(np.diff(cols) <= 0):
        return None
    return fast_index(cols)


def discretize(A: np.ndarray, S: np.ndarray, dt: float, tol: float = 1e-13
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discretise ``x' = A x + w`` (``w`` white, intensity ``S``) over ``dt``.

    F and Gamma from one exponential, ``exp([[A, I], [0, 0]] dt) = [[F, Gamma], [0, I]]``, by its
    power series (Horner) with as many terms as the norm needs for the relative accuracy ``tol`` (a
    dozen at most at control rates; longer steps are halved and doubled back exactly). Q_d by its
    series ``sum_k dt^(k+1)/(k+1)! L^k(S)``, ``L(X) = A X + X A^T``, to fourth order: it is a design
    covariance, and the truncation error is ``O(||A dt||^4)`` relative. tests/test_estimation.py
    checks all three against scipy's ``expm`` and the Van Loan method.

    ``A`` and ``S`` may carry one leading batch axis, shape (B, n, n): the matrices that need the same
    number of halvings and terms are discretised together, so row b is exactly what
    ``discretize(A[b], S[b], dt)`` gives (an episode's filter does not depend on its batch).

    Returns
    -------
    F : ndarray, shape ([B,] n, n)
        ``exp(A dt)``.
    Gamma : ndarray, shape ([B,] n, n)
        ``int_0^dt exp(A s) ds``.
    Q_d : ndarray, shape ([B,] n, n)
        ``int_0^dt exp(A s) S exp(A^T s) ds``.
    """
    if A.ndim == 2:
        F, Gamma, Q_d = discretize(A[None], S[None], dt, tol)
        return F[0], Gamma[0], Q_d[0]
    # ||[[A, I], [0, 0]] dt||_1 of each row: how often to halve it and how many terms it needs.
    norms = dt * np.maximum(np.abs(A).sum(axis=-2).max(axis=-1), 1.0)
    plans = [_plan(float(x), tol) for x in norms]
    F, Gamma, Q_d = np.empty_like(A), np.empty_like(A), np.empty_like(A)
    for plan in set(plans):
        rows = [b for b, p in enumerate(plans) if p == plan]
        sel = rows if len(rows) < len(plans) else slice(None)
        F[sel], Gamma[sel], Q_d[sel] = _discretize(A[sel], S[sel], dt, *plan)
    return F, Gamma, Q_d


def _plan(norm: float, tol: float) -> tuple[int, int]:
    """(halvings, series terms) for an augmented matrix of 1-norm ``norm``: halve until the norm is at
    most 0.5, then take terms until the bound on the first omitted one, norm^(k+1)/(k+1)!, is <= tol."""
    halvings = 0
    while norm > 0.5:
        norm /= 2
        halvings += 1
    terms, bound = 1, norm
    while bound > tol and terms < 30:
        terms += 1
        bound *= norm / terms
    return halvings, terms


def _discretize(A: np.ndarray, S: np.ndarray, dt: float, halvings: int, terms: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`discretize` of a stack (B, n, n) with a given plan."""
    if halvings:
        # F(2h) = F(h)^2, Gamma(2h) = Gamma(h) + F(h) Gamma(h), Q(2h) = Q(h) + F(h) Q(h) F(h)^T.
        F, Gamma, Q_d = _discretize(A, S, dt / 2, halvings - 1, terms)
        return F @ F, Gamma + F @ Gamma, Q_d + F @ Q_d @ np.swapaxes(F, -1, -2)
    n = A.shape[-1]
    M = np.zeros(A.shape[:-2] + (2 * n, 2 * n))
    M[..., :n, :n] = A * dt
    M[..., :n, n:] = np.eye(n) * dt
    eye = np.eye(2 * n)
    E = eye + M / terms
    for k in range(terms - 1, 0, -1):
        E = eye + (M @ E) / k
    AT = np.swapaxes(A, -1, -2)
    L1 = A @ S + S @ AT
    L2 = A @ L1 + L1 @ AT
    L3 = A @ L2 + L2 @ AT
    Q_d = S * dt + L1 * (dt**2 / 2) + L2 * (dt**3 / 6) + L3 * (dt**4 / 24)
    return E[..., :n, :n].copy(), E[..., :n, n:].copy(), 0.5 * (Q_d + np.swapaxes(Q_d, -1, -2))


class BatchEKF:
    """B continuous-discrete EKFs with a linear measurement, stepped together (see module docstring).

    Row ``b`` of every array is the filter of episode ``b``; the rows never mix, so an episode's
    estimates do not depend on the other episodes of its batch. Mean propagation by local
    linearisation ``x+ = x + Gamma f(x, u)``, covariance ``P+ = F P F^T + Q_d``, linearisation refreshed
    every ``jacobian_period`` samples (:func:`discretize`, all episodes in one call); the measurement update is the
    Kalman update ``K = P H^T S^-1``, ``x += K (z - H x)``, ``P -= K S K^T`` (equal to the Joseph form
    for the optimal gain), specialised to an ``H`` that selects states.

    Parameters
    ----------
    process : BatchProcess
    H : ndarray, shape (dim_z, dim)
        Measurement matrix, the same for every episode.
    R : ndarray, shape (B, dim_z, dim_z)
        Measurement noise covariance per episode.
    dt : float
        Sample period (s).
    x0 : ndarray, shape (B, dim)
    P0 : ndarray, shape (B, dim, dim)
    jacobian_period : int
        Refresh the linearisation every this many samples.
    """

    def __init__(self, process: BatchProcess, H: np.ndarray, R: np.ndarray, dt: float, x0: np.ndarray,
                 P0: np.ndarray, jacobian_period: int = 50) -> None:
        self.process = process
        self.H = np.atleast_2d(np.asarray(H, dtype=float))
        self.dim_x, self.dim_z = process.dim, self.H.shape[0]
        self.x = np.array(x0, dtype=float)
        self.P = np.array(P0, dtype=float)
        self.size = self.x.shape[0]
        self.R = np.broadcast_to(np.asarray(R, dtype=float), (self.size, self.dim_z, self.dim_z)).copy()
        self.dt = float(dt)
        self.jacobian_period = max(1, int(jacobian_period))
        G = process.noise_input
        self._S = G @ process.noise_intensity @ G.T                   # (B, dim, dim)
        eye = np.eye(self.dim_x)
        self.F = np.broadcast_to(eye, self.P.shape).copy()
        self.Gamma = self.F * self.dt
        self.Q = np.zeros_like(self.P)
        self._count = 0
        self._sel = selection(self.H)
        self._HT = self.H.T.copy()
        #: The process's L and E when it is an :class:`AffineProcess` (else None).
        self._affine = ((process.linear, process.input_matrix)
                        if all(hasattr(process, a) for a in ("linear", "input_matrix", "inputs")) else None)
        self._FT = self.F.transpose(0, 2, 1)
        self._W = None            # [I + Gamma L, Gamma E] of an affine process, formed at relinearisation
        #: Innovation, innovation covariance and gain of the last update.
        self.y = np.zeros((self.size, self.dim_z))
        self.S = np.zeros((self.size, self.dim_z, self.dim_z))
        self.K = np.zeros((self.size, self.dim_x, self.dim_z))

    def relinearize(self, u: Any) -> None:
        """Recompute F, Gamma and Q_d of every episode from the process Jacobian at its estimate."""
        A = self.process.jacobian(self.x, u)
        self.F, self.Gamma, self.Q = discretize(A, self._S, self.dt)
        self._FT = self.F.transpose(0, 2, 1)
        if self._affine is not None:
            # x + Gamma (L x + E v) = (I + Gamma L) x + Gamma E v, as one matrix on [x; v]
            L, E = self._affine
            self._W = np.concatenate([np.eye(self.dim_x) + self.Gamma @ L, self.Gamma @ E], axis=2)
        self.P = 0.5 * (self.P + self.P.transpose(0, 2, 1))

    def propagate(self, u: Any) -> None:
        """Prior for the next sample given the input ``u`` held over this one."""
        if self._count % self.jacobian_period == 0:
            self.relinearize(u)
        self._count += 1
        if self._W is not None:
            xv = np.concatenate((self.x, *self.process.inputs(self.x, u)), axis=1)
            self.x = np.matmul(self._W, xv[..., None])[..., 0]
        else:
            f = self.process.derivative(self.x, u)
            self.x = self.x + np.matmul(self.Gamma, f[..., None])[..., 0]
        self.P = np.matmul(np.matmul(self.F, self.P), self._FT) + self.Q

    def correct(self, z: np.ndarray) -> np.ndarray:
        """Posterior given the measurements ``z``, shape (B, dim_z); returns the innovations, (B, dim_z)."""
        P, sel = self.P, self._sel
        if sel is None:
            PHT = P @ self._HT
            S = self.H @ PHT + self.R
            hx = self.x @ self._HT
        else:
            PHT = P[:, :, sel]
            S = PHT[:, sel] + self.R
            hx = self.x[:, sel]
        if self.dim_z == 1:
            K = PHT / S
        elif self.dim_z == 2:
            # S^-1 = adj(S) / det(S) in closed form (numpy's solve costs more than the update itself
            # on 2 x 2 matrices): adj [[a, b], [c, d]] = [[d, -b], [-c, a]]
            det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
            K = np.matmul(PHT, S[:, ::-1, ::-1] * _ADJUGATE_SIGNS) / det[:, None, None]
        else:
            K = np.linalg.solve(S, PHT.transpose(0, 2, 1)).transpose(0, 2, 1)
        y = z - hx
        self.x = self.x + np.matmul(K, y[..., None])[..., 0]
        self.P = P - np.matmul(K, PHT.transpose(0, 2, 1))
        self.y, self.S, self.K = y, S, K
        return y

    @property
    def state(self) -> np.ndarray:
        """The current estimates, shape (B, dim)."""
        return self.x
