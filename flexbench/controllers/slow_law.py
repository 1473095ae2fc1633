"""Spong's slow control tau_s = tau_s0 + E tau_s1 (equations (14), (17), (19)-(21)), for n joints
and B episodes at once (arrays with a leading batch axis; B = 1 is one episode).

With ``e = theta - theta_d`` and the reduced closed loop ``theta'' = v = theta_d'' - L_p e - L_v e'``:

* (17) ``tau_s0 = (J_l + J_m) v + n(theta, theta') + B_m theta'``, the rigid computed torque
  (equivalently ``-G^-1 (F - theta_d'' + L_p e + L_v e')`` with ``G = (J_l + J_m)^-1``);
* (14) ``psi_s0 = J_l v + n(theta, theta')``, the elastic torque on the slow manifold;
* (21) ``tau_s1 = B_m psi_s0' + J_m psi_s0''``, with the derivatives taken along the reduced closed
  loop, i.e. with the E terms of (19)-(20) neglected. Then ``tau_s0 + E tau_s1`` is the motor's
  inverse dynamics for ``phi = theta + E psi_s0``.

The derivatives of psi_s0 use the nominal model's inverse dynamics along the 4th-order Taylor path
of the reduced closed loop (theta, theta', v, v', v'' at the current instant), differenced with a
step ``h``; the path's derivatives are exact, so the error is the O(h^2) of central differences.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..nominal import NominalBatch

__all__ = ["SlowLaw", "check_hurwitz"]


def check_hurwitz(lp: np.ndarray, lv: np.ndarray, where: str = "slow gains") -> None:
    """Raise ParameterError unless every ``s^2 + lv_i s + lp_i`` is Hurwitz (lp_i > 0 and lv_i > 0)."""
    for i, (p, v) in enumerate(zip(lp, lv), 1):
        if not (math.isfinite(p) and math.isfinite(v) and p > 0 and v > 0):
            roots = np.roots([1.0, v, p]) if math.isfinite(p) and math.isfinite(v) else "undefined"
            raise ParameterError(f"{where}: s^2 + {v:g} s + {p:g} (joint {i}) is not Hurwitz (roots {roots}); "
                                 "need lp > 0 and lv > 0")


def per_joint(value: float | tuple[float, ...], n: int, name: str) -> np.ndarray:
    """A scalar or per-joint parameter as an array of shape (n,)."""
    if isinstance(value, tuple):
        if len(value) != n:
            raise ParameterError(f"{name}: {len(value)} values for a model with {n} joints")
        return np.asarray(value, dtype=float)
    return np.full(n, float(value))


@dataclass
class SlowTerms:
    """The parts of the last slow control, each shape (B, n): torques in N m, ``v`` the commanded
    reduced-model acceleration in rad/s^2 (psi_s0' on demand: :meth:`SlowLaw.psi_s0_dot`)."""

    tau_s0: np.ndarray
    eps_tau_s1: np.ndarray
    psi_s0: np.ndarray
    v: np.ndarray


def _taylor_rows(h: float) -> np.ndarray:
    """Rows giving (theta, theta', theta'') at s = 0, +h and -h from [theta, theta', v, v', v'']."""
    rows = []
    for s in (0.0, h, -h):
        rows += [[1, s, s**2 / 2, s**3 / 6, s**4 / 24],
                 [0, 1, s, s**2 / 2, s**3 / 6],
                 [0, 0, 1, s, s**2 / 2]]
    return np.array(rows)


class SlowLaw:
    """tau_s = tau_s0 + E tau_s1 for B episodes (rows), each on its own nominal model.

    Parameters
    ----------
    nominal : NominalBatch
    lp, lv : ndarray, shape (n,)
        Diagonal gains L_p (1/s^2) and L_v (1/s) of the reduced error dynamics
        ``e'' + L_v e' + L_p e = 0``; each ``s^2 + lv_i s + lp_i`` must be Hurwitz.
    corrective : bool
        Add the corrective term E tau_s1 (False gives the rigid computed torque tau_s0 alone).
    h : float
        Time step of the central differences for psi_s0' and psi_s0'' (s).
    path : ndarray, shape (5, m), optional
        What :meth:`on_path` is given: the path's [theta_d, ..., theta_d''''] is ``path @ rows`` of
        the m rows passed (default: the five themselves), e.g. a Taylor shift of the reference.
    """

    def __init__(self, nominal: NominalBatch, lp: np.ndarray, lv: np.ndarray, corrective: bool = True,
                 h: float = 2e-4, path: np.ndarray | None = None) -> None:
        check_hurwitz(lp, lv)
        self.nominal = nominal
        self.lp = np.asarray(lp, dtype=float)
        self.lv = np.asarray(lv, dtype=float)
        self.corrective = corrective
        self.h = float(h)
        n, B = nominal.n, nominal.size
        J_m, B_m, eps = nominal.J_m, nominal.B_m, nominal.eps        # (B, n)
        self._J_m, self._B_m = J_m, B_m
        lp, lv = self.lp, self.lv
        # Along the reduced closed loop e2 = -L_p e - L_v e1 (e_k the k-th derivative of e), the
        # derivatives e2, e3, e4 are linear in (e, e1): rows of C_e * e + C_de * e1.
        C_e = np.stack([-lp, lv * lp, lp * lp - lp * lv * lv])
        C_de = np.stack([-lv, lv * lv - lp, 2 * lp * lv - lv**3])
        # as one (3n, 2n) matrix acting on [e; e'] (rows: e2, e3, e4 of each joint), applied to all
        # episodes at once as [e; e'] @ C^T
        C = np.hstack([np.vstack([np.diag(c) for c in C_e]), np.vstack([np.diag(c) for c in C_de])])
        self._CT = C.T.copy()
        self._taylor = _taylor_rows(self.h) if corrective else np.eye(5)[:3]
        # on_path: the Taylor points of the path and its theta_d', theta_d'' in one product with the rows
        lift = np.eye(5) if path is None else np.asarray(path, dtype=float)
        self._on_path = np.vstack([self._taylor @ lift, lift[1:3]])
        self._eval = nominal.evaluator(3 if corrective else 1)
        self._D = np.zeros((B, 5, n))
        self._Psi = np.zeros((B, 3 if corrective else 1, n))      # psi_s0 at 0, +h, -h
        #: J_l at the last state estimates (kg m^2), shape (B, n, n).
        self.J_l = np.zeros((B, n, n))
        # E tau_s1 = E (B_m psi' + J_m psi'') with central differences of psi at 0, +h, -h.
        h = self.h
        self._W = np.stack([eps * (-2 * J_m / h**2),                  # weight of psi(0)
                            eps * (B_m / (2 * h) + J_m / h**2),       # psi(+h)
                            eps * (-B_m / (2 * h) + J_m / h**2)],     # psi(-h)
                           axis=1)                                     # (B, 3, n)
        self._W_rows = np.ascontiguousarray(self._W.transpose(0, 2, 1)[:, :, None])   # (B, n, 1, 3)
        self._half_over_h = 0.5 / h
        z = np.zeros((B, n))
        self.terms = SlowTerms(z, z, z, z)

    def __call__(self, theta: np.ndarray, theta_dot: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """Slow control tau_s (N m), shape (B, n), for the state estimates, each (B, n), and the
        references ``ref``, shape (B, 5, n)."""
        D = self._D
        B, n = D.shape[0], D.shape[2]
        D[:, 0] = theta
        D[:, 1] = theta_dot
        # rows 2..4: v, v', v'' = theta_d'' + e2, theta_d''' + e3, theta_d'''' + e4, with
        # [e2; e3; e4] = C [e; e'] (one product for all joints and episodes)
        e = (D[:, :2] - ref[:, :2]).reshape(B, 2 * n)
        np.add(ref[:, 2:], (e @ self._CT).reshape(B, 3, n), out=D[:, 2:])
        # theta, theta', theta'' at 0, +h and -h on the Taylor path of the reduced closed loop (at 0
        # alone without the corrective term)
        X = np.matmul(self._taylor, D).reshape(B, 3, 3, n) if self.corrective else D[:, None, :3]
        return self._law(X, theta_dot, D[:, 2].copy(), self.J_l)

    def on_path(self, rows: np.ndarray) -> np.ndarray:
        """Slow control tau_s (N m), shape (B, n), on the path itself: theta = theta_d and theta' =
        theta_d', so e = 0, v = theta_d'' and the gains never act (the exact inverse dynamics of the
        path on the reduced model). ``rows`` (B, m, n) give the path through ``path`` (by default
        they are the reference itself, (B, 5, n)). Leaves :attr:`J_l` as it was."""
        X = np.matmul(self._on_path, rows)
        k = len(self._taylor)
        return self._law(X[:, :k].reshape(X.shape[0], k // 3, 3, X.shape[2]), X[:, k], X[:, k + 1], None)

    def _law(self, X: np.ndarray, theta_dot: np.ndarray, v: np.ndarray, J_l: np.ndarray | None) -> np.ndarray:
        """(14), (17) and (21) from the Taylor points ``X`` (B, k, 3, n): (theta, theta', theta'') at
        each of the k = 3 points 0, +h, -h (k = 1, the point 0, without the corrective term), with
        theta' and v (B, n) at 0; J_l at theta into ``J_l`` if given."""
        Psi = self._Psi
        # psi_s0 at the points in one batched evaluation (14)
        self._eval(X[:, :, 0], X[:, :, 1], X[:, :, 2], out=Psi, inertia_out=J_l)
        psi = Psi[:, 0].copy()                                          # (14)
        tau_s0 = psi + self._J_m * v + self._B_m * theta_dot           # (17)
        t = self.terms
        t.tau_s0, t.psi_s0, t.v = tau_s0, psi, v
        if not self.corrective:
            return tau_s0
        # E (21): per joint, the weights (1, 3) times psi_s0 at the points (3, 1)
        eps_tau_s1 = np.matmul(self._W_rows, Psi.transpose(0, 2, 1)[..., None])[..., 0, 0]
        t.eps_tau_s1 = eps_tau_s1
        return tau_s0 + eps_tau_s1

    def point_weights(self) -> dict[str, np.ndarray]:
        """psi_s0, psi_s0' and E tau_s1 of the corrective law as weights on psi_s0 at its three
        points (0, +h, -h), each (B, 3, n): a quantity is ``(w * law.points).sum(axis=1)``."""
        B, n = self._W.shape[0], self._W.shape[2]
        psi, rate = np.zeros((B, 3, n)), np.zeros((B, 3, n))
        psi[:, 0] = 1.0
        rate[:, 1], rate[:, 2] = self._half_over_h, -self._half_over_h
        return {"psi_s0": psi, "psi_s0_dot": rate, "eps_tau_s1": self._W.copy()}

    @property
    def points(self) -> np.ndarray:
        """psi_s0 (N m) at the points of the last call (0, +h, -h; 0 alone without the corrective
        term), shape (B, 3 or 1, n): the evaluator's buffer, overwritten by the next call."""
        return self._Psi

    def psi_s0_dot(self) -> np.ndarray:
        """psi_s0' of the last call, (19) with the E terms neglected (N m/s), shape (B, n)."""
        Psi = self._Psi
        return (Psi[:, 1] - Psi[:, 2]) * self._half_over_h
