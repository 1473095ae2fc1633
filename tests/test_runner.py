"""Tests of flexbench.runner / results / executors: determinism across executors and runs, resume
after a kill, failing and crashing controllers, and the results files."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

import flexbench
from flexbench.cli import main
from flexbench.harness import run_episode
from flexbench.measurement import MeasurementSpec
from flexbench.reference import ReferenceSpec
from flexbench.results import NONDETERMINISTIC_COLUMNS
from flexbench.runner import run_suite
from flexbench.tasks import tasks_of
from flexbench.scenario import Scenario, episode_seeds
from flexbench.loading import load_suite

FLEXBENCH = str(Path(sys.executable).with_name("flexbench"))

#: Test controllers, imported by path ``fbtest_runner_ctrls:Name`` (also by the worker processes).
CTRL_MODULE = "fbtest_runner_ctrls"
CTRL_SOURCE = '''
import multiprocessing
import os

import numpy as np

from flexbench.controllers.base import Controller


class _Zero(Controller):
    requires = ("theta",)

    def reset(self, context):
        self.n = context.n_joints

    def step(self, t, y, ref):
        return np.zeros(self.n)


class Boom(_Zero):
    """Raises inside step at t = 0.05 s."""

    def step(self, t, y, ref):
        if t >= 0.05:
            raise RuntimeError("boom in step")
        return np.zeros(self.n)


class ResetBoom(_Zero):
    def reset(self, context):
        raise ValueError("cannot reset")


class BadShape(_Zero):
    def step(self, t, y, ref):
        return np.zeros(self.n + 1)


class NanTorque(_Zero):
    def step(self, t, y, ref):
        return np.full(self.n, np.nan) if t >= 0.02 else np.zeros(self.n)


class Crash(_Zero):
    """Kills its worker process at t = 0.01 s (raises instead when run in the main process)."""

    def step(self, t, y, ref):
        if t >= 0.01:
            if multiprocessing.parent_process() is None:
                raise RuntimeError("Crash controller run outside a worker process")
            os._exit(1)
        return np.zeros(self.n)
'''


@pytest.fixture(autouse=True)
def _restore_sigterm():
    """cli.main(["run", ...]) installs a SIGTERM handler in this process: put the old one back."""
    old = signal.getsignal(signal.SIGTERM)
    yield
    signal.signal(signal.SIGTERM, old)


@pytest.fixture
def ctrls(tmp_path, monkeypatch):
    """Make ``fbtest_runner_ctrls`` importable here, in worker processes and in subprocesses."""
    d = tmp_path / "ctrl_module"
    d.mkdir()
    (d / f"{CTRL_MODULE}.py").write_text(CTRL_SOURCE)
    monkeypatch.syspath_prepend(str(d))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(d)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    return d


def suite_file(tmp_path: Path, *, name: str = "tiny", seeds: int = 3,
               controllers=("rigid", "slow", "pd-gravity"), duration: float = 0.3, t_m: float = 0.2,
               scenarios: str | None = None, fname: str | None = None) -> Path:
    if scenarios is None:
        scenarios = '[[scenario]]\nname = "a"\n\n[[scenario]]\nname = "b"\nplant = { eps = 0.02 }\n'
    text = (f'name = "{name}"\nseeds = {seeds}\ncontrollers = {json.dumps(list(controllers))}\n\n'
            f"[defaults]\nduration = {duration}\n"
            'measurement = { channels = ["theta", "phi"], noise_std = 1e-4 }\n'
            f"reference = {{ d = 0.5, t_m = {t_m} }}\n\n{scenarios}")
    p = tmp_path / (fname or f"{name}.toml")
    p.write_text(text)
    return p


def csv_rows(d: Path, deterministic: bool = True) -> list[dict]:
    with open(d / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    if deterministic:
        rows = [{k: v for k, v in r.items() if k not in NONDETERMINISTIC_COLUMNS} for r in rows]
    return rows


def series_content(d: Path) -> dict:
    """Every stored series array (bar the wall-clock compute_ns) and its meta (bar the wall-clock metrics)."""
    out = {}
    for p in sorted((d / "series").glob("*.npz")):
        with np.load(p, allow_pickle=False) as z:
            for k in z.files:
                if k == "__meta__":
                    meta = json.loads(str(z[k]))
                    meta["metrics"] = {m: v for m, v in meta["metrics"].items() if m not in NONDETERMINISTIC_COLUMNS}
                    out[(p.name, k)] = json.dumps(meta, sort_keys=True)
                elif k != "compute_ns":
                    out[(p.name, k)] = z[k].copy()
    return out


def row_diffs(a: list[dict], b: list[dict], skip: tuple[str, ...] = ()) -> list[tuple]:
    """(row, column, value in a, value in b) of every cell that differs (a readable failure)."""
    out = [(i, k, x.get(k), y.get(k)) for i, (x, y) in enumerate(zip(a, b))
           for k in sorted(x.keys() | y.keys()) if k not in skip and x.get(k) != y.get(k)]
    return out + ([("rows", len(a), len(b))] if len(a) != len(b) else [])


def assert_same_series(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], str):
            assert a[k] == b[k], k
        else:
            assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
            assert np.array_equal(a[k], b[k], equal_nan=True), k   # bit-identical (no tolerance)


# --------------------------------------------------------------------------------------------------
# Determinism
# --------------------------------------------------------------------------------------------------


def test_serial_process_pool_and_repeated_runs_are_bit_identical(tmp_path):
    suite = load_suite(str(suite_file(tmp_path)))
    assert suite.n_episodes == 2 * 3 * 3
    dirs = {"serial": tmp_path / "serial", "again": tmp_path / "again", "pool": tmp_path / "pool"}
    run_suite(suite, dirs["serial"], jobs=1, record=False, report=False)
    run_suite(suite, dirs["again"], jobs=1, record=False, report=False)
    run_suite(suite, dirs["pool"], jobs=2, executor="process", record=False, report=False)
    ref_rows = csv_rows(dirs["serial"])
    assert len(ref_rows) == suite.n_episodes
    assert all(r["status"] == "ok" for r in ref_rows)
    ref_series = series_content(dirs["serial"])
    assert len({k[0] for k in ref_series}) == 2 * 3          # representative seed of each pair
    for name in ("again", "pool"):
        assert csv_rows(dirs[name]) == ref_rows, name
        assert_same_series(series_content(dirs[name]), ref_series)
        # The wall-clock columns are there, just not compared.
        assert all(r["compute_us_mean"] for r in csv_rows(dirs[name], deterministic=False))
    # The parquet snapshots agree too.
    import pyarrow.parquet as pq

    tables = [pq.read_table(d / "results.parquet").drop_columns(
        [c for c in NONDETERMINISTIC_COLUMNS if c in pq.read_table(d / "results.parquet").column_names])
        for d in dirs.values()]
    assert tables[0].equals(tables[1]) and tables[0].equals(tables[2])


def test_rows_are_in_canonical_order_with_the_episode_seeds(tmp_path):
    suite = load_suite(str(suite_file(tmp_path)))
    run_suite(suite, tmp_path / "out", jobs=1, record=False, report=False)
    rows = csv_rows(tmp_path / "out")
    seeds = episode_seeds(suite.seed, suite.seeds)
    expected = [(s.name, c.name, k, seeds[k]) for s in suite.scenarios for c in suite.controllers for k in range(3)]
    assert [(r["scenario"], r["controller"], int(r["seed_index"]), int(r["seed"])) for r in rows] == expected
    assert [t.key for t in tasks_of(suite)] == [e[:3] for e in expected]


SCEN = Scenario(name="det", duration=0.3, reference=ReferenceSpec(d=0.5, t_m=0.2),
                measurement=MeasurementSpec(("theta", "phi"), 1e-4))
_ARRAYS = ("t", "theta", "theta_dot", "phi", "phi_dot", "theta_d", "tau", "tau_cmd", "spring_torque", "y", "qpos")


def test_run_episode_is_repeatable_and_the_seed_sets_the_noise():
    a = run_episode(SCEN, "slow", 1234)
    b = run_episode(SCEN, "slow", 1234)
    c = run_episode(SCEN, "slow", 4321)
    assert a.status == b.status == c.status == "ok"
    for k in _ARRAYS:
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and np.array_equal(x, y), k
    assert a.telemetry.keys() == b.telemetry.keys()
    for k in a.telemetry:
        assert np.array_equal(a.telemetry[k], b.telemetry[k]), k
    same = {k: v for k, v in a.metrics.items() if k not in NONDETERMINISTIC_COLUMNS}
    assert same == {k: v for k, v in b.metrics.items() if k not in NONDETERMINISTIC_COLUMNS}

    def noise(ep):
        return ep.y - np.hstack([ep.theta, ep.phi])

    na, nc = noise(a), noise(c)
    assert np.array_equal(na, noise(b))
    assert not np.allclose(na, nc)
    assert np.std(na) == pytest.approx(1e-4, rel=0.2) and np.std(nc) == pytest.approx(1e-4, rel=0.2)
    assert not np.array_equal(a.theta, c.theta)      # the loop reacts to the noise


def test_every_controller_meets_the_same_noise_for_a_seed():
    a = run_episode(SCEN, "rigid", 99)
    b = run_episode(SCEN, "pd-gravity", 99)
    # y - state recovers the noise up to rounding (y = state + noise is computed in floating point).
    np.testing.assert_allclose(a.y - np.hstack([a.theta, a.phi]), b.y - np.hstack([b.theta, b.phi]), rtol=0, atol=1e-12)
    assert not np.allclose(a.theta, b.theta)


# --------------------------------------------------------------------------------------------------
# Resume
# --------------------------------------------------------------------------------------------------


def _journal_rows(path: Path) -> int:
    try:
        return max(0, path.read_bytes().count(b"\n") - 1)
    except FileNotFoundError:
        return 0


def test_resume_after_sigkill(tmp_path):
    suite_path = suite_file(tmp_path, name="big", seeds=12, controllers=("rigid", "pd-gravity"), duration=0.5,
                            t_m=0.3)
    suite = load_suite(str(suite_path))
    total = suite.n_episodes
    assert total == 48
    out = tmp_path / "killed"
    journal = out / "episodes.jsonl"
    proc = subprocess.Popen([FLEXBENCH, "run", str(suite_path), "--out", str(out), "--jobs", "1", "--no-recording"],
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while proc.poll() is None and _journal_rows(journal) < 3 and time.monotonic() < deadline:
            time.sleep(0.005)
        assert proc.poll() is None, "the run finished before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    done = _journal_rows(journal)
    assert 0 < done < total
    # A line torn by the kill: the start of a row, no newline.
    lines = journal.read_text().splitlines()
    with open(journal, "a") as f:
        f.write(lines[-1][: len(lines[-1]) // 2])

    ref = tmp_path / "ref"
    run_suite(suite, ref, jobs=1, record=False, report=False)

    rc = main(["run", str(suite_path), "--resume", str(out), "--jobs", "1", "--no-recording"])
    assert rc == 0
    rows = csv_rows(out)
    keys = [(r["scenario"], r["controller"], r["seed_index"]) for r in rows]
    assert len(keys) == len(set(keys)) == total
    # git_commit is the checkout's state when each process first asked (cached per process): a
    # subprocess started after an edit of the checkout reads "-dirty" where this process did not.
    assert row_diffs(rows, csv_rows(ref), skip=("git_commit",)) == []
    # The journal now holds each episode exactly once, every line whole.
    body = journal.read_text().splitlines()
    parsed = [json.loads(x) for x in body]
    assert parsed[0]["suite"] == "big"
    assert len(parsed) == 1 + total
    assert len({(r["scenario"], r["controller"], r["seed_index"]) for r in parsed[1:]}) == total
    assert (out / "report.md").is_file()
    assert_same_series(series_content(out), series_content(ref))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupted_run_exits_130_and_keeps_the_finished_episodes(tmp_path, sig):
    suite_path = suite_file(tmp_path, name="big", seeds=12, controllers=("rigid", "pd-gravity"), duration=0.5,
                            t_m=0.3)
    out = tmp_path / "out"
    journal = out / "episodes.jsonl"
    proc = subprocess.Popen([FLEXBENCH, "run", str(suite_path), "--out", str(out), "--jobs", "1", "--no-recording"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while proc.poll() is None and _journal_rows(journal) < 3 and time.monotonic() < deadline:
            time.sleep(0.005)
        assert proc.poll() is None, "the run finished before it could be interrupted"
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130
    assert "Traceback" not in stderr
    assert "interrupted:" in stderr and f"--resume {out}" in stderr
    snap = {(r["scenario"], r["controller"], r["seed_index"]) for r in csv_rows(out)}
    journaled = {(r["scenario"], r["controller"], str(r["seed_index"]))
                 for r in map(json.loads, journal.read_text().splitlines()[1:])}
    assert snap and snap <= journaled and len(journaled) < 48
    assert not (out / "report.md").exists()
    assert main(["run", str(suite_path), "--resume", str(out), "--jobs", "1", "--no-recording"]) == 0
    assert len(csv_rows(out)) == 48


def test_resume_prints_how_many_episodes_ran(tmp_path, capsys):
    p = suite_file(tmp_path, seeds=1, controllers=("rigid",), scenarios='[[scenario]]\nname = "a"\n')
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out), "--jobs", "1", "--no-recording"]) == 0
    before = (out / "results.csv").read_text()
    capsys.readouterr()
    assert main(["run", str(p), "--resume", str(out), "--jobs", "1", "--no-recording"]) == 0
    assert "0 episode(s) run" in capsys.readouterr().out
    assert (out / "results.csv").read_text() == before


def test_resume_of_another_suite_is_refused(tmp_path, capsys):
    p = suite_file(tmp_path, seeds=1, controllers=("rigid",), scenarios='[[scenario]]\nname = "a"\n')
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out), "--jobs", "1", "--no-recording"]) == 0
    journal_before = (out / "episodes.jsonl").read_bytes()
    other = suite_file(tmp_path, seeds=1, controllers=("rigid",), fname="other.toml",
                       scenarios='[[scenario]]\nname = "a"\nplant = { eps = 0.03 }\n')
    capsys.readouterr()
    rc = main(["run", str(other), "--resume", str(out), "--jobs", "1"])
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexbench: error:")
    assert str(out) in lines[0] and "different hash" in lines[0] and "--out" in lines[0]
    assert "scenario 'a'" in lines[0]                 # what differs
    assert (out / "episodes.jsonl").read_bytes() == journal_before


def test_resume_on_an_empty_directory_is_refused(tmp_path, capsys):
    p = suite_file(tmp_path, seeds=1, controllers=("rigid",), scenarios='[[scenario]]\nname = "a"\n')
    empty = tmp_path / "empty"
    empty.mkdir()
    rc = main(["run", str(p), "--resume", str(empty), "--jobs", "1"])
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexbench: error:")
    assert "--resume" in lines[0] and "not a flexbench run directory" in lines[0]
    assert not any(empty.iterdir())


# --------------------------------------------------------------------------------------------------
# Failing controllers, diverging plants, crashing workers
# --------------------------------------------------------------------------------------------------


def test_failures_are_recorded_and_the_suite_goes_on(tmp_path, ctrls):
    names = ["rigid"] + [f"{CTRL_MODULE}:{c}" for c in ("Boom", "ResetBoom", "BadShape", "NanTorque")]
    scenarios = ('[[scenario]]\nname = "a"\n\n'
                 '[[scenario]]\nname = "div"\ntheta_bound = 0.05   # the moving link leaves the bound: diverged\n')
    suite = load_suite(str(suite_file(tmp_path, seeds=1, controllers=names, scenarios=scenarios)))
    res = run_suite(suite, tmp_path / "out", jobs=1, record=False, report=True)
    rows = {(r["scenario"], r["controller"]): r for r in res.rows}
    assert len(rows) == 2 * len(names)

    ok = rows[("a", "rigid")]
    assert ok["status"] == "ok" and ok["message"] == "" and math.isfinite(ok["rms_error"])

    div = rows[("div", "rigid")]
    assert div["status"] == "diverged"
    assert "plant diverged" in div["message"] and "theta_bound" in div["message"]
    assert 0 < div["t_end"] < 0.3

    boom = rows[("a", f"{CTRL_MODULE}:Boom")]
    assert boom["status"] == "error"
    assert "RuntimeError: boom in step" in boom["message"] and "t = 0.0500 s" in boom["message"]
    assert boom["t_end"] == pytest.approx(0.05)
    assert "controller reset failed" in rows[("a", f"{CTRL_MODULE}:ResetBoom")]["message"]
    assert "cannot reset" in rows[("a", f"{CTRL_MODULE}:ResetBoom")]["message"]
    assert "shape" in rows[("a", f"{CTRL_MODULE}:BadShape")]["message"]
    assert "non-finite torque" in rows[("a", f"{CTRL_MODULE}:NanTorque")]["message"]
    for key, r in rows.items():
        if r["status"] != "ok":
            # Tracking metrics are missing (NaN, stored as null), status and message say why.
            assert r["rms_error"] is None or math.isnan(r["rms_error"]), key
            assert r["message"], key
    for c in names[1:]:
        assert rows[("a", c)]["status"] == "error", c
    # The files agree with the rows.
    csvr = {(r["scenario"], r["controller"]): r for r in csv_rows(tmp_path / "out", deterministic=False)}
    assert csvr[("a", f"{CTRL_MODULE}:Boom")]["status"] == "error"
    assert csvr[("a", f"{CTRL_MODULE}:Boom")]["rms_error"] == "nan"
    assert csvr[("div", "rigid")]["status"] == "diverged"
    report = (tmp_path / "out" / "report.md").read_text()
    assert "boom in step" in report and "**diverged**" in report


def test_a_crashing_worker_fails_only_its_episode(tmp_path, ctrls):
    crash = f"{CTRL_MODULE}:Crash"
    scen = '[[scenario]]\nname = "a"\n'
    suite = load_suite(str(suite_file(tmp_path, seeds=1, controllers=("rigid", crash, "pd-gravity"), scenarios=scen)))
    res = run_suite(suite, tmp_path / "pool", jobs=2, executor="process", record=False, report=False)
    rows = {r["controller"]: r for r in res.rows}
    assert [r["controller"] for r in res.rows] == ["rigid", crash, "pd-gravity"]
    assert rows[crash]["status"] == "error"
    assert "worker process crashed" in rows[crash]["message"]
    assert rows["rigid"]["status"] == "ok" and rows["pd-gravity"]["status"] == "ok"
    # The survivors' results are those of a run without the crashing controller.
    ref_suite = load_suite(str(suite_file(tmp_path, seeds=1, controllers=("rigid", "pd-gravity"), scenarios=scen,
                                          fname="ref.toml")))
    ref = run_suite(ref_suite, tmp_path / "ref", jobs=1, record=False, report=False)
    strip = lambda r: {k: v for k, v in r.items() if k not in NONDETERMINISTIC_COLUMNS}  # noqa: E731
    for r in ref.rows:
        assert strip(rows[r["controller"]]) == strip(r)
    crow = csv_rows(tmp_path / "pool")[1]
    assert crow["status"] == "error" and "worker process crashed" in crow["message"]
    assert crow["scenario_hash"] == suite.scenarios[0].hash()


def test_stochastic_controller_stores_its_identification(tmp_path):
    # The only episode here that runs the hammer-test identification (about a second).
    p = suite_file(tmp_path, seeds=1, controllers=("stochastic",), scenarios='[[scenario]]\nname = "a"\n')
    res = run_suite(load_suite(str(p)), tmp_path / "out", jobs=1, record=False, report=False)
    (row,) = res.rows
    assert row["status"] == "ok", row["message"]
    ident = json.loads((tmp_path / "out" / "identification" / "a.json").read_text())
    for k in ("omega_n", "zeta", "q", "b"):
        assert len(ident[k]) == 1 and math.isfinite(ident[k][0]) and ident[k][0] > 0, k


def test_the_identification_stage_returns_the_data_the_episodes_use(tmp_path):
    """identify_suite returns each scenario's identification (the spectra only where asked);
    evaluate_suite given it runs no experiment of its own and its controllers get exactly that."""
    import dataclasses

    from flexbench.executors import make_executor
    from flexbench.harness import runtime_for
    from flexbench.identify import IdentificationResult
    from flexbench.runner import evaluate_suite, identify_suite

    suite = load_suite(str(suite_file(tmp_path, seeds=1, controllers=("stochastic", "pd-gravity"))))
    ex = make_executor("serial", 1, None)
    try:
        identified = identify_suite(suite, ex, spectra=(1,))
    finally:
        ex.close()
    assert sorted(identified) == [0, 1]
    assert not identified[0].spectra and len(identified[1].spectra) == 1
    assert identified[0].to_dict() != identified[1].to_dict()
    rows = lambda r: [(x["scenario"], x["controller"], x["status"], x["rms_error"], x["rms_torque"]) for x in r]  # noqa: E731
    base = rows(evaluate_suite(suite, executor="serial"))
    assert rows(evaluate_suite(suite, executor="serial", identified=identified)) == base
    detuned = {i: IdentificationResult(dataclasses.replace(r.shaping, omega_n=tuple(1.3 * w for w in r.shaping.omega_n)))
               for i, r in identified.items()}
    other = rows(evaluate_suite(suite, executor="serial", identified=detuned))
    for a, b in zip(base, other):
        assert (a == b) == (a[1] == "pd-gravity"), (a, b)      # only the identifying controller changes
    # the worker's experiment is the one this process runs on the same scenario (run here last: forked
    # workers would inherit it)
    assert identified[1].to_dict() == runtime_for(suite.scenarios[1]).identification().to_dict()


# --------------------------------------------------------------------------------------------------
# Results files
# --------------------------------------------------------------------------------------------------

REQUIRED_COLUMNS = ("scenario", "controller", "seed", "status", "rms_error", "max_error", "max_error_after_motion",
                    "residual_oscillation", "rms_torque", "peak_torque", "compute_us_mean", "compute_us_p99",
                    "eps_true", "eps_assumed", "noise_std", "flexbench_version", "mujoco_version", "git_commit",
                    "scenario_hash")


def _no_constants(name):
    raise AssertionError(f"results.json holds the non-JSON token {name}")


def test_results_files(tmp_path, ctrls):
    names = ("rigid", "pd-gravity", f"{CTRL_MODULE}:Boom")
    suite = load_suite(str(suite_file(tmp_path, seeds=2, controllers=names)))
    out = tmp_path / "out"
    res = run_suite(suite, out, jobs=1)
    n = suite.n_episodes
    assert len(res.rows) == n == 2 * 3 * 2

    # results.csv
    with open(out / "results.csv", newline="") as f:
        reader = csv.DictReader(f)
        cols = reader.fieldnames
        rows = list(reader)
    for c in REQUIRED_COLUMNS:
        assert c in cols, c
    assert len(rows) == n
    by = {(r["scenario"], r["controller"], r["seed_index"]): r for r in rows}
    r = by[("b", "rigid", "0")]
    assert float(r["eps_true"]) == 0.02 and float(r["eps_assumed"]) == 0.02
    assert float(by[("a", "rigid", "0")]["eps_true"]) == 0.01
    assert float(r["noise_std"]) == 1e-4
    assert r["flexbench_version"] == flexbench.__version__
    assert r["mujoco_version"] == mujoco.__version__
    assert r["scenario_hash"] == suite.scenarios[1].hash()
    assert r["status"] == "ok" and float(r["rms_error"]) > 0 and float(r["compute_us_p99"]) > 0
    assert by[("a", f"{CTRL_MODULE}:Boom", "1")]["rms_error"] == "nan"

    # results.json: strict JSON (NaN written as null) with the same rows and the run's metadata
    text = (out / "results.json").read_text()
    data = json.loads(text, parse_constant=_no_constants)
    assert data["columns"] == cols
    assert len(data["rows"]) == n
    assert data["suite"] == "tiny" and data["seeds"] == 2 and len(data["scenarios"]) == 2
    assert [c["name"] for c in data["controllers"]] == list(names)
    assert data["flexbench_version"] == flexbench.__version__
    err = [x for x in data["rows"] if x["status"] == "error"]
    assert len(err) == 4 and all(x["rms_error"] is None for x in err)
    assert [x["scenario"] for x in data["rows"]] == [x["scenario"] for x in rows]

    # results.parquet
    import pyarrow.parquet as pq

    table = pq.read_table(out / "results.parquet")
    assert table.num_rows == n
    assert table.column_names == cols
    assert table.column("controller").to_pylist() == [x["controller"] for x in rows]
    assert table.column("rms_error").to_pylist()[0] == pytest.approx(float(rows[0]["rms_error"]))

    # The journal: a header and one line per episode.
    jl = (out / "episodes.jsonl").read_text().splitlines()
    head = json.loads(jl[0])
    assert head["suite"] == "tiny" and head["suite_hash"] == data["suite_hash"]
    assert set(head["inputs"]) == {"scenarios", "controllers", "order", "seed", "seeds", "code"}
    assert len(jl) == 1 + n

    # Series of the representative seed, the recording and the report.
    series = sorted(p.name for p in (out / "series").glob("*.npz"))
    assert len(series) == 2 * 3 and all(s.endswith("__s0.npz") for s in series)
    rrd = out / "tiny.rrd"
    assert rrd.is_file() and rrd.stat().st_size > 0
    report = (out / "report.md").read_text()
    assert "# flexbench report: tiny" in report and "## Scenario `a`" in report and "## Scenario `b`" in report
    assert (out / "figures" / "tracking_a.png").is_file()

    # No temporary file left anywhere.
    leftovers = [p for p in out.rglob("*") if p.name.endswith(".tmp") or p.name.startswith(".flexbench-write-test")]
    assert leftovers == []


def test_a_new_run_in_an_old_directory_records_only_its_own_episodes(tmp_path):
    from rerun.chunk import RrdReader

    p = suite_file(tmp_path, seeds=1, controllers=("rigid", "slow"), scenarios='[[scenario]]\nname = "a"\n')
    out = tmp_path / "out"
    run_suite(load_suite(str(p)), out, jobs=1, record=False, report=False)
    run_suite(load_suite(str(p), controllers=["rigid"]), out, jobs=1, record=True, report=False)
    assert [r["controller"] for r in csv_rows(out)] == ["rigid"]
    entities = {c.entity_path for c in RrdReader(out / "tiny.rrd").stream().to_chunks()}
    assert any("/rigid/" in e for e in entities)
    assert not any("/slow/" in e for e in entities), sorted(e for e in entities if "/slow/" in e)[:3]
