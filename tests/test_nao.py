"""The compiled model carries the reference figures (masses, CoMs, inertias, axes, limits)."""

import mujoco
import numpy as np
import pytest

from nao_mjx import nao

FACTS = nao.load_facts()


def _body(m, name):
    return m.body(name).id


def _joint(m, name):
    return m.joint(name).id


def test_whole_robot_mass_matches_reference(box_scene):
    m = box_scene.mj_model
    robot = m.body(nao.ROOT_BODY).id
    assert m.body_subtreemass[robot] == pytest.approx(FACTS["whole_robot_mass_kg"]
                                                      ["sum_of_V6_urdf_solids_kg"], abs=1e-6)


@pytest.mark.parametrize("solid", list(FACTS["masses"]))
def test_link_mass_com_inertia(box_scene, solid):
    m = box_scene.mj_model
    b = _body(m, solid)
    assert b >= 0, solid
    ref = FACTS["masses"][solid]
    assert m.body_mass[b] == pytest.approx(ref["mass_kg"], rel=1e-7)
    np.testing.assert_allclose(m.body_ipos[b], ref["com_m"], atol=1e-9)
    # MuJoCo stores principal moments + frame; rebuild the full tensor about the CoM.
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, m.body_iquat[b])
    rot = rot.reshape(3, 3)
    tensor = rot @ np.diag(m.body_inertia[b]) @ rot.T
    np.testing.assert_allclose(tensor, ref["inertia_kgm2"], atol=1e-9, rtol=1e-5)


def test_joint_order_axes_limits_offsets(box_scene):
    m = box_scene.mj_model
    assert m.njnt == 1 + nao.NUM_JOINTS + 1  # free base + 24 hinges + the box's slide joint
    qpos_order = sorted(nao.JOINT_NAMES, key=lambda n: m.jnt_qposadr[_joint(m, n)])
    assert tuple(qpos_order) == nao.JOINT_NAMES
    offsets = {link["to"]: link for link in FACTS["links_mm"]["offsets"]}
    for name in nao.JOINT_NAMES:
        j = _joint(m, name)
        assert m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_allclose(m.jnt_axis[j], FACTS["joint_axes"][name], atol=1e-6)
        ref = FACTS["joints"][name]
        np.testing.assert_allclose(m.jnt_range[j], [ref["min_rad"], ref["max_rad"]], atol=1e-9)
        assert m.jnt_limited[j]
        link = offsets[name]
        np.testing.assert_allclose(m.body_pos[m.jnt_bodyid[j]],
                                   np.array([link["x"], link["y"], link["z"]]) / 1000, atol=1e-9)
        np.testing.assert_allclose(m.body_quat[m.jnt_bodyid[j]], [1, 0, 0, 0])


def test_hip_yaw_pitch_axes_are_tilted(box_scene):
    m = box_scene.mj_model
    s = np.sqrt(0.5)
    np.testing.assert_allclose(m.jnt_axis[_joint(m, "LHipYawPitch")], [0, s, -s], atol=1e-6)
    np.testing.assert_allclose(m.jnt_axis[_joint(m, "RHipYawPitch")], [0, s, s], atol=1e-6)


def test_coupling_equality(box_scene):
    m = box_scene.mj_model
    assert m.neq == 1
    assert m.eq_type[0] == mujoco.mjtEq.mjEQ_JOINT
    assert m.eq_obj1id[0] == _joint(m, "RHipYawPitch")
    assert m.eq_obj2id[0] == _joint(m, "LHipYawPitch")
    np.testing.assert_allclose(m.eq_data[0, :5], [0, 1, 0, 0, 0])


def test_servos_match_motor_limits(box_scene):
    m = box_scene.mj_model
    assert m.nu == len(nao.ACTUATED_JOINTS) + 1 == 24  # 23 robot servos + the shake table
    table = box_scene.ids.object_actuator
    assert m.actuator(table).name == "box_drive"
    motors = FACTS["motors"]["per_joint"]
    for a in range(len(nao.ACTUATED_JOINTS)):
        joint = m.joint(int(m.actuator_trnid[a, 0])).name
        effort = motors[joint]["naoqi_urdf_max_torque_Nm"]
        np.testing.assert_allclose(m.actuator_forcerange[a], [-effort, effort])
        assert m.actuator_gainprm[a, 0] == pytest.approx(effort / nao.SERVO_SATURATION_RAD)
        ref = FACTS["joints"][joint]
        np.testing.assert_allclose(m.actuator_ctrlrange[a], [ref["min_rad"], ref["max_rad"]])


def test_zero_pose_heights_match_reference(floor_scene):
    """At the zero pose with the soles on the floor: hips 248.09, torso 333.09, top ~574 mm."""
    m = floor_scene.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    mujoco.mj_kinematics(m, d)
    sole = d.site_xpos[floor_scene.ids.sites["foot_L"], 2]
    derived = FACTS["dimensions_mm"]["derived_heights_zero_pose_mm"]
    ids = floor_scene.ids.sites
    torso_z = (d.site_xpos[ids["torso"], 2] - sole) * 1000
    hip_z = (d.site_xpos[ids["hips"], 2] - sole) * 1000
    assert torso_z == pytest.approx(derived["torso_origin_above_sole"], abs=0.01)
    assert hip_z == pytest.approx(derived["hip_joints_above_sole"], abs=0.01)
    top = (d.site_xpos[ids["head"], 2] - sole) * 1000
    assert top == pytest.approx(FACTS["dimensions_mm"]["height_mm"], abs=5.0)


def test_all_contacts_are_explicit_pairs(box_scene, ball_scene):
    for scene in (box_scene, ball_scene):
        m = scene.mj_model
        assert not m.geom_contype.any() and not m.geom_conaffinity.any()
        robot = set(scene.ids.robot_geoms.tolist())
        floor, obj = scene.ids.floor_geom, scene.ids.object_geom
        pairs = {tuple(sorted(p)) for p in zip(m.pair_geom1, m.pair_geom2)}
        expected = {tuple(sorted((g, floor))) for g in robot}
        expected |= {tuple(sorted((g, obj))) for g in robot}
        if scene.object == "ball":
            expected.add(tuple(sorted((obj, floor))))
        assert pairs == expected
        # Collision geoms are primitives MJX collides natively.
        allowed = {mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_SPHERE,
                   mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_PLANE}
        assert {int(m.geom_type[g]) for g in robot} <= {int(t) for t in allowed}


def test_sites_present(box_scene):
    for name in ("head", "hips", "hip_L", "hip_R", "buttock", "foot_L", "foot_R"):
        assert box_scene.ids.sites[name] >= 0, name
