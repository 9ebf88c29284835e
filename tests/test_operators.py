"""GA operators: contracts on one genome and batched (cheap, no physics)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nao_mjx import genome as genome_lib
from nao_mjx import operators as ops

DELTA = np.deg2rad(45.0)


def _pop(n, seed=0):
    return ops.random_sitting_poses(jax.random.PRNGKey(seed), n, DELTA)


def test_random_poses_valid_sitting_coupled():
    pop = np.asarray(_pop(512))
    assert pop.shape == (512, 22) and pop.dtype == np.float32
    assert np.all(pop >= genome_lib.LOWER) and np.all(pop <= genome_lib.UPPER)
    hips = pop[:, [genome_lib.GENE_INDEX["LHipPitch"], genome_lib.GENE_INDEX["RHipPitch"]]]
    assert np.all(hips < -DELTA + 1e-6)
    np.testing.assert_array_equal(pop[:, genome_lib.R_HIP_YAW_PITCH],
                                  pop[:, genome_lib.L_HIP_YAW_PITCH])


def test_repair_clips_and_couples():
    wild = jnp.asarray(np.random.default_rng(0).uniform(-5, 5, (64, 22)), jnp.float32)
    fixed = np.asarray(jax.vmap(ops.repair)(wild))
    assert np.all(fixed >= genome_lib.LOWER) and np.all(fixed <= genome_lib.UPPER)
    np.testing.assert_array_equal(fixed[:, genome_lib.R_HIP_YAW_PITCH],
                                  fixed[:, genome_lib.L_HIP_YAW_PITCH])


def test_crossover_takes_whole_blocks():
    a, b = _pop(2)
    keys = jax.random.split(jax.random.PRNGKey(1), 400)
    kids = np.asarray(jax.vmap(ops.block_crossover, in_axes=(0, None, None, None))(
        keys, a, b, 0.9))
    a, b = np.asarray(a), np.asarray(b)
    mixed = 0
    for kid in kids:
        picks = []
        for lo, hi in genome_lib.BLOCK_SLICES:
            is_a, is_b = np.array_equal(kid[lo:hi], a[lo:hi]), np.array_equal(kid[lo:hi], b[lo:hi])
            assert is_a or is_b
            picks.append(is_b)
        mixed += 0 < sum(picks) < 4
    assert mixed > 100  # crossover happens and mixes blocks


def test_crossover_rate_zero_copies_first_parent():
    a, b = _pop(2)
    kid = ops.block_crossover(jax.random.PRNGKey(0), a, b, 0.0)
    np.testing.assert_array_equal(np.asarray(kid), np.asarray(a))


def test_mutation_one_gene_at_most_five_degrees_at_rate():
    g = _pop(1)[0]
    keys = jax.random.split(jax.random.PRNGKey(2), 4000)
    out = np.asarray(jax.vmap(ops.mutate, in_axes=(0, None, None, None))(
        keys, g, 0.6, np.deg2rad(5.0)))
    diff = out - np.asarray(g)[None]
    changed = np.count_nonzero(np.abs(diff) > 0, axis=1)
    assert changed.max() == 1  # one joint per mutation
    assert np.abs(diff).max() <= np.deg2rad(5.0) + 1e-6
    rate = (changed == 1).mean()
    assert abs(rate - 0.6) < 0.03  # 4000 draws: 3 sigma ~ 0.023


def test_tournament_picks_fitter_of_pair():
    fitness = jnp.arange(10, dtype=jnp.float32)
    keys = jax.random.split(jax.random.PRNGKey(3), 2000)
    winners = np.asarray(jax.vmap(ops.tournament, in_axes=(0, None))(keys, fitness))
    pairs = np.asarray(jax.vmap(lambda k: jax.random.randint(k, (2,), 0, 10))(keys))
    np.testing.assert_array_equal(winners, pairs.max(axis=1))


def test_residual_resampling_counts_and_remainder_distribution():
    w = jnp.array([0.5, 0.27, 0.13, 0.1, 0.0], jnp.float32)
    num = 10
    floors = np.floor(num * np.asarray(w) / float(w.sum())).astype(int)  # [5, 2, 1, 1, 0]
    residual = num * np.asarray(w) - floors
    residual /= residual.sum()
    keys = jax.random.split(jax.random.PRNGKey(4), 20000)
    idx = np.asarray(jax.vmap(ops.residual_resample, in_axes=(0, None, None))(keys, w, num))
    counts = np.stack([np.bincount(row, minlength=5) for row in idx])
    assert np.all(counts >= floors)  # deterministic copies always there
    assert np.all(counts.sum(axis=1) == num)
    extra = (counts - floors).sum(axis=0) / (counts - floors).sum()
    # 20000 x 1 remainder draw: binomial s.e. <= 0.0036; tolerance 0.015 (> 4 s.e.)
    np.testing.assert_allclose(extra, residual, atol=0.015)
    assert counts[:, 4].max() == 0  # zero weight never drawn


def test_residual_resampling_uniform_when_all_zero():
    keys = jax.random.split(jax.random.PRNGKey(5), 4000)
    idx = np.asarray(jax.vmap(ops.residual_resample, in_axes=(0, None, None))(
        keys, jnp.zeros(4), 8))
    counts = np.stack([np.bincount(row, minlength=4) for row in idx])
    np.testing.assert_array_equal(counts, 2)  # 8 slots over 4 equal weights: 2 copies each


def test_elites_are_the_fittest():
    fitness = jnp.array([0.2, 1.0, 0.0, 0.8, 1.0, 0.4], jnp.float32)
    np.testing.assert_array_equal(np.asarray(ops.elites(fitness, 3)), [1, 4, 3])


@pytest.mark.parametrize("op", ["crossover", "mutate"])
def test_an_operator_is_a_function_of_its_key(op):
    """Written for one genome and vmapped: a batch of keys gives what each key gives alone
    (no state shared between the genomes of a batch), and other keys give other children."""
    a, b = _pop(2)
    keys = jax.random.split(jax.random.PRNGKey(7), 16)

    def one(key):
        if op == "crossover":
            return ops.block_crossover(key, a, b, 0.9)
        return ops.mutate(key, a, 1.0, 0.1)

    batched = np.asarray(jax.vmap(one)(keys))
    alone = np.stack([np.asarray(one(k)) for k in keys])
    np.testing.assert_allclose(batched, alone, rtol=0, atol=1e-6)
    assert len({row.tobytes() for row in alone}) > 1
