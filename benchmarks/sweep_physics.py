"""Speed levers of the physics, each checked against MuJoCo C on one fixed set of poses.

Every variant is a ``PhysicsConfig`` (solver, iterations, line search, timestep, integrator).
The fixed pose set is the first ``--poses`` random sitting poses (numpy seed, identical on every
machine) that the host placement (``nao_mjx.reference.place``) accepts, so most of them reach
the rollout. For each variant the MJX fitness is timed (compile apart, steady state) and its F
per pose kept; with ``--c`` the MuJoCo C ladder (``bench_mujoco_c.ladder_in_c``, all cores)
scores the same poses under the baseline physics (and, with ``--c-variants``, each variant's).
F must not change: the table shows how many poses differ from the C baseline.

  python benchmarks/sweep_physics.py --object box --poses 1024 --variants base ls8 dt8 \
      --c --npz sweep.npz --csv sweep.csv
"""

from __future__ import annotations

import dataclasses
import time

import jax
import numpy as np
from _cli import print_markdown, scene_parser, write_csv
from bench_fitness import device_info, peak_memory_gib
from bench_mujoco_c import _random_genomes, ladder_in_c

from nao_mjx import reference
from nao_mjx import scene as scene_lib
from nao_mjx.config import FitnessConfig, PhysicsConfig

# name -> PhysicsConfig overrides of the default (Newton, 4 iterations, 4 line-search
# iterations, 4 ms, implicitfast, pyramidal cones). The default had 8 line-search iterations
# until the sweep of the third session ("ls8" now; NOTES.md, "Speed levers").
VARIANTS = {
    "base": {},
    "ls8": {"ls_iterations": 8},
    "it2": {"iterations": 2},
    "it1": {"iterations": 1},
    "cg8": {"solver": "CG", "iterations": 8},
    "cg4": {"solver": "CG", "iterations": 4},
    "dt6": {"timestep_s": 0.006},
    "dt8": {"timestep_s": 0.008},
    "euler": {"integrator": "Euler"},
    "elliptic": {"cone": "elliptic"},
    "it2_dt8": {"iterations": 2, "timestep_s": 0.008},
}


def fixed_poses(scene, cfg: FitnessConfig, count: int, seed: int = 0) -> np.ndarray:
    """f64[count, 22]: the first ``count`` placeable random sitting poses of ``seed``."""
    kept, batch = [], 0
    while len(kept) < count:
        for genome in _random_genomes(4 * count, seed + batch, cfg.sitting_delta_deg):
            _, info = reference.place(scene, cfg, genome)
            if info["is_sitting"] and info["placed"]:
                kept.append(genome)
                if len(kept) == count:
                    break
        batch += 1
    return np.stack(kept)


def _mjx_fitness(scene, cfg, poses, repeats):
    from nao_mjx.fitness import make_fitness_fn

    fitness_fn = make_fitness_fn(scene, cfg)
    genomes = jax.numpy.asarray(poses, jax.numpy.float32)
    key = jax.random.PRNGKey(1)
    t0 = time.perf_counter()
    fit, metrics = jax.block_until_ready(fitness_fn(genomes, key))
    first = time.perf_counter() - t0
    steady = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fitness_fn(genomes, key))
        steady = min(steady, time.perf_counter() - t0)
    return np.asarray(fit), int(np.sum(metrics["unstable"])), first - steady, steady


def _save(path, scores):
    if path:
        np.savez_compressed(path, **{k.replace(":", "__"): v for k, v in scores.items()})


def run_benchmark(obj="box", height_cm=15.0, n_poses=256, variants=("base",), repeats=1,
              mjx=True, c=False, c_variants=False, seed=0, npz=None):
    """One row per variant; returns (rows, {name: F}) with F arrays per engine and variant
    (saved to ``npz`` after every variant, so a cut-off run keeps what it finished)."""
    cfg = FitnessConfig()
    base_scene = scene_lib.build_scene(obj, height_cm)
    poses = fixed_poses(base_scene, cfg, n_poses, seed)
    scores = {"poses": poses}
    c_base = None
    if c:
        c_base, t = ladder_in_c(base_scene, poses, cfg)
        scores["c:base"] = c_base
        print(f"MuJoCo C baseline: {len(poses)} poses, mean F {c_base.mean():.4f}, "
              f"rollout {t['rollout_s']:.1f} s on {t['nthread']} threads", flush=True)
    info = device_info()
    rows = []
    for name in variants:
        physics = dataclasses.replace(PhysicsConfig(), **VARIANTS[name])
        scene = scene_lib.build_scene(obj, height_cm, physics=physics)
        n_steps = int(round(cfg.settle_s / physics.timestep_s)) + int(
            round(cfg.shake_s / physics.timestep_s))
        row = {**info, "object": obj, "variant": name, "poses": n_poses,
               "n_steps": n_steps, **{k: v for k, v in dataclasses.asdict(physics).items()
                                      if k != "impl"}}
        if mjx:
            fit, unstable, compile_s, steady = _mjx_fitness(scene, cfg, poses, repeats)
            scores[f"mjx:{name}"] = fit
            row.update({"compile_s": round(compile_s, 1), "steady_s": round(steady, 3),
                        "poses_per_s": round(n_poses / steady, 1),
                        "sim_s_per_s": round(n_poses * cfg.num_levels * (
                            cfg.settle_s + cfg.shake_s) / steady, 1),
                        "mean_F": round(float(fit.mean()), 4), "unstable": unstable,
                        "peak_mem_gib": peak_memory_gib()})
            if "mjx:base" in scores:
                row["differ_vs_mjx_base"] = int(np.sum(fit != scores["mjx:base"]))
            if c_base is not None:
                row["differ_vs_c_base"] = int(np.sum(fit != c_base))
                row["abs_dF_vs_c_base"] = round(float(np.abs(fit - c_base).mean()), 4)
        if c_base is not None and name == "base":
            row["c_mean_F"] = round(float(c_base.mean()), 4)
        if c_variants and name != "base":
            c_fit, t = ladder_in_c(scene, poses, cfg)
            scores[f"c:{name}"] = c_fit
            row.update({"c_mean_F": round(float(c_fit.mean()), 4),
                        "c_differ_vs_c_base": int(np.sum(c_fit != c_base)),
                        "c_rollout_s": round(t["rollout_s"], 2)})
        print(row, flush=True)
        rows.append(row)
        _save(npz, scores)
    return rows, scores


def main(argv=None):
    ap = scene_parser(__doc__, [])
    ap.add_argument("--poses", type=int, default=256)
    ap.add_argument("--variants", nargs="+", default=["base"], choices=list(VARIANTS))
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--no-mjx", action="store_true", help="MuJoCo C only")
    ap.add_argument("--c", action="store_true", help="score the poses in MuJoCo C (baseline)")
    ap.add_argument("--c-variants", action="store_true", help="and under every variant")
    ap.add_argument("--npz", default=None, help="save the poses and every F array here")
    args = ap.parse_args(argv)
    rows, scores = run_benchmark(args.object, args.height, args.poses, args.variants,
                             args.repeats, not args.no_mjx, args.c or args.c_variants,
                             args.c_variants, npz=args.npz)
    write_csv(rows, args.csv)
    print_markdown(rows, ["device", "variant", "n_steps", "compile_s", "steady_s",
                          "poses_per_s", "mean_F", "unstable", "differ_vs_mjx_base",
                          "differ_vs_c_base", "abs_dF_vs_c_base", "c_mean_F",
                          "c_differ_vs_c_base", "peak_mem_gib"])


if __name__ == "__main__":
    main()
