"""The coupled shaping filter (23) and the declared sizing of the hammer blows, against independent
math: a known linear 2-DOF system's frequency responses (its modal matrices recovered), decoupled
filters (the coupled form reduces to the per-joint one), the closed-form stationary variance of an
oscillator, the noise-free plant's vibration after the sized blows (the declared ratio per joint) and
the plant's own linearisation (the two-link arm's mode shapes)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from flexbench.arm import ArmOverrides, load_arm
from flexbench.controllers import make_controller
from flexbench.controllers.fast_law import FastWeights, ModalDamping, damping_weight, fast_gain
from flexbench.errors import IdentificationError, ParameterError
from flexbench.estimation.shaping import CoupledShapingFilter, ShapingFilter
from flexbench.harness import run_episode
from flexbench.identify import IdentificationSpec, _rigid_cutoff, fit_coupled, identify, size_impulses
from flexbench.measurement import MeasurementSpec
from flexbench.nominal import NominalModel
from flexbench.scenario import ControllerSpec, Scenario

from test_identify import mujoco_linearization

MEAS = MeasurementSpec(("theta",), 1e-4)


def closed_loop_damping(A_b, A_a, B, K):
    """Damping ratios of the fast model under tau_f = -K [xi; xi'], slowest mode first."""
    n = A_b.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-A_b, -A_a]]) - np.vstack([np.zeros((n, n)), B]) @ K
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    lam = lam[np.argsort(np.abs(lam))]
    return -lam.real / np.abs(lam)


# -- a known linear 2-DOF system ---------------------------------------------------------------------


def synthetic_records(Phi, omega, zeta, B, G_h, C_h, f):
    """Frequency responses theta / u of the linear model (24)-(25) with a rigid part at rest: H_slow =
    (-w^2 I - A_v j w - A_p)^-1 of a rigid 2-DOF model, xi = (s^2 + Lambda_a s + Lambda_b)^-1 G u, plus
    a constant C_h in the blows' columns (their rigid path). Computed here by direct inversion of the
    (n, n) matrix polynomial, not in modal form."""
    A_p = np.array([[-6.0, 1.0], [2.0, -9.0]])        # rigid modes near 2.5 and 3 rad/s
    A_v = np.array([[-0.4, 0.0], [0.1, -0.6]])
    w = 2 * np.pi * f
    s = 1j * w[:, None, None]
    H_slow = np.linalg.inv(s ** 2 * np.eye(2) - s * A_v - A_p)
    Phi_inv = np.linalg.inv(Phi)
    L_b = Phi @ np.diag(omega ** 2) @ Phi_inv
    L_a = Phi @ np.diag(2 * zeta * omega) @ Phi_inv
    H_xi = np.linalg.inv(s ** 2 * np.eye(2) + s * L_a + L_b)
    return H_slow, H_slow @ (H_xi @ G_h + C_h), H_slow @ H_xi @ B, L_b, L_a


@pytest.mark.parametrize("coupled", [True, False])
def test_fit_recovers_a_known_two_dof_system(coupled):
    """The modal matrices of a known linear 2-DOF system from its 2 x 4 frequency responses, noise-free
    but with a rigid path in the blows' columns; decoupled (Phi = I), the fit's Lambda_a, Lambda_b, B
    are diagonal: the per-joint filters."""
    Phi = np.array([[1.0, -0.3], [-0.6, 1.0]]) if coupled else np.eye(2)
    omega, zeta = np.array([12.0, 40.0]), np.array([0.03, 0.015])
    B = np.array([[60.0, -200.0], [-180.0, 2500.0]]) if coupled else np.diag([60.0, 2500.0])
    G_h = np.array([[-2.0, 0.5], [0.7, -9.0]]) if coupled else np.diag([-2.0, -9.0])
    C_h = np.array([[0.03, -0.01], [-0.01, 0.02]])
    T, dt = 60.0, 1e-3
    f = np.arange(1, 4 * 30000) / (4 * T)               # the grid of a 60 s record zero-padded 4x
    f = f[f < 50.0]
    H_slow, frf_h, frf_m, L_b, L_a = synthetic_records(Phi, omega, zeta, B, G_h, C_h, f)
    I_h, I_m = np.array([0.5, 0.05]), np.array([0.3, 0.1])
    sf, fit = fit_coupled(f, frf_h, frf_m, H_slow, I_h, I_m, T, omega / (2 * np.pi) * np.array([1.03, 0.97]),
                          0.5, 0.05, 1e-12, 1 / dt)
    print(f"omega {fit.omega} zeta {fit.zeta} fit error {fit.fit_error:.2e}")
    np.testing.assert_allclose(fit.omega, omega, rtol=1e-4)
    np.testing.assert_allclose(fit.zeta, zeta, rtol=1e-3)
    np.testing.assert_allclose(fit.shapes, Phi / Phi[np.argmax(np.abs(Phi), axis=0), range(2)], atol=1e-4)
    np.testing.assert_allclose(sf.Lambda_b, L_b, rtol=1e-4, atol=1e-4 * np.abs(L_b).max())
    np.testing.assert_allclose(sf.Lambda_a, L_a, rtol=1e-3, atol=1e-3 * np.abs(L_a).max())
    np.testing.assert_allclose(sf.B, B, rtol=1e-3, atol=1e-3 * np.abs(B).max())
    np.testing.assert_allclose(sf.Q, G_h @ np.diag(I_h ** 2) @ G_h.T / T, rtol=1e-3,
                               atol=1e-3 * np.abs(sf.Q).max())
    assert fit.fit_error < 1e-6
    if not coupled:    # the per-joint oscillators, exactly
        for M in (sf.Lambda_b, sf.Lambda_a, sf.B, sf.Q):
            assert np.abs(M - np.diag(np.diag(M))).max() < 1e-4 * np.abs(M).max()
        np.testing.assert_allclose(np.sqrt(np.diag(sf.Lambda_b)), omega, rtol=1e-4)


def test_fit_with_measurement_noise():
    """With the records' sensor noise (white in theta, so ``sigma_f / I_j`` in each frequency response,
    here 1 % of the smallest resonance peak), the modes stay within 0.5 % (omega), 10 % (zeta) and
    B within 10 % of its largest entry."""
    Phi = np.array([[1.0, -0.3], [-0.6, 1.0]])
    omega, zeta = np.array([12.0, 40.0]), np.array([0.03, 0.015])
    B = np.array([[60.0, -200.0], [-180.0, 2500.0]])
    G_h = np.array([[-2.0, 0.5], [0.7, -9.0]])
    T = 60.0
    f = np.arange(1, 120000) / (4 * T)
    f = f[f < 50.0]
    I_h, I_m = np.array([0.5, 0.05]), np.array([0.3, 0.1])
    H_slow, frf_h, frf_m, L_b, _ = synthetic_records(Phi, omega, zeta, B, G_h, np.zeros((2, 2)), f)
    rng = np.random.default_rng(0)
    sigma_f = 0.01 * min((np.abs(Y).max(axis=(0, 1)) * I).min() for Y, I in ((frf_h, I_h), (frf_m, I_m)))
    noisy = [Y + sigma_f / I * (rng.standard_normal(Y.shape) + 1j * rng.standard_normal(Y.shape)) / math.sqrt(2)
             for Y, I in ((frf_h, I_h), (frf_m, I_m))]
    sf, fit = fit_coupled(f, *noisy, H_slow, I_h, I_m, T, omega / (2 * np.pi), 0.5, 0.05, 2 * sigma_f ** 2 / T, 1000.0)
    print(f"omega {fit.omega} zeta {fit.zeta} B {sf.B.tolist()}")
    np.testing.assert_allclose(fit.omega, omega, rtol=5e-3)
    np.testing.assert_allclose(fit.zeta, zeta, rtol=0.1)
    np.testing.assert_allclose(sf.B, B, atol=0.1 * np.abs(B).max())


# -- the coupled form of decoupled filters -------------------------------------------------------------


def test_coupled_form_of_decoupled_filters_is_the_per_joint_one():
    """n copies without coupling: the coupled filter built from modes with Phi = I has the per-joint
    matrices; its Lyapunov stationary covariance is the oscillator's closed form q/(4 zeta w^3),
    q/(4 zeta w); the fast gains agree; and a single link's per-joint filter is its own coupled form."""
    w, z, q, b = (12.0, 40.0, 25.0), (0.03, 0.015, 0.1), (2.0, 300.0, 1.0), (60.0, 2500.0, -5.0)
    pj = ShapingFilter(w, z, q, b)
    cp = CoupledShapingFilter.from_modes(np.array(w), np.array(z), np.eye(3), pj.B, pj.Q)
    for a, c in ((pj.Lambda_b, cp.Lambda_b), (pj.Lambda_a, cp.Lambda_a), (pj.B, cp.B), (pj.Q, cp.Q)):
        np.testing.assert_allclose(c, a, rtol=1e-12, atol=1e-12)
    w_, z_, q_ = np.array(w), np.array(z), np.array(q)
    closed = np.diag(np.r_[q_ / (4 * z_ * w_ ** 3), q_ / (4 * z_ * w_)])
    np.testing.assert_allclose(cp.stationary_covariance(), closed, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(pj.stationary_covariance(), closed, rtol=1e-12)
    omega, zeta, shapes = cp.modes()
    np.testing.assert_allclose(omega, np.sort(w_), rtol=1e-12)
    weights = FastWeights(0.0, (0.02, 1e-4, 0.5), 1.0)
    np.testing.assert_allclose(fast_gain(cp.Lambda_b, cp.Lambda_a, cp.B, weights),
                               fast_gain(pj.Lambda_b, pj.Lambda_a, pj.B, weights), rtol=1e-9, atol=1e-12)
    one = ShapingFilter(19.0, 0.03, 50.0, 80.0)
    c1 = one.as_coupled()
    assert (c1.Lambda_b[0, 0], c1.Lambda_a[0, 0], c1.B[0, 0], c1.Q[0, 0]) == (19.0 ** 2, 2 * 0.03 * 19.0, 80.0, 50.0)
    with pytest.raises(IdentificationError, match="no coupled form.*per-joint"):
        pj.as_coupled()


def test_modal_damping_on_decoupled_and_coupled_models():
    """Per joint, ModalDamping is damping_weight on each joint (every closed-loop mode at the target
    zeta: the one-joint LQR by hand). On a coupled model it sets the weights per mode; the shared
    inputs then couple the modes' designs, and the damping reached is measured (0.6996 on both modes
    here; asserted within 0.01)."""
    w, z, b = np.array([12.0, 40.0]), np.array([0.03, 0.015]), np.array([60.0, 2500.0])
    pj = ShapingFilter(tuple(w), tuple(z), (1.0, 1.0), tuple(b))
    md = ModalDamping(0.7)
    Q, _ = md.matrices(pj.Lambda_b, pj.Lambda_a, pj.B)
    q_by_hand = [damping_weight(w[i], z[i], b[i], 0.7) for i in range(2)]
    np.testing.assert_allclose(np.diag(Q)[2:], q_by_hand, rtol=1e-9)
    K = fast_gain(pj.Lambda_b, pj.Lambda_a, pj.B, md)
    np.testing.assert_allclose(closed_loop_damping(pj.Lambda_b, pj.Lambda_a, pj.B, K), 0.7, rtol=1e-6)
    Phi = np.array([[-0.77, -0.10], [1.0, 1.0]])        # the two-link arm's shapes (below)
    cp = CoupledShapingFilter.from_modes(w, z, Phi, np.array([[69.0, -207.0], [-198.0, 2479.0]]), np.eye(2))
    K = fast_gain(cp.Lambda_b, cp.Lambda_a, cp.B, md)
    got = closed_loop_damping(cp.Lambda_b, cp.Lambda_a, cp.B, K)
    print(f"coupled model, target 0.7 per mode: closed-loop damping {got}")
    np.testing.assert_allclose(got, 0.7, atol=0.01)


# -- the two-link experiment ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def two_link():
    arm = load_arm("two_link")
    nom = NominalModel.build("two_link")
    spec = IdentificationSpec(impulse_rule="vibration-to-noise")
    return arm, nom, identify(arm, nom, MEAS, 1e-3, np.zeros(2), spec)


def plant_modes(nom, theta0):
    """(omega, zeta, theta-part of the shapes as columns) of the elastic modes of the linearised elastic
    model (NominalModel.elastic_modes), slowest first, shapes real with the largest entry +1."""
    modes = sorted((m for m in nom.elastic_modes(theta0) if m[0] > 2 * np.pi), key=lambda m: m[0])
    return (np.array([m[0] for m in modes]), np.array([m[1] for m in modes]),
            np.stack([m[3] for m in modes], axis=1))


def test_two_link_coupled_identification_matches_the_plant_modes(two_link):
    """The coupled fit on the two-link plant: frequencies within 0.5 %, damping within 10 %, the link
    components of the mode shapes within 0.02 of the linearised elastic model's (measured 0.06 %,
    0.002 in the shapes)."""
    arm, nom, res = two_link
    omega, zeta, shapes = plant_modes(nom, np.zeros(2))
    omega_id, zeta_id, shapes_id = res.shaping.coupled.modes()
    print(f"omega {omega_id} vs {omega}; shapes {shapes_id.tolist()} vs {shapes.tolist()}")
    np.testing.assert_allclose(omega_id, omega, rtol=5e-3)
    np.testing.assert_allclose(shapes_id, shapes, atol=0.02)
    np.testing.assert_allclose(zeta_id, zeta, rtol=0.1)
    assert res.coupled_fit.fit_error < 0.1


def elastic_peaks(arm, theta0, impulse, dof, cutoff_w):
    """Peak |elastic part of theta_i(t)| (rad) after a generalized impulse on ``dof``: the state one
    MuJoCo step after the impulse (applied as qfrc over that step, on a scratch MjData at rest), then
    the linearised plant's (:func:`mujoco_linearization`) modes above ``cutoff_w`` (rad/s) in time."""
    A, q0 = mujoco_linearization(arm, theta0)
    m = arm.model
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    mujoco.mj_forward(m, d)
    d.qfrc_applied[dof] = impulse / m.opt.timestep
    mujoco.mj_step(m, d)
    nv = m.nv
    x0 = np.r_[d.qpos - q0, d.qvel]          # hinge joints only: qpos and qvel share the indexing
    lam, V = np.linalg.eig(A)
    el = np.abs(lam) > cutoff_w
    c = np.linalg.solve(V, x0)[el]
    t = np.arange(0.0, 3 * 2 * np.pi / np.abs(lam[el]).min(), 1e-3)
    theta_el = (np.exp(np.outer(t, lam[el])) * c) @ V[np.ix_(arm.theta_dof, np.flatnonzero(el))].T
    return np.abs(theta_el.real).max(axis=0)


def test_sizing_rule_gives_the_declared_ratio_on_every_joint(two_link):
    """The blows the rule sized, on the plant linearised at rest independently (MuJoCo's own step for
    the impulse, finite differences for the dynamics): the elastic vibration of each joint's own link
    angle peaks at vibration_to_noise x sigma (= 100 x 1e-4 rad) within 2 %, on both joints and in
    both tests; a fixed 0.05 N m s blow gives ratios a factor ~20 apart."""
    arm, nom, res = two_link
    cutoff_w = 2 * np.pi * _rigid_cutoff(nom, np.zeros(2), nom.gravity(np.zeros(2)))
    ratios, fixed = [], []
    for i in range(2):
        ratios.append(elastic_peaks(arm, np.zeros(2), res.hammer_impulse[i], arm.theta_dof[i], cutoff_w)[i] / 1e-4)
        ratios.append(elastic_peaks(arm, np.zeros(2), res.motor_impulse[i], arm.phi_dof[i], cutoff_w)[i] / 1e-4)
        fixed.append(elastic_peaks(arm, np.zeros(2), 0.05, arm.theta_dof[i], cutoff_w)[i] / 1e-4)
    print(f"sized impulses hammer {res.hammer_impulse}, motor {res.motor_impulse}: ratios {ratios}; "
          f"fixed 0.05 N m s blows: {fixed}")
    np.testing.assert_allclose(ratios, 100.0, rtol=0.02)
    assert max(fixed) / min(fixed) > 10


def test_sizing_rule_fixed_and_errors():
    nom = NominalModel.build("single_link")
    h, m = size_impulses(IdentificationSpec(hammer_impulse=0.07, motor_impulse=0.02), nom, np.zeros(1), 1e-4,
                         0.2, 1e-3)
    assert (h.tolist(), m.tolist()) == ([0.07], [0.02])
    with pytest.raises(IdentificationError, match="needs a sensor with noise"):
        size_impulses(IdentificationSpec(impulse_rule="vibration-to-noise"), nom, np.zeros(1), 0.0, 0.2, 1e-3)
    for kw, match in ((dict(impulse_rule="hard"), "impulse_rule = 'hard': allowed: fixed, vibration-to-noise"),
                      (dict(vibration_to_noise=50.0), "vibration_to_noise is the target of impulse_rule"),
                      (dict(impulse_rule="vibration-to-noise", hammer_impulse=0.1), "hammer_impulse is the impulse"),
                      (dict(impulse_rule="vibration-to-noise", vibration_to_noise=-1.0), "must be > 0")):
        with pytest.raises(IdentificationError, match=match) as info:
            IdentificationSpec(**kw)
        assert "\n" not in str(info.value)
    with pytest.raises(ParameterError, match="shaping_form = 'full': allowed: coupled, per-joint"):
        make_controller("stochastic", {"shaping_form": "full"})
