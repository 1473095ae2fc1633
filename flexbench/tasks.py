"""A suite's work for the executors: one task per episode (or a batch of them, an identification, an
eigenvalue analysis), the worker function that runs them, and each episode's results row.

Every row depends only on its scenario, controller and seed: the scenario's parameters as columns,
the episode's metrics, how it ended. The provenance columns are stamped in the parent
(:mod:`flexbench.runner`), never by the workers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import stepcount
from .controllers.base import make_controller
from .episode import Episode
from .errors import FlexbenchError
from .estimation.shaping import ShapingFilter
from .harness import DEFAULT_EPISODE_TIMEOUT, run_episode, runtime_for
from .identify import IdentificationResult
from .results import RESULT_METRICS, format_value, provenance, save_series
from .scenario import ControllerSpec, Scenario, Suite, episode_seeds

__all__ = ["Task", "TaskResult", "BatchTask", "ModesTask", "IdentifyTask", "run_task", "run_batch_task", "modes_task",
           "identify_task", "make_batches", "tasks_of", "scenario_columns", "crash_row", "spec_identifies", "work",
           "planned_steps",
           "MODES_SETTLE", "MAX_BATCH_STEPS"]


@dataclass(frozen=True)
class Task:
    """One episode of a suite, as sent to a worker."""

    suite: Suite
    scenario_index: int
    controller_index: int
    seed_index: int
    seed: int
    keep_series: bool
    #: The shaping filter identified on this scenario's plant beforehand (ShapingFilter.to_dict()), so
    #: that workers do not each run the experiment again.
    shaping: dict | None = None
    #: Where the worker itself writes the series of a kept episode (workers on this machine), instead
    #: of sending it back to the parent (remote workers).
    out_dir: str | None = None
    #: Wall-clock limit of the episode (s).
    timeout: float | None = DEFAULT_EPISODE_TIMEOUT

    @property
    def key(self) -> tuple:
        return (self.suite.scenarios[self.scenario_index].name, self.suite.controllers[self.controller_index].name,
                self.seed_index)


@dataclass
class TaskResult:
    row: dict
    episode: Episode | None
    shaping: dict | None


def _override_keys(suite: Suite) -> list[str]:
    keys = ["eps"]
    for s in suite.scenarios:
        for k in list(s.plant.as_dict()) + list(s.nominal.as_dict()):
            if k not in keys:
                keys.append(k)
    return keys


def scenario_columns(scenario: Scenario, keys: list[str]) -> dict[str, Any]:
    """The scenario's parameters as results columns: ``<key>_true`` and ``<key>_assumed`` for each
    physical parameter in ``keys`` (the values the compiled models really have), and the settings."""
    rt = runtime_for(scenario)
    true, assumed = rt.plant_arm.params, rt.nominal.arm.params
    cols: dict[str, Any] = {"model": scenario.model, "n_joints": rt.plant_arm.n}
    for k in keys:
        cols[f"{k}_true"] = format_value(true[k])
        cols[f"{k}_assumed"] = format_value(assumed[k])
    std = scenario.measurement.noise_std
    cols["channels"] = "+".join(scenario.measurement.channels)
    cols["noise_std"] = format_value(std)
    cols["reference"] = scenario.reference.kind
    cols["duration"] = scenario.duration
    cols["control_period"] = scenario.control_period
    cols["timestep"] = rt.plant_arm.model.opt.timestep
    cols["delay"] = scenario.delay
    cols["measurement_delay"] = scenario.measurement_delay
    cols["counts_per_rev"] = format_value(scenario.measurement.counts_per_rev)
    dist = scenario.disturbance
    cols["torque_noise"] = dist.torque_noise
    cols["pushes"] = dist.pushes
    cols["push_torque"] = dist.push_torque
    return cols


def _row_head(task: Task, status: str) -> dict[str, Any]:
    scenario = task.suite.scenarios[task.scenario_index]
    return {"scenario": scenario.name, "controller": task.suite.controllers[task.controller_index].name,
            "seed": task.seed, "seed_index": task.seed_index, "status": status}


def _row_tail(task: Task, row: dict) -> dict:
    scenario = task.suite.scenarios[task.scenario_index]
    row.update(scenario_columns(scenario, _override_keys(task.suite)))
    row.update({f"axis_{k.replace('.', '_')}": v for k, v in scenario.axes})
    if scenario.family:
        row["family"] = scenario.family
    row["scenario_hash"] = scenario.hash()
    return row


def run_task(task: Task) -> TaskResult:
    """Run one episode and make its results row (the worker function of every executor)."""
    scenario = task.suite.scenarios[task.scenario_index]
    _provide_shaping(task)
    ep = run_episode(scenario, task.suite.controllers[task.controller_index], task.seed, timeout=task.timeout)
    return _task_result(task, ep)


@dataclass(frozen=True)
class BatchTask:
    """Episodes of one controller on scenarios of one structure, run together (:mod:`flexbench.batch`);
    each keeps its own row, journal entry and series."""

    tasks: tuple[Task, ...]


def run_batch_task(bt: BatchTask) -> list[TaskResult]:
    """Run a batch of episodes and make their results rows, in the batch's order."""
    from .batch import run_batch

    t0 = bt.tasks[0]
    for task in bt.tasks:
        _provide_shaping(task)
    scenarios = [t.suite.scenarios[t.scenario_index] for t in bt.tasks]
    episodes = run_batch(scenarios, t0.suite.controllers[t0.controller_index], [t.seed for t in bt.tasks],
                         timeout=t0.timeout)
    return [_task_result(t, ep) for t, ep in zip(bt.tasks, episodes)]


def _provide_shaping(task: Task) -> None:
    if task.shaping is not None:
        runtime_for(task.suite.scenarios[task.scenario_index]).provide_identification(
            ShapingFilter.from_dict(task.shaping))


def _task_result(task: Task, ep: Episode) -> TaskResult:
    """The results row of ``task``'s episode ``ep`` (its series written or kept when asked)."""
    scenario = task.suite.scenarios[task.scenario_index]
    row = _row_head(task, ep.status)
    row.update(ep.metrics)
    row["t_end"] = ep.t_end
    row["message"] = ep.message
    _row_tail(task, row)
    row["wall_time"] = ep.wall_time
    ident = runtime_for(scenario).identified
    keep = ep if task.keep_series else None
    if keep is not None and task.out_dir is not None:
        save_series(Path(task.out_dir), ep, task.seed_index)
        keep = None
    return TaskResult(row, keep, ident.shaping.to_dict() if ident is not None else None)


#: Time the closed loop runs at rest before its eigenvalues are taken (s).
MODES_SETTLE = 1.0

#: Episode-steps in one batch at most (its time series are held in memory together: ~100 B each).
MAX_BATCH_STEPS = 4_000_000


def make_batches(tasks: list[Task], batch: int) -> list[Task | BatchTask]:
    """The executor's units of work: ``tasks`` (canonical order) grouped into batches of at most
    ``batch`` episodes that share a batched controller and a :func:`flexbench.batch.structure_key`;
    episodes of a controller that is not a BatchController, and every episode when ``batch == 1``, stay
    single tasks. Units come in the order of their first episode."""
    from .batch import structure_key
    from .controllers.base import BatchController, resolve_controller

    if batch <= 1:
        return list(tasks)
    groups: dict[tuple, list[Task]] = {}
    units: list[Task | BatchTask | list[Task]] = []
    batched: dict[int, bool] = {}
    structures: dict[int, tuple] = {}
    for t in tasks:
        j = t.controller_index
        if j not in batched:
            spec = t.suite.controllers[j]
            batched[j] = issubclass(resolve_controller(spec.target), BatchController)
        if not batched[j]:
            units.append(t)
            continue
        scenario = t.suite.scenarios[t.scenario_index]
        if t.scenario_index not in structures:
            structures[t.scenario_index] = structure_key(scenario)
        key = (j, structures[t.scenario_index])
        group = groups.get(key)
        # a batch holds B episodes' series at once: at most MAX_BATCH_STEPS episode-steps
        if group is None or len(group) >= min(batch, max(1, MAX_BATCH_STEPS // scenario.n_steps)):
            group = groups[key] = []
            units.append(group)
        group.append(t)
    return [u if isinstance(u, Task) else u[0] if len(u) == 1 else BatchTask(tuple(u)) for u in units]


@dataclass(frozen=True)
class IdentifyTask:
    """The identification experiment on one scenario's plant, run by the executor before any episode;
    ``spectra``: send back the spectra and the coupled fit too (the ``paper`` report's Figs. 2 and 3),
    else the shaping filter alone."""

    suite: Suite
    scenario_index: int
    spectra: bool = False


def identify_task(task: IdentifyTask) -> tuple[int, IdentificationResult | None, str]:
    """Identify the plant of the task's scenario (a worker function): ``(index, the identification or
    None, the error message if the experiment failed)``."""
    i = task.scenario_index
    try:
        result = runtime_for(task.suite.scenarios[i]).identification()
    except FlexbenchError as exc:
        return i, None, str(exc)
    return i, result if task.spectra else IdentificationResult(result.shaping), ""


def spec_identifies(spec: ControllerSpec) -> bool:
    return make_controller(spec.target, spec.param_dict).uses_identification()


@dataclass(frozen=True)
class ModesTask:
    """The closed-loop eigenvalues of one controller on one scenario (the ``paper`` report's analysis),
    run by the executor beside the others; ``shaping`` as in :class:`Task`."""

    suite: Suite
    scenario_index: int
    controller_index: int
    shaping: dict | None = None


def modes_task(task: ModesTask) -> dict:
    """:func:`flexbench.analysis.loop_modes` of the task's pair, as JSON (a worker function)."""
    from .analysis import loop_modes
    from .executors import limit_blas_threads

    # The ERA's SVD rounds differently with more BLAS threads: one thread, as in every worker, so that
    # the eigenvalues do not depend on where (or with how many workers) they were computed.
    limit_blas_threads(1)
    _provide_shaping(task)
    return loop_modes(task.suite.scenarios[task.scenario_index], task.suite.controllers[task.controller_index],
                      settle=MODES_SETTLE).to_json()


def work(item: Task | BatchTask | ModesTask | IdentifyTask):
    """The worker function: an episode (a Task), a batch of them (a BatchTask), an eigenvalue analysis
    (a ModesTask) or an identification experiment (an IdentifyTask)."""
    if isinstance(item, IdentifyTask):
        return identify_task(item)
    if isinstance(item, ModesTask):
        return modes_task(item)
    with stepcount.unit(planned_steps(item)):
        return run_batch_task(item) if isinstance(item, BatchTask) else run_task(item)


def planned_steps(item: Task | BatchTask) -> int:
    """The episode-steps of a unit of work, if each of its episodes runs to the end."""
    tasks = item.tasks if isinstance(item, BatchTask) else (item,)
    return sum(t.suite.scenarios[t.scenario_index].n_steps for t in tasks)


def crash_row(task: Task, message: str) -> dict:
    row = _row_head(task, "error")
    row.update({k: float("nan") for k in RESULT_METRICS})
    row.update(t_end=0.0, message=message)
    return _row_tail(task, row) | provenance()        # made in the parent, as _stamped stamps the others


def tasks_of(suite: Suite, timeout: float | None = DEFAULT_EPISODE_TIMEOUT) -> list[Task]:
    """All episodes of ``suite`` in canonical order (scenario, controller, seed)."""
    seeds = episode_seeds(suite.seed, suite.seeds)
    return [Task(suite, i, j, k, seeds[k], keep_series=(k == 0), timeout=timeout)
            for i in range(len(suite.scenarios)) for j in range(len(suite.controllers)) for k in range(suite.seeds)]
