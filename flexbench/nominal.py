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

from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np

from .arm import ArmModel, ArmOverrides, batch_model, fast_index, load_arm
from .errors import ModelError

__all__ = ["NominalModel", "NominalBatch", "InverseDynamics"]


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
        self._batch = None   # this model as a NominalBatch of one (its Jacobians), built on first use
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
        # The views must follow the MjData through copies and pickles: drop them (and the batch of
        # one, rebuilt on use), rebind after.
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

    def _one(self) -> "NominalBatch":
        """This model as a batch of one (built on first use): its Jacobians are the batch's, one
        finite-difference scheme for every caller."""
        if self._batch is None:
            self._batch = NominalBatch([self])
        return self._batch

    def rigid_acceleration_jacobian(self, theta: np.ndarray, theta_dot: np.ndarray, tau: np.ndarray
                                    ) -> np.ndarray:
        """d theta''/d(theta, theta') of the rigid model at fixed ``tau``, shape (n, 2n): columns
        ``[d/d theta, d/d theta']`` (1/s^2 and 1/s); :meth:`NominalBatch.rigid_acceleration_jacobian`
        (central differences) of this model alone."""
        return self._one().rigid_acceleration_jacobian(theta[None], theta_dot[None], tau[None])[0]

    def link_acceleration_jacobian(self, theta: np.ndarray, theta_dot: np.ndarray, psi: np.ndarray
                                   ) -> np.ndarray:
        """d theta''/d(theta, theta') of the links at fixed elastic torque ``psi``, shape (n, 2n);
        :meth:`NominalBatch.link_acceleration_jacobian` of this model alone."""
        return self._one().link_acceleration_jacobian(theta[None], theta_dot[None], psi[None])[0]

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

    def _held_at_rest(self, theta: np.ndarray) -> mujoco.MjData:
        """A scratch ``MjData`` at rest at ``theta`` (links at ``theta``, motors at :meth:`rest_state`)
        with the motor torques that hold it applied (``qfrc_applied`` on the rotor hinges, from inverse
        dynamics at rest): the equilibrium the arm is held in, so that ``qacc`` is zero there."""
        m, arm = self.model, self.arm
        d = mujoco.MjData(m)
        d.qpos[arm.theta_qpos] = theta
        d.qpos[arm.phi_qpos] = self.rest_state(theta)
        mujoco.mj_inverse(m, d)
        d.qfrc_applied[arm.phi_dof] = d.qfrc_inverse[arm.phi_dof]
        mujoco.mj_forward(m, d)
        return d

    def linearization(self, theta: np.ndarray, h: float = 1e-6) -> np.ndarray:
        """State matrix of the *elastic* model linearised at rest at ``theta`` (links at ``theta``,
        motors at :meth:`rest_state`, held there by the motor torques): ``d/dt [q; q'] = A [q; q']`` in
        MuJoCo's coordinates, shape (2 nv, 2 nv), by central differences of ``mj_forward``.

        The holding torques matter where the mass matrix depends on the pose (more than one link):
        without them the point is no equilibrium, and ``d(M^-1)/dq`` times the unbalanced spring
        torque on the rotors enters ``A`` as a spurious stiffness."""
        m = self.model
        d = self._held_at_rest(theta)
        q0 = d.qpos.copy()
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
        return A

    def rest_inertia(self, theta: np.ndarray) -> np.ndarray:
        """Mass matrix of the *elastic* model (links and rotors) at rest at ``theta`` (links at
        ``theta``, motors at :meth:`rest_state`), in MuJoCo's coordinates, shape (nv, nv) (kg m^2).

        With :meth:`linearization`, a generalized impulse ``p`` (N m s) at rest starts the linear
        model from ``[0; M^-1 p]``.
        """
        m = self.model
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, self._held_at_rest(theta), M)
        return M

    def elastic_modes(self, theta: np.ndarray, h: float = 1e-6) -> list[tuple[float, float, np.ndarray]]:
        """Oscillatory modes of the nominal *elastic* model linearised at rest at ``theta``.

        Returns
        -------
        list of (omega, zeta, deflection, shape)
            Natural frequency (rad/s), damping ratio, the magnitude of each spring's deflection
            ``|phi_i - theta_i|`` in the mode shape (normalised to max 1, shape (n,)) and the link
            angles' part of the mode shape (real part after scaling its largest entry to +1, shape
            (n,)), fastest first.
        """
        arm = self.arm
        lam, V = np.linalg.eig(self.linearization(theta, h))
        out = []
        for lam_k, v in zip(lam, V.T):
            if lam_k.imag <= 0:
                continue
            defl = np.abs(v[arm.phi_dof] - v[arm.theta_dof])
            links = v[arm.theta_dof]
            shape = (links / links[np.argmax(np.abs(links))]).real
            out.append((float(abs(lam_k)), float(-lam_k.real / abs(lam_k)), defl / max(defl.max(), 1e-300), shape))
        return sorted(out, key=lambda t: -t[0])


# --------------------------------------------------------------------------------------------------
# Batches: B nominal models (one per episode) evaluated together
# --------------------------------------------------------------------------------------------------


_COMPILED: dict[tuple, tuple] = {}


#: Most arm copies in one compiled evaluation model. Composing copies with MjSpec costs more than
#: linearly in their number (the Panda: 0.4 s for 64 copies, 1.7 s for 128, 9.9 s for 256), and a
#: batch of 64 Panda episodes at the Jacobians' 28 states each would be 1,792 copies, most of an hour
#: to compile; above this many the models are evaluated in groups, one ``mj_inverse`` per group.
MAX_COPIES = 64
_CACHE_SIZE = 128


class InverseDynamics:
    """Link inverse dynamics of B nominal models at k states each, in one ``mj_inverse`` call per
    group of at most :data:`MAX_COPIES` copies.

    The evaluation runs on MjModels with copies of the arms (copy ``b * k + j`` of a group is a copy
    of its ``b``-th model, :func:`flexbench.arm.batch_model`), with the rotors tied to their carriers as
    in :meth:`NominalModel.link_torque`: ``f = J_l(theta) theta'' + n(theta, theta')``. Each copy is
    computed by MuJoCo independently of the others, so row ``b`` does not depend on the other rows
    nor on the grouping.

    Parameters
    ----------
    models : sequence of NominalModel
        B nominal models of one structure (their parameter values may differ).
    k : int
        States per model and call.
    """

    def __init__(self, models: Sequence[NominalModel], k: int) -> None:
        models = tuple(models)
        per = max(1, MAX_COPIES // int(k))           # models per group
        self.B, self.k = len(models), int(k)
        self.parts = [(b, min(b + per, self.B), _Copies(models[b:b + per], k)) for b in range(0, self.B, per)]
        self.n = self.parts[0][2].n

    def __call__(self, theta: np.ndarray, theta_dot: np.ndarray, theta_ddot: np.ndarray,
                 out: np.ndarray | None = None, inertia_out: np.ndarray | None = None) -> np.ndarray:
        """``J_l(theta) theta'' + n(theta, theta')`` (N m) at every state.

        Parameters
        ----------
        theta, theta_dot, theta_ddot : ndarray, shape (B, k, n)
        out : ndarray, shape (B, k, n), optional
            Receives the torques.
        inertia_out : ndarray, shape (B, n, n), optional
            Receives J_l (kg m^2) at each model's first state.

        Returns
        -------
        ndarray, shape (B, k, n)
        """
        if len(self.parts) == 1:
            return self.parts[0][2](theta, theta_dot, theta_ddot, out, inertia_out)
        if out is None:
            out = np.empty((self.B, self.k, self.n))
        for lo, hi, part in self.parts:
            part(theta[lo:hi], theta_dot[lo:hi], theta_ddot[lo:hi], out[lo:hi],
                 None if inertia_out is None else inertia_out[lo:hi])
        return out


class _Copies:
    """:class:`InverseDynamics` of a group: its models' ``B * k`` copies in one compiled MjModel."""

    def __init__(self, models: Sequence[NominalModel], k: int) -> None:
        self.models = tuple(models)
        first = self.models[0]
        self.B, self.k, self.n = len(self.models), int(k), first.n
        self._th_q, self._ph_q = first._th_q, first._ph_q
        self._th_v = first._th_v
        # The compiled copies and the CSR positions depend only on the models and k: built once per
        # process (batches of the next seeds of the same scenarios reuse them); the data is new.
        key = (tuple(id(m.arm.model) for m in self.models), self.k)
        cached = _COMPILED.get(key)
        if cached is None:
            cached = self._compile()
            if len(_COMPILED) >= _CACHE_SIZE:
                _COMPILED.pop(next(iter(_COMPILED)))     # the oldest
            _COMPILED[key] = cached
        _, self.model, self._zero_entries, self._M_index = cached
        self.data = mujoco.MjData(self.model)
        self._bind()

    def _compile(self) -> tuple:
        """(the models, kept alive with their ids in the key; the batch MjModel; zero entries; M index)."""
        first = self.models[0]
        model = batch_model([m.arm for m in self.models], self.k)
        arm = first.arm
        nv1, n = first.model.nv, self.n
        # CSR positions in data.M of the link block of every copy (lower triangle stored: (r, c), c <= r).
        m = model
        idx = np.zeros((self.B * self.k, n, n), dtype=np.int64)
        for c in range(self.B * self.k):
            dofs = c * nv1 + arm.theta_dof
            for i in range(n):
                for j in range(n):
                    r, col = max(dofs[i], dofs[j]), min(dofs[i], dofs[j])
                    adr, nnz = m.M_rowadr[r], m.M_rownnz[r]
                    where = np.flatnonzero(m.M_colind[adr:adr + nnz] == col)
                    idx[c, i, j] = adr + where[0] if where.size else -1
        zero = (idx < 0).reshape(self.B, self.k, n, n)[:, 0]
        M_index = np.where(idx < 0, 0, idx).reshape(self.B, self.k, n, n)[:, 0].copy()
        return self.models, model, (zero if zero.any() else None), M_index   # None: links in one branch

    def _bind(self) -> None:
        d, B, k = self.data, self.B, self.k
        nq1, nv1 = self.models[0].model.nq, self.models[0].model.nv
        self._qpos = d.qpos.reshape(B, k, nq1)
        self._qvel = d.qvel.reshape(B, k, nv1)
        self._qacc = d.qacc.reshape(B, k, nv1)
        self._frc = d.qfrc_inverse.reshape(B, k, nv1)
        self._M = d.M
        self._qvel[:] = 0.0      # rotor rates and accelerations stay zero: only link entries are written
        self._qacc[:] = 0.0

    def __getstate__(self) -> dict:
        # The views must follow the MjData through copies and pickles.
        return {k: v for k, v in self.__dict__.items() if k not in ("_qpos", "_qvel", "_qacc", "_frc", "_M")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind()

    def __call__(self, theta: np.ndarray, theta_dot: np.ndarray, theta_ddot: np.ndarray,
                 out: np.ndarray | None = None, inertia_out: np.ndarray | None = None) -> np.ndarray:
        """:meth:`InverseDynamics.__call__` for this group's models (shapes with its B)."""
        qpos = self._qpos
        qpos[..., self._th_q] = theta
        qpos[..., self._ph_q] = theta
        self._qvel[..., self._th_v] = theta_dot
        self._qacc[..., self._th_v] = theta_ddot
        mujoco.mj_inverse(self.model, self.data)
        if out is None:
            out = self._frc[..., self._th_v].copy()
        else:
            out[...] = self._frc[..., self._th_v]
        if inertia_out is not None:
            J = self._M[self._M_index]
            if self._zero_entries is not None:
                J[self._zero_entries] = 0.0
            inertia_out[...] = J
        return out


class NominalBatch:
    """B nominal models of one structure (one per episode of a batch), evaluated together.

    The batched counterpart of :class:`NominalModel`: every method takes and returns arrays with a
    leading batch axis, ``(B, n)`` unless stated; row ``b`` is what ``models[b]`` alone gives (B = 1
    is the per-episode case). Physical constants are ``(B, n)`` arrays.

    Parameters
    ----------
    models : sequence of NominalModel
        One per episode; same MJCF structure (parameter values may differ, gravity may not).
    """

    #: Central-difference step of the inverse-dynamics Jacobians (rad, rad/s).
    JACOBIAN_STEP = 1e-6

    def __init__(self, models: Sequence[NominalModel]) -> None:
        models = tuple(models)
        if not models:
            raise ValueError("NominalBatch needs at least one nominal model")
        first = models[0]
        for m in models[1:]:
            if (m.n, m.model.nq, m.model.nv) != (first.n, first.model.nq, first.model.nv) or \
                    not (np.array_equal(m.arm.theta_dof, first.arm.theta_dof)
                         and np.array_equal(m.arm.phi_dof, first.arm.phi_dof)):
                raise ModelError("NominalBatch: the nominal models differ in structure")
        self.models = models
        self.size = len(models)
        self.n = first.n
        stack = lambda name: np.stack([np.asarray(getattr(m, name), dtype=float) for m in models])  # noqa: E731
        #: Rotor inertia J_m (kg m^2), rotor and link friction B_m, B_l (N m s/rad), stiffness K
        #: (N m/rad), compliance eps = 1/K, torque limit (N m): each shape (B, n).
        self.J_m, self.B_m, self.B_l, self.K = stack("J_m"), stack("B_m"), stack("B_l"), stack("K")
        self.eps = 1.0 / self.K
        self.torque_limit = stack("torque_limit")
        self._evaluators: dict[int, InverseDynamics] = {}
        self._zeros = np.zeros((self.size, 1, self.n))

    def evaluator(self, k: int) -> InverseDynamics:
        """The inverse-dynamics evaluator at ``k`` states per model (built once, then reused)."""
        ev = self._evaluators.get(k)
        if ev is None:
            ev = self._evaluators[k] = InverseDynamics(self.models, k)
        return ev

    # -- the reduced model, batched -------------------------------------------------------------

    def link_torque(self, theta: np.ndarray, theta_dot: np.ndarray, theta_ddot: np.ndarray,
                    inertia_out: np.ndarray | None = None) -> np.ndarray:
        """``J_l(theta) theta'' + n(theta, theta')`` (N m), shape (B, n); J_l into ``inertia_out`` (B, n, n)."""
        return self.evaluator(1)(theta[:, None], theta_dot[:, None], theta_ddot[:, None],
                                 inertia_out=inertia_out)[:, 0]

    def gravity(self, theta: np.ndarray) -> np.ndarray:
        """Gravity torque G_l(theta) on the links (N m), shape (B, n)."""
        z = self._zeros
        return self.evaluator(1)(theta[:, None], z, z)[:, 0]

    def link_inertia(self, theta: np.ndarray) -> np.ndarray:
        """J_l(theta) (kg m^2), shape (B, n, n)."""
        J = np.empty((self.size, self.n, self.n))
        z = self._zeros
        self.evaluator(1)(theta[:, None], z, z, inertia_out=J)
        return J

    def solve(self, J: np.ndarray, r: np.ndarray) -> np.ndarray:
        """``J^-1 r`` for each episode: J (B, n, n), r (B, n) -> (B, n)."""
        if self.n == 1:
            return r / J[:, 0]
        return np.linalg.solve(J, r[..., None])[..., 0]

    def rigid_acceleration(self, theta: np.ndarray, theta_dot: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """theta'' of the rigid model ``(J_l + J_m) theta'' + n + B_m theta' = tau`` (rad/s^2)."""
        J = np.empty((self.size, self.n, self.n))
        z = self._zeros
        bias = self.evaluator(1)(theta[:, None], theta_dot[:, None], z, inertia_out=J)[:, 0]
        J[:, range(self.n), range(self.n)] += self.J_m
        return self.solve(J, tau - bias - self.B_m * theta_dot)

    def link_acceleration(self, theta: np.ndarray, theta_dot: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """theta'' of the links under the elastic torque ``psi``: ``J_l^-1 (psi - n)`` (rad/s^2)."""
        J = np.empty((self.size, self.n, self.n))
        z = self._zeros
        bias = self.evaluator(1)(theta[:, None], theta_dot[:, None], z, inertia_out=J)[:, 0]
        return self.solve(J, psi - bias)

    def inverse_jacobians(self, theta: np.ndarray, theta_dot: np.ndarray, theta_ddot: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray]:
        """d f / d theta and d f / d theta' of ``f = J_l theta'' + n`` at fixed theta'', each (B, n, n).

        Central differences of step :attr:`JACOBIAN_STEP`, all 4n perturbed states in one call. The
        rotors are tied to their carriers, so d/d theta_j moves phi_j with theta_j.
        """
        n, h = self.n, self.JACOBIAN_STEP
        ev = self.evaluator(4 * n)
        th = np.repeat(theta[:, None], 4 * n, axis=1)
        thd = np.repeat(theta_dot[:, None], 4 * n, axis=1)
        thdd = np.repeat(theta_ddot[:, None], 4 * n, axis=1)
        for j in range(n):
            th[:, 4 * j, j] += h
            th[:, 4 * j + 1, j] -= h
            thd[:, 4 * j + 2, j] += h
            thd[:, 4 * j + 3, j] -= h
        f = ev(th, thd, thdd)                                  # (B, 4n, n)
        dq = (f[:, 0::4] - f[:, 1::4]) / (2 * h)               # (B, j, i): d f_i / d theta_j
        dv = (f[:, 2::4] - f[:, 3::4]) / (2 * h)
        return dq.transpose(0, 2, 1), dv.transpose(0, 2, 1)

    def rigid_acceleration_jacobian(self, theta: np.ndarray, theta_dot: np.ndarray, tau: np.ndarray
                                    ) -> np.ndarray:
        """d theta''/d(theta, theta') of the rigid model at fixed ``tau``, shape (B, n, 2n).

        ``a = (J_l + J_m)^-1 (tau - n - B_m theta')``, so ``da/dx = -(J_l + J_m)^-1 (df/dx + [0, B_m])``
        with ``f = J_l a + n`` differentiated at the acceleration ``a`` itself.
        """
        a = self.rigid_acceleration(theta, theta_dot, tau)
        J = self.link_inertia(theta)
        J[:, range(self.n), range(self.n)] += self.J_m
        dq, dv = self.inverse_jacobians(theta, theta_dot, a)
        dv[:, range(self.n), range(self.n)] += self.B_m
        return -np.linalg.solve(J, np.concatenate([dq, dv], axis=2))

    def link_acceleration_jacobian(self, theta: np.ndarray, theta_dot: np.ndarray, psi: np.ndarray
                                   ) -> np.ndarray:
        """d theta''/d(theta, theta') of the links at fixed elastic torque ``psi``, shape (B, n, 2n)."""
        a = self.link_acceleration(theta, theta_dot, psi)
        J = self.link_inertia(theta)
        dq, dv = self.inverse_jacobians(theta, theta_dot, a)
        return -np.linalg.solve(J, np.concatenate([dq, dv], axis=2))

    def fast_subsystem(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The fast subsystem (11) of each episode at ``theta``: ``A_b, A_a, B``, each (B, n, n).

        See :meth:`NominalModel.fast_subsystem`.
        """
        out = [m.fast_subsystem(theta[b]) for b, m in enumerate(self.models)]
        return tuple(np.stack([o[i] for o in out]) for i in range(3))  # type: ignore[return-value]

    def rest_state(self, theta: np.ndarray) -> np.ndarray:
        """Motor angles that hold the links at rest at ``theta``: ``theta + K^-1 G(theta)`` (rad), (B, n)."""
        return theta + self.gravity(theta) / self.K
