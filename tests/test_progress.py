"""Progress while a batch runs (flexbench.stepcount): the loops count episode-steps once per block,
workers share the count with the parent, the runner passes it to the progress display, and counting
changes no result."""

from __future__ import annotations

import io
import multiprocessing

import pytest

from flexbench import stepcount
from flexbench.batch import run_batch
from flexbench.cli import _Progress
from flexbench.executors import ProcessExecutor
from flexbench.loading import load_suite
from flexbench.results import NONDETERMINISTIC_COLUMNS
from flexbench.runner import evaluate_suite, run_suite
from flexbench.tasks import make_batches, tasks_of

SUITE = """
name = "progress"
seed = 3
seeds = 3
controllers = ["pd-gravity"]

[defaults]
model = "single_link"
duration = 4.0
control_period = 0.001
measurement = { channels = ["theta", "phi"], noise_std = 1e-4 }
reference = { kind = "quintic", theta0 = 0.0, d = 1.0, t_m = 2.0 }

[[scenario]]
name = "soft"
plant = { eps = 0.012 }

[[scenario]]
name = "stiff"
plant = { eps = 0.008 }
"""


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    p = tmp_path_factory.mktemp("progress") / "progress.toml"
    p.write_text(SUITE)
    return load_suite(str(p))


def _timeless(row: dict) -> dict:
    """``row`` without its wall-clock columns."""
    return {k: v for k, v in row.items() if k not in NONDETERMINISTIC_COLUMNS}


def _steps(suite) -> int:
    return sum(s.n_steps for s in suite.scenarios) * suite.seeds


def test_the_loops_count_every_episode_step_once(suite):
    """A batch of episodes that all run to the end counts exactly their steps, in blocks."""
    scen = [suite.scenarios[i] for i in (0, 1, 1)]
    start = stepcount.local()
    episodes = run_batch(scen, suite.controllers[0], [1, 2, 3])
    assert [e.status for e in episodes] == ["ok"] * 3
    assert stepcount.local() - start == sum(s.n_steps for s in scen)


def test_a_unit_adds_exactly_its_planned_steps_also_when_it_raises():
    start = stepcount.local()
    with stepcount.unit(1000):
        stepcount.add(300)                  # an episode that ended early
    assert stepcount.local() - start == 1000
    with pytest.raises(RuntimeError), stepcount.unit(500):
        stepcount.add(700)                  # a batch whose episodes ran again on their own
        raise RuntimeError
    assert stepcount.local() - start == 1500


def test_a_shared_counter_gets_the_workers_counts_and_changes_no_result(suite):
    scen = list(suite.scenarios)
    alone = run_batch(scen, suite.controllers[0], [5, 6])
    counter = multiprocessing.get_context("fork").Value("q", 0)
    stepcount.share(counter)
    try:
        shared = run_batch(scen, suite.controllers[0], [5, 6])
    finally:
        stepcount.share(None)
    assert counter.value == sum(s.n_steps for s in scen)
    for a, b in zip(alone, shared):
        for f in ("theta", "phi", "tau", "y"):
            assert (getattr(a, f) == getattr(b, f)).all(), f
        assert _timeless(a.metrics) == _timeless(b.metrics)


def test_progress_moves_while_a_single_batch_runs(suite, tmp_path, monkeypatch):
    """One batch of six episodes on the serial executor: before it ends (no episode finished), the
    progress calls already show episode-steps done; at the end every step; the same rows as a run
    without progress."""
    assert len(make_batches(tasks_of(suite), 32)) == 1
    monkeypatch.setattr(ProcessExecutor, "heartbeat", 0.01)
    calls = []

    def progress(done, total, failures, running=(0, 0.0), steps=None):
        calls.append((done, total, steps))

    with_progress = run_suite(suite, tmp_path / "on", executor="serial", progress=progress, record=False,
                              report=False).rows
    total = _steps(suite)
    assert all(c[2][1] == total for c in calls)
    moving = [c[2][0] for c in calls if c[0] == 0 and 0 < c[2][0] < total]
    assert len(moving) >= 2 and moving == sorted(moving), calls
    assert calls[-1] == (6, 6, (total, total))
    without = run_suite(suite, tmp_path / "off", executor="serial", record=False, report=False).rows
    assert [_timeless(r) for r in with_progress] == [_timeless(r) for r in without]


def test_evaluate_suite_passes_steps_and_keeps_old_progress_callables(suite):
    """The tuner's path: ``steps`` reaches a callable that takes it; one without it still works."""
    seen, old = [], []
    evaluate_suite(suite, executor="serial", progress=lambda *a, **k: seen.append(k.get("steps")))
    evaluate_suite(suite, executor="serial", progress=lambda done, total, failures, running=(0, 0.0):
                   old.append(done))
    assert seen[-1] == (_steps(suite), _steps(suite))
    assert old[-1] == 6


def test_the_progress_line_shows_episode_steps_rate_and_eta():
    buf = io.StringIO()
    bar = _Progress(stream=buf, every=0.0)
    bar(0, 6, 0, running=(1, 0.0), steps=(0, 24_000))
    bar.t0 -= 2.0                       # two seconds later, 12,000 steps done: 6k/s, 2 s left
    bar(0, 6, 0, running=(1, 0.0), steps=(12_000, 24_000))
    lines = buf.getvalue().splitlines()
    assert lines[0] == "progress: 0/6 episodes, 0/24,000 episode-steps, 0 failed, 1 running, ETA ?"
    assert lines[1].startswith("progress: 0/6 episodes, 12,000/24,000 episode-steps (6")
    assert lines[1].endswith("/s), 0 failed, 1 running, ETA 2 s")


def test_the_tune_line_shows_the_batch_episode_steps_and_its_eta():
    from flexbench.cli import _TuneProgress
    from flexbench.tune.study import TuneProgress

    buf = io.StringIO()
    bar = _TuneProgress(stream=buf, every=0.0)
    p = TuneProgress(("pd-gravity",), (0,), (float("nan"),), 10, 1, 2, (0, 8), 0, (0, 40_000))
    bar(p)
    bar.batch_start = (1, bar.batch_start[1] - 4.0, 0)    # four seconds later, 20,000 steps done
    bar(TuneProgress(("pd-gravity",), (0,), (float("nan"),), 10, 1, 2, (3, 8), 0, (20_000, 40_000)))
    first, second = buf.getvalue().splitlines()
    assert first == "tune: pd-gravity 0/10; batch 1/2: 0/8 episodes, 0/40,000 episode-steps"
    assert second.startswith("tune: pd-gravity 0/10; batch 1/2: 3/8 episodes, 20,000/40,000 episode-steps (5")
    assert second.endswith("/s, batch ETA 4 s)")


def test_the_identification_stage_reports_its_progress(tmp_path):
    """A suite whose controller identifies: the progress callable that takes ``unit`` hears the
    identification experiments counted before the episodes; one without ``unit`` hears episodes only."""
    p = tmp_path / "ident.toml"
    p.write_text(SUITE.replace('controllers = ["pd-gravity"]', 'controllers = ["stochastic"]').replace("seeds = 3", "seeds = 1")
                 .replace("duration = 4.0", "duration = 0.5").replace("t_m = 2.0", "t_m = 0.3"))
    suite = load_suite(str(p))
    calls, old = [], []
    evaluate_suite(suite, executor="serial", progress=lambda done, total, failures, **k: calls.append((k.get("unit"), done, total)))
    evaluate_suite(suite, executor="serial", progress=lambda done, total, failures, running=(0, 0.0): old.append(total))
    ident = [c for c in calls if c[0] == "identifications"]
    assert ident[0] == ("identifications", 0, 2) and ident[-1] == ("identifications", 2, 2)
    assert calls.index(ident[-1]) < next(i for i, c in enumerate(calls) if c[0] is None)   # before the episodes
    assert set(old) == {2}                                                                  # 2 episodes, never 2 experiments
    buf = io.StringIO()
    bar = _Progress(stream=buf, every=0.0)
    bar(1, 2, 0, running=(1, 0.0), unit="identifications")
    bar(0, 2, 0, running=(0, 0.0), steps=(0, 1000))
    lines = buf.getvalue().splitlines()
    assert lines[0] == "progress: 1/2 identifications, 1 running, ETA ?"
    assert lines[1] == "progress: 0/2 episodes, 0/1,000 episode-steps, 0 failed, ETA ?"
