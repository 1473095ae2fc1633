"""The ``mpc`` controller against independent math.

* the batched matrix exponential and zero-order hold against scipy's ``expm``; the condensed cost
  against the cost summed along a simulated prediction;
* the desired state, the linearisation and the discretisation of the single link against the closed
  forms of docs/paper-errata.md (corrected Section V);
* unconstrained, the QP's first move equals -K_0 dx_0 of the finite-horizon LQR computed here by a
  backward Riccati recursion on the closed-form single-link model, scipy's expm and scipy's DARE;
* with a tight torque limit the commanded torque never exceeds it in a closed-loop MuJoCo episode,
  the QP's own plan respects it (the final clip only trims OSQP's tolerance) and the constraint is
  active (so the check is not vacuous); with plant = nominal and no noise it tracks the quintic;
* batch = per-episode (three nominal models, rows bitwise equal to B = 1 runs), defaults that work
  on the single link and the shipped two-link arm, the declared solve rate, bad parameters.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from flexbench.arm import ArmOverrides
from flexbench.controllers import make_controller
from flexbench.controllers.base import Context
from flexbench.controllers.mpc import Condenser, MPCController, MPCParams, expm_batch, zoh
from flexbench.errors import ParameterError
from flexbench.harness import run_episode
from flexbench.measurement import MeasurementSpec
from flexbench.nominal import NominalModel
from flexbench.reference import ReferenceSpec
from flexbench.scenario import ControllerSpec, Scenario

from single_link_params import B_L, B_M, C_G, J_L, J_M

ALL = ("theta", "phi", "theta_dot", "phi_dot", "tau_j", "tau_j_dot")
STATE = ("theta", "theta_dot", "phi", "phi_dot")


def make_context(nominal, channels=STATE, noise=0.0, dt=1e-3, theta0=None, n_steps=400):
    n = nominal.n
    ref0 = np.zeros((5, n))
    if theta0 is not None:
        ref0[0] = theta0
    return Context(nominal=nominal, dt=dt, layout=MeasurementSpec(tuple(channels), noise).layout(n), n_joints=n,
                   rng=np.random.default_rng(0), n_steps=n_steps, ref0=ref0)


# -- single-link closed forms (docs/paper-errata.md) ---------------------------------------------


def single_link_desired(ref, eps):
    """x_d = [theta_d, theta_d', phi_d, phi_d'] with phi_d = theta_d + eps psi, psi = J_l th'' + B_l th' + c sin th."""
    th, th1, th2, th3 = ref[:4]
    psi = J_L * th2 + B_L * th1 + C_G * math.sin(th)
    psi1 = J_L * th3 + B_L * th2 + C_G * math.cos(th) * th1
    return np.array([th, th1, th + eps * psi, th1 + eps * psi1])


def single_link_A(theta, eps):
    """df/dx of J_l th'' + B_l th' + c sin th = K (phi - th), J_m phi'' + B_m phi' + K (phi - th) = tau."""
    K = 1.0 / eps
    return np.array([[0.0, 1.0, 0.0, 0.0],
                     [-(K + C_G * math.cos(theta)) / J_L, -B_L / J_L, K / J_L, 0.0],
                     [0.0, 0.0, 0.0, 1.0],
                     [K / J_M, 0.0, -K / J_M, -B_M / J_M]])


def single_link_discrete(theta, eps, h, integral=True):
    """F, G of the zero-order hold at h, by scipy's expm, with the integrator z' = theta - theta_d."""
    nx = 5 if integral else 4
    M = np.zeros((nx + 1, nx + 1))
    M[:4, :4] = single_link_A(theta, eps)
    if integral:
        M[4, 0] = 1.0
    M[3, nx] = 1.0 / J_M
    E = scipy.linalg.expm(M * h)
    return E[:nx, :nx], E[:nx, nx:]


def single_link_weights(q_theta, q_theta_dot, q_spring_dot, q_integral):
    """Q on [dtheta, dtheta', dphi, dphi', z] (deflection rate dphi' - dtheta') and R = 1/(J_l + J_m)^2."""
    Q = np.zeros((5, 5))
    Q[0, 0] = q_theta
    Q[1, 1] = q_theta_dot
    c = np.array([0.0, -1.0, 0.0, 1.0, 0.0])
    Q += q_spring_dot * np.outer(c, c)
    Q[4, 4] = q_integral
    return Q, np.array([[1.0 / (J_L + J_M) ** 2]])


# -- the linear algebra --------------------------------------------------------------------------


def test_expm_batch_matches_scipy_and_rows_are_independent():
    rng = np.random.default_rng(1)
    X = np.stack([rng.normal(size=(6, 6)) * s for s in (1e-3, 0.3, 2.0, 40.0)])
    E = expm_batch(X)
    for b in range(len(X)):
        want = scipy.linalg.expm(X[b])
        assert np.abs(E[b] - want).max() <= 1e-12 * np.abs(want).max()
        assert np.array_equal(expm_batch(X[b:b + 1])[0], E[b])     # a row does not see the others


def test_zoh_matches_scipy_on_the_single_link():
    eps, h, theta = 0.01, 0.01, 0.7
    A = np.zeros((1, 5, 5))
    A[0, :4, :4] = single_link_A(theta, eps)
    A[0, 4, 0] = 1.0
    Bc = np.zeros((1, 5, 1))
    Bc[0, 3, 0] = 1.0 / J_M
    F, G = zoh(A, Bc, h)
    F_ref, G_ref = single_link_discrete(theta, eps, h)
    assert np.abs(F[0] - F_ref).max() < 1e-13 and np.abs(G[0] - G_ref).max() < 1e-15


@pytest.mark.parametrize("B,nx,nu,N", [(2, 5, 2, 7), (3, 6, 3, 1), (1, 14, 4, 20)])
def test_condensed_cost_equals_the_cost_along_the_prediction(B, nx, nu, N):
    rng = np.random.default_rng(2)
    F = np.eye(nx) + 0.2 * rng.normal(size=(B, nx, nx))
    G = rng.normal(size=(B, nx, nu))
    Q = np.diag(rng.uniform(1, 3, nx))
    R = np.stack([np.diag(rng.uniform(0.1, 1, nu)) for _ in range(B)])
    P_N = np.stack([np.eye(nx) * 5.0 * (b + 1) for b in range(B)])
    H, L = Condenser(N, Q, R, P_N)(F, G)
    # OSQP reads the upper triangle alone: it must be H's (the cost below sees only H + H^T)
    assert np.abs(H - H.transpose(0, 2, 1)).max() <= 1e-13 * np.abs(H).max()
    for b in range(B):
        x0, U = rng.normal(size=nx), rng.normal(size=(N, nu))

        def cost(U):
            x, J = x0.copy(), 0.0
            for k in range(N):
                J += x @ Q @ x + U[k] @ R[b] @ U[k]
                x = F[b] @ x + G[b] @ U[k]
            return J + x @ P_N[b] @ x

        z = U.ravel()
        assert cost(U) - cost(np.zeros_like(U)) == pytest.approx(z @ H[b] @ z + 2 * x0 @ L[b] @ z, rel=1e-12)


# -- the model the QP uses, against the single link's closed forms --------------------------------


def _ref(theta, rng):
    ref = rng.uniform(-1.0, 1.0, size=(5, 1))
    ref[0, 0] = theta
    return ref


def test_desired_state_and_linearisation_are_the_single_link_closed_forms(single):
    rng = np.random.default_rng(3)
    ctl = MPCController(MPCParams(relinearize=1))
    ctl.reset(make_context(single, theta0=0.2))
    for theta in (0.2, 1.1, -0.6):
        ref = _ref(theta, rng)
        x_d = single_link_desired(ref[:, 0], 0.01)
        y = x_d + rng.normal(scale=1e-3, size=4)
        ctl._k = 0                                  # force a solve at this step
        ctl.step(0.0, y, ref)
        last = ctl.last
        # x_d: psi_s0' comes from the slow law's central differences (O(h^2), ~1e-7 relative)
        assert np.abs(last["x_d"][0] - x_d).max() < 1e-9
        A = last["A"][0]
        # central differences of step 1e-6 in the nominal Jacobian
        assert np.abs(A[:4, :4] - single_link_A(theta, 0.01)).max() < 1e-6
        F_ref, G_ref = single_link_discrete(theta, 0.01, 0.01)
        assert np.abs(last["F"][0] - F_ref).max() < 1e-8
        assert np.abs(last["G"][0] - G_ref).max() < 1e-10


# -- (1) unconstrained, the QP is the finite-horizon LQR -----------------------------------------


def finite_horizon_gain(F, G, Q, R, P_N, N):
    """K_0 of the backward Riccati recursion P_N -> P_0 (time-varying finite-horizon LQR)."""
    P = P_N
    for _ in range(N):
        K = np.linalg.solve(R + G.T @ P @ G, G.T @ P @ F)
        P = Q + F.T @ P @ (F - G @ K)
    return K


@pytest.mark.parametrize("horizon", [5, 20])
def test_unconstrained_first_move_is_the_finite_horizon_lqr(single, horizon):
    p = MPCParams(horizon=horizon, relinearize=1, eps_abs=1e-12, eps_rel=1e-12, max_iter=100000, polish=True)
    ctl = MPCController(p)
    theta0 = 0.3
    ctl.reset(make_context(single, theta0=theta0))
    Q, R = single_link_weights(p.q_theta, p.q_theta_dot, p.q_spring_dot, p.q_integral)
    F0, G0 = single_link_discrete(theta0, 0.01, 0.01)
    P_N = scipy.linalg.solve_discrete_are(F0, G0, Q, R)       # the terminal weight: DARE at the start
    assert np.abs(ctl.P_N[0] - P_N).max() < 1e-6 * np.abs(P_N).max()
    rng = np.random.default_rng(4)
    z, e_prev = 0.0, None
    worst = 0.0
    for k in range(41):
        ref = np.array([[theta0 + 0.002 * k], [0.2], [0.5], [-1.0], [2.0]])
        x_d = single_link_desired(ref[:, 0], 0.01)
        y = x_d + rng.normal(scale=[1e-4, 1e-3, 1e-4, 1e-3])   # small: the torque bounds stay inactive
        tau = ctl.step(k * 1e-3, y, ref)
        if k % 10 == 0:
            # the integrated error: trapezoid over the MPC intervals (h = 10 ms), from 0 at the start
            e = y[0] - ref[0, 0]
            if e_prev is not None:
                z += 0.5 * 0.01 * (e_prev + e)
            e_prev = e
            F, G = single_link_discrete(ref[0, 0], 0.01, 0.01)
            K0 = finite_horizon_gain(F, G, Q, R, P_N, horizon)
            want = -(K0 @ np.r_[y - x_d, z])[0]
            got = ctl.plan[0, 0, 0]
            assert ctl.telemetry[ctl.telemetry_slices["at_limit"]][0] == 0      # unconstrained
            worst = max(worst, abs(got - want) / abs(want))
            # the torque is the feedforward plus the first move
            assert tau[0] == pytest.approx(ctl.last["u_ff"][0, 0, 0] + got, abs=1e-12)
    print(f"N = {horizon}: max relative difference of the first move from -K_0 dx_0: {worst:.1e}")
    # measured 7.5e-8 (N = 5 and 20): the nominal Jacobian's central differences (step 1e-6)
    assert worst < 1e-6


# -- (2), (3) closed loop on the MuJoCo single link -----------------------------------------------


def _scenario(model="single_link", eps=0.01, channels=ALL, noise=1e-4, duration=3.0, **kw):
    two = model != "single_link"
    ref = ReferenceSpec(kind="quintic", theta0=(0.0, 0.0) if two else 0.0, d=(1.0, 0.5) if two else 1.0, t_m=2.0)
    return Scenario(name="mpc-test", model=model, plant=ArmOverrides(eps=eps), reference=ref,
                    measurement=MeasurementSpec(channels, noise), duration=duration, **kw)


def test_tight_torque_limit_is_never_exceeded_and_is_active():
    # Nominal peak torque on this path is about 7.4 N m; the QP may use 10 % of the 50 N m limit.
    ep = run_episode(_scenario(noise=0.0), ControllerSpec("mpc", {"torque_scale": 0.1}), seed=0)
    assert ep.status == "ok"
    lim = 5.0
    tau_plan, active = ep.telemetry["tau_plan"][:, 0], ep.telemetry["at_limit"][:, 0]
    print(f"max |tau_cmd| {np.abs(ep.tau_cmd).max():.6f} N m, max |tau_plan| {np.abs(tau_plan).max():.6f}, "
          f"active {active.mean():.1%} of the steps, max error {ep.metrics['max_error']:.4f} rad, "
          f"in the last 0.2 s {np.abs(ep.e[-200:]).max():.2e}")
    assert np.abs(ep.tau_cmd).max() <= lim
    # the QP's own plan respects the limit to OSQP's tolerance: the clip only trims that
    assert np.abs(tau_plan).max() <= lim * (1 + 1e-3)
    assert active.mean() > 0.05                     # the constraint binds: not a vacuous check
    # on every interval whose first move sits on a bound, the torque reaches the limit there
    k = np.flatnonzero(active[::10] > 0)
    peak = np.abs(ep.tau_cmd[:, 0]).reshape(-1, 10).max(axis=1)[k]
    assert np.abs(peak - lim).max() < 1e-3 * lim
    assert np.abs(ep.e[-200:]).max() < 0.01          # and it is back on the path at the end


def test_plant_equals_nominal_no_noise_tracks_the_quintic():
    ep = run_episode(_scenario(channels=STATE, noise=0.0), "mpc", seed=0)
    m = ep.metrics
    print(f"single link, plant = nominal, no noise: max error {m['max_error']:.2e} rad, "
          f"rms {m['rms_error']:.2e}, max |tau| {np.abs(ep.tau_cmd).max():.2f} N m")
    # measured 2.0e-4 rad: the quintic's jerk and snap jump at t = 0 and t_m (phi_d' jumps)
    assert m["max_error"] < 1e-3
    assert not ep.telemetry["at_limit"].any()


# -- (4) batch = per-episode, defaults, rate, parameters -------------------------------------------


@pytest.mark.parametrize("channels", [STATE, ("theta", "phi")], ids=["measured", "ekf"])
def test_batch_rows_equal_per_episode_runs(channels):
    models = [NominalModel.build("single_link", ArmOverrides(eps=e)) for e in (0.01, 0.02, 0.005)]
    contexts = [make_context(m, channels=channels, noise=1e-4, theta0=0.1 * (b + 1)) for b, m in enumerate(models)]
    rng = np.random.default_rng(5)
    steps = 300
    Y = rng.normal(scale=1e-2, size=(steps, 3, len(channels)))
    refs = np.zeros((steps, 3, 5, 1))
    for b in range(3):
        t = np.arange(steps) * 1e-3
        refs[:, b, 0, 0] = 0.1 * (b + 1) + 0.3 * t**2
        refs[:, b, 1, 0] = 0.6 * t
        refs[:, b, 2, 0] = 0.6
        Y[:, b, :] += refs[:, b, 0, 0][:, None]
    batch = MPCController()
    batch.reset_batch(contexts)
    singles = []
    for c in contexts:
        s = MPCController()
        s.reset(c)
        singles.append(s)
    for k in range(steps):
        tau = batch.step_batch(k * 1e-3, Y[k], refs[k])
        for b, s in enumerate(singles):
            tau_b = s.step(k * 1e-3, Y[k, b], refs[k, b])
            assert np.array_equal(tau[b], tau_b), (k, b)
            tel = batch.telemetry_batch[b]
            for name in ("x_hat", "tau_ff", "delta_u", "tau_plan", "at_limit"):
                sl = batch.telemetry_slices[name]
                assert np.array_equal(tel[sl], s.telemetry[sl]), (k, b, name)


@pytest.mark.parametrize("model,eps,max_err", [("single_link", 0.01, 2e-3), ("two_link", 0.02, 1e-2)])
def test_defaults_track_the_quintic(model, eps, max_err):
    ep = run_episode(_scenario(model, eps), "mpc", seed=0)
    m = ep.metrics
    print(f"{model} eps {eps}: max error {m['max_error']:.2e} rad, after the motion "
          f"{m['max_error_after_motion']:.2e}, residual oscillation {m['residual_oscillation']:.2e}, "
          f"max |tau| {np.abs(ep.tau_cmd).max(axis=0).round(1)} N m")
    assert ep.status == "ok"
    assert m["max_error"] < max_err
    assert m["max_error_after_motion"] < max_err
    assert m["residual_oscillation"] < max_err / 2


def test_solves_at_the_declared_rate(single):
    ctl = MPCController(MPCParams(rate_hz=200.0, horizon=8))
    ctl.reset(make_context(single))
    ref = np.zeros((5, 1))
    y = single_link_desired(ref[:, 0], 0.01)
    solved = []
    for k in range(23):
        ctl.step(k * 1e-3, y, ref)
        solved.append(ctl.telemetry[ctl.telemetry_slices["solve_us"]][0] > 0)
    assert solved == [k % 5 == 0 for k in range(23)]
    assert ctl.ratio == 5 and ctl.h == pytest.approx(5e-3)


@pytest.mark.parametrize("params,match", [
    ({"horizon": 0}, "horizon"),
    ({"rate_hz": -1.0}, "rate_hz"),
    ({"q_theta": 0.0}, "q_theta"),
    ({"q_spring_dot": float("nan")}, "q_spring_dot"),
    ({"q_integral": (0.0, 1.0)}, "q_integral"),
    ({"torque_scale": 1.5}, "torque_scale"),
    ({"state": "kalman"}, "state"),
    ({"max_iter": 0}, "max_iter"),
    ({"relinearize": 0}, "relinearize"),
    ({"eps_abs": 0.0}, "eps_abs"),
])
def test_bad_parameters_are_one_line_errors(params, match):
    with pytest.raises(ParameterError, match=match) as info:
        make_controller("mpc", params)
    assert "\n" not in str(info.value)


def test_bad_parameters_found_at_reset(single, two):
    with pytest.raises(ParameterError, match="rate_hz") as info:       # 1000 / 300 is not whole
        make_controller("mpc", {"rate_hz": 300.0}).reset(make_context(single))
    assert "\n" not in str(info.value)
    with pytest.raises(ParameterError, match="theta_dot"):             # measured state needs the rates
        make_controller("mpc", {"state": "measured"}).reset(make_context(single, channels=("theta", "phi")))
    with pytest.raises(ParameterError, match="phi"):                   # the EKF needs theta and phi
        make_controller("mpc").reset(make_context(single, channels=("theta",)))
    with pytest.raises(ParameterError, match="q_theta"):               # per-joint tuple of the wrong length
        make_controller("mpc", {"q_theta": (1.0, 2.0, 3.0)}).reset(make_context(two))
