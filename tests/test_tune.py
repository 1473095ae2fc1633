"""The equal-budget tuner (flexbench tune) and the parameter sources (params_files, --params, --param).

Short episodes (0.3 s) and few trials: the point is the mechanics — determinism across executors,
resume, the penalty rule, the search space, the objective against a computation by hand — not the
quality of the tuned controllers.
"""

from __future__ import annotations

import json
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

import flexbench.tune.study as tune_module
from flexbench.cli import main
from flexbench.errors import FlexbenchError, ParameterError, ScenarioError
from flexbench.runner import evaluate_suite
from flexbench.scenario import ControllerSpec
from flexbench.loading import load_suite
from flexbench.tune import STUDY_FILE, plan_tuning, tune
from flexbench.tune.space import build_space

SUITE = """
name = "tiny"
seed = 3
controllers = ["slow", "composite"]
[defaults]
duration = 0.3
measurement = {{ channels = ["theta"], noise_std = 1e-4 }}
reference = {{ t_m = 0.2, d = 0.2 }}
[params.slow]
lp = 16.0
lv = 8.0
[tune]
scenarios = ["nominal"]
seeds = 2
batch = 3
startup_trials = 3
{tune}
[[scenario]]
name = "nominal"
[[scenario]]
name = "other"
plant = {{ eps = 0.02 }}
"""


def write_suite(tmp_path: Path, tune: str = "", name: str = "tiny.toml") -> Path:
    p = tmp_path / name
    p.write_text(SUITE.format(tune=textwrap.dedent(tune)))
    return p


def study_of(result) -> dict:
    """Every trial of every controller: number, searched values, value, status, all parameters."""
    return {c: [(t.number, t.searched, t.value, t.status, t.params) for t in ts] for c, ts in result.trials.items()}


@pytest.fixture(scope="module")
def suite_file(tmp_path_factory):
    return write_suite(tmp_path_factory.mktemp("tune_suite"))


@pytest.fixture(scope="module")
def reference_run(suite_file, tmp_path_factory):
    """An uninterrupted tuning (serial): 7 trials each, in batches of 3 (the last one short)."""
    plan = plan_tuning(str(suite_file), trials=7)
    return tune(plan, tmp_path_factory.mktemp("tune_ref") / "out", executor="serial")


# -- determinism and the budget -------------------------------------------------------------------


def test_equal_budget_and_outputs(reference_run, suite_file):
    res = reference_run
    assert {c: len(t) for c, t in res.trials.items()} == {"slow": 7, "composite": 7}
    assert [t.number for t in res.trials["slow"]] == list(range(7))
    # Trial 0 is the suite's own parameters.
    assert res.trials["slow"][0].searched == {"lp": 16.0, "lv": 8.0, "accel_noise": 1e-3}
    out = res.out
    for f in ("tuned.toml", "tune.json", "convergence.png", "convergence.svg", STUDY_FILE):
        assert (out / f).is_file(), f
    text = (out / "tuned.toml").read_text()
    assert "7 trials per controller" in text
    tuned = tomllib.loads(text)
    for c in ("slow", "composite"):
        best = res.best(c)
        assert best.value == min(t.value for t in res.trials[c])
        assert tuned["params"][c] == {k: list(v) if isinstance(v, tuple) else v for k, v in best.params.items()}
    data = json.loads((out / "tune.json").read_text())
    assert [t["value"] for t in data["controllers"]["composite"]["trials"]] == [t.value for t in res.trials["composite"]]
    assert data["settings"]["trials"] == 7
    manifest = json.loads((out / ".flexbench-run.json").read_text())
    assert {"tuned.toml", "tune.json", "convergence.png", STUDY_FILE} <= set(manifest["files"])


def test_the_study_is_the_same_for_any_executor_and_jobs(reference_run, suite_file, tmp_path):
    plan = plan_tuning(str(suite_file), trials=7)
    other = tune(plan, tmp_path / "p2", jobs=2, executor="process")
    assert study_of(other) == study_of(reference_run)          # bit for bit: == on floats
    assert (other.out / "tuned.toml").read_text().splitlines()[3:] == \
        (reference_run.out / "tuned.toml").read_text().splitlines()[3:]


def test_ray_gives_the_same_study(suite_file, tmp_path):
    ray = pytest.importorskip("ray", reason="Ray is an optional extra: pip install 'flexbench[ray]'")
    plan = plan_tuning(str(suite_file), trials=3, controllers=["slow"])
    serial = tune(plan, tmp_path / "s", executor="serial")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, object_store_memory=100 * 1024**2)
    try:
        with_ray = tune(plan, tmp_path / "r", jobs=2, executor="ray")
    finally:
        ray.shutdown()
    assert study_of(with_ray) == study_of(serial)


def test_equally_shaped_spaces_get_their_own_proposals(tmp_path):
    """pd-gravity and pd-online-gravity search the same space; the sampler's seed includes the
    controller's name, so their random trials differ, and a controller tuned alone is proposed what
    it is proposed among others (the same name and seed, the same points)."""
    text = SUITE.format(tune="try_base = false").replace('controllers = ["slow", "composite"]',
                                                           'controllers = ["pd-gravity", "pd-online-gravity"]')
    text = text.replace("[params.slow]\nlp = 16.0\nlv = 8.0\n", "")
    p = tmp_path / "twins.toml"
    p.write_text(text)
    plan = plan_tuning(str(p), trials=3)
    a, b = plan.spaces
    assert a.distributions() == b.distributions()                # equally shaped
    both = tune(plan, tmp_path / "both", executor="serial")
    ga, gb = ([t.searched for t in both.trials[c]] for c in ("pd-gravity", "pd-online-gravity"))
    assert len(ga) == len(gb) == 3
    assert all(x.keys() == y.keys() and all(x[k] != y[k] for k in x) for x, y in zip(ga, gb))
    alone = tune(plan_tuning(str(p), trials=3, controllers=["pd-online-gravity"]), tmp_path / "alone", executor="serial")
    assert [t.searched for t in alone.trials["pd-online-gravity"]] == gb
    seeds = {tune_module.trial_seed(0, c, 1) for c in ("pd-gravity", "pd-online-gravity", "pd-gravity ")}
    assert len(seeds) == 3 and tune_module.trial_seed(0, "pd-gravity", 1) == tune_module.trial_seed(0, "pd-gravity", 1)
    assert tune_module.trial_seed(0, "pd-gravity", 1) != tune_module.trial_seed(1, "pd-gravity", 1)


# -- resume ----------------------------------------------------------------------------------------


class Stop(Exception):
    pass


def test_resume_after_interruptions_equals_an_uninterrupted_tuning(reference_run, suite_file, tmp_path, monkeypatch):
    plan = plan_tuning(str(suite_file), trials=7)
    out = tmp_path / "resumed"

    # 1. Interrupted between batches: after the first batch was told.
    def after_first_batch(p):
        if min(p.done) >= 3:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        tune(plan, out, executor="serial", progress=after_first_batch)

    # 2. Interrupted while the second batch's episodes run: its trials were asked, not told.
    def mid_batch(p):
        if p.episodes[0] >= 2:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        tune(plan, out, executor="serial", resume=True, progress=mid_batch)

    # 3. Interrupted while the third batch is being asked (after trial 7 of composite... trial 6 of slow).
    real = tune_module._trial_sampler

    def sampler(p, controller, number):
        if number == 7 - 1 and not getattr(sampler, "fired", False):
            sampler.fired = True
            raise KeyboardInterrupt
        return real(p, controller, number)
    monkeypatch.setattr(tune_module, "_trial_sampler", sampler)
    with pytest.raises(KeyboardInterrupt):
        tune(plan, out, executor="serial", resume=True)
    assert sampler.fired
    monkeypatch.setattr(tune_module, "_trial_sampler", real)

    # The journal ends with a half-written line (a kill during a write): resume cuts it.
    with open(out / STUDY_FILE, "ab") as f:
        f.write(b'{"op_code": 5, "worker_id": "x", "trial')
    resumed = tune(plan, out, jobs=2, executor="process", resume=True)
    assert study_of(resumed) == study_of(reference_run)


def test_resume_refuses_other_settings(reference_run, suite_file, tmp_path):
    out = reference_run.out
    with pytest.raises(ScenarioError, match=r"refused: the number of trials \(--trials\) differs: 7 then, 8 now"):
        tune(plan_tuning(str(suite_file), trials=8), out, executor="serial", resume=True)
    with pytest.raises(ScenarioError, match="the training seeds differ"):          # they derive from --seed
        tune(plan_tuning(str(suite_file), trials=7, seed=4), out, executor="serial", resume=True)
    (tmp_path / "b.toml").write_text(suite_file.read_text().replace("batch = 3", "batch = 2"))
    with pytest.raises(ScenarioError, match="the batch size differs: 3 then, 2 now"):
        tune(plan_tuning(str(tmp_path / "b.toml"), trials=7), out, executor="serial", resume=True)
    (tmp_path / "c.toml").write_text(suite_file.read_text().replace("lv = 8.0", "lv = 9.0"))
    with pytest.raises(ScenarioError, match="the suite differs .the parameters of controller 'slow' changed"):
        tune(plan_tuning(str(tmp_path / "c.toml"), trials=7), out, executor="serial", resume=True)
    with pytest.raises(ScenarioError, match="other controllers"):
        tune(plan_tuning(str(suite_file), trials=7, controllers=["slow"]), out, executor="serial", resume=True)
    other = write_suite(tmp_path, "").read_text().replace("seeds = 2", "seeds = 1")
    (tmp_path / "tiny.toml").write_text(other)
    with pytest.raises(ScenarioError, match="the training seeds differ"):
        tune(plan_tuning(str(tmp_path / "tiny.toml"), trials=7), out, executor="serial", resume=True)
    with pytest.raises(FlexbenchError, match="no tuning to resume"):
        (tmp_path / "empty").mkdir()
        (tmp_path / "empty" / ".flexbench-run.json").write_text('{"kind": "tune", "files": []}')
        tune(plan_tuning(str(suite_file), trials=7), tmp_path / "empty", executor="serial", resume=True)
    # The directory still holds the finished tuning, untouched.
    assert json.loads((out / "tune.json").read_text())["settings"]["trials"] == 7


# -- failed trials ------------------------------------------------------------------------------------


FLAKY = '''
from dataclasses import dataclass
import numpy as np
from flexbench.controllers import Controller, tunable


@dataclass(frozen=True)
class FlakyParams:
    gain: float = tunable(0.2, 0.0, 1.0)


class Flaky(Controller):
    """Holds the motor torque at gain; above gain 0.5 it raises in the scenario with eps = 0.02."""

    Params = FlakyParams

    def reset(self, context):
        self.n = context.n_joints
        self.soft = float(context.nominal.arm.eps[0]) > 0.015

    def step(self, t, y, ref):
        if self.soft and self.params.gain > 0.5 and t > 0.1:
            raise RuntimeError("too much gain")
        return np.full(self.n, self.params.gain)
'''


@pytest.fixture()
def flaky_module(tmp_path):
    (tmp_path / "tune_flaky.py").write_text(FLAKY)
    sys.path.insert(0, str(tmp_path))
    yield "tune_flaky:Flaky"
    sys.path.remove(str(tmp_path))
    sys.modules.pop("tune_flaky", None)


def test_failed_episodes_and_invalid_parameters_are_penalised_and_counted(tmp_path, flaky_module):
    text = SUITE.format(tune=textwrap.dedent(f'''
        [tune."{flaky_module}"]
        gain = {{ low = 0.0, high = 1.0 }}
        [tune.slow]
        lp = {{ low = -20.0, high = 20.0, log = false }}
        ''')).replace('scenarios = ["nominal"]', 'scenarios = ["nominal", "other"]')
    text = text.replace('controllers = ["slow", "composite"]', f'controllers = ["slow", "{flaky_module}"]')
    p = tmp_path / "flaky.toml"
    p.write_text(text)
    plan = plan_tuning(str(p), trials=9)
    res = tune(plan, tmp_path / "out", executor="serial")
    P = plan.objective.penalty
    # K = 2 scenarios x 2 seeds; B = sqrt(1) * 20 rad (theta_bound) + 0.2 rad (the path's largest |theta_d|).
    assert plan.objective.n_episodes == 4 and P == pytest.approx(4 * 20.2)
    slow = res.trials["slow"]
    assert len(slow) == 9                                       # invalid trials count in the budget
    invalid = [t for t in slow if t.status == "invalid"]
    assert invalid and all(t.value == P and t.params["lp"] <= 0 for t in invalid)
    assert all("lp" in t.message for t in invalid)
    assert all(t.status == "ok" and t.value < P / 4 for t in slow if t.params["lp"] > 0)
    flaky = res.trials[flaky_module]
    assert len(flaky) == 9
    failed = [t for t in flaky if t.status == "failed"]
    assert failed and all(t.searched["gain"] > 0.5 and t.n_failed == 2 for t in failed)
    for t in failed:        # two episodes (scenario other) at the penalty, two finished ones
        assert P / 2 < t.value < P / 2 + P / 4
    assert all(t.value < P / 4 for t in flaky if t.status == "ok")
    assert res.best(flaky_module).status == "ok"


def test_a_controller_that_always_fails_exits_3(tmp_path, capsys):
    p = write_suite(tmp_path).read_text().replace("duration = 0.3", "duration = 0.3\ntheta_bound = 0.01")
    (tmp_path / "fails.toml").write_text(p.replace("d = 0.2", "d = 0.5"))
    code = main(["tune", str(tmp_path / "fails.toml"), "--controllers", "slow", "--trials", "2",
                 "--out", str(tmp_path / "out"), "--executor", "serial"])
    assert code == 3
    err = capsys.readouterr().err
    assert "no trial of slow finished all its episodes ok" in err
    data = json.loads((tmp_path / "out" / "tune.json").read_text())
    penalty = data["settings"]["objective"]["penalty"]
    assert [t["value"] for t in data["controllers"]["slow"]["trials"]] == [penalty, penalty]


# -- the objective -------------------------------------------------------------------------------------


def test_the_objective_is_the_mean_over_the_training_rows(tmp_path):
    p = write_suite(tmp_path, "torque_weight = 0.01")
    plan = plan_tuning(str(p), trials=2, controllers=["composite"])
    res = tune(plan, tmp_path / "out", executor="serial")
    for trial in res.trials["composite"]:
        spec = ControllerSpec("check", tuple(sorted((k, tuple(v) if isinstance(v, list) else v)
                                                    for k, v in trial.params.items())), "composite")
        rows = evaluate_suite(plan.batch_suite([spec]), executor="serial")
        assert [r["scenario"] for r in rows] == ["nominal", "nominal"]
        assert [r["seed"] for r in rows] == plan.seeds
        by_hand = sum(r["rms_error"] + 0.01 * r["rms_torque"] for r in rows) / len(rows)
        assert trial.value == pytest.approx(by_hand, rel=1e-14, abs=0)
    # The training seeds differ from the suite's own episode seeds (held out for evaluation).
    from flexbench.scenario import episode_seeds
    assert not set(plan.seeds) & set(episode_seeds(plan.suite.seed, 10))


# -- the search space ----------------------------------------------------------------------------------


def test_toml_overrides_of_the_search_space_reach_the_study(tmp_path):
    import optuna

    p = write_suite(tmp_path, '''
        [tune.composite]
        lp = { low = 2.0, high = 3.0 }
        lv = 7.0
        accel_noise = false
        exclude = ["motor_noise"]
        r = { low = 0.5, high = 2.0, log = true }
        ''')
    plan = plan_tuning(str(p), trials=4, controllers=["composite"])
    tune(plan, tmp_path / "out", executor="serial")
    storage = tune_module._storage(tmp_path / "out" / STUDY_FILE)
    trials = optuna.load_study(study_name="composite", storage=storage).trials
    assert len(trials) == 4
    for t in trials:
        assert set(t.params) == {"lp", "q_xi", "q_xi_dot", "r"}
        assert t.distributions["lp"] == optuna.distributions.FloatDistribution(2.0, 3.0, log=True)  # log kept
        assert t.distributions["r"] == optuna.distributions.FloatDistribution(0.5, 2.0, log=True)
        assert 2.0 <= t.params["lp"] <= 3.0
        params = t.user_attrs["params"]
        assert params["lv"] == 7.0 and params["lp"] == t.params["lp"]
        assert "accel_noise" not in params and "motor_noise" not in params     # their defaults
    # The suite's own lp (16) is outside the new range, so trial 0 samples it; q_xi etc. start at the defaults.
    assert trials[0].params["q_xi_dot"] == 0.1 and trials[0].params["r"] == 1.0


def test_per_joint_dimensions(tmp_path):
    spec = load_suite(str(write_suite(tmp_path)), controllers=["slow"]).controllers[0]
    space = build_space(spec, {"per_joint": ["lp"], "lv": {"high": 20.0}}, 2, "x")
    assert [d.name for d in space.dimensions] == ["lp[1]", "lp[2]", "lv", "accel_noise"]
    assert space.dimensions[2].range.low == 0.5 and space.dimensions[2].range.high == 20.0
    params = space.params({"lp[1]": 9.0, "lp[2]": 4.0, "lv": 6.0, "accel_noise": 1e-3})
    assert params == {"lp": (9.0, 4.0), "lv": 6.0, "accel_noise": 1e-3}
    assert space.start() == {"lp[1]": 16.0, "lp[2]": 16.0, "lv": 8.0, "accel_noise": 1e-3}


@pytest.mark.parametrize("table, message", [
    ("[tune.slow]\nfoo = 1.0", "unknown parameter 'foo'; allowed: lp, lv, accel_noise, jacobian_period"),
    ("[tune.slow]\nlp = { low = 5.0, high = 1.0 }", r"\[tune.slow\]: lp: search range \[5.0, 1.0\]: need finite low < high"),
    ("[tune.slow]\nlp = { low = 0.0, log = true }", "a log range needs low > 0"),
    ("[tune.slow]\nlp = { lo = 1.0 }", "lp: unknown key 'lo' of a range; allowed: low, high, log"),
    ("[tune.slow]\njacobian_period = { high = 10 }", "declares no search range; give low and high"),
    ("[tune.slow]\njacobian_period = { low = 1.5, high = 10 }", "integer parameter"),
    ("[tune.slow]\nlv = -1.0", r"\[tune.slow\]: a fixed value is rejected: .*lp, lv"),
    ("[tune.slow]\nper_joint = [\"accel_noise\"]", "per_joint: accel_noise takes one value, not one per joint"),
    ("[tune.slow]\nexclude = [\"jacobian_period\"]", "jacobian_period is not searched"),
    ("[tune.composite]\nmeasure = { low = 1, high = 2 }", "measure: not a numeric parameter"),
    ("[tune.slow]\nexclude = [\"lp\", \"lv\", \"accel_noise\"]", "nothing to search"),
    ("[tune.mpc]\nhorizon = 3", r"\[tune.mpc\] names no controller of the suite"),
    ("batches = 3", "unknown key 'batches'; allowed: scenarios, families, seeds"),
    ("seeds = 0", r"\[tune\]: seeds = 0: must be an integer >= 1"),
    ("torque_weight = -1", "torque_weight = -1"),
    ("scenarios = [\"nope\"]", "scenarios: unknown scenario 'nope'; the suite's: nominal, other"),
    ("scenarios = []", r"\[tune\]: scenarios must be a non-empty list of scenario names"),
])
def test_bad_tune_tables_are_one_line_errors(tmp_path, capsys, table, message):
    import re

    text = write_suite(tmp_path).read_text()
    key = table.split(" = ")[0]
    if key in ("seeds", "scenarios"):         # a key the fixture's [tune] has: replace its line
        text = re.sub(rf"(?m)^{key} = .*$", table, text, count=1)
    else:
        text = text.replace("startup_trials = 3", "startup_trials = 3\n" + table)
    (tmp_path / "bad.toml").write_text(text)
    code = main(["tune", str(tmp_path / "bad.toml"), "--trials", "2", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("flexbench: error: ")
    assert re.search(message, err), err
    assert not (tmp_path / "out").exists()


# -- tuned parameters in suites: params_files, --params, --param ---------------------------------------


def test_tuned_toml_loads_back_with_its_precedence(reference_run, tmp_path):
    tuned = reference_run.out / "tuned.toml"
    (tmp_path / "tuned.toml").write_text(tuned.read_text())
    best = reference_run.best("composite").params
    slow_best = reference_run.best("slow").params
    # A suite that reads the file (relative to itself) over its own [params] for slow: the file's lv wins,
    # the suite's jacobian_period (which the file does not set) stays.
    (tmp_path / "eval.toml").write_text('''
name = "eval"
controllers = ["slow", "composite"]
params_files = ["tuned.toml"]
[defaults]
duration = 0.3
reference = { t_m = 0.2, d = 0.2 }
[params.slow]
lv = 5.0
jacobian_period = 2
[[scenario]]
name = "nominal"
''')
    suite = load_suite(str(tmp_path / "eval.toml"))
    specs = {c.name: c.param_dict for c in suite.controllers}
    assert specs["composite"] == best
    assert "lv" in slow_best and "jacobian_period" not in slow_best
    assert specs["slow"] == {**slow_best, "jacobian_period": 2}
    # --params over the suite's [params], --param over everything.
    over = tmp_path / "over.toml"
    over.write_text("[params.slow]\nlv = 6.0\nlp = 9.0\n")
    suite = load_suite(str(tmp_path / "eval.toml"), params_files=[str(over)], param_overrides=["slow.lp=10"])
    assert {c.name: c.param_dict for c in suite.controllers}["slow"] == {**slow_best, "jacobian_period": 2,
                                                                         "lv": 6.0, "lp": 10}
    # From the command line, with the tune directory's file.
    code = main(["run", str(tmp_path / "eval.toml"), "--params", str(tuned), "--param", "slow.lv=7",
                 "--out", str(tmp_path / "run"), "--jobs", "1", "--no-recording", "--no-report"])
    assert code == 0
    got = {c["name"]: c["params"] for c in json.loads((tmp_path / "run" / "results.json").read_text())["controllers"]}
    assert got["slow"] == {**slow_best, "jacobian_period": 2, "lv": 7}
    assert got["composite"] == best


@pytest.mark.parametrize("option, message", [
    ("mpc.horizon=3", r"--param mpc.horizon=3: unknown controller 'mpc'; the run's controllers: slow, composite"),
    ("slow.gain=3", r"--param slow.gain=3: params.slow: unknown parameter 'gain'; allowed: lp, lv"),
    ("slow.lp=abc", r"--param slow.lp=abc: 'abc' is not a TOML value"),
    ("slow.lp=", r"--param slow.lp=: '' is not a TOML value"),
    ("slow.lp=1\nlv=2", r"is not a TOML value"),
    ("slow.lp=-1", r"--param slow.lp=-1: params.slow: .*lp, lv"),
    ("slow.lp='x'", r"--param slow.lp='x': params.slow.lp = 'x': must be float"),
    ("lp=1", r"--param lp=1: expected controller.key=value"),
    ("slow.lp", r"--param slow.lp: expected controller.key=value"),
])
def test_param_option_errors_are_one_line(tmp_path, capsys, option, message):
    import re

    p = write_suite(tmp_path)
    code = main(["run", str(p), "--param", option, "--out", str(tmp_path / "out"), "--jobs", "1"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert re.search(message, err), err
    assert not (tmp_path / "out").exists()


def test_params_file_errors_name_the_file(tmp_path):
    p = write_suite(tmp_path)
    bad = tmp_path / "bad.toml"
    bad.write_text("[params.slow]\nlp = -4.0\n")
    with pytest.raises(ParameterError, match=rf"--params {bad}: params.slow: .*lp, lv"):
        load_suite(str(p), params_files=[str(bad)])
    bad.write_text("[params.mpc]\nhorizon = 4\n")
    with pytest.raises(ScenarioError, match=r"bad.toml: none of its controllers \(mpc\) is run; the run's controllers: "
                                            "slow, composite"):
        load_suite(str(p), params_files=[str(bad)])
    assert load_suite(str(p), params_files=[str(bad)], controllers=["slow", "mpc"]).controllers[1].param_dict == \
        {"horizon": 4}
    # A file may cover more controllers than the run (the shipped flexbench/suites/tuned/*.toml): the others are ignored.
    bad.write_text("[params.mpc]\nhorizon = 4\n[params.slow]\nlp = 3.0\n")
    assert load_suite(str(p), params_files=[str(bad)]).controllers[0].param_dict["lp"] == 3.0
    bad.write_text("name = 'x'\n")
    with pytest.raises(ScenarioError, match="unknown key 'name'; a parameters file holds"):
        load_suite(str(p), params_files=[str(bad)])
    with pytest.raises(ScenarioError, match="missing.toml: file not found"):
        load_suite(str(p), params_files=[str(tmp_path / "missing.toml")])
    # In the suite: the error names the suite and its params_files entry.
    bad.write_text("[params.slow]\naccel_noise = 'fast'\n")
    (tmp_path / "s2.toml").write_text(p.read_text().replace('seed = 3', 'seed = 3\nparams_files = ["bad.toml"]'))
    with pytest.raises(ParameterError, match=r"s2.toml: params_files bad.toml: params.slow.accel_noise = 'fast'"):
        load_suite(str(tmp_path / "s2.toml"))
    # A bad value in a lower source that a higher one replaces is no error.
    suite = load_suite(str(tmp_path / "s2.toml"), param_overrides=["slow.accel_noise=1e-4"])
    assert suite.controllers[0].param_dict == {"accel_noise": 1e-4, "lp": 16.0, "lv": 8.0}


def test_a_controller_tuned_alone_has_the_study_it_has_among_others(reference_run, suite_file, tmp_path):
    """Each controller's study depends on its own trials only: tuning it alone (e.g. one per tune
    directory, then ``--params a/tuned.toml --params b/tuned.toml``) gives the same trials."""
    alone = tune(plan_tuning(str(suite_file), trials=4, controllers=["slow"]), tmp_path / "alone", executor="serial")
    assert study_of(alone)["slow"] == study_of(reference_run)["slow"][:4]


def test_tune_takes_params_and_param_as_the_base_of_trial_0(suite_file, tmp_path, capsys):
    over = tmp_path / "over.toml"
    over.write_text("[params.slow]\nlp = 9.0\nlv = 3.0\n")
    code = main(["tune", str(suite_file), "--controllers", "slow", "--trials", "1", "--executor", "serial",
                 "--params", str(over), "--param", "slow.lv=4.5", "--out", str(tmp_path / "out")])
    assert code == 0, capsys.readouterr().err
    capsys.readouterr()
    trial0 = json.loads((tmp_path / "out" / "tune.json").read_text())["controllers"]["slow"]["trials"][0]
    assert trial0["searched"] == {"lp": 9.0, "lv": 4.5, "accel_noise": 1e-3}
    assert "--params" in (tmp_path / "out" / "tuned.toml").read_text().splitlines()[2]    # the command
    code = main(["tune", str(suite_file), "--controllers", "slow", "--trials", "1", "--param", "slow.lv=-1",
                 "--out", str(tmp_path / "bad")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and err.startswith("flexbench: error: --param slow.lv=-1")
    assert not (tmp_path / "bad").exists()


def test_training_scenarios_are_declared_by_name_or_family(tmp_path, capsys):
    text = write_suite(tmp_path).read_text()
    fam = text.replace('scenarios = ["nominal"]', 'families = ["soft"]').replace(
        'name = "other"', 'name = "other"\nfamily = "soft"')
    (tmp_path / "fam.toml").write_text(fam)
    assert [s.name for s in plan_tuning(str(tmp_path / "fam.toml"), trials=1).scenarios] == ["other"]
    (tmp_path / "both.toml").write_text(fam.replace('families = ["soft"]', 'families = ["soft"]\nscenarios = ["nominal"]'))
    assert [s.name for s in plan_tuning(str(tmp_path / "both.toml"), trials=1).scenarios] == ["nominal", "other"]
    (tmp_path / "nofam.toml").write_text(fam.replace('families = ["soft"]', 'families = ["hard"]'))
    with pytest.raises(ScenarioError, match="families: unknown family 'hard'; the suite's: soft"):
        plan_tuning(str(tmp_path / "nofam.toml"), trials=1)
    # Nothing declared (no [tune], or no scenarios / families in it): refused, tuning must not see everything.
    (tmp_path / "none.toml").write_text(text.replace('scenarios = ["nominal"]', ''))
    code = main(["tune", str(tmp_path / "none.toml"), "--trials", "1", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and "[tune]: declare the training scenarios" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_params_precedence_suite_files_params_param(tmp_path):
    """suite [params] < params_files < --params < --param, key by key."""
    (tmp_path / "f.toml").write_text("[params.slow]\nlp = 2.0\nlv = 2.0\n")
    (tmp_path / "g.toml").write_text("[params.slow]\nlp = 3.0\n")
    text = write_suite(tmp_path).read_text().replace("seed = 3", 'seed = 3\nparams_files = ["f.toml"]')
    (tmp_path / "p.toml").write_text(text.replace("lp = 16.0", "lp = 1.0\naccel_noise = 0.01"))

    def slow(**kw):
        return load_suite(str(tmp_path / "p.toml"), controllers=["slow"], **kw).controllers[0].param_dict
    assert slow() == {"lp": 2.0, "lv": 2.0, "accel_noise": 0.01}
    assert slow(params_files=[str(tmp_path / "g.toml")]) == {"lp": 3.0, "lv": 2.0, "accel_noise": 0.01}
    assert slow(params_files=[str(tmp_path / "g.toml")], param_overrides=["slow.lp=4.0", "slow.lv=5"]) == \
        {"lp": 4.0, "lv": 5, "accel_noise": 0.01}


@pytest.mark.parametrize("model", ["single_link", "two_link"])
def test_the_shipped_tuned_parameters_load_for_every_builtin_controller(model):
    from flexbench.controllers.base import _REGISTRY

    root = Path(__file__).resolve().parent.parent / "flexbench" / "suites" / "tuned"
    text = (root / f"{model}.toml").read_text()
    assert f"flexbench tune flexbench/suites/tuned/suite-{model}.toml --trials 30" in text      # how to regenerate
    suite = load_suite(str(root / f"suite-{model}.toml"), params_files=[str(root / f"{model}.toml")])
    # every built-in controller but `policy` and `remote`, which run a given trained policy or client
    # process and have nothing to tune
    assert {c.name for c in suite.controllers} == set(_REGISTRY) - {"policy", "remote"}
    tuned = tomllib.loads(text)["params"]
    for c in suite.controllers:                                                             # the file's values win
        assert c.param_dict == {k: tuple(v) if isinstance(v, list) else v for k, v in tuned[c.name].items()}
