"""Tests of flexbench.metrics: episode_metrics and residual_oscillation on synthetic signals with
hand-computed values (no physics)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexbench.metrics import METRICS, episode_metrics, residual_oscillation, torque_excess, torque_rate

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
    # Without the elastic frequencies there is no ringing measure.
    assert math.isnan(out["residual_oscillation"])


W_E = 19.05      # the single link's nominal elastic frequency (rad/s)
T1 = np.round(np.arange(1001) * DT, 12)      # the leaderboard's 1 s after the motion


@pytest.mark.parametrize("tau", [0.05, 0.1, 0.2, 0.3, 0.5, 1.0])
def test_a_monotone_decay_does_not_ring(tau):
    # The case: e(t) = 45 mrad exp(-t / 0.2) over 1 s has no ringing (< 1 mrad); the old
    # half-range-about-a-line measure gave 12.9 mrad. Decays from 50 ms to 1 s all stay below 1 mrad.
    e = 0.045 * np.exp(-T1 / tau)
    assert residual_oscillation(T1, e[:, None], [W_E]) < 1e-3


@pytest.mark.parametrize("ratio", [1.0, 2.0])
@pytest.mark.parametrize("phase", [0.0, 1.0, 2.5])
def test_ringing_at_the_elastic_frequency_and_twice_it_is_found(ratio, phase):
    # 15 mrad at the elastic frequency, and at twice it, on top of the monotone decay: found within 10 %.
    e = 0.015 * np.sin(ratio * W_E * T1 + phase) + 0.045 * np.exp(-T1 / 0.2)
    assert residual_oscillation(T1, e[:, None], [W_E]) == pytest.approx(0.015, rel=0.1)


def test_ringing_of_a_damped_sinusoid_is_its_rms_amplitude():
    # exp(-sigma t) A cos(w t), sigma = zeta w with zeta = 0.05 (on the fitted grid of damping ratios), w = 1.3 w_e,
    # over T = 1 s: sqrt(2) x its RMS = A sqrt((1 - exp(-2 sigma T)) / (2 sigma T)) (the cosine's square
    # averages to 1/2 over the window's ~5 periods; the frequency grid's 1.5 % steps cost < 3 %).
    A, w = 0.01, 1.3 * W_E
    sigma = 0.05 * w
    e = A * np.exp(-sigma * T1) * np.cos(w * T1) + 0.002 * T1
    expected = A * math.sqrt((1 - math.exp(-2 * sigma)) / (2 * sigma))
    assert residual_oscillation(T1, e[:, None], [W_E]) == pytest.approx(expected, rel=0.03)


def test_ringing_is_blind_to_white_noise_and_outside_the_band():
    rng = np.random.default_rng(1)
    assert residual_oscillation(T1, rng.normal(0, 1e-4, (1001, 1)), [W_E]) < 5e-5
    # a 1 mrad oscillation at 10x the elastic frequency (outside [0.5, 3] x) is mostly not taken for
    # ringing of the arm (what leaks in is the damped fits' overlap with it over a finite window)
    assert residual_oscillation(T1, 1e-3 * np.sin(10 * W_E * T1)[:, None], [W_E]) < 4e-4


def test_residual_oscillation_norm_over_joints():
    e = np.stack([0.003 * np.cos(W_E * T1) + 0.1 * T1, 0.004 * np.sin(30.0 * T1) - 2.0 * T1], axis=1)
    assert residual_oscillation(T1, e, [W_E, 30.0]) == pytest.approx(0.005, rel=0.03)


def test_residual_oscillation_needs_samples_frequencies_and_a_long_enough_window():
    assert math.isnan(residual_oscillation(np.array([0.0, 1.0]), np.zeros((2, 1)), [W_E]))
    assert math.isnan(residual_oscillation(T1, np.zeros((1001, 1)), []))
    # shorter than a quarter period of the highest frequency searched (3 x 1 rad/s)
    assert math.isnan(residual_oscillation(T1[:100], np.zeros((100, 1)), [1.0]))
    # a short window searches from the frequency with a quarter period in it: 0.1 s, 15.7 rad/s up
    e = 0.004 * np.sin(2 * W_E * T1[:101])
    assert residual_oscillation(T1[:101], e[:, None], [W_E]) == pytest.approx(0.004, rel=0.1)


def test_euclidean_norm_over_joints_of_ringing_through_episode_metrics():
    t = np.round(np.arange(2001) * DT, 12)
    e = np.where(t < 1.0, 0.3 * np.sin(7 * t), 0.02 - 0.05 * t + 0.01 * np.cos(W_E * (t - 1.5)))
    out = episode_metrics(**_signals(t, e), dt=DT, t_motion_end=1.0, finished=True, omegas=[W_E])
    assert out["residual_oscillation"] == pytest.approx(0.01, rel=0.02)
    assert math.isnan(episode_metrics(**_signals(t, e), dt=DT, t_motion_end=1.0, finished=True)["residual_oscillation"])


def test_torque_excess_closed_forms():
    rng = np.random.default_rng(2)
    need = np.stack([3.0 * np.sin(np.arange(5000) * 0.01), np.full(5000, 2.0)], axis=1)
    assert torque_excess(need, need) == 0.0
    assert torque_excess(0.5 * need, need) == 0.0                 # less than needed: no excess
    w = rng.normal(0, 0.4, need.shape)
    # sqrt(mean|need + w|^2 - mean|need|^2) = sqrt(2 * 0.4^2) up to the sample's correlation
    assert torque_excess(need + w, need) == pytest.approx(0.4 * math.sqrt(2), rel=0.03)
    assert torque_excess(np.array([[5.0]]), np.array([[3.0]])) == pytest.approx(4.0)   # sqrt(25 - 9)


def test_torque_rate_closed_forms():
    t = np.arange(4000) * DT
    ramp = np.stack([2.0 * t, -1.5 * t], axis=1)
    # a ramp is passed by the zero-phase filter (away from the ends): |rate| = 2.5; the ends' transients
    # cost < 2 %
    assert torque_rate(ramp, DT, 60.0) == pytest.approx(2.5, rel=0.02)
    # A sin(w t) well inside the band: A w / sqrt(2), attenuated by |H|^2 = 1 / (1 + (w/w_c)^4)
    A, w, wc = 0.7, 5.0, 60.0
    x = A * np.sin(w * t)[:, None]
    assert torque_rate(x, DT, wc) == pytest.approx(A * w / math.sqrt(2) / (1 + (w / wc) ** 4), rel=0.02)
    # noise at the control rate is removed: 1 N m white noise has a raw RMS rate of ~1000 N m/s
    noise = np.random.default_rng(3).normal(0, 1.0, (4000, 1))
    assert torque_rate(noise, DT, 60.0) < 0.03 * torque_rate(noise, DT, 1e9)


def test_command_metrics_through_episode_metrics():
    t = np.arange(3000) * DT
    need = np.stack([np.sin(t)], axis=1)
    cmd = need + 0.3
    applied = np.clip(cmd + 40.0, -50, 50)        # e.g. injected noise that the controller did not command
    out = episode_metrics(**_signals(t, np.zeros(3000), tau=applied), dt=DT, t_motion_end=1.0, finished=True,
                          tau_cmd=cmd, tau_needed=need, omegas=[W_E])
    assert out["peak_torque"] == pytest.approx(np.abs(applied).max())
    assert out["peak_torque_cmd"] == pytest.approx(np.abs(cmd).max())
    assert out["torque_excess"] == pytest.approx(math.sqrt(np.mean(cmd**2) - np.mean(need**2)))
    assert out["rms_torque_needed"] == pytest.approx(math.sqrt(np.mean(need**2)))
    assert out["torque_rate"] == pytest.approx(0.0, abs=1e-9)      # cmd - need is constant
    assert out["torque_rate_needed"] == pytest.approx(math.sqrt(np.mean(np.cos(t) ** 2)), rel=0.01)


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


def test_the_torque_cost_takes_the_command_up_to_the_limit():
    # A command of 80 N m on a 50 N m motor: peak_torque_cmd says 80 (saturation), the cost counts 50.
    t = np.arange(2000) * DT
    need = np.zeros((2000, 1))
    cmd = np.full((2000, 1), 80.0)
    out = episode_metrics(**_signals(t, np.zeros(2000), tau=np.full((2000, 1), 50.0)), dt=DT, t_motion_end=1.0,
                          finished=True, tau_cmd=cmd, tau_needed=need, omegas=[W_E], torque_limit=np.array([50.0]))
    assert out["peak_torque_cmd"] == 80.0
    assert out["torque_excess"] == pytest.approx(50.0, rel=1e-12)


def test_the_saturation_ratio_is_each_joint_against_its_own_motor():
    # A Panda-like pair of motors, 87 and 12 N m: a wrist command of 11.9 N m is 99 % of its motor's
    # limit although it is 14 % of the largest; the ratio is the worse joint's.
    m = 2000
    t = np.arange(m) * DT
    cmd = np.zeros((m, 2))
    cmd[500, 0], cmd[700, 1] = 30.0, -11.9
    z = np.zeros((m, 2))
    out = episode_metrics(t, z, z, cmd, z, np.full(m, 1000), DT, 1.0, True, tau_cmd=cmd,
                          torque_limit=np.array([87.0, 12.0]))
    assert out["torque_cmd_ratio"] == pytest.approx(11.9 / 12.0, rel=1e-15)
    assert out["peak_torque_cmd"] == 30.0 and 30.0 / 87.0 < 0.95 < out["torque_cmd_ratio"]
    # without the limits the ratio is not known
    assert math.isnan(episode_metrics(t, z, z, cmd, z, np.full(m, 1000), DT, 1.0, True)["torque_cmd_ratio"])
