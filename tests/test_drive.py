"""The drive train's effects (flexbench.drive, flexbench.sim.effects) against independent math.

The reference is the single link's ODE written here from docs/drive.md's equations and integrated by
scipy (DOP853, rtol 1e-12):

    J_l theta'' = -B_l theta' - (m g l/2) sin(theta) + tau_s(delta) + f_l
    J_m phi''   = -B_m phi'   + u - tau_s(delta) + f_m,       delta = phi - theta

with J_l = 0.3, B_l = 0.36, m g l/2 = 1.47, J_m = 4, B_m = 1.5, k1 = 100 (models/single_link.xml).

* smooth MuJoCo-side effects (piecewise-linear stiffness, cogging): the continuous ODE, <= 1e-6 rad
  over 2 s (timestep 1e-4 s for the kinks of the piecewise-linear spring);
* the loop's forces (cubic stiffness, asymmetric viscous, the Panda sigmoid, HD ripple): the ODE with
  each force held over each physics step from the step's start state, as the loop does, <= 1e-6 rad;
* the non-smooth ones by their documented behaviour: no torque inside the backlash band; a torque
  between the Coulomb level and the break-away leaves the rotor at rest; above it, it moves; at the
  voltage limit the speed is the back-EMF's; the current limit caps the torque;
* presets: named, overridable key by key, truth only; batched equals per episode with them on.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexbench.arm import ArmOverrides, load_arm
from flexbench.drive import PRESLIDING, presets, spring_deflection, spring_torque
from flexbench.errors import ModelError
from flexbench.measurement import MeasurementSpec
from flexbench.scenario import Scenario
from flexbench.sim import Plant, run_loop

J_L, B_L, MGL, J_M, B_M, K1 = 0.3, 0.36, 1.47, 4.0, 1.5, 100.0
T = 2.0


def u_of(t):
    return 3.0 * math.sin(1.5 * t) + 2.0 * (t >= 0.8) + math.sin(7.0 * t)


def plant_for(overrides, timestep=None):
    arm = load_arm("single_link", ArmOverrides(**overrides))
    if timestep is not None:
        arm.model.opt.timestep = timestep
    return Plant(arm, MeasurementSpec(channels=("theta", "phi")), 1e-3)


def run_open_loop(plant, theta0=0.3, u=u_of):
    plant.reset(np.array([theta0]))
    N = int(round(T / plant.dt))
    times = np.arange(N) * plant.dt
    run = run_loop(plant, lambda t, y, r: np.array([u(t)]), times, np.zeros((N, 5, 1)), np.zeros((N, 2)))
    assert run.status == "ok", run.message
    return times, run


def rhs(tau_s, f_l=lambda x: 0.0, f_m=lambda x: 0.0):
    def f(t, x, u, fl, fm):
        th, ph, dth, dph = x
        ts = tau_s(ph - th)
        return [dth, dph, (-B_L * dth - MGL * math.sin(th) + ts + fl) / J_L, (-B_M * dph + u - ts + fm) / J_M]
    return f


def reference(times, x0, h, tau_s, forces=None):
    """The ODE from x0 = (theta, phi, theta', phi'), u held over each 1 ms period; with ``forces``
    (x -> (f_l, f_m)) held over each physics step of length h from its start state."""
    f = rhs(tau_s)
    x = np.array(x0, dtype=float)
    out = [x.copy()]
    sub = int(round(1e-3 / h))
    for t in times:
        u = u_of(t)
        for j in range(sub):
            fl, fm = forces(x) if forces is not None else (0.0, 0.0)
            t0 = t + j * h
            sol = solve_ivp(f, (t0, t0 + h) if forces is not None else (t, t + 1e-3), x, method="DOP853",
                            rtol=1e-12, atol=1e-12, args=(u, fl, fm))
            x = sol.y[:, -1]
            if forces is None:
                break
        out.append(x.copy())
    return np.array(out[:-1])


def start_state(run):
    return [run.qpos[0, 0], run.qpos[0, 1], 0.0, 0.0]


def max_error(run, ref):
    return float(np.abs(np.c_[run.qpos[:, 0], run.qpos[:, 1]] - ref[:, :2]).max())


# -- smooth effects integrated by MuJoCo ----------------------------------------------------------

def test_piecewise_linear_stiffness_matches_the_ode():
    k2, t1, k3, t2 = 250.0, 0.6, 600.0, 1.5
    plant = plant_for({"stiffness_k2": k2, "stiffness_t1": t1, "stiffness_k3": k3, "stiffness_t2": t2}, 1e-4)
    times, run = run_open_loop(plant)
    d1, d2 = t1 / K1, t1 / K1 + (t2 - t1) / k2

    def tau_s(d):
        a = abs(d)
        s = K1 * a + (k2 - K1) * max(a - d1, 0.0) + (k3 - k2) * max(a - d2, 0.0)
        return math.copysign(s, d)

    ref = reference(times, start_state(run), 1e-3, tau_s)
    defl = run.qpos[:, 1] - run.qpos[:, 0]
    assert np.abs(defl).max() > d2                       # the run crosses both kinks
    assert max_error(run, ref) <= 1e-6
    # the rest pose carries gravity on the curve: k1 delta = 1.47 sin(0.3) < t1
    assert defl[0] == pytest.approx(MGL * math.sin(0.3) / K1, abs=1e-12)


def continuous_reference(run, times, tau_s, f_l=lambda x: 0.0, f_m=lambda x: 0.0, u=u_of):
    """The ODE with the forces f_l(x), f_m(x) inside the right-hand side (the motor command held
    over each 1 ms period), at the control instants."""
    f = rhs(tau_s)
    sol = solve_ivp(lambda t, x: f(t, x, u(math.floor(t * 1e3 + 1e-9) * 1e-3), f_l(x), f_m(x)),
                    (0, T), np.array(start_state(run)), method="DOP853", rtol=1e-12, atol=1e-12, t_eval=times,
                    max_step=1e-3)
    return sol.y.T


def test_cogging_matches_the_ode():
    A, P = 0.4, 12
    plant = plant_for({"cogging_torque": A, "cogging_periods": P})
    times, run = run_open_loop(plant)
    ref = continuous_reference(run, times, lambda d: K1 * d, f_m=lambda x: A * math.sin(P * x[1]))
    assert max_error(run, ref) <= 1e-6
    assert np.ptp(run.qpos[:, 1]) > 2 * math.pi / P     # several cogging periods pass


@pytest.mark.parametrize("b_neg", [12.0, 0.5])
def test_asymmetric_viscous_friction_matches_the_ode(b_neg):
    # the rotor's B_M = 1.5 for phi' > 0 and b_neg for phi' < 0 (more, or less, than B_M), the link's
    # B_L = 0.36 / 2.0; the rotor turns both ways in the 2 s
    def u(t):
        return 20.0 * math.sin(4.0 * t)

    plant = plant_for({"rotor_damping_neg": b_neg, "link_damping_neg": 2.0})
    times, run = run_open_loop(plant, u=u)
    assert run.qvel[:, 1].min() < -0.1 < 0.1 < run.qvel[:, 1].max()
    assert run.qvel[:, 0].min() < -0.1 < 0.1 < run.qvel[:, 0].max()
    ref = continuous_reference(run, times, lambda d: K1 * d, f_l=lambda x: -(2.0 - B_L) * min(x[2], 0.0),
                               f_m=lambda x: -(b_neg - B_M) * min(x[3], 0.0), u=u)
    assert max_error(run, ref) <= 1e-6
    _, off = run_open_loop(plant_for({}), u=u)
    assert np.abs(off.qpos - run.qpos).max() > 1e-3


def test_cubic_stiffness_matches_the_ode():
    c = 5e4
    plant = plant_for({"stiffness_cubic": c})
    times, run = run_open_loop(plant)
    defl0 = run.qpos[0, 1] - run.qpos[0, 0]
    assert K1 * defl0 + c * defl0**3 == pytest.approx(MGL * math.sin(0.3), abs=1e-12)   # the rest pose
    ref = continuous_reference(run, times, lambda d: K1 * d + c * d**3)
    assert max_error(run, ref) <= 1e-6
    _, off = run_open_loop(plant_for({}))
    assert np.abs(off.qpos - run.qpos).max() > 1e-4


# -- the loop's forces ---------------------------------------------------------------------------

LOOP_CASES = {
    "panda sigmoid": ({"sigmoid_phi1": 0.8, "sigmoid_phi2": 9.0, "sigmoid_phi3": 0.026},
                      lambda x: (0.0, -(0.8 / (1 + math.exp(-9.0 * (x[3] + 0.026))) - 0.8 / (1 + math.exp(-9.0 * 0.026))))),
    "hd ripple": ({"ripple_amplitude": 0.1, "ripple_periods": 20},
                  lambda x: (0.0, -0.1 * K1 * (x[1] - x[0]) * math.cos(20 * x[1]))),
}


@pytest.mark.parametrize("case", sorted(LOOP_CASES))
def test_loop_forces_match_the_ode_with_the_force_held_per_step(case):
    overrides, forces = LOOP_CASES[case]
    plant = plant_for(overrides)
    times, run = run_open_loop(plant)
    ref = reference(times, start_state(run), 1e-3, lambda d: K1 * d, forces)
    assert max_error(run, ref) <= 1e-6
    plain = plant_for({})
    _, off = run_open_loop(plain)
    assert np.abs(off.qpos - run.qpos).max() > 1e-4     # the effect does change the trajectory


# -- non-smooth effects: their documented behaviour --------------------------------------------

def test_no_torque_passes_inside_the_backlash_band():
    b = 0.02
    arm = load_arm("single_link", ArmOverrides(backlash=b))
    m, d = arm.model, mujoco.MjData(arm.model)
    for delta, want in ((0.0, 0.0), (0.009, 0.0), (-0.0099, 0.0), (0.015, K1 * 0.005), (-0.03, -K1 * 0.02)):
        d.qpos[arm.theta_qpos], d.qpos[arm.phi_qpos] = 0.2, 0.2 + delta
        mujoco.mj_forward(m, d)
        assert d.qfrc_spring[arm.phi_dof[0]] == pytest.approx(-want, abs=1e-12)
        assert d.qfrc_spring[arm.theta_dof[0]] == pytest.approx(want, abs=1e-12)
    # the rest pose sits on the band's far edge: the spring carries gravity
    plant = Plant(arm, MeasurementSpec(channels=("theta", "phi")), 1e-3)
    plant.reset(np.array([0.3]))
    assert plant.data.qpos[1] - plant.data.qpos[0] == pytest.approx(b / 2 + MGL * math.sin(0.3) / K1, abs=1e-12)


@pytest.mark.parametrize("side", ["rotor", "link"])
@pytest.mark.parametrize("torque,moves", [(0.8, False), (1.6, False), (2.6, True)])
def test_below_break_away_the_hinge_stays_at_rest(side, torque, moves):
    fc, fs = 1.0, 2.0            # Coulomb level and break-away (N m); 0.8 < fc < 1.6 < fs < 2.6
    prefix = "" if side == "rotor" else "link_"
    plant = plant_for({f"{side}_friction": fc, f"{prefix}breakaway_torque": fs, f"{prefix}stribeck_velocity": 0.05,
                       "gravity": 0.0})
    assert plant.model.dof_frictionloss.max() == 0          # MuJoCo's LuGre carries it, not the constraint solver
    plant.reset(np.zeros(1))
    N = 2000
    on_rotor = side == "rotor"
    run = run_loop(plant, lambda t, y, r: np.array([torque if on_rotor else 0.0]), np.arange(N) * 1e-3,
                   np.zeros((N, 5, 1)), np.zeros((N, 2)), pushes=None if on_rotor else np.full((N, 1), torque))
    i = 1 if on_rotor else 0
    q = run.qpos[:, i]
    travel = np.abs(q - q[0]).max()
    if moves:
        assert travel > 0.05
    else:
        # LuGre's presliding: the bristles deflect (z <= F_s/sigma0 = PRESLIDING) and the hinge creeps
        # by a few PRESLIDING at most, against > 0.05 rad of sliding above the break-away
        assert travel <= 3 * PRESLIDING
        assert abs(q[-1] - q[1000]) < 2e-5        # the last second's creep
        assert np.abs(run.qvel[-200:, i]).max() < 1e-4


def test_at_the_voltage_limit_the_speed_is_the_back_emf_s():
    K, R, L, V = 4.53, 0.0885, 1.4e-4, 24.0
    B_l = 5.0                    # a well-damped elastic mode: the steady state within 8 s
    plant = plant_for({"motor_constant": K, "motor_resistance": R, "motor_inductance": L, "supply_voltage": V,
                       "gravity": 0.0, "link_damping": B_l})
    plant.reset(np.zeros(1))
    N = 8000
    run = run_loop(plant, lambda t, y, r: np.array([50.0]), np.arange(N) * 1e-3, np.zeros((N, 5, 1)),
                   np.zeros((N, 2)))
    # steady state: V = R i + K w and K i = (B_l + B_m) w  ->  w = V / (K + R (B_l + B_m) / K)
    w = V / (K + R * (B_l + B_M) / K)
    assert run.qvel[-1, 1] == pytest.approx(w, rel=1e-6)
    assert run.qvel[-1, 1] < V / K
    assert run.tau[-1, 0] == pytest.approx((B_l + B_M) * w, rel=1e-5)       # the applied torque K i
    assert run.tau_cmd[-1, 0] == 50.0


def test_the_current_limit_caps_the_torque():
    plant = plant_for({"motor_constant": 4.53, "motor_resistance": 0.0885, "motor_inductance": 1.4e-4,
                       "supply_voltage": 24.0, "current_limit": 5.0})
    plant.reset(np.zeros(1))
    N = 300
    run = run_loop(plant, lambda t, y, r: np.array([50.0]), np.arange(N) * 1e-3, np.zeros((N, 5, 1)),
                   np.zeros((N, 2)))
    assert run.tau[50:, 0] == pytest.approx(np.full(N - 50, 4.53 * 5.0), rel=1e-9)


def test_spring_curve_inverse():
    p = {k: np.array([v]) for k, v in dict(backlash=0.01, stiffness_k2=300.0, stiffness_t1=2.0, stiffness_k3=900.0,
                                           stiffness_t2=5.0, stiffness_cubic=1e4).items()}
    k1 = np.array([K1])
    for tau in (-7.0, -1.0, 0.3, 4.0, 12.0):
        d = spring_deflection(np.array([tau]), k1, p)
        assert spring_torque(d, k1, p)[0] == pytest.approx(tau, abs=1e-9)


# -- validation, presets, truth only, batched -----------------------------------------------------

@pytest.mark.parametrize("overrides,needle", [
    ({"backlash": -0.1}, "backlash"),
    ({"breakaway_torque": 2.0}, "stribeck_velocity"),
    ({"breakaway_torque": 2.0, "stribeck_velocity": 0.1}, "rotor_friction"),
    ({"rotor_friction": 3.0, "breakaway_torque": 2.0, "stribeck_velocity": 0.1}, "rotor_friction"),
    ({"stiffness_k2": 50.0, "stiffness_t1": 1.0}, "stiffening"),
    ({"cogging_torque": 0.1, "cogging_periods": 2.5}, "whole number"),
    ({"motor_constant": 1.0}, "motor_resistance"),
    ({"drive": "nope"}, "allowed: cjt_avocado_100_21000"),
    ({"hysteresis_torque": 1.0}, "hysteresis_stiffness"),
    ({"hysteresis_torque": 1.0, "hysteresis_stiffness": 100.0, "backlash": 0.01}, "inside the dead band"),
    ({"link_breakaway_torque": 1.0, "link_stribeck_velocity": 0.1}, "link_friction"),
])
def test_bad_drive_values_are_one_clear_error(overrides, needle):
    with pytest.raises(ModelError, match=needle):
        load_arm("single_link", ArmOverrides(**overrides))


def test_presets_name_their_sources_and_are_overridable_key_by_key():
    known = presets()
    assert {"cjt_wmbig10k", "cjt_avocado_100_21000", "panda_friction"} <= set(known)
    assert all(p["source"] for p in known.values())
    ov = ArmOverrides(drive="cjt_wmbig10k", breakaway_torque=5.0)
    assert ov.breakaway_torque == 5.0 and ov.stribeck_velocity == 0.01 and ov.motor_constant == 4.53
    with pytest.raises(ModelError, match="7 values given for a model with 1 joints"):
        load_arm("single_link", ArmOverrides(drive="panda_friction"))
    arm = load_arm("panda", ArmOverrides(drive="panda_friction"))
    assert Plant(arm, MeasurementSpec(channels=("theta", "phi")), 1e-3).effects is not None


def test_the_drive_is_truth_only():
    s = Scenario(name="x", plant=ArmOverrides(drive="cjt_wmbig10k"))
    assumed = s.assumed
    assert assumed.drive is None and assumed.breakaway_torque is None and assumed.motor_constant is None
    assert assumed.rotor_damping == 14.786          # the preset's viscous level is a known parameter


def test_drive_batched_equals_per_episode():
    from test_batch import _compare
    from flexbench.reference import ReferenceSpec
    from flexbench.scenario import ControllerSpec
    scens = [Scenario(name=f"d{i}", plant=ArmOverrides(drive="cjt_wmbig10k", backlash=0.002 * i, stiffness_cubic=1e3,
                                                       eps=0.01 * (1 + 0.2 * i)),
                      measurement=MeasurementSpec(("theta", "phi"), 1e-4), duration=0.3, reference=ReferenceSpec(kind="quintic", theta0=0.0, d=0.5, t_m=0.2))
             for i in range(3)]
    eps = _compare(scens, ControllerSpec("pd-gravity"), [1, 2, 3])
    assert all(e.status == "ok" for e in eps)


# -- hysteresis (Dahl) and asymmetric Coulomb friction -------------------------------------------

def dahl_dissipation(amplitude, f_h, sigma0):
    """The Dahl model's dissipation per cycle (J) between the deflections -A and +A, closed form:
    on the rising branch F(delta) = F_h - (F_h + F_r) exp(-sigma0 (delta + A) / F_h), the turning
    torque F_r = F_h tanh(sigma0 A / F_h), and W = 2 int_{-A}^{A} F d delta."""
    a = sigma0 * amplitude / f_h
    f_r = f_h * math.tanh(a)
    return 4 * amplitude * f_h - 2 * (f_h + f_r) * (f_h / sigma0) * (1 - math.exp(-2 * a))


def hysteresis_cycle(h, f_h=2.0, sigma0=100.0, cycles=6):
    """The link held (10^4 kg, no gravity), the rotor driven by 6 sin(2 pi t) N m from rest: the
    deflection and the Dahl torque after each physics step, and the steps per cycle."""
    arm = load_arm("single_link", ArmOverrides(hysteresis_torque=f_h, hysteresis_stiffness=sigma0, gravity=0.0,
                                               link_mass=1e4))
    m = arm.model
    m.opt.timestep = h
    d = mujoco.MjData(m)
    adr = m.actuator_actadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "hysteresis1")]
    per = int(round(1.0 / h))
    delta, torque = np.empty(cycles * per), np.empty(cycles * per)
    for k in range(cycles * per):
        d.ctrl[0] = 6.0 * math.sin(2 * math.pi * h * k)
        mujoco.mj_step(m, d)
        delta[k] = d.qpos[arm.phi_qpos[0]] - d.qpos[arm.theta_qpos[0]]
        torque[k] = sigma0 * d.act[adr]              # the transmitted Dahl torque sigma0 z (N m)
    return np.r_[0.0, delta], np.r_[0.0, torque], per


def loop_area(x, f, per):
    """The area of the last cycle's loop, int F d delta (trapezoid, closed on its first sample)."""
    x, f = np.r_[x[-per:], x[-per]], np.r_[f[-per:], f[-per]]
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(x)))


def test_the_hysteresis_loop_s_area_is_the_dahl_dissipation_per_cycle():
    f_h, sigma0 = 2.0, 100.0
    errors = []
    for h in (1e-3, 2.5e-4):
        x, f, per = hysteresis_cycle(h, f_h, sigma0)
        A = 0.5 * (x[-per:].max() - x[-per:].min())
        assert 0.05 < A and sigma0 * A / f_h > 2            # a loop that reaches saturation
        W = dahl_dissipation(A, f_h, sigma0)
        # the closed form is the area of the exact Dahl torque along the simulated deflection path
        # (monotone between samples: dF/d delta = sigma0 (1 - sign(d delta) F / F_h) solved exactly)
        fe = np.zeros_like(f)
        for k in range(len(x) - 1):
            s = math.copysign(1.0, x[k + 1] - x[k])
            fe[k + 1] = s * f_h - (s * f_h - fe[k]) * math.exp(-sigma0 * abs(x[k + 1] - x[k]) / f_h)
        assert loop_area(x, fe, per) == pytest.approx(W, rel=1e-4)
        errors.append(loop_area(x, f, per) / W - 1)
    # MuJoCo's LuGre state is first order in h (docs/drive.md): 2.1e-3 at 1 ms, 5.2e-4 at 0.25 ms
    assert abs(errors[0]) < 3e-3 and abs(errors[1]) < 1e-3
    assert abs(errors[1]) < 0.35 * abs(errors[0])


@pytest.mark.parametrize("side", ["rotor", "link"])
@pytest.mark.parametrize("f_neg", [2.5, 0.4])
def test_asymmetric_coulomb_friction_slides_at_each_direction_s_level(side, f_neg):
    # the rotor pushed both ways with 6 N m, the link free (no gravity): at steady sliding the whole
    # joint turns at w = (u - F) / (B_l + B_m), F the level of the direction
    f_pos, u, B_l = 1.0, 6.0, 5.0
    plant = plant_for({f"{side}_friction": f_pos, f"{side}_friction_neg": f_neg, "gravity": 0.0, "link_damping": B_l})
    for sign, level in ((1.0, f_pos), (-1.0, f_neg)):
        plant.reset(np.zeros(1))
        N = 10000
        run = run_loop(plant, lambda t, y, r: np.array([sign * u]), np.arange(N) * 1e-3, np.zeros((N, 5, 1)),
                       np.zeros((N, 2)))
        assert run.qvel[-1, 1] == pytest.approx(sign * (u - level) / (B_l + B_M), rel=2e-4)


# -- two compliances in series ----------------------------------------------------------------------

def test_the_three_mass_model_matches_its_ode():
    # rotor -- gearbox k_g -- gear J_g -- torsion bar k_b -- link, with 1/k_g + 1/k_b = eps = 0.01
    J_G, K_B = 0.5, 300.0
    K_G = 1.0 / (1.0 / K1 - 1.0 / K_B)                  # 150 N m/rad
    plant = plant_for({"gear_inertia": J_G, "torsion_stiffness": K_B})
    arm = plant.arm
    assert arm.stiffness[0] == pytest.approx(K1, rel=1e-12) and arm.torsion_stiffness[0] == K_B
    times, run = run_open_loop(plant)
    th, ph, ga = arm.theta_qpos[0], arm.phi_qpos[0], arm.gear_qpos[0]
    # the rest pose: each spring carries gravity
    g0 = MGL * math.sin(0.3)
    assert K_B * (run.qpos[0, ga] - run.qpos[0, th]) == pytest.approx(g0, abs=1e-12)
    assert K_G * (run.qpos[0, ph] - run.qpos[0, ga]) == pytest.approx(g0, abs=1e-10)

    def f(t, x):
        q_th, q_ga, q_ph, w_th, w_ga, w_ph = x
        bar, box = K_B * (q_ga - q_th), K_G * (q_ph - q_ga)
        u = u_of(math.floor(t * 1e3 + 1e-9) * 1e-3)
        return [w_th, w_ga, w_ph, (-B_L * w_th - MGL * math.sin(q_th) + bar) / J_L, (box - bar) / J_G,
                (-B_M * w_ph + u - box) / J_M]

    x0 = [run.qpos[0, th], run.qpos[0, ga], run.qpos[0, ph], 0.0, 0.0, 0.0]
    ref = solve_ivp(f, (0, T), x0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=times, max_step=1e-3).y.T
    err = np.abs(np.c_[run.qpos[:, th], run.qpos[:, ga], run.qpos[:, ph]] - ref[:, :3]).max()
    assert err <= 1e-6
    _, one = run_open_loop(plant_for({}))
    assert np.abs(one.qpos[:, 0] - run.qpos[:, th]).max() > 1e-3      # the second spring shows


# -- the presets reproduce their sources' friction curves -----------------------------------------

def steady_speed(overrides, u, T_run=4.0):
    """The single link without gravity under the constant motor torque u: the speed at the end."""
    plant = plant_for({**overrides, "gravity": 0.0})
    plant.reset(np.zeros(1))
    N = int(T_run * 1e3)
    run = run_loop(plant, lambda t, y, r: np.array([u]), np.arange(N) * 1e-3, np.zeros((N, 5, 1)), np.zeros((N, 2)))
    assert run.status == "ok"
    assert abs(run.qvel[-1, 0] - run.qvel[-1, 1]) < 1e-9            # link and rotor turn together
    return float(run.qvel[-1, 1])


@pytest.mark.parametrize("u", [-20.0, -10.0, 10.0, 20.0])  # above the break-away d_s = 8.9
def test_cjt_wmbig10k_reproduces_the_toolbox_s_friction_curve(u):
    # param/WMBig10k.m: viscous d_v = 14.786 (+) / 16.162 (-) N m s/rad, Coulomb d_c = 1.8579 (+) /
    # 2.4238 (-) N m (link side); the toolbox's curve tau_f(w) = d_v w + d_c sign(w) away from the
    # Stribeck speed (v_s = 0.01 rad/s; here |w| > 0.2 rad/s, exp(-(w/v_s)^2) < 1e-170)
    # (cogging and ripple off: they make the speed periodic; the link's damping 5 N m s/rad damps the
    # elastic mode within the 4 s)
    off = {"cogging_torque": 0.0, "cogging_periods": 0.0, "ripple_amplitude": 0.0, "ripple_periods": 0.0}
    B_l = 5.0
    w = steady_speed({"drive": "cjt_wmbig10k", "link_damping": B_l, **off}, u)
    d_v, d_c = (14.786, 1.8579) if w > 0 else (16.162, 2.4238)
    assert abs(w) > 0.2
    # the motor's torque less the link hinge's own damping is the drive's friction at w
    assert u - B_l * w == pytest.approx(d_v * w + math.copysign(d_c, w), rel=1e-6)


@pytest.mark.parametrize("joint", [0, 3, 6])
def test_panda_friction_reproduces_the_identified_sigmoid(joint):
    # get_FrictionTorque.m: tau_f(w) = phi1 / (1 + exp(-phi2 (w + phi3))) - phi1 / (1 + exp(-phi2 phi3));
    # one joint's values from Gaz et al.'s Table I (docs/drive.md) on the single link, its hinges'
    # damping raised so that the steady state comes within the 4 s
    phi1 = [0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489][joint]
    phi2 = [5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336][joint]
    phi3 = [0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526][joint]
    values = presets()["panda_friction"]["values"]
    one = {k: values[k][joint] for k in ("sigmoid_phi1", "sigmoid_phi2", "sigmoid_phi3")}
    B = 20.0                                             # 10 N m s/rad on each hinge
    for u in (-3.0, -0.5, 0.5, 3.0):
        w = steady_speed({**one, "link_damping": 10.0, "rotor_damping": 10.0}, u)
        law = phi1 / (1 + math.exp(-phi2 * (w + phi3))) - phi1 / (1 + math.exp(-phi2 * phi3))
        assert u - B * w == pytest.approx(law, rel=1e-6, abs=1e-9)


# -- the leaderboard's drive family -------------------------------------------------------------------

def drive_family(board):
    """The drive sweeps of a board's suite file: {key: (points (7, n_joints or 1), the scenario)}."""
    import tomllib
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "flexbench" / "suites" / f"{board}.toml"
    out = {}
    for s in tomllib.loads(path.read_text())["scenario"]:
        if s["family"] == "drive":
            (axis, values), = s["sweep"].items()
            out[axis.removeprefix("plant.")] = (np.array(values, dtype=float).reshape(len(values), -1), s)
    return out


@pytest.mark.parametrize("board, rotor_damping", [("leaderboard", 1.5), ("leaderboard-two-link", 1.0)])  # joint 1's
def test_the_leaderboard_s_drive_family_sweeps_each_effect_through_the_preset(board, rotor_damping):
    from flexbench.drive import DRIVE_KEYS

    axes = drive_family(board)
    for key, (points, _) in axes.items():
        assert key in DRIVE_KEYS and len(points) >= 7
        steps = np.sign(np.diff(points, axis=0))           # each joint's points monotone, all one way
        assert np.all(steps == steps[0, 0]) and steps[0, 0] != 0
    wm = presets()["cjt_wmbig10k"]["values"]
    for key in ("breakaway_torque", "cogging_torque", "ripple_amplitude"):
        assert wm[key] in axes[key][0][:-1, 0]         # through the preset's value, and beyond it
    assert axes["supply_voltage"][0][0, 0] == wm["supply_voltage"]     # and down from the preset's 24 V
    ratio = axes["rotor_damping_neg"][0][:, 0] / rotor_damping          # the preset's asymmetry among them
    assert np.any(np.abs(ratio / (wm["rotor_damping_neg"] / wm["rotor_damping"]) - 1) < 1e-3)
    assert {"backlash", "hysteresis_torque", "stiffness_cubic", "rotor_friction_neg", "rotor_damping_neg",
            "encoder_eccentricity", "torsion_stiffness"} <= set(axes)


def test_every_arm_s_board_has_the_same_drive_sweeps():
    one, two = drive_family("leaderboard"), drive_family("leaderboard-two-link")
    assert {k: s["name"] for k, (_, s) in one.items()} == {k: s["name"] for k, (_, s) in two.items()}
