"""The 7-joint leaderboard suite (flexbench/suites/leaderboard-seven-link.toml, docs/leaderboard.md):
the other arms' protocol on the Panda, its torque-sized ranges against the weakest motor, and its
training suite for robust tuning."""

from __future__ import annotations

import numpy as np

from flexbench.arm import load_arm
from flexbench.loading import load_suite
from flexbench.scores import NOMINAL, scenario_scale
from flexbench.tune.study import plan_tuning


def _sweeps(suite):
    """{family: {sweep name: [points]}} of a loaded suite (a sweep's points share the name before '[')."""
    out: dict[str, dict[str, list]] = {}
    for s in suite.scenarios:
        out.setdefault(s.family, {}).setdefault(s.name.split("[")[0], []).append(s)
    return out


def test_the_panda_board_has_the_two_link_boards_families_sweeps_and_controllers():
    seven, two = load_suite("leaderboard-seven-link"), load_suite("leaderboard-two-link")
    a, b = _sweeps(seven), _sweeps(two)
    # the same drive sweeps and one more: the Panda's own identified friction, scaled
    assert sorted(a["drive"]) == sorted([*b["drive"], "drive-panda-friction"])
    assert {f: sorted(v) for f, v in a.items()} == {f: sorted(v) for f, v in b.items()} | {"drive": sorted(a["drive"])}
    assert all(len(points) == 7 for f, sweeps in a.items() if f != NOMINAL for points in sweeps.values())
    assert [s.name for s in a[NOMINAL]["nominal"]] == ["nominal"]
    assert [c.name for c in seven.controllers] == [c.name for c in two.controllers]
    assert {s.model for s in seven.scenarios} == {"panda"}


def test_torque_sized_ranges_stay_below_the_weakest_motors_limit():
    suite = load_suite("leaderboard-seven-link")
    weakest = float(np.min(load_arm("panda").torque_limit))
    assert weakest == 12.0
    sized = [s for s in suite.scenarios if s.name.split("[")[0] in ("torque-noise", "pushes", "motor-friction")]
    assert len(sized) == 21
    for s in sized:
        values = (s.disturbance.torque_noise, s.disturbance.push_torque, *np.ravel(s.plant.rotor_friction or 0.0))
        assert 0.0 <= max(values) <= 0.4 * weakest, s.name
    # the nominal scenario's scale: |d| the norm of the move, the largest torque limit
    nominal = next(s for s in suite.scenarios if s.family == NOMINAL)
    scale = scenario_scale(nominal.to_dict(), 7)
    assert scale.displacement == np.linalg.norm([0.3, 0.2, -0.2, 0.3, 0.3, -0.3, 0.3])
    assert scale.torque_limit == 87.0


def test_robust_tuning_trains_on_eight_panda_draws_never_on_the_board():
    plan = plan_tuning("leaderboard-seven-link", trials=1)
    assert [s.name for s in plan.scenarios] == [f"train[draw={k}]" for k in range(8)]
    assert {s.model for s in plan.scenarios} == {"panda"}
    board = {s.name for s in load_suite("leaderboard-seven-link").scenarios}
    assert not board & {s.name for s in plan.scenarios}
    assert plan.objective.failure_cost == 0.05


def test_the_drive_family_is_sized_to_this_arm():
    """Torques as this board's other torque sweeps (the single link's fractions of the wrist's 12 N m); the
    Panda's identified sigmoid scaled by 1/4 to 4 at its third point exactly; a torsion bar stiffer than
    each joint's spring at every point (two springs in series of the same total compliance)."""
    from flexbench.drive import preset

    suite = load_suite("leaderboard-seven-link")
    drive = _sweeps(suite)["drive"]
    identified = np.asarray(preset("panda_friction")["sigmoid_phi1"])
    levels = [np.asarray(s.plant.sigmoid_phi1) for s in drive["drive-panda-friction"]]
    assert np.allclose(levels[2], identified, rtol=0, atol=0)
    assert np.allclose([lv / identified for lv in levels], np.array([0.25, 0.5, 1, 1.5, 2, 3, 4])[:, None], rtol=1e-3)
    for name in ("drive-stiction", "drive-coulomb-asymmetry", "drive-cogging", "drive-hysteresis"):
        for s in drive[name]:
            torques = [v for v in (s.plant.breakaway_torque, s.plant.rotor_friction_neg, s.plant.cogging_torque,
                                   s.plant.hysteresis_torque) if v is not None]
            assert torques and 0.0 < float(np.max(torques)) <= 3.6, s.name     # 30 % of 12 N m
    k = load_arm("panda").stiffness
    for s in drive["drive-two-springs"]:
        assert np.all(np.asarray(s.plant.torsion_stiffness) > k), s.name
