"""Episode metrics, computed from the recorded time series alone (never by re-running physics).

The tracking error is ``e(t) = theta(t) - theta_d(t)``; with several joints its size at each instant
is the Euclidean norm over joints. Angles in rad, torques in N m, times in s and µs.
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["METRICS", "episode_metrics", "residual_oscillation", "torque_smoothness", "torque_excess",
           "torque_rate", "RINGING_BAND", "RINGING_DAMPING", "MECHANICAL_BAND"]

#: The band searched for ringing, as multiples of the lowest and highest nominal elastic frequency:
#: feedback moves the closed-loop elastic mode (a stiff motor loop lowers it towards sqrt(K/J_l), a
#: loop that pushes on the link raises it), so the band spans half the lowest to three times the highest.
RINGING_BAND = (0.5, 3.0)
#: Damping ratios of the damped sinusoids fitted for ringing (0: a sustained oscillation).
RINGING_DAMPING = (0.0, 0.02, 0.05, 0.1, 0.2)
#: The arm's mechanical band, as a multiple of the highest nominal elastic frequency: the cut-off of
#: the low-pass through which the torque's rate is judged (:func:`torque_rate`). Above it the spring
#: filters the torque before it reaches the link; it is where encoder noise amplified by a derivative
#: gain lives.
MECHANICAL_BAND = 3.0

#: Metric names with their units, in the order of the results columns.
METRICS = {
    "rms_error": "rad",
    "max_error": "rad",
    "max_error_after_motion": "rad",
    "residual_oscillation": "rad",
    "rms_torque": "N m",
    "peak_torque": "N m",
    "rms_deflection": "rad",
    "compute_us_mean": "µs",
    "compute_us_p99": "µs",
    "realtime_margin": "-",
    "torque_smoothness": "N m",
    "peak_torque_cmd": "N m",
    "torque_cmd_ratio": "-",
    "torque_excess": "N m",
    "torque_rate": "N m/s",
    "rms_torque_needed": "N m",
    "torque_rate_needed": "N m/s",
}

_TRACKING = ("rms_error", "max_error", "max_error_after_motion", "residual_oscillation", "rms_torque",
             "peak_torque", "rms_deflection", "torque_smoothness", "peak_torque_cmd", "torque_cmd_ratio", "torque_excess",
             "torque_rate", "rms_torque_needed", "torque_rate_needed")


def _trend_basis(s: np.ndarray) -> np.ndarray:
    """What is not ringing: a quadratic and decaying exponentials with time constants from 3 % to 30 %
    of the window (a monotone approach to the path, a lag dying out), shape (m, 7)."""
    T = max(float(s[-1]), 1e-300)
    cols = [np.ones_like(s), s / T, (s / T) ** 2] + [np.exp(-s / (f * T)) for f in (0.03, 0.07, 0.15, 0.3)]
    return np.stack(cols, axis=1)


@functools.lru_cache(maxsize=16)
def _ringing_basis(m: int, h: float, lo: float, hi: float) -> tuple:
    """The damped sinusoids of :func:`residual_oscillation` on ``m`` samples ``h`` apart, with the
    trend projected out, and their 2x2 normal equations (computed once per window and band)."""
    s = np.arange(m) * h
    grid = np.exp(np.arange(np.log(lo), np.log(hi) + 1e-12, np.log(1.015)))
    W = np.repeat(grid, len(RINGING_DAMPING))
    Z = np.tile(np.asarray(RINGING_DAMPING), len(grid))
    env = np.exp(-np.outer(s, Z * W))                                   # (m, k)
    Q, _ = np.linalg.qr(_trend_basis(s))

    def beyond_trend(x: np.ndarray) -> np.ndarray:
        return x - Q @ (Q.T @ x)

    c0, s0 = env * np.cos(np.outer(s, W)), env * np.sin(np.outer(s, W))
    c, sn = beyond_trend(c0), beyond_trend(s0)
    g_cc, g_cs, g_ss = (c * c).sum(0), (c * sn).sum(0), (sn * sn).sum(0)   # the 2x2 normal equations
    det = g_cc * g_ss - g_cs**2
    ok = det > 1e-12 * (g_cc + g_ss) ** 2
    # mean squares of the sinusoids themselves: the fitted one's RMS from its coefficients
    raw = ((c0 * c0).mean(0), (c0 * s0).mean(0), (s0 * s0).mean(0))
    out = (Q, c, sn, g_cc, g_cs, g_ss, np.where(ok, det, 1.0), ok, *raw)
    for a in out:
        a.flags.writeable = False          # cached and shared between calls
    return out[:8] + (out[8:],)


def residual_oscillation(t: np.ndarray, e: np.ndarray, omegas) -> float:
    """Ringing left in ``e`` (rad): the amplitude of the damped sinusoid, at a frequency near the arm's
    elastic modes, that best explains the error beyond its trend; Euclidean norm over joints.

    Per joint, ``e(s) ≈ trend(s) + exp(-zeta w s) (a cos w s + b sin w s)`` (s from the window's start)
    is fitted by least squares for every ``w`` of a geometric grid (1.5 % steps) over
    :data:`RINGING_BAND` times the lowest and highest of ``omegas`` and every ``zeta`` of
    :data:`RINGING_DAMPING`; the trend is a quadratic plus decaying exponentials (:func:`_trend_basis`),
    so a monotone decay is no ringing. The fit that explains most of the variance beyond the trend
    gives the amplitude: ``sqrt(2) ×`` the RMS over the window of its damped sinusoid (the amplitude
    of a sustained sinusoid; ``A sqrt((1 - exp(-2 sigma T)) / (2 sigma T))`` for one decaying at the
    rate sigma over a window of length T).

    Parameters
    ----------
    t : ndarray, shape (m,)
        Times (s), uniformly spaced.
    e : ndarray, shape (m, n)
        Error (rad).
    omegas : sequence of float
        The nominal elastic modes' natural frequencies (rad/s).

    Returns
    -------
    float
        NaN for fewer than 8 samples, no frequency, or a window shorter than a quarter period of the
        highest frequency of the band (in a shorter window than a quarter period of its lowest, the band
        starts at the frequency with a quarter period in the window).
    """
    w = np.asarray(list(omegas), dtype=float)
    w = w[np.isfinite(w) & (w > 0)]
    if len(t) < 8 or not len(w):
        return float("nan")
    e = np.asarray(e, dtype=float).reshape(len(t), -1)
    s = np.asarray(t, dtype=float) - float(t[0])
    # the band, from no lower than a quarter period in the window (a slower fit is ill-posed)
    lo, hi = max(RINGING_BAND[0] * w.min(), np.pi / 2 / max(float(s[-1]), 1e-300)), RINGING_BAND[1] * w.max()
    if lo > hi:
        return float("nan")
    # Thin the samples to 20 per period of the highest frequency (the fit needs no more).
    step = max(1, int((2 * np.pi / hi / 20) / max(float(s[1] - s[0]), 1e-300)))
    s, e = s[::step], e[::step]
    Q, c, sn, g_cc, g_cs, g_ss, det, ok, (m_cc, m_cs, m_ss) = _ringing_basis(len(s), float(s[1] - s[0]), lo, hi)
    r = e - Q @ (Q.T @ e)                                               # (m, n), beyond the trend
    r_c, r_s = c.T @ r, sn.T @ r                                        # (k, n)
    a = (g_ss[:, None] * r_c - g_cs[:, None] * r_s) / det[:, None]
    b = (g_cc[:, None] * r_s - g_cs[:, None] * r_c) / det[:, None]
    explained = np.where(ok[:, None], a * r_c + b * r_s, -np.inf)      # variance explained by each fit
    # The amplitude of the sinusoid with the fitted damped sinusoid's RMS over the window: A for a
    # sustained oscillation, less for one that dies out within the window.
    best = np.argmax(explained, axis=0)
    cols = np.arange(e.shape[1])
    ab, bb = a[best, cols], b[best, cols]
    ms = ab**2 * m_cc[best] + 2 * ab * bb * m_cs[best] + bb**2 * m_ss[best]
    return float(np.linalg.norm(np.sqrt(2.0 * np.maximum(ms, 0.0))))


def torque_smoothness(tau: np.ndarray) -> float:
    """How much the torque jumps from one control period to the next (N m): the standard deviation
    over time of each joint's change ``tau[k+1] - tau[k]``, Euclidean norm over joints.

    The torque-smoothness criterion of the double_pendulum benchmark (dfki-ric-underactuated-lab,
    ``get_tau_smoothness``: the std of the changes of the torque signal), which sums the joints'
    values; here the norm over joints, as every other flexbench metric. It is per control period,
    so it compares controllers at the same control period. Zero for a constant or linearly ramping
    torque; white noise of std s on the torque gives s sqrt(2).

    Parameters
    ----------
    tau : ndarray, shape (m, n)
        Torque at each control instant (N m).
    """
    if len(tau) < 3:
        return float("nan")
    return float(np.linalg.norm(np.std(np.diff(tau, axis=0), axis=0)))


def torque_excess(tau: np.ndarray, tau_needed: np.ndarray) -> float:
    """Torque spent beyond what the move needs (N m): ``sqrt(max(0, mean ‖tau‖^2 - mean ‖tau_needed‖^2))``.

    For ``tau = tau_needed + w`` with ``w`` uncorrelated with ``tau_needed`` it is the RMS of ``w``;
    zero for a controller that commands exactly the nominal inverse dynamics of the path
    (:func:`flexbench.move_needs.needed_torque`), and for one that commands less (it pays in tracking).

    Parameters
    ----------
    tau, tau_needed : ndarray, shape (m, n)
        Commanded and needed torque at the same instants (N m).
    """
    if len(tau) == 0:
        return float("nan")
    d = float(np.mean(np.sum(np.asarray(tau, dtype=float) ** 2, axis=1))
              - np.mean(np.sum(np.asarray(tau_needed, dtype=float) ** 2, axis=1)))
    return float(np.sqrt(max(d, 0.0)))


def torque_rate(tau: np.ndarray, dt: float, cutoff: float) -> float:
    """RMS rate of change of a torque inside the arm's mechanical band (N m/s): the torque through a
    zero-phase second-order Butterworth low-pass at ``cutoff`` (rad/s; forward and backward, so the
    magnitude is squared and there is no lag), differentiated by central differences, RMS over time,
    Euclidean norm over joints. Without the filter (``cutoff`` at or above the Nyquist frequency,
    or too few samples to pad it) the raw torque is differentiated.

    A ramp ``tau = r t`` gives ``|r|``; ``A sin(w t)`` well inside the band ``A w / sqrt(2)``.

    Parameters
    ----------
    tau : ndarray, shape (m, n)
    dt : float
        Sample period (s).
    cutoff : float
        The low-pass's corner (rad/s).
    """
    from scipy.signal import butter, sosfiltfilt

    x = np.asarray(tau, dtype=float)
    if len(x) < 3:
        return float("nan")
    f_c, f_n = cutoff / (2 * np.pi), 0.5 / dt
    if 0 < f_c < f_n and len(x) > 3 * 7:                   # sosfiltfilt's default padding of a 2nd-order section
        x = sosfiltfilt(butter(2, f_c, fs=1.0 / dt, output="sos"), x, axis=0)
    rate = np.gradient(x, dt, axis=0)
    return float(np.sqrt(np.mean(np.sum(rate**2, axis=1))))


def episode_metrics(t: np.ndarray, theta: np.ndarray, theta_d: np.ndarray, tau: np.ndarray,
                    deflection: np.ndarray, compute_ns: np.ndarray, dt: float, t_motion_end: float,
                    finished: bool, tau_cmd: np.ndarray | None = None, tau_needed: np.ndarray | None = None,
                    omegas=(), torque_limit: np.ndarray | None = None) -> dict[str, float]:
    """All metrics of one episode.

    Parameters
    ----------
    t : ndarray, shape (m,)
        Control instants (s).
    theta, theta_d : ndarray, shape (m, n)
        Link angle and desired link angle (rad).
    tau : ndarray, shape (m, n)
        Applied motor torque (N m).
    deflection : ndarray, shape (m, n)
        Spring deflection phi - theta (rad).
    compute_ns : ndarray, shape (m,)
        Controller wall time per step (ns).
    dt : float
        Control period (s); ``realtime_margin = dt / p99 compute time``.
    t_motion_end : float
        End of the desired motion (s).
    finished : bool
        Whether the episode ran to its end; if not, the tracking metrics are NaN (the status and
        t_end say what happened) and only the compute-time metrics are given.
    tau_cmd : ndarray, shape (m, n), optional
        Torque the controller commanded (N m); default ``tau``. ``peak_torque_cmd``, ``torque_excess``
        and ``torque_rate`` are of the command: the controller's, not injected noise's or a lag's.
    tau_needed : ndarray, shape (>= m, n), optional
        The nominal model's exact motor torque along the path (:mod:`flexbench.move_needs`); without
        it ``torque_excess``, ``torque_rate``, ``rms_torque_needed`` and ``torque_rate_needed`` are NaN.
    omegas : sequence of float
        The nominal elastic frequencies (rad/s): the band of ``residual_oscillation`` and the
        mechanical band of ``torque_rate`` (:data:`MECHANICAL_BAND`); without them both are NaN.
    torque_limit : ndarray, shape (n,), optional
        The motors' limits (N m): ``torque_cmd_ratio`` is the largest over joints of the peak
        command over the joint's own limit (the saturation criterion's); ``torque_excess`` and
        ``torque_rate`` take the command clipped to them (what the motor can follow). Without it
        ``torque_cmd_ratio`` is NaN.

    Returns
    -------
    dict
        The keys of :data:`METRICS`.
    """
    out: dict[str, float] = {}
    if finished and len(t):
        e = np.linalg.norm(theta - theta_d, axis=1)
        after = t >= t_motion_end
        out["rms_error"] = float(np.sqrt(np.mean(e**2)))
        out["max_error"] = float(e.max())
        out["max_error_after_motion"] = float(e[after].max()) if after.any() else float("nan")
        out["residual_oscillation"] = residual_oscillation(t[after], (theta - theta_d)[after], omegas)
        out["rms_torque"] = float(np.sqrt(np.mean(np.sum(tau**2, axis=1))))
        out["peak_torque"] = float(np.abs(tau).max())
        out["rms_deflection"] = float(np.sqrt(np.mean(np.sum(deflection**2, axis=1))))
        out["torque_smoothness"] = torque_smoothness(tau)
        # contiguous: numpy's summation order depends on the memory layout, and a batched run hands
        # over a strided view of its commands (bit-identical results for any batch size)
        cmd = np.ascontiguousarray(tau if tau_cmd is None else tau_cmd, dtype=float)
        out["peak_torque_cmd"] = float(np.abs(cmd).max())
        out["torque_cmd_ratio"] = float("nan")
        if torque_limit is not None:
            lim = np.broadcast_to(np.asarray(torque_limit, dtype=float), cmd.shape[1:])
            # each joint against its own motor: a wrist's 12 N m is not judged by a shoulder's 87
            out["torque_cmd_ratio"] = float(np.max(np.abs(cmd).max(axis=0) / lim))
            cmd = np.clip(cmd, -lim, lim)
        w_max = max(omegas) if len(omegas) else float("nan")
        if tau_needed is not None:
            need = np.ascontiguousarray(np.asarray(tau_needed, dtype=float)[:len(t)])
            out["torque_excess"] = torque_excess(cmd, need)
            out["rms_torque_needed"] = float(np.sqrt(np.mean(np.sum(need**2, axis=1))))
            cut = MECHANICAL_BAND * w_max
            out["torque_rate"] = torque_rate(cmd - need, dt, cut) if np.isfinite(cut) else float("nan")
            out["torque_rate_needed"] = torque_rate(need, dt, cut) if np.isfinite(cut) else float("nan")
        else:
            out.update(torque_excess=float("nan"), rms_torque_needed=float("nan"), torque_rate=float("nan"),
                       torque_rate_needed=float("nan"))
    else:
        out.update({k: float("nan") for k in _TRACKING})
    if len(compute_ns):
        us = compute_ns / 1e3
        out["compute_us_mean"] = float(us.mean())
        out["compute_us_p99"] = float(np.percentile(us, 99))
        out["realtime_margin"] = float(dt * 1e6 / out["compute_us_p99"]) if out["compute_us_p99"] > 0 else float("inf")
    else:
        out.update(compute_us_mean=float("nan"), compute_us_p99=float("nan"), realtime_margin=float("nan"))
    return {k: out[k] for k in METRICS}
