"""Episode metrics, computed from the recorded time series alone (never by re-running physics).

The tracking error is ``e(t) = theta(t) - theta_d(t)``; with several joints its size at each instant
is the Euclidean norm over joints. Angles in rad, torques in N m, times in s and µs.
"""

from __future__ import annotations

import numpy as np

__all__ = ["METRICS", "episode_metrics", "residual_oscillation", "torque_smoothness"]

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
}

_TRACKING = ("rms_error", "max_error", "max_error_after_motion", "residual_oscillation", "rms_torque",
             "peak_torque", "rms_deflection", "torque_smoothness")


def residual_oscillation(t: np.ndarray, e: np.ndarray) -> float:
    """Oscillation left in ``e`` (rad): half the peak-to-peak of each joint's error after removing its
    straight-line trend, Euclidean norm over joints.

    Parameters
    ----------
    t : ndarray, shape (m,)
    e : ndarray, shape (m, n)
    """
    if len(t) < 3:
        return float("nan")
    X = np.stack([np.ones_like(t), t - t.mean()], axis=1)
    coef, *_ = np.linalg.lstsq(X, e, rcond=None)
    r = e - X @ coef
    return float(np.linalg.norm((r.max(axis=0) - r.min(axis=0)) / 2))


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


def episode_metrics(t: np.ndarray, theta: np.ndarray, theta_d: np.ndarray, tau: np.ndarray,
                    deflection: np.ndarray, compute_ns: np.ndarray, dt: float, t_motion_end: float,
                    finished: bool) -> dict[str, float]:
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
        out["residual_oscillation"] = residual_oscillation(t[after], (theta - theta_d)[after])
        out["rms_torque"] = float(np.sqrt(np.mean(np.sum(tau**2, axis=1))))
        out["peak_torque"] = float(np.abs(tau).max())
        out["rms_deflection"] = float(np.sqrt(np.mean(np.sum(deflection**2, axis=1))))
        out["torque_smoothness"] = torque_smoothness(tau)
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
