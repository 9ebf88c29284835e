"""Do the engines agree? The same poses in the same variation worlds scored by MuJoCo C
(float64, the reference), MJX-JAX and MJX-Warp: how many poses' F differ from C's, how many
levels apart, and the time each took (compile included in the first call, apart).

Poses: the hand-made test poses plus ``--poses`` random valid sitting poses (the GA's sampler).
An engine that is not available here (MJX-Warp needs warp-lang and an NVIDIA GPU) is skipped
with a line saying why.

  python benchmarks/engines_agree.py --object box --height 15 --poses 1024 --impls jax warp
"""

from __future__ import annotations

import dataclasses
import time
import traceback

import jax
import numpy as np
from _cli import device_info, print_markdown, random_poses, scene_parser, write_csv

from nao_mjx import genome as genome_lib
from nao_mjx import scene as scene_lib
from nao_mjx.config import Config
from nao_mjx.fitness import make_fitness_fn


def hand_made() -> np.ndarray:
    """The demo seat, NAOqi's Sit and Stand (f32[3, 22])."""
    return np.stack([genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG),
                     genome_lib.posture_genome("Sit"), genome_lib.posture_genome("Stand")])


def score(scene_args, cfg: Config, engine: str, genomes, key, chunk: int):
    scene = scene_lib.build_scene(*scene_args, physics=cfg.physics, config=cfg.scene)
    fitness_fn = make_fitness_fn(scene, cfg, engine=engine)
    t0 = time.perf_counter()
    first = fitness_fn(genomes[:chunk], key)
    jax.block_until_ready(first)
    t_first = time.perf_counter() - t0
    parts, t0 = [], time.perf_counter()
    for i in range(0, genomes.shape[0], chunk):
        parts.append(jax.device_get(fitness_fn(genomes[i:i + chunk], key)))
    steady = time.perf_counter() - t0
    fitness = np.concatenate([np.asarray(f) for f, _ in parts])
    metrics = {k: np.concatenate([np.asarray(m[k]) for _, m in parts]) for k in parts[0][1]}
    if fitness_fn.host is not None:
        fitness_fn.host.close()
    return fitness, metrics, t_first, steady


def run_benchmark(obj="box", height_cm=15.0, poses=64, impls=("jax",), worlds=None,
                  chunk=None, seed=0) -> list[dict]:
    """One row per engine: F differing from MuJoCo C's (poses, and by more than a level),
    overflows, time."""
    cfg = Config()
    if worlds:
        cfg = dataclasses.replace(cfg, variation=dataclasses.replace(cfg.variation,
                                                                     num_worlds=worlds))
    genomes = np.concatenate([hand_made(), np.asarray(random_poses(poses, seed))])
    chunk = chunk or genomes.shape[0]
    key = jax.random.PRNGKey(seed + 1)
    info = device_info()
    f_c, m_c, _, c_s = score((obj, height_cm), cfg, "c", genomes, key, chunk)
    rows = [{**info, "engine": "mujoco-c", "object": obj, "poses": genomes.shape[0],
             "worlds_per_pose": cfg.variation.num_worlds, "mean_F": round(float(f_c.mean()), 4),
             "scoring": int((f_c > 0).sum()), "steady_s": round(c_s, 2)}]
    print(rows[-1], flush=True)
    for impl in impls:
        run_cfg = dataclasses.replace(cfg, physics=dataclasses.replace(cfg.physics, impl=impl))
        try:
            f, m, first, steady = score((obj, height_cm), run_cfg, "mjx", genomes, key, chunk)
        except Exception as err:  # noqa: BLE001 - report and go on with the other engines
            rows.append({**info, "engine": f"mjx-{impl}", "status": f"failed: {err!r}"[:300]})
            traceback.print_exc()
            print(rows[-1], flush=True)
            continue
        differ = f != f_c
        rows.append({
            **info, "engine": f"mjx-{impl}", "object": obj, "poses": genomes.shape[0],
            "worlds_per_pose": cfg.variation.num_worlds, "mean_F": round(float(f.mean()), 4),
            "scoring": int((f > 0).sum()), "F_differs_from_c": int(differ.sum()),
            "more_than_a_level": int((np.abs(f - f_c) > 0.2 + 1e-6).sum()),
            "hand_made_F": [float(x) for x in f[:3]], "c_hand_made_F": [float(x)
                                                                        for x in f_c[:3]],
            "codes_differ": int((m["fail_code"] != m_c["fail_code"]).sum()),
            "overflow": int(np.asarray(m["overflow"]).sum()),
            "first_call_s": round(first, 1), "steady_s": round(steady, 2)})
        print(rows[-1], flush=True)
    return rows


def main(argv=None):
    ap = scene_parser(__doc__, [])
    ap.add_argument("--poses", type=int, default=64)
    ap.add_argument("--impls", nargs="+", default=["jax"], choices=("jax", "warp"))
    ap.add_argument("--worlds", type=int, default=None)
    ap.add_argument("--chunk", type=int, default=None)
    args = ap.parse_args(argv)
    rows = run_benchmark(args.object, args.height, args.poses, tuple(args.impls), args.worlds,
                         args.chunk)
    write_csv(rows, args.csv)
    print_markdown(rows, ["device", "engine", "poses", "worlds_per_pose", "mean_F", "scoring",
                          "F_differs_from_c", "more_than_a_level", "codes_differ", "overflow",
                          "first_call_s", "steady_s", "status"])


if __name__ == "__main__":
    main()
