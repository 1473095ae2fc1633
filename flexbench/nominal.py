"""The controller's knowledge of the arm: a MuJoCo model built with the *assumed* parameters.

A :class:`NominalModel` owns its own ``MjModel`` and scratch ``MjData`` (never the plant's) and
answers the questions of Spong's reduced model (Section II of the paper):

    link:   J_l(theta) theta'' + n(theta, theta') = psi,     n = C(theta, theta') theta' + B_l theta' + G_l(theta)
    motor:  J_m phi'' + B_m phi' + psi = tau,                  psi = K (phi - theta),  E = K^-1

``J_l`` is the link block of the nominal mass matrix (rotor masses and the inertia they carry
included), ``J_m`` the rotor diagonal; the rotor-link coupling block is neglected, as in Spong's
reduced model. The rigid (eps -> 0) model is ``(J_l + J_m) theta'' + n + B_m theta' = tau``.
Angles in rad, torques in N m. All methods take and return arrays of shape (n,) unless stated.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from .arm import ArmModel, ArmOverrides, batch_model, fast_index, load_arm
from .errors import ModelError

__all__ = ["NominalModel"]


class NominalModel:
    """Reduced-model dynamics of the arm as the controller believes it to be.

    Parameters
    ----------
    arm : ArmModel
        The arm compiled with the assumed parameters.
    """

    def __init__(self, arm: ArmModel) -> None:
        m = arm.model
        if m.nq != 2 * arm.n or m.nv != 2 * arm.n:
            raise ModelError(f"{arm.source}: the nominal model may only have the link and rotor hinges")
        self.arm = arm
        self.model = m
        self.n = n = arm.n
        self._data = d = mujoco.MjData(m)
        # Index slices of the link and rotor hinges (slices index several times faster than arrays).
        self._th_q, self._ph_q = fast_index(arm.theta_qpos), fast_index(arm.phi_qpos)
        self._th_v, self._ph_v = fast_index(arm.theta_dof), fast_index(arm.phi_dof)
        self._M = np.zeros((m.nv, m.nv))
        self._DfDq, self._DfDv = np.zeros((m.nv, m.nv)), np.zeros((m.nv, m.nv))
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, self._M)
        #: Rotor inertia J_m (kg m^2).
        self.J_m = self._M[arm.phi_dof, arm.phi_dof].copy()
        #: Rotor viscous friction B_m (N m s/rad).
        self.B_m = m.dof_damping[arm.phi_dof].copy()
        #: Link viscous friction B_l (N m s/rad).
        self.B_l = m.dof_damping[arm.theta_dof].copy()
        #: Joint stiffness K (N m/rad).
        self.K = arm.stiffness
        #: Compliance E = K^-1 (rad/(N m)).
        self.eps = 1.0 / self.K
        #: Motor torque limit (N m).
        self.torque_limit = arm.torque_limit
        self._J_m_diag = np.diag(self.J_m)
        self._zeros = np.zeros(n)
        self._batch = None   # (k, model, data, views...) of the k-copy model of link_torque_batch
        self._M_ll = (self._th_v, self._th_v) if isinstance(self._th_v, slice) else np.ix_(arm.theta_dof,
                                                                                              arm.theta_dof)
        self._bind()

    _VIEWS = ("_qpos", "_qvel", "_qacc", "_qfrc_inverse")

    def _bind(self) -> None:
        # Cached views of the scratch state (MjData attribute access makes a new array each time).
        # Rotor qvel and qacc stay zero: only the link entries are ever written.
        d = self._data
        self._qpos, self._qvel, self._qacc, self._qfrc_inverse = d.qpos, d.qvel, d.qacc, d.qfrc_inverse
        self._qvel[:] = 0.0
        self._qacc[:] = 0.0

    def __getstate__(self) -> dict:
        # The views must follow the MjData through copies and pickles: drop them (and the batch
        # model, rebuilt on use), rebind after.
        state = {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}
        state["_batch"] = None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind()

    @classmethod
    def build(cls, model: str | Path, overrides: ArmOverrides | None = None) -> "NominalModel":
        """Compile ``model`` with the assumed ``overrides`` into a nominal model."""
        return cls(load_arm(model, overrides))

    # -- state of the scratch data -------------------------------------------------------------

    def _set(self, theta: np.ndarray, theta_dot: np.ndarray, theta_ddot: np.ndarray | None) -> None:
        # Rotors locked to their carrier (phi = theta: no spring torque; phi' = phi'' = 0), so that
        # the link rows are the rigid link dynamics with the rotors as carried masses.
        qpos = self._qpos
        qpos[self._th_q] = theta
        qpos[self._ph_q] = theta
        self._qvel[self._th_v] = theta_dot
        if theta_ddot is not None:
            self._qacc[self._th_v] = theta_ddot

    def _link_terms(self, theta: np.ndarray, theta_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(J_l(theta), n(theta, theta'))`` from one inverse-dynamics call (views, valid until the next call)."""
        self._set(theta, theta_dot, self._zeros)
        mujoco.mj_inverse(self.model, self._data)
        mujoco.mj_fullM(self.model, self._data, self._M)
        return self._M[self._M_ll], self._qfrc_inverse[self._th_v]

    def solve(self, J: np.ndarray, r: np.ndarray) -> np.ndarray:
        """``J^-1 r`` for an (n, n) inertia matrix (a division for one joint: numpy's solve is slow)."""
        return r / J[0, 0] if self.n == 1 else np.linalg.solve(J, r)

    # -- the reduced model ---------------------------------------------------------------------

    def link_torque(self, theta: np.ndarray, theta_dot: np.ndarray, theta_ddot: np.ndarray,
                    out: np.ndarray | None = None, inertia_out: np.ndarray | None = None) -> np.ndarray:
        """Link inverse dynamics ``J_l(theta) theta'' + n(theta, theta')`` (N m).

        This is the elastic torque psi that moves the links along (theta, theta', theta'').
        Written into ``out`` if given; ``J_l(theta)`` is written into ``inertia_out``, shape (n, n),
        if given (from the same evaluation, at little extra cost).
        """
        self._set(theta, theta_dot, theta_ddot)
        mujoco.mj_inverse(self.model, self._data)
        if inertia_out is not None:
            mujoco.mj_fullM(self.model, self._data, self._M)
            inertia_out[:] = self._M[self._M_ll]
        if out is None:
            return self._qfrc_inverse[self._th_v].copy()
        out[:] = self._qfrc_inverse[self._th_v]
        return out

    def link_torque_batch(self, theta: np.ndarray, theta_dot: np.ndarray, theta_ddot: np.ndarray,
                          out: np.ndarray, inertia_out: np.ndarray | None = None) -> np.ndarray:
        """:meth:`link_torque` at ``k`` states at once (rows), in one MuJoCo call on a model with ``k``
        copies of the arm (built on first use).

        Parameters
        ----------
        theta, theta_dot, theta_ddot : ndarray, shape (k, n)
        out : ndarray, shape (k, n)
            Receives the torques (N m).
        inertia_out : ndarray, shape (n, n), optional
            Receives J_l at the first state.
        """
        k = theta.shape[0]
        if self._batch is None or self._batch[0] != k:
            bm = batch_model(self.arm, k)
            bd = mujoco.MjData(bm)
            nq, nv = self.model.nq, self.model.nv
            self._batch = (k, bm, bd, bd.qpos.reshape(k, nq), bd.qvel.reshape(k, nv), bd.qacc.reshape(k, nv),
                           bd.qfrc_inverse.reshape(k, nv), np.zeros((bm.nv, bm.nv)))
        _, bm, bd, qpos, qvel, qacc, frc, M = self._batch
        qpos[:, self._th_q] = theta
        qpos[:, self._ph_q] = theta
        qvel[:, self._th_v] = theta_dot
        qacc[:, self._th_v] = theta_ddot
        mujoco.mj_inverse(bm, bd)
        out[:] = frc[:, self._th_v]
        if inertia_out is not None:
            mujoco.mj_fullM(bm, bd, M)
            inertia_out[:] = M[self._M_ll]
        return out

    def link_inertia(self, theta: np.ndarray) -> np.ndarray:
        """Link inertia matrix J_l(theta) (kg m^2), shape (n, n)."""
        self._set(theta, self._zeros, None)
        mujoco.mj_fwdPosition(self.model, self._data)   # M only; leaves qacc (kept zero on rotors) alone
        mujoco.mj_fullM(self.model, self._data, self._M)
        return self._M[self._M_ll].copy()

    def link_bias(self, theta: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
        """n(theta, theta') = Coriolis, centrifugal, friction and gravity torque (N m)."""
        return self.link_torque(theta, theta_dot, self._zeros)

    def gravity(self, theta: np.ndarray) -> np.ndarray:
        """Gravity torque G_l(theta) on the links (N m)."""
        return self.link_torque(theta, self._zeros, self._zeros)

    def rigid_torque(self, theta: np.ndarray, theta_dot: np.ndarray, theta_ddot: np.ndarray) -> np.ndarray:
        """Motor torque of the rigid model ``(J_l + J_m) theta'' + n + B_m theta'`` (N m)."""
        return self.link_torque(theta, theta_dot, theta_ddot) + self.J_m * theta_ddot + self.B_m * theta_dot

    def link_acceleration(self, theta: np.ndarray, theta_dot: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """theta'' of the links under the elastic torque ``psi`` (N m): ``J_l^-1 (psi - n)`` (rad/s^2)."""
        J_l, bias = self._link_terms(theta, theta_dot)
        return self.solve(J_l, psi - bias)

    def rigid_acceleration(self, theta: np.ndarray, theta_dot: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """theta'' of the rigid model under the motor torque ``tau`` (rad/s^2)."""
        J_l, bias = self._link_terms(theta, theta_dot)
        return self.solve(J_l + self._J_m_diag, tau - bias - self.B_m * theta_dot)

    def _inverse_jacobians(self, theta: np.ndarray, theta_dot: np.ndarray, theta_ddot: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
        """d/d theta and d/d theta' of the link inverse dynamics f = J_l theta'' + n at (theta, theta', theta'').

        MuJoCo's ``mjd_inverseFD`` (forward differences in C). The rotors are tied to their carrier
        (phi = theta), so d/d theta_j is the sum of the theta_j and phi_j columns.
        """
        m, d = self.model, self._data
        self._set(theta, theta_dot, theta_ddot)
        integrator = m.opt.integrator
        m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER   # mjd_inverseFD refuses RK4; no step is taken
        try:
            mujoco.mjd_inverseFD(m, d, 1e-7, 0, self._DfDq, self._DfDv, None, None, None, None, None)
        finally:
            m.opt.integrator = integrator
        th, ph = self.arm.theta_dof, self.arm.phi_dof
        Fq, Fv = self._DfDq.T, self._DfDv.T          # MuJoCo's outputs are transposed
        return Fq[np.ix_(th, th)] + Fq[np.ix_(th, ph)], Fv[np.ix_(th, th)]

    def rigid_acceleration_jacobian(self, theta: np.ndarray, theta_dot: np.ndarray, tau: np.ndarray
                                    ) -> np.ndarray:
        """d theta''/d(theta, theta') of the rigid model at fixed ``tau``.

        ``a = (J_l + J_m)^-1 (tau - n - B_m theta')``, so ``da/dx = -(J_l + J_m)^-1 (df/dx + [0, B_m])``
        with ``f = J_l a + n`` differentiated at the acceleration ``a`` itself.

        Returns
        -------
        ndarray, shape (n, 2n)
            Columns ``[d/d theta, d/d theta']`` (1/s^2 and 1/s).
        """
        a = self.rigid_acceleration(theta, theta_dot, tau)
        J = self.link_inertia(theta) + self._J_m_diag
        dq, dv = self._inverse_jacobians(theta, theta_dot, a)
        return -np.linalg.solve(J, np.hstack([dq, dv + np.diag(self.B_m)]))

    def link_acceleration_jacobian(self, theta: np.ndarray, theta_dot: np.ndarray, psi: np.ndarray
                                   ) -> np.ndarray:
        """d theta''/d(theta, theta') of the links at fixed elastic torque ``psi``, shape (n, 2n)."""
        a = self.link_acceleration(theta, theta_dot, psi)
        J_l = self.link_inertia(theta)
        dq, dv = self._inverse_jacobians(theta, theta_dot, a)
        return -np.linalg.solve(J_l, np.hstack([dq, dv]))

    def fast_subsystem(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The fast (elastic) subsystem (11) in the coordinates xi = J_l^-1 psi_f, at ``theta``.

        ``xi'' = -A_b xi - A_a xi' + B tau_f`` with ``A_b = J_l^-1 E^-1 (J_l^-1 + J_m^-1) J_l``,
        ``A_a = J_l^-1 J_m^-1 B_m J_l`` and ``B = J_l^-1 E^-1 J_m^-1`` (J_l frozen at ``theta``).

        Returns
        -------
        A_b, A_a, B : ndarray, each shape (n, n)
            (1/s^2, 1/s, 1/(kg m^2 s^2)).
        """
        J_l = self.link_inertia(theta)
        J_l_inv = np.linalg.inv(J_l)
        K, J_m_inv = np.diag(self.K), np.diag(1.0 / self.J_m)
        A_b = J_l_inv @ K @ (J_l_inv + J_m_inv) @ J_l
        A_a = J_l_inv @ J_m_inv @ np.diag(self.B_m) @ J_l
        B = J_l_inv @ K @ J_m_inv
        return A_b, A_a, B

    def rest_state(self, theta: np.ndarray) -> np.ndarray:
        """Motor angles phi that hold the links at rest at ``theta``: ``theta + K^-1 G(theta)`` (rad)."""
        return theta + self.gravity(theta) / self.K

    def elastic_modes(self, theta: np.ndarray, h: float = 1e-6) -> list[tuple[float, float, np.ndarray]]:
        """Oscillatory modes of the nominal *elastic* model linearised at rest at ``theta``.

        Returns
        -------
        list of (omega, zeta, deflection)
            Natural frequency (rad/s), damping ratio and the magnitude of each spring's deflection
            ``|phi_i - theta_i|`` in the mode shape (normalised to max 1, shape (n,)), fastest first.
        """
        m, arm = self.model, self.arm
        d = mujoco.MjData(m)
        q0 = np.zeros(m.nq)
        q0[arm.theta_qpos] = theta
        q0[arm.phi_qpos] = self.rest_state(theta)
        nv = m.nv

        def acc(q: np.ndarray, v: np.ndarray) -> np.ndarray:
            d.qpos[:] = q
            d.qvel[:] = v
            mujoco.mj_forward(m, d)
            return d.qacc.copy()

        A = np.zeros((2 * nv, 2 * nv))
        A[:nv, nv:] = np.eye(nv)
        for j in range(nv):
            e = np.zeros(nv)
            e[j] = h
            A[nv:, j] = (acc(q0 + e, 0 * e) - acc(q0 - e, 0 * e)) / (2 * h)
            A[nv:, nv + j] = (acc(q0, e) - acc(q0, -e)) / (2 * h)
        lam, V = np.linalg.eig(A)
        out = []
        for lam_k, v in zip(lam, V.T):
            if lam_k.imag <= 0:
                continue
            defl = np.abs(v[arm.phi_dof] - v[arm.theta_dof])
            out.append((float(abs(lam_k)), float(-lam_k.real / abs(lam_k)), defl / max(defl.max(), 1e-300)))
        return sorted(out, key=lambda t: -t[0])
