"""The device GA: scan-able step, stop rule, determinism, elitism, convergence on a cheap
fitness, and a few generations on the real one."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nao_mjx import operators as ops
from nao_mjx.config import ConfigError, GAConfig
from nao_mjx.ga import make_ga

DELTA = np.deg2rad(45.0)
TARGET = ops.random_sitting_pose(jax.random.PRNGKey(123), DELTA)
SCALE_RAD = 1.5


def analytic_fitness(genomes, key):
    """Graded closeness to TARGET: 1 - rms distance / 1.5 rad, clipped to [0, 1]."""
    del key
    dist = jnp.sqrt(jnp.mean((genomes - TARGET) ** 2, axis=-1))
    return jnp.clip(1.0 - dist / SCALE_RAD, 0.0, 1.0), {}


# "Optimum" = within 0.15 rad rms of the target (F >= 0.9): 5-degree single-gene steps get
# there only by selection, crossover and mutation working together.
CFG = GAConfig(population_size=32, generations=400, target_fitness=0.9)


@pytest.fixture(scope="module")
def ga():
    return make_ga(analytic_fitness, CFG, DELTA)


def test_reaches_the_optimum_and_stops(ga):
    init, _, run = ga
    state, stats = run(init(jax.random.PRNGKey(0)), CFG.generations)
    assert float(state.best_fitness) >= CFG.target_fitness and bool(state.done)
    assert state.best_survived.shape == (0,)  # the analytic fitness reports no levels
    stats = np.asarray(stats)
    stop = int(state.generation)
    assert stop < CFG.generations  # stopped by the target, not by the limit
    # after the stop the state passes through unchanged
    assert np.all(stats[stop - 1:, 0] == stop)
    assert np.all(np.diff(stats[:, 1]) >= 0)  # best of the population never drops (elites)


def test_same_key_same_run_and_scan_equals_python_loop(ga):
    init, step, run = ga
    s0 = init(jax.random.PRNGKey(1))
    scanned, _ = run(s0, 5)
    again, _ = run(init(jax.random.PRNGKey(1)), 5)
    looped = s0
    for _ in range(5):
        looped, _ = step(looped)
    for a, b, c in zip(jax.tree.leaves(scanned), jax.tree.leaves(again),
                       jax.tree.leaves(looped)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_array_equal(np.asarray(a), np.asarray(c))
    assert step._cache_size() == 1  # no recompilation between generations


def test_elites_survive_and_population_stays_valid(ga):
    init, step, _ = ga
    state = init(jax.random.PRNGKey(2))
    for _ in range(3):
        new, _ = step(state)
        elite_rows = np.asarray(state.population)[np.asarray(ops.elites(state.fitness,
                                                                         CFG.num_elites))]
        new_pop = np.asarray(new.population)
        for row in elite_rows:
            assert np.any(np.all(new_pop == row, axis=1))
        assert new_pop.shape == (CFG.population_size, 22)
        repaired = np.asarray(jax.vmap(ops.repair)(new.population))
        np.testing.assert_array_equal(repaired, new_pop)  # inside limits, hips coupled
        assert int(new.evaluations) == int(state.evaluations) + CFG.num_children
        state = new


def test_bad_ga_config():
    with pytest.raises(ConfigError):
        GAConfig(cross_rate=1.5)
    with pytest.raises(ConfigError):
        GAConfig(population_size=4, elite_fraction=1.0)


def test_history_holds_each_generations_stats(ga):
    init, _, run = ga
    state, stats = run(init(jax.random.PRNGKey(4)), 6)
    history = np.asarray(state.history)
    assert history.shape == (CFG.generations, 7)
    np.testing.assert_array_equal(history[1:7], np.asarray(stats))  # rows for t = 2..7
    assert history[0, 0] == 1.0 and history[0, 5] == CFG.population_size
    assert np.all(np.isnan(history[7:]))


def test_initial_set_prefers_valid_poses():
    """With a validity filter, G1 is the first N valid of init_oversample x N random poses."""
    cfg = GAConfig(population_size=16, generations=3, init_oversample=8)

    def valid(genomes, key):
        del key
        return genomes[:, 0] > -0.2  # RShoulderRoll: about 1 in 3 random poses

    init, _, _ = make_ga(analytic_fitness, cfg, DELTA, valid_fn=valid)
    state = init(jax.random.PRNGKey(0))
    assert np.all(np.asarray(state.population)[:, 0] > -0.2)
    plain, _, _ = make_ga(analytic_fitness,
                          GAConfig(population_size=16, generations=3, init_oversample=1),
                          DELTA, valid_fn=valid)
    assert not np.all(np.asarray(plain(jax.random.PRNGKey(0)).population)[:, 0] > -0.2)


@pytest.mark.slow
def test_real_fitness_mean_rises_from_generation_1_to_5():
    """The GA on the real fitness (box 15 cm, the default ladder) at small sizes.

    Most random sitting poses score 0 (NOTES.md, calibration), so a small G1 is often all
    zeros and then nothing can be selected; seed 1's G1 holds one pose that scores > 0
    (checked first), and the GA must spread and keep it.
    """
    from nao_mjx import scene as scene_lib
    from nao_mjx.config import FitnessConfig
    from nao_mjx.fitness import make_fitness_fn

    scene = scene_lib.build_scene("box", 15.0)
    fitness_fn = make_fitness_fn(scene, FitnessConfig())
    cfg = GAConfig(population_size=8, sample_factor=1, generations=5, init_oversample=8)
    init, _, run = make_ga(fitness_fn, cfg, DELTA, valid_fn=fitness_fn.placeable)
    state = init(jax.random.PRNGKey(1))
    assert float(jnp.max(state.fitness)) > 0.0  # the precondition stated above
    state, _ = run(state, 4)
    mean = np.asarray(state.history)[:, 2]
    assert int(state.generation) == 5
    assert mean[4] > mean[0]
    # The best genome's per-level survival rides along in the state and matches its F.
    survived = np.asarray(state.best_survived) > 0.5
    run_length = int(np.argmin(np.append(survived, False)))
    assert survived.shape == (6,)
    assert float(state.best_fitness) == pytest.approx(0.2 * max(run_length - 1, 0))
