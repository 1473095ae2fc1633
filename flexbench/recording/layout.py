"""What a recording holds, decided before anything is logged: tabs, entity paths, labels, colours,
which controllers the plots hide by default, and the per-joint signals with their units.

Nothing here imports :mod:`rerun`; :mod:`.log` writes what this module plans and :mod:`.blueprint`
lays it out.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..style import controller_colors, rgb255
from .kinematics import reach
from .names import Namer

if TYPE_CHECKING:
    from ..arm import ArmModel
    from ..episode import Episode

__all__ = ["TIMELINE", "SUMMARY_DECIMATE", "MRAD", "ViewOptions", "Signal", "SIGNALS", "SIGNAL", "EpisodeLayout",
           "ScenarioLayout", "SeriesStyle", "plan", "hidden_by_default", "best_index",
           "SIDE_X_RANGE", "SIDE_Y_RANGE", "KEY_X", "KEY_TOP", "KEY_STEP"]

#: Name of the (duration) timeline every time series is logged on.
TIMELINE = "sim_time"
#: Decimation of the ``e`` series of episodes that get only a compact summary (``full_series`` False).
SUMMARY_DECIMATE = 50
#: mrad per rad: the tracking and estimation errors are recorded in mrad, where good controllers live.
MRAD = 1e3
#: Children of a scenario's entity that are not controllers.
SCENARIO_PARTS = ("summary", "reference", "limits", "key")
#: Line widths (ui points) of a controller's curve, of a ±2σ band's edges, of a hidden controller
#: drawn faint; alphas (0..255) of band edges and of faint curves.
WIDTH, BAND_WIDTH, FAINT_WIDTH = 1.5, 0.75, 1.0
BAND_ALPHA, FAINT_ALPHA = 110, 70
#: The side view, in units of the arm's reach R, in the 2D view's own axes (x right, y down): the
#: visible box (the disc the arms sweep, and the key to its right) and the key's column.
SIDE_X_RANGE, SIDE_Y_RANGE = (-1.1, 2.0), (-1.1, 1.1)
KEY_X, KEY_TOP, KEY_STEP = 1.3, -0.95, 0.3


@dataclass(frozen=True)
class ViewOptions:
    """Choices of the default view.

    Parameters
    ----------
    hide_ratio : float
        A controller is hidden by default in the time-series plots (greyed in their legend, one
        click shows it) when its status is not ``ok`` or its ``rms_error`` exceeds ``hide_ratio``
        times the smallest ``rms_error`` of the scenario's ``ok`` episodes (default 10). It keeps
        controllers that fail, at 0.1–1 rad, from setting the scale of controllers that track to a
        few mrad. ``inf`` hides only episodes whose status is not ``ok``.
    always_shown : frozenset of str
        Controllers never hidden (whatever their status or error): the ones the user brought (a
        plug-in, a variant of one), which the view exists to show.
    """

    hide_ratio: float = 10.0
    always_shown: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        if not self.hide_ratio >= 1.0:
            raise ValueError(f"ViewOptions: hide_ratio={self.hide_ratio!r} must be a number >= 1")


# --------------------------------------------------------------------------------------------------
# Per-joint signals
# --------------------------------------------------------------------------------------------------


def _column(name: str, scale: float = 1.0) -> Callable[[Episode, int], np.ndarray]:
    def values(ep: Episode, j: int) -> np.ndarray:
        return scale * np.asarray(getattr(ep, name), dtype=float)[:, j:j + 1]
    return values


def _estimate(ep: Episode, name: str, block: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(x_hat, sigma) of telemetry ``name``, shape (m, n) each, with sigma from ``P_diag[:, block*n:(block+1)*n]``.

    ``P_diag`` is the diagonal of the EKF covariance in the state order (theta, theta', xi, xi'),
    one block of n per quantity; None when the controller does not report ``name`` or that block.
    """
    tel = ep.telemetry
    m, n = len(ep.t), ep.theta.shape[1]
    if name not in tel or "P_diag" not in tel:
        return None
    x, P = np.asarray(tel[name], dtype=float), np.asarray(tel["P_diag"], dtype=float)
    if x.shape != (m, n) or P.ndim != 2 or P.shape[0] != m or P.shape[1] < (block + 1) * n:
        return None
    return x, np.sqrt(np.maximum(P[:, block * n:(block + 1) * n], 0.0))


def _theta_hat_error(ep: Episode, j: int) -> np.ndarray | None:
    est = _estimate(ep, "theta_hat", 0)
    if est is None:
        return None
    x, sigma = est
    err, two_sigma = MRAD * (x[:, j] - ep.theta[:, j]), 2.0 * MRAD * sigma[:, j]
    return np.column_stack([err, two_sigma, -two_sigma])


def _xi_hat(ep: Episode, j: int) -> np.ndarray | None:
    # xi only in the 4n-state filters (composite, stochastic): P_diag has 4 blocks.
    if np.shape(ep.telemetry.get("P_diag", ()))[-1:] != (4 * ep.theta.shape[1],):
        return None
    est = _estimate(ep, "xi_hat", 2)
    if est is None:
        return None
    x, sigma = est
    return np.column_stack([x[:, j], x[:, j] + 2.0 * sigma[:, j], x[:, j] - 2.0 * sigma[:, j]])


@dataclass(frozen=True)
class Signal:
    """One per-joint time series of an episode, recorded at ``{episode}/joint{j}/{part}``.

    Attributes
    ----------
    part : str
        Entity part under ``joint{j}``.
    title : str
        Title of its view, with ``{j}`` for the joint number and the unit in parentheses.
    values : callable
        ``values(episode, j) -> ndarray (m, k)`` for joint index ``j`` (from 0), or None when the
        episode does not have the signal.
    band : bool
        Columns 2 and 3 are the edges of a ±2σ band (drawn thin and faint).
    faint_when_limited : bool
        Hidden controllers are drawn faint instead of hidden when the joint has a finite limit on
        this signal, which then sets the plot's scale (the torque).
    """

    part: str
    title: str
    values: Callable[[Episode, int], np.ndarray | None]
    band: bool = False
    faint_when_limited: bool = False


#: The per-joint signals.
SIGNALS: tuple[Signal, ...] = (
    Signal("theta", "joint {j}: θ and θ_d (rad)", _column("theta")),
    Signal("e", "joint {j}: e = θ − θ_d (mrad)", _column("e", MRAD)),
    Signal("tau", "joint {j}: τ (N m)", _column("tau"), faint_when_limited=True),
    Signal("theta_hat_error", "joint {j}: θ est. − θ, ±2σ (mrad)", _theta_hat_error, band=True),
    Signal("xi_hat", "joint {j}: ξ est. ±2σ (rad/s²)", _xi_hat, band=True),
    Signal("phi", "joint {j}: φ (rad)", _column("phi")),
    Signal("spring_torque", "joint {j}: K (φ − θ) (N m)", _column("spring_torque")),
)
#: Signal by entity part.
SIGNAL = {s.part: s for s in SIGNALS}


# --------------------------------------------------------------------------------------------------
# Layout of one recording
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class EpisodeLayout:
    """Where and how one episode is recorded.

    Attributes
    ----------
    episode : Episode
    path : str
        ``/{scenario}/{controller}/seed{seed}`` (sanitized, unique).
    label : str
        Legend name: the controller, with `` s{seed}`` only when the scenario records several seeds
        of that controller.
    color : tuple of int
        RGB 0..255: :func:`flexbench.style.controller_colors` over the recording, lighter for a controller's later seeds.
    full : bool
        All series (True) or the compact summary (``e`` decimated, and the text).
    hidden : bool
        Hidden by default in the time-series plots (see :class:`ViewOptions`).
    reason : str
        Why it is hidden ("" when shown).
    """

    episode: Episode
    path: str
    label: str
    color: tuple[int, int, int]
    full: bool
    hidden: bool
    reason: str = ""

    @property
    def has_samples(self) -> bool:
        return len(self.episode.t) > 0

    @property
    def stride(self) -> int:
        """Samples of the episode per recorded sample (before ``decimate``)."""
        return 1 if self.full else SUMMARY_DECIMATE

    def joint_path(self, j: int, part: str) -> str:
        """Entity of signal ``part`` of joint index ``j`` (from 0)."""
        return f"{self.path}/joint{j + 1}/{part}"

    def values(self, part: str, j: int) -> np.ndarray | None:
        """The recorded values (m, k) of signal ``part`` of joint index ``j``, None if not recorded.

        A compact-summary episode records ``e`` only, decimated by :data:`SUMMARY_DECIMATE`.
        """
        if not self.has_samples or not (self.full or part == "e"):
            return None
        v = SIGNAL[part].values(self.episode, j)
        return None if v is None else v[::self.stride]


@dataclass(frozen=True, eq=False)
class ScenarioLayout:
    """One scenario: one tab of the default view.

    Attributes
    ----------
    name : str
    root : str
        Its entity, ``/{scenario}`` (sanitized, unique).
    episodes : tuple of EpisodeLayout
        In the order given to :func:`plan`.
    arm : ArmModel or None
        The plant arm (for the side view); None when no episode needs it.
    n_joints : int
    torque_limit : ndarray, shape (n_joints,)
        ``ArmModel.torque_limit`` (N m, ``inf`` where unlimited); all ``inf`` without an arm.
    reference : EpisodeLayout or None
        The longest fully recorded episode: its ``theta_d`` is the scenario's desired path (the
        same for every episode of a scenario) and its time span that of the torque limits.
    best : EpisodeLayout or None
        The ``ok`` episode with the smallest ``rms_error``.
    hide_ratio : float
    reach : float
        Length of the arm base → tip (m), 1 without an arm: the scale of the side view.
    """

    name: str
    root: str
    episodes: tuple[EpisodeLayout, ...]
    arm: ArmModel | None
    n_joints: int
    torque_limit: np.ndarray
    reference: EpisodeLayout | None
    best: EpisodeLayout | None
    hide_ratio: float
    reach: float = 1.0

    @property
    def summary_path(self) -> str:
        return f"{self.root}/summary"

    def reference_path(self, j: int) -> str:
        """``theta_d`` of joint index ``j`` (rad)."""
        return f"{self.root}/reference/joint{j + 1}/theta_d"

    @property
    def reference_side_path(self) -> str:
        """The desired pose in the side view."""
        return f"{self.root}/reference/side"

    @property
    def reference_space_path(self) -> str:
        """The desired tip path in 3-D (spatial arms)."""
        return f"{self.root}/reference/space"

    def limit_path(self, j: int) -> str:
        """``+limit`` and ``-limit`` of the torque of joint index ``j`` (N m)."""
        return f"{self.root}/limits/joint{j + 1}/tau"

    @property
    def key_path(self) -> str:
        """The colour key of the side view."""
        return f"{self.root}/key"

    @property
    def drawn(self) -> list[EpisodeLayout]:
        """Episodes with all series and samples: the arms of the side view."""
        return [en for en in self.episodes if en.full and en.has_samples]

    def with_signal(self, part: str, j: int) -> list[EpisodeLayout]:
        """Episodes that record signal ``part`` of joint index ``j``."""
        return [en for en in self.episodes if en.values(part, j) is not None]

    def style(self, en: EpisodeLayout, part: str, j: int, k: int) -> SeriesStyle:
        """How the ``k`` series of signal ``part`` of joint index ``j`` of ``en`` are drawn by default."""
        signal = SIGNAL[part]
        faint = en.hidden and signal.faint_when_limited and bool(np.isfinite(self.torque_limit[j]))
        if faint:
            colors, widths = [(*en.color, FAINT_ALPHA)] * k, [FAINT_WIDTH] * k
        elif signal.band:
            colors = [(*en.color, 255)] + [(*en.color, BAND_ALPHA)] * (k - 1)
            widths = [WIDTH] + [BAND_WIDTH] * (k - 1)
        else:
            colors, widths = [(*en.color, 255)] * k, [WIDTH] * k
        # A band's three series share the controller's name: one legend entry shows or hides all.
        return SeriesStyle([en.label] * k, colors, widths, visible=faint or not en.hidden)


@dataclass(frozen=True)
class SeriesStyle:
    """Legend names, RGBA colours and widths (ui points) of an entity's series, and whether the
    plots show them by default (hidden ones are greyed in the legend; a click shows them)."""

    names: list[str]
    colors: list[tuple[int, int, int, int]]
    widths: list[float]
    visible: bool


def best_index(episodes: Sequence[Episode]) -> int | None:
    """Index of the ``ok`` episode with the smallest finite ``rms_error`` (None if there is none)."""
    ranked = [(float(ep.metrics.get("rms_error", math.nan)), k) for k, ep in enumerate(episodes)
              if ep.status == "ok"]
    ranked = [(r, k) for r, k in ranked if math.isfinite(r)]
    return min(ranked)[1] if ranked else None


def hidden_by_default(episodes: Sequence[Episode], hide_ratio: float,
                      always_shown: frozenset[str] = frozenset()) -> list[str]:
    """Why each episode is hidden by default in the plots ("" for the shown ones).

    Parameters
    ----------
    episodes : sequence of Episode
        The episodes of one scenario.
    hide_ratio, always_shown
        See :class:`ViewOptions`.

    Returns
    -------
    list of str
        One entry per episode: ``""``, ``"status <s>"``, ``"no rms error"`` or ``"rms e <r> × best"``.
    """
    k = best_index(episodes)
    best = float(episodes[k].metrics["rms_error"]) if k is not None else math.nan
    reasons = []
    for ep in episodes:
        r = float(ep.metrics.get("rms_error", math.nan))
        if ep.controller in always_shown:
            reasons.append("")
        elif ep.status != "ok":
            reasons.append(f"status {ep.status}")
        elif not math.isfinite(r):
            reasons.append("no rms error")
        elif r > hide_ratio * best:
            reasons.append(f"rms e {r / best:.3g}× best" if best > 0 else "rms e > best = 0")
        else:
            reasons.append("")
    return reasons


def _lighter(rgb: tuple[int, int, int], k: int, count: int) -> tuple[int, int, int]:
    """The k-th of ``count`` seeds of a controller: its colour, then lighter ones (k = 0 is exact)."""
    f = 0.5 * k / (count - 1) if count > 1 else 0.0
    return tuple(int(round(c + (255 - c) * f)) for c in rgb)  # type: ignore[return-value]


def plan(episodes: Sequence[Episode], arms: Mapping[str, ArmModel], scenario_order: Sequence[str],
         full_series: Callable[[Episode], bool] | None, options: ViewOptions) -> list[ScenarioLayout]:
    """Lay out the episodes of a recording: one :class:`ScenarioLayout` per scenario, in ``scenario_order``.

    Raises
    ------
    ValueError
        For a repeated or missing scenario in ``scenario_order``, a scenario without an arm, or an
        episode whose ``qpos`` does not fit its scenario's arm.
    """
    order = [str(s) for s in scenario_order]
    repeated = sorted({s for s in order if order.count(s) > 1})
    if repeated:
        raise ValueError(f"write_recording: scenario_order repeats {', '.join(map(repr, repeated))}")
    by_name: dict[str, list[Episode]] = {s: [] for s in order}
    missing = []
    for ep in episodes:
        if ep.scenario in by_name:
            by_name[ep.scenario].append(ep)
        elif ep.scenario not in missing:
            missing.append(ep.scenario)
    if missing:
        raise ValueError(f"write_recording: scenario(s) {', '.join(map(repr, missing))} of the episodes are "
                         f"not in scenario_order ({', '.join(map(repr, order)) or 'empty'})")
    scenario_parts = Namer()
    # one colour per controller over the whole recording (two plug-ins whose hashed colours meet differ)
    colors = controller_colors(ep.controller for ep in episodes)
    return [_plan_scenario(name, "/" + scenario_parts(name), by_name[name], arms, full_series, options, colors)
            for name in order]


def _plan_scenario(name: str, root: str, episodes: list[Episode], arms: Mapping[str, ArmModel],
                   full_series: Callable[[Episode], bool] | None, options: ViewOptions,
                   colors: Mapping[str, tuple[float, float, float]]) -> ScenarioLayout:
    controllers = Namer(reserved=SCENARIO_PARTS)
    seeds: dict[str, Namer] = {}
    count = Counter(ep.controller for ep in episodes)
    index: Counter[str] = Counter()
    reasons = hidden_by_default(episodes, options.hide_ratio, options.always_shown)
    entries = []
    for ep, reason in zip(episodes, reasons):
        ctrl = controllers(ep.controller)
        seed = seeds.setdefault(ctrl, Namer())(f"seed{ep.seed}", unique=True)   # a repeated episode gets seed1_2
        label = ep.controller if count[ep.controller] == 1 else f"{ep.controller} s{ep.seed}"
        color = _lighter(rgb255(colors[ep.controller]), index[ep.controller], count[ep.controller])
        index[ep.controller] += 1
        full = True if full_series is None else bool(full_series(ep))
        entries.append(EpisodeLayout(ep, f"{root}/{ctrl}/{seed}", label, color, full, bool(reason), reason))
    drawn = [en for en in entries if en.full and en.has_samples]
    arm = None
    if drawn:
        if name not in arms:
            raise ValueError(f"write_recording: no ArmModel for scenario {name!r} in `arms` "
                             f"(given: {', '.join(map(repr, arms)) or 'none'})")
        arm = arms[name]
        for en in drawn:
            q = en.episode.qpos
            if q.ndim != 2 or q.shape[1] != arm.model.nq or en.episode.theta.shape[1] != arm.n:
                raise ValueError(f"write_recording: episode {en.label} of scenario {name!r} has qpos of shape "
                                 f"{q.shape} and {en.episode.theta.shape[1]} joints, but the scenario's arm has "
                                 f"nq={arm.model.nq} and {arm.n} joints")
    with_samples = [en for en in entries if en.has_samples]
    n = arm.n if arm is not None else (with_samples[0].episode.theta.shape[1] if with_samples else 0)
    limit = arm.torque_limit if arm is not None else np.full(n, np.inf)
    reference = max(drawn, key=lambda en: len(en.episode.t), default=None)
    k = best_index(episodes)
    best = entries[k] if k is not None else None
    return ScenarioLayout(name, root, tuple(entries), arm, n, np.asarray(limit, dtype=float), reference, best,
                          options.hide_ratio, reach(arm) if arm is not None else 1.0)
