"""``input-shaping`` (Singer & Seering 1990) against independent math.

* The shapers on a second-order plant ``x'' + 2 zeta omega x' + omega^2 x = omega^2 r(t)``, solved by an
  accurate ODE solver (scipy DOP853, tolerances 1e-12), with r the shaped unit step: ZV leaves no
  residual vibration at the design frequency, ZVD also no sensitivity to it (the derivative of the
  residual with respect to omega vanishes there), the amplitudes sum to one, and Singer's closed form
  of the residual vibration agrees with the ODE off the design frequency.
* The controller's shaped reference against the convolution sum_p A_p theta_d(t - t_p) computed from the
  analytic path at the exact (sub-sample) delays, and its derivative rows against central differences
  of its theta_d row; a shaped step whose delays are whole periods drives the ODE plant to rest.
* In MuJoCo, around ``pd-gravity`` with the mode identified on the real single link: the elastic mode's
  residual amplitude (its modal coordinate from an independent linear model of the closed loop) is cut
  by more than 10x; the metrics stay against the unshaped path.
* Batch = per-episode (inner batched and inner per-episode), defaults that work, bad parameters.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.integrate

from flexbench.arm import ArmOverrides
from flexbench.controllers import Context, Controller, make_controller
from flexbench.controllers.input_shaping import (
    InputShapingController,
    cascade_impulses,
    hermite_weights,
    joint_modes,
    residual_vibration,
    shaper_impulses,
)
from flexbench.errors import IdentificationError, ParameterError
from flexbench.estimation import ShapingFilter
from flexbench.harness import run_episode, runtime_for
from flexbench.identify import IdentificationSpec
from flexbench.measurement import MeasurementSpec
from flexbench.metrics import episode_metrics, residual_oscillation
from flexbench.move_needs import move_needs
from flexbench.nominal import NominalModel
from flexbench.reference import ReferenceSpec, rest_to_rest_polynomial, sample_reference
from flexbench.scenario import ControllerSpec, Scenario

from single_link_params import B_L, B_M, C_G, J_L, J_M

ALL_CHANNELS = ("theta", "phi", "theta_dot", "phi_dot", "tau_j", "tau_j_dot")
#: A shorter hammer test than the default 60 s (the fit needs ~20 s of the decaying vibration).
QUICK_ID = IdentificationSpec(duration=20.0)


# -- helpers ----------------------------------------------------------------------------------------


def make_context(nominal, n_steps, channels=("theta", "phi"), ref0=None, identify=None, dt=1e-3):
    n = nominal.n
    layout = MeasurementSpec(tuple(channels), 1e-4).layout(n)
    return Context(nominal=nominal, dt=dt, layout=layout, n_joints=n, rng=np.random.default_rng(0),
                   n_steps=n_steps, ref0=np.zeros((5, n)) if ref0 is None else ref0, identify=identify)


@dataclasses.dataclass(frozen=True)
class _PlainPDParams:
    kp: float = 100.0
    kd: float = 40.0

    def __post_init__(self):
        if not self.kp > 0:
            raise ParameterError(f"kp = {self.kp!r}: must be > 0")


class PlainPD(Controller):
    """A plain per-episode controller (not a BatchController): motor PD with a dirty derivative of phi,
    recording the references it is given."""

    Params = _PlainPDParams
    requires = ("phi",)

    def reset(self, context):
        self.dt = context.dt
        self.phi_index = context.layout.slice("phi")
        self.phi_prev = np.array(context.ref0[0])
        self.rate = np.zeros(context.n_joints)
        self.refs = []
        self.tm = self.declare_telemetry(rate=context.n_joints)

    def step(self, t, y, ref):
        phi = y[self.phi_index]
        self.rate += 0.2 * ((phi - self.phi_prev) / self.dt - self.rate)
        self.phi_prev = phi.copy()
        self.refs.append(np.array(ref))
        self.tm.rate[:] = self.rate
        return self.params.kp * (ref[0] - phi) - self.params.kd * self.rate


def second_order_state(amplitudes, times, omega, zeta):
    """x, x' of ``x'' + 2 zeta omega x' + omega^2 x = omega^2 r``, r = sum A_p H(t - t_p), at the last
    impulse (from rest at 0), by DOP853 between the impulses."""
    order = np.argsort(times)
    A, T = np.asarray(amplitudes)[order], np.asarray(times)[order]
    x = np.zeros(2)
    r = 0.0
    for p in range(len(T)):
        r += A[p]
        if p + 1 < len(T) and T[p + 1] > T[p]:
            sol = scipy.integrate.solve_ivp(
                lambda t, s, r=r: [s[1], omega**2 * (r - s[0]) - 2 * zeta * omega * s[1]],
                (T[p], T[p + 1]), x, method="DOP853", rtol=1e-12, atol=1e-14)
            x = sol.y[:, -1]
    return x, r


def ode_residual(amplitudes, times, omega, zeta):
    """Amplitude of the free vibration about 1 at the last impulse t_P of the shaped step, relative to
    that of an unshaped unit step applied at t_P (Singer & Seering's percentage vibration V, from the
    ODE), and the residual state rho = (x - 1, x'/omega_d) at t_P."""
    (x, v), r = second_order_state(amplitudes, times, omega, zeta)
    assert r == pytest.approx(1.0, abs=1e-14)
    sigma, wd = zeta * omega, omega * math.sqrt(1 - zeta**2)
    x0 = x - 1.0
    amp = math.hypot(x0, (v + sigma * x0) / wd)
    unshaped = 1.0 / math.sqrt(1 - zeta**2)           # the step's own vibration as it is applied
    return amp / unshaped, np.array([x0, v / wd])


# -- the shapers on a second-order plant ------------------------------------------------------------


@pytest.mark.parametrize("shaper", ["zv", "zvd"])
@pytest.mark.parametrize("omega,zeta", [(19.05, 0.03), (12.7, 0.0), (40.0, 0.3)])
def test_amplitudes_sum_to_one_and_times(shaper, omega, zeta):
    A, t = shaper_impulses(shaper, omega, zeta)
    assert A.sum() == pytest.approx(1.0, abs=1e-15)
    assert np.all(A > 0)
    half = math.pi / (omega * math.sqrt(1 - zeta**2))
    np.testing.assert_allclose(t, half * np.arange(len(A)), rtol=1e-15)
    K = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert A[1] / A[0] == pytest.approx(K if shaper == "zv" else 2 * K, rel=1e-14)
    Ac, tc = cascade_impulses([(A, t), shaper_impulses(shaper, 2.0 * omega, zeta)])
    assert Ac.sum() == pytest.approx(1.0, abs=1e-15) and len(Ac) == len(A) ** 2


@pytest.mark.parametrize("shaper", ["zv", "zvd"])
@pytest.mark.parametrize("omega,zeta", [(19.05, 0.03), (12.7, 0.0), (40.0, 0.3)])
def test_shaped_step_leaves_no_residual_vibration_at_design(shaper, omega, zeta):
    A, t = shaper_impulses(shaper, omega, zeta)
    V, rho = ode_residual(A, t, omega, zeta)
    V_unshaped, _ = ode_residual(np.ones(1), np.zeros(1), omega, zeta)
    print(f"{shaper} w={omega} z={zeta}: residual {V:.1e} (unshaped {V_unshaped:.3f})")
    assert V_unshaped == pytest.approx(1.0, rel=1e-9)
    assert V < 1e-9


@pytest.mark.parametrize("omega,zeta", [(19.05, 0.03), (12.7, 0.0), (40.0, 0.3)])
def test_zvd_has_zero_sensitivity_to_the_frequency(omega, zeta):
    # The plant's frequency moves, the shaper's does not: d(rho)/d(omega) at the design omega by central
    # differences of the ODE's residual state rho = (x - 1, x'/omega_d) at the last impulse.
    h = 1e-4 * omega
    slopes = {}
    for shaper in ("zv", "zvd"):
        A, t = shaper_impulses(shaper, omega, zeta)
        plus, minus = (ode_residual(A, t, omega + s, zeta)[1] for s in (h, -h))
        slopes[shaper] = np.linalg.norm(plus - minus) / (2 * h) * omega      # d rho / d ln(omega)
        # one-sided: the residual amplitude grows linearly (ZV) or quadratically (ZVD) off the design
        V1, V2 = (ode_residual(A, t, omega * (1 + d), zeta)[0] for d in (1e-2, 1e-3))
        slopes[shaper + " ratio"] = V1 / V2
    print(slopes)
    assert slopes["zv"] > 0.5                  # ZV: pi/2 per unit relative frequency error at zeta = 0
    assert slopes["zvd"] < 1e-6
    assert slopes["zv ratio"] == pytest.approx(10.0, rel=0.05)
    assert slopes["zvd ratio"] == pytest.approx(100.0, rel=0.05)


@pytest.mark.parametrize("shaper", ["zv", "zvd"])
def test_closed_form_residual_vibration_matches_the_ode(shaper):
    A, t = shaper_impulses(shaper, 19.05, 0.03)
    for omega, zeta in [(18.9, 0.047), (15.0, 0.03), (25.0, 0.1)]:
        assert residual_vibration(A, t, omega, zeta) == pytest.approx(ode_residual(A, t, omega, zeta)[0],
                                                                      rel=1e-8, abs=1e-12)
    assert residual_vibration(A, t, 19.05, 0.03) < 1e-14


def test_bad_modes_rejected():
    for omega, zeta, match in [(-1.0, 0.1, "omega"), (10.0, 1.0, "zeta"), (10.0, -0.1, "zeta"),
                               (math.nan, 0.1, "omega")]:
        with pytest.raises(ParameterError, match=match):
            shaper_impulses("zv", omega, zeta)


# -- the shaped reference ------------------------------------------------------------------------------


class _Null(Controller):
    """A per-episode inner controller that records its references and returns zero torque."""

    requires = ()

    def reset(self, context):
        self.n = context.n_joints
        self.ref0 = np.array(context.ref0)
        self.refs = []

    def step(self, t, y, ref):
        self.refs.append(np.array(ref))
        return np.zeros(self.n)


def _shaped_run(nominal, spec, params, N, dt=1e-3):
    """The shaped reference the controller hands its inner controller at N instants, shape (N, 5, n),
    with the path and the controller."""
    times = np.arange(N) * dt
    ref = sample_reference(spec, times, nominal.n)
    ctrl = make_controller("input-shaping", {"inner": "test_input_shaping:_Null", **params})
    ctrl.reset(make_context(nominal, N, ref0=ref[0], dt=dt))
    y = np.zeros(2 * nominal.n)                              # theta, phi (not read)
    for k in range(N):
        ctrl.step(times[k], y, ref[k])
    return times, ref, np.array(ctrl._inners[0].refs), ctrl


def _convolution(spec, times, n, amplitudes, delays):
    """sum_p A_p theta_d(t - t_p) from the analytic path, rows 0..4, shape (N, 5, n)."""
    out = np.zeros((len(times), 5, n))
    for i in range(n):
        for a, tp in zip(amplitudes[i], delays[i]):
            out[:, :, i] += a * sample_reference(spec, times - tp, n)[:, :, i]
    return out


@pytest.mark.parametrize("kind", ["quintic", "nonic"])
@pytest.mark.parametrize("shaper", ["zv", "zvd"])
def test_shaped_reference_is_the_convolution_at_subsample_delays(single, kind, shaper):
    spec = ReferenceSpec(kind=kind, theta0=0.3, d=1.0, t_m=0.4, t_start=0.05)
    omega, zeta = 19.05, 0.03                               # T_d/2 = 164.99 ms: not whole periods
    times, ref, shaped, ctrl = _shaped_run(single, spec, {"shaper": shaper, "omega": omega, "zeta": zeta}, 900)
    A, t = shaper_impulses(shaper, omega, zeta)
    assert np.all(np.abs(t / 1e-3 - np.round(t / 1e-3))[1:] > 0.01)
    np.testing.assert_array_equal(ctrl.delays[0, 0], t)
    want = _convolution(spec, times, 1, [A], [t])
    err = np.abs(shaped - want)[:, :, 0]                     # (N, 5)
    scale = np.abs(want).max(axis=0)[:, 0]                   # size of each row
    # one control period either side of the shaped path's corners (t_start + t_p, t_end + t_p)
    corners = np.array([spec.t_start + tp for tp in t] + [spec.t_end + tp for tp in t])
    near = np.any(np.abs(times[:, None] - corners[None, :]) < 1.001e-3, axis=1)
    rel = err[~near].max(axis=0) / scale
    print(f"{kind} {shaper}: rel. error away from corners per row {np.array2string(rel, precision=1)}; "
          f"near corners {np.array2string(err[near].max(axis=0) / scale, precision=1)}")
    if kind == "quintic":            # every row of the quintic is a polynomial the interpolants reproduce
        assert np.all(rel < 1e-13), rel
    else:                            # the nonic's rows j >= 1: within the Hermite remainder of row j
        p9 = rest_to_rest_polynomial(9)
        grid = np.linspace(0, 1, 2001)
        dmax = lambda k: np.abs(p9.deriv(k)(grid)).max() * spec.d / spec.t_m**k if k <= 9 else 0.0  # noqa: E731
        bound = np.array([_hermite_bound(dmax, j, 1e-3) for j in range(5)])
        # (plus rounding: the nonic's derivative polynomials have coefficients up to ~1e5)
        assert np.all(err[~near].max(axis=0) <= bound + 1e-10 * scale), (err[~near].max(axis=0), bound)
    # at a corner of the quintic its jerk jumps by D = 60 d / t_m^3: row j is off by O(D dt^(3 - j))
    if kind == "quintic":
        D = 60 / spec.t_m**3
        assert np.all(err[near][:, :3].max(axis=0) < D * 1e-3 ** (3 - np.arange(3)))
    else:                                                    # the nonic is C^4: even the corners are close
        assert np.all(err[near].max(axis=0) / scale < 1e-3)
    # the inner controller started on the shaped path: at rest at ref0 in position
    assert ctrl._inners[0].ref0[0, 0] == pytest.approx(ref[0, 0, 0], rel=1e-15)


@pytest.mark.parametrize("shaper", ["zv", "zvd"])
def test_derivative_rows_are_derivatives_of_the_shaped_path(single, shaper):
    # Central differences of row j of the shaped path against row j + 1, away from the shaped path's
    # corners (the nonic's 5th derivative jumps there); the delays are not whole periods.
    dt = 1e-3
    spec = ReferenceSpec(kind="nonic", theta0=0.0, d=1.0, t_m=0.5, t_start=0.02)
    times, ref, shaped, ctrl = _shaped_run(single, spec, {"shaper": shaper, "omega": 19.05, "zeta": 0.03}, 1000)
    t = ctrl.delays[0, 0]
    corners = np.array([spec.t_start + tp for tp in t] + [spec.t_end + tp for tp in t])
    away = ~np.any(np.abs(times[2:-2, None] - corners[None, :]) < 3.001e-3, axis=1)
    for j in range(4):
        r = shaped[:, j, 0]
        fd = (r[:-4] - 8 * r[1:-3] + 8 * r[3:-1] - r[4:]) / (12 * dt)      # 4th-order central difference
        rel = np.abs(fd - shaped[2:-2, j + 1, 0])[away].max() / np.abs(shaped[:, j + 1, 0]).max()
        print(f"{shaper}: row {j} -> {j + 1}: rel. error {rel:.1e}")
        # the O(dt^4) truncation of the difference; the snap row between samples is the linear
        # interpolant of the sampled snap (Hermite remainder max|r^(6)| dt^2 / 8: 1e-5 of the snap here)
        assert rel < (1e-6 if j < 3 else 3e-5), (j, rel)


def _hermite_bound(poly_deriv_max, j, h):
    """The Hermite remainder bound of row j: max|r^(10-j)| h^(10-2j) / (4^(5-j) (10-2j)!)."""
    m = 5 - j
    return poly_deriv_max(2 * m + j) * h ** (2 * m) / (4**m * math.factorial(2 * m))


@pytest.mark.parametrize("degree", [5, 9])
def test_hermite_weights_against_polynomials(degree):
    # Row j interpolates r^(j) from rows j..4: exact for degree <= 9 - j, else within the remainder.
    rng = np.random.default_rng(degree)
    h, a = 1e-3, 0.37
    poly = np.polynomial.Polynomial(rng.normal(size=degree + 1), domain=[a, a + h], window=[0, 1])
    rows = lambda x: np.array([poly.deriv(j)(x) if j else poly(x) for j in range(5)])   # noqa: E731
    grid = np.linspace(a, a + h, 101)
    dmax = lambda k: np.abs(poly.deriv(k)(grid)).max() if k <= degree else 0.0          # noqa: E731
    ends = np.stack([rows(a), rows(a + h)])                 # (2, 5)
    for s in (0.0, 0.23, 0.5, 0.999, 1.0):
        got = np.einsum("jel,el->j", hermite_weights(s, h), ends)
        want = rows(a + s * h)
        for j in range(5):
            tol = 1e-12 * np.abs(ends[:, j]).max() + _hermite_bound(dmax, j, h)
            assert abs(got[j] - want[j]) <= tol, (degree, s, j, got[j] - want[j], tol)
            if degree <= 9 - j:
                assert _hermite_bound(dmax, j, h) == 0.0


def test_shaped_step_with_whole_period_delays_stops_the_ode(single):
    # omega_d chosen so that T_d/2 = 200 periods: the sampled shaped step is the exact staircase and the
    # ODE plant, driven by it (zero-order hold, the controller's own output), rests after the last step.
    dt, zeta = 1e-3, 0.05
    omega = math.pi / (0.2 * math.sqrt(1 - zeta**2))
    for shaper in ("zv", "zvd"):
        N = 700
        ref = np.zeros((N, 5, 1))
        ref[100:, 0] = 1.0                                    # a unit step at t = 0.1 s
        ctrl = make_controller("input-shaping", {"inner": "test_input_shaping:_Null", "shaper": shaper,
                                                 "omega": omega, "zeta": zeta})
        ctrl.reset(make_context(single, N, ref0=ref[0]))
        for k in range(N):
            ctrl.step(k * dt, np.zeros(2), ref[k])
        r = np.array(ctrl._inners[0].refs)[:, 0, 0]
        jumps = np.flatnonzero(np.diff(r)) + 1
        A, t = shaper_impulses(shaper, omega, zeta)
        np.testing.assert_array_equal(jumps, 100 + np.round(t / dt).astype(int))
        np.testing.assert_allclose(np.diff(r)[jumps - 1], A, rtol=1e-14)
        V, _ = ode_residual(A, jumps * dt, omega, zeta)
        assert V < 1e-9


# -- MuJoCo: around pd-gravity on the single link -------------------------------------------------------


def _modal_amplitude(ep, theta_f, kp, kd, t0, t1):
    """Amplitude (rad, in theta) of the closed loop's elastic mode over [t0, t1], referred back to t0:
    its modal coordinate w^H (x - x_eq) from an independent linear model of the single link under
    tau = G(theta_d) + kp (phi_d - phi) - kd phi' at rest at theta_f (phi' measured)."""
    K = 100.0
    c = C_G * math.cos(theta_f)
    A = np.array([[0, 1, 0, 0], [-(c + K) / J_L, -B_L / J_L, K / J_L, 0], [0, 0, 0, 1],
                  [K / J_M, 0, -(K + kp) / J_M, -(B_M + kd) / J_M]])
    lam, V = np.linalg.eig(A)
    k = int(np.argmax(lam.imag))
    w = np.linalg.inv(V)[k]
    x_eq = np.array([theta_f, 0.0, theta_f + C_G * math.sin(theta_f) / K, 0.0])
    X = np.stack([ep.theta[:, 0], ep.theta_dot[:, 0], ep.phi[:, 0], ep.phi_dot[:, 0]], axis=1) - x_eq
    a = 2 * abs(V[0, k]) * np.abs(X @ w)
    sel = (ep.t >= t0) & (ep.t <= t1)
    return float(np.mean(a[sel] * np.exp(-lam[k].real * (ep.t[sel] - t0)))), lam[k]


SINGLE = Scenario("shaping-single", plant=ArmOverrides(eps=0.01), duration=3.5,
                  reference=ReferenceSpec(t_m=1.0, d=1.0),
                  measurement=MeasurementSpec(("theta", "phi", "phi_dot"), 1e-4), identification=QUICK_ID)


@pytest.fixture(scope="module")
def single_runs():
    return {label: run_episode(SINGLE, spec, 0) for label, spec in [
        ("pd-gravity", "pd-gravity"),
        ("zv", ControllerSpec("input-shaping", (("shaper", "zv"),))),
        ("zvd", ControllerSpec("input-shaping", (("shaper", "zvd"),))),
    ]}


def test_shaping_cuts_the_residual_vibration_of_pd_gravity(single_runs):
    out = {}
    for label, ep in single_runs.items():
        assert ep.status == "ok", ep.message
        amp, lam = _modal_amplitude(ep, 1.0, 100.0, 40.0, 1.0 + 0.5, 3.4)
        out[label] = amp
        print(f"{label}: elastic-mode residual {amp:.2e} rad; harness residual_oscillation "
              f"{ep.metrics['residual_oscillation']:.4f} rad, max_error_after_motion "
              f"{ep.metrics['max_error_after_motion']:.4f}, rms_error {ep.metrics['rms_error']:.4f}")
    print(f"closed-loop elastic mode: {abs(lam):.3f} rad/s, zeta {-lam.real / abs(lam):.4f}")
    sh = single_runs["zv"]
    ctrl_modes = runtime_for(SINGLE).identification().shaping
    print(f"identified mode: {ctrl_modes.omega_n[0]:.3f} rad/s, zeta {ctrl_modes.zeta[0]:.4f}")
    # measured: 2.7e-4 rad unshaped, 1.2e-5 (ZV) and 1.4e-5 (ZVD)
    assert out["zv"] < out["pd-gravity"] / 10
    assert out["zvd"] < out["pd-gravity"] / 10
    assert "inner.phi_d" in sh.telemetry and "theta_d_shaped" in sh.telemetry


def test_metrics_are_against_the_unshaped_path(single_runs):
    ep = single_runs["zvd"]
    rt = runtime_for(SINGLE)
    np.testing.assert_array_equal(ep.theta_d, rt.ref[:, 0])
    shaped = ep.telemetry["theta_d_shaped"]
    assert np.abs(shaped - ep.theta_d).max() > 0.1          # the shaped path lags the scenario's
    needs = move_needs(rt.nominal, rt.times, rt.ref)
    m = episode_metrics(ep.t, ep.theta, rt.ref[:, 0], ep.tau, ep.phi - ep.theta, ep.compute_ns, ep.dt,
                        SINGLE.reference.t_end, True, tau_cmd=ep.tau_cmd, tau_needed=needs.tau, omegas=needs.omegas,
                        torque_limit=rt.plant.arm.torque_limit)
    assert m == {k: v for k, v in ep.metrics.items() if k in m}      # (the tip metrics: flexbench.tip)
    # the inner loop's telemetry is the inner controller's own: phi_d of pd-gravity on the shaped path
    np.testing.assert_allclose(ep.telemetry["inner.phi_d"][:, 0],
                               shaped[:, 0] + C_G * np.sin(shaped[:, 0]) / 100.0, rtol=1e-12, atol=1e-14)


# -- batch = per-episode ------------------------------------------------------------------------------


@pytest.mark.parametrize("inner", ["pd-gravity", "test_input_shaping:PlainPD"])
@pytest.mark.parametrize("params", [{"shaper": "zvd", "mode": "nominal"},
                                    {"shaper": "zv", "mode": "identify", "cascade": True}])
def test_batch_rows_equal_one_episode_each(inner, params):
    models = [NominalModel.build("two_link", ArmOverrides(eps=e)) for e in (0.01, 0.02, 0.005)]
    N, n = 400, 2
    times = np.arange(N) * 1e-3
    ref = sample_reference(ReferenceSpec(theta0=(0.1, -0.2), d=(0.6, 0.3), t_m=0.15), times, n)
    filters = [ShapingFilter((9.0 + b, 28.0 - 2 * b), (0.04, 0.02 + 0.01 * b), (1.0, 1.0), (1.0, 1.0))
               for b in range(3)]
    contexts = [make_context(m, N, ref0=ref[0], identify=lambda f=f: f) for m, f in zip(models, filters)]
    p = {"inner": inner, **params}
    batch = make_controller("input-shaping", p)
    batch.reset_batch(contexts)
    singles = [make_controller("input-shaping", p) for _ in contexts]
    for s, c in zip(singles, contexts):
        s.reset(c)
    assert not np.allclose(batch.delays[0], batch.delays[1])          # the rows really differ
    rng = np.random.default_rng(5)
    y = np.zeros((3, contexts[0].layout.size))
    for k in range(N):
        y += 1e-3 * rng.normal(size=y.shape)
        tau = batch.step_batch(times[k], y, np.broadcast_to(ref[k], (3, 5, n)))
        for b, s in enumerate(singles):
            np.testing.assert_array_equal(tau[b], s.step(times[k], y[b], ref[k]))
            np.testing.assert_array_equal(batch.telemetry_batch[b], s.telemetry)
    assert np.abs(tau).max() > 0


def test_per_episode_inner_gets_one_instance_per_episode(single):
    ctrl = make_controller("input-shaping", {"inner": "test_input_shaping:PlainPD", "inner_params": {"kp": 150},
                                             "mode": "nominal"})
    ctrl.reset_batch([make_context(single, 10) for _ in range(3)])
    assert len({id(c) for c in ctrl._inners}) == 3
    assert all(c.params.kp == 150.0 for c in ctrl._inners)
    assert set(ctrl.telemetry_slices) == {"inner.rate", "theta_d_shaped"}
    batched = make_controller("input-shaping", {"mode": "nominal", "inner_params": {"kp": 150.0}})
    batched.reset_batch([make_context(single, 10) for _ in range(3)])
    assert batched.inner.batch_size == 3 and batched.inner.params.kp == 150.0


# -- defaults that work ---------------------------------------------------------------------------------


@pytest.mark.parametrize("model,eps,theta0,d,duration", [("single_link", 0.01, 0.0, 1.0, 5.0),
                                                         ("two_link", 0.02, (0.0, 0.0), (1.0, 0.5), 10.0)])
def test_defaults_track_the_quintic(model, eps, theta0, d, duration):
    # Criterion: the arm follows the shaped quintic as closely as pd-gravity follows a path (it lags by
    # design: within 0.45 rad of the shaped path), settles at the goal (|e| < 2e-3 rad at the end) and
    # does not ring (residual oscillation of the last second < 5e-4 rad). On the two-link arm pd-gravity
    # closes a lightly damped 5 rad/s mode (docs/controllers/input-shaping.md): it needs ~8 s to settle.
    scen = Scenario(f"shaping-defaults-{model}", model=model, plant=ArmOverrides(eps=eps),
                    nominal=ArmOverrides(eps=eps), duration=duration, reference=ReferenceSpec(theta0=theta0, d=d),
                    measurement=MeasurementSpec(ALL_CHANNELS, 1e-4), identification=QUICK_ID)
    ep = run_episode(scen, "input-shaping", 0)
    assert ep.status == "ok", ep.message
    e = np.linalg.norm(ep.e, axis=1)
    e_shaped = np.linalg.norm(ep.theta - ep.telemetry["theta_d_shaped"], axis=1)
    last = ep.t >= ep.t[-1] - 1.0
    rt = runtime_for(scen)
    ro = residual_oscillation(ep.t[last], ep.e[last], move_needs(rt.nominal, rt.times, rt.ref).omegas)
    print(f"{model}: max error {e.max():.3f} (to the shaped path {e_shaped.max():.3f}), final {e[-1]:.1e}, "
          f"residual oscillation (last s) {ro:.1e}, harness residual_oscillation "
          f"{ep.metrics['residual_oscillation']:.3f}")
    assert e_shaped.max() < 0.45 and e[-1] < 2e-3 and ro < 5e-4


# -- parameters ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("params,match", [
    ({"shaper": "zz"}, r"shaper"),
    ({"mode": "guess"}, r"mode"),
    ({"omega": -3.0}, r"omega"),
    ({"omega": [10.0, 0.0]}, r"omega"),
    ({"zeta": 1.0}, r"zeta"),
    ({"omega_scale": 0.0}, r"omega_scale"),
    ({"inner": "no-such"}, r"inner = 'no-such'.*unknown controller"),
    ({"inner": "no_such_module:X"}, r"inner = 'no_such_module:X'"),
    ({"inner_params": {"kp": -1.0}}, r"inner_params\.kp = -1\.0: must be > 0"),
    ({"inner_params": {"kp": "a"}}, r"inner_params\.kp = 'a'"),
    ({"inner_params": {"gain": 1.0}}, r"inner_params\.gain: not a parameter of 'pd-gravity'; allowed: kp, kd"),
    ({"inner_params": 3.0}, r"inner_params = 3\.0"),
    ({"inner": "test_input_shaping:PlainPD", "inner_params": {"kp": 0.0}}, r"inner_params\.kp = 0\.0"),
    ({"gain": 1.0}, r"unknown parameter 'gain'"),
])
def test_bad_parameters_are_one_line(params, match):
    with pytest.raises(ParameterError, match=match) as exc:
        make_controller("input-shaping", params)
    assert "\n" not in str(exc.value)
    assert str(exc.value).startswith("params.input-shaping")


def test_bad_parameters_at_reset(single):
    c = make_controller("input-shaping", {"omega": (10.0, 20.0), "zeta": 0.1})
    with pytest.raises(ParameterError, match="omega: 2 values for a model with 1 joints"):
        c.reset(make_context(single, 10))
    c = make_controller("input-shaping")
    with pytest.raises(ParameterError, match="mode = 'identify' needs the identification"):
        c.reset(make_context(single, 10))
    c = make_controller("input-shaping", {"mode": "identify"})
    with pytest.raises(ParameterError, match="zeta"):
        c.reset(make_context(single, 10, identify=lambda: ShapingFilter(19.0, 1.5, 1.0, 1.0)))
    c = make_controller("input-shaping")
    with pytest.raises(ParameterError, match="needs the measurement channel"):
        c.reset(make_context(single, 10, channels=("theta",)))


def test_uses_identification():
    assert make_controller("input-shaping").uses_identification()
    assert not make_controller("input-shaping", {"mode": "nominal"}).uses_identification()
    assert not make_controller("input-shaping", {"omega": 19.0, "zeta": 0.03}).uses_identification()
    assert make_controller("input-shaping", {"omega": 19.0}).uses_identification()
    # an inner shaper that identifies
    assert make_controller("input-shaping", {"mode": "nominal", "inner": "input-shaping"}).uses_identification()


def test_check_inputs_is_the_inner_controllers(tmp_path):
    c = make_controller("input-shaping", {"inner": "stochastic",
                                          "inner_params": {"shaping": str(tmp_path / "missing.json")}})
    with pytest.raises(IdentificationError, match="missing.json"):
        c.check_inputs()


def test_requires_follows_the_inner_controller():
    assert make_controller("input-shaping").requires == ("phi",)
    assert make_controller("input-shaping", {"inner": "slow"}).requires == ("theta",)


def test_nominal_modes_map_to_joints(two):
    omega, zeta = joint_modes(two, np.zeros(2))
    modes = two.elastic_modes(np.zeros(2))
    # two-link: the 12.7 rad/s mode deflects spring 1, the 39.3 rad/s mode spring 2 (docs/models.md)
    assert omega[0] == pytest.approx(modes[1][0]) and omega[1] == pytest.approx(modes[0][0])
    assert omega[0] < omega[1] and np.all((zeta > 0) & (zeta < 0.1))
    assert isinstance(make_controller("input-shaping"), InputShapingController)
