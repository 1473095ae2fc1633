"""The datasheet (flexbench.datasheet): the measured loop against independent math.

pd-gravity on the single link, held at a pose: the loop broken at the motor torque is
``L(z) = (k_p + k_d D(z)) P(z)`` with ``P`` the zero-order-hold discretisation of the closed-form
motor-torque-to-motor-angle transfer of the two-inertia link (gravity's gradient C_G cos(theta0) on the
link) and ``D`` the Tustin dirty derivative; nothing of flexbench's model or controller code is used.
On the two-link arm (no closed form) the model-based loop's plant is checked against central
differences of MuJoCo's own step of the real arm held at the pose, and the measured loop against it.
"""

from __future__ import annotations

import math

import dataclasses

import mujoco
import numpy as np
import pytest
from scipy.signal import cont2discrete

from flexbench.cli import main
from flexbench.datasheet import sheet as sheet_module
from flexbench.datasheet.amplitude import HALVING, ModelCheck
from flexbench.datasheet.excitation import design_multisine
from flexbench.datasheet.experiment import Pose, Protocol, measure
from flexbench.datasheet.frf import LINEAR_DISTORTION, estimate
from flexbench.datasheet.linear import TOLERANCE, model_error, plant_state_space
from flexbench.datasheet.margins import margins
from flexbench.datasheet.sheet import CSV_COLUMNS, _analyse, csv_row
from flexbench.measurement import MeasurementSpec
from flexbench.arm import ArmOverrides, load_arm
from flexbench.nominal import NominalModel
from flexbench.reference import ReferenceSpec
from flexbench.scenario import ControllerSpec, Scenario

from single_link_params import B_L, B_M, C_G, J_L, J_M

EPS, DT = 0.01, 1e-3
KP, KD, CUTOFF = 100.0, 40.0, 50.0
#: A short protocol (the default's 80 s per pose is for the docs): 10 s periods, lines from 0.1 Hz.
FAST = Protocol(period_s=10.0, periods=2, settle_periods=1, f_min=0.1, f_max=50.0, n_lines=40)


def _scenario(**kw) -> Scenario:
    return Scenario("hold", plant=ArmOverrides(eps=EPS), measurement=MeasurementSpec(("theta", "phi"), 1e-4),
                    **kw)


def closed_form_loop(f: np.ndarray, theta0: float, kp: float = KP, kd: float = KD) -> np.ndarray:
    K = 1.0 / EPS
    Q = np.array([J_L, B_L, K + C_G * math.cos(theta0)])
    den = np.polysub(np.polymul(np.array([J_M, B_M, K]), Q), np.array([K * K]))
    numd, dend, _ = cont2discrete((Q, den), DT, method="zoh")
    z = np.exp(2j * np.pi * f * DT)
    P = np.polyval(numd.ravel(), z) / np.polyval(dend, z)
    T = 1.0 / (2 * math.pi * CUTOFF)
    a, b = (2 * T - DT) / (2 * T + DT), 2.0 / (2 * T + DT)
    D = b * (1 - 1 / z) / (1 - a / z)
    return (kp + kd * D) * P


def test_multisine_is_periodic_orthogonal_and_of_its_rms():
    s = design_multisine(3, 2000, DT, 0.5, 100.0, 30, np.array([0.1, 0.2, 1e-4]), seed=4)
    x = s.one_period()
    assert np.allclose(np.sqrt(np.mean(x ** 2, axis=0)), [0.1, 0.2, 1e-4], rtol=1e-12)
    X = np.fft.rfft(x, axis=0)
    for c in range(3):
        others = np.setdiff1d(np.arange(X.shape[0]), s.bins[c])
        assert np.abs(X[others, c]).max() < 1e-9 * np.abs(X[s.bins[c], c]).max()
    assert not set(s.bins[0]) & set(s.bins[1]) and not set(s.bins[1]) & set(s.bins[2])


def test_margins_of_a_known_loop():
    # L = 10 e^{-0.01 s} / (s (s + 1)): crossover where 10 = w sqrt(1 + w^2), PM = 90 - atan(w) - 0.01 w (deg)
    f = np.geomspace(0.01, 20, 400)
    s = 2j * np.pi * f
    L = 10 * np.exp(-0.01 * s) / (s * (s + 1))
    m = margins(f, L, 1 / (1 + L))
    w = math.sqrt((-1 + math.sqrt(1 + 400)) / 2)
    pm = 90 - math.degrees(math.atan(w)) - math.degrees(0.01 * w)
    assert m.phase_margin_deg == pytest.approx(pm, abs=0.05)
    assert m.delay_margin_s == pytest.approx(math.radians(pm) / w, rel=2e-3)
    assert m.crossover_hz == pytest.approx(w / (2 * math.pi), rel=1e-3)
    fine = np.geomspace(0.01, 20, 20000)
    Lf = 10 * np.exp(-0.02j * np.pi * fine) / (2j * np.pi * fine * (2j * np.pi * fine + 1))
    assert m.peak_sensitivity == pytest.approx(np.abs(1 / (1 + Lf)).max(), rel=0.02)


@pytest.mark.parametrize("fraction", [0.0, 0.5])
def test_pd_gravity_loop_measured_equals_closed_form(fraction):
    sc = _scenario()
    pose = Pose("p", fraction)
    m = measure(sc, ControllerSpec("pd-gravity"), pose, FAST)
    ep = m.episode
    assert ep.status == "ok"
    r = estimate(m.sine, FAST.periods, ep.tau_cmd, ep.telemetry["u_c"], ep.theta, ep.phi, m.theta_channels)
    J = r.joints[0]
    theta0 = float(m.theta[0])
    assert theta0 == pytest.approx(fraction * 1.0)          # the default quintic: 0 -> 1 rad
    L_cf = closed_form_loop(J.f, theta0)
    assert r.linear and J.spread < 1e-3
    assert model_error(J.L, L_cf) < 1e-3
    assert np.allclose(J.S, 1 / (1 + L_cf), rtol=2e-3)
    got, want = margins(J.f, J.L, J.S), margins(J.f, L_cf, 1 / (1 + L_cf))
    assert got.delay_margin_s == pytest.approx(want.delay_margin_s, rel=1e-3)
    assert got.phase_margin_deg == pytest.approx(want.phase_margin_deg, abs=0.05)
    # the datasheet's model-based loop (nominal model + pd-gravity's linear_form) is the closed form too
    sheet = _analyse(sc, ControllerSpec("pd-gravity"), pose, FAST)
    assert sheet.status == "ok"
    L_model = np.asarray(sheet.joints[0].L_model)
    assert model_error(L_model, closed_form_loop(np.asarray(sheet.joints[0].f), theta0)) < 1e-4
    assert sheet.model_error < 1e-3
    # the elastic mode: the closed-loop poles of 1 + L = 0 in closed form (discrete, then log(z)/dt)
    mode = sheet.modes[0]
    assert mode.damping == pytest.approx(_closed_loop_elastic_damping(theta0), abs=0.01)


def _closed_loop_poles(theta0: float, kp: float, kd: float) -> np.ndarray:
    K = 1.0 / EPS
    Q = np.array([J_L, B_L, K + C_G * math.cos(theta0)])
    den = np.polysub(np.polymul(np.array([J_M, B_M, K]), Q), np.array([K * K]))
    numd, dend, _ = cont2discrete((Q, den), DT, method="zoh")
    T = 1.0 / (2 * math.pi * CUTOFF)
    a, b = (2 * T - DT) / (2 * T + DT), 2.0 / (2 * T + DT)
    # C(z) = (kp (z - a) + kd b (z - 1)) / (z - a); characteristic: (z - a) dend + (kp (z - a) + kd b (z - 1)) numd
    c_num = np.array([kp + kd * b, -kp * a - kd * b])
    char = np.polyadd(np.polymul([1.0, -a], dend), np.polymul(c_num, numd.ravel()))
    return np.roots(char)


def _closed_loop_elastic_damping(theta0: float) -> float:
    lam = np.log(_closed_loop_poles(theta0, KP, KD).astype(complex)) / DT
    lam = lam[lam.imag > 1.0]
    fast = lam[np.argmax(np.abs(lam))]
    return float(-fast.real / abs(fast))


def _held_step_jacobians(arm, theta: np.ndarray, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of one control period of MuJoCo's own step (the model's RK4) of ``arm`` about rest at
    ``theta`` held by its motors (the equilibrium built here from inverse dynamics with the rotors
    locked to their links), by central differences: ``[dq; dv]_{k+1} = A [dq; dv]_k + B du_k``."""
    m = arm.model
    d = mujoco.MjData(m)
    d.qpos[arm.theta_qpos] = theta
    d.qpos[arm.phi_qpos] = theta
    mujoco.mj_inverse(m, d)
    g = d.qfrc_inverse[arm.theta_dof].copy()            # what the springs carry at rest
    q0 = d.qpos.copy()
    q0[arm.phi_qpos] = theta + g / arm.stiffness
    u0 = np.zeros(m.nu)
    u0[arm.actuators] = g                               # the motors hold the springs' torque (gear 1)
    nv = m.nv

    def step(dq: np.ndarray, dv: np.ndarray, du: np.ndarray) -> np.ndarray:
        e = mujoco.MjData(m)
        e.qpos[:], e.qvel[:], e.ctrl[:] = q0 + dq, dv, u0 + du
        for _ in range(int(round(DT / m.opt.timestep))):
            mujoco.mj_step(m, e)
        return np.concatenate([e.qpos - q0, e.qvel])

    zq, zu = np.zeros(nv), np.zeros(m.nu)
    assert np.abs(step(zq, zq, zu)).max() < 1e-12       # an equilibrium
    A, B = np.zeros((2 * nv, 2 * nv)), np.zeros((2 * nv, m.nu))
    for j in range(nv):
        e = np.eye(nv)[j] * h
        A[:, j] = (step(e, zq, zu) - step(-e, zq, zu)) / (2 * h)
        A[:, nv + j] = (step(zq, e, zu) - step(zq, -e, zu)) / (2 * h)
    for j in range(m.nu):
        e = np.eye(m.nu)[j] * h
        B[:, j] = (step(zq, zq, e) - step(zq, zq, -e)) / (2 * h)
    return A, B[:, arm.actuators]


def test_two_link_model_plant_is_mujoco_step_linearised_at_the_held_pose():
    # the datasheet's model-based plant (NominalModel.linearization, ZOH) against MuJoCo's step of the
    # same arm, at a pose where gravity loads both springs and the mass matrix depends on theta2
    # (linearised without the motors' holding torques, A was off by 7e-4 in d theta2'/d theta2)
    ov = ArmOverrides(eps=EPS)
    theta = np.array([0.5, 0.25])
    nominal = NominalModel.build("two_link", ov)
    Ad, Bd, _, _ = plant_state_space(nominal, theta, MeasurementSpec(("theta", "phi")).layout(2), DT)
    A, B = _held_step_jacobians(load_arm("two_link", ov), theta)
    assert np.abs(Ad - A).max() < 1e-6
    assert np.abs(Bd - B).max() < 1e-8


def test_two_link_pd_gravity_model_based_loop_agrees_with_the_measured():
    # the real arm is the nominal one: the model-based loop is the measured one within TOLERANCE at a
    # pose with gravity (it was 0.047 off on joint 2 before the fix); what remains is the arm's
    # nonlinearity, proportional to the excitation's amplitude (halving it nearly halves the error)
    sc = Scenario("hold", model="two_link", plant=ArmOverrides(eps=EPS),
                  measurement=MeasurementSpec(("theta", "phi"), 1e-4))
    errors = []
    for rms in (0.1, 0.05):
        sheet = _analyse(sc, ControllerSpec("pd-gravity"), Pose("mid", 0.5), dataclasses.replace(FAST, torque_rms=rms))
        assert sheet.status == "ok" and sheet.distortion < 0.03
        errors.append(sheet.model_error)
    assert errors[1] < TOLERANCE
    assert errors[1] < 0.65 * errors[0]


def _counted(monkeypatch) -> list:
    """Count the datasheet's measurements (each an excited episode)."""
    calls = []

    def measure_counted(*args):
        calls.append(args[-1])
        return measure(*args)

    monkeypatch.setattr(sheet_module, "measure", measure_counted)
    return calls


def _two_link_at_end(nominal: ArmOverrides = ArmOverrides()) -> tuple[Scenario, Pose, Protocol]:
    # the two-link suite's move, held at its end (1, 0.5) rad; at 0.2 N m on FAST's lines the arm's
    # nonlinearity puts the measured loop 2.1e-3 from the model's (9.0e-3 on the default's 0.05 Hz grid at 0.1 N m)
    sc = Scenario("hold", model="two_link", plant=ArmOverrides(eps=EPS), nominal=nominal,
                  measurement=MeasurementSpec(("theta", "phi"), 1e-4),
                  reference=ReferenceSpec(kind="quintic", theta0=(0.0, 0.0), d=(1.0, 0.5), t_m=2.0))
    return sc, Pose("end", 1.0), dataclasses.replace(FAST, torque_rms=0.2)


def _row(sheet) -> dict:
    return dict(zip(CSV_COLUMNS, csv_row(sheet)))


def test_two_link_end_agrees_in_the_small_signal_limit_and_is_not_linear_at_the_excitation(monkeypatch):
    calls = _counted(monkeypatch)
    sc, pose, protocol = _two_link_at_end()
    sheet = _analyse(sc, ControllerSpec("pd-gravity"), pose, protocol)
    assert sheet.status == "ok" and sheet.theta == [1.0, 0.5]
    assert [p.torque_rms for p in calls] == [0.2, 0.1]          # measured again at half the amplitude
    e, e_half, e_zero = sheet.model_error, sheet.model_error_half, sheet.model_error_zero
    assert e > TOLERANCE                                          # differs at the excitation...
    assert e_half / e == pytest.approx(0.5, abs=0.02)            # ...by an error proportional to the amplitude
    assert sheet.distortion_half / sheet.distortion == pytest.approx(0.5, abs=0.02)
    assert e_zero < 0.05 * TOLERANCE                              # ...which the extrapolation removes
    # the distortion alone calls the loop linear; its departure from the small-signal limit does not
    assert sheet.distortion < LINEAR_DISTORTION
    assert sheet.nonlinearity == pytest.approx(e, rel=0.05) and not sheet.linear
    row = _row(sheet)
    assert row["model_agrees"] == "true" and row["linear"] == "false"
    assert float(row["model_error"]) == e and float(row["model_error_zero"]) == e_zero
    words = sheet.check.words(sheet.linear)
    assert words.startswith("agrees in the small-signal limit") and "not linear at this amplitude" in words


def test_a_wrong_stiffness_still_differs_after_the_extrapolation(monkeypatch):
    # the nominal spring 0.01 % softer than the real one: a model error (2.7e-3) the size of the nonlinearity
    # (2.1e-3 at this pose and amplitude); it does not halve with the amplitude and survives the extrapolation
    calls = _counted(monkeypatch)
    sc, pose, protocol = _two_link_at_end(ArmOverrides(eps=EPS * (1 + 1e-4)))
    sheet = _analyse(sc, ControllerSpec("pd-gravity"), pose, protocol)
    assert sheet.status == "ok" and len(calls) == 2
    assert sheet.model_error > 2 * TOLERANCE
    assert sheet.model_error_half / sheet.model_error > HALVING[1]
    assert sheet.model_error_zero > 2 * TOLERANCE
    assert sheet.check.agrees is False and _row(sheet)["model_agrees"] == "false"
    assert sheet.check.words(sheet.linear).startswith("differs: the error does not halve")


def test_a_pose_that_agrees_is_measured_once(monkeypatch):
    calls = _counted(monkeypatch)
    sheet = _analyse(_scenario(), ControllerSpec("pd-gravity"), Pose("mid", 0.5), FAST)
    assert len(calls) == 1
    assert sheet.model_error < TOLERANCE and sheet.check.agrees and sheet.linear
    assert math.isnan(sheet.model_error_half) and sheet.joints[0].L_half is None
    row = _row(sheet)
    assert row["model_agrees"] == "true" and row["model_error_half"] == row["model_error_zero"] == "nan"


@pytest.mark.parametrize("check, agrees, start", [
    (ModelCheck(5e-4), True, "5.0e-04 (agrees)"),
    (ModelCheck(4e-3, 2e-3, 1e-5, 1e-4, 5e-5), True, "agrees in the small-signal limit"),
    (ModelCheck(4e-3, 3.9e-3, 3.8e-3, 1e-4, 5e-5), False, "differs: the error does not halve"),
    # halves, but the distortion falls as the amplitude squared: a second-order error the extrapolation leaves
    (ModelCheck(4e-3, 2e-3, 1e-5, 1e-4, 2.5e-5), False, "differs: the distortion does not halve"),
    (ModelCheck(4e-3, 2.2e-3, 4e-4 + TOLERANCE, 1e-4, 5e-5), False, "differs: in the small-signal limit too"),
    (ModelCheck(4e-3), False, "4.0e-03 (differs; no half-amplitude measurement)"),
    (ModelCheck(math.nan), None, "—"),
])
def test_model_check_verdicts(check, agrees, start):
    assert check.agrees is agrees
    assert check.words(True).startswith(start)


def test_an_unstable_loop_is_reported_growing_not_measured():
    # k_p = 8700, k_d = 0.26: the closed form puts a pole outside the unit circle
    assert np.abs(_closed_loop_poles(0.5, 8700.0, 0.26)).max() > 1.0
    sheet = _analyse(_scenario(), ControllerSpec("pd-gravity", {"kp": 8700.0, "kd": 0.26}), Pose("mid", 0.5), FAST)
    assert sheet.status == "growing" and not sheet.joints


def test_cli_datasheet_writes_the_files(tmp_path, capsys):
    suite = tmp_path / "s.toml"
    suite.write_text('name = "s"\ncontrollers = ["pd-gravity", "composite"]\n[defaults]\nplant = { eps = 0.01 }\n'
                     'measurement = { channels = ["theta", "phi"], noise_std = 1e-4 }\n[[scenario]]\nname = "nominal"\n'
                     'family = "nominal"\n')
    out = tmp_path / "ds"
    assert main(["datasheet", str(suite), "--controllers", "pd-gravity", "--pose", "start,0.5", "--period", "10",
                 "--out", str(out)]) == 0
    rows = (out / "datasheet.csv").read_text().splitlines()
    head = rows[0].split(",")
    for col in ("controller", "pose", "gain_margin_db", "phase_margin_deg", "delay_margin_s", "peak_sensitivity",
                "bandwidth_hz"):
        assert col in head
    assert len(rows) == 3 and rows[1].startswith("pd-gravity,nominal,single_link,start,")
    dm = float(rows[1].split(",")[head.index("delay_margin_s")])
    assert 0.05 < dm < 1.0
    assert rows[1].split(",")[head.index("model_agrees")] == "true"
    for ext in ("png", "svg", "pdf"):
        assert (out / "figures" / f"bode_pd-gravity_nominal.{ext}").stat().st_size > 1000
    assert "pd-gravity" in (out / "datasheet.md").read_text()


@pytest.mark.parametrize("argv, what", [
    (["datasheet", "no-such-suite"], "no-such-suite"),
    (["datasheet", "leaderboard", "--pose", "1.5"], "--pose '1.5'"),
    (["datasheet", "leaderboard", "--controllers", "nope"], "nope"),
])
def test_cli_datasheet_bad_input_is_one_line_exit_2(argv, what, tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(argv + ["--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and what in err
    assert not out.exists()
