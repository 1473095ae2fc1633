"""Running a suite: episodes on an executor, rows into the journal, then results, recording and report.

    suite -> (identification of each scenario's plant, when a controller needs it)
          -> tasks (scenario x controller x seed) -> executor -> rows (journal, snapshots)
                                                            -> series of the representative seed
          -> recording (Rerun) and report (figures, report.md), from the files alone

Every episode's row and series depend only on its scenario, controller and seed, and the rows are
written in the suite's canonical order, so the results are the same whatever the executor and the
number of workers (bar the wall-clock columns, see results.NONDETERMINISTIC_COLUMNS).

The output directory is held with :class:`flexbench.rundir.RunDir`: locked for this run, refused if
it holds files of someone else, and only the files of an earlier run (its manifest) are ever deleted.
Everything that can be checked is checked before the directory is touched; a failed identification
stops the run before any episode runs.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import os
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import interrupts
from .errors import IdentificationError, OutputError, ResultsError, ScenarioError
from .executors import DEFAULT_BATCH, EXECUTORS, WorkerCrash, make_executor
from .harness import DEFAULT_EPISODE_TIMEOUT
from .identify import IdentificationResult
from .products import finish_run, save_identification, write_scenario_recording
from .provenance import explain_mismatch, suite_hash, suite_inputs
from .results import Journal, file_stem, load_series, provenance, save_series, series_name, write_snapshots
from .rundir import RunDir
from .scenario import Suite
from .tasks import (BatchTask, IdentifyTask, ModesTask, Task, crash_row, make_batches, modes_task, planned_steps,
                    spec_identifies, tasks_of, work)

__all__ = ["run_suite", "evaluate_suite", "identify_suite", "planned_files", "SuiteRun", "check_output_dir",
           "DEFAULT_BATCH", "write_scenario_recording"]


def _results(unit: Task | BatchTask, res) -> list[tuple[Task, Any]]:
    """``(task, TaskResult or WorkerCrash)`` of each episode of a finished unit of work."""
    if isinstance(unit, Task):
        return [(unit, res)]
    if isinstance(res, WorkerCrash):
        return [(t, res) for t in unit.tasks]
    return list(zip(unit.tasks, res))


def _run_units(ex, units: list[Task | BatchTask], modes: tuple[list[ModesTask], dict] | None = None):
    """Run the units on ``ex``; yields ``(task, result)`` per episode, ``(None, None)`` as heartbeats.
    The episodes of a batch whose worker crashed run again one by one, so that the episode that
    crashes it is the only one marked. ``modes``: eigenvalue analyses ``(jobs, done)`` run on the same
    workers after the units (one pool, no barrier between the two); each result goes into ``done``
    by ``(scenario_index, controller_index)``, a pair whose worker failed is left out."""
    jobs, done = modes if modes is not None else ([], {})
    crashed: list[Task] = []
    for unit, res in ex.run(work, [*units, *jobs]):
        if unit is None or isinstance(unit, ModesTask):
            if unit is not None and not isinstance(res, WorkerCrash):
                done[unit.scenario_index, unit.controller_index] = res
            yield None, None
        elif isinstance(unit, BatchTask) and isinstance(res, WorkerCrash):
            crashed.extend(unit.tasks)
        else:
            yield from _stamped(_results(unit, res))
    if crashed:
        yield from _stamped(ex.run(work, crashed))


def _stamped(pairs):
    """The pairs with the parent's provenance on every row: one flexbench version and commit for the
    whole run, whichever worker (started when) made the row; workers do not compute it."""
    for task, res in pairs:
        if task is not None and not isinstance(res, WorkerCrash):
            res.row.update(provenance())
        yield task, res


def _modes_jobs(suite: Suite, shaping: dict[int, dict]) -> list[ModesTask]:
    """Every (scenario, controller) pair's eigenvalue analysis, to run after the episodes on their
    workers, in the reverse of the suite's order: the built-in suites list the classic regulators
    last, whose analysis is the ERA (four times a Jacobian's work), so it starts early and the short
    ones fill the end (benchmarks/paper_phases.py)."""
    return [ModesTask(suite, si, ci, shaping.get(si)) for si in reversed(range(len(suite.scenarios)))
            for ci in reversed(range(len(suite.controllers)))]


def _loop_modes(suite: Suite, done: dict[tuple[int, int], dict], shaping: dict[int, dict]) -> dict[str, dict[str, dict]]:
    """The eigenvalues of every (scenario, controller) pair in the suite's order, from ``done`` (the
    workers' :func:`modes_task` results); a pair whose worker failed is computed here (the same
    function: the result does not depend on where it ran)."""
    return {s.name: {c.name: done[si, ci] if (si, ci) in done else modes_task(ModesTask(suite, si, ci, shaping.get(si)))
                     for ci, c in enumerate(suite.controllers)} for si, s in enumerate(suite.scenarios)}


class _Steps:
    """Episode-steps done of a run's episodes, for its progress display: those of the finished
    episodes, and what the executor's workers counted of the running ones (:mod:`flexbench.stepcount`)."""

    def __init__(self, ex, tasks: list[Task], finished: int = 0) -> None:
        self.ex = ex
        self.total = sum(planned_steps(t) for t in tasks)
        self.finished = self.base = finished
        self.start = ex.steps()

    def finish(self, task: Task) -> None:
        self.finished += planned_steps(task)

    def value(self) -> tuple[int, int]:
        """``(done, total)``; the workers' count is never less than the finished episodes' steps."""
        counted = self.ex.steps()
        live = self.finished if counted is None or self.start is None else self.base + counted - self.start
        return min(max(live, self.finished), self.total), self.total


def _takes(progress: Callable[..., None], name: str) -> bool:
    """Whether ``progress`` takes the keyword ``name`` (by that name or through ``**kwargs``)."""
    try:
        params = inspect.signature(progress).parameters.values()
    except (TypeError, ValueError):     # a callable without a signature
        return False
    return any(p.kind is p.VAR_KEYWORD or p.name == name for p in params)


def _reporter(progress: Callable[..., None] | None, ex, steps: _Steps):
    """``report(done, total, failures)`` calling ``progress`` with the executor's running tasks and,
    when it takes them (a ``steps`` argument or ``**kwargs``), the episode-steps ``steps=(done, total)``."""
    if progress is None:
        return lambda done, total, failures: None
    takes = _takes(progress, "steps")

    def report(done: int, total: int, failures: int) -> None:
        extra = {"steps": steps.value()} if takes else {}
        n, oldest = ex.running()       # the eigenvalue analyses on the same workers are not episodes
        progress(done, total, failures, running=(min(n, total - done), oldest), **extra)

    return report


def _stage_reporter(progress: Callable[..., None] | None, ex, unit: str):
    """``report(done, total)`` of a stage before the episodes (the identification experiments): calls
    ``progress(done, total, 0, running=..., unit=unit)`` when ``progress`` takes ``unit`` (or
    ``**kwargs``), else nothing (a caller's callback that counts episodes only is not misled)."""
    if progress is None or not _takes(progress, "unit"):
        return lambda done, total: None
    return lambda done, total: progress(done, total, 0, running=ex.running(), unit=unit)


def check_output_dir(out: Path) -> Path:
    """Create ``out`` if needed and check that it can be written (raises OutputError)."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".flexbench-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    return out


@dataclass
class SuiteRun:
    """What :func:`run_suite` produced."""

    out: Path
    rows: list[dict]
    n_run: int
    interrupted: bool = False

    @property
    def n_failed(self) -> int:
        """Episodes whose status is not ``ok``."""
        return sum(r.get("status") != "ok" for r in self.rows)


def planned_files(suite: Suite, record: bool = True, report: bool = True) -> list[str]:
    """The files a run of ``suite`` writes besides the figures (relative to the run directory), with
    the recording and the report or without."""
    files = ["episodes.jsonl", "results.csv", "results.json", "results.parquet"]
    files += ["report.md", "analysis.json"] if report else []
    files += [f"{suite.name}.rrd"] if record else []
    files += [f"series/{series_name(s.name, c.name, 0)}" for s in suite.scenarios for c in suite.controllers]
    files += [f"identification/{file_stem(s.name)}.json" for s in suite.scenarios]
    return files


def run_suite(suite: Suite, out: Path, *, jobs: int = 1, executor: str = "process", address: str | None = None,
              resume: bool = False, progress: Callable[..., None] | None = None,
              snapshot_every: float = 2.0, record: bool = True, report: bool = True, decimate: int = 1,
              episode_timeout: float | None = None, batch: int = DEFAULT_BATCH) -> SuiteRun:
    """Run every missing episode of ``suite`` and write the results, recording and report to ``out``.

    Parameters
    ----------
    jobs : int
        Worker processes (``process`` executor; one worker still runs episodes apart from this process).
    executor : str
        ``process``, ``serial`` (one task at a time in one worker process) or ``ray``.
    resume : bool
        Keep the finished episodes of an earlier run in ``out`` (same suite hash) and run the rest.
    progress : callable ``(done, total, failures, running=(n, oldest_s))``, optional
        Called as episodes finish and now and then while they run; a callable that takes a ``steps``
        argument (or ``**kwargs``) also gets ``steps=(done, total)``, the episode-steps done of the
        run's episodes, which moves while a batch runs; one that takes ``unit`` (or ``**kwargs``) is
        also called during the identification stage, with ``unit="identifications"`` and ``done``,
        ``total`` counting the scenarios' experiments (the episodes' calls have no ``unit``).
    decimate : int
        Keep every k-th sample of the time series in the Rerun recording (metrics use all samples).
    episode_timeout : float, optional
        Wall-clock limit of one episode (s); default: the suite's ``episode_timeout``, else
        :data:`flexbench.harness.DEFAULT_EPISODE_TIMEOUT`.
    batch : int
        At most this many episodes of one batched controller on scenarios of one structure run together
        (:func:`make_batches`; 1: every episode on its own). The results do not depend on it.
    """
    _check_batch(batch)
    if executor not in EXECUTORS:
        raise ScenarioError(f"--executor {executor!r}: allowed: {', '.join(EXECUTORS)}")
    interrupts.clear()
    timeout = episode_timeout if episode_timeout is not None else (suite.episode_timeout or DEFAULT_EPISODE_TIMEOUT)
    all_tasks = tasks_of(suite, timeout)
    keys = {t.key for t in all_tasks}
    inputs = suite_inputs(suite)
    shash = suite_hash(suite, inputs)
    with RunDir(Path(out), "run", "resume" if resume else "new",
                option=f"--resume {out}" if resume else f"--out {out}") as rundir:
        out = rundir.path
        if resume:
            # Check the journal's header before anything is written (a mismatch leaves the directory as it was).
            Journal.check_header(out / "episodes.jsonl", shash, lambda head: explain_mismatch(head.get("inputs"), inputs))
        # A file of the user's where this run writes one: refused before anything is deleted or written.
        planned = planned_files(suite, record, report)
        rundir.check_free(planned)
        ex = None
        interrupted = False
        modes = None
        try:
            ex = make_executor(executor, jobs, address)
            # the paper report draws the first scenario's spectra (Figs. 2 and 3): from this experiment
            identified = identify_suite(suite, ex, progress, spectra=(0,) if report and suite.report == "paper" else ())
            shaping = {i: r.to_dict() for i, r in identified.items()}
            if not resume:
                rundir.clear()
            journal = Journal(out / "episodes.jsonl", suite.name, shash, resume, keys=keys,
                              header={"inputs": json.loads(json.dumps(inputs, default=str))})
            # the workers write the series; a kill before the next snapshot must not orphan them (the
            # paths were free above, so whatever is there from now on is this run's)
            rundir.record(["episodes.jsonl"] + [f for f in planned if f.startswith("series/")])
            if resume:
                _drop_unreadable_series(out, suite, journal)
            for i, sf in shaping.items():
                rundir.record([save_identification(out, suite.scenarios[i], sf)])
            # the paper report's eigenvalue analyses run on the episodes' workers, after them
            paper = report and suite.report == "paper"
            analysed: dict[tuple[int, int], dict] = {}
            rows, n_run, interrupted = _run_episodes(suite, out, all_tasks, journal, ex, executor, shaping,
                                                     progress, snapshot_every, batch, rundir,
                                                     (_modes_jobs(suite, shaping) if paper else [], analysed))
            if paper and not interrupted and len(rows) == len(all_tasks):
                modes = _loop_modes(suite, analysed, shaping)
        except KeyboardInterrupt:
            interrupted, rows, n_run = True, [], 0
            raise
        finally:
            if ex is not None:
                ex.close()
        if interrupted:
            return SuiteRun(out, rows, n_run, interrupted=True)
        if len(rows) != len(all_tasks):   # every episode has a row, or the run is not finished
            raise ResultsError(f"{out}: {len(all_tasks) - len(rows)} episode(s) have no result; run again with "
                               f"--resume {out}")
        if record or report:
            with rundir.track(".", "figures", "identification"):
                finish_run(suite, out, rows, record=record, report=report, decimate=decimate, modes=modes,
                           jobs=min(jobs, os.cpu_count() or 1), identification=identified.get(0))
        return SuiteRun(out, rows, n_run)


def evaluate_suite(suite: Suite, *, jobs: int = 1, executor: str = "process", address: str | None = None,
                   episode_timeout: float | None = None,
                   progress: Callable[..., None] | None = None, batch: int = DEFAULT_BATCH,
                   identified: dict[int, IdentificationResult] | None = None) -> list[dict]:
    """Run every episode of ``suite`` and return its rows in canonical order, writing no file.

    The same episodes, rows and determinism as :func:`run_suite` (identification first, every
    executor, crash isolation, time limits), without the series, journal, report or recording: for
    tools that evaluate many suites, such as the tuner. ``progress(done, total, failures, running=...)``;
    ``batch`` as for :func:`run_suite`. ``identified``: :func:`identify_suite` of a suite with these
    scenarios, run once beforehand (the tuner evaluates many suites of the same scenarios); None: run
    it here. ``progress`` also gets ``steps=(done, total)`` as for :func:`run_suite`.
    """
    _check_batch(batch)
    if executor not in EXECUTORS:
        raise ScenarioError(f"--executor {executor!r}: allowed: {', '.join(EXECUTORS)}")
    timeout = episode_timeout if episode_timeout is not None else (suite.episode_timeout or DEFAULT_EPISODE_TIMEOUT)
    tasks = [dataclasses.replace(t, keep_series=False) for t in tasks_of(suite, timeout)]
    order = {t.key: n for n, t in enumerate(tasks)}
    rows: dict[tuple, dict] = {}
    ex = make_executor(executor, jobs, address)
    try:
        if identified is None:
            identified = identify_suite(suite, ex, progress)
        shaping = {i: r.to_dict() for i, r in identified.items()}     # once per scenario, not per task
        tasks = [dataclasses.replace(t, shaping=shaping.get(t.scenario_index)) for t in tasks]
        failures = 0
        steps = _Steps(ex, tasks)
        report = _reporter(progress, ex, steps)
        for task, res in _run_units(ex, make_batches(tasks, batch)):
            if task is not None:
                row = crash_row(task, res.message) if isinstance(res, WorkerCrash) else res.row
                rows[task.key] = row
                failures += row["status"] != "ok"
                steps.finish(task)
            report(len(rows), len(tasks), failures)
    finally:
        ex.close()
    return sorted(rows.values(), key=lambda r: order[(r["scenario"], r["controller"], r["seed_index"])])


def _check_batch(batch: int) -> None:
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise ScenarioError(f"--batch {batch!r}: must be a whole number of episodes >= 1")


def identify_suite(suite: Suite, ex, progress=None, spectra: Collection[int] = ()) -> dict[int, IdentificationResult]:
    """The identification stage: the experiment on every scenario's plant when a controller needs it
    (``Controller.uses_identification``), on the executor ``ex``, before any episode. Returns the
    identifications by scenario index (none when no controller identifies): the shaping filter of
    each, and the spectra and coupled fit of the scenarios in ``spectra``. The episodes, the
    eigenvalue analysis and the tuner get their controllers' ``context.identify()`` from it; a
    scenario whose experiment fails stops the run here (IdentificationError naming it)."""
    if not any(spec_identifies(c) for c in suite.controllers):
        return {}
    jobs = [IdentifyTask(suite, i, i in spectra) for i in range(len(suite.scenarios))]
    identified: dict[int, IdentificationResult] = {}
    report = _stage_reporter(progress, ex, "identifications")
    report(0, len(jobs))
    for job, res in ex.run(work, jobs):
        if job is None:                                   # a heartbeat
            report(len(identified), len(jobs))
            continue
        if isinstance(res, WorkerCrash):
            raise IdentificationError(f"scenario {suite.scenarios[job.scenario_index].name!r}: the identification "
                                      f"experiment failed: {res.message}")
        i, result, message = res
        if result is None:
            raise IdentificationError(f"scenario {suite.scenarios[i].name!r}: the identification experiment "
                                      f"cannot succeed: {message}")
        identified[i] = result
        report(len(identified), len(jobs))
    return dict(sorted(identified.items()))


def _drop_unreadable_series(out: Path, suite: Suite, journal: Journal) -> None:
    """On resume: an episode whose stored series cannot be read back runs again."""
    for si, s in enumerate(suite.scenarios):
        for c in suite.controllers:
            key = (s.name, c.name, 0)
            if key not in journal:
                continue
            p = out / "series" / series_name(s.name, c.name, 0)
            try:
                load_series(p)
            except ResultsError:
                p.unlink(missing_ok=True)
                journal.discard(key)


def _run_episodes(suite, out, all_tasks, journal, ex, executor, shaping, progress, snapshot_every, batch, rundir,
                  modes=None):
    todo = [t for t in all_tasks if t.key not in journal]
    meta = {"suite": suite.name, "description": suite.description, "source": suite.source,
            "suite_hash": journal.suite_hash, "seed": suite.seed, "seeds": suite.seeds, "report": suite.report,
            "n_episodes": len(all_tasks),
            "scenarios": [s.to_dict() for s in suite.scenarios],
            "controllers": [{"name": c.name, "params": c.param_dict, "params_from": suite.params_from(c.name)}
                            for c in suite.controllers],
            **provenance()}
    order = {t.key: n for n, t in enumerate(all_tasks)}

    def snapshot() -> list[dict]:
        rows = sorted(journal.rows.values(), key=lambda r: order.get(Journal.key(r), len(order)))
        write_snapshots(out, rows, meta)
        # Recorded once written: the manifest never lists a file this run did not write.
        series = [f"series/{series_name(r['scenario'], r['controller'], r['seed_index'])}" for r in rows]
        rundir.record([f for f in ["results.csv", "results.json", "results.parquet", *series] if (out / f).is_file()])
        return rows

    total, done = len(all_tasks), len(all_tasks) - len(todo)
    failures = sum(1 for r in journal.rows.values() if r.get("status") != "ok")
    steps = _Steps(ex, all_tasks, finished=sum(planned_steps(t) for t in all_tasks if t.key in journal))
    report = _reporter(progress, ex, steps)

    def report_progress() -> None:
        report(done, total, failures)

    report_progress()
    last = time.monotonic()
    interrupted = False
    try:
        if executor != "ray":
            # Local workers write the series themselves: the parent does not unpickle and compress them.
            todo = [dataclasses.replace(t, out_dir=str(out)) for t in todo]
        todo = [dataclasses.replace(t, shaping=shaping.get(t.scenario_index)) for t in todo]
        for task, res in _run_units(ex, make_batches(todo, batch), modes):
            if task is None:                              # a heartbeat or an eigenvalue analysis
                if done < total:                          # (the last episode's line is shown once)
                    report_progress()
                continue
            if isinstance(res, WorkerCrash):
                row = crash_row(task, res.message)
            else:
                row = res.row
                if res.episode is not None:
                    save_series(out, res.episode, task.seed_index)
            journal.append(row)
            steps.finish(task)
            done += 1
            failures += row["status"] != "ok"
            report_progress()
            if time.monotonic() - last > snapshot_every:
                snapshot()
                last = time.monotonic()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        rows = snapshot()
        journal.close()
    return rows, len(todo), interrupted
