"""Height discovery: the lowering motion finds the object's top, in MJX and in MuJoCo C."""

import numpy as np
import pytest

from nao_mjx import discover as discover_lib
from nao_mjx import motion
from nao_mjx import nao
from nao_mjx import scene as scene_lib
from nao_mjx.config import DiscoveryConfig

LO, HI = scene_lib.HEIGHT_RANGE_CM
HEIGHTS = (LO, 0.5 * (LO + HI), HI)  # both ends and the middle of the accepted range
TOLERANCE_CM = 0.5


@pytest.fixture(scope="session", params=("box", "ball"))
def discovered(request):
    """(scenes, MJX results of one batched call, MuJoCo C results) for one object."""
    scenes = [scene_lib.build_scene(request.param, h) for h in HEIGHTS]
    mjx_results = discover_lib.discover_batch(scenes, check=False)
    c_results = [discover_lib.discover_c(s, check=False)[0] for s in scenes]
    return scenes, mjx_results, c_results


def test_discovered_height_within_5mm_and_robot_up(discovered):
    scenes, results, _ = discovered
    for scene, r in zip(scenes, results):
        assert r.touched and not r.fallen, (scene.object, scene.height_cm)
        assert r.true_height_cm == scene.height_cm
        assert abs(r.error_cm) < TOLERANCE_CM, (scene.object, scene.height_cm, r.height_cm)
        assert r.check() is r  # no error raised
        # The robot ends crouched on its feet: hips above the floor, head well up.
        hips_z = _site_z(scene, r.qpos, "hips")
        assert hips_z > 0.08 and _site_z(scene, r.qpos, "head") > 0.25


def test_mujoco_c_agrees_with_mjx(discovered):
    _, results, c_results = discovered
    for r, c in zip(results, c_results):
        assert c.engine == "mujoco" and r.engine == "mjx"
        assert c.touched and not c.fallen
        assert abs(c.height_cm - r.height_cm) < TOLERANCE_CM
        assert abs(c.contact_time_s - r.contact_time_s) < 0.05


def test_higher_objects_are_touched_earlier(discovered):
    _, results, _ = discovered
    times = [r.contact_time_s for r in results]
    assert times[0] > times[1] > times[2]


def test_initial_sitting_pose_is_the_held_crouch(discovered):
    _, results, _ = discovered
    index = {n: i for i, n in enumerate(nao.JOINT_NAMES)}
    for r in results:
        assert r.joints.shape == (nao.NUM_JOINTS,)
        knee, hip = r.joints[index["LKneePitch"]], r.joints[index["LHipPitch"]]
        assert knee > np.deg2rad(30) and hip < -np.deg2rad(20)
        assert 0.0 < r.phase <= 1.0


def test_absent_object_is_a_clear_error(floor_scene):
    result = discover_lib.discover_c(floor_scene, check=False)[0]
    assert not result.touched and np.isnan(result.height_cm)
    with pytest.raises(motion.DiscoveryError, match="touched nothing"):
        result.check()
    with pytest.raises(motion.DiscoveryError, match="without an object"):
        discover_lib.discover_c(floor_scene)


def test_fall_is_a_clear_error():
    r = motion.Discovery("box", 15.0, 15.0, True, True, 2.0, 0.5, np.zeros(24),
                               np.zeros(7), "mjx")
    with pytest.raises(motion.DiscoveryError, match="fell"):
        r.check()


def test_path_keeps_the_com_over_the_soles_and_joints_in_limits():
    cfg = DiscoveryConfig()
    path = motion.motion_path(cfg)
    assert path.shape == (cfg.path_points, nao.NUM_JOINTS)
    lo = np.array([nao.joint_limits_rad(n)[0] for n in nao.JOINT_NAMES])
    hi = np.array([nao.joint_limits_rad(n)[1] for n in nao.JOINT_NAMES])
    assert np.all(path >= lo - 1e-9) and np.all(path <= hi + 1e-9)
    kin = motion._Kinematics()
    com = np.array([kin.com_x(q) for q in path])  # relative to the ankles [m]
    # Soles' pressure points span x -30..+70 mm around the ankle (reference sheet).
    assert np.all(com > -0.030) and np.all(com < 0.070)
    index = {n: i for i, n in enumerate(nao.JOINT_NAMES)}
    knee = path[:, index["LKneePitch"]]
    assert np.all(np.diff(knee) > 0)  # a monotone lowering motion
    np.testing.assert_array_equal(path[:, index["LKneePitch"]], path[:, index["RKneePitch"]])


def _site_z(scene, qpos, name):
    import mujoco

    d = mujoco.MjData(scene.mj_model)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(scene.mj_model, d)
    return float(d.site_xpos[scene.ids.sites[name], 2])
