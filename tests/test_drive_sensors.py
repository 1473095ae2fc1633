"""A real joint's sensors (flexbench/sim/sensors.py, docs/drive.md): the joint-torque sensor reads
the torque the drive transmits to the link and has a bandwidth, the motor encoder an eccentricity;
against the equations written here from the state the plant recorded.

    tau_j     = tau_s(phi - theta) + sigma0 z   (dead band, piecewise-linear, cubic, the Dahl state z;
                                                 k (phi - theta) if linear; k_b (gamma - theta) on a bar)
    tau_j_dot = d tau_j / dt
    F_k   = a F_{k-1} + (1 - a) tau_j,k,    a = exp(-2 pi f_c dt),  F_{-1} = tau_j,0
    phi_y = phi + e sin(phi)

The transmitted torque is checked without the sensors' code: it is what accelerates the link,
``J_l theta'' + B_l theta' + (m g l/2) sin(theta)`` (models/single_link.xml: J_l = 0.3, B_l = 0.36,
m g l/2 = 1.47), theta'' by a central difference of the recorded speed; and ``tau_j_dot`` is the
central difference of ``tau_j`` along the trajectory.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from flexbench.arm import ArmOverrides, load_arm
from flexbench.measurement import MeasurementSpec
from flexbench.reference import ReferenceSpec
from flexbench.scenario import ControllerSpec, Scenario
from flexbench.sim import Plant, run_loop

K1 = 100.0
J_L, B_L, MGL = 0.3, 0.36, 1.47
TORQUE = ("theta", "phi", "tau_j", "tau_j_dot")


def u_of(t):
    return 3.0 * math.sin(6.0 * t) + 1.5


def u_strong(t):           # loops of the hysteresis into saturation, the deflection reversing often
    return 6.0 * math.sin(6.0 * t) + 1.5 + math.sin(23.0 * t)


def run(overrides, channels=("theta", "phi", "tau_j"), N=1500, theta0=0.3, u=u_of, h=None):
    """The single link driven open loop; the measurements the policy saw and the recorded run."""
    arm = load_arm("single_link", ArmOverrides(**overrides))
    if h is not None:
        arm.model.opt.timestep = h
    dt = arm.model.opt.timestep
    plant = Plant(arm, MeasurementSpec(channels=channels), dt)
    plant.reset(np.array([theta0]))
    seen = []

    def policy(t, y, r):
        seen.append(y.copy())
        return np.array([u(t)])

    out = run_loop(plant, policy, np.arange(N) * dt, np.zeros((N, 5, 1)), np.zeros((N, len(channels))))
    assert out.status == "ok", out.message
    # the recorded y is what the controller read (to rounding: the loop reads C x row by row, the
    # record X C^T at once, and the products round differently, as for the linear tau_j already)
    assert np.abs(np.array(seen) - out.y).max() < 1e-12
    return out


def test_tau_j_reads_the_nonlinear_spring_curve():
    b, c = 0.01, 2e4
    out = run({"backlash": b, "stiffness_cubic": c}, theta0=0.0)       # from rest inside the band
    delta = out.qpos[:, 1] - out.qpos[:, 0]
    x = np.sign(delta) * np.maximum(np.abs(delta) - b / 2, 0.0)
    assert np.abs(out.y[:, 2] - (K1 * x + c * x**3)).max() < 1e-12
    inside = np.abs(delta) < b / 2
    assert inside.any() and (~inside).any()
    assert np.all(out.y[inside, 2] == 0.0)                # inside the dead band the sensor reads 0


def test_the_torque_sensor_s_bandwidth_is_a_first_order_low_pass():
    fc = 5.0
    out = run({"torque_sensor_bandwidth": fc}, channels=("theta", "tau_j", "tau_j_dot"))
    a = math.exp(-2 * math.pi * fc * 1e-3)
    tau = K1 * (out.qpos[:, 1] - out.qpos[:, 0])
    rate = K1 * (out.qvel[:, 1] - out.qvel[:, 0])
    for col, s in ((1, tau), (2, rate)):
        f = np.empty_like(s)
        prev = s[0]
        for k, v in enumerate(s):
            f[k] = prev = a * prev + (1 - a) * v
        assert np.abs(out.y[:, col] - f).max() < 1e-12
        assert np.abs(out.y[:, col] - s).max() > 0.05 * np.ptp(s)      # it does lag
    assert np.array_equal(out.y[:, 0], out.qpos[:, 0])                  # theta is not filtered


def test_the_motor_encoder_s_eccentricity():
    e = 2e-3
    out = run({"encoder_eccentricity": e})
    phi = out.qpos[:, 1]
    assert np.abs(out.y[:, 1] - (phi + e * np.sin(phi))).max() < 1e-15
    assert np.array_equal(out.y[:, 0], out.qpos[:, 0])


def test_the_torsion_bar_carries_the_torque_sensor_of_a_three_mass_joint():
    out = run({"gear_inertia": 0.5, "torsion_stiffness": 300.0})
    assert np.abs(out.y[:, 2] - 300.0 * (out.qpos[:, 2] - out.qpos[:, 0])).max() < 1e-12


def test_real_sensors_batched_equal_per_episode():
    from test_batch import _compare
    scens = [Scenario(name=f"s{i}", plant=ArmOverrides(**p), measurement=MeasurementSpec(("theta", "phi", "tau_j"), 1e-4),
                      duration=0.3, reference=ReferenceSpec(kind="quintic", theta0=0.0, d=0.5, t_m=0.2))
             for i, p in enumerate([{}, {"torque_sensor_bandwidth": 20.0, "backlash": 0.004},
                                    {"encoder_eccentricity": 1e-3, "stiffness_cubic": 1e3},
                                    {"torque_sensor_bandwidth": 50.0}])]
    eps = _compare(scens, ControllerSpec("pd-gravity"), [1, 2, 3, 4])
    assert all(e.status == "ok" for e in eps)


@pytest.mark.parametrize("key", ["torque_sensor_bandwidth", "encoder_eccentricity"])
def test_sensor_keys_are_truth_only(key):
    s = Scenario(name="x", plant=ArmOverrides(**{key: 1.0}))
    assert getattr(s.assumed, key) is None


# -- the transmitted torque and its rate, effect by effect -----------------------------------------

DAHL = {"hysteresis_torque": 2.0, "hysteresis_stiffness": 100.0}
PIECEWISE = {"stiffness_k2": 150.0, "stiffness_t1": 1.0, "stiffness_k3": 250.0, "stiffness_t2": 3.0}
#: effect -> (overrides, start angle (rad), the deflections |delta| (rad) where the curve has a kink)
EFFECTS = {
    "backlash": ({"backlash": 0.01}, 0.0, [0.005]),                 # from rest inside the band
    "piecewise": (PIECEWISE, 0.3, [1.0 / K1, 1.0 / K1 + 2.0 / 150.0]),
    "cubic": ({"stiffness_cubic": 2e4}, 0.3, []),
    "hysteresis": (DAHL, 0.3, []),
    "hysteresis+cubic": ({**DAHL, "stiffness_cubic": 2e4}, 0.3, []),
    "three-mass": ({"gear_inertia": 0.5, "torsion_stiffness": 300.0}, 0.3, []),
}


def linear(out):
    """What a sensor reading k (phi - theta), k (phi' - theta') would give."""
    return K1 * (out.qpos[:, 1] - out.qpos[:, 0]), K1 * (out.qvel[:, 1] - out.qvel[:, 0])


@pytest.mark.parametrize("effect", EFFECTS)
def test_tau_j_is_the_torque_that_accelerates_the_link(effect):
    overrides, theta0, _ = EFFECTS[effect]
    out = run(overrides, TORQUE, N=2000, theta0=theta0, u=u_strong)
    th, w, dt = out.qpos[:, 0], out.qvel[:, 0], 1e-3
    drive = J_L * (w[2:] - w[:-2]) / (2 * dt) + B_L * w[1:-1] + MGL * np.sin(th[1:-1])
    err = np.abs(out.y[1:-1, 2] - drive).max()
    assert err < 1e-3, err                   # central difference: 1e-5 (smooth) to 7e-4 N m (kinks)
    if effect != "three-mass":               # (the bar's reading k_b (gamma - theta) is linear)
        assert np.abs(linear(out)[0][1:-1] - drive).max() > 0.05       # the linear reading is off


def central_difference_error(out, kinks, h):
    """|d tau_j / dt (central difference) - tau_j_dot| at the samples whose neighbours lie on one
    side of every kink of the curve."""
    tau, rate = out.y[:, 2], out.y[:, 3]
    size = np.abs(out.qpos[:, 1] - out.qpos[:, 0])
    keep = np.ones(len(tau) - 2, dtype=bool)
    for d in kinks:
        side = size > d
        keep &= (side[2:] == side[:-2]) & (side[1:-1] == side[2:])
    assert keep.mean() > 0.9
    fd = (tau[2:] - tau[:-2]) / (2 * h)
    lin = np.abs(fd - linear(out)[1][1:-1])[keep].max()
    return np.abs(fd - rate[1:-1])[keep].max(), lin


@pytest.mark.parametrize("effect", ["backlash", "piecewise", "cubic", "three-mass"])
def test_tau_j_dot_is_the_time_derivative_of_the_static_curve_s_torque(effect):
    overrides, theta0, kinks = EFFECTS[effect]
    out = run(overrides, TORQUE, N=2000, theta0=theta0, u=u_strong)
    err, lin = central_difference_error(out, kinks, 1e-3)
    assert err < 2e-3, err                   # the difference's own O(h^2) error: 5e-4 N m/s
    if effect != "three-mass":
        assert lin > 0.1                     # k (phi' - theta') is not the rate of tau_j


@pytest.mark.parametrize("effect", ["hysteresis", "hysteresis+cubic"])
def test_tau_j_dot_is_the_dahl_model_s_rate(effect):
    # tau_j_dot is the model's F' = sigma0 (delta' - |delta'| F / F_h) at the state; MuJoCo
    # integrates z to first order in h, so the sampled F's difference approaches it as O(h)
    overrides = EFFECTS[effect][0]
    errs = []
    for h in (1e-3, 5e-4):
        out = run(overrides, TORQUE, N=int(round(2.0 / h)), u=u_strong, h=h)
        err, lin = central_difference_error(out, [], h)
        assert lin > 3.0                     # the linear rate misses the Dahl torque's (6.3 N m/s)
        errs.append(err)
    assert errs[0] < 0.1 and errs[1] < 0.6 * errs[0], errs           # 0.079, then 0.039 N m/s


def test_tau_j_reads_the_dahl_state_of_the_same_instant_in_every_loop():
    """The reading against the state MuJoCo integrates (a plain mj_step loop here), read two periods
    late, the same in run_loop, the Gymnasium stepper and the open-loop experiment."""
    from flexbench.sim import Stepper
    arm = load_arm("single_link", ArmOverrides(**DAHL))
    plant = Plant(arm, MeasurementSpec(channels=TORQUE), 1e-3, measurement_delay=2)
    N, times = 2000, np.arange(2000) * 1e-3
    u = np.array([[u_strong(t)] for t in times])
    plant.reset(np.array([0.3]))
    m, d = plant.model, mujoco.MjData(plant.model)
    mujoco.mj_setState(m, d, _full(plant), mujoco.mjtState.mjSTATE_FULLPHYSICS)
    adr = m.actuator_actadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "hysteresis1")]
    z, x = np.empty(N), np.empty((N, 4))
    for k in range(N):
        z[k], x[k] = d.act[adr], np.r_[d.qpos, d.qvel]
        d.ctrl[0] = u[k, 0]
        mujoco.mj_step(m, d)
    late = lambda a: np.r_[a[:1], a[:1], a[:-2]]  # noqa: E731
    delta, rate, F = late(x[:, 1] - x[:, 0]), late(x[:, 3] - x[:, 2]), late(DAHL["hysteresis_stiffness"] * z)
    want_tau = K1 * delta + F
    want_rate = K1 * rate + DAHL["hysteresis_stiffness"] * (rate - np.abs(rate) * F / DAHL["hysteresis_torque"])
    assert np.abs(z).max() * DAHL["hysteresis_stiffness"] > 0.4                  # the Dahl torque shows

    out = run_loop(plant, lambda t, y, r: np.array([u_strong(t)]), times, np.zeros((N, 5, 1)), np.zeros((N, 4)))
    assert out.status == "ok"
    assert np.abs(out.y[:, 2] - want_tau).max() < 1e-12 and np.abs(out.y[:, 3] - want_rate).max() < 1e-11
    plant.reset(np.array([0.3]))
    stepper = Stepper(plant, N)
    ys = []
    for k in range(N):
        ys.append(stepper.observe(np.zeros(4)))
        assert stepper.advance(u[k], t=times[k]) is None
    assert np.abs(np.array(ys) - out.y).max() < 1e-12
    plant.reset(np.array([0.3]))
    assert np.abs(plant.experiment(u, np.zeros((N, 1)), np.zeros((N, 4))) - out.y).max() < 1e-12


def _full(plant):
    state = np.empty(mujoco.mj_stateSize(plant.model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(plant.model, plant.data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    return state


def test_hysteretic_torque_sensor_batched_equals_per_episode():
    from test_batch import _compare
    plants = [{**DAHL}, {"hysteresis_torque": 1.5, "hysteresis_stiffness": 80.0, "torque_sensor_bandwidth": 20.0},
              {"hysteresis_torque": 1.0, "hysteresis_stiffness": 120.0, "stiffness_cubic": 1e3}]
    scens = [Scenario(name=f"h{i}", plant=ArmOverrides(**p), measurement=MeasurementSpec(TORQUE, 1e-4), duration=0.3,
                      reference=ReferenceSpec(kind="quintic", theta0=0.0, d=0.5, t_m=0.2))
             for i, p in enumerate(plants)]
    eps = _compare(scens, ControllerSpec("pd-gravity"), [1, 2, 3])
    assert all(e.status == "ok" for e in eps)
