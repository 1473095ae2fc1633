"""Shaping-filter identification on the real arm (the paper's Figs. 2 and 3).

The paper determines omega_N and q "experimentally" from the power spectrum of the arm under a hammer
impact, and tunes zeta and b so that the spectrum of model (24)-(25) matches the arm's. This module
runs that experiment on the *plant* using only what a real experiment has: the commanded torques and
the measured, noisy link angles.

Per joint ``i``, with the arm at rest at the start pose of the reference, held by a constant motor
torque:

1. **Hammer test.** A torque impulse on link ``i``; the measured theta_i is recorded for
   ``duration`` seconds and its power spectrum estimated with ``scipy.signal.welch``. The elastic
   side-band is the most prominent spectral peak above the rigid modes (twice the highest natural
   frequency of the nominal rigid model, linearised at the pose) and gives the first guess of
   omega_N (with several elastic modes in the spectrum, the one nearest the frequency of the
   nominal elastic model's mode that deflects spring i the most). Then omega_N, zeta and q are fitted by least squares on the log spectrum, over the band
   ``omega_peak (1 +- band)``, to the model spectrum ``2 q |H_xi|^2 |H_slow|^2`` of (24)-(25)
   (``H_slow`` the nominal rigid model's response from xi to theta).
2. **Motor test.** The same for a torque impulse through motor ``i``: a motor torque reaches the links
   only through the spring, so the measured response gives the fast-control gain b, fitted by least
   squares to the cross-spectral estimate of ``theta_i / tau_i = b H_xi H_slow`` over the same band.
   (A link impact cannot give b: it enters the fast dynamics with the gain -1/(eps J_l^2), not
   1/(eps J_l J_m).)

A spectrum without an elastic peak, or a fit that fails, raises :class:`IdentificationError`; the
result never holds a NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
import scipy.signal

from .arm import ArmModel
from .errors import IdentificationError
from .estimation.shaping import ShapingFilter, fast_transfer, model_psd
from .measurement import MeasurementSpec
from .nominal import NominalModel
from .plant import Plant

__all__ = ["IdentificationSpec", "JointSpectrum", "IdentificationResult", "identify", "rigid_slow_response"]


@dataclass(frozen=True)
class IdentificationSpec:
    """The hammer-impact experiment.

    Attributes
    ----------
    hammer_impulse : float
        Angular impulse of the hammer blow on the link (N m s), delivered over one control period.
    motor_impulse : float
        Angular impulse of the motor pulse (N m s), over one control period.
    duration : float
        Length of each record (s); long enough for the elastic vibration to die out.
    band : float
        Relative half-width of the fitted band around the elastic peak.
    seed : int
        Seed of the measurement noise in the experiment.
    """

    hammer_impulse: float = 0.05
    motor_impulse: float = 0.05
    duration: float = 60.0
    band: float = 0.05
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("hammer_impulse", "motor_impulse", "duration", "band"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise IdentificationError(f"identification.{name} = {v!r}: must be > 0")
        if self.band >= 1:
            raise IdentificationError(f"identification.band = {self.band!r}: must be < 1")
        if self.seed < 0:
            raise IdentificationError(f"identification.seed = {self.seed!r}: must be >= 0")


@dataclass
class JointSpectrum:
    """Spectra of one joint's tests (for Figs. 2 and 3)."""

    f: np.ndarray              #: frequencies (Hz)
    psd_hammer: np.ndarray     #: measured PSD of theta_i after the hammer blow (rad^2/Hz)
    psd_model: np.ndarray      #: PSD of the fitted model (24)-(25) (rad^2/Hz)
    frf_motor: np.ndarray      #: measured theta_i / tau_i (complex, rad/(N m))
    frf_model: np.ndarray      #: b H_xi H_slow of the fit (complex)
    band: tuple[float, float]  #: fitted band (Hz)
    peak_hz: float             #: the elastic peak found (Hz)
    cutoff_hz: float           #: peaks were sought above this frequency (Hz)


@dataclass
class IdentificationResult:
    """The identified shaping filter and the spectra it was fitted to."""

    shaping: ShapingFilter
    spectra: list[JointSpectrum] = field(default_factory=list)

    def to_dict(self) -> dict:
        return self.shaping.to_dict()


def rigid_slow_response(nominal: NominalModel, theta0: np.ndarray, tau0: np.ndarray,
                        omega: np.ndarray) -> np.ndarray:
    """Frequency response from xi to theta of the nominal rigid model linearised at rest at ``theta0``.

    ``theta'' = a(theta, theta', tau0) + xi`` linearised: ``(s^2 I - A_v s - A_p) theta = xi``.

    Returns
    -------
    ndarray of complex, shape (m, n, n)
    """
    n = nominal.n
    J = nominal.rigid_acceleration_jacobian(theta0, np.zeros(n), tau0)
    A_p, A_v = J[:, :n], J[:, n:]
    s = 1j * np.asarray(omega)
    M = s[:, None, None] ** 2 * np.eye(n) - s[:, None, None] * A_v - A_p
    return np.linalg.inv(M)


def _rigid_cutoff(nominal: NominalModel, theta0: np.ndarray, tau0: np.ndarray) -> float:
    n = nominal.n
    J = nominal.rigid_acceleration_jacobian(theta0, np.zeros(n), tau0)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [J]])
    w = np.abs(np.linalg.eigvals(A)).max()
    return max(2.0 * w, 2 * np.pi * 0.2) / (2 * np.pi)       # Hz


def _spectra(x: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    # One boxcar segment over the whole (decaying) transient, zero-padded for a fine frequency grid.
    n = len(x)
    return scipy.signal.welch(x, fs=fs, window="boxcar", nperseg=n, nfft=4 * n, detrend="constant")


def _expected_modes(nominal: NominalModel, theta0: np.ndarray, cutoff_hz: float) -> np.ndarray:
    """Where the experimenter expects each joint's elastic mode (Hz): of the nominal elastic model's
    modes above the rigid cutoff, the one that deflects spring i the most."""
    modes = [m for m in nominal.elastic_modes(theta0) if m[0] / (2 * np.pi) > cutoff_hz]
    if not modes:
        return np.sqrt(np.abs(np.diag(nominal.fast_subsystem(theta0)[0]))) / (2 * np.pi)
    return np.array([max(modes, key=lambda m: m[2][i])[0] for i in range(nominal.n)]) / (2 * np.pi)


def _elastic_peak(f: np.ndarray, psd: np.ndarray, cutoff: float, floor: float, fs: float, expected: float,
                  joint: int) -> float:
    """Frequency (Hz) of the elastic side-band: among the peaks above ``cutoff`` that rise 10x above their
    surroundings and 30x above the sensor noise floor, the one nearest (in log frequency) to the
    design value ``expected`` (Hz); with several elastic modes this picks the joint's own."""
    logp = np.log(np.maximum(psd, 1e-300))
    search = (f > cutoff) & (f < fs / 4) & (psd > 30 * floor)
    peaks, _ = scipy.signal.find_peaks(np.where(search, logp, logp.min()), prominence=math.log(10))
    peaks = [p for p in peaks if search[p]]
    if not peaks:
        raise IdentificationError(f"joint {joint}: no elastic spectral peak above {cutoff:.3g} Hz (and 30x "
                                  "above the sensor noise) in the hammer-test spectrum of theta")
    return float(min((f[p] for p in peaks), key=lambda fp: abs(math.log(fp / expected))))


def _fit_hammer(f: np.ndarray, psd: np.ndarray, slow: np.ndarray, f_peak: float, band: float,
                joint: int) -> tuple[float, float, float, tuple[float, float]]:
    lo, hi = f_peak * (1 - band), f_peak * (1 + band)
    sel = (f >= lo) & (f <= hi) & (psd > 0)
    if sel.sum() < 8:
        raise IdentificationError(f"joint {joint}: too few spectral lines around the elastic peak "
                                  f"({f_peak:.3g} Hz); lengthen identification.duration")
    fb, pb, sb = f[sel], psd[sel], slow[sel]
    w_peak = 2 * np.pi * f_peak
    # zeta from the half-power width of the peak (a first guess), q from the peak height.
    half = pb >= pb.max() / 2
    width = 2 * np.pi * (fb[half].max() - fb[half].min()) if half.sum() > 1 else 0.02 * w_peak
    zeta0 = float(np.clip(width / (2 * w_peak), 1e-3, 0.5))
    q0 = float(pb.max() / model_psd(np.array([f_peak]), w_peak, zeta0, 1.0, sb[[np.argmax(pb)]])[0])

    def residual(p):
        wn, z, lq = p
        return np.log(model_psd(fb, wn, z, math.exp(lq), sb)) - np.log(pb)

    try:
        res = scipy.optimize.least_squares(residual, [w_peak, zeta0, math.log(q0)],
                                           bounds=([w_peak * (1 - band), 1e-5, -200], [w_peak * (1 + band), 2.0, 200]),
                                           x_scale=[w_peak * 0.01, zeta0, 1.0])
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise IdentificationError(f"joint {joint}: shaping-filter fit failed ({exc})") from None
    wn, zeta, lq = res.x
    q = math.exp(lq)
    if not (res.success and all(math.isfinite(v) for v in (wn, zeta, q))):
        raise IdentificationError(f"joint {joint}: shaping-filter fit did not converge ({res.message})")
    return float(wn), float(zeta), float(q), (lo, hi)


def identify(arm: ArmModel, nominal: NominalModel, measurement: MeasurementSpec, control_period: float,
             theta0: np.ndarray, spec: IdentificationSpec) -> IdentificationResult:
    """Run the hammer and motor tests on the plant ``arm`` and fit the shaping filter per joint.

    Parameters
    ----------
    arm : ArmModel
        The real arm (true parameters): the experiment's subject.
    nominal : NominalModel
        The experimenter's rigid model, for the slow part of the model spectrum and the rigid cutoff.
    measurement : MeasurementSpec
        Must include ``theta``; its noise is added to the records.
    control_period : float
        Sample period of the records (s).
    theta0 : ndarray, shape (n,)
        Pose at which the arm rests during the tests (rad).
    spec : IdentificationSpec
    """
    if "theta" not in measurement.channels:
        raise IdentificationError("identification needs the link angle theta among the measured channels")
    plant = Plant(arm, measurement, control_period)
    n, dt = arm.n, plant.dt
    N = int(round(spec.duration / dt))
    k0 = int(round(0.1 / dt))               # the blow lands 0.1 s into the record
    rng = np.random.default_rng(spec.seed)
    th = plant.layout.slice("theta")
    plant.reset(theta0)
    hold = plant.hold_torque
    tau0 = hold.copy()
    fs = 1.0 / dt
    cutoff = _rigid_cutoff(nominal, theta0, tau0)
    # One-sided PSD of the sensor's white noise: a peak must stand well clear of it.
    floor = 2 * max(measurement.std_by_channel["theta"], 1e-9) ** 2 / fs
    expected = _expected_modes(nominal, theta0, cutoff)
    omega_n, zeta, q, b, spectra = [], [], [], [], []
    for i in range(n):
        # 1. hammer on link i
        link = np.zeros((N, n))
        link[k0, i] = spec.hammer_impulse / dt
        plant.reset(theta0)
        y = plant.experiment(np.tile(hold, (N, 1)), link, plant.draw_noise(rng, N))
        f, psd = _spectra(y[:, th][:, i], fs)
        slow = rigid_slow_response(nominal, theta0, tau0, 2 * np.pi * f)[:, i, i]
        f_peak = _elastic_peak(f, psd, cutoff, floor, fs, expected[i], i + 1)
        wn, z, qi, band = _fit_hammer(f, psd, slow, f_peak, spec.band, i + 1)
        # 2. pulse through motor i: b from the measured frequency response theta_i / tau_i
        motor = np.tile(hold, (N, 1))
        motor[k0, i] += spec.motor_impulse / dt
        plant.reset(theta0)
        y2 = plant.experiment(motor, np.zeros((N, n)), plant.draw_noise(rng, N))
        u = motor[:, i] - hold[i]
        n2 = len(u)
        _, P_uy = scipy.signal.csd(u, y2[:, th][:, i], fs=fs, window="boxcar", nperseg=n2, nfft=4 * n2,
                                   detrend="constant")
        _, P_uu = scipy.signal.welch(u, fs=fs, window="boxcar", nperseg=n2, nfft=4 * n2, detrend="constant")
        frf = P_uy / np.maximum(P_uu, 1e-300)
        unit = fast_transfer(2 * np.pi * f, wn, z) * slow          # the model with b = 1
        sel = (f >= band[0]) & (f <= band[1])
        bi = float(np.real(np.sum(np.conj(unit[sel]) * frf[sel])) / np.sum(np.abs(unit[sel]) ** 2))
        if not math.isfinite(bi) or bi == 0:
            raise IdentificationError(f"joint {i + 1}: the motor test gave no usable response for b")
        omega_n.append(wn)
        zeta.append(z)
        q.append(qi)
        b.append(bi)
        spectra.append(JointSpectrum(f=f, psd_hammer=psd, psd_model=model_psd(f, wn, z, qi, slow),
                                     frf_motor=frf, frf_model=bi * unit, band=band, peak_hz=f_peak,
                                     cutoff_hz=cutoff))
    shaping = ShapingFilter(tuple(omega_n), tuple(zeta), tuple(q), tuple(b))
    return IdentificationResult(shaping, spectra)
