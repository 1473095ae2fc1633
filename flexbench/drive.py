"""The drive train of an elastic joint: the effects MuJoCo models itself, as MjSpec edits, and the
presets of real actuators (``flexbench/suites/drives/presets.toml``).

Every key is per joint (a number for all joints or one value per joint), off when unset, and truth
only (:data:`flexbench.arm.TRUTH_ONLY`). Joint ``i``'s spring deflection is ``delta = phi - theta``
(rad), its linear stiffness ``k1 = 1/eps`` (N m/rad). Integrated by MuJoCo inside the physics step
(and so batched in C):

* ``backlash`` b (rad, the dead band's full width): the spring tendon's ``springlength`` becomes
  the pair ``(-b/2, b/2)``, so no torque passes for ``|delta| <= b/2``;
* ``stiffness_k2``, ``stiffness_t1``, ``stiffness_k3``, ``stiffness_t2`` (N m/rad, N m): the
  harmonic-drive catalogues' piecewise-linear stiffness, ``k1`` up to the torque ``t1``, ``k2`` up
  to ``t2``, ``k3`` beyond, as parallel tendons ``spring{i}_k2`` / ``spring{i}_k3`` of stiffness
  ``k2 - k1`` / ``k3 - k2`` with dead bands at the deflections of ``t1`` / ``t2``;
* ``stiffness_cubic`` c (N m/rad^3): the spring tendon's polynomial stiffness ``[k1, 0, c]``, so it
  transmits ``c x^3`` more, x the deflection beyond the dead band;
* ``rotor_damping_neg`` / ``link_damping_neg`` (N m s/rad) and ``rotor_friction_neg`` /
  ``link_friction_neg`` (N m): the viscous and Coulomb levels for negative velocity (the hinge's
  ``damping`` / ``frictionloss`` the positive ones), one-sided passive dcmotors (their back-EMF
  damping clamped by a one-sided ``forcerange``);
* ``hysteresis_torque`` F_h (N m) with ``hysteresis_stiffness`` sigma0 (N m/rad): the Dahl model in
  the transmitted torque, a passive dcmotor with LuGre ``[sigma0, 0, F_h, F_h]`` on the spring tendon;
* ``gear_inertia`` J_g (kg m^2) with ``torsion_stiffness`` k_b (N m/rad): two compliances in series
  (the three-mass model), a gear hinge between the gearbox ``gearbox{i}`` and the torsion bar
  ``spring{i}``, ``1/k_g + 1/k_b = eps``;
* ``breakaway_torque`` F_s (N m) with ``stribeck_velocity`` v_s (rad/s) and ``rotor_friction`` the
  Coulomb level F_c: the rotor's friction becomes MuJoCo's LuGre model (a passive ``dcmotor``
  ``friction{i}`` on ``rotor{i}``), steady-state ``F_c + (F_s - F_c) exp(-(v/v_s)^2)``, bristle
  stiffness ``sigma0 = F_s / PRESLIDING`` and critical bristle damping ``2 sqrt(sigma0 J_m)``;
* ``link_breakaway_torque`` (N m) with ``link_stribeck_velocity`` (rad/s) and ``link_friction``
  the Coulomb level: the same LuGre model on the link hinge (a passive ``dcmotor``
  ``link_friction{i}``), the bristles' damping critical for the link hinge's inertia at qpos0;
* ``cogging_torque`` A (N m) with ``cogging_periods`` P (per revolution of phi): ``A sin(P phi)``
  on the rotor, the same passive ``dcmotor``'s cogging;
* ``motor_constant`` K (N m/A, the output side: ``n k_t``), ``motor_resistance`` R (ohm),
  ``motor_inductance`` L (H), ``supply_voltage`` V (V), ``current_limit`` I_max (A): the motor
  becomes MuJoCo's ``dcmotor`` behind an ideal current loop (input ``ff``): the drive voltage
  ``v = R tau_cmd / K + K phi'``, clamped to ``+-V``, drives ``L di/dt = v - R i - K phi'``, the
  torque is ``K i`` clamped to ``K I_max``; at the voltage limit the speed is the back-EMF's, V/K.

The effects MuJoCo has no model for are forces of the loop (:mod:`flexbench.sim.effects`).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping

import mujoco
import numpy as np

from ._data import data_dir
from .errors import ModelError

__all__ = ["SPEC_KEYS", "LOOP_KEYS", "SENSOR_KEYS", "DRIVE_KEYS", "CURVE_KEYS", "curve_params", "SIGNED_KEYS", "PRESLIDING", "COULOMB_VELOCITY", "apply_drive", "presets",
           "preset", "spring_torque", "spring_slope", "spring_deflection", "hysteresis_act"]

#: Keys of the effects MuJoCo integrates (applied to the MjSpec here).
SPEC_KEYS = ("backlash", "stiffness_k2", "stiffness_t1", "stiffness_k3", "stiffness_t2", "stiffness_cubic",
             "rotor_damping_neg", "link_damping_neg", "rotor_friction_neg", "link_friction_neg",
             "hysteresis_torque", "hysteresis_stiffness", "gear_inertia", "torsion_stiffness", "breakaway_torque",
             "stribeck_velocity", "link_breakaway_torque", "link_stribeck_velocity", "cogging_torque", "cogging_periods", "motor_constant", "motor_resistance",
             "motor_inductance", "supply_voltage", "current_limit")
#: Keys of the joint's sensors (:mod:`flexbench.sim.sensors`): the joint-torque sensor's bandwidth
#: (Hz, a first-order low-pass; 0 = ideal) and the motor encoder's eccentricity (rad, the amplitude of
#: its once-per-revolution error ``e sin(phi)``).
SENSOR_KEYS = ("torque_sensor_bandwidth", "encoder_eccentricity")
#: Keys of the effects the loop computes (:mod:`flexbench.sim.effects`).
LOOP_KEYS = ("sigmoid_phi1", "sigmoid_phi2", "sigmoid_phi3", "ripple_amplitude", "ripple_periods")
DRIVE_KEYS = SPEC_KEYS + LOOP_KEYS + SENSOR_KEYS
#: Keys that may be negative (the sigmoid's velocity offset, rad/s).
SIGNED_KEYS = frozenset({"sigmoid_phi3"})
#: The LuGre bristles' deflection at break-away (rad): sigma0 = F_s / PRESLIDING.
PRESLIDING = 1e-4
#: The speed (rad/s) at which the asymmetric part of the Coulomb friction reaches its level (the
#: Compliant Joint Toolbox smooths Coulomb friction as tanh(500 w): 76 % at this speed).
COULOMB_VELOCITY = 2e-3

_ELECTRICAL = ("motor_constant", "motor_resistance", "motor_inductance", "supply_voltage")
_GROUPS = (("stiffness_k2", "stiffness_t1"), ("stiffness_k3", "stiffness_t2"),
           ("breakaway_torque", "stribeck_velocity"), ("link_breakaway_torque", "link_stribeck_velocity"),
           ("cogging_torque", "cogging_periods"), ("hysteresis_torque", "hysteresis_stiffness"),
           ("gear_inertia", "torsion_stiffness"),
           ("sigmoid_phi1", "sigmoid_phi2"), ("ripple_amplitude", "ripple_periods"), _ELECTRICAL)


def _on(values: Mapping[str, list[float] | None], key: str, i: int) -> float:
    v = values.get(key)
    return 0.0 if v is None else float(v[i])


def check_groups(values: Mapping[str, list[float] | None], n: int, where: str) -> None:
    """The keys that only mean something together are set together, per joint (raises ModelError)."""
    for group in _GROUPS:
        for i in range(n):
            given = [k for k in group if values.get(k) is not None and values[k][i] != 0]
            if given and len(given) < len(group):
                missing = [k for k in group if k not in given]
                raise ModelError(f"{where}: joint {i + 1}: {given[0]} needs {', '.join(missing)} (> 0) as well")
    for i in range(n):
        if values.get("current_limit") is not None and values["current_limit"][i] > 0 \
                and _on(values, "motor_constant", i) == 0:
            raise ModelError(f"{where}: joint {i + 1}: current_limit needs the motor's electrical keys "
                             f"{', '.join(_ELECTRICAL)}")


def apply_drive(spec: mujoco.MjSpec, values: Mapping[str, list[float] | None], n: int, where: str) -> None:
    """Edit ``spec`` (after the other overrides) for the MuJoCo-side effects of :data:`SPEC_KEYS`;
    ``values[key]`` is None or one value per joint."""
    check_groups(values, n, where)
    for i in range(n):
        j = i + 1
        spring = spec.tendon(f"spring{j}")
        k1 = float(spring.stiffness[0])
        half = 0.5 * _on(values, "backlash", i)
        if half > 0:
            spring.springlength = [-half, half]
        k2, t1 = _on(values, "stiffness_k2", i), _on(values, "stiffness_t1", i)
        k3, t2 = _on(values, "stiffness_k3", i), _on(values, "stiffness_t2", i)
        if k3 and not k2:
            raise ModelError(f"{where}: joint {j}: stiffness_k3 needs stiffness_k2 and stiffness_t1")
        if k2:
            if k2 < k1 or (k3 and (k3 < k2 or t2 <= t1)):
                raise ModelError(f"{where}: joint {j}: piecewise stiffness needs k1 = 1/eps = {k1:g} <= stiffness_k2 = "
                                 f"{k2:g} <= stiffness_k3 = {k3 or k2:g} N m/rad and stiffness_t1 < stiffness_t2 "
                                 "(a stiffening drive)")
            d1 = half + t1 / k1
            _parallel(spec, f"spring{j}_k2", j, k2 - k1, d1)
            if k3:
                _parallel(spec, f"spring{j}_k3", j, k3 - k2, d1 + (t2 - t1) / k2)
        spring.stiffness[2] = _on(values, "stiffness_cubic", i)     # MuJoCo's k1 x + k2 x^2 + k3 x^3
        for side in ("rotor", "link"):
            if _on(values, f"{side}_damping_neg", i):
                _one_sided_damping(spec, side, j, _on(values, f"{side}_damping_neg", i))
            if values.get(f"{side}_friction_neg") is not None:
                _one_sided_coulomb(spec, side, j, _on(values, f"{side}_friction_neg", i))
        if _on(values, "hysteresis_torque", i):
            if half > 0:
                raise ModelError(f"{where}: joint {j}: hysteresis_torque with backlash: the Dahl element acts on the "
                                 "whole deflection, so torque would pass inside the dead band; give one of them")
            fh, sigma = _on(values, "hysteresis_torque", i), _on(values, "hysteresis_stiffness", i)
            _passive_dcmotor(spec, f"hysteresis{j}", f"spring{j}", mujoco.mjtTrn.mjTRN_TENDON,
                             lugre=[sigma, 0.0, fh, fh, 1.0])
        if _on(values, "gear_inertia", i):
            shaped = [k for k in _SPRING_SHAPE if _on(values, k, i)]
            if shaped:
                raise ModelError(f"{where}: joint {j}: gear_inertia (two compliances in series) with {shaped[0]}: the "
                                 f"spring's shape ({', '.join(_SPRING_SHAPE)}) is for one spring")
            _series(spec, j, _on(values, "gear_inertia", i), _on(values, "torsion_stiffness", i), where)
        fs, vs = _on(values, "breakaway_torque", i), _on(values, "stribeck_velocity", i)
        amp, poles = _on(values, "cogging_torque", i), _on(values, "cogging_periods", i)
        if fs or amp:
            _passive(spec, "rotor", j, fs, vs, amp, poles, where)
        fs_l, vs_l = _on(values, "link_breakaway_torque", i), _on(values, "link_stribeck_velocity", i)
        if fs_l:
            _passive(spec, "link", j, fs_l, vs_l, 0.0, 0.0, where)
        if _on(values, "motor_constant", i):
            _electrical(spec, j, values, i, where)


#: The keys that shape the one spring phi - theta (not with two compliances in series).
_SPRING_SHAPE = ("backlash", "stiffness_k2", "stiffness_k3", "stiffness_cubic", "hysteresis_torque", "ripple_amplitude")


def _series(spec: mujoco.MjSpec, j: int, jg: float, kb: float, where: str) -> None:
    """The three-mass model of joint ``j``: rotor -- gearbox k_g -- gear (inertia ``jg`` kg m^2, hinge
    ``gear{j}`` on the rotor's axis) -- torsion bar ``kb`` (N m/rad) -- link. The total compliance
    stays ``eps = 1/k_g + 1/k_b`` (so ``k_g = 1/(eps - 1/k_b)``, the static stiffness a one-spring
    model sees); ``spring{j}`` becomes the torsion bar (gear - link, what a joint-torque sensor on
    it reads) and ``gearbox{j}`` the gearbox spring (rotor - gear)."""
    spring = spec.tendon(f"spring{j}")
    eps = 1.0 / float(spring.stiffness[0])
    if not kb * eps > 1.0:
        raise ModelError(f"{where}: joint {j}: torsion_stiffness = {kb:g} N m/rad must exceed 1/eps = {1 / eps:g} "
                         "(eps = 1/k_gearbox + 1/k_torsion is the joint's whole compliance)")
    kg = 1.0 / (eps - 1.0 / kb)
    h, fastest = float(spec.option.timestep), math.sqrt((kg + kb) / jg)      # the gear between its springs
    if fastest * h > 2.5:
        raise ModelError(f"{where}: joint {j}: the gear's mode sqrt((k_g + k_b) / J_g) = {fastest:.4g} rad/s is too "
                         f"fast for the timestep {h:g} s (needs < {2.5 / h:.4g}); raise gear_inertia or lower "
                         "torsion_stiffness")
    rotor, rj = spec.body(f"rotor{j}"), spec.joint(f"rotor{j}")
    parent = rotor.parent
    gear = parent.add_body(name=f"gear{j}", pos=np.asarray(rotor.pos), quat=np.asarray(rotor.quat), mass=1e-6,
                           ipos=[0, 0, 0], inertia=[jg, jg, jg], explicitinertial=True)
    gear.add_joint(name=f"gear{j}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=np.asarray(rj.axis),
                   pos=np.asarray(rj.pos))
    spec.delete(spring)
    bar = spec.add_tendon(name=f"spring{j}", stiffness=[kb, 0, 0], springlength=[0, 0])
    bar.wrap_joint(f"gear{j}", 1.0)
    bar.wrap_joint(f"link{j}", -1.0)
    box = spec.add_tendon(name=f"gearbox{j}", stiffness=[kg, 0, 0], springlength=[0, 0])
    box.wrap_joint(f"rotor{j}", 1.0)
    box.wrap_joint(f"gear{j}", -1.0)


def hysteresis_act(model: mujoco.MjModel, n: int) -> np.ndarray:
    """Where each joint's Dahl element (``hysteresis{i}``) keeps its state z (rad) in ``act``, -1 for a
    joint without one, shape (n,); the torque it transmits to the link is ``sigma0 z`` (N m)."""
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"hysteresis{i + 1}") for i in range(n)]
    return np.array([model.actuator_actadr[a] if a >= 0 else -1 for a in ids], dtype=int)


def _parallel(spec: mujoco.MjSpec, name: str, j: int, k: float, band: float) -> None:
    tendon = spec.add_tendon(name=name, stiffness=[k, 0, 0], springlength=[-band, band])
    tendon.wrap_joint(f"rotor{j}", 1.0)
    tendon.wrap_joint(f"link{j}", -1.0)


def _passive(spec: mujoco.MjSpec, side: str, j: int, fs: float, vs: float, amp: float, poles: float,
             where: str) -> None:
    """LuGre friction (and, on the rotor, cogging) on the hinge ``{side}{j}``: a passive dcmotor (no
    control input, no electrical branch) named ``friction{j}`` (rotor) or ``link_friction{j}``."""
    joint = spec.joint(f"{side}{j}")
    lugre = [0.0] * 5
    if fs:
        fc = float(joint.frictionloss)
        prefix = "" if side == "rotor" else "link_"
        if not 0 < fc <= fs:
            raise ModelError(f"{where}: joint {j}: {prefix}breakaway_torque = {fs:g} N m needs {side}_friction (the "
                             f"Coulomb level) with 0 < {side}_friction <= {prefix}breakaway_torque (got {fc:g})")
        sigma0 = fs / PRESLIDING
        lugre = [sigma0, 2.0 * math.sqrt(sigma0 * _hinge_inertia(spec, side, j)), fc, fs, vs]
        joint.frictionloss = 0.0          # the LuGre model carries the Coulomb level
    if amp and (poles != round(poles) or poles < 1):
        raise ModelError(f"{where}: joint {j}: cogging_periods = {poles!r}: must be a whole number >= 1")
    name = f"friction{j}" if side == "rotor" else f"link_friction{j}"
    _passive_dcmotor(spec, name, f"{side}{j}", mujoco.mjtTrn.mjTRN_JOINT, lugre=lugre, cogging=[amp, poles, 0.0])


def _passive_dcmotor(spec: mujoco.MjSpec, name: str, target: str, trn: int, *, motorconst=(0.0, 0.0),
                     lugre=None, cogging=None, forcerange=None) -> None:
    """A dcmotor without input (no ctrl entry) on ``target``: its back-EMF damping ``-K_t K_e w / R``
    (R = 1), LuGre friction and cogging, optionally clamped one-sided by ``forcerange`` (N m)."""
    act = spec.add_actuator(name=name, target=target, trntype=trn)
    act.set_to_dcmotor(motorconst=list(motorconst), resistance=1.0, lugre=lugre or [0.0] * 5,
                       cogging=cogging or [0.0] * 3, ctrlspec=int(mujoco.mjtCtrlInput.mjINPUT_NONE))
    if forcerange is not None:
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = list(forcerange)


def _one_sided_damping(spec: mujoco.MjSpec, side: str, j: int, b_neg: float) -> None:
    """Viscous friction ``b_neg`` (N m s/rad) for negative velocities of the hinge ``{side}{j}``, its
    ``damping`` B for positive ones: the hinge keeps ``min(B, b_neg)`` and a passive dcmotor (no
    input: torque ``-K_t K_e w / R``) adds ``|b_neg - B|`` on the other side, one-sided by its
    ``forcerange`` (``[0, inf)`` acts only while w < 0, ``(-inf, 0]`` only while w > 0)."""
    joint = spec.joint(f"{side}{j}")
    b = float(joint.damping[0])
    if b_neg == b:
        return
    _passive_dcmotor(spec, f"{side}_damping_neg{j}", f"{side}{j}", mujoco.mjtTrn.mjTRN_JOINT,
                     motorconst=(abs(b_neg - b), 1.0), forcerange=_ONE_SIDED[b_neg > b])
    if b_neg < b:
        joint.damping[0] = b_neg


def _one_sided_coulomb(spec: mujoco.MjSpec, side: str, j: int, f_neg: float) -> None:
    """Coulomb friction ``f_neg`` (N m) for negative velocities of the hinge ``{side}{j}``, its
    ``{side}_friction`` F for positive ones: the hinge keeps ``min(F, f_neg)`` (``frictionloss``, or
    the Coulomb level of its LuGre model) and a passive dcmotor adds ``|f_neg - F|`` on the other
    side: a steep viscous torque ``-c w`` saturated at that level by a one-sided ``forcerange``
    (MuJoCo's LuGre torque is not clamped by it), so the extra part slides, it does not stick.
    ``c = min(|f_neg - F| / COULOMB_VELOCITY, J / (2 h))``: full at ``COULOMB_VELOCITY`` where RK4
    at the timestep h allows it."""
    joint = spec.joint(f"{side}{j}")
    f = float(joint.frictionloss)
    if f_neg == f:
        return
    extra = abs(f_neg - f)
    c = min(extra / COULOMB_VELOCITY, 0.5 * _hinge_inertia(spec, side, j) / float(spec.option.timestep))
    lo, hi = _ONE_SIDED[f_neg > f]
    _passive_dcmotor(spec, f"{side}_friction_neg{j}", f"{side}{j}", mujoco.mjtTrn.mjTRN_JOINT, motorconst=(c, 1.0),
                     forcerange=(max(lo, -extra), min(hi, extra)))
    if f_neg < f:
        joint.frictionloss = f_neg


#: forcerange of a one-sided passive element: acting only while w < 0 (True), or only while w > 0.
_ONE_SIDED = {True: (0.0, math.inf), False: (-math.inf, 0.0)}


def _hinge_inertia(spec: mujoco.MjSpec, side: str, j: int) -> float:
    """The inertia (kg m^2) the LuGre bristles' damping is critical for: the rotor's own moment about
    its axis (with the armature), or the link hinge's diagonal of the mass matrix at qpos0 (the
    links beyond it included), from a compile of the spec as it stands."""
    joint = spec.joint(f"{side}{j}")
    if side == "rotor":
        body = spec.body(f"rotor{j}")
        k = int(np.argmax(np.abs(np.asarray(joint.axis))))
        return float(np.asarray(body.inertia)[k] + joint.armature)
    m = spec.compile()
    jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"link{j}")
    return float(m.dof_M0[m.jnt_dofadr[jid]])


def _electrical(spec: mujoco.MjSpec, j: int, values, i: int, where: str) -> None:
    act = spec.actuator(f"motor{j}")
    if act.dyntype != mujoco.mjtDyn.mjDYN_NONE:
        raise ModelError(f"{where}: joint {j}: the motor's electrical model and actuator_lag exclude each other "
                         "(the inductance is the motor's lag)")
    K, R = _on(values, "motor_constant", i), _on(values, "motor_resistance", i)
    L, V = _on(values, "motor_inductance", i), _on(values, "supply_voltage", i)
    limit = float(act.ctrlrange[1]) if act.ctrllimited == mujoco.mjtLimited.mjLIMITED_TRUE else 0.0
    act.set_to_dcmotor(motorconst=[K, K], resistance=R, inductance=[L, 0.0],
                       saturation=[0.0, _on(values, "current_limit", i), 0.0], controller=[0, 0, 0, 0, 0, V],
                       ctrlspec=int(mujoco.mjtCtrlInput.mjINPUT_FF))
    if limit:
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-limit, limit]


# --------------------------------------------------------------------------------------------------
# The static spring curve (the rest pose, the ripple's transmitted torque)
# --------------------------------------------------------------------------------------------------


#: The keys of the static spring curve (what a joint-torque sensor reads, the rest pose).
CURVE_KEYS = ("backlash", "stiffness_k2", "stiffness_t1", "stiffness_k3", "stiffness_t2", "stiffness_cubic")


def curve_params(overrides, n: int) -> dict[str, np.ndarray] | None:
    """The spring curve's parameters of an arm's overrides, ``{key: (n,) array}``, or None when the
    spring is linear."""
    params = {key: np.broadcast_to(np.asarray(0.0 if overrides is None or getattr(overrides, key) is None
                                              else getattr(overrides, key), dtype=float), (n,)) for key in CURVE_KEYS}
    return params if any(v.any() for v in params.values()) else None


def spring_torque(delta: np.ndarray, k1: np.ndarray, params: Mapping[str, np.ndarray]) -> np.ndarray:
    """The torque the spring transmits at the deflection ``delta`` (rad), elementwise over joints:
    the dead band, the piecewise-linear stiffness and the cubic term (of the deflection beyond the
    dead band, as MuJoCo's polynomial tendon stiffness has it) (N m). ``params[key]`` is an
    array over joints (0 = off)."""
    delta = np.asarray(delta, dtype=float)
    half, d1, d2, k2, k3 = _breaks(k1, params)
    out = k1 * _outside(delta, half)
    out = out + np.where(k2 > 0, (k2 - k1) * _outside(delta, d1), 0.0)
    out = out + np.where(k3 > 0, (k3 - k2) * _outside(delta, d2), 0.0)
    return out + params["stiffness_cubic"] * _outside(delta, half)**3


def spring_slope(delta: np.ndarray, k1: np.ndarray, params: Mapping[str, np.ndarray]) -> np.ndarray:
    """The slope ``d tau_s / d delta`` (N m/rad) of :func:`spring_torque` at the deflection ``delta``
    (rad), elementwise over joints: 0 inside the dead band, k1, k2 or k3 beyond it plus the cubic
    term's ``3 c x^2`` (at a kink, the inner side's slope)."""
    delta = np.asarray(delta, dtype=float)
    half, d1, d2, k2, k3 = _breaks(k1, params)
    size = np.abs(delta)
    out = np.where(size > half, k1, 0.0)
    out = out + np.where((k2 > 0) & (size > d1), k2 - k1, 0.0)
    out = out + np.where((k3 > 0) & (size > d2), k3 - k2, 0.0)
    return out + 3.0 * params["stiffness_cubic"] * _outside(delta, half)**2


def _breaks(k1: np.ndarray, params: Mapping[str, np.ndarray]):
    """The curve's kinks (rad): the dead band's half width, the deflections where the torque reaches
    t1 and t2; and k2, k3."""
    half = 0.5 * params["backlash"]
    k2, k3 = params["stiffness_k2"], params["stiffness_k3"]
    d1 = half + np.divide(params["stiffness_t1"], k1)
    d2 = d1 + np.divide(params["stiffness_t2"] - params["stiffness_t1"], np.where(k2 > 0, k2, 1.0))
    return half, d1, d2, k2, k3


def _outside(delta: np.ndarray, half: np.ndarray) -> np.ndarray:
    """The deflection beyond the band ``[-half, half]`` (0 inside)."""
    return np.sign(delta) * np.maximum(np.abs(delta) - half, 0.0)


def spring_deflection(torque: np.ndarray, k1: np.ndarray, params: Mapping[str, np.ndarray]) -> np.ndarray:
    """The deflection (rad) at which the spring transmits ``torque`` (N m): the inverse of the
    monotone :func:`spring_torque` by bisection (to 1e-15 rad relative), at the band's edge for 0."""
    torque = np.asarray(torque, dtype=float)
    lin = torque / k1
    lo = np.where(torque >= 0, 0.0, lin - 0.5 * params["backlash"])
    hi = np.where(torque >= 0, lin + 0.5 * params["backlash"], 0.0)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        above = spring_torque(mid, k1, params) > torque
        lo, hi = np.where(above, lo, mid), np.where(above, mid, hi)
        if np.all(hi - lo <= 1e-15 * np.maximum(1.0, np.abs(hi))):
            break
    return np.where(torque == 0, 0.0, 0.5 * (lo + hi))


# --------------------------------------------------------------------------------------------------
# Presets
# --------------------------------------------------------------------------------------------------


def presets() -> dict[str, dict]:
    """The shipped drive presets by name: ``{"description", "source", "values": {key: value}}``."""
    path = data_dir("suites") / "drives" / "presets.toml"
    raw = tomllib.loads(path.read_text())
    out = {}
    for name, table in raw.items():
        table = dict(table)
        out[name] = {"description": str(table.pop("description", "")), "source": str(table.pop("source", "")),
                     "values": table}
    return out


def preset(name: object, where: str = "drive") -> dict:
    """The values of the preset ``name`` (raises ModelError naming the allowed ones)."""
    known = presets()
    if not isinstance(name, str) or name not in known:
        raise ModelError(f"{where} = {name!r}: unknown drive preset; allowed: {', '.join(sorted(known))}")
    return dict(known[name]["values"])
