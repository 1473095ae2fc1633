"""Reports, comparisons and scenario recordings: from results files alone, with fixed criteria."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rerun.chunk import RrdReader

from flexbench.cli import main
from flexbench.compare import compare_rows
from flexbench.report import CRITERIA, aggregate, paper_claims, paper_sweep_table, robustness_figures
from flexbench.runner import run_suite, write_scenario_recording
from flexbench.scenario import load_suite

METRICS = ("rms_error", "max_error", "max_error_after_motion", "residual_oscillation", "rms_torque", "peak_torque",
           "rms_deflection", "compute_us_mean", "compute_us_p99", "realtime_margin")


def row(scenario, controller, seed_index=0, status="ok", **metrics):
    r = {"scenario": scenario, "controller": controller, "seed": 100 + seed_index, "seed_index": seed_index,
         "status": status, "message": "" if status == "ok" else "diverged at t = 1 s"}
    r.update({m: float("nan") if status != "ok" else 0.01 for m in METRICS})
    r.update(metrics)
    return r


def test_aggregate_mean_std_and_confidence_interval():
    rows = [row("s", "c", k, rms_error=v) for k, v in enumerate([1.0, 2.0, 3.0, 4.0])]
    rows.append(row("s", "c", 4, status="diverged"))
    a = aggregate(rows)[0]
    assert a["n"] == 5 and a["n_ok"] == 4 and a["frac_diverged"] == pytest.approx(0.2)
    assert a["rms_error_mean"] == pytest.approx(2.5)
    assert a["rms_error_std"] == pytest.approx(np.std([1, 2, 3, 4], ddof=1))
    # Student t with 3 degrees of freedom: 3.182
    assert a["rms_error_ci95"] == pytest.approx(3.1824 * a["rms_error_std"] / 2, rel=1e-3)


META = {"scenarios": [{"name": "nominal", "reference": {"d": 1.0}}, {"name": "mismatch", "reference": {"d": 1.0}}]}


def test_paper_claims_follow_the_criteria():
    d = 1.0
    rows = [row("nominal", "slow", max_error=0.76), row("nominal", "composite", max_error=0.003),
            row("nominal", "stochastic", max_error=0.005), row("mismatch", "composite", rms_error=0.002),
            row("mismatch", "stochastic", rms_error=0.013)]
    claims = paper_claims(rows, [], META, {"eigenvalues": {"mismatch": {"stochastic": ["+0.41 ± 14j"]}}})
    assert [c.verdict for c in claims] == ["reproduced", "partly reproduced", "not reproduced"]
    assert "+0.41 ± 14j" in claims[2].evidence          # the mechanism is quoted
    # at the threshold of "fails to follow" the claim flips
    rows[0]["max_error"] = CRITERIA["fails_to_follow"] * d * 0.99
    assert paper_claims(rows, [], META)[0].verdict == "not reproduced"
    rows[0].update(status="diverged", max_error=float("nan"))
    assert paper_claims(rows, [], META)[0].verdict == "reproduced"
    rows[4]["rms_error"] = 0.001
    assert paper_claims(rows, [], META)[2].verdict == "reproduced"


def test_paper_sweep_table_counts_seeds():
    rows = []
    for eps in (0.01, 0.02):
        for k in range(2):
            for ratio in (1.0, 0.75):
                for c, rms, mx in (("slow", 0.3, 0.8), ("composite", 0.002, 0.005), ("stochastic", 0.003, 0.006)):
                    bad = eps == 0.02 and c == "stochastic"
                    r = row(f"eps[eps={eps},eps_ratio={ratio}]", c, k, rms_error=0.05 if bad else rms,
                            max_error=0.08 if bad else mx)
                    r.update(axis_plant_eps=eps, axis_eps_ratio=ratio)
                    rows.append(r)
    table = paper_sweep_table(rows, {"scenarios": [{"reference": {"d": 1.0}}]})
    lines = table.splitlines()
    assert lines[2] == "| 0.01 | 2/2 | 2/2 | 0/2 |"
    assert lines[3] == "| 0.02 | 2/2 | 0/2 | 0/2 |"


def test_robustness_figures_one_and_two_axes(tmp_path):
    rows = []
    for ratio in (0.5, 1.0, 2.0):
        for noise in (1e-4, 1e-3):
            for c in ("a", "b"):
                for k in range(3):
                    r = row(f"x[eps_ratio={ratio},noise_std={noise}]", c, k, rms_error=ratio * noise * (k + 1))
                    r.update(axis_eps_ratio=ratio, axis_measurement_noise_std=noise)
                    rows.append(r)
    paths = robustness_figures(rows, tmp_path)
    names = sorted(p.name for p in paths)
    assert names == ["heatmap_x.png", "robustness_x_eps_ratio.png", "robustness_x_measurement_noise_std.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_compare_flags_only_differences_beyond_the_intervals():
    a = [row("s", "c", k, rms_error=1.0 + 0.01 * k) for k in range(5)]
    b = [row("s", "c", k, rms_error=2.0 + 0.01 * k) for k in range(5)]
    same = [row("s", "c", k, rms_error=1.0 + 0.01 * ((k + 1) % 5)) for k in range(5)]
    entry = next(e for e in compare_rows(a, b) if e["metric"] == "rms_error")
    assert entry["significant"] and entry["diff"] == pytest.approx(1.0) and entry["rel"] == pytest.approx(0.98, 0.01)
    assert not next(e for e in compare_rows(a, same) if e["metric"] == "rms_error")["significant"]
    # one seed: no interval, nothing flagged
    assert not any(e["significant"] for e in compare_rows(a[:1], b[:1]))


SUITE = """
name = "tiny"
seeds = 3
controllers = ["rigid", "pd-gravity"]
[defaults]
duration = 0.4
measurement = { channels = ["theta", "phi"], noise_std = 1e-4 }
reference = { t_m = 0.3 }
[[scenario]]
name = "a"
[[scenario]]
name = "b"
plant = { eps = 0.02 }
"""


@pytest.fixture(scope="module")
def run_dirs(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    (d / "tiny.toml").write_text(SUITE)
    suite = load_suite(str(d / "tiny.toml"))
    run_suite(suite, d / "one", jobs=1, executor="serial")
    run_suite(load_suite(str(d / "tiny.toml"), seed=7), d / "two", jobs=1, executor="serial")
    return d


def test_compare_cli(run_dirs, capsys):
    assert main(["compare", str(run_dirs / "one"), str(run_dirs / "two")]) == 0
    out = capsys.readouterr().out
    assert "rms_error" in out and "beyond the confidence intervals" in out
    assert main(["compare", str(run_dirs / "one"), str(run_dirs)]) == 2     # not a run directory


def test_view_one_scenario_writes_a_recording_of_it(run_dirs, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path = write_scenario_recording(run_dirs / "one", "b")
    assert path.name == "tiny.b.rrd"
    reader = RrdReader(str(path))
    entities = {c.entity_path for c in reader.stream().to_chunks()}
    assert any(e.startswith("/b/rigid/") for e in entities)
    assert not any(e.startswith("/a/") for e in entities)
    assert main(["view", str(run_dirs / "one"), "--scenario", "a"]) == 0
    assert "no display" in capsys.readouterr().out
    assert main(["view", str(run_dirs / "one"), "--scenario", "nope"]) == 2
    assert "nope" in capsys.readouterr().err


def test_report_regenerates_without_rerunning(run_dirs):
    d = run_dirs / "one"
    before = json.loads((d / "results.json").read_text())
    (d / "report.md").unlink()
    assert main(["report", str(d)]) == 0
    text = (d / "report.md").read_text()
    assert "## Scenario `a`" in text and "rigid" in text
    assert json.loads((d / "results.json").read_text()) == before     # results untouched


def test_bad_identification_file_is_a_load_error(tmp_path, capsys):
    (tmp_path / "identify.json").write_text(json.dumps({"omega_n": [-1.0], "zeta": [0.1], "q": [1.0], "b": [2.0]}))
    (tmp_path / "s.toml").write_text('name = "bad"\ncontrollers = ["stochastic"]\n[params.stochastic]\n'
                                     'shaping = "identify.json"\n[[scenario]]\nname = "a"\n')
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "identify.json" in err and "omega_n" in err
    assert not (tmp_path / "out").exists()
    (tmp_path / "identify.json").write_text('{"omega_n": [10.0], "zeta": [0.1], "q": [1.0]}')
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "out")]) == 2
    assert "missing key 'b'" in capsys.readouterr().err
