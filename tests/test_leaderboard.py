"""The leaderboard: the success criterion, the scores against hand computation, and
``flexbench leaderboard`` on a small real run (files, CSV = markdown, colours, bad input, manifest)."""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from flexbench.cli import main
from flexbench.errors import ResultsError
from flexbench.metrics import METRICS, episode_metrics, torque_smoothness
from flexbench.rundir import MANIFEST
from flexbench.scores import (PERFORMANCE, SUCCESS, Scale, episode_performance, family_scores, performance_terms,
                              scenario_scale, standings, success)
from flexbench.style import controller_color, hex_color, text_color

SCALE = Scale(displacement=1.0, torque_limit=50.0)


def row(scenario="nominal", controller="a", family="nominal", status="ok", seed_index=0, **metrics):
    """A results row that succeeds comfortably unless told otherwise."""
    r = {"scenario": scenario, "controller": controller, "family": family, "status": status, "seed": seed_index,
         "seed_index": seed_index, "rms_error": 0.001, "max_error_after_motion": 0.002,
         "residual_oscillation": 0.001, "peak_torque": 10.0, "rms_torque": 3.0, "torque_smoothness": 0.1,
         "peak_torque_cmd": 10.0, "torque_cmd_ratio": 0.2, "torque_excess": 0.5, "rms_torque_needed": 3.0,
         "torque_rate": 1.0, "torque_rate_needed": 10.0, "n_joints": 1}
    r.update(metrics)
    return r


# --------------------------------------------------------------------------------------------------
# The torque-smoothness metric
# --------------------------------------------------------------------------------------------------


def test_torque_smoothness_closed_forms():
    t = np.arange(1000) * 1e-3
    ramp = np.stack([3.0 + 0.5 * t, -2.0 + 4.0 * t], axis=1)
    assert torque_smoothness(ramp) == pytest.approx(0.0, abs=1e-12)      # constant change: no jitter
    # +-b alternating: every change is +-2b, so the std of the changes is 2b; norm over two joints
    alt = np.stack([0.25 * (-1.0) ** np.arange(1001), 1.0 * (-1.0) ** np.arange(1001)], axis=1)
    assert torque_smoothness(alt) == pytest.approx(math.hypot(0.5, 2.0), rel=1e-12)
    # white noise of std s: the changes have std s sqrt(2)
    rng = np.random.default_rng(0)
    assert torque_smoothness(rng.normal(0.0, 0.3, (200_000, 1))) == pytest.approx(0.3 * math.sqrt(2), rel=0.01)
    assert math.isnan(torque_smoothness(np.zeros((2, 1))))


def test_torque_smoothness_is_an_episode_metric():
    t = np.arange(100) * 1e-3
    z = np.zeros((100, 1))
    tau = (0.1 * (-1.0) ** np.arange(100))[:, None]
    out = episode_metrics(t, z, z, tau, z, np.full(100, 1000), 1e-3, 0.05, True)
    assert "torque_smoothness" in out and METRICS["torque_smoothness"] == "N m"
    # 99 changes of +-0.2, 50 of one sign: mean 0.2/99, std 0.2 sqrt(1 - 1/99^2)
    assert out["torque_smoothness"] == pytest.approx(0.2 * math.sqrt(1 - 1 / 99**2), rel=1e-12)
    assert math.isnan(episode_metrics(t, z, z, tau, z, np.full(100, 1000), 1e-3, 0.05, False)["torque_smoothness"])


# --------------------------------------------------------------------------------------------------
# The success criterion, at its thresholds
# --------------------------------------------------------------------------------------------------


def test_success_thresholds_are_the_declared_ones():
    assert SUCCESS == {"max_error_after_motion": (0.05, "|d|"), "residual_oscillation": (0.01, "|d|"),
                       "torque_cmd_ratio": (0.95, "1")}
    assert success(row(), SCALE)


@pytest.mark.parametrize("column, at", [("max_error_after_motion", 0.05), ("residual_oscillation", 0.01),
                                        ("torque_cmd_ratio", 0.95)])
def test_success_edge_at_each_threshold(column, at):
    assert success(row(**{column: at}), SCALE)                        # met exactly: passes
    assert not success(row(**{column: math.nextafter(at, math.inf)}), SCALE)
    assert not success(row(**{column: float("nan")}), SCALE)          # cannot be verified: fails
    r = row()
    del r[column]
    if column == "torque_cmd_ratio":
        del r["peak_torque_cmd"]                   # nor the older column it falls back on
    assert not success(r, SCALE)


def test_success_thresholds_scale_with_displacement_and_limit():
    big = Scale(displacement=2.0, torque_limit=100.0)
    r = row(max_error_after_motion=0.1, residual_oscillation=0.02)
    # saturation is judged on the command: an applied torque at the limit (injected noise) passes
    assert success(row(peak_torque=50.0, peak_torque_cmd=12.0, torque_cmd_ratio=0.24), SCALE)
    assert success(r, big) and not success(r, SCALE)


def test_rows_of_runs_before_the_per_joint_ratio_are_judged_as_then():
    """A row without ``torque_cmd_ratio`` (a run before it): its peak command against the largest
    limit, the criterion of then (FALLBACKS)."""
    old = row()
    del old["torque_cmd_ratio"]
    assert success({**old, "peak_torque_cmd": 47.5}, SCALE)
    assert not success({**old, "peak_torque_cmd": math.nextafter(47.5, math.inf)}, SCALE)
    assert not success({**old, "peak_torque_cmd": float("nan")}, SCALE)


@pytest.mark.parametrize("status", ["diverged", "error", "timeout"])
def test_an_episode_that_did_not_finish_fails(status):
    assert not success(row(status=status), SCALE)


# --------------------------------------------------------------------------------------------------
# Family scores, robustness, performance
# --------------------------------------------------------------------------------------------------


def _rows_two_families():
    """Controller a: family m has 2 scenarios x 2 seeds with one failing seed (3/4), family n 1 x 2
    (2/2). Controller b: m 4/4, n 0/2 (diverged)."""
    rows = [row(controller=c, seed_index=k) for c in "ab" for k in range(2)]
    for c in "ab":
        for s in ("m1", "m2"):
            for k in range(2):
                bad = c == "a" and s == "m2" and k == 1
                rows.append(row(s, c, "m", seed_index=k, max_error_after_motion=0.2 if bad else 0.002))
        for k in range(2):
            rows.append(row("n1", c, "n", status="diverged" if c == "b" else "ok", seed_index=k))
    return rows


def test_family_scores_and_equal_weight_robustness():
    rows = _rows_two_families()
    scales = {r["scenario"]: SCALE for r in rows}
    assert family_scores(rows, scales) == {"a": {"m": (3, 4), "n": (2, 2)}, "b": {"m": (4, 4), "n": (0, 2)}}
    table = standings(rows, scales, ["a", "b"])
    by = {s.controller: s for s in table}
    # equal weights: (3/4 + 1)/2, not the pooled 5/6
    assert by["a"].robustness == pytest.approx(0.875)
    assert by["b"].robustness == pytest.approx(0.5)
    assert [s.controller for s in table] == ["a", "b"] and [s.rank for s in table] == [1, 2]
    assert by["a"].family_rate("m") == 0.75 and by["a"].nominal_success == (2, 2)


def test_performance_tanh_normalisation_at_known_values():
    assert [(c.name, c.column, c.weight, c.norm, c.per) for c in PERFORMANCE] == [
        ("tracking", "rms_error", 1.0, 0.005, "|d|"), ("torque_cost", "torque_excess", 1.0, 1.0, "rms_torque_needed"),
        ("torque_smoothness", "torque_rate", 1.0, 1.0, "torque_rate_needed")]
    # pi c / norm = atanh(0.5), atanh(0.25), 0 -> terms 0.5, 0.25, 0 -> 1 - 0.75/3
    r = row(rms_error=0.005 * math.atanh(0.5) / math.pi, torque_excess=3.0 * math.atanh(0.25) / math.pi,
            torque_rate=0.0)
    terms = performance_terms(r, SCALE)
    assert terms == pytest.approx({"tracking": 0.5, "torque_cost": 0.25, "torque_smoothness": 0.0}, abs=1e-12)
    assert episode_performance(r, SCALE) == pytest.approx(0.75, abs=1e-12)
    # each criterion at its norm: tanh(pi) each (the torque norms are the episode's own needs)
    at_norm = row(rms_error=0.005, torque_excess=3.0, torque_rate=10.0)
    assert episode_performance(at_norm, SCALE) == pytest.approx(1 - math.tanh(math.pi), abs=1e-12)
    # the norms are relative: the same row on an arm twice the size, with twice the needs, scores the same
    assert episode_performance(row(rms_error=0.002, torque_excess=1.0, rms_torque_needed=6.0, torque_rate=2.0,
                                   torque_rate_needed=20.0), Scale(2.0, 100.0)) == pytest.approx(
        episode_performance(row(rms_error=0.001, torque_excess=0.5, torque_rate=1.0), SCALE), abs=1e-15)
    # a missing need (an older row, a failed episode) gives a NaN term and a score of 0
    assert math.isnan(performance_terms(row(rms_torque_needed=float("nan")), SCALE)["torque_cost"])
    assert episode_performance(row(rms_torque_needed=float("nan")), SCALE) == 0.0
    # a failed nominal episode scores 0, however small its errors
    assert episode_performance(row(status="diverged"), SCALE) == 0.0
    assert episode_performance(row(residual_oscillation=0.5), SCALE) == 0.0


def test_performance_is_the_mean_over_nominal_seeds_and_breaks_ties():
    rows = _rows_two_families()
    # b as robust as a, but one failed nominal seed: a ranks first by performance
    for r in rows:
        if r["controller"] == "b" and r["family"] == "n":
            r["status"] = "ok"
        if r["controller"] == "b" and r["family"] == "m" and r["scenario"] == "m1" and r["seed_index"] == 0:
            r["peak_torque_cmd"], r["torque_cmd_ratio"] = 50.0, 1.0
        if r["controller"] == "b" and r["family"] == "nominal" and r["seed_index"] == 1:
            r["status"] = "error"
    scales = {r["scenario"]: SCALE for r in rows}
    table = standings(rows, scales, ["b", "a"])
    by = {s.controller: s for s in table}
    assert by["a"].robustness == by["b"].robustness == pytest.approx(0.875)
    one = episode_performance(row(), SCALE)
    assert by["a"].performance == pytest.approx(one) and by["b"].performance == pytest.approx(one / 2)
    assert [s.controller for s in table] == ["a", "b"]
    # exact ties: the suite's order
    same = [dict(r, controller="c") for r in rows if r["controller"] == "a"] + [r for r in rows if r["controller"] == "a"]
    assert [s.controller for s in standings(same, scales, ["c", "a"])] == ["c", "a"]


@pytest.mark.parametrize("change, message", [
    (lambda rows: [{k: v for k, v in r.items() if k != "family"} for r in rows], "no 'family' column"),
    (lambda rows: [dict(r, family="m") if r["family"] == "nominal" else r for r in rows], "no nominal scenario"),
    (lambda rows: rows + [dict(r, scenario="nominal2") for r in rows if r["family"] == "nominal"],
     "2 scenarios of family \"nominal\""),
    (lambda rows: [dict(r, family="") if r["scenario"] == "n1" else r for r in rows], "scenario 'n1' has no family"),
    (lambda rows: [r for r in rows if r["family"] == "nominal"], "no perturbation family"),
])
def test_standings_refuse_rows_of_another_shape(change, message):
    rows = change(_rows_two_families())
    scales = {r["scenario"]: SCALE for r in rows}
    with pytest.raises(ResultsError, match=re.escape(message)):
        standings(rows, scales)


def test_scenario_scale_from_the_stored_scenario():
    scen = {"name": "s", "model": "single_link", "plant": {"torque_limit": None},
            "reference": {"kind": "quintic", "theta0": 0.2, "d": -0.8, "t_m": 1.0, "t_start": 0.0}}
    s = scenario_scale(scen, 1)
    assert s.displacement == pytest.approx(0.8) and s.torque_limit == 50.0      # the model's limit
    two = {"name": "t", "model": "two_link", "plant": {},
           "reference": {"kind": "septic", "theta0": [0.0, 0.0], "d": [0.3, 0.4], "t_m": 1.0, "t_start": 0.5}}
    s2 = scenario_scale(two, 2, None)
    assert s2.displacement == pytest.approx(0.5) and s2.torque_limit == 100.0   # norm of d; largest limit
    assert scenario_scale(two, 2, 20.0).torque_limit == 20.0
    with pytest.raises(ResultsError, match="never comes to rest"):
        scenario_scale({"name": "w", "model": "single_link", "plant": {},
                        "reference": {"kind": "sine", "amplitude": 0.1, "frequency": 1.0}}, 1)
    with pytest.raises(ResultsError, match="does not move"):
        scenario_scale(dict(scen, reference={"kind": "quintic", "d": 0.0, "t_m": 1.0}), 1)


# --------------------------------------------------------------------------------------------------
# flexbench leaderboard on a small real run
# --------------------------------------------------------------------------------------------------

SUITE = """
name = "lb-tiny"
seed = 3
seeds = 2
controllers = ["pd-gravity", "inverse-dynamics-pd"]

[defaults]
model = "single_link"
duration = 1.6
control_period = 0.002
plant = { eps = 0.01 }
measurement = { channels = ["theta", "phi"], noise_std = 1e-4 }
reference = { kind = "quintic", theta0 = 0.0, d = 0.5, t_m = 1.0 }

[[scenario]]
name = "nominal"
family = "nominal"

[[scenario]]
name = "eps"
family = "model"
sweep = { eps_ratio = [0.5, 2.0] }

[[scenario]]
name = "noise"
family = "noise"
sweep = { "measurement.noise_std" = [1e-4, 3e-2] }
"""


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("leaderboard")
    (d / "lb.toml").write_text(SUITE)
    code = main(["run", str(d / "lb.toml"), "--out", str(d / "run"), "--jobs", "1", "--executor", "serial",
                 "--no-recording", "--no-report"])
    assert code in (0, 3)
    return d / "run"


@pytest.fixture
def run_copy(finished_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(finished_run, out)
    return out


def _md_table(text: str) -> list[list[str]]:
    block = text.split("## Standings", 1)[1].split("\n\n")[1]
    lines = [ln for ln in block.splitlines() if ln.startswith("|")]
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in lines[2:]]


def test_leaderboard_writes_the_files_and_records_them(run_copy, capsys):
    assert main(["leaderboard", str(run_copy)]) == 0
    out = capsys.readouterr().out
    assert "leaderboard.md" in out
    files = ["leaderboard.md", "leaderboard.csv"] + [f"figures/{n}.{e}" for n in ("leaderboard_scores",
                                                                                  "leaderboard_families")
                                                     for e in ("png", "svg", "pdf")]
    for f in files:
        assert (run_copy / f).is_file(), f
    manifest = json.loads((run_copy / MANIFEST).read_text())["files"]
    assert set(files) <= set(manifest)
    md = (run_copy / "leaderboard.md").read_text()
    for stem in ("leaderboard_scores", "leaderboard_families"):
        assert f"(figures/{stem}.png)" in md
        caption = next(ln for ln in md.splitlines() if ln.startswith("*") and f"figures/{stem}.svg" in ln)
        assert len(caption) > 80
    # a second time: the same bytes (nothing depends on the clock)
    before = {f: (run_copy / f).read_bytes() for f in files}
    assert main(["leaderboard", str(run_copy)]) == 0
    assert all((run_copy / f).read_bytes() == b for f, b in before.items())


def test_csv_agrees_with_markdown_and_with_the_scores(run_copy):
    assert main(["leaderboard", str(run_copy)]) == 0
    with open(run_copy / "leaderboard.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert list(table[0]) == ["rank", "controller", "robustness_score", "performance_score", "robustness_ci_low",
                              "robustness_ci_high", "performance_ci_low", "performance_ci_high", "rank_group",
                              "critical_level", "fail_status", "fail_band", "fail_ringing", "fail_saturation",
                              "family_model", "family_noise", "nominal_success", "nominal_rms_error",
                              "nominal_max_error_after_motion", "nominal_residual_oscillation",
                              "nominal_peak_torque_cmd", "nominal_rms_torque", "nominal_torque_excess",
                              "nominal_torque_rate", "term_tracking", "term_torque_cost", "term_torque_smoothness"]
    text = (run_copy / "leaderboard.md").read_text()
    md = _md_table(text)
    # every line of the table has as many cells as the header (a | in a metric's name is escaped)
    block = [ln for ln in text.split("## Standings", 1)[1].split("\n\n")[1].splitlines() if ln.startswith("|")]
    assert len({len(re.split(r"(?<!\\)\|", ln)) for ln in block}) == 1, block[0]
    assert "peak cmd \\|τ_i\\| (N m)" in block[0]
    assert [r["controller"] for r in table] == [m[2] for m in md]
    assert {r["controller"] for r in table} == {"pd-gravity", "inverse-dynamics-pd"}
    for r, m in zip(table, md):
        assert m[0] == r["rank"] and m[1] == r["rank_group"]
        for k, lo, hi, col in ((3, "robustness_ci_low", "robustness_ci_high", "robustness_score"),
                               (4, "performance_ci_low", "performance_ci_high", "performance_score")):
            assert m[k] == f"{float(r[col]):.3f} [{float(r[lo]):.3f}, {float(r[hi]):.3f}]"
            assert float(r[lo]) <= float(r[col]) <= float(r[hi])
        for k, col in enumerate(["critical_level", "family_model", "family_noise", "nominal_success"], start=5):
            assert m[k] == f"{float(r[col]):.3f}"
        nominal_cols = [c for c in table[0] if c.startswith("nominal_") and c != "nominal_success"]
        for k, col in enumerate(nominal_cols, start=9):
            v = float(r[col])
            assert m[k] == (f"{v:.3g}" if math.isfinite(v) else "—")
    # the scores from the rows by hand: success rates per family, equal-weight mean
    data = json.loads((run_copy / "results.json").read_text())
    scales = {s["name"]: scenario_scale(s, 1) for s in data["scenarios"]}
    for r in table:
        mine = [x for x in data["rows"] if x["controller"] == r["controller"]]
        rates = []
        for fam in ("model", "noise"):
            rs = [x for x in mine if x["family"] == fam]
            rate = sum(success(x, scales[x["scenario"]]) for x in rs) / len(rs)
            assert float(r[f"family_{fam}"]) == pytest.approx(rate)
            rates.append(rate)
        assert float(r["robustness_score"]) == pytest.approx(np.mean(rates))
        nom = [x for x in mine if x["family"] == "nominal"]
        assert float(r["performance_score"]) == pytest.approx(np.mean([episode_performance(
            {k: (float("nan") if v is None else v) for k, v in x.items()}, scales["nominal"]) for x in nom]))
    ranked = sorted(table, key=lambda r: (-float(r["robustness_score"]), -float(r["performance_score"])))
    assert [r["controller"] for r in ranked] == [r["controller"] for r in table]


def _fill_of_group(svg: str, gid: str) -> str:
    m = re.search(rf'<g id="{re.escape(gid)}">\s*<path[^>]*style="fill: (#[0-9a-f]{{6}})', svg)
    assert m, gid
    return m.group(1)


def test_charts_use_the_controller_colours(run_copy):
    assert main(["leaderboard", str(run_copy)]) == 0
    bars = (run_copy / "figures" / "leaderboard_scores.svg").read_text()
    heat = (run_copy / "figures" / "leaderboard_families.svg").read_text()
    for c in ("pd-gravity", "inverse-dynamics-pd"):
        assert _fill_of_group(bars, f"controller:{c}:robustness") == hex_color(controller_color(c))
        assert _fill_of_group(heat, f"controller:{c}") == hex_color(controller_color(c))
    # and the artists themselves
    from flexbench.report.leaderboard import leaderboard_of
    from flexbench.report.leaderboard_figures import families_figure, scores_figure

    _, table, families, _, _ = leaderboard_of(run_copy)
    drawn = scores_figure(table, families)
    patches = {p.get_gid(): p for p in drawn.figure.axes[0].patches if p.get_gid()}
    for s in table:
        c = controller_color(s.controller)
        assert patches[f"controller:{s.controller}:robustness"].get_facecolor()[:3] == pytest.approx(c)
        assert patches[f"controller:{s.controller}:performance"].get_edgecolor()[:3] == pytest.approx(c)
        assert patches[f"controller:{s.controller}:robustness"].get_width() == pytest.approx(s.robustness)
    heat_fig = families_figure(table, families)
    labels = heat_fig.figure.axes[0].get_xticklabels()
    assert [lb.get_color() for lb in labels] == [text_color(controller_color(s.controller)) for s in table]
    import matplotlib.pyplot as plt

    plt.close(drawn.figure)
    plt.close(heat_fig.figure)


def _edit_rows(out: Path, edit) -> None:
    p = out / "results.json"
    data = json.loads(p.read_text())
    edit(data)
    p.write_text(json.dumps(data))


@pytest.mark.parametrize("case, edit, words", [
    ("no-family", lambda d: [r.pop("family") for r in d["rows"]], ["no 'family' column"]),
    ("no-nominal", lambda d: [r.update(family="model") for r in d["rows"] if r["family"] == "nominal"],
     ["no nominal scenario"]),
    ("other-shape", lambda d: d.update(rows=[1, 2]), ["results.json", "row 1"]),
    ("unfinished", lambda d: d.update(rows=d["rows"][:-3]), ["not finished", "--resume"]),
    ("old-flexbench", lambda d: [r.pop("torque_rate") for r in d["rows"]], ["'torque_rate'", "older"]),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(run_copy, capsys, case, edit, words):
    _edit_rows(run_copy, edit)
    assert main(["leaderboard", str(run_copy)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    for w in words:
        assert w in err, err
    assert not (run_copy / "leaderboard.md").exists() and not (run_copy / "leaderboard.csv").exists()


def test_not_a_run_directory(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    assert main(["leaderboard", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "not a flexbench run directory" in err
    assert main(["leaderboard", str(tmp_path / "missing")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_the_leaderboard_suite_file():
    """flexbench/suites/leaderboard.toml: every built-in controller, a nominal scenario, the seven families with
    sweeps of >= 7 points, >= 5 seeds (read as TOML: its perturbation keys are the plant's contract)."""
    import tomllib

    from flexbench.controllers import registry

    path = Path(__file__).resolve().parent.parent / "flexbench" / "suites" / "leaderboard.toml"
    data = tomllib.loads(path.read_text())
    # policy runs a given trained policy, remote a given client process: nothing to score without one
    assert sorted(data["controllers"]) == sorted(set(registry()) - {"policy", "remote"})
    assert data["seeds"] >= 5
    scen = data["scenario"]
    assert [s["name"] for s in scen if s["family"] == "nominal"] == ["nominal"]
    fams = {}
    for s in scen:
        if s["family"] == "nominal":
            assert "sweep" not in s
            continue
        (axis, values), = s["sweep"].items()          # one perturbation at a time
        assert len(values) >= 7 and len(set(values)) == len(values), s["name"]
        fams.setdefault(s["family"], set()).add(axis)
    ratios = {f"true_ratio.{k}" for k in ("link_mass", "rotor_inertia", "link_damping", "rotor_damping", "eps",
                                          "gravity")}
    assert fams == {"model": ratios | {"plant.payload"},
                    "noise": {"measurement.noise_std", "measurement.counts_per_rev"},
                    "torque-noise": {"disturbance.torque_noise"},
                    "actuator": {"plant.actuator_lag", "plant.rotor_friction"},
                    "delay": {"delay", "measurement_delay"}, "pushes": {"disturbance.push_torque"},
                    "drive": {"plant.backlash", "plant.breakaway_torque", "plant.cogging_torque",
                              "plant.encoder_eccentricity", "plant.hysteresis_torque", "plant.ripple_amplitude",
                              "plant.rotor_damping_neg", "plant.rotor_friction_neg", "plant.stiffness_cubic",
                              "plant.supply_voltage", "plant.torsion_stiffness"}}
    assert data["defaults"]["model"] == "single_link"
    # the tip payload is unknown to the controllers: they assume none
    assert next(s for s in scen if s["name"] == "payload")["nominal"] == {"payload": 0.0}
    # and the built-in suite loads (every sweep point is a valid scenario)
    from flexbench.suitefile import builtin_suites
    from flexbench.loading import load_suite

    assert "leaderboard" in builtin_suites()
    assert len(load_suite("leaderboard").scenarios) == 1 + sum(len(next(iter(s["sweep"].values())))
                                                               for s in scen if "sweep" in s)


def test_across_arms_is_the_mean_of_the_boards(finished_run, tmp_path, capsys):
    # Two "arms": the run and a copy under another suite name; the mean of equal scores is the score,
    # and its interval (independent bootstrap draws per arm, averaged) holds it.
    a, b = tmp_path / "a", tmp_path / "b"
    shutil.copytree(finished_run, a)
    shutil.copytree(finished_run, b)
    _edit_rows(b, lambda d: d.update(suite="lb-tiny-copy"))
    assert main(["leaderboard", str(a), str(b), "--across", str(tmp_path / "arms")]) == 0
    with open(a / "leaderboard.csv", newline="") as f:
        one = {r["controller"]: r for r in csv.DictReader(f)}
    with open(tmp_path / "arms" / "leaderboard.csv", newline="") as f:
        both = list(csv.DictReader(f))
    assert [r["controller"] for r in both] == sorted(one, key=lambda c: int(one[c]["rank"]))
    for r in both:
        mine = one[r["controller"]]
        for k in ("robustness_score", "performance_score"):
            assert float(r[k]) == pytest.approx(float(mine[k]))
        assert float(r["robustness_ci_low"]) <= float(r["robustness_score"]) <= float(r["robustness_ci_high"])
        assert float(r["robustness_lb-tiny"]) == float(r["robustness_lb-tiny-copy"]) == float(mine["robustness_score"])
    assert "across arms" in (tmp_path / "arms" / "leaderboard.md").read_text()
    # the same suite twice is refused, before anything is written
    assert main(["leaderboard", str(a), str(a), "--across", str(tmp_path / "no")]) == 2
    assert "same suite twice" in capsys.readouterr().err and not (tmp_path / "no").exists()


def test_join_puts_another_controller_on_the_board(finished_run, tmp_path):
    d = finished_run.parent
    mine = tmp_path / "mine"
    assert main(["run", str(d / "lb.toml"), "--controllers", "slow", "--out", str(mine), "--jobs", "1",
                 "--executor", "serial", "--no-recording", "--no-report"]) in (0, 3)
    assert main(["leaderboard", str(mine), "--join", str(finished_run)]) == 0
    with open(mine / "leaderboard.csv", newline="") as f:
        table = {r["controller"]: r for r in csv.DictReader(f)}
    assert set(table) == {"slow", "pd-gravity", "inverse-dynamics-pd"}
    from flexbench.report.leaderboard import leaderboard_of

    for s in leaderboard_of(finished_run)[1]:        # the joined controllers keep their scores
        assert float(table[s.controller]["robustness_score"]) == pytest.approx(s.robustness)
        assert float(table[s.controller]["performance_score"]) == pytest.approx(s.performance)
    md = (mine / "leaderboard.md").read_text()
    assert f"--join {finished_run}" in md
    # the same controller twice, or a run of other scenarios, cannot be joined
    with pytest.raises(ResultsError, match="both runs"):
        leaderboard_of(finished_run, [finished_run])
    other = tmp_path / "other"
    shutil.copytree(mine, other)
    _edit_rows(other, lambda d: d.update(seeds=d["seeds"], seed=d.get("seed", 0) + 1))
    with pytest.raises(ResultsError, match="same scenarios and seeds"):
        leaderboard_of(finished_run, [other])
