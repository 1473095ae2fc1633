"""Robust, equal-budget tuning for the leaderboard: randomised training scenarios (``draws``), a
separate training suite, the failure cost, nested search spaces, tuning from defaults, a user's
controller on a suite with params_files, and where each parameter came from."""

from __future__ import annotations

import json
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from flexbench.cli import main
from flexbench.errors import ScenarioError
from flexbench.runner import evaluate_suite
from flexbench.loading import load_suite
from flexbench.scenario import ControllerSpec
from flexbench.scores import scenario_scale, success
from flexbench.tune import plan_tuning, tune
from flexbench.tune.space import build_space

TRAIN = """
name = "train"
controllers = ["rigid"]
[defaults]
duration = 0.3
measurement = {{ channels = ["theta", "phi"], noise_std = 1e-4 }}
reference = {{ kind = "nonic", t_m = 0.2, d = 0.2 }}
[[scenario]]
name = "rand"
family = "train"
[scenario.draws]
n = {n}
seed = 5
"true_ratio.link_mass" = ["loguniform", 0.5, 2.0]
delay = ["integers", 0, 3]
"measurement.noise_std" = ["uniform", 1e-4, 2e-4]
"""

MAIN = """
name = "main"
seed = 3
controllers = ["slow", "input-shaping"]
params_files = ["tuned.toml"]
[defaults]
duration = 0.3
measurement = {{ channels = ["theta", "phi"], noise_std = 1e-4 }}
reference = {{ kind = "nonic", t_m = 0.2, d = 0.2 }}
[params.slow]
lp = 16.0
[tune]
training_suite = "train.toml"
families = ["train"]
seeds = 1
batch = 2
startup_trials = 2
{tune}
[[scenario]]
name = "nominal"
family = "nominal"
"""


def write(tmp_path: Path, tune: str = "", n: int = 3) -> Path:
    (tmp_path / "train.toml").write_text(TRAIN.format(n=n))
    (tmp_path / "tuned.toml").write_text("[params.slow]\nlv = 9.5\n")
    p = tmp_path / "main.toml"
    p.write_text(MAIN.format(tune=textwrap.dedent(tune)))
    return p


def test_draws_are_seeded_points_from_the_declared_distributions(tmp_path):
    write(tmp_path, n=40)
    suite = load_suite(str(tmp_path / "train.toml"))
    again = load_suite(str(tmp_path / "train.toml"))
    assert [s.name for s in suite.scenarios] == [f"rand[draw={k}]" for k in range(40)]
    assert [s.axes for s in suite.scenarios] == [s.axes for s in again.scenarios]     # the same table, the same points
    axes = [dict(s.axes) for s in suite.scenarios]
    mass = np.array([a["true_ratio.link_mass"] for a in axes])
    delay = [a["delay"] for a in axes]
    assert 0.5 <= mass.min() and mass.max() <= 2.0 and mass.min() < 0.7 and mass.max() > 1.4
    assert set(delay) <= {0, 1, 2, 3} and all(isinstance(d, int) for d in delay)
    assert [s.delay for s in suite.scenarios] == delay
    # applied as a sweep point would be: the plant's link mass is the nominal one times the ratio
    s0 = suite.scenarios[0]
    assert np.allclose(np.atleast_1d(s0.plant.link_mass) / np.atleast_1d(s0.nominal.link_mass),
                       axes[0]["true_ratio.link_mass"])


@pytest.mark.parametrize("draws, words", [
    ('n = 0\n"delay" = ["integers", 0, 3]', "draws.n"),
    ('n = 2\n"delay" = ["normal", 0, 3]', "kind one of uniform, loguniform, integers"),
    ('n = 2\n"true_ratio.link_mass" = ["loguniform", 0.0, 2.0]', "low > 0"),
    ('n = 2\n"no_such_axis" = ["uniform", 0.0, 2.0]', "no_such_axis"),
    ('n = 2', "at least one axis"),
])
def test_bad_draws_are_one_clear_error(tmp_path, draws, words):
    p = tmp_path / "bad.toml"
    p.write_text(TRAIN.split("[scenario.draws]")[0].format(n=1) + "[scenario.draws]\n" + draws + "\n")
    with pytest.raises(ScenarioError, match=words):
        load_suite(str(p))


def test_input_shaping_searches_its_inner_controller():
    space = build_space(ControllerSpec("input-shaping", ()), None, 1, "x")
    names = [d.name for d in space.dimensions]
    assert names == ["omega_scale", "inner_params.kp", "inner_params.kd", "inner_params.velocity_cutoff_hz"]
    params = space.params({"omega_scale": 1.2, "inner_params.kp": 300.0, "inner_params.kd": 20.0,
                           "inner_params.velocity_cutoff_hz": 40.0})
    assert params["inner_params"] == {"kp": 300.0, "kd": 20.0, "velocity_cutoff_hz": 40.0}
    assert space.start() == {"omega_scale": 1.0, "inner_params.kp": 100.0, "inner_params.kd": 40.0,
                             "inner_params.velocity_cutoff_hz": 50.0}          # pd-gravity's defaults
    # one dropped by name; all dropped by fixing the table
    fewer = build_space(ControllerSpec("input-shaping", ()), {"exclude": ["inner_params.kd"]}, 1, "x")
    assert "inner_params.kd" not in [d.name for d in fewer.dimensions]
    fixed = build_space(ControllerSpec("input-shaping", ()), {"inner_params": {"kp": 200.0}}, 1, "x")
    assert [d.name for d in fixed.dimensions] == ["omega_scale"]


def test_robust_plan_trains_on_the_training_suite_from_defaults_with_a_failure_cost(tmp_path):
    p = write(tmp_path, "failure_cost = 0.05\nfrom_defaults = true")
    plan = plan_tuning(str(p), trials=2)
    assert [s.name for s in plan.scenarios] == ["rand[draw=0]", "rand[draw=1]", "rand[draw=2]"]
    # from defaults: the suite's [params] (lp = 16) but not its params_files (lv = 9.5)
    slow = plan.suite.controller("slow").param_dict
    assert slow.get("lp") == 16.0 and "lv" not in slow
    assert load_suite(str(p)).controller("slow").param_dict["lv"] == 9.5      # a run does use the file
    assert plan.objective.failure_cost == 0.05 and plan.objective.to_json()["failure_cost"] == 0.05
    # an episode's cost by hand: the failure cost only where the success criterion fails
    rows = evaluate_suite(plan.batch_suite([ControllerSpec("slow", (("lp", 16.0),))]), executor="serial")
    for r in rows:
        scen = next(s for s in plan.scenarios if s.name == r["scenario"])
        ok = success(r, scenario_scale(scen.to_dict(), 1, 50.0))
        assert plan.objective.episode_cost(r) == pytest.approx(r["rms_error"] + (0.0 if ok else 0.05), rel=1e-14)
    # the penalty of a failed episode still exceeds every finished episode's cost
    assert plan.objective.penalty > plan.objective.n_episodes * (0.05 + 0.2)


def test_a_users_controller_joins_a_suite_with_params_files(tmp_path):
    # params_files covering none of the controllers of --controllers is ignored, not refused
    p = write(tmp_path, "from_defaults = true")
    plan = plan_tuning(str(p), trials=1, controllers=["mpc"])
    assert plan.controllers == ["mpc"]
    assert load_suite(str(p), controllers=["mpc"]).controllers[0].name == "mpc"
    # a --params file naming none of them is still an error
    (tmp_path / "other.toml").write_text("[params.slow]\nlv = 3.0\n")
    with pytest.raises(ScenarioError, match="none of its controllers"):
        load_suite(str(p), controllers=["mpc"], params_files=[tmp_path / "other.toml"])


def test_results_say_where_each_parameter_came_from(tmp_path):
    p = write(tmp_path)
    out = tmp_path / "run"
    code = main(["run", str(p), "--controllers", "slow", "--out", str(out), "--executor", "serial", "--no-recording",
                 "--param", "slow.lp=20"])
    assert code in (0, 3)
    meta = json.loads((out / "results.json").read_text())
    origin = meta["controllers"][0]["params_from"]
    assert origin == {"lp": "--param slow.lp=20", "lv": f"{p}: params_files tuned.toml"}
    report = (out / "report.md").read_text()
    assert "--param slow.lp=20: lp = 20" in report and "params_files tuned.toml: lv = 9.5" in report


def test_tuning_input_shaping_writes_its_inner_gains(tmp_path):
    p = write(tmp_path, "from_defaults = true")
    res = tune(plan_tuning(str(p), trials=2, controllers=["input-shaping"]), tmp_path / "t", executor="serial")
    best = res.best("input-shaping")
    assert set(best.params["inner_params"]) == {"kp", "kd", "velocity_cutoff_hz"}
    assert "inner_params = {" in (tmp_path / "t" / "tuned.toml").read_text()
    assert math.isfinite(best.value)


def test_a_given_alternative_parameter_is_searched_in_place_of_those_it_replaces():
    # stochastic with fast_damping (the Panda's and the two-link suite's): the tuner searches the damping
    # ratio, not q_xi / q_xi_dot, which the parameters refuse beside it (every trial was invalid before)
    from flexbench.controllers import make_controller

    space = build_space(ControllerSpec("stochastic", (("fast_damping", 0.7),)), None, 7, "x")
    names = [d.name for d in space.dimensions]
    assert "fast_damping" in names and "q_xi" not in names and "q_xi_dot" not in names
    for d in space.dimensions:                        # every corner of the space makes valid parameters
        for v in (d.range.low, d.range.high):
            make_controller("stochastic", space.params({**space.start(), d.name: v}))
    assert space.start()["fast_damping"] == 0.7
    plain = build_space(ControllerSpec("stochastic", ()), None, 1, "x")
    assert {"q_xi", "q_xi_dot"} <= {d.name for d in plain.dimensions}
    assert "fast_damping" not in {d.name for d in plain.dimensions}
    # given by the [tune] table instead of the suite: fixed there, or searched in the table's range
    fixed = {d.name for d in build_space(ControllerSpec("stochastic", ()), {"fast_damping": 0.7}, 1, "x").dimensions}
    assert not {"fast_damping", "q_xi", "q_xi_dot"} & fixed
    ranged = build_space(ControllerSpec("stochastic", ()), {"fast_damping": {"low": 0.3, "high": 1.0}}, 1, "x")
    assert [(d.range.low, d.range.high) for d in ranged.dimensions if d.name == "fast_damping"] == [(0.3, 1.0)]
    assert not {"q_xi", "q_xi_dot"} & {d.name for d in ranged.dimensions}
    # a replaced field the table excludes is no error
    build_space(ControllerSpec("stochastic", (("fast_damping", 0.7),)), {"exclude": ["q_xi"]}, 1, "x")
