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
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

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
    replicated = NamedSharding(mesh, P())

    def run(params, genomes, keys):
        # Everything around the per-genome work stays replicated: the GA's reductions (mean,
        # std, argmax) then run whole on every device, in the single-device order, instead
        # of as partial sums whose rounding depends on the device count and process layout.
        genomes, keys = jax.lax.with_sharding_constraint((genomes, keys), replicated)
        k = genomes.shape[0]
        pad = (-k) % n
        if pad:
            genomes = jnp.concatenate([genomes, jnp.repeat(genomes[-1:], pad, axis=0)])
            keys = jnp.concatenate([keys, jnp.repeat(keys[-1:], pad, axis=0)])
        out = mapped(params, genomes, keys)
        out = jax.tree.map(lambda x: x[:k], out) if pad else out
        return jax.lax.with_sharding_constraint(out, replicated)

    return run


def uncommitted(tree):
    """``tree`` with each ``jax.Array`` as an uncommitted copy (no device of its own: a program
    that reads it takes it to the devices it runs on).

    Why: under ``runtime.HOIST_CONSTANTS`` the arrays a sharded program closes over (MJX's
    model, put on one device by ``mjx.put_model``) are arguments of it, and an array committed
    to one device cannot feed a program over several: JAX refuses it."""
    return jax.tree.map(lambda x: jnp.asarray(np.asarray(x)) if isinstance(x, jax.Array) else x,
                        tree)


# ---------------------------------------------------------------------------------------------
# Several processes (hosts): jax.distributed, one global mesh, one writer.
# ---------------------------------------------------------------------------------------------

ENV_VARS = ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID")


def distributed_settings(coordinator: str | None = None, num_processes: int | None = None,
                         process_id: int | None = None) -> tuple | None:
    """(coordinator, num_processes, process_id) from the arguments, else from ``ENV_VARS``;
    None when none is given (one process). Raises ValueError when only some are given."""
    import os

    values = [coordinator, num_processes, process_id]
    for i, name in enumerate(ENV_VARS):
        if values[i] is None and os.environ.get(name):
            values[i] = os.environ[name]
    if all(v is None for v in values):
        return None
    if any(v is None for v in values):
        missing = [f"--{n}" for n, v in zip(("coordinator", "num-processes", "process-id"),
                                              values) if v is None]
        raise ValueError("several processes need --coordinator HOST:PORT, --num-processes N "
                         f"and --process-id I (or {', '.join(ENV_VARS)}); missing "
                         + ", ".join(missing))
    try:
        num, pid = int(values[1]), int(values[2])
    except ValueError:
        raise ValueError("--num-processes and --process-id must be integers") from None
    if num < 1 or not 0 <= pid < num:
        raise ValueError(f"need --num-processes >= 1 and 0 <= --process-id < {num}; "
                         f"got {num} and {pid}")
    host, _, port = str(values[0]).rpartition(":")
    if not host or not port.isascii() or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(f"--coordinator must be HOST:PORT with a port in 1..65535, got "
                         f"{values[0]!r}")
    if num > 65536:
        raise ValueError(f"--num-processes {num}: at most 65536")
    return str(values[0]), num, pid


# How long a process waits for the coordinator and its peers at start-up [s].
STARTUP_TIMEOUT_S = 120


class DistributedError(RuntimeError):
    """The processes of a run could not join (a fault of the environment: exit 1)."""


def initialize_distributed(settings: tuple | None, timeout_s: int = STARTUP_TIMEOUT_S) -> bool:
    """Join the multi-process run (``jax.distributed.initialize``) before any other JAX call;
    every process then sees all processes' devices in ``jax.devices()``. On the CPU the
    cross-process collectives are gloo's (jax's default). Raises ``DistributedError`` naming
    the coordinator when the processes do not join within ``timeout_s``."""
    if settings is None or settings[1] == 1:
        return False
    import os
    import sys
    import threading

    coordinator, num, pid = settings
    message = (f"error: process {pid} of {num} could not join the run at coordinator "
               f"{coordinator} within {timeout_s} s (is every process started, the "
               "coordinator's address right and its port open?)")

    def give_up():
        # JAX's own timeout ends the process with a C++ abort and a stack trace: end first,
        # with one line (initialize blocks in C++ with the GIL released, so this runs).
        print(message, file=sys.stderr, flush=True)
        os._exit(1)

    watchdog = threading.Timer(timeout_s, give_up)
    watchdog.daemon = True
    watchdog.start()
    try:
        jax.distributed.initialize(coordinator_address=coordinator, num_processes=num,
                                   process_id=pid, initialization_timeout=timeout_s + 60)
    except Exception as err:  # noqa: BLE001 - jax raises XlaRuntimeError kinds here
        raise DistributedError(message[len("error: "):] + f" ({type(err).__name__})") from None
    finally:
        watchdog.cancel()
    # Per-process work (discovery, host arrays) stays on this process's own device; the
    # default would be global device 0, which only process 0 can address.
    jax.config.update("jax_default_device", jax.local_devices()[0])
    return True


def is_primary() -> bool:
    """Process 0 writes results and checkpoints; the others only compute."""
    return jax.process_index() == 0


def to_host(tree):
    """numpy copies of a pytree's leaves, also of global arrays other processes hold parts of
    (gathered; every process must call this at the same point, like any collective)."""
    def one(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            if x.is_fully_replicated:
                return np.asarray(x.addressable_data(0))
            from jax.experimental import multihost_utils

            return np.asarray(multihost_utils.process_allgather(x, tiled=True))
        return np.asarray(x)

    return jax.tree.map(one, tree)
