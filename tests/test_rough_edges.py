"""Rough edges a new researcher hit (issue 23): the CLI's version, a controller's parameters in full,
defaults in --help, a controller made with keyword arguments, the Gym env's reward terms."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexbench import __version__
from flexbench.cli import main
from flexbench.controllers import registry
from flexbench.errors import ParameterError


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"flexbench {__version__}"


@pytest.mark.parametrize("name", sorted(registry()))
def test_list_controller_gives_every_parameter_its_meaning(capsys, name):
    from flexbench.config import field_docs

    assert main(["list", name]) == 0
    out = capsys.readouterr().out
    assert "(undocumented)" not in out
    for field, _, default in field_docs(registry()[name].Params):
        assert f"  {field} = {default!r}" in out
    assert "search range:" in out or not field_docs(registry()[name].Params)


def test_list_of_an_unknown_controller_is_one_line(capsys):
    assert main(["list", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown controller 'nope'" in err[0]


def test_help_shows_the_defaults(capsys):
    assert main(["run", "--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "(default: 5000)" in out          # --max-episodes


@pytest.mark.parametrize("command", ["run", "tune", "leaderboard", "datasheet", "site", "identify", "view"])
def test_help_states_each_default_once(capsys, command):
    # an option whose help names its default is not given a second "(default: ...)", nor "(default: None)"
    assert main([command, "--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "(default: None)" not in out
    for option in out.split(" --")[1:]:
        assert option.count("default") <= 1, option


def test_a_controller_is_made_with_keyword_arguments():
    cls = registry()["pd-gravity"]
    c = cls(kp=200.0, kd=[1.0, 2.0])
    assert c.params.kp == 200.0 and c.params.kd == (1.0, 2.0)
    with pytest.raises(ParameterError, match="kp = 'x'"):
        cls(kp="x")
    with pytest.raises(TypeError, match="not both"):
        cls(cls.Params(), kp=1.0)


def test_the_envs_info_carries_the_rewards_terms():
    gym = pytest.importorskip("gymnasium")
    import flexbench.envs.arm_env  # noqa: F401  (importing the environment registers the ids)

    env = gym.make("flexbench/SingleLink-v0")
    env.reset(seed=3)
    for _ in range(5):
        _, reward, _, _, info = env.step(np.array([0.3], dtype=np.float32))
        assert reward == pytest.approx(info["reward_tracking"] + info["reward_torque"], abs=1e-15)
        assert info["reward_torque"] < 0 <= -info["reward_tracking"]


def test_the_users_controller_is_never_hidden_in_the_view():
    from flexbench.episode import Episode
    from flexbench.recording.layout import hidden_by_default

    def ep(name: str, rms: float, status: str = "ok") -> Episode:
        z = np.zeros((1, 1))
        return Episode("s", name, 0, status, "", 1.0, {"rms_error": rms}, np.zeros(1), z, z, z, z, z, z, z, z,
                       np.zeros((1, 1)), ["theta1"], {}, np.zeros(1, dtype=np.int64), np.zeros((1, 2)), 0.001, 1.0)

    eps = [ep("pd-gravity", 0.001), ep("mine", 0.5), ep("mine-broken", 0.5, "diverged")]
    assert hidden_by_default(eps, 10.0)[1:] == ["rms e 500× best", "status diverged"]
    assert hidden_by_default(eps, 10.0, frozenset({"mine", "mine-broken"})) == ["", "", ""]


def test_an_episode_whose_loop_grows_is_flagged():
    from flexbench.report.claims import growth_rate
    from flexbench.report.markdown import _eigen_table, _growing

    unstable = {"method": "jacobian", "eigenvalues": [[0.408, 14.0], [0.408, -14.0], [-3.8, 0.6], [-3.8, -0.6]]}
    stable = {"method": "jacobian", "eigenvalues": [[-0.5, 3.0], [-0.5, -3.0]]}
    assert growth_rate(unstable) == pytest.approx(0.408) and growth_rate(stable) == pytest.approx(-0.5)
    assert growth_rate({"method": "skipped", "reason": "x"}) is None
    rows = [{"controller": "stochastic", "status": "ok"}, {"controller": "pd-gravity", "status": "ok"}]
    lines = _growing(rows, {"stochastic": unstable, "pd-gravity": stable})
    assert len(lines) == 1 and "stochastic: **growing**" in lines[0] and "+0.408" in lines[0]
    table = "\n".join(_eigen_table({"stochastic": unstable, "pd-gravity": stable}))
    assert "| **growing** |" in table and "| stable |" in table


def test_view_overlays_two_runs(tmp_path, monkeypatch, capsys):
    from test_recording import Rrd
    from test_reliability import suite

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    p = suite(tmp_path, controllers=("pd-gravity",))
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["run", str(p), "--out", str(a), "--no-report"]) == 0
    assert main(["run", str(p), "--out", str(b), "--no-report", "--param", "pd-gravity.kp=300"]) == 0
    capsys.readouterr()
    assert main(["view", str(a), str(b)]) == 0
    assert "no display available" in capsys.readouterr().out
    rrd = Rrd(b / "rel.vs.a.rrd")
    parts = {e.split("/")[2] for e in rrd.entities if e.count("/") >= 2 and e.startswith("/a/")}
    assert any("A" in x for x in parts) and any("B" in x for x in parts), parts
    assert main(["view", str(a), str(b), str(b)]) == 2
    assert main(["view", str(a), str(b / "rel.rrd")]) == 2


def test_two_plug_ins_whose_hashed_colours_meet_differ_in_the_recording_and_the_site():
    import hashlib
    import itertools

    from flexbench.arm import load_arm
    from flexbench.episode import Episode
    from flexbench.recording.layout import ViewOptions, plan
    from flexbench.site.build import _Site
    from flexbench.style import PLUGIN_COLORS, controller_color

    def slot(name: str) -> int:      # as flexbench.style hashes a plug-in's name (SHA-256, 4 bytes)
        return int.from_bytes(hashlib.sha256(name.encode()).digest()[:4], "big") % len(PLUGIN_COLORS)

    a, b = next((x, y) for x, y in itertools.combinations((f"mine{i}" for i in range(100)), 2) if slot(x) == slot(y))
    assert controller_color(a) == controller_color(b)          # alone, each its hashed colour

    def ep(name: str) -> Episode:
        z = np.zeros((1, 1))
        return Episode("s", name, 0, "ok", "", 1.0, {"rms_error": 0.01}, np.zeros(1), z, z, z, z, z, z, z, z,
                       np.zeros((1, 1)), ["theta1"], {}, np.zeros(1, dtype=np.int64), np.zeros((1, 2)), 0.001, 1.0)

    (layout,) = plan([ep(a), ep(b)], {"s": load_arm("single_link")}, ["s"], None, ViewOptions())
    colours = [e.color for e in layout.episodes]
    assert len(set(colours)) == 2, colours

    class Run:
        meta = {"controllers": [a, b], "scenarios": []}

    site = _Site([Run()], [], Path("unused"))
    links = [site.ctrl_link(c, "") for c in (a, b)]
    assert links[0].split('"sw" style="background:')[1][:7] != links[1].split('"sw" style="background:')[1][:7]
