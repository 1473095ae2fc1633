"""Independent single-episode references for batched code of flexbench, used only by the tests.

:class:`ContinuousDiscreteEKF` is the controllers' continuous-discrete EKF for one episode written on
filterpy's ``ExtendedKalmanFilter``: filterpy's own predict of the covariance and its stock
(Joseph-form) update, with only the mean's local-linearisation step overridden. The batched filter
of the controllers (:class:`flexbench.estimation.ekf.BatchEKF`, its specialised update, its batch axis)
is tested against it step by step (tests/test_estimation.py).

filterpy's own ``predict_x`` is linear; this class overrides it (never call ``predict_update``, which
bypasses ``predict_x``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from flexbench.estimation import discretize


class ContinuousDiscreteEKF(ExtendedKalmanFilter):
    """filterpy's EKF with a continuous-time nonlinear process and a linear measurement ``z = H x + v``.

    Over one sample the mean moves by ``x + Gamma f(x, u)``, the covariance by filterpy's
    ``F P F^T + Q`` with ``F``, ``Gamma``, ``Q`` from :func:`flexbench.estimation.discretize` of the
    process Jacobian, refreshed every ``jacobian_period`` samples; the update is filterpy's ``update``.

    Parameters
    ----------
    process
        A process of one episode: ``dim``, ``noise_input`` G (dim, n_w), ``noise_intensity`` S_w
        (n_w, n_w), ``derivative(x, u)`` f, shape (dim,), and ``jacobian(x, u)`` df/dx, (dim, dim)
        (a :class:`flexbench.estimation.ekf.BatchProcess` without the batch axis).
    H : ndarray, shape (dim_z, dim)
    R : ndarray, shape (dim_z, dim_z)
    dt : float
        Sample period (s).
    x0 : ndarray, shape (dim,)
    P0 : ndarray, shape (dim, dim)
    jacobian_period : int
    """

    def __init__(self, process, H: np.ndarray, R: np.ndarray, dt: float, x0: np.ndarray,
                 P0: np.ndarray, jacobian_period: int = 50) -> None:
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

    def predict_x(self, u: Any = 0) -> None:
        """The mean over one sample by local linearisation, ``x + Gamma f(x, u)``."""
        x = self.x[:, 0]
        self.x = (x + self._Gamma @ self.process.derivative(x, u)).reshape(-1, 1)

    def relinearize(self, u: Any) -> None:
        A = self.process.jacobian(self.x[:, 0], u)
        self.F, self._Gamma, self.Q = discretize(A, self._S, self.dt)
        self.P = 0.5 * (self.P + self.P.T)

    def propagate(self, u: Any) -> None:
        """Prior for the next sample given the input ``u`` held over this one."""
        if self._count % self.jacobian_period == 0:
            self.relinearize(u)
        self._count += 1
        self.predict(u)

    def correct(self, z: np.ndarray) -> np.ndarray:
        """filterpy's update with the measurement ``z``, shape (dim_z,); returns the innovation."""
        H = self.H
        self.update(np.asarray(z, dtype=float).reshape(-1, 1), lambda x: H, lambda x: H @ x)
        return self.y[:, 0]

    @property
    def state(self) -> np.ndarray:
        return self.x[:, 0]
