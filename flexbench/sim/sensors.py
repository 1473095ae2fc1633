"""The sensors of an episode: which state entries (or spring torques) are measured, with what noise,
through which encoders.

``y = Q(L(C x + r(x)) + v)`` for the stacked state ``x = [qpos, qvel]``: ``C`` from the measured
channels (:func:`measurement_matrix`), ``v`` Gaussian noise of the channels' standard deviations,
``Q`` the encoders' quantization (:func:`flexbench.measurement.quantize`). The delay is the loop's
(:mod:`flexbench.sim.loop`). A real joint's sensors (:class:`Readout`, truth only, off by default):

* ``r``: the joint-torque channels read the torque the drive transmits to the link where the spring
  is nonlinear or hysteretic: ``tau_j`` the static curve (:func:`flexbench.drive.spring_torque`:
  dead band, piecewise-linear, cubic) plus the Dahl element's torque, ``tau_j_dot`` its time
  derivative (:class:`Readout`), instead of ``k (phi - theta)`` and ``k (phi' - theta')``; the motor
  encoder (channel ``phi``) reads ``phi + e sin(phi)``, its eccentricity ``encoder_eccentricity`` e
  (rad), once per revolution;
* ``L``: the joint-torque sensor's bandwidth ``torque_sensor_bandwidth`` f_c (Hz), a first-order
  low-pass of the ``tau_j`` and ``tau_j_dot`` channels sampled at the control period dt:
  ``F_k = a F_{k-1} + (1 - a) s_k``, ``a = exp(-2 pi f_c dt)``, ``F_{-1} = s_0`` (at rest before the
  start). The noise is the electronics' after it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..arm import ArmModel, fast_index
from ..drive import CURVE_KEYS, curve_params, hysteresis_act, spring_slope, spring_torque
from ..measurement import MeasurementSpec, quantize

__all__ = ["Sensors", "Readout", "measurement_matrix", "stacked"]


class Readout:
    """The nonlinear and dynamic part of a joint's sensors, over a leading batch axis or none: the
    parameters are (n,) arrays for one episode, (B, n) for B episodes stacked (:meth:`stack`).

    The joint-torque sensor reads the torque the drive transmits to the link, on the joints whose
    spring is nonlinear or hysteretic (``on``):

    * ``tau_j = tau_s(delta) + F``: the static curve :func:`~flexbench.drive.spring_torque` (dead band,
      piecewise-linear, cubic) of ``delta = phi - theta`` plus the Dahl element's torque
      ``F = sigma0 z`` (N m), z its state in MuJoCo's ``act`` (rad; not in ``[qpos, qvel]``: the loops
      record it beside the state, ``Z``);
    * ``tau_j_dot = tau_s'(delta) delta' + sigma0 (delta' - |delta'| F / F_h)`` (N m/s): the slope
      :func:`~flexbench.drive.spring_slope` times the deflection's rate, plus the Dahl model's
      ``F' = sigma0 z'``.

    The other joints keep the linear reading ``C x`` (a three-mass joint's torsion bar among them).

    Attributes
    ----------
    tau_rows, rate_rows, phi_rows : ndarray of int or None
        The entries of ``y`` of the ``tau_j`` / ``tau_j_dot`` / ``phi`` channels (None when not
        measured or not changed).
    dahl_act : ndarray of int or None, shape (n,)
        Where each joint's Dahl state z is in ``act`` (0 for a joint without one), None when no joint
        has one: the entries a loop records as ``Z`` for :meth:`correct`.
    a : ndarray or None, shape ([B,] n_y)
        The low-pass coefficient per entry (0: unfiltered), or None when nothing is filtered.
    """

    def __init__(self, arm: ArmModel, layout, dt: float) -> None:
        n = arm.n
        ov = arm.overrides
        value = lambda key: np.broadcast_to(np.asarray(  # noqa: E731
            0.0 if ov is None or getattr(ov, key) is None else getattr(ov, key), dtype=float), (n,)).copy()
        nq = arm.model.nq
        self.ph, self.th = arm.phi_qpos, arm.theta_qpos
        self.ph_v, self.th_v = nq + arm.phi_dof, nq + arm.theta_dof        # the rates' columns in x
        self.k1 = arm.stiffness
        params = curve_params(ov, n)
        self.params = params if params is not None else {key: np.zeros(n) for key in CURVE_KEYS}
        adr = hysteresis_act(arm.model, n)
        dahl = adr >= 0
        self.sigma0 = np.where(dahl, value("hysteresis_stiffness"), 0.0)
        self.f_h = np.where(dahl, value("hysteresis_torque"), 1.0)          # 1 where none: no 0/0
        self.dahl_act = np.where(dahl, adr, 0) if dahl.any() else None
        on = dahl | np.any([v != 0 for v in self.params.values()], axis=0)
        self.on = on
        rows = lambda c: (np.arange(layout.slice(c).start, layout.slice(c).stop)  # noqa: E731
                          if layout.has(c) and on.any() else None)
        self.tau_rows, self.rate_rows = rows("tau_j"), rows("tau_j_dot")
        ecc = value("encoder_eccentricity")
        self.phi_rows = (np.arange(layout.slice("phi").start, layout.slice("phi").stop)
                         if layout.has("phi") and ecc.any() else None)
        self.ecc = ecc
        bw = value("torque_sensor_bandwidth")
        a = np.zeros(layout.size)
        for c in ("tau_j", "tau_j_dot"):
            if layout.has(c):
                a[layout.slice(c)] = np.where(bw > 0, np.exp(-2.0 * np.pi * bw * dt), 0.0)
        self.a = a if a.any() else None

    @property
    def active(self) -> bool:
        return (self.tau_rows is not None or self.rate_rows is not None or self.phi_rows is not None
                or self.a is not None)

    @property
    def reads_dahl(self) -> bool:
        """Whether a reading needs the Dahl states ``Z`` (a torque channel on a joint with one)."""
        return self.dahl_act is not None and (self.tau_rows is not None or self.rate_rows is not None)

    @classmethod
    def stack(cls, readouts: Sequence["Readout"], n_y: int) -> "Readout | None":
        """The readouts of B episodes of one structure as one (B, ...) readout, None when none acts.
        An episode without an effect gets exactly its own reading (masks, a = 0)."""
        if not any(r.active for r in readouts):
            return None
        r0 = readouts[0]
        out = cls.__new__(cls)
        out.ph, out.th, out.ph_v, out.th_v = r0.ph, r0.th, r0.ph_v, r0.th_v
        for key in ("k1", "sigma0", "f_h", "ecc"):
            setattr(out, key, np.stack([getattr(r, key) for r in readouts]))
        out.params = {key: np.stack([r.params[key] for r in readouts]) for key in CURVE_KEYS}
        # an episode whose readout leaves a channel alone keeps its linear reading there
        for rows in ("tau_rows", "rate_rows", "phi_rows", "dahl_act"):
            given = [getattr(r, rows) for r in readouts if getattr(r, rows) is not None]
            setattr(out, rows, given[0] if given else None)
        out.on = np.stack([r.on for r in readouts])
        out.a = None if all(r.a is None for r in readouts) else np.stack(
            [np.zeros(n_y) if r.a is None else r.a for r in readouts])
        return out

    def correct(self, X: np.ndarray, y: np.ndarray, Z: np.ndarray | None = None) -> np.ndarray:
        """``y`` (..., n_y) read from the states ``X`` (..., nq + nv) with the nonlinear readings in
        place of the linear ones (a new array); ``Z`` (..., n) the Dahl states at the same instants
        (``act[dahl_act]``), needed when :attr:`reads_dahl`."""
        y = np.array(y, dtype=float)
        if self.tau_rows is not None or self.rate_rows is not None:
            delta = X[..., self.ph] - X[..., self.th]
            F = None
            if self.reads_dahl:
                if Z is None:
                    raise ValueError("the torque sensor reads the Dahl elements' states: pass Z")
                F = self.sigma0 * Z
            if self.tau_rows is not None:
                tau = spring_torque(delta, self.k1, self.params)
                if F is not None:
                    tau = tau + F
                y[..., self.tau_rows] = np.where(self.on, tau, y[..., self.tau_rows])
            if self.rate_rows is not None:
                v = X[..., self.ph_v] - X[..., self.th_v]
                rate = spring_slope(delta, self.k1, self.params) * v
                if F is not None:
                    rate = rate + self.sigma0 * (v - np.abs(v) * F / self.f_h)
                y[..., self.rate_rows] = np.where(self.on, rate, y[..., self.rate_rows])
        if self.phi_rows is not None:
            y[..., self.phi_rows] += self.ecc * np.sin(X[..., self.ph])
        return y

    def lowpass(self, prev: np.ndarray | None, s: np.ndarray) -> np.ndarray:
        """One step of the torque sensor's low-pass from the previous output ``prev`` (None at the
        start: the sensor at rest on ``s``) and the new reading ``s``."""
        if self.a is None:
            return s
        if prev is None:
            prev = s
        return self.a * prev + (1.0 - self.a) * s

    def sequence(self, X: np.ndarray, y: np.ndarray, Z: np.ndarray | None = None) -> np.ndarray:
        """The readings of consecutive states ``X`` (m, nq + nv) (and Dahl states ``Z`` (m, n)) from
        their linear ones ``y`` (m, n_y): the corrections, then the low-pass row by row (the same
        arithmetic as the loops' steps)."""
        y = self.correct(X, y, Z)
        if self.a is not None:
            prev = None
            for k in range(len(y)):
                y[k] = prev = self.lowpass(prev, y[k])
        return y


class Sensors:
    """The measurement of one arm.

    Attributes
    ----------
    C : ndarray, shape (n_y, nq + nv)
        ``y = C x`` without noise and quantization.
    index : ndarray of int or None, shape (n_y,)
        When every channel is one state entry (no joint-torque channel): ``y = x[index]``, several
        times cheaper than the product.
    quant : ndarray or None, shape (n_y,)
        The encoders' step per channel (rad; 0: not quantized), or None when nothing is quantized.
    std : ndarray, shape (n_y,)
        The noise's standard deviation per channel.
    layout : MeasurementLayout
    """

    def __init__(self, arm: ArmModel, measurement: MeasurementSpec, dt: float = 1e-3) -> None:
        self.layout = measurement.layout(arm.n)
        self.C = C = measurement_matrix(arm, measurement.channels)
        readout = Readout(arm, self.layout, dt)
        #: The real joint's readings (:class:`Readout`), or None when the sensors are linear and ideal.
        self.readout = readout if readout.active else None
        select = np.all((C == 0) | (C == 1), axis=1) & (np.count_nonzero(C, axis=1) == 1)
        self.index = np.argmax(C, axis=1) if select.all() and self.readout is None else None
        self.quant = measurement.quantization(arm.n)
        self.std = self.layout.std_vector

    @property
    def size(self) -> int:
        """n_y, the measurement's length."""
        return self.std.size

    def draw_noise(self, rng: np.random.Generator, n_steps: int) -> np.ndarray:
        """Measurement noise for ``n_steps`` control instants, shape (n_steps, n_y)."""
        return rng.standard_normal((n_steps, self.std.size)) * self.std

    @property
    def dahl_act(self) -> np.ndarray | None:
        """The ``act`` entries the readings need beside ``[qpos, qvel]`` (the Dahl states, (n,)), or
        None: a loop records ``Z = act[dahl_act]`` at each instant for :meth:`sense`."""
        ro = self.readout
        return ro.dahl_act if ro is not None and ro.reads_dahl else None

    def sense(self, X: np.ndarray, noise: np.ndarray, Z: np.ndarray | None = None) -> np.ndarray:
        """What the sensors read from the states ``X`` (rows ``[qpos, qvel]``, shape (m, nq + nv)) with
        the noise ``noise`` (m, n_y): ``Q(C x + v)``, the delay not included, shape (m, n_y); ``Z``
        (m, n) the Dahl states at the same instants when :attr:`dahl_act` is not None."""
        y = X @ self.C.T
        if self.readout is not None:
            y = self.readout.sequence(X, y, Z)
        return self.finish(y, noise)

    def finish(self, y: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """``Q(y + v)``: the noise and the encoders' quantization on a reading ``y``."""
        y = y + noise
        return y if self.quant is None else quantize(y, self.quant)

    def row_reader(self) -> tuple[slice | None, Callable[[np.ndarray], np.ndarray] | None]:
        """How a loop reads one state row, fastest first: ``(sl, None)`` when the sensed entries are the
        slice ``sl`` of the state (the loop iterates over a strided view, no indexing per step), else
        ``(None, read)`` with ``read(x) -> C x`` (noise, the readout's corrections and low-pass, and
        the quantization not included)."""
        iy = None if self.index is None else fast_index(self.index)
        if isinstance(iy, slice):
            return iy, None
        C = self.C
        return None, ((lambda xs: C @ xs) if iy is None else (lambda xs: xs[iy]))  # noqa: E731


def stacked(sensors: Sequence[Sensors]) -> tuple[slice | np.ndarray | None, np.ndarray, np.ndarray | None]:
    """The sensors of B episodes of one structure, for a batched loop: the shared index of the sensed
    entries (a slice or an index array; None when a channel is a product or an episode has a
    :class:`Readout`), ``C`` (B, n_y, nq + nv) and the quantization steps (B, n_y) (0 for an episode
    without encoders), or None when none quantizes."""
    s0 = sensors[0]
    iy = None if s0.index is None or any(s.readout is not None for s in sensors) else fast_index(s0.index)
    C = np.stack([s.C for s in sensors])
    quants = [s.quant for s in sensors]
    quant = None if all(q is None for q in quants) else np.stack(
        [np.zeros(C.shape[1]) if q is None else q for q in quants])
    return iy, C, quant


def measurement_matrix(arm: ArmModel, channels: tuple[str, ...]) -> np.ndarray:
    """C of ``y = C [qpos; qvel]`` for the measured ``channels``, shape (n_y, nq + nv).

    The joint-torque channels read the spring: ``tau_j = K (phi - theta)`` (N m) and
    ``tau_j_dot = K (phi' - theta')`` (N m/s), with the arm's stiffness K; on a three-mass joint the
    torsion bar, where the sensor sits: ``k_b (gamma - theta)``, gamma the gear's angle.
    """
    m, n = arm.model, arm.n
    nq = m.nq
    K, bar_q, bar_v = arm.stiffness, arm.phi_qpos, arm.phi_dof
    if arm.gear_qpos is not None:              # three-mass joints: the sensor on the torsion bar
        gear = arm.gear_qpos >= 0
        K = np.where(gear, arm.torsion_stiffness, K)
        bar_q, bar_v = np.where(gear, arm.gear_qpos, bar_q), np.where(gear, arm.gear_dof, bar_v)
    C = np.zeros((len(channels) * n, nq + m.nv))
    for r, c in enumerate(channels):
        rows = r * n + np.arange(n)
        if c == "theta":
            C[rows, arm.theta_qpos] = 1.0
        elif c == "phi":
            C[rows, arm.phi_qpos] = 1.0
        elif c == "theta_dot":
            C[rows, nq + arm.theta_dof] = 1.0
        elif c == "phi_dot":
            C[rows, nq + arm.phi_dof] = 1.0
        elif c == "tau_j":
            C[rows, bar_q] = K
            C[rows, arm.theta_qpos] = -K
        elif c == "tau_j_dot":
            C[rows, nq + bar_v] = K
            C[rows, nq + arm.theta_dof] = -K
        else:  # MeasurementSpec validates the names
            raise ValueError(f"unknown channel {c!r}")
    return C
