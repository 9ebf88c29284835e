"""Throughput of the fitness, engine by engine, on the same poses and the same protocol.

For each engine (``--engines c mjx mjx-warp``: MuJoCo C, MJX-JAX, MJX on MuJoCo Warp),
population kind (``--sets random late``: the GA's random initial set, or a converged late
generation: mutants of one seated pose) and population size P,
the fitness scores P poses in K variation worlds each (P x K worlds of ``steps_per_world``
steps when nothing stops early). Reported: compile time apart from steady state, poses/s,
protocol steps/s (P x K x steps_per_world per second: what a full rollout would have
simulated), and for MuJoCo C the steps it really simulated (early exit), also with
``--no-early-exit`` (``c-full``) for comparison. MJX stops failed worlds too, a stage (1 s)
at a time (``rollout.MJXLadder.ladder``); its simulated steps are not counted. For MJX,
``--bare`` adds bare batched ``mjx.step`` over the same placed worlds as the baseline of the
fitness's own overhead.

  python benchmarks/bench_fitness.py --object box --height 15 --engines c mjx --pops 32 \
      --sets random late --csv fitness.csv
"""

from __future__ import annotations

import dataclasses
import time

import jax
import numpy as np
from _cli import (device_info, is_oom, late_generation, peak_memory_gib, print_markdown,
                  random_poses, scene_parser, seated_worlds, timed, write_csv)
from mujoco import mjx

from nao_mjx import protocol
from nao_mjx import scene as scene_lib
from nao_mjx.config import Config
from nao_mjx.fitness import make_fitness_fn, world_map_fn


def poses_of(kind: str, pop: int, seed: int = 0):
    """The benchmark's pose sets: ``random`` (the GA's sampler) or ``late`` (mutants of the
    hand-made seated demo pose)."""
    if kind == "random":
        return random_poses(pop, seed)
    if kind == "late":
        return late_generation(pop, seed)
    raise ValueError(f"unknown pose set {kind!r}")


def _bare_step_fn(scene, n_steps):
    """n_steps of bare mjx.step per world, worlds batched as the fitness batches them."""
    mx = scene.mjx_model
    world_map = world_map_fn("auto")

    def one_world(_, d):
        return jax.lax.scan(lambda x, _: (mjx.step(mx, x), None), d, None,
                            length=n_steps)[0].qpos

    return jax.jit(lambda data: world_map(one_world, None, (data,)))


def run_benchmark(obj="box", height_cm=15.0, pops=(8,), engines=("c",), sets=("random",),
                  repeats=2, early_exit_off=False, bare=False, config: Config | None = None,
                  seed=0) -> list[dict]:
    """One row per (engine, pose set, population): compile s, steady s, poses/s, steps/s."""
    cfg = config or Config()
    scene = scene_lib.build_scene(obj, height_cm, physics=cfg.physics, config=cfg.scene)
    schedule = protocol.make_schedule(scene.mj_model.opt.timestep, cfg.fitness)
    k = cfg.variation.num_worlds
    info = device_info()
    rows = []
    variants = [(e, True) for e in engines] + ([("c", False)] if early_exit_off else [])
    for engine, early in variants:
        run_cfg = cfg
        if engine.startswith("mjx"):  # mjx: MJX-JAX; mjx-warp: MuJoCo Warp (NVIDIA GPUs)
            impl = "warp" if engine == "mjx-warp" else "jax"
            run_cfg = dataclasses.replace(cfg, physics=dataclasses.replace(cfg.physics,
                                                                           impl=impl))
            scene = scene_lib.build_scene(obj, height_cm, physics=run_cfg.physics,
                                          config=cfg.scene)
        fitness_fn = make_fitness_fn(scene, run_cfg, engine=engine.split("-")[0])
        host = fitness_fn.host
        if host is not None:
            host.early_exit = early
        name = engine if early else "c-full"
        for kind in sets:
            for pop in pops:
                genomes = poses_of(kind, pop, seed)
                row = {**info, "engine": name, "object": obj, "height_cm": height_cm,
                       "poses": kind, "pop": pop, "worlds": pop * k, "worlds_per_pose": k,
                       "steps_per_world": schedule.total_steps}
                before = host.steps_simulated if host is not None else 0
                try:
                    first, steady = timed(fitness_fn, genomes, jax.random.PRNGKey(1),
                                          repeats=repeats)
                except Exception as err:  # noqa: BLE001 - only out-of-memory ends quietly
                    if not is_oom(err):
                        raise
                    rows.append({**row, "status": "oom"})
                    print(rows[-1], flush=True)
                    break
                fitness, _ = fitness_fn(genomes, jax.random.PRNGKey(1))
                protocol_steps = pop * k * schedule.total_steps
                row.update({"status": "ok", "compile_s": round(max(first - steady, 0.0), 2),
                            "steady_s": round(steady, 4), "poses_per_s": round(pop / steady, 1),
                            "protocol_steps_per_s": round(protocol_steps / steady),
                            "mean_F": round(float(np.mean(np.asarray(fitness))), 4),
                            "peak_mem_gib": peak_memory_gib()})
                if host is not None:
                    # first call, `repeats` timed calls and the F call above
                    simulated = (host.steps_simulated - before) / (repeats + 2)
                    row.update({"simulated_steps_per_pose": round(simulated / pop),
                                "simulated_steps_per_s": round(simulated / steady)})
                if bare and engine.startswith("mjx"):
                    bare_fn = _bare_step_fn(scene, schedule.total_steps)
                    batch = seated_worlds(scene, cfg, genomes)
                    b_first, b_steady = timed(bare_fn, batch, repeats=repeats)
                    row.update({"bare_compile_s": round(b_first - b_steady, 2),
                                "bare_steps_per_s": round(protocol_steps / b_steady),
                                "fitness_over_bare": round(b_steady / steady, 3)})
                rows.append(row)
                print(row, flush=True)
        if host is not None:
            host.close()
    return rows


def print_table(rows):
    print_markdown(rows, ["device", "host_cores", "engine", "poses", "pop", "worlds",
                          "steps_per_world", "status", "compile_s", "steady_s", "poses_per_s",
                          "protocol_steps_per_s", "simulated_steps_per_pose",
                          "simulated_steps_per_s", "bare_steps_per_s", "fitness_over_bare",
                          "mean_F", "peak_mem_gib"])


def main(argv=None):
    ap = scene_parser(__doc__, [8, 32])
    ap.add_argument("--engines", nargs="+", default=["c"], choices=("c", "mjx", "mjx-warp"))
    ap.add_argument("--sets", nargs="+", default=["random"], choices=("random", "late"))
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--no-early-exit", action="store_true",
                    help="also time the C engine without early exit (c-full)")
    ap.add_argument("--bare", action="store_true", help="MJX: bare mjx.step baseline too")
    ap.add_argument("--worlds", type=int, default=None, help="variation worlds K per pose")
    ap.add_argument("--short", action="store_true",
                    help="a short protocol (0.2 s windows): memory probes and smoke runs")
    args = ap.parse_args(argv)
    cfg = Config()
    if args.worlds:
        cfg = dataclasses.replace(cfg, variation=dataclasses.replace(
            cfg.variation, num_worlds=args.worlds))
    if args.short:
        cfg = dataclasses.replace(cfg, fitness=dataclasses.replace(
            cfg.fitness, settle_s=0.2, drive_s=0.5, hold_s=0.2))
    t0 = time.perf_counter()
    rows = run_benchmark(args.object, args.height, tuple(args.pops), tuple(args.engines),
                         tuple(args.sets), args.repeats, args.no_early_exit, args.bare, cfg)
    write_csv(rows, args.csv)
    print_table(rows)
    print(f"\n({time.perf_counter() - t0:.0f} s in all)")


if __name__ == "__main__":
    main()
