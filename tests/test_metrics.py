"""Tests of flexbench.metrics: episode_metrics and residual_oscillation on synthetic signals with
hand-computed values (no physics)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexbench.metrics import METRICS, episode_metrics, residual_oscillation

DT = 1e-3


def _signals(t, e, tau=None, deflection=None, compute_ns=None):
    """theta = e, theta_d = 0 (so theta - theta_d = e), shapes (m, n)."""
    e = np.asarray(e, dtype=float)
    if e.ndim == 1:
        e = e[:, None]
    m, n = e.shape
    tau = np.zeros((m, n)) if tau is None else np.asarray(tau, dtype=float).reshape(m, -1)
    deflection = np.zeros((m, n)) if deflection is None else np.asarray(deflection, dtype=float).reshape(m, -1)
    compute_ns = np.full(m, 1000, dtype=np.int64) if compute_ns is None else np.asarray(compute_ns)
    return dict(t=np.asarray(t, dtype=float), theta=e, theta_d=np.zeros_like(e), tau=tau,
                deflection=deflection, compute_ns=compute_ns)


def test_keys_are_the_metrics_in_order():
    t = np.arange(10) * DT
    out = episode_metrics(**_signals(t, np.zeros(10)), dt=DT, t_motion_end=0.005, finished=True)
    assert list(out) == list(METRICS)
    assert all(isinstance(v, float) for v in out.values())


def test_rms_and_max_of_a_known_error():
    # e(t) = t on t = 0, 1, ..., 9 ms: RMS = sqrt(mean(t^2)), max = 9 ms.
    t = np.arange(10) * DT
    e = t.copy()
    out = episode_metrics(**_signals(t, e), dt=DT, t_motion_end=1.0, finished=True)
    assert out["rms_error"] == pytest.approx(math.sqrt(sum((k * DT) ** 2 for k in range(10)) / 10), rel=1e-12)
    assert out["max_error"] == pytest.approx(9 * DT, rel=1e-12)
    # No sample at or after t_m = 1 s: nothing after the motion.
    assert math.isnan(out["max_error_after_motion"])
    assert math.isnan(out["residual_oscillation"])


def test_theta_minus_theta_d_is_the_error():
    t = np.arange(5) * DT
    theta = np.full((5, 1), 0.7)
    theta_d = np.full((5, 1), 0.5)
    out = episode_metrics(t, theta, theta_d, np.zeros((5, 1)), np.zeros((5, 1)), np.full(5, 1000), DT, 0.0, True)
    assert out["rms_error"] == pytest.approx(0.2)
    assert out["max_error"] == pytest.approx(0.2)


def test_max_after_motion_ignores_the_error_during_the_motion():
    t = np.arange(100) * DT                       # 0 .. 0.099 s
    e = np.zeros(100)
    e[10] = -0.5                                  # large error during the motion
    e[60] = 0.03                                  # after t_m = 0.05
    e[50] = -0.04                                 # exactly at t_m: counts as after the motion
    out = episode_metrics(**_signals(t, e), dt=DT, t_motion_end=0.05, finished=True)
    assert out["max_error"] == pytest.approx(0.5)
    assert out["max_error_after_motion"] == pytest.approx(0.04)


def test_euclidean_norm_over_joints():
    # e = (3, 4) * c at every instant: |e| = 5 c.
    t = np.arange(20) * DT
    c = 0.01
    e = np.tile([3 * c, 4 * c], (20, 1))
    out = episode_metrics(**_signals(t, e), dt=DT, t_motion_end=0.0, finished=True)
    assert out["rms_error"] == pytest.approx(5 * c)
    assert out["max_error"] == pytest.approx(5 * c)
    assert out["max_error_after_motion"] == pytest.approx(5 * c)
    # A constant error has no oscillation.
    assert out["residual_oscillation"] == pytest.approx(0.0, abs=1e-15)


def test_residual_oscillation_of_sinusoid_plus_trend_is_its_amplitude():
    # After t_m = 1 s: e = a + b t + A cos(w (t - t_mid)) on [1, 2] s. The cosine is even about the
    # middle of the window, so the fitted straight line is exactly a + b t (plus the cosine's mean)
    # and half the peak-to-peak of the residual is A (both peaks are sampled).
    t = np.round(np.arange(2001) * DT, 12)       # 0 .. 2 s
    A, w = 0.01, 2 * np.pi * 5.0
    t_mid = 1.5
    e = np.where(t < 1.0, 0.3 * np.sin(7 * t), 0.02 - 0.05 * t + A * np.cos(w * (t - t_mid)))
    out = episode_metrics(**_signals(t, e), dt=DT, t_motion_end=1.0, finished=True)
    assert out["residual_oscillation"] == pytest.approx(A, rel=1e-9)
    # Direct call on the window.
    after = t >= 1.0
    assert residual_oscillation(t[after], e[after][:, None]) == pytest.approx(A, rel=1e-9)


def test_residual_oscillation_sine_many_periods():
    # A sine over many whole periods with a steep trend: the fit leaves the amplitude within 1 %.
    t = np.arange(0, 10, DT)
    A = 2e-3
    e = 1.0 + 3.0 * t + A * np.sin(2 * np.pi * 10 * t)
    assert residual_oscillation(t, e[:, None]) == pytest.approx(A, rel=1e-2)


def test_residual_oscillation_norm_over_joints():
    t = np.round(np.arange(1001) * DT, 12)
    c = np.cos(2 * np.pi * 4 * (t - 0.5))
    e = np.stack([0.003 * c + 0.1 * t, 0.004 * c - 2.0 * t], axis=1)
    assert residual_oscillation(t, e) == pytest.approx(0.005, rel=1e-9)


def test_residual_oscillation_needs_three_samples():
    assert math.isnan(residual_oscillation(np.array([0.0, 1.0]), np.zeros((2, 1))))


def test_torque_rms_and_peak():
    # Two joints: tau = (3, 4) then (0, -12): per-instant |tau|^2 = 25, 144 -> RMS sqrt(169 / 2);
    # peak = max |tau_i| over joints and time = 12.
    t = np.array([0.0, DT])
    tau = np.array([[3.0, 4.0], [0.0, -12.0]])
    defl = np.array([[0.1, 0.0], [0.0, 0.2]])
    out = episode_metrics(**_signals(t, np.zeros((2, 2)), tau=tau, deflection=defl), dt=DT, t_motion_end=0.0,
                          finished=True)
    assert out["rms_torque"] == pytest.approx(math.sqrt((25 + 144) / 2))
    assert out["peak_torque"] == pytest.approx(12.0)
    assert out["rms_deflection"] == pytest.approx(math.sqrt((0.01 + 0.04) / 2))


def test_compute_time_mean_p99_and_realtime_margin():
    # 1 .. 100 µs: mean 50.5, p99 (linear interpolation) = 99 + 0.01 * (100 - 99) = 99.01 µs.
    m = 100
    t = np.arange(m) * DT
    ns = np.arange(1, m + 1, dtype=np.int64) * 1000
    out = episode_metrics(**_signals(t, np.zeros(m), compute_ns=ns), dt=DT, t_motion_end=0.0, finished=True)
    assert out["compute_us_mean"] == pytest.approx(50.5)
    assert out["compute_us_p99"] == pytest.approx(99.01)
    assert out["realtime_margin"] == pytest.approx(1000.0 / 99.01)   # dt = 1000 µs


def test_realtime_margin_with_zero_compute_time_is_infinite():
    t = np.arange(5) * DT
    out = episode_metrics(**_signals(t, np.zeros(5), compute_ns=np.zeros(5, dtype=np.int64)), dt=DT,
                          t_motion_end=0.0, finished=True)
    assert out["realtime_margin"] == math.inf


def test_not_finished_gives_nan_tracking_metrics_but_compute_times():
    t = np.arange(50) * DT
    ns = np.full(50, 2000, dtype=np.int64)
    out = episode_metrics(**_signals(t, np.ones(50), tau=np.ones(50), compute_ns=ns), dt=DT, t_motion_end=0.01,
                          finished=False)
    for k in ("rms_error", "max_error", "max_error_after_motion", "residual_oscillation", "rms_torque",
              "peak_torque", "rms_deflection"):
        assert math.isnan(out[k]), k
    assert out["compute_us_mean"] == pytest.approx(2.0)
    assert out["compute_us_p99"] == pytest.approx(2.0)
    assert out["realtime_margin"] == pytest.approx(500.0)


def test_empty_episode_is_all_nan():
    empty = np.zeros((0, 1))
    out = episode_metrics(np.zeros(0), empty, empty, empty, empty, np.zeros(0, dtype=np.int64), DT, 0.1, False)
    assert set(out) == set(METRICS)
    assert all(math.isnan(v) for v in out.values())
