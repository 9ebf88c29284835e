"""The population split over devices: a 1-D ``Mesh`` with axis ``"pop"`` and ``shard_map``.

Per-genome work (placement, the ladder rollouts) is independent across genomes, so each device
runs the same per-world program on its slice of the population; global GA steps (elites,
tournaments, resampling) see the gathered, replicated fitness vector under ``jit``. Per-genome
keys are split from one key before sharding, so the result does not depend on the device count
(bit for bit on the CPU, where worlds run one after another under ``lax.map``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec as P

AXIS = "pop"


def population_mesh(num_devices: int | None = None, devices=None) -> Mesh:
    """A 1-D mesh over the first ``num_devices`` devices (all when None)."""
    devices = list(devices if devices is not None else jax.devices())
    n = len(devices) if num_devices is None else int(num_devices)
    if not 1 <= n <= len(devices):
        raise ValueError(f"asked for {n} devices; {len(devices)} available")
    return Mesh(np.array(devices[:n]), (AXIS,))


def over_population(fn, mesh: Mesh):
    """``fn(params, genomes[k, ...], keys[k, ...]) -> pytree of [k, ...]`` run with the batch
    split over ``mesh``; ``k`` is padded (with the last genome) to a multiple of the device
    count and the padding dropped from the outputs."""
    n = mesh.devices.size
    mapped = jax.shard_map(fn, mesh=mesh, in_specs=(P(), P(AXIS), P(AXIS)),
                           out_specs=P(AXIS), check_vma=False)

    def run(params, genomes, keys):
        k = genomes.shape[0]
        pad = (-k) % n
        if pad:
            genomes = jnp.concatenate([genomes, jnp.repeat(genomes[-1:], pad, axis=0)])
            keys = jnp.concatenate([keys, jnp.repeat(keys[-1:], pad, axis=0)])
        out = mapped(params, genomes, keys)
        return jax.tree.map(lambda x: x[:k], out) if pad else out

    return run
