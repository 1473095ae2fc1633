"""Controllers: the slow law against the closed forms of Section V (corrected, see
docs/paper-errata.md), its physical reading as motor inverse dynamics, parameter and
registry errors, the fast LQR against scipy's CARE, short episodes of every built-in controller,
the information wall between controller and plant, and the closed-loop mechanism (an unstable
elastic mode under slow control alone, explained by a trace argument on an independent 4x4 model).

Single-link parameters (models/single_link.xml, corrected Section V):
J_l = 0.3, B_l = 0.36, c = m g l / 2 = 1.47, J_m = 4, B_m = 1.5, eps = 0.01 (k = 100).
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import sys
import textwrap
from importlib import metadata

import mujoco
import numpy as np
import pytest
import scipy.linalg

from flexbench.analysis import closed_loop_eigenvalues
from flexbench.arm import ArmOverrides
from flexbench.controllers import Context, Controller, make_controller, register, registry, resolve_controller
from flexbench.controllers import base as ctl_base
from flexbench.controllers.fast_law import FastWeights, ModalDamping, fast_closed_loop_poles, fast_gain
from flexbench.controllers.slow_law import SlowLaw as BatchSlowLaw
from flexbench.controllers.slow_law import check_hurwitz
from flexbench.errors import ParameterError, RegistryError
from flexbench.harness import run_episode, runtime_for
from flexbench.measurement import MeasurementSpec
from flexbench.nominal import NominalBatch, NominalModel
from flexbench.scenario import ControllerSpec, Scenario

from single_link_params import ALPHA0, ALPHA1, B_L, B_M, BETA0, C_G, J_L, J_M


# -- helpers ------------------------------------------------------------------------------------


class SlowLaw:
    """The batched slow law at B = 1 with per-episode shapes (arrays (n,), ref (5, n))."""

    def __init__(self, nominal, lp, lv, **kw):
        self.batch = BatchSlowLaw(NominalBatch([nominal]), lp, lv, **kw)

    def __call__(self, theta, theta_dot, ref):
        return self.batch(theta[None], theta_dot[None], ref[None])[0]

    @property
    def terms(self):
        t = self.batch.terms
        return dataclasses.replace(t, tau_s0=t.tau_s0[0], eps_tau_s1=t.eps_tau_s1[0], psi_s0=t.psi_s0[0], v=t.v[0])

    @property
    def J_l(self):
        return self.batch.J_l[0]

    @property
    def lp(self):
        return self.batch.lp

    def psi_s0_dot(self):
        return self.batch.psi_s0_dot()[0]


def error_derivs(e, e1, lp, lv):
    """e'', e''', e'''' along e'' = -lp e - lv e' (differentiated by hand)."""
    e2 = -lp * e - lv * e1
    e3 = -lp * e1 - lv * e2
    e4 = -lp * e2 - lv * e3
    return e2, e3, e4


def closed_form_single(th, thd, ref, lp, lv, eps):
    """tau_s0, psi_s0, psi_s0', eps tau_s1 of Section V (corrected), for one link."""
    e, e1 = th - ref[0], thd - ref[1]
    e2, e3, e4 = error_derivs(e, e1, lp, lv)
    v, v1, v2 = ref[2] + e2, ref[3] + e3, ref[4] + e4
    tau_s0 = (1.0 / BETA0) * (-ALPHA0 * thd - ALPHA1 * math.sin(th) + ref[2] - lp * e - lv * e1)
    psi = J_L * v + B_L * thd + C_G * math.sin(th)
    psi1 = J_L * v1 + B_L * v + C_G * math.cos(th) * thd
    psi2 = J_L * v2 + B_L * v1 + C_G * (math.cos(th) * v - math.sin(th) * thd**2)
    tau_s1 = B_M * psi1 + J_M * psi2
    return tau_s0, psi, psi1, eps * tau_s1


def make_context(nominal, channels=("theta",), noise=1e-4, dt=1e-3, ref0=None, identify=None):
    n = nominal.n
    layout = MeasurementSpec(tuple(channels), noise).layout(n)
    if ref0 is None:
        ref0 = np.zeros((5, n))
    return Context(nominal=nominal, dt=dt, layout=layout, n_joints=n, rng=np.random.default_rng(0),
                   n_steps=100, ref0=ref0, identify=identify)


# -- the slow law: closed forms -----------------------------------------------------------------


@pytest.mark.parametrize("lp,lv", [(16.0, 8.0), (25.0, 6.0), (4.0, 3.0)])
def test_slow_law_single_link_closed_form(single, lp, lv):
    rng = np.random.default_rng(int(lp * 10 + lv))
    law = SlowLaw(single, np.array([lp]), np.array([lv]))
    got, want = [], []
    for _ in range(25):
        th, thd = rng.uniform(-2.5, 2.5), rng.uniform(-2, 2)
        ref = rng.uniform(-1.5, 1.5, size=(5, 1))
        tau = law(np.array([th]), np.array([thd]), ref)
        tau_s0, psi, psi1, eps_tau_s1 = closed_form_single(th, thd, ref[:, 0], lp, lv, 0.01)
        t = law.terms
        # tau_s0, psi_s0 and v involve no differencing: exact to rounding
        assert t.tau_s0[0] == pytest.approx(tau_s0, rel=1e-12, abs=1e-12)
        assert t.psi_s0[0] == pytest.approx(psi, rel=1e-12, abs=1e-12)
        assert t.v[0] == pytest.approx(ref[2, 0] - lp * (th - ref[0, 0]) - lv * (thd - ref[1, 0]), rel=1e-13)
        got.append((t.eps_tau_s1[0], law.psi_s0_dot()[0], tau[0]))
        want.append((eps_tau_s1, psi1, tau_s0 + eps_tau_s1))
    got, want = np.array(got), np.array(want)
    # errors relative to the typical size (RMS) of each quantity over the samples: the O(h^2)
    # truncation of the law's central differences (h = 2e-4)
    rel = np.abs(got - want).max(axis=0) / np.sqrt((want**2).mean(axis=0))
    print(f"lp={lp} lv={lv}: rel err eps*tau_s1 {rel[0]:.1e}, psi_s0' {rel[1]:.1e}, total {rel[2]:.1e}")
    # measured: 1e-7 .. 1.6e-6 (lp = 25), scaling as h^2 (checked with h = 1e-3 ... 5e-5)
    assert rel[0] < 5e-6 and rel[1] < 1e-6 and rel[2] < 1e-7, rel


def test_slow_law_corrective_error_is_second_order_in_h(single):
    # The corrective term's error is the truncation of central differences: it shrinks as h^2.
    th, thd = np.array([0.7]), np.array([-0.4])
    ref = np.array([[0.2], [0.5], [-1.0], [2.0], [-3.0]])
    want = closed_form_single(0.7, -0.4, ref[:, 0], 16.0, 8.0, 0.01)[3]
    errs = []
    for h in (2e-3, 1e-3):
        law = SlowLaw(single, np.array([16.0]), np.array([8.0]), h=h)
        law(th, thd, ref)
        errs.append(abs(law.terms.eps_tau_s1[0] - want))
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.05)


def test_slow_law_without_corrective_is_tau_s0(single):
    rng = np.random.default_rng(3)
    full = SlowLaw(single, np.array([16.0]), np.array([8.0]))
    rigid = SlowLaw(single, np.array([16.0]), np.array([8.0]), corrective=False)
    for _ in range(5):
        th, thd, ref = rng.normal(size=1), rng.normal(size=1), rng.normal(size=(5, 1))
        full(th, thd, ref)
        assert rigid(th, thd, ref)[0] == pytest.approx(full.terms.tau_s0[0], rel=1e-14, abs=1e-14)




def _two_link_tau_s0_check(two, corrective, rtol):
    rng = np.random.default_rng(7)
    lp, lv = np.array([16.0, 25.0]), np.array([8.0, 10.0])
    law = SlowLaw(two, lp, lv, corrective=corrective)
    for _ in range(10):
        th, thd, ref = rng.uniform(-2, 2, 2), rng.uniform(-2, 2, 2), rng.uniform(-1, 1, (5, 2))
        tau = law(th, thd, ref)
        v = ref[2] - lp * (th - ref[0]) - lv * (thd - ref[1])
        J_l = two.link_inertia(th)
        n_bias = two.link_bias(th, thd)
        expected = (J_l + np.diag(two.J_m)) @ v + n_bias + two.B_m * thd
        assert np.all(np.isfinite(tau))
        np.testing.assert_allclose(law.terms.v, v, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(law.terms.tau_s0, expected, rtol=rtol, atol=rtol)
        np.testing.assert_allclose(law.terms.psi_s0, J_l @ v + n_bias, rtol=rtol, atol=rtol)
        np.testing.assert_allclose(law.J_l, J_l, rtol=max(rtol, 1e-13))
        # the rigid model's acceleration under tau_s0 is v (tau_s0 is its inverse dynamics)
        tol = max(10 * rtol, 1e-9)
        np.testing.assert_allclose(two.rigid_acceleration(th, thd, law.terms.tau_s0), v, rtol=tol, atol=tol)


def test_slow_law_two_link_tau_s0_rigid(two):
    _two_link_tau_s0_check(two, corrective=False, rtol=1e-11)


def test_slow_law_two_link_tau_s0_corrective_close(two):
    _two_link_tau_s0_check(two, corrective=True, rtol=1e-6)


def test_slow_law_two_link_tau_s0_corrective_exact(two):
    _two_link_tau_s0_check(two, corrective=True, rtol=1e-11)


@pytest.mark.parametrize("model", ["single_link", "two_link"])
@pytest.mark.parametrize("corrective", [True, False])
def test_batched_slow_law_rows_equal_one_episode_each(model, corrective):
    # A batch of three nominal models with different stiffness, masses and payload: each row equals
    # the law of that model alone (B = 1), to rounding.
    overrides = [ArmOverrides(eps=0.01), ArmOverrides(eps=0.02, link_mass=0.2 if model == "single_link" else 1.3),
                 ArmOverrides(eps=0.005, payload=0.1)]
    models = [NominalModel.build(model, o) for o in overrides]
    n = models[0].n
    lp, lv = np.full(n, 16.0), np.full(n, 8.0)
    batch = BatchSlowLaw(NominalBatch(models), lp, lv, corrective=corrective)
    singles = [BatchSlowLaw(NominalBatch([m]), lp, lv, corrective=corrective) for m in models]
    rng = np.random.default_rng(5)
    for _ in range(5):
        th, thd, ref = rng.normal(size=(3, n)), rng.normal(size=(3, n)), rng.normal(size=(3, 5, n))
        tau = batch(th, thd, ref)
        for b, law in enumerate(singles):
            one = law(th[b:b + 1], thd[b:b + 1], ref[b:b + 1])
            np.testing.assert_allclose(tau[b], one[0], rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(batch.terms.psi_s0[b], law.terms.psi_s0[0], rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(batch.J_l[b], law.J_l[0], rtol=1e-14)
    # and the rows differ: the three models are not the same arm
    assert np.abs(tau[0] - tau[1]).max() > 1e-6


@pytest.mark.parametrize("model", ["single_link", "two_link"])
def test_slow_law_on_path_is_the_law_at_zero_error(model):
    """on_path(ref) is the law at theta = theta_d, theta' = theta_d' bit for bit (e = 0, so the gains
    add exact zeros), and point_weights give psi_s0, psi_s0' and E tau_s1 from the points."""
    models = [NominalModel.build(model, ArmOverrides(eps=e)) for e in (0.01, 0.02)]
    n = models[0].n
    lp, lv = np.full(n, 16.0), np.full(n, 8.0)
    law, on_path = (BatchSlowLaw(NominalBatch(models), lp, lv) for _ in range(2))
    w = on_path.point_weights()
    rng = np.random.default_rng(3)
    for _ in range(5):
        ref = rng.uniform(-1, 1, (2, 5, n))
        tau = law(ref[:, 0], ref[:, 1], ref)
        np.testing.assert_array_equal(on_path.on_path(ref), tau)
        np.testing.assert_array_equal(on_path.terms.psi_s0, law.terms.psi_s0)
        np.testing.assert_array_equal(on_path.terms.eps_tau_s1, law.terms.eps_tau_s1)
        np.testing.assert_array_equal(on_path.psi_s0_dot(), law.psi_s0_dot())
        pts = on_path.points
        for key, value in (("psi_s0", law.terms.psi_s0), ("psi_s0_dot", law.psi_s0_dot()),
                           ("eps_tau_s1", law.terms.eps_tau_s1)):
            np.testing.assert_allclose((w[key] * pts).sum(axis=1), value, rtol=1e-12, atol=1e-9)


def _batch_vs_single(two, rtol):
    """The batched inverse dynamics (InverseDynamics: three copies of the arm in one mj_inverse, as
    the slow law calls it) against one NominalModel.link_torque call per state."""
    rng = np.random.default_rng(11)
    th, thd, thdd = rng.normal(size=(3, 2)), rng.normal(size=(3, 2)), rng.normal(size=(3, 2))
    out, J0 = np.zeros((1, 3, 2)), np.zeros((1, 2, 2))
    NominalBatch([two]).evaluator(3)(th[None], thd[None], thdd[None], out=out, inertia_out=J0)
    for k in range(3):
        np.testing.assert_allclose(out[0, k], two.link_torque(th[k], thd[k], thdd[k]), rtol=rtol, atol=rtol)
    np.testing.assert_allclose(J0[0], two.link_inertia(th[0]), rtol=rtol)


def test_batched_link_torque_close_to_single_calls(two):
    _batch_vs_single(two, rtol=1e-6)
    # and link_torque is J_l a + n
    rng = np.random.default_rng(12)
    th, thd, thdd = rng.normal(size=(3, 2))
    np.testing.assert_allclose(two.link_torque(th, thd, thdd),
                               two.link_inertia(th) @ thdd + two.link_bias(th, thd), rtol=1e-11)


def test_batched_link_torque_equals_single_calls_single_link(single):
    # the single link's parameters survive the 6-digit MJCF text exactly
    rng = np.random.default_rng(13)
    th, thd, thdd = rng.normal(size=(3, 1)), rng.normal(size=(3, 1)), rng.normal(size=(3, 1))
    out = NominalBatch([single]).evaluator(3)(th[None], thd[None], thdd[None])[0]
    for k in range(3):
        np.testing.assert_allclose(out[k], single.link_torque(th[k], thd[k], thdd[k]), rtol=1e-13, atol=1e-13)
        closed = J_L * thdd[k] + B_L * thd[k] + C_G * np.sin(th[k])
        np.testing.assert_allclose(out[k], closed, rtol=1e-12, atol=1e-12)


def test_batched_link_torque_equals_single_calls(two):
    _batch_vs_single(two, rtol=1e-12)


# -- the physical reading: motor inverse dynamics along the reduced closed loop -----------------


def _reduced_loop_path(n, lp, lv, t):
    """theta, theta', theta'' = v along e'' + lv e' + lp e = 0 for a smooth desired path, and the ref rows."""
    amp, w, ph = np.array([0.6, -0.4])[:n], np.array([1.3, 2.1])[:n], np.array([0.2, 1.0])[:n]
    ref = np.stack([amp * w**j * np.sin(w * t + ph + j * np.pi / 2) for j in range(5)])
    ref[0] += 0.3
    e0, e1_0 = np.array([0.2, -0.1])[:n], np.array([-0.3, 0.5])[:n]
    e, e1 = np.zeros(n), np.zeros(n)
    for i in range(n):
        Ae = np.array([[0.0, 1.0], [-lp[i], -lv[i]]])
        e[i], e1[i] = scipy.linalg.expm(Ae * t) @ np.array([e0[i], e1_0[i]])
    e2 = -lp * e - lv * e1
    return ref[0] + e, ref[1] + e1, ref[2] + e2, ref


@pytest.mark.parametrize("model", ["single_link", "two_link"])
def test_slow_control_is_motor_inverse_dynamics(model, single, two):
    nom = single if model == "single_link" else two
    n = nom.n
    lp, lv = np.full(n, 16.0), np.full(n, 8.0)
    law = SlowLaw(nom, lp, lv)
    d = 2e-3
    worst = 0.0
    for t0 in (0.0, 0.4, 1.1):
        ts = t0 + d * np.arange(-2, 3)
        phis = []
        for t in ts:
            th, thd, thdd, _ = _reduced_loop_path(n, lp, lv, t)
            psi = nom.link_torque(th, thd, thdd)         # the elastic torque that moves the links so
            phis.append(th + nom.eps * psi)              # phi = theta + E psi_s0
        phis = np.array(phis)
        phi1 = (phis[0] - 8 * phis[1] + 8 * phis[3] - phis[4]) / (12 * d)
        phi2 = (-phis[0] + 16 * phis[1] - 30 * phis[2] + 16 * phis[3] - phis[4]) / (12 * d**2)
        th, thd, thdd, ref = _reduced_loop_path(n, lp, lv, t0)
        psi = nom.link_torque(th, thd, thdd)
        motor = nom.J_m * phi2 + nom.B_m * phi1 + psi
        tau = law(th, thd, ref)
        corr = law.terms.eps_tau_s1
        err = np.abs(tau - motor) / np.maximum(np.abs(corr), 1e-2)
        worst = max(worst, float(err.max()))
        assert np.all(np.abs(corr) > 1e-3)      # the corrective part is really exercised
    print(f"{model}: |law - motor inverse dynamics| / |eps tau_s1| <= {worst:.1e}")
    assert worst < 1e-4, worst


# -- parameters -----------------------------------------------------------------------------------


@pytest.mark.parametrize("params", [{"lp": -1}, {"lp": 0.0}, {"lv": -2.0}, {"lv": 0},
                                    {"lp": float("nan")}, {"lv": float("nan")}, {"lp": float("inf")},
                                    {"lp": (16.0, -1.0), "lv": (8.0, 8.0)}])
@pytest.mark.parametrize("name", ["slow", "rigid", "composite", "stochastic"])
def test_non_hurwitz_gains_rejected(name, params):
    with pytest.raises(ParameterError) as info:
        make_controller(name, params)
    msg = str(info.value)
    assert "\n" not in msg and "Hurwitz" in msg and msg.startswith(f"params.{name}")


def test_check_hurwitz_directly():
    check_hurwitz(np.array([1e-3, 100.0]), np.array([1e-3, 1.0]))
    with pytest.raises(ParameterError, match="joint 2"):
        check_hurwitz(np.array([1.0, 1.0]), np.array([1.0, -1.0]))


def test_unknown_parameter_lists_allowed():
    with pytest.raises(ParameterError) as info:
        make_controller("slow", {"kp": 3.0})
    msg = str(info.value)
    assert "\n" not in msg and "'kp'" in msg
    for f in ("lp", "lv", "accel_noise", "jacobian_period"):
        assert f in msg


@pytest.mark.parametrize("params", [{"lp": "16"}, {"lp": True}, {"lv": [8.0, "x"]}, {"jacobian_period": 2.5},
                                    {"jacobian_period": 1.5}, {"accel_noise": -1.0}, {"jacobian_period": 0}])
def test_wrong_types_and_values_rejected(params):
    with pytest.raises(ParameterError) as info:
        make_controller("slow", params)
    assert "\n" not in str(info.value)


def test_mismatched_tuple_lengths_rejected_at_make():
    with pytest.raises(ParameterError, match="lp has 2 values and lv 3"):
        make_controller("slow", {"lp": [16.0, 16.0], "lv": [8.0, 8.0, 8.0]})


def test_per_joint_tuple_of_wrong_length_fails_at_reset(single, two):
    ctrl = make_controller("slow", {"lp": [16.0, 20.0], "lv": [8.0, 9.0]})
    with pytest.raises(ParameterError, match="lp: 2 values for a model with 1 joints"):
        ctrl.reset(make_context(single))
    # and it works on a two-link arm
    ctrl.reset(make_context(two))
    np.testing.assert_array_equal(ctrl.law.lp, [16.0, 20.0])
    # through the harness, a reset failure is a recorded outcome
    s = Scenario("badtuple", duration=0.05)
    ep = run_episode(s, ControllerSpec("slow", (("lp", (16.0, 20.0)), ("lv", (8.0, 9.0)))), 0)
    assert ep.status == "error" and "lp: 2 values" in ep.message


# -- registry ---------------------------------------------------------------------------------------


def test_registry_has_builtins():
    reg = registry()
    for name in ("rigid", "slow", "composite", "stochastic", "pd-gravity"):
        assert name in reg and issubclass(reg[name], Controller)
        assert reg[name].name == name
        assert resolve_controller(name) is reg[name]


def test_unknown_name_lists_names():
    with pytest.raises(RegistryError) as info:
        resolve_controller("no-such-controller")
    msg = str(info.value)
    assert "\n" not in msg and "'no-such-controller'" in msg
    for name in ("rigid", "slow", "composite", "stochastic", "pd-gravity"):
        assert name in msg
    assert isinstance(info.value, LookupError)
    assert not msg.startswith('"')      # not KeyError-style quoted


def test_duplicate_register_rejected():
    class Another(Controller):
        def reset(self, context):
            pass

        def step(self, t, y, ref):
            return np.zeros(1)

    before = dict(ctl_base._REGISTRY)
    with pytest.raises(RegistryError, match="'slow' is already registered"):
        register("slow")(Another)
    with pytest.raises(RegistryError, match="not a flexbench Controller"):
        register("zz-not-a-controller")(int)
    assert ctl_base._REGISTRY == before
    # re-registering the same class under its own name is allowed (idempotent import)
    assert register("slow")(before["slow"]) is before["slow"]


PLUGIN_SRC = textwrap.dedent('''
    import numpy as np
    from flexbench.controllers import Controller

    class HoldController(Controller):
        """Holds the start pose with the gravity torque of the nominal model."""
        requires = ("theta",)

        def reset(self, context):
            self.check_channels(context.layout)
            self.g = context.nominal.gravity(context.ref0[0])

        def step(self, t, y, ref):
            return self.g

    class NotAController:
        pass

    NUMBER = 3
''')


@pytest.fixture
def plugin(tmp_path, monkeypatch, request):
    name = f"fb_plugin_{request.node.name.split('[')[0]}"
    (tmp_path / f"{name}.py").write_text(PLUGIN_SRC)
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    yield name
    sys.modules.pop(name, None)


def test_import_path_controller(plugin):
    cls = resolve_controller(f"{plugin}:HoldController")
    assert issubclass(cls, Controller) and cls.__name__ == "HoldController"
    assert cls.name == f"{plugin}:HoldController"
    ctrl = make_controller(f"{plugin}:HoldController")
    ep = run_episode(Scenario("plugin", duration=0.2), ctrl, 0)
    assert ep.status == "ok", ep.message
    # held at the start pose
    assert np.abs(ep.theta).max() < 1e-6


@pytest.mark.parametrize("attr,match", [("Missing", "has no attribute 'Missing'"),
                                        ("NotAController", "not a flexbench Controller subclass"),
                                        ("NUMBER", "not a flexbench Controller subclass")])
def test_bad_import_path_attribute(plugin, attr, match):
    with pytest.raises(RegistryError, match=match) as info:
        resolve_controller(f"{plugin}:{attr}")
    assert "\n" not in str(info.value)


def test_bad_import_path_module():
    with pytest.raises(RegistryError, match="cannot import module 'fb_no_such_module_xyz'") as info:
        make_controller("fb_no_such_module_xyz:Foo")
    assert "\n" not in str(info.value) and "ModuleNotFoundError" in str(info.value)


def test_import_path_module_that_raises(tmp_path, monkeypatch):
    (tmp_path / "fb_broken_mod.py").write_text("raise RuntimeError('boom at import')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    try:
        with pytest.raises(RegistryError, match="RuntimeError: boom at import") as info:
            resolve_controller("fb_broken_mod:X")
        assert "\n" not in str(info.value)
    finally:
        sys.modules.pop("fb_broken_mod", None)


def test_entry_point_found_through_dist_info(plugin, tmp_path):
    dist = tmp_path / "fb_plugin_dist-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fb-plugin-dist\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[flexbench.controllers]\n"
        f"hold-ep = {plugin}:HoldController\n"
        f"broken-ep = {plugin}:NotAController\n")
    importlib.invalidate_caches()
    eps = {ep.name for ep in metadata.entry_points(group="flexbench.controllers")}
    assert {"hold-ep", "broken-ep"} <= eps
    reg = registry()
    assert "hold-ep" in reg and reg["hold-ep"].__name__ == "HoldController"
    assert "broken-ep" not in reg      # skipped, not raised
    assert resolve_controller("hold-ep").__name__ == "HoldController"
    ctrl = make_controller("hold-ep")
    assert run_episode(Scenario("ep", duration=0.1), ctrl, 0).status == "ok"
    with pytest.raises(RegistryError, match="not a flexbench Controller subclass"):
        resolve_controller("broken-ep")
    with pytest.raises(RegistryError) as info:
        resolve_controller("nope-ep")
    assert "hold-ep" in str(info.value)         # entry-point names are listed as allowed


def _write_missing_module_entry_point(tmp_path):
    dist = tmp_path / "fb_broken_dist-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fb-broken-dist\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[flexbench.controllers]\nmissing-ep = fb_no_such_module_abc:Thing\n")
    importlib.invalidate_caches()


def test_entry_point_that_fails_to_import_resolves_to_registry_error(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    _write_missing_module_entry_point(tmp_path)
    with pytest.raises(RegistryError, match="entry point 'fb_no_such_module_abc:Thing' fails to load") as info:
        resolve_controller("missing-ep")
    assert "\n" not in str(info.value) and "ModuleNotFoundError" in str(info.value)


def test_registry_survives_entry_point_that_fails_to_import(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    _write_missing_module_entry_point(tmp_path)
    reg = registry()
    assert "missing-ep" not in reg and "slow" in reg


def test_entry_point_via_monkeypatched_metadata(plugin, monkeypatch):
    ep = metadata.EntryPoint(name="mp-ep", value=f"{plugin}:HoldController", group="flexbench.controllers")
    calls = []

    def fake(**kw):
        calls.append(kw)
        return metadata.EntryPoints([ep]) if kw.get("group") == "flexbench.controllers" else metadata.EntryPoints([])

    monkeypatch.setattr(metadata, "entry_points", fake)
    assert "mp-ep" in registry()
    assert resolve_controller("mp-ep").__name__ == "HoldController"
    assert all(c == {"group": "flexbench.controllers"} for c in calls)


# -- the fast LQR -----------------------------------------------------------------------------------


def _care_gain(A_b, A_a, B, w):
    n = A_b.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-A_b, -A_a]])
    Bf = np.vstack([np.zeros((n, n)), B])
    Q = np.diag(np.r_[np.full(n, w.q_xi), np.full(n, w.q_xi_dot)])
    R = np.eye(n) * w.r
    P = scipy.linalg.solve_continuous_are(A, Bf, Q, R)
    return np.linalg.solve(R, Bf.T @ P), A, Bf


@pytest.mark.parametrize("weights", [FastWeights(0.0, 0.1, 1.0), FastWeights(1.0, 0.5, 0.01),
                                     FastWeights(3.0, 0.0, 2.0)])
@pytest.mark.parametrize("which", ["single", "two", "random"])
def test_fast_gain_matches_scipy_care(single, two, which, weights):
    if which == "random":
        rng = np.random.default_rng(5)
        M = rng.normal(size=(3, 3))
        A_b = M @ M.T + 3 * np.eye(3)
        A_a = np.diag(rng.uniform(0.1, 1.0, 3))
        B = rng.normal(size=(3, 3)) + 2 * np.eye(3)
    else:
        nom = single if which == "single" else two
        A_b, A_a, B = nom.fast_subsystem(np.zeros(nom.n))
    K = fast_gain(A_b, A_a, B, weights)
    K_ref, A, Bf = _care_gain(A_b, A_a, B, weights)
    np.testing.assert_allclose(K, K_ref, rtol=1e-6, atol=1e-9 * np.abs(K_ref).max())
    poles = fast_closed_loop_poles(A_b, A_a, B, K)
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(np.linalg.eigvals(A - Bf @ K)), rtol=1e-9)
    assert np.all(poles.real < 0)


@pytest.mark.parametrize("weights", [FastWeights(1.0, 0.5, 0.01), ModalDamping(0.7, 0.01)])
@pytest.mark.parametrize("which", ["single", "two"])
def test_fast_gain_is_python_controls_lqr_bit_for_bit(single, two, which, weights):
    # fast_gain does python-control's lqr without importing it: the same bits as lqr without slycot
    control = pytest.importorskip("control")
    if control.slycot_check():
        pytest.skip("python-control uses slycot here, not SciPy's Riccati solver")
    nom = single if which == "single" else two
    A_b, A_a, B = nom.fast_subsystem(np.zeros(nom.n))
    n = nom.n
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-A_b, -A_a]])
    Bf = np.vstack([np.zeros((n, n)), B])
    K_ref, _, _ = control.lqr(A, Bf, *weights.matrices(A_b, A_a, B))
    assert np.array_equal(fast_gain(A_b, A_a, B, weights), np.asarray(K_ref))


def test_fast_subsystem_single_link_closed_form(single):
    A_b, A_a, B = single.fast_subsystem(np.zeros(1))
    k = 100.0
    assert A_b[0, 0] == pytest.approx(k * (1 / J_L + 1 / J_M), rel=1e-12)
    assert A_a[0, 0] == pytest.approx(B_M / J_M, rel=1e-12)
    assert B[0, 0] == pytest.approx(k / (J_L * J_M), rel=1e-12)


# -- episodes ------------------------------------------------------------------------------------------


SCEN = Scenario("ctl-short", plant=ArmOverrides(eps=0.01), duration=1.0,
                measurement=MeasurementSpec(("theta", "phi"), 1e-4))


@pytest.fixture(scope="module")
def episodes():
    return {name: run_episode(SCEN, name, 0) for name in ("rigid", "slow", "composite", "stochastic", "pd-gravity")}


@pytest.mark.parametrize("name", ["rigid", "slow", "composite", "stochastic", "pd-gravity"])
def test_builtin_controller_short_episode(episodes, name):
    ep = episodes[name]
    assert ep.status == "ok", ep.message
    assert len(ep.t) == 1000
    assert np.all(np.isfinite(ep.tau)) and np.all(np.isfinite(ep.theta))
    # the arm follows the start of the path (pd-gravity regulates to theta_d(t) and lags by design)
    assert np.abs(ep.e).max() < (0.5 if name == "pd-gravity" else 0.2)
    assert ep.y_labels == ["theta1", "phi1"]


def test_rigid_is_slow_without_corrective(episodes):
    rig, slo = episodes["rigid"], episodes["slow"]
    np.testing.assert_array_equal(rig.telemetry["eps_tau_s1"], 0.0)
    np.testing.assert_allclose(rig.tau_cmd, rig.telemetry["tau_s0"], rtol=0, atol=0)
    np.testing.assert_allclose(slo.tau_cmd, slo.telemetry["tau_s0"] + slo.telemetry["eps_tau_s1"], rtol=1e-12,
                               atol=1e-12)
    assert np.abs(slo.telemetry["eps_tau_s1"]).max() > 1e-3
    # same measurement, same estimate at t = 0: the rigid torque is the slow law's tau_s0
    assert rig.tau_cmd[0, 0] == pytest.approx(slo.telemetry["tau_s0"][0, 0], rel=1e-12, abs=1e-12)


class _Spy(Controller):
    def reset(self, context):
        self.context = context
        self.g = context.nominal.gravity(context.ref0[0])

    def step(self, t, y, ref):
        return self.g


def _walk(obj, depth, seen):
    """Every object reachable through public (non-dunder) attributes, dataclass fields and containers."""
    if id(obj) in seen or depth < 0:
        return
    seen[id(obj)] = obj
    if isinstance(obj, (str, bytes, int, float, bool, np.ndarray, type(None))):
        return
    children = []
    if isinstance(obj, dict):
        children = list(obj.values())
    elif isinstance(obj, (list, tuple, set)):
        children = list(obj)
    elif not isinstance(obj, (mujoco.MjModel, mujoco.MjData)):
        for name in dir(obj):
            if name.startswith("__"):
                continue
            try:
                children.append(getattr(obj, name))
            except Exception:  # noqa: BLE001
                continue
    for c in children:
        _walk(c, depth - 1, seen)


def test_controller_never_gets_the_plant():
    s = Scenario("wall", plant=ArmOverrides(eps=0.01), nominal=ArmOverrides(eps=0.015), duration=0.2)
    spy = _Spy()
    ep = run_episode(s, spy, 0)
    assert ep.status == "ok", ep.message
    ctx = spy.context
    rt = runtime_for(s)
    assert {f.name for f in dataclasses.fields(Context)} == {"nominal", "dt", "layout", "n_joints", "rng",
                                                             "n_steps", "ref0", "identify"}
    assert ctx.nominal.model is not rt.plant.model and ctx.nominal.model is not rt.plant_arm.model
    # the assumed stiffness, not the true one
    np.testing.assert_allclose(ctx.nominal.K, 1 / 0.015)
    np.testing.assert_allclose(rt.plant_arm.stiffness, 100.0)
    assert not np.allclose(ctx.nominal.K, rt.plant_arm.stiffness)
    seen = {}
    _walk(ctx, 4, seen)
    objs = list(seen.values())
    assert not any(o is rt.plant.data or o is rt.plant.model or o is rt.plant for o in objs)
    assert not any(type(o).__name__ in ("Plant", "ScenarioRuntime") for o in objs)
    # the reference handed over is a copy
    assert not np.shares_memory(ctx.ref0, rt.ref)


# -- closed-loop mechanism ----------------------------------------------------------------------------


def linear_plant(eps, c=C_G):
    """x = [theta, theta', phi, phi'] at rest hanging down: the single-link ODE linearised by hand."""
    k = 1.0 / eps
    A = np.array([[0, 1, 0, 0],
                  [-(c + k) / J_L, -B_L / J_L, k / J_L, 0],
                  [0, 0, 0, 1],
                  [k / J_M, 0, -k / J_M, -B_M / J_M]], dtype=float)
    B = np.array([0, 0, 0, 1 / J_M])
    return A, B


def slow_gain_closed_form(lp, lv, eps, corrective=True):
    """tau = g_e e + g_de e' of the slow law linearised at rest (theta_d = 0, c sin th -> c th)."""
    # linear functionals as (coef of e, coef of e')
    e, e1 = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    e2, e3, e4 = error_derivs(e, e1, lp, lv)
    v, v1, v2 = e2, e3, e4
    tau_s0 = (J_L + J_M) * v + (B_L + B_M) * e1 + C_G * e
    psi1 = J_L * v1 + B_L * v + C_G * e1
    psi2 = J_L * v2 + B_L * v1 + C_G * v
    return tau_s0 + (eps * (B_M * psi1 + J_M * psi2) if corrective else 0.0)


def slow_gain_numeric(nom, lp, lv, corrective=True, h=1e-6):
    law = SlowLaw(nom, np.array([lp]), np.array([lv]), corrective=corrective)
    ref = np.zeros((5, 1))
    g = []
    for dx in (np.array([h, 0.0]), np.array([0.0, h])):
        tp = law(dx[:1], dx[1:], ref)[0]
        tm = law(-dx[:1], -dx[1:], ref)[0]
        g.append((tp - tm) / (2 * h))
    return np.array(g)


def test_slow_law_linearisation_matches_closed_form(single):
    for lp, lv in ((16.0, 8.0), (9.0, 2.0)):
        np.testing.assert_allclose(slow_gain_numeric(single, lp, lv), slow_gain_closed_form(lp, lv, 0.01), rtol=1e-6)
        np.testing.assert_allclose(slow_gain_numeric(single, lp, lv, corrective=False),
                                   slow_gain_closed_form(lp, lv, 0.01, corrective=False), rtol=1e-7)


def test_plant_linearisation_matches_mujoco():
    """The hand-linearised 4x4 model is the plant (finite differences of MuJoCo's qacc)."""
    rt = runtime_for(SCEN)
    arm = rt.plant_arm
    m = arm.model
    d = mujoco.MjData(m)
    A_mj = np.zeros((4, 4))

    def acc(x):
        d.qpos[arm.theta_qpos[0]], d.qvel[arm.theta_dof[0]] = x[0], x[1]
        d.qpos[arm.phi_qpos[0]], d.qvel[arm.phi_dof[0]] = x[2], x[3]
        mujoco.mj_forward(m, d)
        return np.array([x[1], d.qacc[arm.theta_dof[0]], x[3], d.qacc[arm.phi_dof[0]]])

    h = 1e-6
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        A_mj[:, j] = (acc(e) - acc(-e)) / (2 * h)
    A, _ = linear_plant(0.01)
    np.testing.assert_allclose(A_mj, A, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("lp,lv", [(16.0, 8.0), (100.0, 20.0), (1.0, 0.5), (36.0, 3.0)])
@pytest.mark.parametrize("corrective", [True, False])
def test_trace_invariant_under_exact_state_slow_feedback(single, lp, lv, corrective):
    """The slow law feeds back theta and theta' only into the phi'' row: the closed loop's trace, the
    sum of its eigenvalues, is -B_l/J_l - B_m/J_m whatever the gains, so pulling the slow poles left
    pushes the elastic pair right."""
    A, B = linear_plant(0.01)
    g = slow_gain_numeric(single, lp, lv, corrective)
    A_cl = A + np.outer(B, [g[0], g[1], 0.0, 0.0])
    lam = np.linalg.eigvals(A_cl)
    print(f"lp={lp} lv={lv} corrective={corrective}: eig {np.round(lam, 3)} sum {lam.sum().real:.6f}")
    assert lam.sum().real == pytest.approx(-B_L / J_L - B_M / J_M, rel=1e-9)
    assert abs(lam.sum().imag) < 1e-9
    if corrective:
        # with E tau_s1 the slow poles are the reduced loop's s^2 + lv s + lp (to high order), so the
        # elastic pair's real part is (lv - B_l/J_l - B_m/J_m) / 2: unstable whenever lv > 1.575 1/s
        fast = lam[np.argsort(-np.abs(lam))[:2]]
        slow = lam[np.argsort(-np.abs(lam))[2:]]
        roots = np.roots([1.0, lv, lp])
        for r in roots:
            assert np.abs(slow - r).min() < 0.01 * abs(r)
        np.testing.assert_allclose(fast.real, (lv - B_L / J_L - B_M / J_M) / 2, atol=1e-3)


def test_slow_only_loop_has_unstable_elastic_mode(single):
    # own model, exact state: the elastic pair sits in the right half-plane
    A, B = linear_plant(0.01)
    A_cl = A + np.outer(B, [*slow_gain_numeric(single, 16.0, 8.0), 0.0, 0.0])
    lam = np.linalg.eigvals(A_cl)
    fast = lam[np.abs(lam.imag) > 10]
    slow = lam[np.abs(lam.imag) <= 10]
    assert len(fast) == 2 and np.all(fast.real > 0)
    assert np.abs(fast.imag).max() == pytest.approx(19.0, rel=0.1)
    np.testing.assert_allclose(np.sort(slow.real), [-4.0, -4.0], atol=0.6)
    # flexbench's sampled-data loop with the estimator agrees
    lam_fb = closed_loop_eigenvalues(SCEN, ControllerSpec("slow", (("lp", 16.0), ("lv", 8.0))))
    top = lam_fb[0]
    assert top.real > 0 and abs(abs(top.imag) - 19.0) < 2.0
    assert top.real == pytest.approx(fast.real.max(), abs=1.0)
    slow_fb = lam_fb[(np.abs(lam_fb.imag) < 1e-6) | (np.abs(lam_fb + 4) < 1.0)]
    slow_fb = slow_fb[np.abs(slow_fb) < 10]
    assert len(slow_fb) == 2 and np.all(np.abs(slow_fb + 4.0) < 0.6)


def test_composite_default_weights_stable_at_eps_001():
    lam = closed_loop_eigenvalues(SCEN, ControllerSpec("composite"))
    assert lam[0].real < 0, lam[:4]
    # the slow poles stay near the reduced loop's -4, -4
    slow = lam[np.abs(lam) < 6]
    assert len(slow) == 2 and np.all(np.abs(slow + 4.0) < 0.6)


def test_pd_gravity_requires_phi():
    s = Scenario("theta-only", duration=0.1, measurement=MeasurementSpec(("theta",), 1e-4))
    ep = run_episode(s, "pd-gravity", 0)
    assert ep.status == "error"
    assert "phi" in ep.message and "pd-gravity" in ep.message
    with pytest.raises(ParameterError, match="needs the measurement channel"):
        make_controller("pd-gravity").reset(make_context(NominalModel.build("single_link")))


def test_inverse_dynamics_in_groups_gives_the_bits_of_one_model(two, monkeypatch):
    """Above MAX_COPIES copies the models are evaluated in groups (composing thousands of copies
    would take most of an hour: a batch of 64 Panda episodes' Jacobians); every row is the same bits
    as in one compiled model, inertia included."""
    import flexbench.nominal as nominal

    rng = np.random.default_rng(17)
    B, k = 5, 3
    th, thd, thdd = (rng.normal(size=(B, k, 2)) for _ in range(3))
    results = []
    for cap in (10_000, 4, 7):                         # one model; one model per group; two per group
        monkeypatch.setattr(nominal, "MAX_COPIES", cap)
        ev = NominalBatch([two] * B).evaluator(k)
        assert len(ev.parts) == {10_000: 1, 4: 5, 7: 3}[cap]
        J = np.zeros((B, 2, 2))
        results.append((ev(th, thd, thdd, inertia_out=J), J))
    for f, J in results[1:]:
        assert np.array_equal(f, results[0][0]) and np.array_equal(J, results[0][1])
