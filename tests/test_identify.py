"""The hammer-test identification against the elastic modes of independently linearised plants
(the single-link ODE by hand, the two-link MuJoCo model by finite differences of qacc), its
determinism and its failures, and how the stochastic controller obtains its shaping filter
(experiment, nominal fast subsystem or file) inside an episode."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest

from flexbench.arm import ArmOverrides, load_arm
from flexbench.controllers import Context, make_controller
from flexbench.controllers.fast_law import fast_gain
from flexbench.errors import IdentificationError, ParameterError
from flexbench.estimation import ShapingFilter
from flexbench.harness import run_episode, runtime_for
from flexbench.identify import IdentificationSpec, identify
from flexbench.measurement import MeasurementSpec
from flexbench.nominal import NominalModel
from flexbench.scenario import ControllerSpec, Scenario

from single_link_params import B_L, B_M, C_G, J_L, J_M
MEAS = MeasurementSpec(("theta",), 1e-4)
EPS_VALUES = (0.01, 0.02, 0.05)


def single_link_elastic_mode(eps, theta0=0.0):
    """(omega, zeta) of the elastic pair of the single-link ODE linearised at rest at theta0, by hand:

        J_l th'' + B_l th' + c cos(th0) th = k (ph - th),   J_m ph'' + B_m ph' = -k (ph - th).
    """
    k = 1.0 / eps
    c = C_G * math.cos(theta0)
    A = np.array([[0, 1, 0, 0],
                  [-(c + k) / J_L, -B_L / J_L, k / J_L, 0],
                  [0, 0, 0, 1],
                  [k / J_M, 0, -k / J_M, -B_M / J_M]], dtype=float)
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    top = lam[np.argmax(np.abs(lam))]
    return float(abs(top)), float(-top.real / abs(top))


def mujoco_elastic_frequencies(arm, theta0, h=1e-6):
    """Natural frequencies (rad/s) of the oscillatory modes of the plant MJCF linearised at rest at
    theta0 (central differences of qacc from mj_forward on a scratch MjData), fastest first."""
    A, _ = mujoco_linearization(arm, theta0, h)
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 1e-6]
    return np.sort(np.abs(lam))[::-1]


def mujoco_linearization(arm, theta0, h=1e-6):
    """``(A, q0)``: the plant MJCF linearised at rest at theta0, ``x' = A x`` with ``x = [q - q0; v]``
    (central differences of qacc from mj_forward on a scratch MjData), and the rest qpos q0."""
    m = arm.model
    d = mujoco.MjData(m)
    # rest: phi = theta + K^-1 G(theta), with G from inverse dynamics with the springs relaxed
    d.qpos[arm.theta_qpos] = theta0
    d.qpos[arm.phi_qpos] = theta0
    mujoco.mj_inverse(m, d)
    q0 = d.qpos.copy()
    q0[arm.phi_qpos] = theta0 + d.qfrc_inverse[arm.theta_dof] / arm.stiffness
    nv = m.nv

    def acc(q, v):
        d.qpos[:], d.qvel[:] = q, v
        d.qacc[:] = 0
        mujoco.mj_forward(m, d)
        return d.qacc.copy()

    assert np.abs(acc(q0, np.zeros(nv))).max() < 1e-9      # it is an equilibrium
    A = np.zeros((2 * nv, 2 * nv))
    A[:nv, nv:] = np.eye(nv)
    for j in range(nv):
        e = np.zeros(nv)
        e[j] = h
        A[nv:, j] = (acc(q0 + e, 0 * e) - acc(q0 - e, 0 * e)) / (2 * h)
        A[nv:, nv + j] = (acc(q0, e) - acc(q0, -e)) / (2 * h)
    return A, q0


def run_identify(eps=0.01, seed=0, meas=MEAS, overrides=None, **spec):
    ov = overrides or ArmOverrides(eps=eps)
    arm = load_arm("single_link", ov)
    nom = NominalModel.build("single_link", ov)
    return identify(arm, nom, meas, 1e-3, np.zeros(1), IdentificationSpec(seed=seed, **spec))


@pytest.fixture(scope="module")
def single_results():
    return {eps: run_identify(eps) for eps in EPS_VALUES}


@pytest.fixture(scope="module")
def two_result():
    arm = load_arm("two_link")
    nom = NominalModel.build("two_link")
    return identify(arm, nom, MEAS, 1e-3, np.zeros(2), IdentificationSpec()), arm


# -- accuracy ---------------------------------------------------------------------------------------


def test_own_linear_model_is_the_plant():
    """The hand-linearised single-link model agrees with the MuJoCo plant's linearisation."""
    for eps in EPS_VALUES:
        w_mj = mujoco_elastic_frequencies(load_arm("single_link", ArmOverrides(eps=eps)), np.zeros(1))
        assert w_mj[0] == pytest.approx(single_link_elastic_mode(eps)[0], rel=1e-6)


@pytest.mark.parametrize("eps", EPS_VALUES)
def test_single_link_identification_matches_elastic_mode(single_results, eps):
    sf = single_results[eps].shaping
    w_true, z_true = single_link_elastic_mode(eps)
    b_true = 1.0 / (eps * J_L * J_M)
    w, z, q, b = sf.omega_n[0], sf.zeta[0], sf.q[0], sf.b[0]
    print(f"eps={eps}: omega {w:.4f} vs {w_true:.4f} ({w / w_true - 1:+.2%}), zeta {z:.4f} vs {z_true:.4f} "
          f"({z / z_true - 1:+.1%}), b {b:.3f} vs {b_true:.3f} ({b / b_true - 1:+.1%}), q {q:.4g}")
    assert all(math.isfinite(v) for v in (w, z, q, b))
    assert w == pytest.approx(w_true, rel=0.02)       # measured <= 1.2 %
    assert z == pytest.approx(z_true, rel=0.15)       # measured <= 5 %
    assert b == pytest.approx(b_true, rel=0.10)       # measured <= 2.1 %
    assert q > 0
    spec = single_results[eps].spectra[0]
    assert spec.band[0] < spec.peak_hz < spec.band[1]
    assert spec.peak_hz == pytest.approx(w_true / (2 * np.pi), rel=0.03)
    assert spec.cutoff_hz < spec.peak_hz
    assert np.all(np.isfinite(spec.psd_hammer)) and np.all(np.isfinite(spec.psd_model))
    # the fitted model spectrum matches the measured one around the peak (log-spectrum fit)
    sel = (spec.f >= spec.band[0]) & (spec.f <= spec.band[1])
    ratio = spec.psd_model[sel] / spec.psd_hammer[sel]
    assert np.median(np.abs(np.log(ratio))) < 0.3


def test_stiffer_joint_identifies_faster_mode(single_results):
    w = [single_results[e].shaping.omega_n[0] for e in EPS_VALUES]
    b = [single_results[e].shaping.b[0] for e in EPS_VALUES]
    assert w[0] > w[1] > w[2] and b[0] > b[1] > b[2]
    # omega^2 ~ k (1/J_l + 1/J_m) + c/J_l: roughly 1/eps
    assert w[0] / w[2] == pytest.approx(single_link_elastic_mode(0.01)[0] / single_link_elastic_mode(0.05)[0],
                                        rel=0.03)


def test_two_link_identification_matches_elastic_modes(two_result):
    res, arm = two_result
    freqs = mujoco_elastic_frequencies(arm, np.zeros(2))
    elastic = np.sort(freqs[:2])
    got = np.sort(np.array(res.shaping.omega_n))
    print(f"two-link: omega_n {got} vs plant elastic modes {elastic} ({got / elastic - 1})")
    np.testing.assert_allclose(got, elastic, rtol=0.03)      # measured 1.2 %, 0.25 %
    assert freqs[2] < 0.5 * elastic[0]                       # the rest are the slow (rigid) modes
    for v in (*res.shaping.zeta, *res.shaping.q, *res.shaping.b):
        assert math.isfinite(v)
    assert min(res.shaping.q) > 0 and min(res.shaping.zeta) > 0
    # joint i's filter sits on the mode that deflects spring i the most: joint 1 the slower one
    assert res.shaping.omega_n[0] < res.shaping.omega_n[1]


# -- determinism -------------------------------------------------------------------------------------


def test_same_seed_same_result(single_results):
    again = run_identify(0.01, seed=0)
    assert again.shaping == single_results[0.01].shaping
    np.testing.assert_array_equal(again.spectra[0].psd_hammer, single_results[0.01].spectra[0].psd_hammer)


def test_different_seed_slightly_different(single_results):
    ref = single_results[0.01].shaping
    other = run_identify(0.01, seed=1).shaping
    assert other != ref
    assert other.omega_n[0] != ref.omega_n[0] or other.q[0] != ref.q[0]
    assert other.omega_n[0] == pytest.approx(ref.omega_n[0], rel=0.005)
    assert other.zeta[0] == pytest.approx(ref.zeta[0], rel=0.1)
    assert other.b[0] == pytest.approx(ref.b[0], rel=0.05)
    assert other.q[0] == pytest.approx(ref.q[0], rel=0.3)


# -- failures -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", ["damped", "noisy"])
def test_no_spectral_peak_raises(case):
    if case == "damped":
        kw = dict(overrides=ArmOverrides(eps=0.01, rotor_damping=200.0, link_damping=20.0))
    else:
        kw = dict(meas=MeasurementSpec(("theta",), 1.0))
    with pytest.raises(IdentificationError, match="no elastic spectral peak") as info:
        run_identify(0.01, duration=10.0, **kw)
    assert "\n" not in str(info.value) and "joint 1" in str(info.value)


def test_identification_needs_theta():
    with pytest.raises(IdentificationError, match="needs the link angle theta"):
        run_identify(0.01, meas=MeasurementSpec(("phi",), 1e-4))


def test_short_record_is_an_error_not_nan():
    # a record too short to resolve the peak: an IdentificationError, never NaN numbers
    with pytest.raises(IdentificationError, match="too few spectral lines.*lengthen identification.duration") as info:
        run_identify(0.01, duration=0.5)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("kw", [dict(hammer_impulse=0.0), dict(motor_impulse=-1.0), dict(duration=0.0),
                                dict(duration=float("nan")), dict(band=0.0), dict(band=1.0), dict(band=1.5),
                                dict(band=float("inf")), dict(seed=-1), dict(hammer_impulse=float("inf"))])
def test_invalid_identification_spec(kw):
    with pytest.raises(IdentificationError) as info:
        IdentificationSpec(**kw)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"identification.{next(iter(kw))}")


# -- the stochastic controller's shaping filter -----------------------------------------------------------


def _scenario(name):
    return Scenario(name, plant=ArmOverrides(eps=0.01), measurement=MEAS, duration=0.5)


def test_stochastic_uses_the_scenarios_identification(single_results):
    s = _scenario("ident-identify")
    ctrl = make_controller("stochastic")
    ep = run_episode(s, ctrl, 0)
    assert ep.status == "ok", ep.message
    ident = runtime_for(s).identification()
    assert ctrl.shaping[0] is ident.shaping
    # the same experiment as identify() on this plant (deterministic): the module fixture
    assert ident.shaping == single_results[0.01].shaping
    sf = ident.shaping
    np.testing.assert_allclose(ctrl.K_f[0], fast_gain(sf.Lambda_b, sf.Lambda_a, sf.B, ctrl.params.weights),
                               rtol=1e-12)
    assert ctrl.ekf.process.shaping[0] is sf
    # cached: a second episode does not repeat the experiment
    ctrl2 = make_controller("stochastic")
    run_episode(s, ctrl2, 1)
    assert ctrl2.shaping[0] is ident.shaping and runtime_for(s).identification() is ident
    # a given q replaces only the noise intensity
    ctrl3 = make_controller("stochastic", {"q": 3.5})
    assert run_episode(s, ctrl3, 0).status == "ok"
    assert ctrl3.shaping[0].q == (3.5,) and ctrl3.shaping[0].omega_n == sf.omega_n and ctrl3.shaping[0].b == sf.b


def test_stochastic_identify_without_experiment_is_parameter_error():
    nom = NominalModel.build("single_link")
    ctx = Context(nominal=nom, dt=1e-3, layout=MEAS.layout(1), n_joints=1, rng=np.random.default_rng(0),
                  n_steps=10, ref0=np.zeros((5, 1)), identify=None)
    with pytest.raises(ParameterError, match="needs the identification experiment"):
        make_controller("stochastic").reset(ctx)


def test_stochastic_nominal_shaping():
    with pytest.raises(ParameterError, match="shaping = 'nominal' needs q") as info:
        make_controller("stochastic", {"shaping": "nominal"})
    assert "\n" not in str(info.value)
    s = _scenario("ident-nominal")
    ctrl = make_controller("stochastic", {"shaping": "nominal", "q": 10.0})
    ep = run_episode(s, ctrl, 0)
    assert ep.status == "ok", ep.message
    k = 100.0
    assert ctrl.shaping[0].omega_n[0] == pytest.approx(math.sqrt(k * (1 / J_L + 1 / J_M)), rel=1e-9)
    assert ctrl.shaping[0].b[0] == pytest.approx(k / (J_L * J_M), rel=1e-9)
    assert ctrl.shaping[0].q == (10.0,)
    assert runtime_for(s)._identified is None          # no experiment was run


def test_stochastic_shaping_from_file(tmp_path):
    sf = ShapingFilter((18.5,), (0.05,), (40.0,), (75.0,))
    p = tmp_path / "identify.json"
    p.write_text(json.dumps(sf.to_dict()))
    s = _scenario("ident-file")
    ctrl = make_controller("stochastic", {"shaping": str(p)})
    ep = run_episode(s, ctrl, 0)
    assert ep.status == "ok", ep.message
    assert ctrl.shaping[0] == sf
    np.testing.assert_allclose(ctrl.K_f[0], fast_gain(sf.Lambda_b, sf.Lambda_a, sf.B, ctrl.params.weights), rtol=1e-12)
    assert runtime_for(s)._identified is None          # the file, not the experiment


@pytest.mark.parametrize("content,match", [
    (None, "identification file not found"),
    ("{not json", "not a readable JSON file"),
    ('{"omega_n": [18.5], "zeta": [0.05], "q": [40.0]}', "missing key 'b'"),
    ('{"omega_n": [18.5], "zeta": [0.05], "q": [-1.0], "b": [75.0]}', "must be > 0"),
    ('{"omega_n": [18.5, 40.0], "zeta": [0.05, 0.02], "q": [1.0, 1.0], "b": [75.0, 9.0]}', "2 joints"),
])
def test_stochastic_bad_file_is_recorded_error(tmp_path, content, match):
    p = tmp_path / "identify.json"
    if content is not None:
        p.write_text(content)
    ep = run_episode(_scenario("ident-badfile"), ControllerSpec("stochastic", (("shaping", str(p)),)), 0)
    assert ep.status == "error"
    assert "controller reset failed" in ep.message and match in ep.message
    if match != "2 joints":
        assert str(p) in ep.message
    assert "\n" not in ep.message and len(ep.t) == 0
