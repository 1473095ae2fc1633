"""Tests of flexbench.recording: write episodes to an .rrd and read them back with rerun.chunk.RrdReader."""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections import defaultdict
from pathlib import Path

import mujoco
import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from flexbench import recording
from flexbench.errors import OutputError
from flexbench.harness import run_episode, runtime_for
from flexbench.measurement import MeasurementSpec
from flexbench.recording import entity_part, episode_path, open_viewer, write_recording
from flexbench.reference import ReferenceSpec
from flexbench.scenario import Scenario

SINGLE = Scenario(name="nominal", duration=0.3, reference=ReferenceSpec(t_m=0.2),
                  measurement=MeasurementSpec(("theta", "phi"), 1e-4))
# A name with a space (sanitized to "two_link") and the default measurement (theta only), with
# which pd-gravity fails at reset: an error episode with 0 samples.
TWO = Scenario(name="two link", model="two_link", duration=0.2, reference=ReferenceSpec(t_m=0.15))
TWO_ROOT = "/two_link"


# --------------------------------------------------------------------------------------------------
# Reading back
# --------------------------------------------------------------------------------------------------


class Rrd:
    """The chunks of one .rrd, grouped by entity path (with the leading "/")."""

    def __init__(self, path: Path) -> None:
        self.reader = RrdReader(path)
        self.temporal: dict[str, list[pa.RecordBatch]] = defaultdict(list)
        self.static: dict[str, list[pa.RecordBatch]] = defaultdict(list)
        for c in self.reader.stream().to_chunks():
            (self.static if c.is_static else self.temporal)[c.entity_path].append(c.to_record_batch())

    @property
    def entities(self) -> set[str]:
        return set(self.temporal) | set(self.static)

    def times(self, entity: str) -> np.ndarray:
        """sim_time of every row (ns, int64), in row order."""
        rbs = self.temporal[entity]
        return np.concatenate([rb.column("sim_time").cast(pa.int64()).to_numpy() for rb in rbs])

    def values(self, entity: str, column: str = "Scalars:scalars") -> np.ndarray:
        """A temporal data column as (rows, k), sorted by sim_time."""
        rbs = self.temporal[entity]
        rows = [_flat(rb.column(column)).reshape(rb.num_rows, -1) for rb in rbs]
        out = np.concatenate(rows)
        return out[np.argsort(self.times(entity), kind="stable")]

    def sorted_times(self, entity: str) -> np.ndarray:
        return np.sort(self.times(entity))

    def static_value(self, entity: str, column: str):
        for rb in self.static[entity]:
            if column in rb.schema.names:
                return rb.column(column).to_pylist()[0]
        raise KeyError(f"{entity}: no static column {column}")


def _flat(col) -> np.ndarray:
    while pa.types.is_list(col.type) or pa.types.is_fixed_size_list(col.type) or pa.types.is_large_list(col.type):
        col = col.flatten()
    return col.to_numpy(zero_copy_only=False).astype(float)


def _ns(t: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(t) * 1e9).astype(np.int64)


# --------------------------------------------------------------------------------------------------
# Fixtures
# --------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def episodes():
    return {
        "pd": run_episode(SINGLE, "pd-gravity", seed=1),
        "rigid": run_episode(SINGLE, "rigid", seed=1),
        "stoch": run_episode(SINGLE, "stochastic", seed=1),
        "slow1": run_episode(TWO, "slow", seed=1),
        "slow2": run_episode(TWO, "slow", seed=2),
        "variant": run_episode(TWO, "rigid", seed=3, label="rigid:v1.0 fast"),
        "error": run_episode(TWO, "pd-gravity", seed=1),
    }


@pytest.fixture(scope="module")
def arms():
    return {SINGLE.name: runtime_for(SINGLE).plant_arm, TWO.name: runtime_for(TWO).plant_arm}


@pytest.fixture(scope="module")
def written(tmp_path_factory, episodes, arms):
    """One recording of all episodes; seed 2 of `slow` gets only the compact summary."""
    path = tmp_path_factory.mktemp("rec") / "suite.rrd"
    out = write_recording(path, "unit", list(episodes.values()), arms, full_series=lambda ep: ep.seed != 2)
    return out, Rrd(out)


def _path(ep) -> str:
    return episode_path(ep.scenario, ep.controller, ep.seed)


# --------------------------------------------------------------------------------------------------
# Names
# --------------------------------------------------------------------------------------------------


def test_entity_part_sanitizes():
    assert entity_part("pd-gravity") == "pd-gravity"
    assert entity_part("rigid:v1.0 fast") == "rigid_v1.0_fast"
    assert entity_part("a/b\\c!") == "a_b_c_"
    assert entity_part("") == "_"
    assert entity_part("..") == "__"
    assert episode_path("two link", "x:y", 3) == "/two_link/x_y/seed3"


def test_the_fixture_has_the_cases_we_need(episodes):
    assert episodes["error"].status == "error" and len(episodes["error"].t) == 0
    assert all(len(ep.t) > 0 for k, ep in episodes.items() if k != "error")
    assert {"theta_hat", "xi_hat", "P_diag"} <= set(episodes["stoch"].telemetry)
    assert episodes["stoch"].telemetry["P_diag"].shape[1] == 4 * episodes["stoch"].theta.shape[1]


# --------------------------------------------------------------------------------------------------
# File structure
# --------------------------------------------------------------------------------------------------


def test_one_recording_and_one_blueprint(written):
    path, rrd = written
    recs, bps = rrd.reader.recordings(), rrd.reader.blueprints()
    assert len(recs) == 1 and len(bps) == 1
    assert recs[0].application_id == "flexbench"
    assert not list(path.parent.glob("*.tmp")) and not list(path.parent.glob(".*"))


def test_recording_id_is_deterministic(tmp_path, episodes, arms):
    a = write_recording(tmp_path / "a.rrd", "suite-a", [episodes["pd"]], arms)
    b = write_recording(tmp_path / "b.rrd", "suite-a", [episodes["pd"]], arms)
    c = write_recording(tmp_path / "c.rrd", "suite-c", [episodes["pd"]], arms)
    ids = [RrdReader(p).recordings()[0].recording_id for p in (a, b, c)]
    assert ids[0] == ids[1] != ids[2]


def test_expected_entities(written, episodes, arms):
    _, rrd = written
    series = ["theta", "theta_d", "e", "tau", "phi", "spring_torque", "y", "summary"]
    for key in ("pd", "rigid", "stoch", "slow1", "variant"):
        ep = episodes[key]
        base = _path(ep)
        for s in series:
            assert f"{base}/{s}" in rrd.entities, (key, s)
        for name in ep.telemetry:
            assert f"{base}/telemetry/{entity_part(name)}" in rrd.temporal, (key, name)
        arm = arms[ep.scenario]
        for b in list(arm.link_bodies) + list(arm.rotor_bodies):
            assert f"{base}/arm/{arm.model.body(b).name}" in rrd.temporal, (key, b)
    assert episode_path("two link", "rigid:v1.0 fast", 3) == "/two_link/rigid_v1.0_fast/seed3"
    assert "/two_link/rigid_v1.0_fast/seed3/theta" in rrd.temporal
    for root in ("/nominal", TWO_ROOT):
        assert "ViewCoordinates:xyz" in rrd.static[root][0].schema.names
        assert f"{root}/summary" in rrd.static


def test_estimate_entities(written, episodes):
    _, rrd = written
    base = _path(episodes["stoch"])
    for name in ("theta_hat", "xi_hat"):
        for suffix in ("", "_upper", "_lower"):
            assert f"{base}/estimate/{name}{suffix}" in rrd.temporal
    base = _path(episodes["rigid"])   # P_diag has 2n entries: theta_hat, no xi_hat
    assert f"{base}/estimate/theta_hat" in rrd.temporal
    assert f"{base}/estimate/xi_hat" not in rrd.entities
    assert not any(e.startswith(_path(episodes["pd"]) + "/estimate") for e in rrd.entities)


# --------------------------------------------------------------------------------------------------
# Values
# --------------------------------------------------------------------------------------------------


def test_theta_samples_values_and_time(written, episodes):
    _, rrd = written
    for key in ("pd", "stoch", "slow1"):
        ep = episodes[key]
        ent = f"{_path(ep)}/theta"
        assert len(rrd.times(ent)) == len(ep.t)
        np.testing.assert_array_equal(rrd.sorted_times(ent), _ns(ep.t))
        np.testing.assert_allclose(rrd.sorted_times(ent) / 1e9, ep.t, rtol=0, atol=1e-9)
        np.testing.assert_allclose(rrd.values(ent), ep.theta, rtol=0, atol=1e-12)


def test_other_series_values(written, episodes):
    _, rrd = written
    ep = episodes["slow1"]
    base = _path(ep)
    for name, expected in (("theta_d", ep.theta_d), ("e", ep.theta - ep.theta_d), ("tau", ep.tau),
                           ("phi", ep.phi), ("spring_torque", ep.spring_torque), ("y", ep.y)):
        np.testing.assert_allclose(rrd.values(f"{base}/{name}"), expected, rtol=0, atol=1e-12, err_msg=name)
    for name, arr in ep.telemetry.items():
        np.testing.assert_allclose(rrd.values(f"{base}/telemetry/{name}"), arr, rtol=0, atol=1e-12)


def test_series_names_one_per_component(written, episodes):
    _, rrd = written
    ep = episodes["slow1"]
    n = ep.theta.shape[1]
    names = rrd.static_value(f"{_path(ep)}/theta", "SeriesLines:names")
    assert len(names) == n == 2
    assert names[0].startswith("theta1") and names[1].startswith("theta2") and "slow" in names[0]
    y_names = rrd.static_value(f"{_path(ep)}/y", "SeriesLines:names")
    assert [s.split()[0] for s in y_names] == list(ep.y_labels)


def test_estimate_bands(written, episodes):
    _, rrd = written
    ep = episodes["stoch"]
    n = ep.theta.shape[1]
    base = f"{_path(ep)}/estimate"
    P = ep.telemetry["P_diag"]
    th, s_th = ep.telemetry["theta_hat"], 2 * np.sqrt(P[:, :n])
    xi, s_xi = ep.telemetry["xi_hat"], 2 * np.sqrt(P[:, 2 * n:3 * n])
    np.testing.assert_allclose(rrd.values(f"{base}/theta_hat"), th, atol=1e-12)
    np.testing.assert_allclose(rrd.values(f"{base}/theta_hat_upper"), th + s_th, atol=1e-12)
    np.testing.assert_allclose(rrd.values(f"{base}/theta_hat_lower"), th - s_th, atol=1e-12)
    np.testing.assert_allclose(rrd.values(f"{base}/xi_hat_upper"), xi + s_xi, atol=1e-12)
    np.testing.assert_allclose(rrd.values(f"{base}/xi_hat_lower"), xi - s_xi, atol=1e-12)


def test_summary_text(written, episodes):
    _, rrd = written
    ep = episodes["pd"]
    text = rrd.static_value(f"{_path(ep)}/summary", "TextDocument:text")[0]
    assert "status **ok**" in text and "rms_error" in text and "full-rate" in text
    text = rrd.static_value(f"{TWO_ROOT}/summary", "TextDocument:text")[0]
    assert "slow" in text and "rigid:v1.0 fast" in text and "error" in text


def test_decimation(tmp_path, episodes, arms):
    ep = episodes["rigid"]
    rrd = Rrd(write_recording(tmp_path / "d.rrd", "dec", [ep], arms, decimate=7))
    ent = f"{_path(ep)}/theta"
    assert len(rrd.times(ent)) == math.ceil(len(ep.t) / 7)
    np.testing.assert_allclose(rrd.values(ent), ep.theta[::7], atol=1e-12)
    np.testing.assert_array_equal(rrd.sorted_times(ent), _ns(ep.t[::7]))
    assert "metrics" in rrd.static_value(f"{_path(ep)}/summary", "TextDocument:text")[0].lower()


def test_bad_arguments(tmp_path, episodes, arms):
    with pytest.raises(ValueError, match="decimate"):
        write_recording(tmp_path / "x.rrd", "s", [episodes["pd"]], arms, decimate=0)
    with pytest.raises(ValueError, match="arm_rate_hz"):
        write_recording(tmp_path / "x.rrd", "s", [episodes["pd"]], arms, arm_rate_hz=0)
    with pytest.raises(ValueError, match="no ArmModel"):
        write_recording(tmp_path / "x.rrd", "s", [episodes["pd"]], {})
    with pytest.raises(ValueError, match="nq"):
        write_recording(tmp_path / "x.rrd", "s", [episodes["pd"]], {SINGLE.name: arms[TWO.name]})
    assert not list(tmp_path.iterdir())


# --------------------------------------------------------------------------------------------------
# 3D arm
# --------------------------------------------------------------------------------------------------


def test_arm_transforms_match_forward_kinematics(written, episodes, arms):
    _, rrd = written
    ep, arm = episodes["slow1"], arms[TWO.name]
    stride = round(1 / (50.0 * ep.dt))
    idx = np.arange(0, len(ep.t), stride)
    m, d = arm.model, mujoco.MjData(arm.model)
    b = int(arm.link_bodies[1])
    ent = f"{_path(ep)}/arm/{m.body(b).name}"
    assert len(rrd.times(ent)) == math.ceil(len(ep.t) / stride)
    np.testing.assert_array_equal(rrd.sorted_times(ent), _ns(ep.t[idx]))
    trans = rrd.values(ent, "Transform3D:translation")
    quat = rrd.values(ent, "Transform3D:quaternion")
    for k, i in enumerate(idx):
        d.qpos[:] = ep.qpos[i]
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(trans[k], d.xpos[b], atol=1e-6)
        w, x, y, z = d.xquat[b]
        np.testing.assert_allclose(quat[k], [x, y, z, w], atol=1e-6)   # Rerun is xyzw


def test_arm_rate(tmp_path, episodes, arms):
    ep, arm = episodes["rigid"], arms[SINGLE.name]
    rrd = Rrd(write_recording(tmp_path / "r.rrd", "rate", [ep], arms, arm_rate_hz=125.0))
    ent = f"{_path(ep)}/arm/{arm.model.body(int(arm.link_bodies[0])).name}"
    assert len(rrd.times(ent)) == math.ceil(len(ep.t) / 8)   # 1 kHz / 125 Hz


def _rot(q_xyzw) -> np.ndarray:
    x, y, z, w = q_xyzw
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.array([w, x, y, z]))
    return R.reshape(3, 3)


def test_static_geometry_and_offsets(written, episodes, arms):
    _, rrd = written
    arm = arms[TWO.name]
    m = arm.model
    base = _path(episodes["slow1"])
    link1 = m.body(int(arm.link_bodies[0])).name
    # The capsule of link 1 hangs from the joint (origin) to the elbow along -z, like its MJCF fromto.
    (cap,) = [e for e in rrd.static if e.startswith(f"{base}/arm/{link1}/")]
    length = rrd.static_value(cap, "Capsules3D:lengths")[0]
    start = np.array(rrd.static_value(cap, "Capsules3D:translations")[0])
    end = start + _rot(rrd.static_value(cap, "Capsules3D:quaternions")[0]) @ [0, 0, length]
    elbow = m.body_pos[arm.link_bodies[1]]
    ends = sorted([tuple(np.round(start, 9)), tuple(np.round(end, 9))])
    np.testing.assert_allclose(ends, sorted([(0.0, 0.0, 0.0), tuple(elbow)]), atol=1e-7)
    rotor1 = m.body(int(arm.rotor_bodies[0])).name
    (cyl,) = [e for e in rrd.static if e.startswith(f"{base}/arm/{rotor1}/")]
    assert "Cylinders3D:lengths" in rrd.static[cyl][0].schema.names
    # Arms of different controllers sit side by side along +y; a summary-only episode has no arm.
    y = {k: rrd.static_value(f"{_path(episodes[k])}/arm", "Transform3D:translation")[0][1]
         for k in ("slow1", "variant")}
    assert y["slow1"] == 0.0 and y["variant"] > 0.5
    ys = {rrd.static_value(f"{_path(episodes[k])}/arm", "Transform3D:translation")[0][1]
          for k in ("pd", "rigid", "stoch")}
    assert len(ys) == 3


def test_payload_sphere(tmp_path):
    from flexbench.arm import ArmOverrides
    sc = Scenario(name="payload", duration=0.05, reference=ReferenceSpec(t_m=0.04),
                  plant=ArmOverrides(payload=0.5))
    ep = run_episode(sc, "rigid", seed=0)
    rrd = Rrd(write_recording(tmp_path / "p.rrd", "p", [ep], {sc.name: runtime_for(sc).plant_arm}))
    base = _path(ep)
    assert f"{base}/arm/payload" in rrd.temporal
    (sph,) = [e for e in rrd.static if e.startswith(f"{base}/arm/payload/")]
    assert "Ellipsoids3D:half_sizes" in rrd.static[sph][0].schema.names


# --------------------------------------------------------------------------------------------------
# Summary-only and empty episodes
# --------------------------------------------------------------------------------------------------


def test_full_series_false_logs_only_the_summary(written, episodes):
    _, rrd = written
    ep = episodes["slow2"]
    base = _path(ep)
    mine = {e for e in rrd.entities if e.startswith(base + "/")}
    assert mine == {f"{base}/e", f"{base}/summary"}
    assert len(rrd.times(f"{base}/e")) == math.ceil(len(ep.t) / 50)
    np.testing.assert_allclose(rrd.values(f"{base}/e"), ep.e[::50], atol=1e-12)


def test_error_episode_has_only_its_summary(written, episodes):
    _, rrd = written
    ep = episodes["error"]
    base = _path(ep)
    assert {e for e in rrd.entities if e.startswith(base + "/")} == {f"{base}/summary"}
    text = rrd.static_value(f"{base}/summary", "TextDocument:text")[0]
    assert "error" in text and "controller reset failed" in text


def test_only_empty_episodes_and_no_episodes(tmp_path, episodes):
    rrd = Rrd(write_recording(tmp_path / "e.rrd", "empty", [episodes["error"]], {}))
    assert len(rrd.reader.recordings()) == 1 and not rrd.temporal
    rrd = Rrd(write_recording(tmp_path / "n.rrd", "none", [], {}))
    assert len(rrd.reader.recordings()) == 1 and len(rrd.reader.blueprints()) == 1


# --------------------------------------------------------------------------------------------------
# Blueprint
# --------------------------------------------------------------------------------------------------


def _blueprint_rows(rrd: Rrd) -> dict[str, dict[str, list]]:
    out: dict[str, dict[str, list]] = defaultdict(dict)
    for c in rrd.reader.stream(store=rrd.reader.blueprints()[0]).to_chunks():
        rb = c.to_record_batch()
        for name in rb.schema.names:
            if ":" in name:
                out[c.entity_path][name] = rb.column(name).to_pylist()[-1]
    return out


def test_blueprint_tabs_and_views(written, episodes):
    _, rrd = written
    rows = _blueprint_rows(rrd)
    tabs = {r.get("ContainerBlueprint:display_name", [None])[0] for r in rows.values()} - {None}
    assert tabs == {"nominal", "two link"}
    views = {}
    for ent, r in rows.items():
        if "ViewBlueprint:display_name" in r:
            query = rows.get(f"{ent}/ViewContents", {}).get("ViewContents:query", [])
            views.setdefault(r["ViewBlueprint:space_origin"][0], {})[r["ViewBlueprint:display_name"][0]] = query
    nominal = views["/nominal"]
    assert {"arms", "theta and theta_d", "tracking error e", "motor torque tau", "estimates ±2σ"} <= set(nominal)
    for key in ("pd", "rigid", "stoch"):
        p = _path(episodes[key])
        assert f"+ {p}/theta" in nominal["theta and theta_d"]
        assert f"+ {p}/e" in nominal["tracking error e"]
        assert f"+ {p}/tau" in nominal["motor torque tau"]
        assert f"+ {p}/arm/**" in nominal["arms"]
    assert any(q.endswith("/theta_d") for q in nominal["theta and theta_d"])
    assert f"+ {_path(episodes['stoch'])}/estimate/**" in nominal["estimates ±2σ"]
    two = views[TWO_ROOT]
    assert f"+ {_path(episodes['slow2'])}/e" in two["tracking error e"]       # the summary-only seed
    assert not any(_path(episodes["slow2"]) in q for q in two["arms"] + two["theta and theta_d"])
    panels = [r for ent, r in rows.items() if ent in ("/blueprint_panel", "/selection_panel")]
    assert len(panels) == 2


# --------------------------------------------------------------------------------------------------
# Atomic writing and errors
# --------------------------------------------------------------------------------------------------


def test_overwrite_and_no_temp_files(tmp_path, episodes, arms):
    path = tmp_path / "out" / "run.rrd"      # a missing directory is created
    write_recording(path, "s", [episodes["pd"]], arms)
    first = path.stat().st_size
    write_recording(path, "s", [episodes["pd"], episodes["rigid"]], arms)
    assert path.stat().st_size > first
    assert [p.name for p in path.parent.iterdir()] == ["run.rrd"]


def test_failure_leaves_nothing_half_written(tmp_path, episodes, arms, monkeypatch):
    path = tmp_path / "run.rrd"
    write_recording(path, "s", [episodes["pd"]], arms)
    before = path.read_bytes()

    def boom(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(recording, "_log_arm", boom)
    with pytest.raises(RuntimeError, match="boom"):
        write_recording(path, "s", [episodes["pd"], episodes["rigid"]], arms)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["run.rrd"]


def test_unwritable_location_raises_output_error(tmp_path, episodes, arms):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    with pytest.raises(OutputError, match="cannot write"):
        write_recording(blocker / "run.rrd", "s", [episodes["pd"]], arms)


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root can write anywhere")
def test_read_only_directory_raises_output_error(tmp_path, episodes, arms):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(OutputError):
            write_recording(ro / "run.rrd", "s", [episodes["pd"]], arms)
    finally:
        ro.chmod(0o700)


# --------------------------------------------------------------------------------------------------
# Viewer
# --------------------------------------------------------------------------------------------------


def test_open_viewer_without_display(tmp_path, episodes, arms, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path = write_recording(tmp_path / "v.rrd", "s", [episodes["pd"]], arms)
    msg = open_viewer(path)
    assert msg == (f"no display available: open {path} with `rerun {path}` on a machine with a screen "
                   "(the file is kept)")
    assert path.is_file()
    assert open_viewer(tmp_path).startswith(f"no display available: open {path} ")


def test_open_viewer_with_display_spawns_rerun(tmp_path, episodes, arms, monkeypatch):
    path = write_recording(tmp_path / "v.rrd", "s", [episodes["pd"]], arms)
    calls = []

    class FakePopen:
        pid = 4242

        def __init__(self, cmd, **kwargs):
            calls.append((cmd, kwargs))

    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(recording.subprocess, "Popen", FakePopen)
    msg = open_viewer(tmp_path)
    (cmd, kwargs), = calls
    assert cmd[-1] == str(path) and ("rerun" in Path(cmd[0]).name or cmd[1:3] == ["-m", "rerun"])
    assert kwargs.get("start_new_session") is True
    assert "4242" in msg and path.is_file()


def test_open_viewer_errors(tmp_path):
    with pytest.raises(OutputError, match="no .rrd"):
        open_viewer(tmp_path)
    with pytest.raises(OutputError, match="not found"):
        open_viewer(tmp_path / "missing.rrd")


# --------------------------------------------------------------------------------------------------
# Speed
# --------------------------------------------------------------------------------------------------


def test_a_5s_episode_at_1khz_records_quickly(tmp_path, episodes, arms):
    """5000 samples (a tiled 0.3 s episode, 22 entities); the goal is well under 0.5 s, asserted loosely."""
    ep = episodes["stoch"]
    reps = math.ceil(5000 / len(ep.t))

    def tile(a):
        return np.concatenate([a] * reps)[:5000]

    long = dataclasses.replace(
        ep, t=np.arange(5000) * ep.dt, theta=tile(ep.theta), theta_d=tile(ep.theta_d), tau=tile(ep.tau),
        phi=tile(ep.phi), spring_torque=tile(ep.spring_torque), y=tile(ep.y), qpos=tile(ep.qpos),
        telemetry={k: tile(v) for k, v in ep.telemetry.items()})
    start = time.perf_counter()
    path = write_recording(tmp_path / "long.rrd", "speed", [long], arms)
    elapsed = time.perf_counter() - start
    assert len(Rrd(path).times(f"{_path(ep)}/theta")) == 5000
    assert elapsed < 2.0, f"recording a 5000-sample episode took {elapsed:.3f} s"
