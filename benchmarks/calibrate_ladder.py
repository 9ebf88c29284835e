"""Calibrate the shake ladder: fitness histograms of random valid sitting poses.

For each (object, height) and each candidate peak amplitude (box: lateral amplitude in m; ball:
peak push in N) this evaluates the same random poses through the jitted fitness with swept
``LadderParams`` (one compile per scene) and prints the count of poses at each F.

  python benchmarks/calibrate_ladder.py --poses 1000 --heights 12 15 --box-peaks 0.04 0.08 \
      --ball-peaks 8 16 --csv calib.csv
"""

from __future__ import annotations

import argparse
import csv
import time

import jax
import jax.numpy as jnp
import numpy as np

from nao_mjx import operators, runtime, protocol
from nao_mjx import scene as scene_lib
from nao_mjx.config import FitnessConfig
from nao_mjx.fitness import make_evaluate


def run_benchmark(poses=64, heights=(12.0, 15.0), box_peaks=(0.04,), ball_peaks=(12.0,),
                  seed=0, chunk=None, cfg: FitnessConfig | None = None):
    """Histogram rows: dict(object, height_cm, peak, F counts, placed, sitting, wall_s)."""
    cfg = cfg or FitnessConfig()
    genomes = operators.random_sitting_poses(jax.random.PRNGKey(seed), poses,
                                             np.deg2rad(cfg.sitting_delta_deg))
    chunk = chunk or poses
    rows = []
    for obj, peaks in (("box", box_peaks), ("ball", ball_peaks)):
        for height in heights:
            scene = scene_lib.build_scene(obj, height)
            evaluate, params = make_evaluate(scene, cfg)
            fn = jax.jit(evaluate)
            for peak in peaks:
                p = params._replace(amplitudes=jnp.asarray(
                    protocol.level_amplitudes(peak, cfg.num_levels)))
                t0 = time.perf_counter()
                parts = [fn(p, genomes[i:i + chunk], jax.random.PRNGKey(1))
                         for i in range(0, poses, chunk)]
                fitness = np.concatenate([np.asarray(f) for f, _ in parts])
                placed = np.concatenate([np.asarray(m["placed"]) for _, m in parts])
                wall = time.perf_counter() - t0
                counts = {f"F={v:.1f}": int(np.sum(np.isclose(fitness, v)))
                          for v in np.linspace(0, 1, cfg.num_levels)}
                rows.append({"object": obj, "height_cm": height, "peak": peak, **counts,
                             "placed": int(placed.sum()), "poses": poses,
                             "wall_s": round(wall, 2)})
                print(rows[-1], flush=True)
    return rows


def main(argv=None):
    runtime.prepare_xla_env()
    runtime.enable_compilation_cache()
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--poses", type=int, default=64)
    ap.add_argument("--heights", type=float, nargs="+", default=[12.0, 15.0])
    ap.add_argument("--box-peaks", type=float, nargs="+", default=[0.04])
    ap.add_argument("--ball-peaks", type=float, nargs="+", default=[12.0])
    ap.add_argument("--chunk", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--csv", default=None)
    args = ap.parse_args(argv)
    rows = run_benchmark(args.poses, tuple(args.heights), tuple(args.box_peaks),
                         tuple(args.ball_peaks), args.seed, args.chunk)
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    keys = list(rows[0])
    print("\n" + " | ".join(keys))
    for r in rows:
        print(" | ".join(str(r[k]) for k in keys))


if __name__ == "__main__":
    main()
