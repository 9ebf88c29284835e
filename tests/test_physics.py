"""Physical sanity: NAO stands in MuJoCo C and MJX alike; dropped onto a box it sits on it."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from nao_mjx import genome as genome_lib
from nao_mjx import scene as scene_lib

STAND_S = 3.0
SAMPLE_EVERY = 25  # steps between recorded samples (0.1 s at dt 4 ms)


def _torso_samples(scene, data):
    ids = scene.ids
    return (data.xpos[ids.torso_body, 2], data.xmat[ids.torso_body].reshape(3, 3)[2, 2],
            data.site_xpos[ids.sites["head"], 2])


def _stand_c(scene):
    m = scene.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = scene_lib.standing_qpos(scene)
    d.ctrl[:] = scene_lib.posture_ctrl(scene, d.qpos)
    samples = []
    for i in range(int(round(STAND_S / m.opt.timestep))):
        mujoco.mj_step(m, d)
        if (i + 1) % SAMPLE_EVERY == 0:
            samples.append(_torso_samples(scene, d))
    return np.array(samples)


def _stand_mjx(scene):
    m = scene.mj_model
    mx = scene.mjx_model
    qpos = scene_lib.standing_qpos(scene)
    data = mjx.make_data(m).replace(qpos=jnp.asarray(qpos, jnp.float32),
                                    ctrl=jnp.asarray(scene_lib.posture_ctrl(scene, qpos),
                                                     jnp.float32))
    n_samples = int(round(STAND_S / m.opt.timestep)) // SAMPLE_EVERY
    ids = scene.ids

    @jax.jit
    def rollout(d):
        def chunk(d, _):
            d = jax.lax.fori_loop(0, SAMPLE_EVERY, lambda _, x: mjx.step(mx, x), d)
            sample = jnp.stack([d.xpos[ids.torso_body, 2], d.xmat[ids.torso_body, 2, 2],
                                d.site_xpos[ids.sites["head"], 2]])
            return d, sample
        return jax.lax.scan(chunk, mjx.forward(mx, d), None, length=n_samples)[1]

    return np.asarray(rollout(data))


@pytest.mark.slow
def test_standing_posture_stays_upright_in_c_and_mjx(floor_scene):
    c = _stand_c(floor_scene)
    x = _stand_mjx(floor_scene)
    for samples in (c, x):
        assert np.all(samples[:, 0] > 0.30)  # torso origin stays near its 0.33 m height
        assert np.all(samples[:, 1] > 0.98)  # torso z-axis within ~11 deg of vertical
        assert np.all(samples[:, 2] > 0.54)  # head top stays up (0.57 m standing)
    assert abs(c[-1, 0] - x[-1, 0]) < 0.01  # engines agree on the final torso height


def test_dropped_onto_box_lands_on_it(box_scene):
    from nao_mjx import mujoco_c, protocol
    from nao_mjx.config import FitnessConfig

    m = box_scene.mj_model
    d = mujoco.MjData(m)
    engine = mujoco_c.CEngine(box_scene, FitnessConfig(), nthread=1)
    placed = engine.place(genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG),
                          np.zeros(2), protocol.params_from_config("box", FitnessConfig(),
                                                                   0.15))
    engine.close()
    mujoco.mj_setState(m, d, placed.state, mujoco_c.FULLPHYSICS)
    d.qpos[box_scene.ids.base_qpos + 2] += 0.05  # 5 cm drop
    d.ctrl[:] = placed.ctrl
    ids = box_scene.ids
    top = box_scene.height_m
    touched_floor = set()
    for _ in range(int(round(2.0 / m.opt.timestep))):
        mujoco.mj_step(m, d)
        for c in d.contact[:d.ncon]:
            if ids.floor_geom in (c.geom1, c.geom2):
                touched_floor |= {int(c.geom1), int(c.geom2)}
    on_object = {int(g) for c in d.contact[:d.ncon] for g in (c.geom1, c.geom2)
                 if ids.object_geom in (c.geom1, c.geom2)}
    assert on_object & set(ids.seat_geoms.tolist())  # resting on its pelvis/thighs
    assert not touched_floor & set(ids.seat_geoms.tolist())
    hips = d.site_xpos[ids.sites["hips"]]
    assert top < hips[2] < top + 0.06
    assert abs(hips[0]) < box_scene.config.box_depth_m / 2
    assert d.xmat[ids.torso_body][8] > 0.9  # still upright
