"""Equal-budget tuning of a suite's controllers with Optuna (``flexbench tune``; docs/tuning.md).

Every controller gets the same number of trials, on the same training episodes (the suite's training
scenarios x a fixed list of seeds: common random numbers), from a seeded TPE sampler:

    suite + [tune] -> TunePlan (training scenarios, seeds, search spaces, objective)
        batch b = trials b*k .. b*k+k-1 of every controller, asked from its study in trial-number
              order (the sampler reseeded per trial from the suite seed, the controller's name and the
              trial number)
            -> ONE suite with a ControllerSpec ``<controller>#<trial>`` per trial -> evaluate_suite
            -> each trial's value (flexbench.tune.objective) told in trial-number order
        -> tuned.toml, tune.json, convergence figure (flexbench.tune.output)

The batch size k is a setting, not the number of workers, and a trial's parameters depend only on
the trials before it and its number, so the study is the same for any ``--jobs`` and executor. The
studies live in ``DIR/study.journal`` (Optuna's journal storage), written as the trials are asked and
told, so ``--resume`` continues an interrupted tuning: the trials of the unfinished batch that were
asked are evaluated again with their stored parameters, the rest of the batch is asked, and the
final study equals an uninterrupted one. A resume with other settings is refused, naming what differs.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import interrupts
from ..controllers.base import make_controller
from ..errors import FlexbenchError, InputError, OutputError, ResultsError, ScenarioError
from ..files import read_file
from ..loading import load_suite
from ..paramsources import read_toml
from ..rundir import RunDir
from ..scenario import ControllerSpec, Scenario, Suite, episode_seeds
from .objective import Objective, TrialOutcome
from .space import SearchSpace, build_space

__all__ = ["TuneSettings", "TunePlan", "TrialRecord", "TuneProgress", "TuneResult", "plan_tuning", "tune",
           "read_study", "trial_seed", "TUNE_KEYS", "STUDY_FILE"]

#: The scalar keys of a suite's ``[tune]`` table (its sub-tables are ``[tune.<controller>]``).
#: The largest torque weight (rad per N m): the torque term 1e6 times the error term already.
MAX_TORQUE_WEIGHT = 1e6
TUNE_KEYS = ("scenarios", "families", "seeds", "seed", "batch", "startup_trials", "torque_weight", "try_base",
             "training_suite", "failure_cost", "from_defaults")
#: The Optuna journal of the studies, in the tune directory.
STUDY_FILE = "study.journal"
#: Mixed into the suite seed to derive the seed of the training episodes, so that they differ from
#: the episodes of ``flexbench run`` at any suite seed ("tune" in ASCII).
_TRAIN_SALT = 0x74756E65
#: How a trial's sampler is seeded (stored with the studies: a journal seeded otherwise is not resumed).
_SEEDING = "SeedSequence([seed, sha256(controller)[:8], trial])"


@dataclass(frozen=True)
class TuneSettings:
    """The ``[tune]`` table of a suite.

    Attributes
    ----------
    scenarios : tuple of str
        The training scenarios by name (a swept scenario's base name selects all its points).
    families : tuple of str
        The training scenarios by ``family``; with ``scenarios``, the union. One of the two must be
        given: tuning trains only on the scenarios declared for it, never on the evaluation's.
    seeds : int
        Training episodes per scenario and trial (>= 1).
    seed : int or None
        Seed of the training episodes (their seeds are ``episode_seeds(seed, seeds)``); None: drawn
        from the suite seed (SeedSequence([suite seed, 'tune'])), unlike the suite's own episodes.
    batch : int
        Trials asked, evaluated and told together, per controller (>= 1).
    startup_trials : int
        Trials sampled at random before TPE models the results (>= 0).
    torque_weight : float
        Weight of ``rms_torque`` in an episode's cost (rad / (N m), >= 0).
    try_base : bool
        Whether trial 0 is the suite's own parameters (where they lie inside the ranges).
    training_suite : str
        A suite file (relative to the suite's) whose scenarios the training ones are chosen from
        (``scenarios``/``families`` then name its scenarios), e.g. randomised conditions (``draws``)
        that ``flexbench run`` of the suite never evaluates; empty: the suite's own scenarios.
    failure_cost : float
        Added to an episode's cost when it fails the leaderboard's success criterion (rad, >= 0).
    from_defaults : bool
        Whether the trials start from the controllers' defaults under the suite's ``[params]`` only,
        not from its ``params_files`` (earlier tuned values): every controller, a user's too, then
        gets the same budget from the same kind of start.
    tables : tuple of (controller, dict)
        The ``[tune.<controller>]`` tables (flexbench.tune.space).
    """

    scenarios: tuple[str, ...] = ()
    families: tuple[str, ...] = ()
    seeds: int = 3
    seed: int | None = None
    batch: int = 8
    startup_trials: int = 10
    torque_weight: float = 0.0
    try_base: bool = True
    training_suite: str = ""
    failure_cost: float = 0.0
    from_defaults: bool = False
    tables: tuple[tuple[str, Any], ...] = field(default=())

    def __post_init__(self) -> None:
        for key, low in (("seeds", 1), ("batch", 1), ("startup_trials", 0)):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < low or v > 10**6:
                raise ScenarioError(f"{key} = {v!r}: must be an integer >= {low}")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, int)
                                      or not 0 <= self.seed < 2**63):
            raise ScenarioError(f"seed = {self.seed!r}: must be an integer >= 0")
        w = self.torque_weight
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not 0 <= w <= MAX_TORQUE_WEIGHT:
            # (beyond it the failure cost bound B overflows and every finished episode costs inf)
            raise ScenarioError(f"torque_weight = {w!r}: must be a number from 0 to {MAX_TORQUE_WEIGHT:g}")
        if not isinstance(self.try_base, bool):
            raise ScenarioError(f"try_base = {self.try_base!r}: must be true or false")
        if not isinstance(self.from_defaults, bool):
            raise ScenarioError(f"from_defaults = {self.from_defaults!r}: must be true or false")
        if not isinstance(self.training_suite, str):
            raise ScenarioError(f"training_suite = {self.training_suite!r}: must be a path to a suite file")
        f = self.failure_cost
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not 0 <= f <= MAX_TORQUE_WEIGHT:
            raise ScenarioError(f"failure_cost = {f!r}: must be a number from 0 to {MAX_TORQUE_WEIGHT:g} (rad)")
        for key in ("scenarios", "families"):
            if not all(isinstance(s, str) for s in getattr(self, key)):
                raise ScenarioError(f"{key} = {list(getattr(self, key))!r}: must be a list of names")

    @classmethod
    def from_table(cls, table: Any, controllers: Sequence[str], narrowed: bool, where: str) -> TuneSettings:
        """Validate a ``[tune]`` table (``where`` names it in messages)."""
        if not isinstance(table, dict):
            raise ScenarioError(f"{where}: expected a table, got {type(table).__name__}")
        kw: dict[str, Any] = {}
        tables = []
        for key, value in table.items():
            if isinstance(value, dict):
                if key not in controllers:
                    if not narrowed:
                        raise ScenarioError(f"{where}: [tune.{key}] names no controller of the suite "
                                            f"({', '.join(controllers)})")
                    continue
                tables.append((key, value))
            elif key in TUNE_KEYS:
                kw[key] = value
            else:
                raise ScenarioError(f"{where}: unknown key {key!r}; allowed: {', '.join(TUNE_KEYS)}, and "
                                    "[tune.<controller>] tables")
        for key in ("scenarios", "families"):
            if key in kw:
                if not isinstance(kw[key], list) or not kw[key]:
                    raise ScenarioError(f"{where}: {key} must be a non-empty list of "
                                        f"{'scenario names' if key == 'scenarios' else 'scenario families'}")
                kw[key] = tuple(kw[key])
        if not kw.get("scenarios") and not kw.get("families"):
            raise ScenarioError(f"{where}: declare the training scenarios: scenarios = [\"<name>\", ...] or "
                                "families = [\"<family>\", ...] (tuning never sees the others)")
        for key in ("torque_weight", "failure_cost"):
            if isinstance(kw.get(key), int) and not isinstance(kw.get(key), bool):
                kw[key] = float(kw[key])
        try:
            return cls(tables=tuple(tables), **kw)
        except ScenarioError as exc:
            raise ScenarioError(f"{where}: {exc}") from None

    def table(self, controller: str) -> dict | None:
        return dict(self.tables).get(controller)


@dataclass(frozen=True)
class TunePlan:
    """Everything that decides a tuning, resolved and validated before anything runs.

    Attributes
    ----------
    suite : Suite
        The suite, with the tuned controllers (and their parameters: the base of every trial).
    settings : TuneSettings
    scenarios : tuple of Scenario
        The training scenarios.
    spaces : tuple of SearchSpace
        One per tuned controller, in the order of ``suite.controllers``.
    objective : Objective
    trials : int
        Trials per controller (the equal budget).
    sampler_seed : int
        Seed of the TPE sampler (the suite seed or ``--seed``).
    train_seed : int
        Seed the training episodes' seeds derive from.
    """

    suite: Suite
    settings: TuneSettings
    scenarios: tuple[Scenario, ...]
    spaces: tuple[SearchSpace, ...]
    objective: Objective
    trials: int
    sampler_seed: int
    train_seed: int

    @property
    def controllers(self) -> list[str]:
        return [s.controller for s in self.spaces]

    @property
    def seeds(self) -> list[int]:
        """The training episodes' seeds (the same for every trial and scenario)."""
        return episode_seeds(self.train_seed, self.settings.seeds)

    @property
    def n_batches(self) -> int:
        return math.ceil(self.trials / self.settings.batch)

    def batch_suite(self, specs: Sequence[ControllerSpec]) -> Suite:
        """The suite that evaluates ``specs`` on the training episodes."""
        s = self.suite
        return Suite(name=f"{s.name}-tune", description=s.description, source=s.source, scenarios=self.scenarios,
                     controllers=tuple(specs), seed=self.train_seed, seeds=self.settings.seeds, report="generic",
                     episode_timeout=s.episode_timeout)

    def record(self) -> dict:
        """What decides the studies, as plain data (stored with them; a resume must match it)."""
        from ..provenance import suite_inputs

        base = self.batch_suite(self.suite.controllers)
        record = {
            "controllers": self.controllers, "trials": self.trials, "seeds": self.seeds,
            "scenarios": [s.name for s in self.scenarios], "inputs": suite_inputs(base),
            "objective": self.objective.to_json(), "batch": self.settings.batch,
            "sampler": {"name": "TPESampler", "seed": self.sampler_seed, "per_trial_seed": _SEEDING,
                        "multivariate": True,
                        "constant_liar": True, "startup_trials": self.settings.startup_trials},
            "try_base": self.settings.try_base,
            "spaces": {sp.controller: sp.to_json() for sp in self.spaces},
        }
        return json.loads(json.dumps(record, default=str))


def _training_scenarios(suite: Suite, settings: TuneSettings, where: str) -> tuple[Scenario, ...]:
    """The scenarios named in ``scenarios`` or with a family in ``families``, in suite order."""
    for key, have in (("scenarios", [s.name for s in suite.scenarios]), ("families", [s.family for s in suite.scenarios])):
        for n in getattr(settings, key):
            if not any(h == n or (key == "scenarios" and h.startswith(n + "[")) for h in have):
                what = "scenario" if key == "scenarios" else "family"
                raise ScenarioError(f"{where}: {key}: unknown {what} {n!r}; the suite's: "
                                    f"{', '.join(dict.fromkeys(h for h in have if h)) or '(none)'}")
    return tuple(s for s in suite.scenarios
                 if s.family in settings.families
                 or any(s.name == n or s.name.startswith(n + "[") for n in settings.scenarios))


def _derived_seed(seed: int, salt: int) -> int:
    return int(np.random.SeedSequence([seed, salt]).generate_state(1, np.uint32)[0])


def plan_tuning(suite_name_or_path: str, *, trials: int, controllers: list[str] | None = None,
                seed: int | None = None, params_files: Sequence[str | Path] = (),
                param_overrides: Sequence[str] = (), max_episodes: int | None = None) -> TunePlan:
    """Load a suite and resolve its tuning (raises a one-line FlexbenchError on bad input).

    Parameters
    ----------
    suite_name_or_path : str
        A built-in suite name or a TOML file with (optionally) a ``[tune]`` table.
    trials : int
        Trials per controller (>= 1).
    controllers : list of str, optional
        The controllers to tune (default: the suite's).
    seed : int, optional
        Overrides the suite seed (``--seed``): the sampler's seed and the training seeds derive from it.
    params_files, param_overrides : sequence, optional
        ``--params FILE`` and ``--param controller.key=value`` (flexbench.paramsources): the base of
        every trial (and trial 0), as for :func:`flexbench.loading.load_suite`.
    max_episodes : int, optional
        Refuse a tuning of more episodes (trials x training scenarios x seeds x controllers), counted
        before any trial runs (``--max-episodes``; ``--yes`` lifts it).
    """
    from ..harness import runtime_for

    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ScenarioError(f"--trials {trials!r}: must be an integer >= 1")
    from ..suitefile import suite_path

    peek = read_toml(suite_path(suite_name_or_path), str(suite_path(suite_name_or_path)), "suite")
    from_defaults = isinstance(peek.get("tune"), dict) and peek["tune"].get("from_defaults") is True
    suite = load_suite(suite_name_or_path, seed=seed, controllers=controllers, params_files=params_files,
                       param_overrides=param_overrides, suite_params_files=not from_defaults)
    where = f"{suite.source}: [tune]"
    data = read_toml(Path(suite.source), suite.source, "suite")       # the [tune] table, which Suite does not keep
    names = [c.name for c in suite.controllers]
    settings = TuneSettings.from_table(data.get("tune", {}), names, controllers is not None, where)
    source = suite
    if settings.training_suite:
        path = Path(suite.source).parent / settings.training_suite
        if not path.is_file():
            raise ScenarioError(f"{where}: training_suite = {settings.training_suite!r}: no such suite file ({path})")
        # Its scenarios only: its controllers and parameters play no part (rigid: any built-in would do).
        source = load_suite(str(path), controllers=["rigid"])
    scenarios = _training_scenarios(source, settings, where)
    n_episodes = trials * len(scenarios) * settings.seeds * len(suite.controllers)
    if max_episodes is not None and n_episodes > max_episodes:
        raise ScenarioError(f"tuning {suite.name!r} runs {n_episodes} episodes ({trials} trials x {len(scenarios)} "
                            f"scenarios x {settings.seeds} seeds x {len(suite.controllers)} controllers), more than "
                            f"--max-episodes {max_episodes}; pass --yes to run it")
    joints = {runtime_for(s).plant_arm.n for s in scenarios}
    if len(joints) > 1 and any("per_joint" in (t or {}) for _, t in settings.tables):
        raise ScenarioError(f"{where}: per_joint needs training scenarios with one number of joints "
                            f"(they have {sorted(joints)})")
    setups = sorted({(runtime_for(s).plant_arm.n, s.control_period, s.n_steps) for s in scenarios})
    spaces = tuple(build_space(spec, settings.table(spec.name), max(joints), f"{suite.source}: [tune.{spec.name}]",
                               setups) for spec in suite.controllers)
    objective = Objective.for_scenarios(scenarios, settings.seeds, settings.torque_weight, settings.failure_cost)
    train_seed = settings.seed if settings.seed is not None else _derived_seed(suite.seed, _TRAIN_SALT)
    return TunePlan(suite, settings, scenarios, spaces, objective, trials, suite.seed, train_seed)


# -- the studies ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrialRecord:
    """One finished trial.

    Attributes
    ----------
    number : int
        Its number in the controller's study (from 0).
    value : float
        The objective.
    status : str
        ``ok``, ``failed`` or ``invalid`` (flexbench.tune.objective.TrialOutcome).
    n_failed : int
    message : str
    params : dict
        The controller's parameters of the trial (all of them: base, fixed and searched).
    searched : dict
        The values of the searched dimensions (``{name: number}``).
    """

    number: int
    value: float
    status: str
    n_failed: int
    message: str
    params: dict
    searched: dict


@dataclass(frozen=True)
class TuneProgress:
    """Where a tuning is, for a progress display.

    ``done[i]`` trials of ``controllers[i]`` are finished, the best with the value ``best[i]`` (NaN
    before the first); batch ``batch`` of ``n_batches`` is running, ``episodes`` = (done, total) of its
    episodes, ``failures`` of them did not finish ok; ``steps`` = (done, total) of its episode-steps
    (they move while the episodes run; (0, 0) when unknown).
    """

    controllers: tuple[str, ...]
    done: tuple[int, ...]
    best: tuple[float, ...]
    trials: int
    batch: int
    n_batches: int
    episodes: tuple[int, int] = (0, 0)
    failures: int = 0
    steps: tuple[int, int] = (0, 0)


@dataclass(frozen=True)
class TuneResult:
    """What :func:`tune` produced: every controller's trials (by number) and the files written."""

    out: Path
    plan: TunePlan
    trials: dict[str, list[TrialRecord]]
    files: list[Path]

    def best(self, controller: str) -> TrialRecord:
        """The best trial of ``controller`` (the lowest value; the lowest number among equals)."""
        return min(self.trials[controller], key=lambda t: (t.value, t.number))


class _HeldByRunDir:
    """The journal's lock: the run directory's lock already makes this process its only writer."""

    def acquire(self) -> bool:
        return True

    def release(self) -> None:
        pass


def _optuna():
    try:
        import optuna
    except ImportError:  # pragma: no cover  (a dependency)
        raise ScenarioError("flexbench tune needs Optuna: pip install 'optuna>=5.1,<6'") from None
    return optuna


def _storage(path: Path):
    optuna = _optuna()
    _drop_torn_line(path)
    from optuna.storages.journal import JournalFileBackend

    return optuna.storages.JournalStorage(JournalFileBackend(str(path), lock_obj=_HeldByRunDir()))


def _drop_torn_line(path: Path) -> None:
    """Cut a last line that a killed process left half-written (it would corrupt the next append),
    and refuse a journal that is not one (a binary or edited file: Optuna would fail on it)."""
    if not os.path.lexists(path):
        return
    try:
        data = read_file(path, "journal")
    except InputError as exc:
        raise ResultsError(f"unreadable tune journal: {exc}; use a new --out") from None
    if data and not data.endswith(b"\n"):
        data = data[:data.rfind(b"\n") + 1]
        with open(path, "r+b") as f:
            f.truncate(len(data))
    for no, line in enumerate(data.split(b"\n")[:-1], 1):
        try:
            entry = json.loads(line.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
            raise ResultsError(f"{path}: line {no} is not an Optuna journal entry ({type(exc).__name__}); "
                               "the study is corrupt: use a new --out") from None
        if not isinstance(entry, dict) or not isinstance(entry.get("op_code"), int):
            raise ResultsError(f"{path}: line {no} is not an Optuna journal entry (no op_code); the study is "
                               "corrupt: use a new --out")


def trial_seed(sampler_seed: int, controller: str, number: int) -> int:
    """The seed of the sampler that asks trial ``number`` of ``controller``'s study.

    From the tuning seed, the controller's name (the first 8 bytes of the SHA-256 of its UTF-8
    bytes: stable across processes and Python versions, unlike ``hash()``) and the trial number, so
    that two controllers with equally shaped search spaces (pd-gravity and pd-online-gravity) are
    not proposed the same points, while the same controller and seed always are.
    """
    name = int.from_bytes(hashlib.sha256(controller.encode("utf-8")).digest()[:8], "big")
    return int(np.random.SeedSequence([sampler_seed, name, number]).generate_state(1, np.uint32)[0])


def _trial_sampler(plan: TunePlan, controller: str, number: int):
    """The sampler that asks trial ``number`` of ``controller``: TPE, seeded by :func:`trial_seed`
    (so the trial's parameters depend on the study's history, never on when a process started)."""
    optuna = _optuna()
    return optuna.samplers.TPESampler(seed=trial_seed(plan.sampler_seed, controller, number),
                                      n_startup_trials=plan.settings.startup_trials, multivariate=True,
                                      constant_liar=True)


def _study(storage, name: str, sampler=None):
    optuna = _optuna()
    return optuna.load_study(study_name=name, storage=storage,
                             sampler=sampler or optuna.samplers.RandomSampler(seed=0))


_SETTINGS_ATTR = "flexbench_settings"
_WHAT = {"controllers": "the controllers differ", "trials": "the number of trials (--trials) differs",
         "seeds": "the training seeds differ", "scenarios": "the training scenarios differ",
         "inputs": "the suite differs", "objective": "the objective differs", "batch": "the batch size differs",
         "sampler": "the sampler's settings differ", "try_base": "try_base differs",
         "spaces": "the search spaces differ"}


def _explain(old: dict, new: dict) -> str:
    """What differs between the settings stored with a study and the plan's now."""
    from ..provenance import explain_mismatch

    for key, what in _WHAT.items():
        if old.get(key) == new.get(key):
            continue
        if key == "inputs":
            detail = explain_mismatch(old.get(key), new[key])
            return f"{what} ({detail})" if detail else what
        if key in ("controllers", "trials", "scenarios", "seeds", "batch"):
            return f"{what}: {_short(old.get(key))} then, {_short(new.get(key))} now"
        return what
    return ""


def _short(v: Any) -> str:
    return ", ".join(map(str, v)) if isinstance(v, list) else str(v)


def _open_studies(storage, plan: TunePlan, record: dict, resume: bool, option: str) -> None:
    """Create the studies (a new tuning) or check them against the plan (``--resume``)."""
    optuna = _optuna()
    existing = {s.study_name: s for s in storage.get_all_studies()}
    if resume:
        extra = sorted(set(existing) - set(plan.controllers))
        if extra:
            raise ScenarioError(f"{option}: the tuning there has other controllers ({', '.join(sorted(existing))}"
                                f"; now {', '.join(plan.controllers)}); tune into a new directory")
        for s in existing.values():
            old = s.user_attrs.get(_SETTINGS_ATTR)
            if old is not None and old != record:
                raise ScenarioError(f"{option}: refused: {_explain(old, record) or 'the settings differ'}; "
                                    "repeat the command of that tuning, or tune into a new directory")
    for space in plan.spaces:
        name = space.controller
        s = existing.get(name)
        if s is not None and s.user_attrs.get(_SETTINGS_ATTR) is not None:
            continue
        if s is not None:          # created by a tuning that stopped before it was complete
            optuna.delete_study(study_name=name, storage=storage)
        study = optuna.create_study(study_name=name, storage=storage, direction="minimize",
                                    sampler=optuna.samplers.RandomSampler(seed=0))
        start = space.start() if plan.settings.try_base else {}
        if start:
            study.enqueue_trial(start)
        study.set_user_attr(_SETTINGS_ATTR, record)


def _record_of(trial) -> TrialRecord:
    a = trial.user_attrs
    return TrialRecord(trial.number, float(trial.value), a.get("status", "ok"), int(a.get("n_failed", 0)),
                       a.get("message", ""), a.get("params", {}), dict(trial.params))


def read_study(storage, plan: TunePlan) -> dict[str, list[TrialRecord]]:
    """Every controller's finished trials, by number."""
    optuna = _optuna()
    out = {}
    for name in plan.controllers:
        trials = _study(storage, name).get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
        out[name] = [_record_of(t) for t in sorted(trials, key=lambda t: t.number)]
    return out


def _pending(storage, plan: TunePlan, space: SearchSpace, lo: int, hi: int) -> list:
    """Trials ``lo .. hi-1`` of the controller's study that wait for their value: the ones asked
    before an interruption, then the rest of the batch, asked now in trial-number order."""
    optuna = _optuna()
    TS = optuna.trial.TrialState
    name = space.controller
    trials = _study(storage, name).get_trials(deepcopy=False)
    asked = [t for t in trials if t.state != TS.WAITING]
    if any(t.state == TS.RUNNING and t.number < lo for t in asked):     # batches finish in order
        raise OutputError(f"the study of {name!r} has an unfinished trial before batch {lo}..{hi - 1}; "
                          "tune into a new directory")
    distributions = space.distributions()
    for number in range(len(asked), hi):
        trial = _study(storage, name, _trial_sampler(plan, name, number)).ask(distributions)
        if trial.number != number:
            raise OutputError(f"the study of {name!r} asked trial {trial.number}, expected {number}")
    trials = _study(storage, name).get_trials(deepcopy=False, states=(TS.RUNNING,))
    return sorted((t for t in trials if lo <= t.number < hi), key=lambda t: t.number)


def _tell(storage, name: str, number: int, outcome: TrialOutcome, params: dict) -> None:
    study = _study(storage, name)
    trial_id = storage.get_trial_id_from_study_id_trial_number(storage.get_study_id_from_name(name), number)
    attrs = {"status": outcome.status, "n_failed": outcome.n_failed, "message": outcome.message,
             "params": json.loads(json.dumps(params, default=str)), "costs": list(outcome.costs)}
    for key, value in attrs.items():
        storage.set_trial_user_attr(trial_id, key, value)
    study.tell(number, outcome.value)


def _label(controller: str, number: int) -> str:
    return f"{controller}#{number}"


class _Tracker:
    """Trials finished and best value per controller, for the progress display."""

    def __init__(self, plan: TunePlan, trials: dict[str, list[TrialRecord]],
                 progress: Callable[[TuneProgress], None] | None) -> None:
        self.plan = plan
        self.progress = progress
        self.done = {c: len(trials[c]) for c in plan.controllers}
        self.best = {c: min((t.value for t in trials[c]), default=math.nan) for c in plan.controllers}
        self.batch = 0

    def told(self, controller: str, value: float) -> None:
        self.done[controller] += 1
        if not value >= self.best[controller]:        # also when best is NaN
            self.best[controller] = value

    def show(self, episodes: tuple[int, int] = (0, 0), failures: int = 0, steps: tuple[int, int] = (0, 0)) -> None:
        if self.progress is not None:
            cs = tuple(self.plan.controllers)
            self.progress(TuneProgress(cs, tuple(self.done[c] for c in cs), tuple(self.best[c] for c in cs),
                                       self.plan.trials, self.batch + 1, self.plan.n_batches, episodes, failures,
                                       steps))


def _run_batch(storage, plan: TunePlan, batch: int, tracker: _Tracker, *, jobs: int, executor: str,
               address: str | None, episode_timeout: float | None, identified: dict) -> None:
    """Ask, evaluate (one suite) and tell batch ``batch`` of every controller's study; ``identified``:
    the training scenarios' identification (:func:`flexbench.runner.identify_suite`)."""
    from ..runner import evaluate_suite

    k = plan.settings.batch
    lo, hi = batch * k, min((batch + 1) * k, plan.trials)
    work: list[tuple[SearchSpace, int, dict, TrialOutcome | None]] = []
    for space in plan.spaces:
        for trial in _pending(storage, plan, space, lo, hi):
            params = space.params(trial.params)
            invalid = None
            try:
                make_controller(space.target, params)
            except FlexbenchError as exc:
                invalid = plan.objective.invalid(" ".join(str(exc).split()))
            work.append((space, trial.number, params, invalid))
    if not work:
        return
    tracker.batch = batch
    tracker.show()
    specs = [ControllerSpec(_label(sp.controller, n), ControllerSpec("", p).params, sp.target)
             for sp, n, p, invalid in work if invalid is None]
    rows: dict[str, list[dict]] = {}
    if specs:
        def progress(done, total, failures, running=(0, 0.0), steps=(0, 0)):
            tracker.show((done, total), failures, steps)

        for row in evaluate_suite(plan.batch_suite(specs), jobs=jobs, executor=executor, address=address,
                                  episode_timeout=episode_timeout, progress=progress, identified=identified):
            rows.setdefault(row["controller"], []).append(row)
    for space, number, params, invalid in work:
        outcome = invalid or plan.objective.outcome(rows.get(_label(space.controller, number), []))
        _tell(storage, space.controller, number, outcome, params)
        tracker.told(space.controller, outcome.value)
    tracker.show()


def _identify(plan: TunePlan, held, jobs: int, executor: str, address: str | None) -> dict:
    """The training scenarios' identification stage (:func:`flexbench.runner.identify_suite`), once for
    every batch, on ``held`` or an executor of its own."""
    from ..executors import make_executor
    from ..runner import identify_suite

    ex = held if held is not None else make_executor(executor, jobs, address)
    try:
        return identify_suite(plan.batch_suite(plan.suite.controllers), ex)
    finally:
        if ex is not held:
            ex.close()


def tune(plan: TunePlan, out: Path, *, jobs: int = 1, executor: str = "process", address: str | None = None,
         resume: bool = False, episode_timeout: float | None = None,
         progress: Callable[[TuneProgress], None] | None = None, command: str = "") -> TuneResult:
    """Tune every controller of ``plan`` with the same budget and write the results to ``out``.

    Parameters
    ----------
    plan : TunePlan
        From :func:`plan_tuning`.
    out : Path
        The tune directory (a flexbench run directory of kind ``tune``): ``study.journal``,
        ``tuned.toml``, ``tune.json``, ``convergence.png|svg|pdf``.
    jobs, executor, address, episode_timeout
        As for :func:`flexbench.runner.evaluate_suite`; they do not change the result.
    resume : bool
        Continue the tuning in ``out`` (the same plan, else refused).
    progress : callable, optional
        Called with a :class:`TuneProgress` as trials and episodes finish.
    command : str
        The command line, for the comments of ``tuned.toml``.

    Raises
    ------
    KeyboardInterrupt
        On the user's interrupt: the finished trials are in ``study.journal`` (``resume=True`` goes on).
    """
    from ..executors import EXECUTORS, make_executor
    from .output import write_outputs

    if executor not in EXECUTORS:
        raise ScenarioError(f"--executor {executor!r}: allowed: {', '.join(EXECUTORS)}")
    optuna = _optuna()
    interrupts.clear()
    record = plan.record()
    out = Path(out)
    with RunDir(out, "tune", "resume" if resume else "new", option=f"--out {out}") as rundir:
        path = rundir.path / STUDY_FILE
        if resume and not path.is_file():
            raise OutputError(f"--out {out} --resume: no tuning to resume there (no {STUDY_FILE})")
        verbosity = optuna.logging.get_verbosity()
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        held = None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                storage = _storage(path) if resume else None
                if resume:
                    _open_studies(storage, plan, record, True, f"--out {out} --resume")
                elif STUDY_FILE in rundir.files and path.is_file() and not (rundir.path / "tune.json").is_file():
                    raise OutputError(f"--out {out}: holds an interrupted tuning; --resume continues it (or "
                                      "delete the directory to start again)")
                # What can fail comes before an earlier tuning's files are deleted.
                if executor == "ray":      # one Ray instance for all batches (else each batch starts one)
                    held = make_executor(executor, jobs, address)
                identified = _identify(plan, held, jobs, executor, address)
                if not resume:
                    rundir.clear()
                    storage = _storage(path)
                    rundir.record([STUDY_FILE])
                    _open_studies(storage, plan, record, False, f"--out {out}")
                tracker = _Tracker(plan, read_study(storage, plan), progress)
                for b in range(plan.n_batches):
                    _run_batch(storage, plan, b, tracker, jobs=jobs, executor=executor, address=address,
                               episode_timeout=episode_timeout, identified=identified)
                trials = read_study(storage, plan)
        finally:
            optuna.logging.set_verbosity(verbosity)
            if held is not None:
                held.close()
        files = write_outputs(rundir.path, plan, trials, command)
        rundir.record(files)
    return TuneResult(out, plan, trials, files)
