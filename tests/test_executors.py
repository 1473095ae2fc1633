"""Executors: the same suite gives the same rows on every executor (serial, process pool, Ray)."""

from __future__ import annotations

import csv

import pytest

from flexbench.executors import (ProcessExecutor, SerialExecutor, WorkerCrash, blas_threads, limit_blas_threads,
                                 make_executor, one_blas_thread)
from flexbench.errors import ScenarioError
from flexbench.results import NONDETERMINISTIC_COLUMNS
from flexbench.runner import run_suite
from flexbench.loading import load_suite

SUITE = """
name = "mini"
seeds = 2
controllers = ["rigid", "pd-gravity"]
[defaults]
duration = 0.3
measurement = { channels = ["theta", "phi"], noise_std = 1e-4 }
reference = { t_m = 0.2 }
[[scenario]]
name = "a"
[[scenario]]
name = "b"
plant = { eps = 0.02 }
"""


def _rows(path):
    with open(path / "results.csv") as f:
        return [{k: v for k, v in r.items() if k not in NONDETERMINISTIC_COLUMNS} for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    p = tmp_path_factory.mktemp("suite") / "mini.toml"
    p.write_text(SUITE)
    return load_suite(str(p))


@pytest.fixture(scope="module")
def serial_rows(suite, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    run_suite(suite, out, jobs=1, executor="serial", record=False, report=False)
    return _rows(out)


def _square(x):
    return x * x


def _crash_on_three(x):
    if x == 3:
        import os

        os._exit(1)
    return x


def test_serial_and_process_executors_yield_every_task():
    assert sorted(r for t, r in SerialExecutor().run(_square, range(5)) if t is not None) == [0, 1, 4, 9, 16]
    ex = ProcessExecutor(2)
    try:
        assert sorted(r for t, r in ex.run(_square, range(7)) if t is not None) == [x * x for x in range(7)]
    finally:
        ex.close()


def test_a_crashing_worker_marks_only_its_task():
    ex = ProcessExecutor(2)
    try:
        results = {t: r for t, r in ex.run(_crash_on_three, range(6)) if t is not None}   # (no heartbeats)
    finally:
        ex.close()
    assert sorted(results) == list(range(6))
    assert isinstance(results[3], WorkerCrash)
    assert all(results[i] == i for i in range(6) if i != 3)


def test_one_blas_thread_holds_one_thread_inside_and_restores_the_count():
    import scipy.linalg  # noqa: F401  (loads scipy's OpenBLAS beside numpy's)

    start = blas_threads()
    if not start:
        pytest.skip("no OpenBLAS found in this process")
    try:
        limit_blas_threads(2)
        with one_blas_thread():
            assert blas_threads() == [1] * len(start)
        assert blas_threads() == [2] * len(start)
    finally:
        for n in set(start):
            limit_blas_threads(n)


def test_unknown_executor_is_an_error():
    with pytest.raises(ScenarioError, match="allowed: process, serial, ray"):
        make_executor("dask", 2)


def test_process_pool_gives_the_serial_rows(suite, serial_rows, tmp_path):
    run_suite(suite, tmp_path, jobs=2, executor="process", record=False, report=False)
    assert _rows(tmp_path) == serial_rows


def test_ray_gives_the_serial_rows(suite, serial_rows, tmp_path):
    ray = pytest.importorskip("ray", reason="Ray is an optional extra: pip install 'flexbench[ray]'")
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, object_store_memory=100 * 1024**2)
    except Exception as exc:  # noqa: BLE001 - a machine that cannot host Ray at all
        pytest.skip(f"a local Ray instance cannot start here: {exc}")
    try:
        run_suite(suite, tmp_path, jobs=2, executor="ray", record=False, report=False)
    finally:
        ray.shutdown()
    assert _rows(tmp_path) == serial_rows


class _StaleWorkers(SerialExecutor):
    """A serial executor whose "workers" stamp their rows with another checkout's commit, as workers
    started before a commit (or an edit) of the checkout would."""

    def run(self, fn, items):
        for item, res in super().run(fn, items):
            for r in (res if isinstance(res, list) else [res]):
                if item is not None and hasattr(r, "row"):
                    r.row["git_commit"] = "0123456789ab-stale"
            yield item, res


def test_every_row_carries_the_parents_provenance(suite):
    """One run, one commit: the parent stamps its own provenance on the rows that workers made."""
    from flexbench.results import provenance
    from flexbench.runner import _run_units
    from flexbench.tasks import make_batches, tasks_of

    tasks = tasks_of(suite)
    for batch in (1, 2):
        pairs = [(t, r) for t, r in _run_units(_StaleWorkers(), make_batches(tasks, batch)) if t is not None]
        assert len(pairs) == len(tasks)
        assert {r.row["git_commit"] for _, r in pairs} == {provenance()["git_commit"]}
