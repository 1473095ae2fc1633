"""The leaderboard's scores, from results rows alone: a declared success criterion per episode, a
robustness score per controller and a performance score on the nominal scenario.

After the dfki double_pendulum benchmark (github dfki-ric-underactuated-lab/double_pendulum):

* **success** of an episode (:func:`success`): it finished (status ``ok``) and, judged by the
  thresholds of :data:`SUCCESS` (fixed before any leaderboard run, like
  :data:`flexbench.report.claims.CRITERIA`), the arm is where the path is once the motion has
  ended, it does not ring, and the motor kept a reserve of torque;
* **family score** (:func:`family_scores`): the fraction of a controller's episodes of one
  perturbation family (the rows' ``family`` column) that succeeded;
* **robustness score**: the equal-weight mean of the family scores (the nominal scenario, family
  ``nominal``, is not a family) — double_pendulum's robustness score v2 has six families;
* **performance score** (:func:`episode_performance`), on the nominal scenario, in the form of
  double_pendulum's simulation score v2: ``success × [1 − (1/n) Σ_i tanh(π w_i c_i / norm_i)]``
  over the criteria of :data:`PERFORMANCE` (tracking error, torque cost, torque smoothness), mean
  over the nominal episodes.

The thresholds and norms are relative to the path's displacement |d| and to the motor's torque
limit, so that they mean the same on another arm (:class:`Scale`). docs/leaderboard.md gives the
reasons for every number.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import ResultsError

__all__ = ["SUCCESS", "FALLBACKS", "PERFORMANCE", "CAUSES", "CAUSE_NAMES", "failure_causes", "Criterion", "Scale", "Standing", "NOMINAL", "success", "performance_terms",
           "episode_performance", "family_scores", "standings", "scenario_scale", "NOMINAL_METRICS"]

#: The family label of the nominal scenario (the performance score's; not a perturbation family).
NOMINAL = "nominal"

#: Thresholds of the success criterion: an episode succeeds when its status is ``ok`` and
#: ``metric <= fraction × scale`` for each entry (``|d|``: the path's displacement, the norm over
#: joints; ``torque_limit``: the motor's, the largest over joints; ``1``: a ratio). A missing or NaN
#: metric fails (but for the :data:`FALLBACKS` of older runs).
SUCCESS: dict[str, tuple[float, str]] = {
    # At rest where the path ends, from the moment it ends: within 5 % of the move, the classic
    # settling band of a step response (here demanded from t_m on, not after a settling time: a
    # tracking controller arrives with its path). 50 mrad on the leaderboard's 1 rad move.
    "max_error_after_motion": (0.05, "|d|"),
    # Not ringing: the elastic mode's oscillation left after the motion (half peak-to-peak after
    # removing the trend) below 1 % of the move, the claims' "indistinguishable at plot scale"; an
    # arm inside the settling band that still vibrates by more has not come to rest.
    "residual_oscillation": (0.01, "|d|"),
    # Torque authority kept: the torque the controller commanded never reached 95 % of the motor's
    # limit (the 5 % a reserve for what the model does not know), each joint against its own motor
    # (max_i max_t |tau_cmd,i| / tau_max,i). Judged on the command, not on the applied torque:
    # injected torque noise or a lag is the plant's, not the controller's saturation.
    "torque_cmd_ratio": (0.95, "1"),
}

#: Columns that runs before them lack, and how such a row's value is had from its older columns:
#: ``torque_cmd_ratio`` as the criterion was then, the peak command over the largest limit (the
#: same where every motor has the same limit; a necessary condition for the weaker motors otherwise).
FALLBACKS = {"torque_cmd_ratio": lambda row, scale: _value(row, "peak_torque_cmd") / scale.torque_limit}


@dataclass(frozen=True)
class Criterion:
    """One term of the performance score: ``tanh(π · weight · row[column] / (norm · scale))``.

    Attributes
    ----------
    name : str
    column : str
        The results column (a metric of :data:`flexbench.metrics.METRICS`).
    weight : float
        ``w_i``.
    norm : float
        ``norm_i`` as a fraction of ``per``: the value at which the term is tanh(π w) (≈ 1 for w = 1).
    per : str
        ``"|d|"`` or ``"torque_limit"`` (of the scenario's :class:`Scale`), or a results column that
        holds the episode's own scale (``rms_torque_needed``, ``torque_rate_needed``).
    """

    name: str
    column: str
    weight: float
    norm: float
    per: str


#: The criteria of the performance score, equal weights (as the robustness families). Each norm is
#: the value at which the criterion has used up its share of the score (tanh(π) = 0.996), taken from
#: the task (docs/leaderboard.md, "The scores"):
PERFORMANCE: tuple[Criterion, ...] = (
    # RMS tracking error over the whole episode, motion included, against a tenth of the success
    # band (0.005 |d|): the band is for the arm at rest; a controller that tracks is expected an
    # order of magnitude closer while it moves.
    Criterion("tracking", "rms_error", 1.0, 0.005, "|d|"),
    # Torque cost: the commanded torque beyond the least the move needs (the nominal model's exact
    # inverse dynamics of the path, flexbench.move_needs), against the RMS of that need: spending as
    # much again as the move needs (the motor's I^2 R heating doubled) uses up the share.
    Criterion("torque_cost", "torque_excess", 1.0, 1.0, "rms_torque_needed"),
    # Torque smoothness: the RMS rate of the commanded torque beyond the need's, inside the arm's
    # mechanical band (low-passed at 3x the highest elastic frequency: faster torque is filtered by
    # the spring, and that is where amplified encoder noise lives), against the need's own RMS rate.
    Criterion("torque_smoothness", "torque_rate", 1.0, 1.0, "torque_rate_needed"),
)

#: The nominal metrics of the leaderboard table: mean over the nominal episodes that finished.
NOMINAL_METRICS = ("rms_error", "max_error_after_motion", "residual_oscillation", "peak_torque_cmd", "rms_torque",
                   "torque_excess", "torque_rate")


@dataclass(frozen=True)
class Scale:
    """What the thresholds are relative to, for one scenario.

    Attributes
    ----------
    displacement : float
        |d| (rad): the largest distance ‖θ_d(t) − θ_d(0)‖ of the path (Euclidean norm over joints;
        for a rest-to-rest move, ‖d‖).
    torque_limit : float
        The motor's torque limit (N m; the largest over joints).
    """

    displacement: float
    torque_limit: float

    def __post_init__(self) -> None:
        for name in ("displacement", "torque_limit"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ResultsError(f"{name} = {v!r}: the leaderboard's thresholds need a finite value > 0")

    def of(self, per: str, row: Mapping | None = None) -> float:
        """The scale ``per`` names: |d|, the torque limit, 1, or the ``row``'s column ``per``."""
        if per == "1":
            return 1.0
        if per == "|d|":
            return self.displacement
        if per == "torque_limit":
            return self.torque_limit
        return _value(row or {}, per)


def _value(row: Mapping, column: str) -> float:
    v = row.get(column)
    if v is None or isinstance(v, bool) or not isinstance(v, (int, float)):
        return float("nan")
    return float(v)


#: The cause of failure each threshold of :data:`SUCCESS` names (``status``: the episode did not finish).
CAUSES = {"max_error_after_motion": "band", "residual_oscillation": "ringing", "torque_cmd_ratio": "saturation"}
#: Every cause, in the order of the leaderboard's ``fail_<cause>`` columns.
CAUSE_NAMES = ("status", "band", "ringing", "saturation")


def failure_causes(row: Mapping, scale: Scale, thresholds: Mapping[str, tuple[float, str]] = SUCCESS) -> list[str]:
    """Why an episode failed the success criterion: ``["status"]`` if it did not finish, else the
    causes (:data:`CAUSES`) of every threshold it exceeds (several at once are all given; a missing
    or NaN metric counts as exceeded); empty for a success."""
    if row.get("status") != "ok":
        return ["status"]
    out = []
    for column, (fraction, per) in thresholds.items():
        v = _value(row, column) if column in row or column not in FALLBACKS else FALLBACKS[column](row, scale)
        if not (v <= fraction * scale.of(per)):        # NaN fails
            out.append(CAUSES.get(column, column))
    return out


def success(row: Mapping, scale: Scale, thresholds: Mapping[str, tuple[float, str]] = SUCCESS) -> bool:
    """Whether an episode succeeded: status ``ok`` and every metric of ``thresholds`` (default
    :data:`SUCCESS`) at most its threshold (a threshold met exactly passes; a missing or NaN metric
    fails)."""
    return not failure_causes(row, scale, thresholds)


def performance_terms(row: Mapping, scale: Scale,
                      criteria: Sequence[Criterion] = PERFORMANCE) -> dict[str, float]:
    """The terms ``tanh(π w_i c_i / norm_i)`` of :data:`PERFORMANCE` for one episode (NaN where its
    metric is missing)."""
    out = {}
    for c in criteria:
        unit = c.norm * scale.of(c.per, row)
        out[c.name] = (math.tanh(math.pi * c.weight * _value(row, c.column) / unit)
                       if unit > 0 else float("nan"))     # NaN unit: NaN term
    return out


def episode_performance(row: Mapping, scale: Scale, criteria: Sequence[Criterion] = PERFORMANCE,
                        thresholds: Mapping[str, tuple[float, str]] = SUCCESS) -> float:
    """``success × [1 − (1/n) Σ_i tanh(π w_i c_i / norm_i)]`` (0 for a failed episode, in [0, 1])."""
    if not success(row, scale, thresholds):
        return 0.0
    terms = performance_terms(row, scale, criteria)
    if any(not math.isfinite(t) for t in terms.values()):
        return 0.0
    return 1.0 - sum(terms.values()) / len(terms)


def family_scores(rows: Sequence[Mapping], scales: Mapping[str, Scale],
                  thresholds: Mapping[str, tuple[float, str]] = SUCCESS) -> dict[str, dict[str, tuple[int, int]]]:
    """Per controller and family (not the nominal one): ``(successes, episodes)``, in order of the rows."""
    out: dict[str, dict[str, tuple[int, int]]] = {}
    for r in rows:
        fam = r["family"]
        if fam == NOMINAL:
            continue
        per = out.setdefault(r["controller"], {})
        s, n = per.get(fam, (0, 0))
        per[fam] = (s + success(r, scales[r["scenario"]], thresholds), n + 1)
    return out


@dataclass
class Standing:
    """One controller's line of the leaderboard.

    Attributes
    ----------
    controller : str
    robustness : float
        Equal-weight mean over the families of the success rate, in [0, 1].
    performance : float
        Mean over the nominal episodes of :func:`episode_performance`, in [0, 1].
    families : dict
        ``family -> (successes, episodes)``.
    nominal_success : tuple of int
        ``(successes, episodes)`` on the nominal scenario.
    nominal : dict
        Mean of each of :data:`NOMINAL_METRICS` over the nominal episodes that finished (NaN if none).
    rank : int
        1 for the best: by robustness, ties by performance, then in the order of the suite.
    """

    controller: str
    robustness: float
    performance: float
    families: dict[str, tuple[int, int]]
    nominal_success: tuple[int, int]
    nominal: dict[str, float] = field(default_factory=dict)
    rank: int = 0

    def family_rate(self, family: str) -> float:
        s, n = self.families.get(family, (0, 0))
        return s / n if n else float("nan")


def standings(rows: Sequence[Mapping], scales: Mapping[str, Scale],
              controllers: Sequence[str] | None = None, criteria: Sequence[Criterion] = PERFORMANCE,
              thresholds: Mapping[str, tuple[float, str]] = SUCCESS) -> list[Standing]:
    """The leaderboard: one :class:`Standing` per controller, best first.

    Parameters
    ----------
    rows : sequence of dict
        Results rows with a ``family`` column: exactly one scenario of family ``nominal`` and at
        least one other family.
    scales : mapping
        Scenario name -> :class:`Scale`.
    controllers : sequence of str, optional
        The suite's order (ties are broken by it); default the order of the rows.
    criteria, thresholds : optional
        The performance criteria and success thresholds (default :data:`PERFORMANCE`, :data:`SUCCESS`;
        others for a sensitivity study).

    Raises
    ------
    ResultsError
        No ``family`` column, a row without a family, no or several nominal scenarios, no
        perturbation family, a controller missing from a family.
    """
    if not rows:
        raise ResultsError("no results rows")
    for r in rows:
        if "family" not in r:
            raise ResultsError("the rows have no 'family' column: give every scenario a family "
                               "(family = \"nominal\" or a perturbation family; docs/leaderboard.md)")
        if not isinstance(r["family"], str) or not r["family"]:
            raise ResultsError(f"scenario {r['scenario']!r} has no family: the leaderboard needs one on every "
                               "scenario (family = \"nominal\" or a perturbation family)")
        if r["scenario"] not in scales:
            raise ResultsError(f"scenario {r['scenario']!r}: no displacement and torque limit known for it")
    nominal_scenarios = list(dict.fromkeys(r["scenario"] for r in rows if r["family"] == NOMINAL))
    if not nominal_scenarios:
        raise ResultsError("no nominal scenario (family = \"nominal\"): the performance score is taken on it")
    if len(nominal_scenarios) > 1:
        raise ResultsError(f"{len(nominal_scenarios)} scenarios of family \"nominal\" "
                           f"({', '.join(nominal_scenarios)}); the leaderboard takes one")
    families = list(dict.fromkeys(r["family"] for r in rows if r["family"] != NOMINAL))
    if not families:
        raise ResultsError("no perturbation family: every scenario is nominal")
    order = list(controllers) if controllers is not None else list(dict.fromkeys(r["controller"] for r in rows))
    counts = family_scores(rows, scales, thresholds)
    out = []
    for c in order:
        mine = counts.get(c, {})
        missing = [f for f in families if f not in mine]
        if missing:
            raise ResultsError(f"controller {c!r} has no episodes in family {missing[0]!r}")
        nom = [r for r in rows if r["controller"] == c and r["family"] == NOMINAL]
        if not nom:
            raise ResultsError(f"controller {c!r} has no episodes in the nominal scenario")
        scale = scales[nominal_scenarios[0]]
        perf = float(np.mean([episode_performance(r, scale, criteria, thresholds) for r in nom]))
        ok = [r for r in nom if r["status"] == "ok"]
        means = {}
        for m in NOMINAL_METRICS:
            vals = [_value(r, m) for r in ok]
            vals = [v for v in vals if math.isfinite(v)]
            means[m] = float(np.mean(vals)) if vals else float("nan")
        rob = float(np.mean([mine[f][0] / mine[f][1] for f in families]))
        out.append(Standing(c, rob, perf, {f: mine[f] for f in families},
                            (sum(success(r, scale, thresholds) for r in nom), len(nom)), means))
    ranked = sorted(range(len(out)), key=lambda i: (-out[i].robustness, -out[i].performance, i))
    result = []
    for k, i in enumerate(ranked):
        out[i].rank = k + 1
        result.append(out[i])
    return result


def scenario_scale(scenario: Mapping, n_joints: int, torque_limit: float | None = None) -> Scale:
    """The :class:`Scale` of a scenario as results.json stores it (:meth:`Scenario.to_dict`).

    Parameters
    ----------
    scenario : mapping
        With ``reference``, ``model`` and ``plant``.
    n_joints : int
    torque_limit : float, optional
        The plant's torque limit when known (the rows' ``torque_limit_true``); otherwise the
        scenario's override, else the compiled model's (the MJCF is read, nothing is simulated).

    Raises
    ------
    ResultsError
        A path that never comes to rest (no after-the-motion metrics), one that does not move, or
        a model that cannot be read.
    """
    from .errors import FlexbenchError
    from .reference import reference_from_mapping, sample_reference

    name = scenario.get("name", "?")
    try:
        ref = reference_from_mapping(scenario["reference"])
    except (FlexbenchError, KeyError, TypeError) as exc:
        raise ResultsError(f"scenario {name!r}: unreadable reference ({exc})") from None
    t_end = ref.t_end
    if not math.isfinite(t_end):
        raise ResultsError(f"scenario {name!r}: its path ({ref.kind}) never comes to rest, so it has no "
                           "after-the-motion metrics for the success criterion; use a rest-to-rest path")
    times = np.linspace(0.0, t_end, 2001) if t_end > 0 else np.zeros(1)
    theta_d = sample_reference(ref, times, n_joints)[:, 0, :]
    d = float(np.max(np.linalg.norm(theta_d - theta_d[0], axis=1)))
    if not d > 0:
        raise ResultsError(f"scenario {name!r}: the path does not move (|d| = 0); the thresholds are "
                           "relative to its displacement")
    if torque_limit is None:
        torque_limit = _model_torque_limit(scenario)
    try:
        return Scale(d, float(torque_limit))
    except ResultsError as exc:
        raise ResultsError(f"scenario {name!r}: {exc}") from None


def _model_torque_limit(scenario: Mapping) -> float:
    plant = scenario.get("plant") or {}
    override = plant.get("torque_limit")
    if override is not None:
        return float(np.max(np.atleast_1d(override)))
    return _compiled_limit(str(scenario.get("model", "single_link")))


_LIMITS: dict[str, float] = {}


def _compiled_limit(model: str) -> float:
    if model not in _LIMITS:
        from .arm import load_arm
        from .errors import FlexbenchError

        try:
            _LIMITS[model] = float(np.max(load_arm(model).torque_limit))
        except FlexbenchError as exc:
            raise ResultsError(f"model {model!r}: cannot read its torque limit ({exc})") from None
    return _LIMITS[model]
