"""Arm models: the MjSpec builder vs the shipped MJCF, the naming contract, parameter overrides and
the errors for bad models and bad overrides."""

from __future__ import annotations

import math
import re
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np
import pytest

from flexbench.arm import (ArmOverrides, JointParams, OVERRIDE_KEYS, build_chain, builtin_models,
                           compile_arm, load_arm, load_spec, model_path)
from flexbench.errors import ModelError

G = 9.8

SINGLE = [JointParams(link_mass=0.1, link_length=3.0, link_com=1.5, link_inertia=0.1 * 3.0**2 / 12,
                      link_damping=0.36, rotor_inertia=4.0, rotor_damping=1.5, rotor_mass=1.0,
                      eps=0.01, torque_limit=50.0)]
TWO = [JointParams(link_mass=1.0, link_length=1.0, link_com=0.5, link_inertia=1.0 / 12,
                   link_damping=0.2, rotor_inertia=1.0, rotor_damping=1.0, rotor_mass=2.0,
                   eps=0.01, torque_limit=100.0),
       JointParams(link_mass=0.5, link_length=0.8, link_com=0.4, link_inertia=0.5 * 0.8**2 / 12,
                   link_damping=0.1, rotor_inertia=0.3, rotor_damping=0.3, rotor_mass=1.0,
                   eps=0.01, torque_limit=50.0)]


def names(m, obj, count):
    return [mujoco.mj_id2name(m, obj, i) for i in range(count)]


def dof_of(m, joint):
    return m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)]


def qpos_of(m, joint):
    return m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)]


def full_m(m, d):
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return M


def forward_at(arm, theta, phi=None, theta_dot=None, phi_dot=None):
    m = arm.model
    d = mujoco.MjData(m)
    d.qpos[arm.theta_qpos] = theta
    d.qpos[arm.phi_qpos] = theta if phi is None else phi
    if theta_dot is not None:
        d.qvel[arm.theta_dof] = theta_dot
    if phi_dot is not None:
        d.qvel[arm.phi_dof] = phi_dot
    mujoco.mj_forward(m, d)
    return d


# --------------------------------------------------------------------------------------------------
# Builder vs shipped MJCF
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name,joints", [("single_link", SINGLE), ("two_link", TWO)])
def test_builder_matches_shipped_mjcf(name, joints):
    built = compile_arm(build_chain(joints), source="built")
    shipped = load_arm(name)
    mb, ms = built.model, shipped.model
    assert built.n == shipped.n == len(joints)
    for m in (mb, ms):
        assert m.nq == m.nv == 2 * len(joints)
    jn = names(ms, mujoco.mjtObj.mjOBJ_JOINT, ms.njnt)
    assert sorted(jn) == sorted(names(mb, mujoco.mjtObj.mjOBJ_JOINT, mb.njnt))
    db = np.array([dof_of(mb, j) for j in jn])
    ds = np.array([dof_of(ms, j) for j in jn])
    qb = np.array([qpos_of(mb, j) for j in jn])
    qs = np.array([qpos_of(ms, j) for j in jn])
    # static properties, matched by name
    for obj, count, attrs in [
        (mujoco.mjtObj.mjOBJ_BODY, ms.nbody, ("body_mass", "body_inertia", "body_ipos", "body_pos")),
        (mujoco.mjtObj.mjOBJ_TENDON, ms.ntendon, ("tendon_stiffness", "tendon_damping", "tendon_lengthspring")),
        (mujoco.mjtObj.mjOBJ_ACTUATOR, ms.nu, ("actuator_ctrlrange", "actuator_ctrllimited", "actuator_gear")),
        (mujoco.mjtObj.mjOBJ_SITE, ms.nsite, ("site_pos",)),
    ]:
        for nm in names(ms, obj, count):
            ib, i_s = mujoco.mj_name2id(mb, obj, nm), mujoco.mj_name2id(ms, obj, nm)
            assert ib >= 0, f"{nm} missing from the built model"
            for attr in attrs:
                np.testing.assert_allclose(getattr(mb, attr)[ib], getattr(ms, attr)[i_s], rtol=1e-14,
                                           atol=1e-15, err_msg=f"{attr} of {nm}")
    np.testing.assert_allclose(mb.dof_damping[db], ms.dof_damping[ds])
    np.testing.assert_allclose(mb.opt.gravity, ms.opt.gravity)
    assert mb.opt.timestep == ms.opt.timestep and mb.opt.integrator == ms.opt.integrator
    np.testing.assert_allclose(built.stiffness, shipped.stiffness)
    np.testing.assert_allclose(built.torque_limit, shipped.torque_limit)
    for key in ("eps", "link_mass", "link_length", "link_damping", "rotor_inertia", "rotor_damping",
                "torque_limit", "gravity", "payload"):
        np.testing.assert_allclose(built.params[key], shipped.params[key], rtol=1e-14, err_msg=key)
    # dynamics at random states
    dbd, dsd = mujoco.MjData(mb), mujoco.MjData(ms)
    rng = np.random.default_rng(11)
    for _ in range(10):
        q, v, u = rng.uniform(-3, 3, ms.nq), rng.uniform(-3, 3, ms.nv), rng.uniform(-40, 40, ms.nu)
        dbd.qpos[qb], dsd.qpos[qs] = q, q
        dbd.qvel[db], dsd.qvel[ds] = v, v
        dbd.ctrl[:], dsd.ctrl[:] = u, u
        mujoco.mj_forward(mb, dbd)
        mujoco.mj_forward(ms, dsd)
        np.testing.assert_allclose(full_m(mb, dbd)[np.ix_(db, db)], full_m(ms, dsd)[np.ix_(ds, ds)],
                                   atol=1e-12)
        np.testing.assert_allclose(dbd.qfrc_bias[db], dsd.qfrc_bias[ds], atol=1e-12)
        np.testing.assert_allclose(dbd.qfrc_passive[db], dsd.qfrc_passive[ds], atol=1e-12)
        np.testing.assert_allclose(dbd.qfrc_actuator[db], dsd.qfrc_actuator[ds], atol=1e-12)
        np.testing.assert_allclose(dbd.qacc[db], dsd.qacc[ds], atol=1e-9)


def test_single_link_rotor_mass_is_irrelevant():
    """The shipped single link's rotor has 1 kg on the world axis: a different rotor mass in the
    builder changes nothing in the dynamics."""
    import dataclasses
    a = compile_arm(build_chain(SINGLE))
    b = compile_arm(build_chain([dataclasses.replace(SINGLE[0], rotor_mass=7.0)]))
    for th, ph in [(0.3, 0.5), (2.0, -1.0)]:
        da, db = forward_at(a, th, ph, 0.4, -0.2), forward_at(b, th, ph, 0.4, -0.2)
        np.testing.assert_allclose(full_m(a.model, da), full_m(b.model, db), atol=1e-15)
        np.testing.assert_allclose(da.qfrc_bias, db.qfrc_bias, atol=1e-15)


@pytest.mark.parametrize("n", [1, 3, 5])
def test_chain_naming_contract(n):
    arm = load_arm(f"chain:{n}")
    m = arm.model
    assert arm.n == n and m.nq == m.nv == 2 * n and m.nu == n and m.ntendon == n
    assert arm.source == f"chain:{n}"
    for i in range(1, n + 1):
        for nm in (f"link{i}", f"rotor{i}"):
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, nm)
            assert j >= 0 and m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
            np.testing.assert_array_equal(m.jnt_axis[j], [0, 1, 0])
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, nm)
            assert b >= 0 and m.jnt_bodyid[j] == b
            parent = m.body_parentid[b]
            assert parent == (0 if i == 1 else mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"link{i - 1}"))
        assert m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"link{i}")] == arm.theta_dof[i - 1]
        assert m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"rotor{i}")] == arm.phi_dof[i - 1]
        a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"motor{i}")
        assert a == arm.actuators[i - 1]
        assert m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        assert m.actuator_trnid[a, 0] == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"rotor{i}")
        t = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, f"spring{i}")
        assert t == arm.tendons[i - 1]
        s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"tip{i}")
        assert s == arm.tip_sites[i - 1] and m.site_bodyid[s] == arm.link_bodies[i - 1]
    # the springs: L = phi_i - theta_i, stiffness 1/eps
    d = mujoco.MjData(m)
    rng = np.random.default_rng(n)
    d.qpos[:] = rng.uniform(-1, 1, m.nq)
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.ten_length[arm.tendons], d.qpos[arm.phi_qpos] - d.qpos[arm.theta_qpos],
                               atol=1e-15)
    np.testing.assert_allclose(arm.stiffness, 100.0)


def test_chain_bounds():
    with pytest.raises(ModelError, match="chain:0"):
        load_arm("chain:0")
    with pytest.raises(ModelError, match="chain:21"):
        load_arm("chain:21")
    with pytest.raises(ModelError):
        build_chain([])


def test_shipped_models_found_through_importlib_resources():
    for name in ("single_link", "two_link"):
        p = model_path(name)
        assert isinstance(p, Path) and p.is_file()
        entry = resources.files("flexbench.models") / f"{name}.xml"
        assert entry.is_file()
        assert Path(str(entry)).resolve() == p.resolve()
        assert load_arm(name).source == name
    models = builtin_models()
    assert {"single_link", "two_link", "chain:N"} <= set(models)
    assert all(isinstance(v, str) and v for v in models.values())
    # an explicit path works too
    assert load_arm(str(model_path("two_link"))).n == 2


# --------------------------------------------------------------------------------------------------
# Overrides
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("eps", [0.005, 0.02, 0.1])
def test_override_eps(eps):
    arm = load_arm("single_link", ArmOverrides(eps=eps))
    assert arm.stiffness == pytest.approx([1 / eps], rel=1e-15)
    assert arm.eps == pytest.approx([eps], rel=1e-15)
    d = forward_at(arm, 0.2, 0.25)
    assert d.qfrc_spring[arm.theta_dof[0]] == pytest.approx(0.05 / eps, rel=1e-12)


@pytest.mark.parametrize("mass", [0.05, 0.3])
def test_override_link_mass_single(mass):
    base, arm = load_arm("single_link"), load_arm("single_link", ArmOverrides(link_mass=mass))
    b = arm.link_bodies[0]
    s = mass / 0.1
    assert arm.model.body_mass[b] == pytest.approx(mass)
    np.testing.assert_allclose(arm.model.body_inertia[b], base.model.body_inertia[b] * s, rtol=1e-14)
    np.testing.assert_allclose(arm.model.body_ipos[b], base.model.body_ipos[b])
    d = forward_at(arm, math.pi / 2)
    assert d.qfrc_bias[arm.theta_dof[0]] == pytest.approx(mass * G * 3.0 / 2, rel=1e-12)
    assert full_m(arm.model, d)[arm.theta_dof[0], arm.theta_dof[0]] == pytest.approx(mass * 9 / 3, rel=1e-12)
    assert arm.params["link_mass"] == pytest.approx([mass])


@pytest.mark.parametrize("length", [1.5, 4.0])
def test_override_link_length_single(length):
    base, arm = load_arm("single_link"), load_arm("single_link", ArmOverrides(link_length=length))
    m, b = arm.model, arm.link_bodies[0]
    s = length / 3.0
    np.testing.assert_allclose(m.site_pos[arm.tip_sites[0]], [0, 0, -length], atol=1e-15)
    np.testing.assert_allclose(m.body_ipos[b], [0, 0, -length / 2], atol=1e-15)
    np.testing.assert_allclose(m.body_inertia[b], base.model.body_inertia[b] * s * s, rtol=1e-14)
    assert m.body_mass[b] == pytest.approx(0.1)
    d = forward_at(arm, math.pi / 2)
    assert d.qfrc_bias[arm.theta_dof[0]] == pytest.approx(0.1 * G * length / 2, rel=1e-12)  # m g l / 2
    assert full_m(m, d)[arm.theta_dof[0], arm.theta_dof[0]] == pytest.approx(0.1 * length**2 / 3, rel=1e-12)
    assert arm.params["link_length"] == pytest.approx([length])
    # the drawn capsule follows: it spans 0 .. -l along the link
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "link1")
    assert m.geom_size[g, 1] == pytest.approx(length / 2)
    np.testing.assert_allclose(m.geom_pos[g], [0, 0, -length / 2], atol=1e-15)


def _two_link_M11_at_zero(m1, l1, mr2, jm2, m2=0.5, c2=0.4, i2=0.5 * 0.8**2 / 12):
    """M[theta1, theta1] of the two-link arm at theta2 = 0 (rods, COM at l/2)."""
    return m1 * l1**2 / 3 + (m2 + mr2) * l1**2 + m2 * c2**2 + i2 + 2 * m2 * l1 * c2 + jm2


def test_override_link_length_two_link_moves_children():
    arm = load_arm("two_link", ArmOverrides(link_length=(2.0, 0.8)))
    m = arm.model
    for nm in ("link2", "rotor2"):
        np.testing.assert_allclose(m.body(nm).pos, [0, 0, -2.0], atol=1e-15)
    np.testing.assert_allclose(m.site_pos[arm.tip_sites], [[0, 0, -2.0], [0, 0, -0.8]], atol=1e-15)
    np.testing.assert_allclose(m.body_ipos[arm.link_bodies[0]], [0, 0, -1.0], atol=1e-15)
    np.testing.assert_allclose(m.body_inertia[arm.link_bodies[0], 1], 1.0 * 2.0**2 / 12, rtol=1e-14)
    np.testing.assert_allclose(m.body_ipos[arm.link_bodies[1]], [0, 0, -0.4], atol=1e-15)
    d = forward_at(arm, np.zeros(2))
    M = full_m(m, d)
    t1 = arm.theta_dof[0]
    assert M[t1, t1] == pytest.approx(_two_link_M11_at_zero(1.0, 2.0, 1.0, 0.3), rel=1e-12)
    d = forward_at(arm, np.array([math.pi / 2, 0.0]))
    # gravity on theta1 at theta1 = pi/2, theta2 = 0: g (m1 l1/2 + (m2 + mr2) l1 + m2 c2)
    assert d.qfrc_bias[t1] == pytest.approx(G * (1.0 * 1.0 + 1.5 * 2.0 + 0.5 * 0.4), rel=1e-12)


def test_override_link_mass_two_link_per_joint():
    base = load_arm("two_link")
    arm = load_arm("two_link", ArmOverrides(link_mass=(2.0, 0.25)))
    lb = arm.link_bodies
    np.testing.assert_allclose(arm.model.body_mass[lb], [2.0, 0.25])
    np.testing.assert_allclose(arm.model.body_inertia[lb], base.model.body_inertia[lb] * np.array([[2.0], [0.5]]),
                               rtol=1e-14)
    np.testing.assert_allclose(arm.model.body_mass[arm.rotor_bodies], base.model.body_mass[arm.rotor_bodies])


def test_override_damping():
    arm = load_arm("two_link", ArmOverrides(link_damping=(0.5, 0.0), rotor_damping=2.0))
    m = arm.model
    np.testing.assert_allclose(m.dof_damping[arm.theta_dof], [0.5, 0.0])
    np.testing.assert_allclose(m.dof_damping[arm.phi_dof], [2.0, 2.0])
    d = forward_at(arm, np.zeros(2), np.zeros(2), np.array([1.0, -2.0]), np.array([0.5, 3.0]))
    np.testing.assert_allclose(d.qfrc_damper[arm.theta_dof], [-0.5, 0.0], atol=1e-15)
    np.testing.assert_allclose(d.qfrc_damper[arm.phi_dof], [-1.0, -6.0], atol=1e-15)
    assert arm.params["link_damping"] == [0.5, 0.0] and arm.params["rotor_damping"] == [2.0, 2.0]


@pytest.mark.parametrize("j1,j2", [(2.0, 0.5), (0.6, 0.2)])
def test_override_rotor_inertia(j1, j2):
    base = load_arm("two_link")
    arm = load_arm("two_link", ArmOverrides(rotor_inertia=(j1, j2)))
    Mb = full_m(base.model, forward_at(base, np.array([0.3, 0.4])))
    M = full_m(arm.model, forward_at(arm, np.array([0.3, 0.4])))
    p1, p2, t1 = arm.phi_dof[0], arm.phi_dof[1], arm.theta_dof[0]
    assert M[p1, p1] == pytest.approx(j1) and M[p2, p2] == pytest.approx(j2)
    assert M[t1, p2] == pytest.approx(j2)  # the coupling follows the rotor inertia
    assert M[t1, t1] - Mb[t1, t1] == pytest.approx(j2 - 0.3, rel=1e-12)
    assert arm.params["rotor_inertia"] == pytest.approx([j1, j2])
    single = load_arm("single_link", ArmOverrides(rotor_inertia=1.25))
    Ms = full_m(single.model, forward_at(single, 0.0))
    assert Ms[single.phi_dof[0], single.phi_dof[0]] == pytest.approx(1.25)
    assert Ms[single.theta_dof[0], single.theta_dof[0]] == pytest.approx(0.3)


@pytest.mark.parametrize("model,value", [("single_link", 10.0), ("two_link", (1.0, 0.7)), ("chain:2", 0.5)])
def test_override_large_rotor_inertia(model, value):
    arm = load_arm(model, ArmOverrides(rotor_inertia=value))
    M = full_m(arm.model, forward_at(arm, np.zeros(arm.n)))
    want = np.broadcast_to(np.asarray(value, dtype=float), (arm.n,))
    np.testing.assert_allclose(M[arm.phi_dof, arm.phi_dof], want, rtol=1e-12)


@pytest.mark.parametrize("g", [0.0, 1.62, 9.81])
def test_override_gravity(g):
    arm = load_arm("single_link", ArmOverrides(gravity=g))
    np.testing.assert_allclose(arm.model.opt.gravity, [0, 0, -g])
    d = forward_at(arm, math.pi / 2)
    assert d.qfrc_bias[arm.theta_dof[0]] == pytest.approx(0.1 * g * 1.5, abs=1e-14)
    assert arm.params["gravity"] == pytest.approx(g)


def test_override_torque_limit():
    arm = load_arm("two_link", ArmOverrides(torque_limit=(20.0, 5.0)))
    np.testing.assert_allclose(arm.model.actuator_ctrlrange[arm.actuators], [[-20, 20], [-5, 5]])
    np.testing.assert_allclose(arm.torque_limit, [20.0, 5.0])
    assert all(arm.model.actuator_ctrllimited[arm.actuators])
    scalar = load_arm("two_link", ArmOverrides(torque_limit=7.0))
    np.testing.assert_allclose(scalar.torque_limit, [7.0, 7.0])


@pytest.mark.parametrize("model,mass", [("single_link", 0.5), ("single_link", 2.0), ("two_link", 0.5)])
def test_override_payload_body(model, mass):
    arm = load_arm(model, ArmOverrides(payload=mass))
    m = arm.model
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "payload")
    assert b >= 0
    assert m.body_mass[b] == pytest.approx(mass)
    assert m.body_parentid[b] == arm.link_bodies[-1]
    np.testing.assert_allclose(m.body_pos[b], m.site_pos[arm.tip_sites[-1]])
    assert arm.params["payload"] == pytest.approx(mass)
    assert mujoco.mj_name2id(load_arm(model, ArmOverrides(payload=0.0)).model, mujoco.mjtObj.mjOBJ_BODY,
                             "payload") == -1


@pytest.mark.parametrize("mass,length", [(0.5, None), (2.0, 1.5)])
def test_override_payload_gravity_torque_single(mass, length):
    arm = load_arm("single_link", ArmOverrides(payload=mass, link_length=length))
    l = 3.0 if length is None else length
    m = arm.model
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "payload")
    d = forward_at(arm, math.pi / 2)
    # the payload is a point mass at the tip: its COM is the tip site
    np.testing.assert_allclose(d.xipos[b], d.site_xpos[arm.tip_sites[0]], atol=1e-12)
    assert d.qfrc_bias[arm.theta_dof[0]] == pytest.approx(0.1 * G * l / 2 + mass * G * l, rel=1e-12)
    assert full_m(m, d)[0, 0] == pytest.approx(0.1 * l**2 / 3 + mass * l**2, rel=1e-9)


def test_override_payload_gravity_torque_two_link():
    arm = load_arm("two_link", ArmOverrides(payload=0.5))
    base = load_arm("two_link")
    q = np.array([0.7, 0.5])
    d, d0 = forward_at(arm, q), forward_at(base, q)
    # extra gravity torque of a point mass at the tip of link 2 (x = -l1 s1 - l2 s12)
    x_tip = 1.0 * math.sin(0.7) + 0.8 * math.sin(1.2)
    extra = np.array([0.5 * G * x_tip, 0.5 * G * 0.8 * math.sin(1.2)])
    np.testing.assert_allclose(d.qfrc_bias[arm.theta_dof] - d0.qfrc_bias[base.theta_dof], extra, rtol=1e-12)


def test_per_joint_tuple_vs_scalar():
    a = load_arm("two_link", ArmOverrides(eps=0.02))
    b = load_arm("two_link", ArmOverrides(eps=(0.02, 0.02)))
    c = load_arm("two_link", ArmOverrides(eps=(0.01, 0.04)))
    np.testing.assert_allclose(a.stiffness, [50, 50])
    np.testing.assert_allclose(b.stiffness, a.stiffness)
    np.testing.assert_allclose(c.stiffness, [100, 25])
    assert ArmOverrides(eps=[0.01, 0.04]).eps == (0.01, 0.04)  # lists become tuples
    fm = ArmOverrides.from_mapping({"eps": [0.01, 0.04], "gravity": 3})
    assert fm.eps == (0.01, 0.04) and fm.gravity == 3.0
    np.testing.assert_allclose(load_arm("two_link", fm).stiffness, [100, 25])


@pytest.mark.parametrize("key", ["eps", "link_mass", "link_length", "link_damping", "rotor_inertia",
                                 "rotor_damping", "torque_limit"])
@pytest.mark.parametrize("values", [(1.0,), (1.0, 1.0, 1.0)])
def test_wrong_tuple_length(key, values):
    with pytest.raises(ModelError) as e:
        load_arm("two_link", ArmOverrides(**{key: values}))
    msg = str(e.value)
    assert key in msg and str(len(values)) in msg and "2 joints" in msg


INVALID = [("eps", 0.0), ("eps", -0.01), ("eps", math.nan), ("eps", math.inf), ("eps", True),
           ("eps", "0.01"), ("eps", (0.01, -1.0)), ("eps", ()), ("link_mass", 0.0),
           ("link_length", -1.0), ("link_damping", -0.1), ("rotor_damping", -1e-9),
           ("rotor_inertia", 0.0), ("torque_limit", -5.0), ("link_mass", (1.0, "x")),
           ("gravity", -9.8), ("gravity", math.nan), ("gravity", False), ("payload", -1.0),
           ("payload", "heavy"), ("payload", (1.0,)), ("link_damping", (0.1, math.nan))]


@pytest.mark.parametrize("key,value", INVALID, ids=[f"{k}={v!r}" for k, v in INVALID])
def test_invalid_override_values(key, value):
    with pytest.raises(ModelError) as e:
        ArmOverrides(**{key: value})
    msg = str(e.value)
    assert f"override {key}" in msg
    assert "\n" not in msg


@pytest.mark.parametrize("key,value", [("link_damping", 0.0), ("rotor_damping", 0.0), ("gravity", 0.0),
                                       ("payload", 0.0), ("eps", 1e-6), ("eps", 1)])
def test_valid_boundary_override_values(key, value):
    ov = ArmOverrides(**{key: value})
    assert getattr(ov, key) == float(value)
    load_arm("single_link", ov)


def test_from_mapping_unknown_key():
    with pytest.raises(ModelError) as e:
        ArmOverrides.from_mapping({"epsilon": 0.01}, where="scenario.toml [plant]")
    msg = str(e.value)
    assert "scenario.toml [plant]" in msg and "'epsilon'" in msg
    for k in OVERRIDE_KEYS:
        assert k in msg


def test_overrides_do_not_touch_other_parameters():
    base = load_arm("two_link")
    arm = load_arm("two_link", ArmOverrides(eps=0.02))
    for attr in ("body_mass", "body_inertia", "body_ipos", "body_pos", "dof_damping", "actuator_ctrlrange"):
        np.testing.assert_array_equal(getattr(arm.model, attr), getattr(base.model, attr), err_msg=attr)


# --------------------------------------------------------------------------------------------------
# Bad models
# --------------------------------------------------------------------------------------------------


def _single_src() -> str:
    return model_path("single_link").read_text()


BAD_MODELS = {
    "malformed": (lambda s: s.replace("</worldbody>", "</worldbdy>"), "malformed"),
    "not_xml": (lambda s: "this is not MJCF", "malformed"),
    "empty": (lambda s: "", "malformed"),
    "no_rotor1_joint": (lambda s: re.sub(r'<joint name="rotor1"[^>]*/>', "", s), "joint 'rotor1'"),
    "no_spring1_tendon": (lambda s: s.replace('name="spring1"', 'name="spring_one"'), "tendon 'spring1'"),
    "no_motor1": (lambda s: s.replace('name="motor1"', 'name="drive"'), "motor1"),
    "actuator_on_link": (lambda s: s.replace('<motor name="motor1" joint="rotor1"',
                                             '<motor name="motor1" joint="link1"'), "motor1"),
    "tendon_coef_2": (lambda s: s.replace('<joint joint="link1" coef="-1"/>',
                                          '<joint joint="link1" coef="-2"/>'), "spring1"),
    "tendon_sign_flipped": (lambda s: s.replace('<joint joint="rotor1" coef="1"/>', '<joint joint="rotor1" coef="-1"/>')
                            .replace('<joint joint="link1" coef="-1"/>', '<joint joint="link1" coef="1"/>'),
                            "spring1"),
    "tendon_rest_length": (lambda s: s.replace('springlength="0"', 'springlength="0.2"'), "spring1"),
    "tendon_no_stiffness": (lambda s: s.replace('stiffness="100"', 'stiffness="0"'), "spring1"),
    "slide_joint": (lambda s: s.replace('<joint name="link1" type="hinge"', '<joint name="link1" type="slide"'),
                    "hinge"),
    "unknown_joint_ref": (lambda s: s.replace('<joint joint="link1" coef="-1"/>',
                                              '<joint joint="linkX" coef="-1"/>'), "linkX"),
}


@pytest.mark.parametrize("case", list(BAD_MODELS))
def test_bad_model_file(tmp_path, case):
    edit, needle = BAD_MODELS[case]
    src = _single_src()
    text = edit(src)
    assert text != src
    path = tmp_path / f"{case}.xml"
    path.write_text(text)
    with pytest.raises(ModelError) as e:
        load_arm(str(path))
    msg = str(e.value)
    assert "\n" not in msg
    assert str(path) in msg
    assert needle in msg


def test_bad_two_link_file(tmp_path):
    src = model_path("two_link").read_text()
    path = tmp_path / "two.xml"
    path.write_text(src.replace('<motor name="motor2" joint="rotor2"', '<motor name="motor2" joint="rotor1"'))
    with pytest.raises(ModelError, match=r"motor2.*rotor2"):
        load_arm(str(path))
    path.write_text(re.sub(r'<fixed name="spring2".*?</fixed>', "", src, flags=re.S))
    with pytest.raises(ModelError, match="spring2") as e:
        load_arm(str(path))
    assert str(path) in str(e.value)


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere" / "arm.xml"
    with pytest.raises(ModelError) as e:
        load_arm(str(path))
    assert str(path) in str(e.value) and "not found" in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("name", ["three_link", "single-link", "SINGLE_LINK"])
def test_unknown_model_name(name):
    with pytest.raises(ModelError) as e:
        load_arm(name)
    msg = str(e.value)
    assert repr(name) in msg
    for allowed in ("single_link", "two_link", "chain:N"):
        assert allowed in msg
    assert "\n" not in msg


def test_shipped_model_loads_unchanged_from_a_copy(tmp_path):
    """Control for the bad-model tests: an unmodified copy in tmp_path loads fine."""
    path = tmp_path / "copy.xml"
    path.write_text(_single_src())
    arm = load_arm(str(path))
    assert arm.n == 1 and arm.source == str(path)


@pytest.mark.parametrize("field,value", [("link_mass", 0.0), ("eps", -1.0), ("link_damping", -0.1),
                                         ("torque_limit", math.inf), ("link_com", math.nan)])
def test_joint_params_validation(field, value):
    import dataclasses
    with pytest.raises(ModelError, match=field):
        dataclasses.replace(SINGLE[0], **{field: value})


@pytest.mark.parametrize("model, overrides, skips_solver", [
    ("single_link", ArmOverrides(), True),
    ("two_link", ArmOverrides(payload=0.3), True),
    ("chain:3", ArmOverrides(), True),
    ("single_link", ArmOverrides(actuator_lag=0.002), True),
    ("single_link", ArmOverrides(link_friction=0.02, rotor_friction=0.01), False),   # frictionloss rows
])
def test_idle_stages_are_skipped_with_the_same_physics_bit_for_bit(model, overrides, skips_solver):
    arm = load_arm(model, overrides)
    plain = arm.spec_copy().compile()                 # the same model with every stage on
    contact, solver = int(mujoco.mjtDisableBit.mjDSBL_CONTACT), int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    assert arm.model.opt.disableflags & contact
    assert bool(arm.model.opt.disableflags & solver) == skips_solver
    assert not plain.opt.disableflags & (contact | solver)
    rng = np.random.default_rng(3)
    u = rng.normal(scale=20.0, size=(600, arm.model.nu))
    out = []
    for m in (arm.model, plain):
        d = mujoco.MjData(m)
        d.qvel[:] = 0.5
        for row in u:
            d.ctrl[:] = row
            mujoco.mj_step(m, d)
        out.append(np.concatenate([d.qpos, d.qvel, d.act]))
    np.testing.assert_array_equal(out[0], out[1])


def test_a_model_whose_geoms_collide_keeps_collision_detection():
    spec = load_spec("single_link")
    spec.geom("link1").contype = 1
    spec.geom("rotor1").conaffinity = 1
    arm = compile_arm(spec)
    assert not arm.model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    assert not arm.model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
