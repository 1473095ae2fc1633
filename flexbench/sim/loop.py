"""The sampled-data loop: the one owner of what happens at each control instant.

At each control instant ``t_k = k dt`` of an episode the loop

1. records the state ``x_k = [qpos, qvel]`` (and the actuator state, when the motor has a lag, and
   the Dahl states the joint-torque sensor reads);
2. forms the measurement ``y_k = Q(C x_{k - d_m} + v_k)`` (:class:`~flexbench.sim.sensors.Sensors`):
   the channels read ``d_m = measurement_delay`` periods late (the initial state before the start),
   Gaussian noise ``v_k`` drawn in advance, the encoders' quantization ``Q``;
3. asks the controller for a torque ``u_k`` (timed; past the deadline the episode ends ``timeout``);
4. integrates the physics over one period with ``u_{k - d_a} + w_k`` held on the motors (zero-order
   hold; ``d_a = delay`` periods of actuation delay, the hold torque of the start pose before the first
   command acts; torque noise ``w_k``) and the pushes ``p_k`` on the links.

The delay lines are the rows in front of :class:`LoopArrays`' state and command arrays, the same for
every way of driving the loop:

* :func:`run_loop` — one episode, the controller called from the loop;
* :func:`run_batched` — B episodes of one structure stepped together (``mujoco.batch``), one
  ``step_batch`` call per instant, each episode frozen where it fails;
* :class:`Stepper` — one period at a time from outside (the Gymnasium environment).

The loops stop an episode with status ``diverged`` on a non-finite state, ``|theta| > theta_bound``
or ``|qvel| >`` :data:`~flexbench.sim.guards.QVEL_BOUND`, with ``error`` when the controller raises
anything (``SystemExit`` and a ``KeyboardInterrupt`` of its own included; the user's interrupt,
:mod:`flexbench.interrupts`, still stops the run) or returns a wrong shape, a complex or a non-finite
torque, and with ``timeout`` past the wall-clock deadline (:mod:`flexbench.sim.guards`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import batch as mj_batch

from .. import interrupts, stepcount
from ..arm import fast_index
from ..errors import describe, reraise_interrupt
from ..measurement import quantize
from .guards import BLOCK, QVEL_BOUND, BadOutput, EpisodeTimeout, LoopGuards, divergence, mujoco_note
from .effects import DriveForces, step_with_forces
from .plant import Plant
from .sensors import Readout, stacked

__all__ = ["PlantRun", "LoopArrays", "record", "run_loop", "run_batched", "BatchAbort", "Stepper"]

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


@dataclass
class PlantRun:
    """Raw record of one closed-loop run, sampled at the control instants.

    Attributes
    ----------
    status : str
        ``"ok"``, ``"diverged"``, ``"error"`` or ``"timeout"``.
    message : str
        Why the run ended early (empty when ``ok``).
    n_samples : int
        Number of control instants kept (all arrays below have this many rows).
    qpos, qvel : ndarray, shape (n_samples, nq), (n_samples, nv)
        The plant's state at each control instant, before that instant's torque acts.
    tau_cmd : ndarray, shape (n_samples, n)
        Torque returned by the policy at each instant (N m).
    tau : ndarray, shape (n_samples, n)
        Torque the motors apply at the start of each period: the delayed command plus torque noise,
        saturated, through the motor's lag if it has one (N m).
    y : ndarray, shape (n_samples, n_y)
        The measurement given to the policy.
    compute_ns : ndarray of int64, shape (n_samples,)
        Wall time of each policy call (ns).
    telemetry : ndarray or None, shape (n_samples, n_telemetry)
    t_end : float
        Time of the last kept sample plus one period, or of the divergence / error (s).
    """

    status: str
    message: str
    n_samples: int
    qpos: np.ndarray
    qvel: np.ndarray
    tau_cmd: np.ndarray
    tau: np.ndarray
    y: np.ndarray
    compute_ns: np.ndarray
    telemetry: np.ndarray | None
    t_end: float




def record(plant: Plant, status: str, message: str, k_end: int, times: np.ndarray, Xf: np.ndarray,
           Uf: np.ndarray, noise: np.ndarray, torque_noise: np.ndarray | None, ACT: np.ndarray | None, T: np.ndarray,
           TEL: np.ndarray | None, Zf: np.ndarray | None = None) -> PlantRun:
    """The :class:`PlantRun` of one episode's loop (every loop of this module).

    ``Xf`` (N + 1 + d_m, nq + nv): the states with the d_m leading copies of the initial one;
    ``Uf`` (N + d_a, n): the commands after d_a rows of the hold torque; ``ACT`` (N, n) the
    actuators' state or None; ``T`` (N,) int64 wall times (ns); ``TEL`` (N, n_tel) or None; ``Zf``
    the torque sensor's Dahl states beside ``Xf`` (:class:`LoopArrays`) or None; only the first
    ``k_end`` instants are kept.
    """
    nq, N, dm, da = plant.model.nq, len(times), plant.measurement_delay, plant.delay
    X, U = Xf[dm:], Uf[da:]
    y = plant.sensors.sense(Xf[:k_end], noise[:k_end],            # what the sensors read at each instant
                            None if Zf is None else Zf[:k_end])
    applied = plant.applied(Uf[:k_end], None if torque_noise is None else torque_noise[:k_end],
                            None if ACT is None else ACT[:k_end])
    t_end = float(times[k_end - 1] + plant.dt) if k_end else 0.0
    if status != "ok" and k_end < N:
        t_end = float(times[k_end])
    X = X[:k_end]
    return PlantRun(
        status=status, message=message, n_samples=k_end, qpos=X[:, :nq].copy(), qvel=X[:, nq:].copy(),
        tau_cmd=U[:k_end].copy(), tau=applied, y=y, compute_ns=np.array(T[:k_end], dtype=np.int64),
        telemetry=None if TEL is None else np.array(TEL[:k_end]), t_end=t_end,
    )


class LoopArrays:
    """What a loop fills, time-major, with the delay lines in front: one episode, or B episodes
    (``batch = B``: one contiguous (B, ...) slab per instant).

    Attributes
    ----------
    Xf : ndarray, shape (N + 1 + d_m, [B,] nq + nv)
        The states, after d_m copies of the initial one (what the late sensors read before t = 0);
        ``X = Xf[d_m:]``, row k the state at t_k.
    Uf : ndarray, shape (N + d_a, [B,] n)
        The commands, after d_a rows of the hold torque (what acts before the first command);
        ``U = Uf[d_a:]``, row k the command of t_k; row k of ``Uf`` is what acts over period k.
    T : ndarray of int64, shape (N, [B])
        The controller's wall time per instant (ns).
    TEL : ndarray or None, shape (N, [B,] n_tel)
    ACT : ndarray or None, shape (N, [B,] n)
        The lagging actuators' state at each instant (the applied torque), when the motors lag.
    Zf, Z : ndarray or None, shape (N + 1 + d_m, [B,] n)
        The Dahl states the torque sensor reads (``act[dahl_act]``, from ``z0`` at the start), laid
        out as ``Xf`` and ``X``, when :attr:`Sensors.dahl_act <flexbench.sim.sensors.Sensors.dahl_act>`
        is not None.
    hold : ndarray, shape ([B,] n)
    """

    def __init__(self, plant: Plant, N: int, x0: np.ndarray, hold: np.ndarray, n_tel: int | None,
                 batch: int | None = None, z0: np.ndarray | None = None) -> None:
        b = () if batch is None else (batch,)
        m, n, dm, da = plant.model, plant.n, plant.measurement_delay, plant.delay
        self.Xf = np.empty((N + 1 + dm, *b, m.nq + m.nv))
        self.Xf[:dm + 1] = x0
        self.X = self.Xf[dm:]
        self.Uf = np.empty((N + da, *b, n))
        self.Uf[:da] = hold
        self.U = self.Uf[da:]
        self.T = np.zeros((N, *b), dtype=np.int64)
        self.TEL = None if n_tel is None else np.zeros((N, *b, n_tel))
        self.ACT = None if plant.lag_actuators is None else np.zeros((N, *b, n))
        self.Zf = self.Z = None
        if z0 is not None:
            self.Zf = np.empty((N + 1 + dm, *b, n))
            self.Zf[:dm + 1] = z0
            self.Z = self.Zf[dm:]
        self.hold = hold


def run_loop(plant: Plant, policy, times: np.ndarray, ref: np.ndarray, noise: np.ndarray,
        telemetry: np.ndarray | None = None, deadline_ns: int | None = None,
        torque_noise: np.ndarray | None = None, pushes: np.ndarray | None = None) -> PlantRun:
    """Run the closed loop from the current state.

    Parameters
    ----------
    policy : callable ``(t, y, ref_k) -> tau``
        Called once per control instant with the time (s), the measurement, shape (n_y,), and the
        reference ``ref[k]``, shape (5, n); returns the torque, an ndarray of shape (n,).
    times : ndarray, shape (n_steps,)
        Control instants (s).
    ref : ndarray, shape (n_steps, 5, n)
    noise : ndarray, shape (n_steps, n_y)
    telemetry : ndarray or None, shape (n_tel,)
        The policy's telemetry buffer, copied after every call.
    deadline_ns : int or None
        ``time.perf_counter_ns()`` value past which the run ends with status ``timeout``.
    torque_noise, pushes : ndarray or None, shape (n_steps, n)
        Torque noise on the motors and external torques on the links per period (N m).
    """
    m, d = plant.model, plant.data
    n, nq, nv = plant.n, m.nq, m.nv
    N = len(times)
    dm, da = plant.measurement_delay, plant.delay
    zi = plant.sensors.dahl_act
    a = LoopArrays(plant, N, np.concatenate((d.qpos, d.qvel)), plant.hold_torque,
                   None if telemetry is None else telemetry.size, z0=None if zi is None else d.act[zi])
    Xf, X, Uf, U, T, TEL, ACT, Zf, Z = a.Xf, a.X, a.Uf, a.U, a.T, a.TEL, a.ACT, a.Zf, a.Z
    qpos, qvel, ctrl, act = d.qpos, d.qvel, d.ctrl, d.act
    shape, n_sub = (n,), plant.n_sub
    iy, read = plant.sensors.row_reader()
    quant, ro, lp = plant.sensors.quant, plant.sensors.readout, None
    step, clock = mujoco.mj_step, time.perf_counter_ns
    # Iterators over row views and floats, advanced together one block at a time: zip hands each
    # step its rows without an index lookup per array (several times cheaper than numpy indexing).
    # zip takes from range first, so the other iterators stop exactly at the end of the block.
    # Each state row is written through views of its qpos and qvel parts (an Ellipsis assignment
    # makes no slice per step); the sensors read a strided view of the sensed entries when they are
    # a slice of the state (no indexing per step), else each late row (Xs: late by dm; Uf: by da).
    rows_Xq, rows_Xv, rows_U, rows_Uf = iter(X[:, :nq]), iter(X[:, nq:]), iter(U), iter(Uf)
    rows_Xs = iter(Xf[:, iy]) if iy is not None else iter(Xf)
    rows_noise, rows_ref, rows_t = iter(noise), iter(ref), iter(times.tolist())
    link_frc, th = d.qfrc_applied, plant.arm.theta_dof
    eff, aidx = plant.effects, fast_index(plant.act_index)
    apply = None if eff is None else eff.bind(qpos, qvel, link_frc)
    T_list = [0] * N        # controller wall time per step (ns), into T at the end
    ctrl[:] = a.hold
    status, message, k_end = "ok", "", N
    k0 = 0
    deadline = deadline_ns if deadline_ns is not None else 1 << 62
    # the plain loop (no quantization, lag, telemetry, torque noise or pushes) tests one local
    extras = not (quant is None and ACT is None and TEL is None and torque_noise is None and pushes is None
                  and eff is None)
    with LoopGuards() as caught:
        try:
            while k0 < N:
                k1 = min(k0 + BLOCK, N)
                for k, xq, xv, xs, uk, uc, nk, rk, tk in zip(range(k0, k1), rows_Xq, rows_Xv, rows_Xs, rows_U,
                                                              rows_Uf, rows_noise, rows_ref, rows_t):
                    xq[...] = qpos
                    xv[...] = qvel
                    raw = xs if read is None else read(xs)      # the state the sensors read
                    if ro is not None:          # a real joint's sensors: nonlinear readings, low-pass
                        if Zf is not None:
                            Z[k] = act[zi]
                        raw = lp = ro.lowpass(lp, ro.correct(xs, raw, None if Zf is None else Zf[k]))
                    y = raw + nk
                    if extras:
                        if quant is not None:
                            y = quantize(y, quant)
                        if ACT is not None:
                            ACT[k] = act[aidx]
                    t0 = clock()
                    if t0 > deadline:
                        raise EpisodeTimeout
                    u = policy(tk, y, rk)
                    T_list[k] = clock() - t0
                    if u.shape != shape:      # not an ndarray: AttributeError, reported below
                        raise BadOutput(f"controller returned a torque of shape {u.shape}, expected {shape}")
                    uk[...] = u
                    # this period runs on the command of da periods ago (u itself when da = 0)
                    if extras:
                        if TEL is not None:
                            TEL[k] = telemetry
                        ctrl[:] = uc if torque_noise is None else uc + torque_noise[k]
                        if eff is not None:     # the drive forces, from each physics step's start state
                            step_with_forces(m, d, apply, n_sub, None if pushes is None else pushes[k], th)
                            continue
                        if pushes is not None:
                            link_frc[th] = pushes[k]
                    else:
                        ctrl[...] = uc
                    step(m, d, n_sub)
                stepcount.add(k1 - k0)          # progress displays, once per block
                X[k1, :nq] = qpos
                X[k1, nq:] = qvel
                bad = plant.check_block(X, U, k0, k1, times)
                if bad is not None:
                    status, message, k_end = bad
                    break
                k0 = k1
        except BaseException as exc:  # a failing controller is a recorded outcome, not a crash
            if isinstance(exc, KeyboardInterrupt) and interrupts.requested():
                raise                     # the user's Ctrl-C / SIGTERM: stop the run
            k = locals().get("k", k0)  # X[k] was recorded before the failing call
            bad = plant.check_block(X, U, k0, k, times)
            if bad is not None:
                status, message, k_end = bad
            elif isinstance(exc, EpisodeTimeout):
                status, k_end = "timeout", k
                message = f"episode exceeded its wall-clock limit at t = {times[k]:.4f} s (simulated)"
            else:
                if isinstance(exc, BadOutput):
                    text = exc.args[0]
                elif isinstance(exc, np.exceptions.ComplexWarning):
                    text = f"controller returned a complex torque, expected real numbers of shape {shape}"
                elif isinstance(exc, AttributeError) and _raised_here(exc):   # u.shape of a non-array
                    text = (f"controller returned a {type(locals().get('u')).__name__}, expected a numpy "
                            f"array of shape {shape}")
                else:
                    text = describe(exc)
                status, message, k_end = "error", f"controller failed at t = {times[k]:.4f} s: {text}", k
        finally:
            link_frc[:] = 0.0
    if status == "diverged" and caught.messages:
        message += mujoco_note(caught.messages[0])
    T[:] = T_list
    return record(plant, status, message, k_end, times, Xf, Uf, noise, torque_noise, ACT, T, TEL, Zf)


def _raised_here(exc: BaseException) -> bool:
    """Whether ``exc`` was raised in :func:`run_loop` itself rather than inside the controller."""
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    return tb is not None and tb.tb_frame.f_code is run_loop.__code__


class Stepper:
    """One episode's loop driven from outside, one :meth:`observe` / :meth:`advance` per control
    instant (the Gymnasium environment): the same delay lines, noise and checks as :func:`run_loop`.

    Parameters
    ----------
    plant : Plant
        Put at rest by :meth:`Plant.reset`; the loop starts from its current state.
    n_steps : int
        Control instants of the episode.
    """

    def __init__(self, plant: Plant, n_steps: int) -> None:
        d = plant.data
        self.plant, self.k = plant, 0
        self.zi = plant.sensors.dahl_act
        self.arrays = LoopArrays(plant, n_steps, np.concatenate((d.qpos, d.qvel)), plant.hold_torque, None,
                                 z0=None if self.zi is None else d.act[self.zi])
        d.ctrl[:] = self.arrays.hold
        self.apply = None if plant.effects is None else plant.effects.bind(d.qpos, d.qvel, d.qfrc_applied)
        self._filtered: list[np.ndarray] = []     # the torque sensor's low-pass output per instant

    def observe(self, noise: np.ndarray) -> np.ndarray:
        """The measurement at the current instant with the noise ``noise`` (n_y,), shape (n_y,): the
        state ``measurement_delay`` periods ago, sensed as in :func:`run_loop` (the torque sensor's
        low-pass carried from instant to instant)."""
        sensors = self.plant.sensors
        ro = sensors.readout
        Zf = self.arrays.Zf
        if ro is None or ro.a is None:
            return sensors.sense(self.arrays.Xf[self.k][None], noise[None], None if Zf is None else Zf[self.k][None])[0]
        while len(self._filtered) <= self.k:       # each instant's reading once, in order
            j = len(self._filtered)
            x = self.arrays.Xf[j]
            self._filtered.append(ro.lowpass(self._filtered[-1] if self._filtered else None,
                                             ro.correct(x, sensors.C @ x, None if Zf is None else Zf[j])))
        return sensors.finish(self._filtered[self.k], noise)

    def advance(self, u: np.ndarray, torque_noise: np.ndarray | None = None,
                push: np.ndarray | None = None, t: float = 0.0) -> tuple[str, str, int] | None:
        """Integrate one control period from the instant ``t`` (s) with the command ``u`` (N m),
        shape (n,): the motors get the command of ``delay`` periods ago plus ``torque_noise``, the links
        ``push`` (N m). Returns None, or ``(status, message, 1)`` when the command is non-finite or the
        new state diverged (:func:`~flexbench.sim.guards.divergence`)."""
        plant, a, k = self.plant, self.arrays, self.k
        m, d = plant.model, plant.data
        if np.iscomplexobj(u):
            return ("error", f"controller returned a complex torque at t = {t:.4f} s, expected real numbers", 1)
        a.U[k] = u
        acting = a.Uf[k]
        d.ctrl[:] = acting if torque_noise is None else acting + torque_noise
        th = plant.arm.theta_dof
        with LoopGuards():
            if self.apply is not None:
                step_with_forces(m, d, self.apply, plant.n_sub, push, th)
                d.qfrc_applied[:] = 0.0
            else:
                d.qfrc_applied[th] = 0.0 if push is None else push
                mujoco.mj_step(m, d, plant.n_sub)
        d.qfrc_applied[th] = 0.0
        x = a.X[k + 1]
        x[:m.nq] = d.qpos
        x[m.nq:] = d.qvel
        if a.Z is not None:
            a.Z[k + 1] = d.act[self.zi]
        self.k = k + 1
        # the cheap test first; the loops' own test names the failure
        if (np.isfinite(a.U[k]).all() and np.abs(x[plant.arm.theta_qpos]).max() <= plant.theta_bound
                and np.abs(x[m.nq:]).max() <= QVEL_BOUND):
            return None
        bad = divergence(a.X[k:k + 2], a.U[k:k + 1], 0, plant.arm.theta_qpos, m_nq=m.nq,
                         theta_bound=plant.theta_bound, dt=plant.dt, t0=t)   # period k, from t
        return None if bad is None else (bad[0], bad[1], 1)


class BatchAbort(Exception):
    """The batch cannot go on (the controller raised, returned a wrong shape or type, or the batch
    passed its deadline): which episode is to blame is unknown, so the caller runs the episodes that
    were still running again on their own."""


def run_batched(plants: Sequence[Plant], step_batch: Callable[[float, np.ndarray, np.ndarray], np.ndarray],
                times: np.ndarray, ref: np.ndarray, noise: np.ndarray, torque_noise: np.ndarray | None,
                pushes: np.ndarray | None, telemetry: np.ndarray | None, deadline_ns: int,
                finish: Callable[[int, PlantRun], None], nthread: int = 1) -> None:
    """Run B episodes of one structure together, from their plants' current states (each put at
    rest by :meth:`Plant.reset`), until each ends; ``finish(b, run)`` receives episode ``b``'s
    :class:`PlantRun` when it ends (it is final: the others go on).

    Parameters
    ----------
    plants : sequence of Plant, length B
        The episodes' plants (their models may differ in parameter values, not in structure).
    step_batch : callable ``(t, y, ref_k) -> tau``
        The controller's batched step: ``y`` (B, n_y), ``ref_k`` (B, 5, n) -> (B, n) N m.
    times : ndarray, shape (N,)
    ref : ndarray, shape (N, B, 5, n)
    noise : ndarray, shape (N, B, n_y)
    torque_noise, pushes : ndarray or None, shape (N, B, n)
    telemetry : ndarray or None, shape (B, n_tel)
        The controller's telemetry buffer, copied after every call.
    deadline_ns : int
        ``time.perf_counter_ns()`` value past which the batch stops (:class:`BatchAbort`).
    nthread : int
        Threads of the physics batch (1: this thread only).

    Raises
    ------
    BatchAbort
        Episodes already given to ``finish`` are final; the others are to be run again.
    """
    B = len(plants)
    p0 = plants[0]
    m0 = p0.model
    n, nq = p0.n, m0.nq
    N = len(times)
    n_sub = p0.n_sub
    # Initial states: each plant's whole integration state (warm start and actuator state included).
    rows = np.empty((B, mujoco.mj_stateSize(m0, _STATE)))
    hold = np.empty((B, n))
    for b, p in enumerate(plants):
        mujoco.mj_getState(p.model, p.data, rows[b], _STATE)
        hold[b] = p.hold_torque
    sim = mj_batch.Batch(m0, nsim=B, nthread=nthread)
    sim.set_models([p.model for p in plants])
    sim.state[:] = rows
    qpos, qvel, ctrl_in, act = sim.bind("qpos"), sim.bind("qvel"), sim.bind("ctrl"), sim.bind("act")
    link_frc = sim.bind("qfrc_applied")
    eff = DriveForces.of([p.arm for p in plants])
    apply = None if eff is None else eff.bind(qpos, qvel, link_frc)
    aidx = fast_index(p0.act_index)
    th = p0.arm.theta_dof
    zi = next((p.sensors.dahl_act for p in plants if p.sensors.dahl_act is not None), None)
    a = LoopArrays(p0, N, np.concatenate([qpos, qvel], axis=1), hold, None if telemetry is None else telemetry.shape[1],
                   batch=B, z0=None if zi is None else act[:, zi])
    Xf, X, Uf, U, T, TEL, ACT, Zf, Z = a.Xf, a.X, a.Uf, a.U, a.T, a.TEL, a.ACT, a.Zf, a.Z
    W, P, tel = torque_noise, pushes, telemetry
    # Each episode's sensors: C holds its plant's stiffness (tau_j), the quantization its encoders.
    iy, C, quant = stacked([p.sensors for p in plants])
    ro, lp = Readout.stack([p.sensors.readout or Readout(p.arm, p.sensors.layout, p.dt) for p in plants],
                           C.shape[1]), None
    shape = (B, n)
    live = np.ones(B, dtype=bool)
    n_live = B
    ids = None                       # the simulations stepped: all, or the live ones

    def end(b: int, status: str, message: str, k_end: int) -> None:
        finish(b, record(plants[b], status, message, k_end, times, Xf[:, b], Uf[:, b], noise[:, b],
                         None if W is None else W[:, b], None if ACT is None else ACT[:, b], T[:, b],
                         None if TEL is None else TEL[:, b], None if Zf is None else Zf[:, b]))

    warned: list[str | None] = [None] * B       # each episode's first MuJoCo warning
    printed = np.zeros(sim.warning.shape[:2], dtype=bool)
    clock = time.perf_counter_ns
    t_list = times.tolist()
    k0 = 0
    with LoopGuards() as caught:
        while k0 < N:
            k1 = min(k0 + BLOCK, N)
            for k in range(k0, k1):
                xk = X[k]
                xk[:, :nq] = qpos
                xk[:, nq:] = qvel
                xs = Xf[k]                           # the states the sensors read (late by dm)
                raw = xs[:, iy] if iy is not None else np.einsum("bij,bj->bi", C, xs)
                if ro is not None:
                    if Zf is not None:
                        Z[k] = act[:, zi]
                    raw = lp = ro.lowpass(lp, ro.correct(xs, raw, None if Zf is None else Zf[k]))
                y = raw + noise[k]
                if quant is not None:
                    y = quantize(y, quant)
                if ACT is not None:
                    ACT[k] = act[:, aidx]
                t0 = clock()
                if t0 > deadline_ns:
                    raise BatchAbort
                try:
                    u = step_batch(t_list[k], y, ref[k])
                    ok = u.shape == shape and u.dtype.kind == "f"   # else each alone says why
                except BaseException as exc:  # noqa: BLE001  (which row failed is unknown)
                    reraise_interrupt(exc)
                    raise BatchAbort from None
                T[k] = (clock() - t0) // n_live    # the call's time, shared among the episodes it serves
                if not ok:
                    raise BatchAbort
                U[k] = u
                if TEL is not None:
                    TEL[k] = tel
                ctrl_in[:] = Uf[k] if W is None else Uf[k] + W[k]
                if P is not None:
                    link_frc[:, th] = P[k]
                seen = len(caught.messages)
                if eff is None:
                    sim.step(ids, n_sub)
                else:                 # the drive forces, from each physics step's start state
                    for _ in range(n_sub):
                        apply()
                        sim.step(ids, 1)
                if len(caught.messages) > seen:
                    _attribute(sim, caught.messages[seen:], printed, warned)
            stepcount.add((k1 - k0) * n_live)    # progress displays, once per block
            X[k1] = np.concatenate([qpos, qvel], axis=1)
            for b in np.flatnonzero(live):
                bad = plants[b].check_block(X[:, b], U[:, b], k0, k1, times)
                if bad is not None:
                    st, msg, kb = bad
                    if st == "diverged" and warned[b] is not None:
                        msg += mujoco_note(warned[b])
                    live[b] = False
                    n_live -= 1
                    end(b, st, msg, kb)
            if not live.all():
                if not live.any():
                    break
                ids = np.flatnonzero(live)
            k0 = k1
    for b in np.flatnonzero(live):
        end(b, "ok", "", N)


def _attribute(sim, messages: list[str], printed: np.ndarray, warned: list) -> None:
    """Give each simulation the MuJoCo warnings printed during the last step: MuJoCo prints the first
    occurrence of each warning type in a simulation (``printed`` (B, n_types) tracks those), and a
    one-thread batch steps its simulations in order."""
    now = sim.warning[:, :, 1] > 0
    fresh = now & ~printed
    printed |= now
    i = 0
    for b in np.flatnonzero(fresh.any(axis=1)):
        if warned[b] is None and i < len(messages):
            warned[b] = messages[i]
        i += int(fresh[b].sum())
