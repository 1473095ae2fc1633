"""The documentation's code runs: the add-your-own-controller example of docs/extending.md."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

from flexbench.cli import main
from flexbench.controllers import make_controller
from flexbench.errors import ParameterError
from flexbench.harness import run_episode
from flexbench.measurement import MeasurementSpec
from flexbench.reference import ReferenceSpec
from flexbench.scenario import Scenario

DOCS = Path(__file__).resolve().parent.parent / "docs"


def _python_blocks(md: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", md.read_text(), re.S)


@pytest.fixture(scope="module")
def example_module(tmp_path_factory):
    blocks = _python_blocks(DOCS / "extending.md")
    assert blocks, "docs/extending.md has no python block"
    d = tmp_path_factory.mktemp("docs_example")
    (d / "my_controllers.py").write_text(blocks[0])
    sys.path.insert(0, str(d))
    yield d
    sys.path.remove(str(d))
    sys.modules.pop("my_controllers", None)


def test_example_controller_tracks_the_paper_path(example_module):
    scen = Scenario(name="doc", duration=3.0, reference=ReferenceSpec(t_m=2.0),
                    measurement=MeasurementSpec(("theta", "phi"), 1e-4))
    ep = run_episode(scen, "my_controllers:FeedforwardPD", seed=0)
    assert ep.status == "ok", ep.message
    # The rigid feedforward removes the lag of the plain motor-side PD (pd-gravity): it follows the
    # 1 rad move to within 2 % and an order of magnitude more closely.
    assert ep.metrics["max_error"] < 0.02
    baseline = run_episode(scen, "pd-gravity", seed=0)
    assert ep.metrics["rms_error"] < baseline.metrics["rms_error"] / 10
    assert set(ep.telemetry) == {"phi_d", "tau_ff"}
    np.testing.assert_allclose(ep.telemetry["phi_d"][-1], ep.theta_d[-1] + 1.47 * np.sin(ep.theta_d[-1]) / 100.0,
                               rtol=1e-9)


def test_example_parameters_are_validated(example_module):
    with pytest.raises(ParameterError, match="kp"):
        make_controller("my_controllers:FeedforwardPD", {"kp": -1.0})
    with pytest.raises(ParameterError, match="allowed: kp, kd, cutoff_hz"):
        make_controller("my_controllers:FeedforwardPD", {"gain": 1.0})


def test_example_runs_from_the_cli(example_module, tmp_path, capsys):
    suite = tmp_path / "mine.toml"
    suite.write_text('''
name = "mine"
controllers = ["my_controllers:FeedforwardPD", "pd-gravity"]
[defaults]
duration = 0.5
measurement = { channels = ["theta", "phi"], noise_std = 1e-4 }
reference = { t_m = 0.4 }
[params."my_controllers:FeedforwardPD"]
kp = 150.0
[[scenario]]
name = "nominal"
''')
    assert main(["run", str(suite), "--out", str(tmp_path / "out"), "--jobs", "1", "--no-recording"]) == 0
    out = capsys.readouterr().out
    assert "my_controllers:FeedforwardPD" in out
    assert (tmp_path / "out" / "results.csv").is_file()
