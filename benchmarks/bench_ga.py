"""A whole GA generation end to end against the fitness alone on the same children batch.

For each |G| the GA step breeds 4|G| children (tournament, block crossover, mutation, repair),
evaluates them (pop x L worlds), keeps elites and resamples; the fitness alone evaluates a
batch of the same size. Compile time apart from steady state.

  python benchmarks/bench_ga.py --object box --height 15 --pops 256 1024 --csv ga.csv
"""

from __future__ import annotations

import time

import jax
import numpy as np
from _cli import print_markdown, scene_parser, write_csv
from bench_fitness import device_info, peak_memory_gib

from nao_mjx import operators
from nao_mjx import scene as scene_lib
from nao_mjx.config import FitnessConfig, GAConfig
from nao_mjx.fitness import make_fitness_fn
from nao_mjx.ga import make_ga


def _best_of(fn, repeats):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best


def run_benchmark(obj="box", height_cm=15.0, pops=(8,), sample_factor=4, repeats=2,
                  cfg: FitnessConfig | None = None) -> list[dict]:
    """One row per |G|: generation s, fitness-alone s on 4|G| children, their ratio."""
    cfg = cfg or FitnessConfig()
    scene = scene_lib.build_scene(obj, height_cm)
    fitness_fn = make_fitness_fn(scene, cfg)
    delta = float(np.deg2rad(cfg.sitting_delta_deg))
    info = device_info()
    rows = []
    for pop in pops:
        # target_fitness > 1: no early stop, every step breeds and evaluates.
        ga_cfg = GAConfig(population_size=pop, sample_factor=sample_factor, generations=10_000,
                          target_fitness=1.1)
        init, step, _ = make_ga(fitness_fn, ga_cfg, delta, valid_fn=fitness_fn.placeable)
        state = jax.block_until_ready(init(jax.random.PRNGKey(0)))
        t0 = time.perf_counter()
        state, _ = jax.block_until_ready(step(state))
        gen_first = time.perf_counter() - t0
        holder = {"s": state}

        def one_generation(holder=holder, step=step):
            holder["s"], stats = step(holder["s"])
            return stats

        gen_s = _best_of(one_generation, repeats)
        children = operators.random_sitting_poses(jax.random.PRNGKey(1), ga_cfg.num_children,
                                                  delta)
        t0 = time.perf_counter()
        jax.block_until_ready(fitness_fn(children, jax.random.PRNGKey(2)))
        fit_first = time.perf_counter() - t0
        fit_s = _best_of(lambda c=children: fitness_fn(c, jax.random.PRNGKey(2)), repeats)
        row = {**info, "population": pop, "children": ga_cfg.num_children,
               "worlds": ga_cfg.num_children * cfg.num_levels,
               "generation_compile_s": round(gen_first - gen_s, 2),
               "generation_s": round(gen_s, 4), "fitness_s": round(fit_s, 4),
               "fitness_compile_s": round(fit_first - fit_s, 2),
               "generation_over_fitness": round(fit_s / gen_s, 3),
               "children_per_s": round(ga_cfg.num_children / gen_s, 1),
               "peak_mem_gib": peak_memory_gib()}
        print(row, flush=True)
        rows.append(row)
    return rows


def main(argv=None):
    ap = scene_parser(__doc__, [2])
    ap.add_argument("--sample-factor", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args(argv)
    rows = run_benchmark(args.object, args.height, tuple(args.pops), args.sample_factor,
                         args.repeats)
    write_csv(rows, args.csv)
    print_markdown(rows, ["device", "population", "children", "worlds",
                          "generation_compile_s", "generation_s", "fitness_s",
                          "generation_over_fitness", "children_per_s", "peak_mem_gib"])


if __name__ == "__main__":
    main()
