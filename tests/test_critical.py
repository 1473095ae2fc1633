"""The critical level by bisection between the grid points (flexbench.critical): on synthetic pass/fail
functions with a known threshold, and on a small real run through ``flexbench leaderboard --bisect``."""

from __future__ import annotations

import csv
import json
import math
import shutil

import pytest

from flexbench.cli import main
from flexbench.critical import BISECTION_STEPS, bisect_bracket, level_at

from test_leaderboard import finished_run  # noqa: F401  (the module's small real run)


@pytest.mark.parametrize("low, high, threshold", [(0.8, 0.67, 0.7), (1.25, 2.0, 1.9), (1e-3, 5e-3, 2.2e-3)])
def test_bisection_brackets_a_known_threshold_geometrically(low, high, threshold):
    # Passing means being on low's side of the threshold; 3 halvings of the log-interval.
    def passes(v):
        return (v >= threshold) if low > high else (v <= threshold)

    f, tried = bisect_bracket(low, high, BISECTION_STEPS, passes)
    assert len(tried) == BISECTION_STEPS and f in {k / 8 for k in range(8)}
    below, above = level_at(low, high, f), level_at(low, high, f + 1 / 2**BISECTION_STEPS)
    assert passes(below) and not passes(above)              # the threshold lies in the last 1/8 step
    # The found fraction is the threshold's own, rounded down to an eighth (geometric in the values).
    exact = math.log(threshold / low) / math.log(high / low)
    assert f == math.floor(exact * 8) / 8
    # Deterministic: the same levels again.
    assert bisect_bracket(low, high, BISECTION_STEPS, passes) == (f, tried)


def test_bisection_on_an_integer_axis_runs_each_integer_once():
    # A delay that passes up to 6 periods, between grid points 4 (passed) and 8 (failed).
    calls = []

    def passes(v):
        calls.append(v)
        return v <= 6

    f, tried = bisect_bracket(4, 8, BISECTION_STEPS, passes)
    assert tried == [(6, True), (7, False)]                 # the third level rounds onto 6: known, not run again
    assert calls == [6, 7] and level_at(4, 8, f) == 6
    assert all(isinstance(level_at(4, 8, k / 8), int) for k in range(9))


def test_a_threshold_at_the_failed_end_and_at_the_passed_end():
    assert bisect_bracket(1.0, 2.0, 3, lambda v: True)[0] == 7 / 8       # passes up to just below the failed point
    assert bisect_bracket(1.0, 2.0, 3, lambda v: False)[0] == 0.0        # fails right after the passed point


def test_leaderboard_bisect_refines_the_critical_level(finished_run, tmp_path, capsys):  # noqa: F811
    out = tmp_path / "run"
    shutil.copytree(finished_run, out)
    assert main(["leaderboard", str(out)]) == 0
    grid = {r["controller"]: float(r["critical_level"]) for r in csv.DictReader(open(out / "leaderboard.csv"))}
    assert main(["leaderboard", str(out), "--bisect", "2", "--jobs", "1", "--executor", "serial"]) == 0
    data = json.loads((out / "critical.json").read_text())
    assert data["steps"] == 2 and data["suite_hash"] == json.loads((out / "results.json").read_text())["suite_hash"]
    rows = {r["controller"]: r for r in csv.DictReader(open(out / "leaderboard.csv"))}
    brackets = {b["controller"]: b for b in data["brackets"]}
    # The suite's sweeps: eps_ratio [0.5] | [2.0] (one point a side: never a bracket) and noise [1e-4, 3e-2].
    assert all(b["sweep"] == "noise" and b["low"] == 1e-4 and b["high"] == 3e-2 for b in data["brackets"])
    assert brackets, "the tiny board has a controller passing noise 1e-4 and failing 3e-2"
    for c, b in brackets.items():
        assert 1 <= len(b["tried"]) <= 2 and b["tried"][0]["level"] == pytest.approx(math.sqrt(1e-4 * 3e-2))
        assert b["tried"][0]["scenario"].startswith("noise[noise_std=")
        assert all(t["episodes"] == 2 for t in b["tried"])            # the board's seeds
        # Only this sweep moves: its side's level goes from 1/2 to (1 + f)/2; the run has 2 sweeps.
        assert float(rows[c]["critical_level"]) == pytest.approx(grid[c] + b["fraction"] / 2 / 2)
    assert "bisected between the grid points, 2 steps" in (out / "leaderboard.md").read_text()
    manifest = json.loads((out / ".flexbench-run.json").read_text())
    assert "critical.json" in manifest["files"]
    # Without a bisection of this run (another suite hash), the grid again.
    data["suite_hash"] = "other"
    (out / "critical.json").write_text(json.dumps(data))
    assert main(["leaderboard", str(out)]) == 0
    again = {r["controller"]: float(r["critical_level"]) for r in csv.DictReader(open(out / "leaderboard.csv"))}
    assert again == grid
    (out / "critical.json").write_text("{")
    capsys.readouterr()
    assert main(["leaderboard", str(out)]) == 2
    assert "not a bisection of the critical level" in capsys.readouterr().err


def test_a_level_that_cannot_be_identified_counts_as_failed(monkeypatch):
    import flexbench.runner as runner
    from flexbench.critical import _evaluate
    from flexbench.errors import IdentificationError
    from flexbench.scenario import ControllerSpec, Scenario, Suite

    def fake(suite, **kw):
        if any(s.name == "bad" for s in suite.scenarios):
            raise IdentificationError("scenario 'bad': no elastic peak")
        return [{"scenario": s.name, "status": "ok", "seed_index": k} for s in suite.scenarios for k in range(suite.seeds)]

    monkeypatch.setattr(runner, "evaluate_suite", fake)
    suite = Suite("s", "", "", (Scenario(name="good"), Scenario(name="bad")), (ControllerSpec("rigid"),), seeds=2)
    rows = _evaluate(suite, 1, "serial")
    assert [(r["scenario"], r["status"]) for r in rows] == [("good", "ok")] * 2 + [("bad", "unidentified")] * 2
