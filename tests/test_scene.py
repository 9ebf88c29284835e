"""Scenes: object geometry at the requested height, clear errors, MJX compatibility."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from nao_mjx import scene as scene_lib
from nao_mjx import scene_spec
from nao_mjx.config import SceneConfig
from nao_mjx.fitness import world_map_fn

LO, HI = scene_lib.HEIGHT_RANGE_CM


@pytest.mark.parametrize("obj", scene_lib.OBJECTS)
@pytest.mark.parametrize("height_cm", [LO, (LO + HI) / 2, HI])
def test_object_top_at_height(obj, height_cm):
    scene = scene_lib.build_scene(obj, height_cm)
    m = scene.mj_model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    g = scene.ids.object_geom
    if obj == "box":
        top = d.geom_xpos[g, 2] + m.geom_size[g, 2]
        body = m.geom_bodyid[g]  # a block on one lateral slide joint (the shake drives it)
        assert m.body_jntnum[body] == 1
        assert m.jnt_type[m.body_jntadr[body]] == mujoco.mjtJoint.mjJNT_SLIDE
        np.testing.assert_allclose(m.jnt_axis[m.body_jntadr[body]], [0, 1, 0])
        np.testing.assert_allclose(m.geom_size[g, :2], np.array(
            [SceneConfig().box_depth_m, SceneConfig().box_width_m]) / 2)
    else:
        top = d.geom_xpos[g, 2] + m.geom_size[g, 0]
        bottom = d.geom_xpos[g, 2] - m.geom_size[g, 0]
        assert bottom == pytest.approx(0.0, abs=1e-9)  # resting on the floor
        assert m.jnt_type[m.body_jntadr[m.geom_bodyid[g]]] == mujoco.mjtJoint.mjJNT_FREE
    assert top == pytest.approx(height_cm / 100, abs=1e-9)


@pytest.mark.parametrize("obj,height,message", [
    ("chair", 15, "unknown object 'chair'"),
    ("box", LO - 0.5, "outside the accepted range"),
    ("ball", HI + 0.1, "outside the accepted range"),
    ("box", "tall", "must be a number"),
    ("box", float("nan"), "outside the accepted range"),
])
def test_bad_requests_raise_clear_errors(obj, height, message):
    with pytest.raises(scene_lib.SceneError, match=message):
        scene_lib.build_scene(obj, height)


def test_ball_rolls_free(ball_scene):
    m = ball_scene.mj_model
    assert ball_scene.ids.object_qpos >= 0
    d = mujoco.MjData(m)
    d.qpos[:] = scene_lib.standing_qpos(ball_scene, xy=(-0.6, 0.0))
    d.qvel[ball_scene.ids.object_dof] = 0.3  # push the ball along +x
    for _ in range(100):
        mujoco.mj_step(m, d)
    assert d.qpos[ball_scene.ids.object_qpos] > 0.02


@pytest.mark.parametrize("name", ["box_scene", "ball_scene"])
def test_mjx_batched_step_runs(name, request):
    scene = request.getfixturevalue(name)
    mx = scene.mjx_model
    qpos = scene_lib.standing_qpos(scene, xy=(-0.5, 0.0))
    data = mjx.make_data(scene.mj_model).replace(
        qpos=jnp.asarray(qpos, jnp.float32),
        ctrl=jnp.asarray(scene_lib.posture_ctrl(scene, qpos), jnp.float32))
    batch = jax.tree.map(lambda x: jnp.stack([x, x]), data)
    # Batched the way the fitness batches worlds: vmap on accelerators, lax.map on the CPU,
    # where a vmapped MJX step can deadlock XLA:CPU's pool (NOTES.md, "XLA:CPU deadlock").
    world_map = world_map_fn()
    step = jax.jit(lambda d: world_map(lambda _, x, __: mjx.step(mx, x), None,
                                       (d, jnp.zeros(2))))
    out = step(step(batch))
    assert out.qpos.shape == (2, scene.mj_model.nq)
    assert bool(jnp.all(jnp.isfinite(out.qpos)))
    np.testing.assert_allclose(out.time, 2 * scene.mj_model.opt.timestep, rtol=1e-6)


def test_ball_push_actuator_pushes_toward_the_hips(ball_scene):
    """ctrl of the ball's push motor is a force [N] along -x (the robot faces +x)."""
    m = ball_scene.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = scene_lib.standing_qpos(ball_scene, xy=(-0.6, 0.0))
    d.ctrl[:] = scene_lib.posture_ctrl(ball_scene, d.qpos)
    d.ctrl[ball_scene.ids.object_actuator] = 5.0
    for _ in range(50):
        mujoco.mj_step(m, d)
    assert d.qpos[ball_scene.ids.object_qpos] < -0.01


@pytest.mark.parametrize("name", ["box_scene", "ball_scene"])
def test_c_model_has_the_same_physics(name, request):
    """The MuJoCo C engine's model (no textures, with sensors) steps exactly as the scene's."""
    scene = request.getfixturevalue(name)
    a, b = scene.mj_model, scene.c_model
    assert b.nbuffer < a.nbuffer / 4  # a copy per variation world stays small
    qpos = scene_lib.standing_qpos(scene, xy=(-0.3, 0.0))
    da, db = mujoco.MjData(a), mujoco.MjData(b)
    for m, d in ((a, da), (b, db)):
        d.qpos[:] = qpos
        d.ctrl[:] = scene_lib.posture_ctrl(scene, qpos)
        for _ in range(200):
            mujoco.mj_step(m, d)
    np.testing.assert_array_equal(da.qpos, db.qpos)
    names = [b.sensor(i).name for i in range(b.nsensor)]
    assert names == [s[0] for s in scene_spec.C_SENSORS] + [scene_spec.SEAT_FORCE_SENSOR]


@pytest.mark.parametrize("name", ["box_scene", "ball_scene"])
def test_spec_exports_the_same_model(name, request):
    """The scene's MJCF export (``Scene.spec().to_xml()``, for MuJoCo's viewer or another tool)
    compiles to the model the engines run, array for array, to the 6 significant digits
    MuJoCo's MJCF writer prints (the export is for looking at, not for the runs)."""
    scene = request.getfixturevalue(name)
    for visual, sensors, model in ((True, False, scene.mj_model),
                                   (False, True, scene.c_model)):
        again = mujoco.MjModel.from_xml_string(scene.spec(visual=visual,
                                                          sensors=sensors).to_xml())
        for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_pos",
                      "jnt_axis", "jnt_range", "dof_armature", "dof_damping", "geom_size",
                      "geom_pos", "geom_quat", "actuator_gainprm", "actuator_biasprm",
                      "actuator_forcerange", "actuator_ctrlrange", "actuator_gear",
                      "pair_friction", "pair_geom1", "pair_geom2", "eq_data", "sensor_type",
                      "sensor_intprm", "opt.timestep"):
            a, b = model, again
            for part in field.split("."):
                a, b = getattr(a, part), getattr(b, part)
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6, err_msg=field)
        assert (again.nbody, again.ngeom, again.nu, again.npair, again.nsensor, again.ntex) == (
            model.nbody, model.ngeom, model.nu, model.npair, model.nsensor, model.ntex)
