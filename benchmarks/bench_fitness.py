"""Throughput of the batched fitness against bare batched ``mjx.step`` on the same scene/batch.

For each population size P the fitness rolls out P x L worlds for ``n_steps`` steps (placement +
shake ladder + survival measurements). The baseline scans the same number of bare ``mjx.step``
calls over the same P x L worlds starting from the same placed, seated states (``--bare-state
seated``, the default; ``standing``: the robot standing on the floor, few contacts), so the
ratio shows the cost of placement + ladder + measurements. Compile time is reported apart from
steady state.

  python benchmarks/bench_fitness.py --object box --height 15 --pops 256 1024 4096 16384 \
      --csv fitness.csv
"""

from __future__ import annotations

import platform
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from _cli import print_markdown, scene_parser, write_csv
from mujoco import mjx

from nao_mjx import operators
from nao_mjx import scene as scene_lib
from nao_mjx.config import FitnessConfig
from nao_mjx.fitness import make_fitness_fn, world_map_fn
from nao_mjx.rollout import SeatedLadder, params_from_config


def _timed(fn, *args, repeats=2):
    """(first-call seconds incl. compile, best steady-state seconds) of a jitted call."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return first, best


def _bare_step_fn(scene, n_steps, batching="auto"):
    """n_steps of bare mjx.step per world, worlds batched as the fitness batches them."""
    mx = scene.mjx_model
    world_map = world_map_fn(batching)

    def one_world(_, d, __):
        return jax.lax.scan(lambda x, _: (mjx.step(mx, x), None), d, None,
                            length=n_steps)[0].qpos

    @jax.jit
    def run(data):
        return world_map(one_world, None, (data, jnp.zeros(data.qpos.shape[0])))

    return run


def _seated_batch(scene, cfg, genomes, levels, batching="auto"):
    """The placed (seated) worlds the fitness starts from, each repeated ``levels`` times."""
    ladder = SeatedLadder(scene, cfg)
    params = params_from_config(scene, cfg)
    world_map = world_map_fn(batching)
    keys = jax.random.split(jax.random.PRNGKey(1), genomes.shape[0])
    data, _ = jax.jit(lambda g, k: world_map(ladder.place, params, (g, k)))(genomes, keys)
    return jax.tree.map(lambda x: jnp.repeat(x, levels, axis=0), data)


def _bare_batch(scene, worlds):
    qpos = scene_lib.standing_qpos(scene, xy=(-0.5, 0.0))
    d = mjx.make_data(scene.mj_model).replace(
        qpos=jnp.asarray(qpos, jnp.float32),
        ctrl=jnp.asarray(scene_lib.posture_ctrl(scene, qpos), jnp.float32))
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (worlds,) + x.shape), d)


def peak_memory_gib() -> float | None:
    """Peak device memory of this process so far (GiB; None where the backend has no stats)."""
    stats = jax.devices()[0].memory_stats() or {}
    peak = stats.get("peak_bytes_in_use")
    return None if peak is None else round(peak / 2**30, 2)


def _is_oom(err: Exception) -> bool:
    text = str(err)
    return "RESOURCE_EXHAUSTED" in text or "Out of memory" in text or "out of memory" in text


def device_info() -> dict:
    dev = jax.devices()[0]
    batching = "lax.map" if jax.default_backend() == "cpu" else "vmap"
    return {"device": f"{dev.platform}:{getattr(dev, 'device_kind', '?')}", "batching": batching,
            "jax": jax.__version__, "mujoco": mujoco.__version__,
            "python": platform.python_version()}


def run_benchmark(obj="box", height_cm=15.0, pops=(8,), repeats=2, bare=True,
                  cfg: FitnessConfig | None = None, seed=0,
                  bare_state="seated", devices: int = 1) -> list[dict]:
    """One row per population size: compile s, steady s, poses/s, steps/s, bare steps/s.

    Args:
      bare_state: ``seated`` (the fitness's own placed worlds) or ``standing``.
      devices: split the population over this many local devices (``nao_mjx.sharding``);
        the bare baseline stays on one device, so compare its rows across device counts.
    Sizes run in the given order; the first that runs out of device memory gets a row with
    ``status: oom`` and ends the sweep (so ascending ``pops`` find the largest that fits).
    ``peak_mem_gib`` is the process's peak device memory so far (monotone over the sweep).
    """
    cfg = cfg or FitnessConfig()
    scene = scene_lib.build_scene(obj, height_cm)
    mesh = None
    if devices > 1:
        from nao_mjx import sharding

        mesh = sharding.population_mesh(devices)
    fitness_fn = make_fitness_fn(scene, cfg, mesh=mesh)
    n_steps = int(round(cfg.settle_s / scene.physics.timestep_s)) + int(
        round(cfg.shake_s / scene.physics.timestep_s))
    levels = cfg.num_levels
    info = device_info()
    rows = []
    for pop in pops:
        genomes = operators.random_sitting_poses(jax.random.PRNGKey(seed), pop,
                                                 np.deg2rad(cfg.sitting_delta_deg))
        worlds = pop * levels
        row = {**info, "devices": devices, "object": obj, "height_cm": height_cm, "pop": pop,
               "worlds": worlds,
               "n_steps": n_steps}
        try:
            first, steady = _timed(fitness_fn, genomes, jax.random.PRNGKey(1),
                                   repeats=repeats)
        except Exception as err:  # noqa: BLE001 - only out-of-memory ends the sweep quietly
            if not _is_oom(err):
                raise
            rows.append({**row, "status": "oom"})
            print(rows[-1], flush=True)
            break
        row.update({"status": "ok", "compile_s": round(first - steady, 2),
                    "steady_s": round(steady, 4), "poses_per_s": round(pop / steady, 1),
                    "steps_per_s": round(worlds * n_steps / steady),
                    "peak_mem_gib": peak_memory_gib()})
        print(row, flush=True)
        if bare:
            bare_fn = _bare_step_fn(scene, n_steps)
            batch = (_seated_batch(scene, cfg, genomes, levels) if bare_state == "seated"
                     else _bare_batch(scene, worlds))
            b_first, b_steady = _timed(bare_fn, batch, repeats=repeats)
            row.update({"bare_state": bare_state, "bare_compile_s": round(b_first - b_steady, 2),
                        "bare_steps_per_s": round(worlds * n_steps / b_steady),
                        "fitness_over_bare": round(b_steady / steady, 3),
                        "peak_mem_gib": peak_memory_gib()})
        rows.append(row)
        print(row, flush=True)
    return rows


def print_table(rows):
    print_markdown(rows, ["device", "devices", "pop", "worlds", "n_steps", "status", "compile_s",
                          "steady_s", "poses_per_s", "steps_per_s", "bare_state",
                          "bare_steps_per_s", "fitness_over_bare", "peak_mem_gib"])


def main(argv=None):
    ap = scene_parser(__doc__, [8, 32])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--no-bare", action="store_true")
    ap.add_argument("--bare-state", choices=("seated", "standing"), default="seated")
    ap.add_argument("--devices", type=int, default=1,
                    help="split the population over N local devices (scaling runs)")
    ap.add_argument("--settle-s", type=float, default=None)
    ap.add_argument("--shake-s", type=float, default=None,
                    help="with --settle-s: a short rollout for a memory probe (the scan "
                         "carries one state per world, so memory does not grow with steps)")
    args = ap.parse_args(argv)
    short = {k: v for k, v in (("settle_s", args.settle_s), ("shake_s", args.shake_s))
             if v is not None}
    cfg = FitnessConfig(**short)
    rows = run_benchmark(args.object, args.height, tuple(args.pops), args.repeats,
                         not args.no_bare, cfg=cfg, bare_state=args.bare_state,
                         devices=args.devices)
    write_csv(rows, args.csv)
    print_table(rows)


if __name__ == "__main__":
    main()
