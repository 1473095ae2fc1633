"""Closed-loop eigenvalues for any controller: the ERA against independent math.

For the estimator-based controllers the ERA (which never reads the controller's state) must find the
dominant eigenvalues of the exact Jacobian method (which perturbs the EKF state directly); for a
linear dynamic controller of known matrices on the single link, the eigenvalues of the sampled loop
assembled by hand from the linearised plant (ZOH by scipy's expm). Controllers that cannot be
linearised are skipped with the reason, never silently.
"""

from __future__ import annotations

import json
import math
import threading

import numpy as np
import pytest
import scipy.linalg

from flexbench.analysis import LoopModes, closed_loop_eigenvalues, era_eigenvalues, loop_modes
from flexbench.arm import ArmOverrides
from flexbench.controllers import Controller
from flexbench.identify import IdentificationSpec
from flexbench.measurement import MeasurementSpec
from flexbench.report.labels import eigenvalues_from_json, format_eigenvalues
from flexbench.scenario import ControllerSpec, Scenario

from test_controllers import linear_plant

SCEN = Scenario("era", plant=ArmOverrides(eps=0.01), duration=1.0,
                measurement=MeasurementSpec(("theta", "phi"), 1e-4), identification=IdentificationSpec(duration=10.0))
#: The EKF's covariance must have settled for the frozen-covariance Jacobian and the ERA (which sees
#: the covariance evolve) to describe the same loop: after 2 s they agree to 1e-6 1/s and better.
SETTLE, HORIZON = 2.0, 0.4
#: Agreement required between the ERA and the exact Jacobian (1/s); measured: 3e-7 or better.
TOL = 1e-4


class LinearMotorPD(Controller):
    """A linear dynamic controller with a hidden state: xc' = Ac xc + Bc dy, u = Cc xc + Dc dy.

    Motor-side PD on phi with a Tustin dirty derivative (state: the last rate estimate and the last
    phi) plus link-angle feedback; dy = [theta, phi] - their rest values.
    """

    requires = ("theta", "phi")
    kp, kd, k_theta, cutoff_hz = 100.0, 40.0, 10.0, 50.0

    def matrices(self, dt: float):
        T = 1.0 / (2 * math.pi * self.cutoff_hz)
        a, b = (2 * T - dt) / (2 * T + dt), 2.0 / (2 * T + dt)
        Ac = np.array([[a, -b], [0.0, 0.0]])
        Bc = np.array([[0.0, b], [0.0, 1.0]])
        Cc = -self.kd * np.array([[a, -b]])
        Dc = np.array([[-self.k_theta, -self.kp - self.kd * b]])
        return Ac, Bc, Cc, Dc

    def reset(self, context):
        self.Ac, self.Bc, self.Cc, self.Dc = self.matrices(context.dt)
        self.xc = np.zeros(2)
        self.y0 = np.r_[context.ref0[0], context.ref0[0]]     # hanging down: theta = phi = 0, no torque

    def step(self, t, y, ref):
        dy = y - self.y0
        u = self.Cc @ self.xc + self.Dc @ dy
        self.xc = self.Ac @ self.xc + self.Bc @ dy
        return u


class Relay(Controller):
    """Bang-bang on the motor angle: not differentiable at rest."""

    requires = ("phi",)

    def reset(self, context):
        self.phi0 = np.array(context.ref0[0])

    def step(self, t, y, ref):
        return -5.0 * np.sign(y[1:2] - self.phi0)


class Locked(LinearMotorPD):
    """Holds a lock: it cannot be deep-copied."""

    def reset(self, context):
        super().reset(context)
        self.lock = threading.Lock()


def _match(reference: np.ndarray, found: np.ndarray) -> np.ndarray:
    """Distance of each reference eigenvalue to the nearest found one (1/s)."""
    return np.array([np.abs(found - z).min() for z in reference])


@pytest.mark.parametrize("name", ["rigid", "slow", "composite", "stochastic"])
def test_era_matches_the_exact_jacobian(name):
    spec = ControllerSpec(name)
    exact = closed_loop_eigenvalues(SCEN, spec, settle=SETTLE)
    era = era_eigenvalues(SCEN, spec, settle=SETTLE, horizon=HORIZON)
    # The dominant eigenvalues (the four with the largest real parts) are all found ...
    err = _match(exact[:4], era.eigenvalues)
    print(f"{name}: order {era.order}, exact {np.round(exact[:4], 4)}, max |ERA - exact| = {err.max():.2e} 1/s")
    assert err.max() < TOL
    # ... and the ERA finds nothing more unstable than the exact method (no spurious dominant mode).
    assert era.eigenvalues[0].real == pytest.approx(exact[0].real, abs=TOL)
    assert era.nonlinearity < 1e-6 and era.drift == 0.0


def test_the_jacobians_copies_share_the_models_and_give_the_same_bits(monkeypatch):
    # The Jacobian steps a copy of the settled controller per column; the copies share its compiled
    # MuJoCo models (a step does not change them) and copy everything else: the same eigenvalues,
    # bit for bit, as with whole deep copies.
    import copy

    import mujoco

    from flexbench import analysis

    spec = ControllerSpec("composite")
    shared = closed_loop_eigenvalues(SCEN, spec, settle=0.5)
    copies_of = analysis._copies_of
    monkeypatch.setattr(analysis, "_copies_of", lambda c: lambda: copy.deepcopy(c))
    whole = closed_loop_eigenvalues(SCEN, spec, settle=0.5)
    assert np.array_equal(shared, whole)
    ctrl = analysis._RestLoop(SCEN, spec, 0.0).controller
    copies = copies_of(ctrl)
    a, b = copies(), copies()
    models = analysis._models_in(ctrl)
    assert models and all(isinstance(m, mujoco.MjModel) for m in models)
    assert {id(m) for m in analysis._models_in(a)} == {id(m) for m in models} == {id(m) for m in analysis._models_in(b)}
    arrays = [k for k, x in vars(ctrl).items() if isinstance(x, np.ndarray)]
    assert arrays and all(getattr(a, k) is not getattr(ctrl, k) and getattr(a, k) is not getattr(b, k) for k in arrays)
    assert a.ekf is not ctrl.ekf and a.ekf.x is not b.ekf.x


def test_era_matches_an_independently_assembled_linear_loop():
    spec = ControllerSpec(f"{__name__}:LinearMotorPD")
    era = era_eigenvalues(SCEN, spec, settle=0.5, horizon=HORIZON)
    dt = SCEN.control_period
    A, B = linear_plant(0.01)                                  # x = [theta, theta', phi, phi']
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4] = A * dt, B * dt
    E = scipy.linalg.expm(M)                                   # zero-order hold over one period
    Ad, Bd = E[:4, :4], E[:4, 4:]
    Ac, Bc, Cc, Dc = LinearMotorPD().matrices(dt)
    C = np.zeros((2, 4))
    C[0, 0] = C[1, 2] = 1.0                                    # y = [theta, phi]
    Phi = np.block([[Ad + Bd @ Dc @ C, Bd @ Cc], [Bc @ C, Ac]])
    mu = np.linalg.eigvals(Phi).astype(complex)
    # The stored last phi gives mu ~ 0 (lambda ~ -35000 1/s): gone within one sample, unseen by any
    # impulse response; the others must all be found.
    lam = np.log(mu[np.abs(mu) > 1e-3]) / dt
    err = _match(lam, era.eigenvalues)
    print(f"independent {np.round(np.sort_complex(lam), 4)}; max |ERA - independent| = {err.max():.2e} 1/s")
    assert era.order == len(lam) == 5
    assert np.all(err < 1e-3 * np.maximum(1.0, np.abs(lam)))


def test_loop_modes_uses_the_best_method_and_round_trips_through_json():
    exact = loop_modes(SCEN, ControllerSpec("rigid"), settle=0.5)
    assert exact.method == "jacobian"
    era = loop_modes(SCEN, ControllerSpec("pd-gravity"), settle=0.5, horizon=HORIZON)
    assert era.method == "era" and era.order == 5         # plant (4) + the dirty derivative of phi (1)
    for modes in (exact, era):
        data = json.loads(json.dumps(modes.to_json()))
        assert all(isinstance(p, list) and len(p) == 2 and all(isinstance(x, float) for x in p)
                   for p in data["eigenvalues"])
        back = eigenvalues_from_json(data["eigenvalues"])
        np.testing.assert_array_equal(back, modes.eigenvalues)
        assert format_eigenvalues(back, 2) == format_eigenvalues(modes.eigenvalues, 2)
    assert era.eigenvalues[0].real < 0                    # pd-gravity is stable at rest


@pytest.mark.parametrize("target,reason", [("Relay", "not smooth"), ("Locked", "cannot be deep-copied")])
def test_controllers_that_cannot_be_linearised_are_skipped_with_the_reason(target, reason):
    modes = loop_modes(SCEN, ControllerSpec(f"{__name__}:{target}"), settle=0.2, horizon=0.2)
    assert isinstance(modes, LoopModes) and modes.method == "skipped"
    assert reason in modes.reason and modes.eigenvalues.size == 0
    assert modes.to_json() == {"method": "skipped", "eigenvalues": [], "reason": modes.reason}
