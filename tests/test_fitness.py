"""The batched MJX fitness: contract, physics sanity, and agreement with MuJoCo C."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nao_mjx import genome as genome_lib
from nao_mjx import reference
from nao_mjx.config import FitnessConfig
from nao_mjx.fitness import METRIC_DOC, make_fitness_fn

POP = 6  # every test batch has this many genomes: one compile per scene


def _deg(values):
    return genome_lib.genome_from_degrees(values)


DEMO = _deg(genome_lib.SEATED_DEMO_DEG)
STAND = genome_lib.posture_genome("Stand")


def _variant(hip, knee, ankle, shoulder):
    v = np.array(genome_lib.SEATED_DEMO_DEG, float)
    v[[11, 17]], v[[12, 18]], v[[13, 19]], v[[1, 6]] = hip, knee, ankle, shoulder
    return _deg(v)


# Hand-made poses for the cross-check: the demo seat, variants of it (deeper hips, arms down,
# arms up, legs forward), and the standing pose (not sitting).
POSES = np.stack([DEMO, _variant(-88, 90, 10, 40), _variant(-80, 75, 5, -60),
                  _variant(-80, 75, 5, 100), _variant(-85, 40, 20, 0), STAND])


@pytest.fixture(scope="session")
def box_fitness(box_scene):
    return make_fitness_fn(box_scene, FitnessConfig())


@pytest.fixture(scope="session")
def ball_fitness(ball_scene):
    return make_fitness_fn(ball_scene, FitnessConfig())


@pytest.fixture(scope="session")
def box_result(box_fitness):
    fitness, metrics = box_fitness(jnp.asarray(POSES), jax.random.PRNGKey(0))
    return np.asarray(fitness), jax.tree.map(np.asarray, metrics)


@pytest.mark.slow
def test_shapes_dtypes_and_metric_names(box_fitness, box_result):
    fitness, metrics = box_result
    levels = box_fitness.num_levels
    assert fitness.shape == (POP,) and fitness.dtype == np.float32
    assert set(metrics) == set(METRIC_DOC)
    for name in ("survived", "min_head_height_m", "max_hip_object_m", "min_hip_floor_m"):
        assert metrics[name].shape == (POP, levels), name
    for name in ("levels_passed", "is_sitting", "placed", "lift_m", "penetration_m",
                 "unstable"):
        assert metrics[name].shape == (POP,), name
    assert metrics["survived"].dtype == bool
    allowed = np.arange(levels) / (levels - 1)
    assert np.all(np.isclose(fitness[:, None], allowed[None]).any(axis=1))


@pytest.mark.slow
def test_no_recompile_on_new_genomes(box_fitness, box_result):
    before = box_fitness.evaluate._cache_size()
    rng = np.random.default_rng(1)
    noisy = POSES + rng.uniform(-0.02, 0.02, POSES.shape).astype(np.float32)
    box_fitness(jnp.asarray(noisy), jax.random.PRNGKey(5))
    assert box_fitness.evaluate._cache_size() == before == 1


@pytest.mark.slow
def test_same_key_same_result_and_key_drives_jitter(box_fitness, box_result):
    params = box_fitness.params._replace(jitter_m=jnp.float32(0.01))
    genomes = jnp.asarray(POSES)
    a = box_fitness.evaluate(params, genomes, jax.random.PRNGKey(3))
    b = box_fitness.evaluate(params, genomes, jax.random.PRNGKey(3))
    c = box_fitness.evaluate(params, genomes, jax.random.PRNGKey(4))
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # another key moves the placement, so the measured extrema differ
    assert not np.array_equal(np.asarray(a[1]["min_head_height_m"]),
                              np.asarray(c[1]["min_head_height_m"]))
    assert box_fitness.evaluate._cache_size() == 1  # params are traced: no recompile


@pytest.mark.slow
def test_seated_pose_survives_level0_standing_scores_zero(box_result):
    fitness, metrics = box_result
    assert metrics["is_sitting"][0] and metrics["placed"][0]
    assert metrics["survived"][0, 0]
    assert metrics["min_hip_floor_m"][0, 0] > 0.15  # stayed on the 15 cm box
    assert not metrics["is_sitting"][-1] and fitness[-1] == 0.0


@pytest.mark.slow
def test_torso_behind_the_seat_scores_lower(box_fitness, box_result):
    fitness, _ = box_result
    # Same demo pose with the hips 6 cm behind the box centre (the back edge): the trunk
    # overhangs the back of the seat.
    params = box_fitness.params._replace(seat_offset_m=jnp.array([-0.06, 0.0], jnp.float32))
    behind, metrics = box_fitness.evaluate(params, jnp.asarray(POSES), jax.random.PRNGKey(0))
    assert float(behind[0]) < fitness[0]
    assert not bool(metrics["survived"][0, 0])


@pytest.mark.slow
def test_placement_uses_the_discovered_height(box_fitness, box_result):
    _, metrics = box_result
    assert float(box_fitness.params.seat_height_m) == pytest.approx(0.15)
    # A discovered height 2 cm under the true top puts the seat 1.8 cm inside the box:
    # placement has to lift the robot out (it lifts nothing at the true height). Three lift
    # rounds on MJX's capsule-box depths recover 1.35 cm of the 1.8 cm (measured).
    params = box_fitness.params._replace(seat_height_m=jnp.float32(0.13))
    _, low = box_fitness.evaluate(params, jnp.asarray(POSES), jax.random.PRNGKey(0))
    assert float(metrics["lift_m"][0]) < 0.002
    assert 0.010 < float(low["lift_m"][0]) < 0.025


@pytest.mark.slow
def test_nan_genome_scores_zero_and_stays_contained(box_fitness, box_result):
    fitness, _ = box_result
    poisoned = POSES.copy()
    poisoned[2, 5] = np.nan
    f, m = box_fitness(jnp.asarray(poisoned), jax.random.PRNGKey(0))
    f = np.asarray(f)
    assert f[2] == 0.0 and bool(m["unstable"][2])
    keep = np.arange(POP) != 2
    np.testing.assert_array_equal(f[keep], fitness[keep])
    assert not np.asarray(m["unstable"])[keep].any()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["box", "ball"])
def test_mjx_agrees_with_mujoco_c(name, request):
    scene = request.getfixturevalue(f"{name}_scene")
    fitness_fn = request.getfixturevalue(f"{name}_fitness")
    f_mjx, m_mjx = fitness_fn(jnp.asarray(POSES), jax.random.PRNGKey(0))
    f_c, m_c = reference.evaluate(scene, POSES, FitnessConfig())
    np.testing.assert_array_equal(np.asarray(m_mjx["placed"]), m_c["placed"])
    np.testing.assert_array_equal(np.asarray(m_mjx["levels_passed"]), m_c["levels_passed"])
    np.testing.assert_array_equal(np.asarray(f_mjx), f_c)
    np.testing.assert_allclose(np.asarray(m_mjx["lift_m"]), m_c["lift_m"], atol=2e-3)
