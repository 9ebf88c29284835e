"""Speed levers of the physics, each checked against MuJoCo C on one fixed set of poses.

Every variant is a ``PhysicsConfig`` (solver, iterations, line search, timestep, integrator,
cone). The fixed pose set is the first ``--poses`` random sitting poses (the GA's sampler,
numpy-free, identical on every machine) that are placeable in the nominal world. For each
variant the MJX fitness is timed (compile apart) and its F per pose kept; with ``--c`` the
MuJoCo C engine scores the same poses in the same variation worlds under the baseline physics
(and, with ``--c-variants``, under each variant's). A lever is worth taking only if F does not
change: the table shows how many poses differ from the C baseline.

  python benchmarks/sweep_physics.py --object box --poses 1024 --variants base ls8 dt8 \
      --c --npz sweep.npz --csv sweep.csv
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
from _cli import device_info, peak_memory_gib, print_markdown, random_poses, scene_parser
from _cli import timed, write_csv

from nao_mjx import protocol
from nao_mjx import scene as scene_lib
from nao_mjx.config import Config, PhysicsConfig
from nao_mjx.fitness import make_fitness_fn

# name -> PhysicsConfig overrides of the default (Newton, 4 iterations, 4 line-search
# iterations, 4 ms, implicitfast, pyramidal cones).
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


def fixed_poses(scene, config: Config, count: int, seed: int = 0) -> np.ndarray:
    """``f32[count, 22]``: the first ``count`` random sitting poses of ``seed`` placeable in
    the nominal world (MuJoCo C placement)."""
    fitness_fn = make_fitness_fn(scene, config, engine="c")
    kept, batch = [], 0
    while sum(len(k) for k in kept) < count:
        genomes = np.asarray(random_poses(4 * count, seed + batch))
        ok = np.asarray(fitness_fn.placeable(genomes, jax.random.PRNGKey(0)))
        kept.append(genomes[ok])
        batch += 1
    fitness_fn.host.close()
    return np.concatenate(kept)[:count]


def _with_physics(config: Config, name: str) -> Config:
    return dataclasses.replace(config, physics=dataclasses.replace(PhysicsConfig(),
                                                                   **VARIANTS[name]))


def _save(path, scores):
    if path:
        np.savez_compressed(path, **{k.replace(":", "__"): v for k, v in scores.items()})


def run_benchmark(obj="box", height_cm=15.0, n_poses=256, variants=("base",), repeats=1,
                  mjx=True, c=False, c_variants=False, seed=0, npz=None,
                  config: Config | None = None):
    """One row per variant; returns (rows, {name: F}) with F arrays per engine and variant
    (saved to ``npz`` after every variant, so a cut-off run keeps what it finished)."""
    # The levers of MJX-JAX (Warp has its own: NOTES.md, "Throughput").
    config = config or Config(physics=dataclasses.replace(Config().physics, impl="jax"))
    base_scene = scene_lib.build_scene(obj, height_cm, config=config.scene)
    poses = fixed_poses(base_scene, config, n_poses, seed)
    scores = {"poses": poses}
    key = jax.random.PRNGKey(seed + 1)  # the same variation worlds for every variant

    def score(cfg, engine):
        scene = scene_lib.build_scene(obj, height_cm, physics=cfg.physics, config=cfg.scene)
        fitness_fn = make_fitness_fn(scene, cfg, engine=engine)
        first, steady = timed(fitness_fn, poses, key, repeats=repeats)
        fit, metrics = fitness_fn(poses, key)
        if fitness_fn.host is not None:
            fitness_fn.host.close()
        return np.asarray(fit), int(np.sum(np.asarray(metrics["unstable"]))), first, steady

    c_base = None
    if c:
        c_base, _, _, c_s = score(_with_physics(config, "base"), "c")
        scores["c:base"] = c_base
        print(f"MuJoCo C baseline: {len(poses)} poses, mean F {c_base.mean():.4f}, {c_s:.1f} s",
              flush=True)
    info = device_info()
    rows = []
    for name in variants:
        cfg = _with_physics(config, name)
        schedule = protocol.make_schedule(cfg.physics.timestep_s, cfg.fitness)
        row = {**info, "object": obj, "variant": name, "poses": n_poses,
               "steps_per_world": schedule.total_steps,
               **{k: v for k, v in dataclasses.asdict(cfg.physics).items() if k != "impl"}}
        if mjx:
            fit, unstable, first, steady = score(cfg, "mjx")
            scores[f"mjx:{name}"] = fit
            row.update({"compile_s": round(first - steady, 1), "steady_s": round(steady, 3),
                        "poses_per_s": round(n_poses / steady, 1),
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
            c_fit, _, _, c_s = score(cfg, "c")
            scores[f"c:{name}"] = c_fit
            row.update({"c_mean_F": round(float(c_fit.mean()), 4),
                        "c_differ_vs_c_base": int(np.sum(c_fit != c_base)),
                        "c_s": round(c_s, 2)})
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
    rows, _ = run_benchmark(args.object, args.height, args.poses, args.variants,
                            args.repeats, not args.no_mjx, args.c or args.c_variants,
                            args.c_variants, npz=args.npz)
    write_csv(rows, args.csv)
    print_markdown(rows, ["device", "variant", "steps_per_world", "compile_s", "steady_s",
                          "poses_per_s", "mean_F", "unstable", "differ_vs_mjx_base",
                          "differ_vs_c_base", "abs_dF_vs_c_base", "c_mean_F",
                          "c_differ_vs_c_base", "peak_mem_gib"])


if __name__ == "__main__":
    main()
