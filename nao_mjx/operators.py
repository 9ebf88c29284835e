"""Pure GA operators on genomes (``f32[22]`` radians, Table I order).

Each operator is written for one genome with an explicit key and batched with ``jax.vmap``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from nao_mjx import genome as genome_lib

LOWER = jnp.asarray(genome_lib.LOWER)
UPPER = jnp.asarray(genome_lib.UPPER)
_HIP_PITCH = np.array([genome_lib.GENE_INDEX["LHipPitch"], genome_lib.GENE_INDEX["RHipPitch"]])


def repair(genome: jax.Array) -> jax.Array:
    """Clip every gene to its joint limits and set RHipYawPitch = LHipYawPitch (one motor)."""
    genome = jnp.clip(genome, LOWER, UPPER)
    return genome.at[genome_lib.R_HIP_YAW_PITCH].set(genome[genome_lib.L_HIP_YAW_PITCH])


def random_sitting_pose(key: jax.Array, sitting_delta_rad: float) -> jax.Array:
    """One valid sitting pose: uniform inside the joint limits, both hip pitches in
    [lower, -delta] (flexed past delta), HipYawPitch coupled. ``f32[22]``."""
    key_genes, key_hips = jax.random.split(key)
    genome = jax.random.uniform(key_genes, (genome_lib.NUM_GENES,), minval=LOWER, maxval=UPPER)
    hips = jax.random.uniform(key_hips, (2,), minval=LOWER[_HIP_PITCH],
                              maxval=-jnp.asarray(sitting_delta_rad, jnp.float32))
    return repair(genome.at[_HIP_PITCH].set(hips))


def random_sitting_poses(key: jax.Array, num: int, sitting_delta_rad: float) -> jax.Array:
    """``num`` valid sitting poses ``f32[num, 22]`` from one key."""
    keys = jax.random.split(key, num)
    return jax.vmap(random_sitting_pose, in_axes=(0, None))(keys, sitting_delta_rad)
