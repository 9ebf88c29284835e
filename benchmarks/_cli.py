"""What every benchmark script shares: the argument parser, timing, device facts, the pose
sets, CSV and Markdown output. One definition each."""

from __future__ import annotations

import argparse
import csv
import platform
import time


def scene_parser(doc: str, pops_default, jax_runtime: bool = True) -> argparse.ArgumentParser:
    """``--object --height --pops --csv``; prepares XLA and the compilation cache first."""
    if jax_runtime:
        from nao_mjx import runtime

        runtime.prepare_xla_env()
        runtime.enable_compilation_cache()
    ap = argparse.ArgumentParser(description=doc,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--object", default="box", choices=("box", "ball"))
    ap.add_argument("--height", type=float, default=15.0)
    ap.add_argument("--pops", type=int, nargs="+", default=list(pops_default))
    ap.add_argument("--csv", default=None)
    return ap


def timed(fn, *args, repeats: int = 2, stat: str = "min"):
    """(first-call seconds incl. compile, steady-state seconds: the ``min`` or ``median`` of
    ``repeats`` calls) of ``fn(*args)``; JAX results are waited for."""
    import jax
    import numpy as np

    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return first, float(np.median(times) if stat == "median" else np.min(times))


def device_info() -> dict:
    """The device, its batching, the host's cores and the versions (jaxlib included)."""
    import jax
    import jaxlib
    import mujoco

    from nao_mjx import mujoco_c

    dev = jax.devices()[0]
    batching = "lax.map" if jax.default_backend() == "cpu" else "vmap"
    return {"device": f"{dev.platform}:{getattr(dev, 'device_kind', '?')}", "batching": batching,
            "host_cores": mujoco_c.host_threads(), "jax": jax.__version__,
            "jaxlib": jaxlib.__version__, "mujoco": mujoco.__version__,
            "python": platform.python_version()}


def peak_memory_gib() -> float | None:
    """Peak device memory of this process so far (GiB; None where the backend has no stats)."""
    import jax

    stats = jax.devices()[0].memory_stats() or {}
    peak = stats.get("peak_bytes_in_use")
    return None if peak is None else round(peak / 2**30, 2)


def is_oom(err: Exception) -> bool:
    text = str(err)
    return "RESOURCE_EXHAUSTED" in text or "Out of memory" in text or "out of memory" in text


def random_poses(count: int, seed: int = 0, delta_deg: float = 45.0):
    """``f32[count, 22]``: the GA's own sampler of valid sitting poses (a random initial set)."""
    import jax
    import numpy as np

    from nao_mjx import operators

    return operators.random_sitting_poses(jax.random.PRNGKey(seed), count,
                                          np.deg2rad(delta_deg))


def late_generation(count: int, seed: int = 0, parent=None, mutations: int = 2):
    """``f32[count, 22]``: a converged population, as a GA's late generation holds: copies of
    one seated pose (the hand-made demo when None), each with ``mutations`` of the GA's own
    single-gene mutations (|beta| <= 5 deg), repaired."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from nao_mjx import genome as genome_lib
    from nao_mjx import operators

    parent = (genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG) if parent is None
              else np.asarray(parent, np.float32))
    pop = jnp.broadcast_to(jnp.asarray(parent), (count, genome_lib.NUM_GENES))
    key = jax.random.PRNGKey(seed)
    for _ in range(mutations):
        key, sub = jax.random.split(key)
        pop = jax.vmap(operators.mutate, in_axes=(0, 0, None, None))(
            jax.random.split(sub, count), pop, 1.0, float(np.deg2rad(5.0)))
    return jax.vmap(operators.repair)(pop)


def seated_worlds(scene, cfg, genomes):
    """The placed (seated) MJX states the fitness starts from, one per (pose, world) in the
    nominal placement (``f32`` ``mjx.Data`` batch of P x K)."""
    import jax
    import jax.numpy as jnp

    from nao_mjx import protocol
    from nao_mjx.fitness import _params, world_map_fn
    from nao_mjx.rollout import MJXLadder

    ladder = MJXLadder(scene, cfg.fitness, protocol.make_schedule(
        scene.mj_model.opt.timestep, cfg.fitness))
    params = _params(scene, cfg.fitness, None)
    k = cfg.variation.num_worlds
    worlds = jnp.repeat(genomes, k, axis=0)
    world_map = world_map_fn("auto")
    data, _ = jax.jit(lambda g: world_map(
        lambda p, x: ladder.place(p, x, jnp.zeros(2, jnp.float32)), params, (g,)))(worlds)
    return data


def write_csv(rows: list[dict], path: str | None) -> None:
    if path:
        with open(path, "w", newline="") as f:
            names = list(dict.fromkeys(k for r in rows for k in r))  # union, first-seen order
            writer = csv.DictWriter(f, fieldnames=names)
            writer.writeheader()
            writer.writerows(rows)


def print_markdown(rows: list[dict], keys=None) -> None:
    keys = [k for k in (keys or list(rows[0])) if any(k in r for r in rows)]
    print("\n| " + " | ".join(keys) + " |\n|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join(str(r.get(k, "")) for k in keys) + " |")


def read_run(run_dir):
    """(pose ``f32[22]``, object, seat height [cm], object height [cm], config set down where
    the run was, its ``verification``) of an ``evolve`` output folder: its ``result.json``'s
    checked pose as ``--start`` reads it, and its ``config.toml`` (OSError, ValueError or
    KeyError where either is missing or damaged)."""
    import json
    from pathlib import Path

    from nao_mjx import config as config_lib
    from nao_mjx import placement
    from nao_mjx import results as results_lib

    d = Path(run_dir)
    genome, obj, seat, height, ahead = results_lib.read_start_file(d / "result.json")
    held = json.loads((d / "result.json").read_text())["verification"]
    cfg = config_lib.load_toml(d / "config.toml")
    if ahead is not None:
        cfg = placement.with_placement(cfg, ahead)
    return genome, obj, seat, height, cfg, held
