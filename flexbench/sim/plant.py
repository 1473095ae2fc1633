"""The true arm: owns the MuJoCo state, puts it at rest, runs open-loop experiments.

Only :mod:`flexbench.sim` touches the plant's ``MjData``: this module (the state, the rest pose, the
open-loop hammer tests of the identification) and :mod:`flexbench.sim.loop` (the closed loop).
Saturation is the actuator's ``ctrlrange``; a motor lag and dry friction are in the model
(:class:`flexbench.arm.ArmOverrides`).
"""

from __future__ import annotations

import hashlib

import mujoco
import numpy as np
from mujoco import rollout

from ..arm import ArmModel
from ..drive import curve_params, spring_deflection
from ..errors import ScenarioError
from ..measurement import MeasurementSpec
from .effects import DriveForces, step_with_forces
from .guards import LoopGuards, divergence
from .sensors import Sensors

__all__ = ["Plant"]


class Plant:
    """The true elastic-joint arm.

    Parameters
    ----------
    arm : ArmModel
        The arm compiled with the true parameters.
    measurement : MeasurementSpec
        Measured channels, their noise and quantization.
    control_period : float
        Control period dt (s); must be a whole multiple of the model's timestep.
    delay : int
        Actuation delay in control periods (>= 0).
    theta_bound : float
        ``|theta_i|`` beyond this (rad) counts as divergence.
    measurement_delay : int
        Measurement delay in control periods (>= 0).
    """

    def __init__(self, arm: ArmModel, measurement: MeasurementSpec, control_period: float,
                 delay: int = 0, theta_bound: float = 20.0, measurement_delay: int = 0) -> None:
        m = arm.model
        ratio = control_period / m.opt.timestep
        n_sub = int(round(ratio))
        if n_sub < 1 or abs(ratio - n_sub) > 1e-9 * max(1.0, ratio):
            raise ScenarioError(f"control_period = {control_period!r} s is not a whole multiple of the "
                                f"physics timestep {m.opt.timestep!r} s")
        for key, v in (("delay", delay), ("measurement_delay", measurement_delay)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ScenarioError(f"{key} = {v!r}: must be a whole number of control periods >= 0")
        if not theta_bound > 0:
            raise ScenarioError(f"theta_bound = {theta_bound!r}: must be > 0")
        self.arm = arm
        self.model = m
        self.data = mujoco.MjData(m)
        self.n = arm.n
        self.dt = n_sub * m.opt.timestep
        self.n_sub = n_sub
        self.delay = delay
        self.measurement_delay = measurement_delay
        self.theta_bound = float(theta_bound)
        self.measurement = measurement
        self.sensors = Sensors(arm, measurement, self.dt)
        self.layout = self.sensors.layout
        self._hold = np.zeros(arm.n)
        #: The motors' actuator ids when they have a state (a lag, or the dcmotor's current: the applied
        #: torque is then ``act_gain`` times that state, recorded by the loop), else None.
        adr = m.actuator_actadr[arm.actuators]
        self.lag_actuators = arm.actuators if (adr >= 0).any() else None
        #: Where each motor's state is in ``act`` (0 for a motor without one), and its torque per unit.
        self.act_index = np.where(adr >= 0, adr, 0)
        self.act_gain = np.where(m.actuator_dyntype[arm.actuators] == mujoco.mjtDyn.mjDYN_DCMOTOR,
                                 m.actuator_gainprm[arm.actuators, 1], 1.0)
        self._has_act = adr >= 0
        #: The drive effects the loop computes (:mod:`flexbench.sim.effects`), or None.
        self.effects = DriveForces.of(arm)

    # -- state -------------------------------------------------------------------------------

    def reset(self, theta0: np.ndarray) -> None:
        """Put the arm at rest in static equilibrium with the links at ``theta0`` (rad), shape (n,).

        The motors sit at ``phi0 = theta0 + K^-1 G(theta0)`` so that the springs carry gravity, and
        the torque that holds this pose (applied before the first delayed command, and the motors'
        state when they lag) is ``G(theta0)``.
        """
        m, d, arm = self.model, self.data, self.arm
        mujoco.mj_resetData(m, d)
        theta0 = np.asarray(theta0, dtype=float)
        gear = None if arm.gear_qpos is None else arm.gear_qpos >= 0     # three-mass joints
        d.qpos[arm.theta_qpos] = theta0
        d.qpos[arm.phi_qpos] = theta0
        if gear is not None:
            d.qpos[arm.gear_qpos[gear]] = theta0[gear]
        d.qvel[:] = 0.0
        d.qacc[:] = 0.0
        mujoco.mj_inverse(m, d)
        g = d.qfrc_inverse[arm.theta_dof].copy()   # link-side torque that holds theta0 at rest
        d.qpos[arm.phi_qpos] = theta0 + rest_deflection(arm, g)
        if gear is not None:                        # the torsion bar carries g, the gearbox too
            d.qpos[arm.gear_qpos[gear]] = theta0[gear] + g[gear] / arm.torsion_stiffness[gear]
        d.qacc[:] = 0.0
        if self.lag_actuators is not None:
            has = self._has_act
            d.act[self.act_index[has]] = g[has] / self.act_gain[has]
        mujoco.mj_forward(m, d)
        self._hold = g

    # -- open-loop experiments ---------------------------------------------------------------

    def experiment(self, motor_torque: np.ndarray, link_torque: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """Run open loop from the current state and return what the sensors measure.

        Parameters
        ----------
        motor_torque : ndarray, shape (n_steps, n)
            Commanded motor torque, held over each control period (N m).
        link_torque : ndarray, shape (n_steps, n)
            External torque on each link hinge over each control period (N m): a hammer blow.
        noise : ndarray, shape (n_steps, n_y)

        Returns
        -------
        y : ndarray, shape (n_steps, n_y)
            The measurement at the start of each period (delayed and quantized as in closed loop).
        """
        m, d, arm = self.model, self.data, self.arm
        N, nq, nv, k = len(motor_torque), m.nq, m.nv, self.n_sub
        # Open loop: one mujoco.rollout call steps all N periods in MuJoCo's C loop (the same steps as
        # a loop of mj_step; the constraint solver's warm start goes in and carries over).
        u = np.zeros((N, mujoco.mj_stateSize(m, _CONTROL)))
        u[:, :m.nu] = motor_torque                              # the control vector: ctrl, then qfrc_applied
        u[:, m.nu + arm.theta_dof] = link_torque
        full = mujoco.mjtState.mjSTATE_FULLPHYSICS
        x0 = np.empty(mujoco.mj_stateSize(m, full))
        mujoco.mj_getState(m, d, x0, full)
        warm = d.qacc_warmstart.copy()
        if self.effects is None:
            after = _open_loop(m, d, x0, warm, u, k)            # the state after each period
        else:
            after = self._open_loop_effects(u, k)
        d.qfrc_applied[:] = 0.0
        X = np.empty((N, nq + nv))
        X[0] = np.r_[x0[1:1 + nq], x0[1 + nq:1 + nq + nv]]      # FULLPHYSICS: time, qpos, qvel, ...
        X[1:] = after[:-1, 1:1 + nq + nv]
        zi, Z = self.sensors.dahl_act, None                    # the Dahl states the torque sensor reads
        if zi is not None:
            acts = 1 + nq + nv + zi                              # FULLPHYSICS: time, qpos, qvel, act, ...
            Z = np.r_[x0[acts][None], after[:-1, acts]]
        dm = self.measurement_delay
        if dm:
            late = lambda A: np.concatenate([np.repeat(A[:1], dm, axis=0), A[:N - dm]])[:N]  # noqa: E731
            X, Z = late(X), None if Z is None else late(Z)
        return self.sensors.sense(X, noise, Z)

    def _open_loop_effects(self, u: np.ndarray, k: int) -> np.ndarray:
        """:func:`_open_loop` with the loop's drive forces: one mj_step at a time (the forces of each
        step from its start state, as in the closed loop)."""
        m, d, arm = self.model, self.data, self.arm
        full = mujoco.mjtState.mjSTATE_FULLPHYSICS
        out = np.empty((len(u), mujoco.mj_stateSize(m, full)))
        apply = self.effects.bind(d.qpos, d.qvel, d.qfrc_applied)
        with LoopGuards():
            for r, row in enumerate(u):
                d.ctrl[:] = row[:m.nu]
                step_with_forces(m, d, apply, k, row[m.nu + arm.theta_dof], arm.theta_dof)
                mujoco.mj_getState(m, d, out[r], full)
        d.qfrc_applied[:] = 0.0
        return out

    def measure(self) -> np.ndarray:
        """The measurement of the current state without noise, shape (n_y,)."""
        zi, d = self.sensors.dahl_act, self.data
        return self.sensors.sense(np.r_[d.qpos, d.qvel][None], np.zeros((1, self.sensors.size)),
                                  None if zi is None else d.act[zi][None])[0]

    @property
    def hold_torque(self) -> np.ndarray:
        """Motor torque that holds the rest pose set by :meth:`reset` (N m), shape (n,)."""
        return self._hold.copy()

    def check_block(self, X: np.ndarray, U: np.ndarray, k0: int, k1: int, times: np.ndarray):
        """First torque error or divergence among the steps k0..k1-1 of one episode (states ``X``
        (N + 1, nq + nv), commands ``U`` (N, n)), or None (:func:`flexbench.sim.guards.divergence`)."""
        if k1 <= k0:
            return None
        return divergence(X[k0:k1 + 1], U[k0:k1], k0, self.arm.theta_qpos, m_nq=self.model.nq,
                          theta_bound=self.theta_bound, dt=self.dt, t0=float(times[0]))

    def applied(self, commands: np.ndarray, torque_noise: np.ndarray | None, act: np.ndarray | None) -> np.ndarray:
        """The torque the motors apply at the start of each period: the lagging actuators' state,
        else the command that acts (``commands``: rows of the delayed command) plus the torque noise,
        clipped to ctrlrange."""
        applied = commands.copy() if torque_noise is None else commands + torque_noise
        m, a = self.model, self.arm.actuators
        limited = m.actuator_ctrllimited[a].astype(bool)
        lo = np.where(limited, m.actuator_ctrlrange[a, 0], -np.inf)
        hi = np.where(limited, m.actuator_ctrlrange[a, 1], np.inf)
        applied = np.clip(applied, lo, hi)
        if act is not None:
            force = act * self.act_gain
            flim = m.actuator_forcelimited[a].astype(bool)
            force = np.clip(force, np.where(flim, m.actuator_forcerange[a, 0], -np.inf),
                            np.where(flim, m.actuator_forcerange[a, 1], np.inf))
            applied = np.where(self._has_act, force, applied)
        return applied


def rest_deflection(arm: ArmModel, torque: np.ndarray) -> np.ndarray:
    """The spring deflection phi - theta (rad) that carries ``torque`` (N m) at rest: ``torque / k``,
    or the inverse of the drive's static spring curve (dead band, piecewise-linear, cubic)."""
    params = curve_params(arm.overrides, arm.n)
    if params is None:
        return torque / arm.stiffness
    return spring_deflection(torque, arm.stiffness, params)


#: The open-loop experiments' control vector: the motor commands, then the forces on the joints.
_CONTROL = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_QFRC_APPLIED

#: Recent open-loop runs by content: (model, start state, warm start, inputs) -> states. Scenarios that
#: share the true arm (an eps-ratio or noise sweep) repeat the identification's physics exactly; the
#: noise is added after. Per process, the last few only.
_OPEN_LOOP: dict[bytes, np.ndarray] = {}


def _open_loop(m: mujoco.MjModel, d: mujoco.MjData, x0: np.ndarray, warm: np.ndarray, u: np.ndarray,
               k: int) -> np.ndarray:
    """The FULLPHYSICS state after each of the len(u) periods of k physics steps (one rollout call),
    with ``d`` left at the end as the rollout leaves it (state and warm start), cached or not."""
    buf = np.zeros(mujoco.mj_sizeModel(m), dtype=np.uint8)
    mujoco.mj_saveModel(m, None, buf)
    h = hashlib.sha256(buf.tobytes())
    for a in (x0, warm, u, np.array([k])):
        h.update(np.ascontiguousarray(a).tobytes())
    key = h.digest()
    hit = _OPEN_LOOP.get(key)
    if hit is None:
        with LoopGuards():
            out, _ = rollout.rollout(m, d, x0[None], np.repeat(u, k, axis=0)[None], control_spec=_CONTROL,
                                     initial_warmstart=warm[None])
        states = out[0, k - 1::k]
        states.flags.writeable = False
        if len(_OPEN_LOOP) >= 8:
            _OPEN_LOOP.pop(next(iter(_OPEN_LOOP)))
        _OPEN_LOOP[key] = hit = (states, d.qacc_warmstart.copy())
    states, warm_end = hit
    mujoco.mj_setState(m, d, states[-1], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    d.qacc_warmstart[:] = warm_end
    return states
