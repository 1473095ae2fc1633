"""Measurement channels: which signals a controller receives, in which order, with what noise.

The measurement vector ``y`` stacks whole channels, each with one entry per joint, in the order of
``MeasurementSpec.channels``; e.g. ``("theta", "phi")`` on two joints gives
``y = [theta1, theta2, phi1, phi2]``. Angles in rad, rates in rad/s, joint torques in N m and their
rates in N m/s. ``tau_j`` is what a joint-torque sensor between motor and link reads, the spring
torque ``K (phi - theta)``. Noise is zero-mean Gaussian, white from one control period to the next,
drawn by the plant from a seeded numpy Generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ScenarioError

__all__ = ["CHANNELS", "ANGLE_CHANNELS", "MeasurementSpec", "MeasurementLayout", "quantize"]

#: The measurable channels: link angle, motor angle, their rates, the joint (spring) torque and its rate.
CHANNELS = ("theta", "phi", "theta_dot", "phi_dot", "tau_j", "tau_j_dot")
#: The channels an encoder reads (quantizable in counts per revolution).
ANGLE_CHANNELS = ("theta", "phi")


@dataclass(frozen=True)
class MeasurementSpec:
    """What the plant measures.

    Attributes
    ----------
    channels : tuple of str
        Channels from :data:`CHANNELS`, each at most once (default: the link angle, the paper's
        ``y = theta + v``).
    noise_std : float or tuple of float
        Standard deviation of the measurement noise, one value for all channels or one per channel
        (in the channel's unit: rad, rad/s, N m or N m/s).
    counts_per_rev : int or tuple of int
        Encoder resolution of the angle channels (counts per revolution), one value for all angle
        channels or one per channel (0: ideal, not quantized; must be 0 for the other channels). A
        quantized channel reads ``q floor((x + v) / q)`` with ``q = 2 pi / counts``, as an encoder's
        count does.
    """

    channels: tuple[str, ...] = ("theta",)
    noise_std: float | tuple[float, ...] = 0.0
    counts_per_rev: int | tuple[int, ...] = 0

    def __post_init__(self) -> None:
        if not self.channels:
            raise ScenarioError(f"measurement.channels: give at least one of {', '.join(CHANNELS)}")
        for c in self.channels:
            if c not in CHANNELS:
                raise ScenarioError(f"measurement.channels: unknown channel {c!r}; allowed: {', '.join(CHANNELS)}")
        if len(set(self.channels)) != len(self.channels):
            raise ScenarioError("measurement.channels: a channel is listed twice")
        std = self.noise_std if isinstance(self.noise_std, tuple) else (self.noise_std,) * len(self.channels)
        if len(std) != len(self.channels):
            raise ScenarioError(f"measurement.noise_std: {len(std)} values for {len(self.channels)} channels; "
                                "give one value or one per channel")
        for s in std:
            if not np.isfinite(s) or s < 0:
                raise ScenarioError(f"measurement.noise_std = {s!r}: must be a finite number >= 0")
        object.__setattr__(self, "noise_std", tuple(float(s) for s in std))
        counts = self.counts_per_rev
        if isinstance(counts, tuple):
            if len(counts) != len(self.channels):
                raise ScenarioError(f"measurement.counts_per_rev: {len(counts)} values for {len(self.channels)} "
                                    "channels; give one value or one per channel")
        else:
            counts = tuple(counts if c in ANGLE_CHANNELS else 0 for c in self.channels)
        for c, n in zip(self.channels, counts):
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                raise ScenarioError(f"measurement.counts_per_rev = {n!r}: must be an integer >= 0 (0: ideal)")
            if n and c not in ANGLE_CHANNELS:
                raise ScenarioError(f"measurement.counts_per_rev: channel {c!r} is not an angle; only "
                                    f"{', '.join(ANGLE_CHANNELS)} can be quantized in counts per revolution")
        object.__setattr__(self, "counts_per_rev", counts)

    def layout(self, n_joints: int) -> "MeasurementLayout":
        """The layout of ``y`` for an arm with ``n_joints`` joints."""
        return MeasurementLayout(self.channels, n_joints, self.noise_std)

    def quantization(self, n_joints: int) -> np.ndarray | None:
        """The quantization step of each entry of ``y`` (rad; 0 where not quantized), shape (n_y,), or
        None when no channel is quantized."""
        if not any(self.counts_per_rev):
            return None
        step = [2 * np.pi / c if c else 0.0 for c in self.counts_per_rev]
        return np.repeat(np.asarray(step), n_joints)

    @property
    def std_by_channel(self) -> dict[str, float]:
        """Noise standard deviation per channel name."""
        return dict(zip(self.channels, self.noise_std))


@dataclass(frozen=True)
class MeasurementLayout:
    """Where each channel sits in ``y`` (what a controller is told about its measurements).

    Attributes
    ----------
    channels : tuple of str
    n_joints : int
    noise_std : tuple of float
        The declared (datasheet) noise standard deviation per channel; a controller may use it to set
        its measurement covariance.
    """

    channels: tuple[str, ...]
    n_joints: int
    noise_std: tuple[float, ...]

    @property
    def size(self) -> int:
        """Length of ``y``."""
        return len(self.channels) * self.n_joints

    def has(self, channel: str) -> bool:
        return channel in self.channels

    def slice(self, channel: str) -> slice:
        """The entries of ``channel`` in ``y`` (raises KeyError naming the available channels)."""
        if channel not in self.channels:
            raise KeyError(f"channel {channel!r} is not measured; measured: {', '.join(self.channels)}")
        i = self.channels.index(channel) * self.n_joints
        return slice(i, i + self.n_joints)

    def std(self, channel: str) -> float:
        return self.noise_std[self.channels.index(channel)]

    @property
    def std_vector(self) -> np.ndarray:
        """Noise standard deviation per entry of ``y``, shape (size,)."""
        return np.repeat(np.asarray(self.noise_std, dtype=float), self.n_joints)

    @property
    def labels(self) -> list[str]:
        """Names of the entries of ``y``, e.g. ``["theta1", "phi1"]``."""
        return [f"{c}{j + 1}" for c in self.channels for j in range(self.n_joints)]


def quantize(y: np.ndarray, step: np.ndarray) -> np.ndarray:
    """``step floor(y / step)`` where ``step > 0``, ``y`` elsewhere (the last axis of ``y`` matches
    ``step``, shape (n_y,)): an encoder's reading of the angle ``y``."""
    q = np.where(step > 0, step, 1.0)
    return np.where(step > 0, np.floor(y / q) * q, y)
