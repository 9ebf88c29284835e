"""Pure GA operators on genomes (``f32[22]`` radians, Table I order).

Each operator is written for one genome with an explicit key and batched with ``jax.vmap``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from nao_mjx import genome as genome_lib

LOWER = jnp.asarray(genome_lib.LOWER)
UPPER = jnp.asarray(genome_lib.UPPER)
_HIP_PITCH = genome_lib.HIP_PITCH


def repair(genome: jax.Array) -> jax.Array:
    """Clip every gene to its joint limits and set RHipYawPitch = LHipYawPitch (one motor)."""
    genome = jnp.clip(genome, LOWER, UPPER)
    return genome.at[genome_lib.R_HIP_YAW_PITCH].set(genome[genome_lib.L_HIP_YAW_PITCH])


def random_sitting_pose(key: jax.Array, sitting_delta_rad: float,
                        symmetric: bool = False) -> jax.Array:
    """One valid sitting pose: uniform inside the joint limits, both hip pitches in
    [lower, -delta] (flexed past delta), HipYawPitch coupled. ``f32[22]``.

    ``symmetric``: a left-right symmetric pose instead (the left side uniform where both sides
    can go, the right side its mirror image: ``genome.symmetric_genome``)."""
    key_genes, key_hips = jax.random.split(key)
    if not symmetric:
        genome = jax.random.uniform(key_genes, (genome_lib.NUM_GENES,), minval=LOWER,
                                    maxval=UPPER)
        hips = jax.random.uniform(key_hips, (2,), minval=LOWER[_HIP_PITCH],
                                  maxval=-jnp.asarray(sitting_delta_rad, jnp.float32))
        return repair(genome.at[_HIP_PITCH].set(hips))
    genome = jax.random.uniform(key_genes, (genome_lib.NUM_GENES,),
                                minval=jnp.asarray(genome_lib.SYMMETRIC_LOWER),
                                maxval=jnp.asarray(genome_lib.SYMMETRIC_UPPER))
    hip = jax.random.uniform(key_hips, (), minval=LOWER[_HIP_PITCH[0]],
                             maxval=-jnp.asarray(sitting_delta_rad, jnp.float32))
    genome = genome.at[_HIP_PITCH].set(hip)
    return repair(genome_lib.symmetric_genome(genome[genome_lib.SYMMETRIC_SOURCE], jnp))


def random_sitting_poses(key: jax.Array, num: int, sitting_delta_rad: float,
                         symmetric: bool = False) -> jax.Array:
    """``num`` valid sitting poses ``f32[num, 22]`` from one key (``random_sitting_pose``)."""
    keys = jax.random.split(key, num)
    return jax.vmap(random_sitting_pose, in_axes=(0, None, None))(keys, sitting_delta_rad,
                                                                 symmetric)


def tournament(key: jax.Array, fitness: jax.Array) -> jax.Array:
    """Index of the fitter of two uniformly drawn candidates (paper §V: tournament of two).

    Args:
      fitness: ``f32[n]``. Returns: ``i32[]``; a tie goes to the first candidate.
    """
    a, b = jax.random.randint(key, (2,), 0, fitness.shape[0])
    return jnp.where(fitness[b] > fitness[a], b, a)


def block_crossover(key: jax.Array, parent_a: jax.Array, parent_b: jax.Array,
                    cross_rate: float) -> jax.Array:
    """With probability ``cross_rate`` the child takes each of the four blocks whole from a
    uniformly chosen parent; otherwise it is a copy of ``parent_a``. ``f32[22]``."""
    key_do, key_pick = jax.random.split(key)
    from_b = jax.random.bernoulli(key_pick, 0.5, (genome_lib.NUM_BLOCKS,))
    from_b = from_b & jax.random.bernoulli(key_do, cross_rate)
    return jnp.where(from_b[genome_lib.BLOCK_OF_GENE], parent_b, parent_a)


def mutate(key: jax.Array, genome: jax.Array, mut_rate: float,
           max_delta_rad: float) -> jax.Array:
    """With probability ``mut_rate``, add beta ~ U[-max, max] to ONE uniformly chosen gene.

    One joint, as the paper's Table II (a single +3 deg on RWristYaw) and Fig. 4 ("single joint
    mutation level") show: a small local move, so elites' neighbours stay near them.
    """
    key_do, key_gene, key_beta = jax.random.split(key, 3)
    gene = jax.random.randint(key_gene, (), 0, genome.shape[0])
    beta = jax.random.uniform(key_beta, (), minval=-max_delta_rad, maxval=max_delta_rad)
    do = jax.random.bernoulli(key_do, mut_rate)
    return genome.at[gene].add(jnp.where(do, beta, 0.0))


def residual_resample(key: jax.Array, weights: jax.Array, num: int) -> jax.Array:
    """Residual resampling (Liu, Chen & Logvinenko): ``num`` indices ``i32[num]``.

    Each index i gets floor(num * w_i) deterministic copies (w normalised); the remaining
    R = num - sum(floor) are drawn with replacement from the residuals num * w_i - floor(.)
    (normalised). All-zero weights mean uniform weights.
    """
    n = weights.shape[0]
    weights = jnp.maximum(weights, 0.0)
    total = weights.sum()
    w = jnp.where(total > 0, weights / jnp.where(total > 0, total, 1.0), 1.0 / n)
    copies = jnp.floor(num * w).astype(jnp.int32)
    residual = num * w - copies
    # Deterministic part: slot s belongs to the index whose cumulative copy count passes s.
    slots = jnp.arange(num)
    cum = jnp.cumsum(copies)
    deterministic = jnp.searchsorted(cum, slots, side="right")
    num_fixed = cum[-1]
    drawn = jax.random.choice(key, n, (num,), replace=True,
                              p=residual / jnp.maximum(residual.sum(), 1e-12))
    return jnp.where(slots < num_fixed, deterministic, drawn).astype(jnp.int32)


def elites(fitness: jax.Array, num: int) -> jax.Array:
    """Indices ``i32[num]`` of the ``num`` fittest (stable: earlier index wins ties)."""
    return jnp.argsort(-fitness, stable=True)[:num].astype(jnp.int32)
