"""A whole GA generation end to end against the fitness alone on the same children batch.

For each |G| the GA step breeds 4|G| children (tournament, block crossover, mutation, repair),
evaluates them (pop x K worlds, the whole sequential ladder each), keeps elites and resamples;
the fitness alone then evaluates the very children that generation bred (the fitness stops
failed worlds early, so a batch's cost depends on its poses). Compile time apart from steady
state; "generation_over_fitness" is the median over ``--repeats`` generations.

  python benchmarks/bench_ga.py --object box --height 15 --engine mjx --pops 256 1024 \
      --csv ga.csv
"""

from __future__ import annotations

import time

import jax
import numpy as np
from _cli import device_info, peak_memory_gib, print_markdown, scene_parser, timed, write_csv

from nao_mjx import scene as scene_lib
from nao_mjx.config import Config, GAConfig
from nao_mjx.fitness import make_fitness_fn
from nao_mjx.search import make_search


def run_benchmark(obj="box", height_cm=15.0, pops=(8,), sample_factor=4, repeats=2,
                  engine="auto", config: Config | None = None) -> list[dict]:
    """One row per |G|: generation s, fitness-alone s on 4|G| children, their ratio."""
    cfg = config or Config()
    scene = scene_lib.build_scene(obj, height_cm, physics=cfg.physics, config=cfg.scene)
    fitness_fn = make_fitness_fn(scene, cfg, engine=engine)
    delta = float(np.deg2rad(cfg.fitness.sitting_delta_deg))
    info = device_info()
    rows = []
    for pop in pops:
        # target_fitness > 1: no early stop, every step breeds and evaluates.
        ga_cfg = GAConfig(population_size=pop, sample_factor=sample_factor, generations=10_000,
                          target_fitness=1.1)
        seen = {}  # the children batch the GA evaluated last (the fitness alone re-runs it)

        def recorded(params, genomes, key, n=ga_cfg.num_children, seen=seen):
            if genomes.shape[0] == n:
                jax.debug.callback(lambda g: seen.update(children=np.asarray(g)), genomes)
            return fitness_fn.evaluate(params, genomes, key)

        watched = fitness_fn._replace(evaluate=jax.jit(recorded))
        init, step, _ = make_search(watched, ga_cfg, delta, valid_fn=fitness_fn.placeable)
        state = jax.block_until_ready(init(jax.random.PRNGKey(0)))
        t0 = time.perf_counter()
        state, _ = jax.block_until_ready(step(state))
        gen_first = time.perf_counter() - t0
        jax.effects_barrier()
        fit_first, _ = timed(fitness_fn, seen["children"], jax.random.PRNGKey(2), repeats=0)
        gens, fits = [], []
        # With early exit a batch's cost depends on its poses: each generation is compared
        # with the fitness alone on the very children it bred.
        for _ in range(max(1, repeats)):
            t0 = time.perf_counter()
            state, _ = jax.block_until_ready(step(state))
            gens.append(time.perf_counter() - t0)
            jax.effects_barrier()
            t0 = time.perf_counter()
            jax.block_until_ready(fitness_fn(seen["children"], jax.random.PRNGKey(2)))
            fits.append(time.perf_counter() - t0)
        gen_s, fit_s = float(np.median(gens)), float(np.median(fits))
        row = {**info, "engine": fitness_fn.engine, "population": pop,
               "children": ga_cfg.num_children,
               "worlds": ga_cfg.num_children * cfg.variation.num_worlds,
               "generation_compile_s": round(max(gen_first - gen_s, 0.0), 2),
               "generation_s": round(gen_s, 4), "fitness_s": round(fit_s, 4),
               "fitness_compile_s": round(max(fit_first - fit_s, 0.0), 2),
               "generation_over_fitness": round(float(np.median(
                   np.asarray(fits) / np.asarray(gens))), 3),
               "children_per_s": round(ga_cfg.num_children / gen_s, 1),
               "peak_mem_gib": peak_memory_gib()}
        print(row, flush=True)
        rows.append(row)
    return rows


def main(argv=None):
    ap = scene_parser(__doc__, [2])
    ap.add_argument("--sample-factor", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--engine", default="auto", choices=("auto", "mjx", "c"))
    args = ap.parse_args(argv)
    rows = run_benchmark(args.object, args.height, tuple(args.pops), args.sample_factor,
                         args.repeats, args.engine)
    write_csv(rows, args.csv)
    print_markdown(rows, ["device", "engine", "population", "children", "worlds",
                          "generation_compile_s", "generation_s", "fitness_s",
                          "generation_over_fitness", "children_per_s", "peak_mem_gib"])


if __name__ == "__main__":
    main()
