"""How the report names and formats things: metrics, sweep axes, numbers and eigenvalues.

Figure labels use matplotlib's mathtext (``$\\theta$``); :func:`plain` strips it for markdown.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence

import numpy as np

from ..results import RESULT_METRICS

__all__ = ["METRIC_NAMES", "METRIC_SHORT", "metric_label", "axis_label", "axis_name", "axis_symbol", "plain", "fmt",
           "format_eigenvalue", "format_eigenvalues", "eigenvalues_from_json", "FAILED"]

#: Human names of the metrics (mathtext), without units.
METRIC_NAMES = {
    "rms_error": r"RMS tracking error $\|e\|$",
    "max_error": r"peak tracking error $\|e\|$",
    "max_error_after_motion": r"peak $\|e\|$ after the motion",
    "residual_oscillation": "residual oscillation",
    "rms_torque": r"RMS torque $\|\tau\|$",
    "peak_torque": r"peak torque $|\tau_i|$",
    "rms_deflection": r"RMS deflection $\|\phi - \theta\|$",
    "compute_us_mean": "compute time per step (mean)",
    "compute_us_p99": "compute time per step (p99)",
    "realtime_margin": "real-time margin",
    "torque_smoothness": r"torque smoothness std $\Delta\tau$",
    "tip_rms_error": r"RMS tip error $\|p - p_d\|$",
    "tip_max_error": r"peak tip error $\|p - p_d\|$",
    "tip_residual_vibration": "residual tip vibration",
    "peak_torque_cmd": r"peak commanded torque $|\tau_i|$",
    "torque_cmd_ratio": "peak commanded torque over its motor's limit, the largest over the joints",
    "torque_excess": "torque beyond the need",
    "torque_rate": "torque rate beyond the need",
    "rms_torque_needed": r"RMS needed torque $\|\tau_{need}\|$",
    "torque_rate_needed": "RMS rate of the needed torque",
}

#: Short names of the metrics for small panels (mathtext), without units.
METRIC_SHORT = {
    "rms_error": r"RMS $\|e\|$",
    "max_error": r"peak $\|e\|$",
    "max_error_after_motion": r"peak $\|e\|$ after $t_m$",
    "residual_oscillation": "residual oscillation",
    "rms_torque": r"RMS $\|\tau\|$",
    "peak_torque": r"peak $|\tau_i|$",
    "rms_deflection": r"RMS $\|\phi - \theta\|$",
    "torque_smoothness": r"std $\Delta\tau$",
    "tip_rms_error": r"RMS tip $\|p - p_d\|$",
    "tip_max_error": r"peak tip $\|p - p_d\|$",
    "tip_residual_vibration": "tip vibration",
    "peak_torque_cmd": r"peak cmd $|\tau_i|$",
    "torque_cmd_ratio": r"cmd / limit",
    "torque_excess": "torque excess",
    "torque_rate": "torque rate excess",
}

#: Pseudo-metric of the robustness figures: the percentage of episodes that diverged or failed.
FAILED = "frac_failed"

_UNITS_TEX = {"rad": "rad", "N m": "N m", "m": "m", "µs": r"$\mu$s", "-": ""}

#: Physical parameters of the scenario tables: (mathtext symbol or name, unit).
_PARAMS = {
    "eps": (r"$\varepsilon$", "rad/(N m)"),
    "link_mass": ("link mass", "kg"),
    "link_length": ("link length", "m"),
    "link_damping": ("link damping", "N m s/rad"),
    "rotor_inertia": (r"rotor inertia $J_m$", r"kg m$^2$"),
    "rotor_damping": ("rotor damping", "N m s/rad"),
    "torque_limit": ("torque limit", "N m"),
    "gravity": ("gravity $g$", r"m/s$^2$"),
    "payload": ("payload", "kg"),
}

#: Sweep axes by their results column: (name, unit, short symbol).
_AXES = {
    "eps_ratio": (r"assumed / true $\varepsilon$", "", r"$\hat\varepsilon/\varepsilon$"),
    "mass_ratio": ("true / assumed link mass", "", "mass ratio"),
    "length_ratio": ("true / assumed link length", "", "length ratio"),
    "payload_change": ("true payload change from the assumed one", "relative", r"$\Delta$payload"),
    "measurement_noise_std": (r"measurement noise std $\sigma$", "rad", r"$\sigma$"),
    "reference_d": ("commanded displacement $d$", "rad", "$d$"),
    "reference_t_m": ("motion time $t_m$", "s", "$t_m$"),
    "reference_theta0": (r"start pose $\theta_{d0}$", "rad", r"$\theta_{d0}$"),
    "duration": ("episode length", "s", "duration"),
    "control_period": (r"control period $\Delta t$", "s", r"$\Delta t$"),
    "timestep": ("physics timestep", "s", "timestep"),
    "delay": ("delay", "control periods", "delay"),
    "theta_bound": (r"divergence bound on $|\theta|$", "rad", "bound"),
}


def metric_label(metric: str, short: bool = False) -> str:
    """``"RMS tracking error $\\|e\\|$ (rad)"``: the metric's human name with its unit (mathtext);
    ``short``: the short name (``"RMS $\\|e\\|$ (rad)"``) for small panels."""
    if metric == FAILED:
        return "failed (%)" if short else "episodes failed (%)"
    names = METRIC_SHORT if short and metric in METRIC_SHORT else METRIC_NAMES
    name = names.get(metric, metric.replace("_", " "))
    unit = _UNITS_TEX.get(RESULT_METRICS.get(metric, ""), RESULT_METRICS.get(metric, ""))
    return f"{name} ({unit})" if unit else name


def axis_name(column: str) -> tuple[str, str, str]:
    """``(name, unit, symbol)`` of a sweep-axis column such as ``axis_plant_eps`` (mathtext)."""
    key = column.removeprefix("axis_")
    if key in _AXES:
        return _AXES[key]
    for table, who, mark in (("plant_", "true", ""), ("nominal_", "assumed", "assumed ")):
        if key.startswith(table) and key[len(table):] in _PARAMS:
            name, unit = _PARAMS[key[len(table):]]
            return f"{who} {name}", unit, mark + name
    name = key.replace("_", " ")
    return name, "", name


def axis_symbol(column: str) -> str:
    """The short name of a sweep axis, for legends: ``"$\\sigma$"``."""
    return axis_name(column)[2]


def axis_label(column: str) -> str:
    """The axis label of a sweep-axis column, with its unit: ``"true $\\varepsilon$ (rad/(N$\\,$m))"``."""
    name, unit, _ = axis_name(column)
    return f"{name} ({unit})" if unit else name


_TEX = {r"\varepsilon": "ε", r"\theta": "θ", r"\phi": "φ", r"\tau": "τ", r"\sigma": "σ", r"\mu": "µ",
        r"\xi": "ξ", r"\Delta": "Δ", r"\|": "‖", r"\,": " ", "^2": "²"}


def plain(label: str) -> str:
    """A mathtext label as plain Unicode text (for markdown): ``$\\|e\\|$`` -> ``‖e‖``."""
    out = label
    for k, v in _TEX.items():
        out = out.replace(k, v)
    out = re.sub(r"_\{?(\w+)\}?", r"_\1", out)
    return out.replace("$", "")


def fmt(x: float | None, digits: int = 3) -> str:
    """A number with ``digits`` significant digits; ``—`` for None, NaN and infinities."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return f"{x:.{digits}g}"


def format_eigenvalue(z: complex) -> str:
    """``+2.84 ± 18.7j`` for a pair (given by its member with positive imaginary part), ``-3.77`` if real."""
    return f"{z.real:+.3g}" + ("" if abs(z.imag) < 1e-9 else f" ± {abs(z.imag):.3g}j")


def format_eigenvalues(lam: np.ndarray, k: int = 4) -> list[str]:
    """The ``k`` eigenvalues with the largest real part as text, one per conjugate pair."""
    out = []
    for z in lam:
        if z.imag < -1e-9:
            continue
        out.append(format_eigenvalue(z))
        if len(out) == k:
            break
    return out


def eigenvalues_from_json(pairs: Sequence[Sequence[float]]) -> np.ndarray:
    """Complex eigenvalues (1/s) from analysis.json's ``[re, im]`` pairs."""
    return np.array([complex(re, im) for re, im in pairs], dtype=complex)
