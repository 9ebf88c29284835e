"""The device GA: scan-able step, stop rule, determinism, elitism, convergence on a cheap
fitness, and a few generations on the real one."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nao_mjx import operators as ops
from nao_mjx.config import ConfigError, GAConfig
from nao_mjx.ga import make_ga, reject_best, stats_row
from nao_mjx.types import HISTORY_COLUMNS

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


def test_each_step_returns_its_generations_history_row(ga):
    """A step's second output is ``stats_row`` of the state it returns (the loop grows the
    history from them); a scan returns one row a generation, t = 2..7 after G1."""
    init, step, run = ga
    s0 = init(jax.random.PRNGKey(4))
    g1 = np.asarray(stats_row(s0))
    assert g1[0] == 1.0 and g1[5] == CFG.population_size
    state, stats = run(s0, 6)
    stats = np.asarray(stats)
    assert stats.shape == (6, len(HISTORY_COLUMNS))
    assert list(stats[:, 0]) == [2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
    np.testing.assert_array_equal(stats[-1], np.asarray(stats_row(state)))
    one, row = step(s0)
    np.testing.assert_array_equal(np.asarray(row), np.asarray(stats_row(one)))
    assert "history" not in state._fields  # no row of a generation not run is held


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
def test_ga_runs_the_c_engine_inside_its_jitted_step(box_scene):
    """The MuJoCo C fitness (a host callback inside the jitted GA step): scan equals the Python
    loop, the same key gives the same run, the best's per-level survival matches its F."""
    import dataclasses

    from nao_mjx.config import Config, VariationConfig
    from nao_mjx.fitness import make_fitness_fn

    cfg = dataclasses.replace(Config(), fitness=dataclasses.replace(
        Config().fitness, settle_s=0.2, drive_s=0.5, hold_s=0.2),
        variation=VariationConfig(num_worlds=2))
    fitness_fn = make_fitness_fn(box_scene, cfg, engine="c")
    ga_cfg = GAConfig(population_size=4, sample_factor=2, generations=4, init_oversample=4,
                      target_fitness=1.1)
    init, step, run = make_ga(fitness_fn, ga_cfg, DELTA, valid_fn=fitness_fn.placeable)
    s0 = init(jax.random.PRNGKey(1))
    scanned, _ = run(s0, 3)
    looped = s0
    for _ in range(3):
        looped, _ = step(looped)
    again, _ = run(init(jax.random.PRNGKey(1)), 3)
    for a, b, c in zip(jax.tree.leaves(scanned), jax.tree.leaves(looped),
                       jax.tree.leaves(again)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_array_equal(np.asarray(a), np.asarray(c))
    assert int(scanned.evaluations) == 4 + 3 * 8 and int(scanned.generation) == 4
    placeable = np.asarray(fitness_fn.placeable(s0.population, jax.random.PRNGKey(0)))
    assert placeable.all()  # G1 holds placeable poses only (4 of 16 candidates suffice)
    survived = np.asarray(scanned.best_survived) > 0.5
    run_length = int(np.argmin(np.append(survived, False)))
    assert float(scanned.best_fitness) == pytest.approx(0.2 * max(run_length - 1, 0))


def test_a_rejected_best_is_kept_at_what_held_and_the_search_goes_on(ga):
    """``reject_best`` (the loop's check failed): the best keeps the F, score and levels that
    held, never more; the stop rule is applied again (the loop rewrites the generation's
    history row from it: ``loop.with_stats``)."""
    init, step, _ = ga
    state = init(jax.random.PRNGKey(4))
    state = state._replace(best_fitness=jnp.float32(1.0), best_score=jnp.float32(1.0),
                           done=jnp.bool_(True),
                           previous=dict(state.previous, score=jnp.float32(-1.0)))
    rejected = reject_best(state, 0.4, 0.4, 3, CFG)
    assert float(rejected.best_fitness) == pytest.approx(0.4)
    assert float(rejected.best_score) == pytest.approx(0.4)
    assert not bool(rejected.done)
    assert np.array_equal(np.asarray(rejected.best_genome), np.asarray(state.best_genome))
    row = dict(zip(HISTORY_COLUMNS, np.asarray(stats_row(rejected))))
    assert row["best_ever"] == pytest.approx(0.4)
    assert float(reject_best(state, 2.0, 2.0, 3, CFG).best_fitness) == 1.0  # never raised
    stepped, _ = step(rejected)  # the search goes on from there
    assert int(stepped.generation) == 2
    last = state._replace(generation=jnp.int32(CFG.generations))
    assert bool(reject_best(last, 0.4, 0.4, 3, CFG).done)  # the generations are spent
    # The best before it comes back where it scores higher than what held of the rejected.
    runner_up = np.asarray(state.population[1])
    earlier = state._replace(previous={"genome": jnp.asarray(runner_up),
                                       "fitness": jnp.float32(0.6),
                                       "score": jnp.float32(0.6),
                                       "survived": state.best_survived})
    back = reject_best(earlier, 0.4, 0.4, 3, CFG)
    assert float(back.best_fitness) == pytest.approx(0.6)
    np.testing.assert_array_equal(np.asarray(back.best_genome), runner_up)
    # ... and the rejected one stands behind it, at what held: rejecting the one that came
    # back cannot bring it back again.
    np.testing.assert_array_equal(np.asarray(back.previous["genome"]),
                                  np.asarray(state.best_genome))
    assert float(back.previous["fitness"]) == pytest.approx(0.4)
    again = reject_best(back, 0.2, 0.2, 2, CFG)
    np.testing.assert_array_equal(np.asarray(again.best_genome), np.asarray(state.best_genome))
    assert float(again.best_fitness) == pytest.approx(0.4)
    assert float(reject_best(earlier, 0.8, 0.8, 3, CFG).best_fitness) == pytest.approx(0.8)


def test_the_best_before_a_new_best_is_kept(ga):
    init, step, _ = ga
    state = init(jax.random.PRNGKey(4))
    for _ in range(30):
        new, _ = step(state)
        if float(new.best_score) > float(state.best_score):
            np.testing.assert_array_equal(np.asarray(new.previous["genome"]),
                                          np.asarray(state.best_genome))
            assert float(new.previous["score"]) == float(state.best_score)
            return
        state = new
    pytest.fail("no new best in 30 generations")


def test_racing_keeps_the_worst_of_every_set_of_worlds_for_the_top_poses():
    """``race``: the top poses by score are scored again on fresh worlds (another key) and
    keep the worst F, score and survival they met; the others are untouched; off, nothing
    changes."""
    from nao_mjx.ga import race, score_fn

    def lucky(genomes, key):  # each call's "worlds" shift every pose's F by its own luck
        luck = jax.random.uniform(key, (genomes.shape[0],), minval=-0.3, maxval=0.0)
        f = jnp.clip(genomes[:, 0] + luck, 0.0, 1.0)
        return f, {"progress": f, "survived": f[:, None] > jnp.array([0.2, 0.5])}

    genomes = jnp.stack([jnp.full(22, v) for v in (0.9, 0.8, 0.3, 0.1)])
    f, m = lucky(genomes, jax.random.PRNGKey(0))
    rank = score_fn("cmaes")
    s = rank(f, m)
    f2, m2, s2, extra = race(lucky, rank, genomes, f, m, s, jax.random.PRNGKey(1), 2, 3)
    assert extra == 6
    top = np.argsort(-np.asarray(s), kind="stable")[:2]
    again = np.asarray(lucky(jnp.tile(genomes[top], (3, 1)), jax.random.PRNGKey(1))[0])
    expected = np.minimum(np.asarray(f)[top], again.reshape(3, 2).min(0))
    np.testing.assert_allclose(np.asarray(f2)[top], expected)
    np.testing.assert_allclose(np.asarray(s2)[top], expected)  # score = progress = F here
    rest = np.setdiff1d(np.arange(4), top)
    np.testing.assert_array_equal(np.asarray(f2)[rest], np.asarray(f)[rest])
    assert np.all(np.asarray(m2["survived"])[top] <= np.asarray(m["survived"])[top])
    same = race(lucky, rank, genomes, f, m, s, jax.random.PRNGKey(1), 0, 3)
    assert same[3] == 0 and same[0] is f


def test_the_robust_objective_counts_only_levels_passed_with_room_to_spare():
    """``score_fn(..., "robust", t)``: a level counts when passed with a margin of at least
    t; a pose that passes every level narrowly ranks below one that passes fewer with room,
    and among narrow passes the wider margin ranks higher. ``margin`` keeps levels first."""
    from nao_mjx.ga import score_fn

    nan = float("nan")
    levels = jnp.array([6, 4, 6, 3])
    survived = jnp.arange(6)[None, :] < levels[:, None]
    level_margin = jnp.array([
        [0.5, 0.5, 0.5, 0.05, 0.05, 0.05],  # all six, the last three narrowly
        [0.5, 0.5, 0.5, 0.5, nan, nan],  # four, all with room
        [0.5, 0.5, 0.5, 0.15, 0.05, 0.05],  # all six, level 3 less narrowly
        [0.5, 0.5, 0.5, nan, nan, nan]])  # three with room
    metrics = {"levels_passed": levels, "survived": survived, "level_margin": level_margin,
               "margin": jnp.nanmin(jnp.where(survived, level_margin, jnp.nan), axis=1),
               "progress": jnp.array([1.0, 4.5 / 6, 1.0, 3.2 / 6])}
    fitness = jnp.array([1.0, 0.6, 1.0, 0.4])
    robust = np.asarray(score_fn("cmaes", "robust", 0.2)(fitness, metrics))
    # four with room > six (level 3 less narrow) > six (level 3 narrow) > three with room
    assert robust[1] > robust[2] > robust[0] > robust[3]
    margin = np.asarray(score_fn("cmaes", "margin")(fitness, metrics))
    assert margin[0] > margin[1] and margin[2] > margin[1]  # levels first
    # The host (numpy) path gives the same ranking values (the loop's world scores).
    host = score_fn("cmaes", "robust", 0.2)(np.asarray(fitness),
                                            jax.tree.map(np.asarray, metrics))
    np.testing.assert_allclose(host, robust, rtol=1e-6)
