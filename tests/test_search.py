"""Every search strategy keeps the GA's guarantees: same key same run, scan = Python loop,
valid poses only, checkpoint and bit-identical resume, the stop rule, and it climbs an
analytic fitness."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nao_mjx import operators as ops
from nao_mjx.checkpoint import Checkpointer
from nao_mjx.config import STRATEGIES, GAConfig
from nao_mjx.cmaes import box_bounds, from_genome, to_genome
from nao_mjx.ga import host_jit, jit_for, stats_row
from nao_mjx.search import make_search

DELTA = np.deg2rad(45.0)
TARGET = ops.random_sitting_pose(jax.random.PRNGKey(123), DELTA)


def analytic_fitness(genomes, key):
    """Graded closeness to TARGET (1 - rms distance / 1.5 rad); ``progress`` = F, so every
    strategy climbs the same landscape; per-level survival for the best's record."""
    del key
    dist = jnp.sqrt(jnp.mean((genomes - TARGET) ** 2, axis=-1))
    f = jnp.clip(1.0 - dist / 1.5, 0.0, 1.0)
    return f, {"progress": f, "survived": f[:, None] > jnp.array([0.2, 0.5, 0.8])}


def _cfg(strategy, **kw):
    return GAConfig(**{"strategy": strategy, "population_size": 16, "sample_factor": 2,
                       "generations": 40, "target_fitness": 1.1, **kw})


def _equal(a, b, atol=0.0):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        if atol:
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), atol=atol, rtol=0)
        else:
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("strategy,extra", [(s, {}) for s in STRATEGIES] + [
    ("cmaes", {"cmaes_mix": 0.25, "cmaes_mix_jump": True})], ids=[*STRATEGIES, "cmaes-mix"])
def test_same_key_same_run_scan_equals_loop_valid_poses(strategy, extra):
    search = make_search(analytic_fitness, _cfg(strategy, **extra), DELTA)
    s0 = search.init(jax.random.PRNGKey(1))
    scanned, stats = search.run(s0, 4)
    again, _ = search.run(search.init(jax.random.PRNGKey(1)), 4)
    looped = s0
    for _ in range(4):
        looped, _ = search.step(looped)
    _equal(scanned, again)
    if strategy == "cmaes":
        # CMA-ES's eigendecomposition compiles with other fusions inside scan than alone: the
        # two agree to float32 round-off, which the search then amplifies (~100x a generation
        # on an AMD EPYC host with one-thread Eigen: 3e-8, 3e-7, 4e-5, then 1.5 at the 4th),
        # so they are compared over two generations. The CLI steps one generation a call, so
        # a resumed run makes exactly the calls of an uninterrupted one (bit-identical;
        # test_checkpoint_... below).
        two = s0
        for _ in range(2):
            two, _ = search.step(two)
        _equal(search.run(s0, 2)[0], two, atol=1e-4)
    else:
        _equal(scanned, looped)
    assert search.step._cache_size() == 1
    other, _ = search.run(search.init(jax.random.PRNGKey(2)), 4)
    assert not np.array_equal(np.asarray(other.population), np.asarray(scanned.population))
    pop = np.asarray(scanned.population)
    np.testing.assert_array_equal(np.asarray(jax.vmap(ops.repair)(scanned.population)), pop)
    history = np.concatenate([np.asarray(stats_row(s0))[None], np.asarray(stats)])
    assert list(history[:, 0]) == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert int(scanned.evaluations) == int(s0.evaluations) + 4 * 32
    assert np.all(np.diff(history[:5, 6]) >= 0)  # best ever never drops
    assert float(scanned.best_fitness) == pytest.approx(float(history[4, 6]))


class _HostFitness:
    """``analytic_fitness`` called back on the host, as MuJoCo C's fitness is (``engine``
    "c": its search compiles with ``ga.HOST_FITNESS_COMPILE``)."""

    engine = "c"

    def __call__(self, genomes, key):
        def host(g):
            f, m = analytic_fitness(jnp.asarray(g), None)
            return np.asarray(f), {k: np.asarray(v) for k, v in m.items()}
        return jax.pure_callback(host, jax.eval_shape(analytic_fitness, genomes, key), genomes)


@pytest.mark.parametrize("strategy", ["paper", "cmaes"])
def test_a_host_fitness_search_compiles_unoptimised_and_runs_the_same_search(strategy):
    assert jit_for(_HostFitness()) is host_jit and jit_for(analytic_fitness) is jax.jit
    # CMA-ES amplifies round-off from its second generation on (the two compiles differ by
    # 2.4e-7 at init, 6e-7 after one generation, 1.7e-4 after two: 2-core AMD EPYC dev CPU,
    # jax 0.10.2, 2026-12-24), so it is compared after one, at round-off's tolerance.
    steps, atol = (1, 1e-5) if strategy == "cmaes" else (2, 1e-4)
    runs = []
    for fitness in (analytic_fitness, _HostFitness()):
        search = make_search(fitness, _cfg(strategy), DELTA)
        # Inside another trace (a checkpoint's template, as evolve --resume builds it) too.
        template = jax.eval_shape(search.init, jax.random.PRNGKey(4))
        state = search.init(jax.random.PRNGKey(4))
        assert jax.tree.map(lambda a: a.shape, template) == jax.tree.map(jnp.shape, state)
        for _ in range(steps):
            state, _ = search.step(state)
        runs.append(state)
    # The same search to float32 round-off (level 0 fuses otherwise): the same poses, the
    # same number of evaluations.
    _equal(runs[1], runs[0], atol=atol)
    assert int(runs[1].evaluations) == int(runs[0].evaluations)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_checkpoint_and_resume_bit_identical(strategy, tmp_path):
    search = make_search(analytic_fitness, _cfg(strategy), DELTA)
    s0 = search.init(jax.random.PRNGKey(3))
    straight, _ = search.run(s0, 4)
    half, _ = search.run(s0, 2)
    ck = Checkpointer(tmp_path / "ck", {"strategy": strategy})
    ck.save(half)
    ck.close()
    template = jax.tree.map(lambda a: np.zeros(a.shape, a.dtype), jax.eval_shape(
        search.init, jax.random.PRNGKey(3)))
    restored, _ = Checkpointer(tmp_path / "ck", {"strategy": strategy}).restore(template)
    resumed, _ = search.run(restored, 2)
    _equal(resumed, straight)


@pytest.mark.parametrize("strategy", ["paper", "graded", "cmaes"])
def test_reaches_the_optimum_of_an_analytic_fitness_and_stops(strategy):
    cfg = _cfg(strategy, population_size=32, sample_factor=4, generations=400,
               target_fitness=0.9)
    search = make_search(analytic_fitness, cfg, DELTA)
    state, _ = search.run(search.init(jax.random.PRNGKey(0)), cfg.generations)
    assert float(state.best_fitness) >= 0.9 and bool(state.done)
    assert int(state.generation) < cfg.generations
    assert state.best_survived.tolist() == [1.0, 1.0, 1.0]


def test_random_search_draws_fresh_placeable_poses_and_counts_the_checks():
    def valid(genomes, key):
        del key
        return genomes[:, 0] > -0.2  # about 1 in 3 random poses

    cfg = _cfg("random", init_oversample=8)
    search = make_search(analytic_fitness, cfg, DELTA, valid_fn=valid)
    s0 = search.init(jax.random.PRNGKey(0))
    s1, _ = search.step(s0)
    assert np.all(np.asarray(s1.population)[:, 0] > -0.2)
    assert not np.array_equal(np.asarray(s1.population), np.asarray(s0.population))
    assert int(s0.placement_checks) == 32 * 8 and int(s1.placement_checks) == 2 * 32 * 8
    assert int(s1.evaluations) == 64


def test_cmaes_draws_g1_in_the_program_of_every_later_generation():
    """CMA-ES's first step from a blank state draws G1 (``ga.initial_set`` of the same key,
    the placeable poses first): the fitness compiles once for G1 and all later generations."""
    from nao_mjx import genome as genome_lib
    from nao_mjx.ga import initial_set

    hip = genome_lib.GENE_INDEX["LHipPitch"]

    def valid(genomes, key):  # a stand-in for placement: some poses pass, some do not
        del key
        return genomes[:, hip] < -1.0

    cfg = _cfg("cmaes", init_oversample=4)
    search = make_search(analytic_fitness, cfg, DELTA, valid_fn=valid)
    key = jax.random.PRNGKey(3)
    g1 = search.init(key)
    expected, checks = initial_set(jax.random.split(key, 4)[0], cfg.num_children, 4, DELTA,
                                   valid)
    np.testing.assert_array_equal(np.asarray(g1.population), np.asarray(expected))
    assert int(g1.generation) == 1 and int(g1.evaluations) == cfg.num_children
    assert int(g1.placement_checks) == checks == 4 * cfg.num_children
    assert bool(np.all(np.asarray(g1.population)[:, hip] < -1.0))
    g2, _ = search.step(g1)
    assert int(g2.generation) == 2 and int(g2.placement_checks) == 2 * checks
    assert search.step._cache_size() == 1  # G1 and G2: one program


@pytest.mark.parametrize("symmetric", [False, True])
def test_cmaes_box_round_trip_and_bounds(symmetric):
    from nao_mjx import genome as genome_lib

    box = box_bounds(DELTA, symmetric)
    assert len(box.genes) == (11 if symmetric else 21)
    genomes = ops.random_sitting_poses(jax.random.PRNGKey(0), 64, DELTA, symmetric)
    u = from_genome(genomes, box)
    assert float(jnp.min(u)) >= -1e-6 and float(jnp.max(u)) <= 1 + 1e-6
    np.testing.assert_allclose(np.asarray(to_genome(u, box)), np.asarray(genomes), atol=1e-5)
    if symmetric:  # the right side is the left side's mirror image
        np.testing.assert_allclose(np.asarray(genome_lib.mirror(genomes)),
                                   np.asarray(genomes), atol=1e-6)
    far = to_genome(jnp.full((1, len(box.genes)), 7.0), box)  # outside: clipped, valid
    np.testing.assert_array_equal(np.asarray(jax.vmap(ops.repair)(far)), np.asarray(far))

    hips = np.asarray(far)[0, [genome_lib.GENE_INDEX["LHipPitch"],
                               genome_lib.GENE_INDEX["RHipPitch"]]]
    assert np.all(hips <= -DELTA + 1e-6)  # still a sitting pose


def test_unknown_strategy_is_a_config_error():
    from nao_mjx.config import ConfigError

    with pytest.raises(ConfigError, match="strategy"):
        GAConfig(strategy="annealing")


def test_cmaes_restarts_from_fresh_random_poses_after_a_stall():
    """``cmaes_restart_after``: after that many generations without a new best, the next
    generation is a fresh random draw (as G1 draws it) with the distribution started at its
    mean; the best, the counts and the history carry on. Off (0), nothing restarts."""
    def flat(genomes, key):  # nothing ever improves on G1
        del key
        f = jnp.zeros(genomes.shape[0], jnp.float32)
        return f, {"progress": f, "survived": jnp.zeros((genomes.shape[0], 3), bool)}

    cfg = _cfg("cmaes", cmaes_restart_after=2, symmetric=True)
    search = make_search(flat, cfg, DELTA)
    state = search.init(jax.random.PRNGKey(5))
    states = [state]
    for _ in range(3):
        state, _ = search.step(state)
        states.append(state)
    g2, g3, g4 = states[1], states[2], states[3]
    assert int(g2.extra["stall"]) == 1 and not bool(g2.extra["fresh"])
    assert int(g3.extra["stall"]) == 2 and bool(g3.extra["fresh"])
    key_draw = jax.random.split(jax.random.split(g3.key, 4)[0])[0]
    fresh = ops.random_sitting_poses(key_draw, cfg.num_children, DELTA, True)
    np.testing.assert_array_equal(np.asarray(g4.population), np.asarray(fresh))
    assert int(g4.generation) == 4 and int(g4.evaluations) == 4 * cfg.num_children
    assert int(g4.extra["stall"]) == 0 and not bool(g4.extra["fresh"])
    np.testing.assert_array_equal(np.asarray(g4.best_genome), np.asarray(states[0].best_genome))
    off = make_search(flat, _cfg("cmaes", symmetric=True), DELTA)
    s = off.init(jax.random.PRNGKey(5))
    for _ in range(3):
        s, _ = off.step(s)
    assert not bool(s.extra["fresh"]) and int(s.extra["stall"]) == 3


def test_cmaes_continues_from_a_start_pose():
    """A start pose (continuation): G1 is that pose and samples close to it, and the
    distribution starts there with ``cmaes_start_std``; without one, G1 is random."""
    from nao_mjx import genome as genome_lib
    from nao_mjx.cmaes import box_bounds, from_genome

    start = genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG)  # symmetric
    cfg = _cfg("cmaes", symmetric=True, cmaes_start_std=0.02)
    search = make_search(analytic_fitness, cfg, DELTA, start=start)
    g1 = search.init(jax.random.PRNGKey(0))
    pop = np.asarray(g1.population)
    np.testing.assert_allclose(pop[0], np.asarray(ops.repair(jnp.asarray(start))), atol=1e-6)
    box = box_bounds(DELTA, True)
    u = np.asarray(from_genome(g1.population, box))
    u0 = np.asarray(from_genome(jnp.asarray(start), box))
    assert np.max(np.abs(u - u0)) < 0.2  # 0.02 of each range: a tight cloud around it
    # The distribution's mean (evosax's own CMA-ES state, as it is) starts at the start pose.
    np.testing.assert_allclose(np.asarray(g1.extra["es"].mean), u0, atol=1e-6)
    far = make_search(analytic_fitness, _cfg("cmaes", symmetric=True), DELTA)
    u_random = np.asarray(from_genome(far.init(jax.random.PRNGKey(0)).population, box))
    assert np.max(np.abs(u_random - u0)) > 0.4
    with pytest.raises(ValueError, match="cmaes"):
        make_search(analytic_fitness, _cfg("paper"), DELTA, start=start)


def test_cmaes_mix_fresh_random_poses_and_the_jump():
    """``cmaes_mix``: the last ``num_mixed`` poses of every later generation are fresh random ones
    (CMA-ES's distribution is told only its own ``m - mix``); with ``cmaes_mix_jump`` a fresh
    pose that scores above the best so far and above CMA-ES's own batch restarts the
    distribution at it. Valid sitting poses only, the same key the same run."""
    from nao_mjx import genome as genome_lib

    def bumpy(genomes, key):  # a landscape where fresh poses often beat a converging CMA-ES
        del key
        f = jnp.mod(jnp.sum(genomes, axis=-1) * 37.0, 1.0)
        return f, {"progress": f, "survived": f[:, None] > jnp.array([0.2, 0.5, 0.8])}

    cfg = _cfg("cmaes", symmetric=True, cmaes_mix=0.5, cmaes_mix_jump=True)
    m, mix = cfg.num_children, cfg.num_mixed
    assert mix == 16
    box = box_bounds(DELTA, True)
    search = make_search(bumpy, cfg, DELTA)
    state = search.init(jax.random.PRNGKey(3))  # a key whose run has jumps (gens 4, 5)
    jumps = stays = 0
    for _ in range(5):
        before = state
        state, _ = search.step(state)
        key_ask = jax.random.split(before.key, 5)[1]
        fresh = ops.random_sitting_poses(jax.random.fold_in(key_ask, 1), mix, DELTA, True)
        np.testing.assert_array_equal(np.asarray(state.population[m - mix:]),
                                      np.asarray(fresh))
        score = np.asarray(state.score)
        lucky = m - mix + int(np.argmax(score[m - mix:]))
        jump = score[lucky] > max(float(before.best_score), score[:m - mix].max())
        u = np.asarray(from_genome(state.population[lucky], box))
        at_lucky = np.allclose(np.asarray(state.extra["es"].mean), u, atol=1e-6)
        assert at_lucky == jump
        jumps, stays = jumps + jump, stays + (not jump)
    assert jumps and stays
    pop = np.asarray(state.population)
    assert np.all(pop >= genome_lib.LOWER - 1e-6) and np.all(pop <= genome_lib.UPPER + 1e-6)
    again = make_search(bumpy, cfg, DELTA).init(jax.random.PRNGKey(3))
    for _ in range(5):
        again, _ = search.step(again)
    _equal(state, again)
    from nao_mjx.config import ConfigError

    with pytest.raises(ConfigError, match="cmaes_mix"):
        GAConfig(strategy="cmaes", cmaes_mix=0.95)
    # A share of any batch: CMA-ES keeps at least 2 poses (or all of a batch below 3).
    assert GAConfig(population_size=12, cmaes_mix=0.25).num_mixed == 12
    assert GAConfig(population_size=1, sample_factor=4, cmaes_mix=0.9).num_mixed == 2
    assert GAConfig(population_size=1, sample_factor=2, cmaes_mix=0.5).num_mixed == 0
