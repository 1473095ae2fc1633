"""The model check in the small-signal limit: an error above the tolerance is measured again at half the
excitation's amplitude and extrapolated to zero amplitude.

The model-based loop (:mod:`~flexbench.datasheet.linear`) is the arm linearised at the pose: it is
defined in the limit of a vanishing excitation. The loop measured at a finite amplitude ``a`` carries
the loop's nonlinearity too (the links' Coriolis, centripetal and pose-dependent inertia terms).
Assumed: its lowest order is proportional to the amplitude, ``L(a) = L_0 + c a + O(a^2)`` at every
line. Two measurements that differ only in the amplitude (same lines, phases, seed) then give the
Richardson extrapolation

    L_0 = 2 L(a/2) - L(a) + O(a^2),

line by line (complex; the scalar ``2 e(a/2) - e(a)`` of the errors is no error, it can be negative),
and the model is judged on ``e_0 = max |L_0 - L_model| / (1 + |L_model|)``. The assumption is checked
twice: the error at the excitation halves with the amplitude (``e(a/2) / e(a)`` within
:data:`HALVING`: an error that does not scale is the model's, not the nonlinearity's) and so does the
distortion (the nonlinearity seen alone, at the unexcited lines: a ratio near 1/4 would be an error of
second order, which the linear extrapolation does not remove). Outside either band the model is judged
at the excitation, as without the test. The loop's departure from its small-signal limit at the
excitation, ``max |L(a) - L_0| / (1 + |L_0|)`` (model-free), says whether the loop is linear at that
amplitude to the tolerance of the check.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .experiment import Protocol
from .linear import TOLERANCE

__all__ = ["HALVING", "halved", "small_signal", "ModelCheck"]

#: Band of ``e(a/2) / e(a)`` (and of the distortion's ratio) within which the error is taken as
#: proportional to the amplitude (1/2 exactly; measured 0.499-0.501 on the two-link arm).
HALVING = (0.4, 0.6)


def halved(protocol: Protocol) -> Protocol:
    """``protocol`` at half the excitation's amplitude (torque and measurement), otherwise the same."""
    return dataclasses.replace(protocol, torque_rms=protocol.torque_rms / 2, theta_rms=protocol.theta_rms / 2)


def small_signal(L: np.ndarray, L_half: np.ndarray) -> np.ndarray:
    """The loop extrapolated to zero amplitude from ``L(a)`` and ``L(a/2)`` (first order in ``a``)."""
    return 2 * np.asarray(L_half) - np.asarray(L)


def _within(ratio: float) -> bool:
    return bool(HALVING[0] <= ratio <= HALVING[1])


@dataclass(frozen=True)
class ModelCheck:
    """The verdict on the model-based loop at one pose.

    Attributes
    ----------
    error : float
        Model error at the excitation's amplitude (dimensionless; nan: no model).
    error_half, error_zero : float
        At half the amplitude and extrapolated to zero (nan: not measured, the first agreed).
    distortion, distortion_half : float
        The distortion at the two amplitudes (amplitude ratios).
    """

    error: float
    error_half: float = math.nan
    error_zero: float = math.nan
    distortion: float = math.nan
    distortion_half: float = math.nan

    @property
    def ratio(self) -> float:
        """``e(a/2) / e(a)``: 1/2 for an error proportional to the amplitude, 1 for one that does not scale."""
        return self.error_half / self.error

    @property
    def halves(self) -> bool:
        """The error and the distortion both halve with the amplitude (the extrapolation's assumption)."""
        return _within(self.ratio) and _within(self.distortion_half / self.distortion)

    @property
    def in_limit(self) -> bool:
        """The model agrees only in the small-signal limit (not at the excitation)."""
        return self.error > TOLERANCE and self.halves and self.error_zero <= TOLERANCE

    @property
    def agrees(self) -> bool | None:
        """At the excitation, or in the small-signal limit; None without a model."""
        if math.isnan(self.error):
            return None
        return bool(self.error <= TOLERANCE or self.in_limit)

    def words(self, linear: bool) -> str:
        """The verdict for datasheet.md (``linear``: the loop is linear at the excitation)."""
        e = self.error
        if math.isnan(e):
            return "—"
        if e <= TOLERANCE:
            return f"{e:.1e} (agrees)"
        if math.isnan(self.error_half):
            return f"{e:.1e} (differs; no half-amplitude measurement)"
        nums = f"{e:.1e} at the excitation, {self.error_half:.1e} at half, {self.error_zero:.1e} extrapolated"
        tail = "" if linear else "; the loop is not linear at this amplitude"
        if self.in_limit:
            return f"agrees in the small-signal limit ({nums}){tail}"
        if not _within(self.ratio):
            why = f"the error does not halve with the amplitude (ratio {self.ratio:.2f})"
        elif not self.halves:
            why = f"the distortion does not halve with the amplitude (ratio {self.distortion_half / self.distortion:.2f})"
        else:
            why = "in the small-signal limit too"
        return f"differs: {why} ({nums}){tail}"
