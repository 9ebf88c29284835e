"""Calibrate the ladder: F histograms of random valid sitting poses under the seated protocol.

For each (object, height) and candidate peak: the same random valid sitting poses
(``operators.random_sitting_poses``, the GA's sampler) in the same variation worlds are scored by
the project's fitness (``--engine c``: MuJoCo C on every core with early exit; ``mjx`` on a
GPU). Per peak: the F histogram, the share of scoring poses at F = 1, the first failures, and
the weight share on the object of the survivors. Rows print as they come and go to CSV.

  python benchmarks/calibrate_ladder.py --poses 1024 --heights 12 15 --box-peaks 0.04 0.06 \
      --ball-peaks 10 20 --csv calib.csv
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
from _cli import print_markdown, write_csv

from nao_mjx import operators, protocol
from nao_mjx import scene as scene_lib
from nao_mjx.config import Config
from nao_mjx.fitness import make_fitness_fn


def _score(fitness_fn, params, genomes, key, chunk):
    parts = [fitness_fn.evaluate(params, genomes[i:i + chunk], key)
             for i in range(0, genomes.shape[0], chunk)]
    fitness = np.concatenate([np.asarray(f) for f, _ in parts])
    metrics = {k: np.concatenate([np.asarray(m[k]) for _, m in parts]) for k in parts[0][1]}
    return fitness, metrics


def run_benchmark(poses=64, heights=(12.0, 15.0), box_peaks=(0.06,), ball_peaks=(10.0,),
                  seed=0, engine="c", chunk=256, config: Config | None = None) -> list[dict]:
    """Rows: object, height_cm, peak, F counts, scoring, share at F = 1, weight shares."""
    cfg = config or Config()
    genomes = operators.random_sitting_poses(jax.random.PRNGKey(seed), poses,
                                             np.deg2rad(cfg.fitness.sitting_delta_deg))
    levels = cfg.fitness.num_levels
    rows = []
    for obj, peaks in (("box", box_peaks), ("ball", ball_peaks)):
        for height in heights:
            scene = scene_lib.build_scene(obj, height, physics=cfg.physics, config=cfg.scene)
            fitness_fn = make_fitness_fn(scene, cfg, engine=engine)
            key = jax.random.PRNGKey(seed + 1)  # the same worlds for every peak
            for peak in peaks:
                t0 = time.perf_counter()
                fitness, m = _score(fitness_fn, _with_peak(fitness_fn, peak, levels), genomes,
                                    key, chunk)
                wall = time.perf_counter() - t0
                codes = np.bincount(m["fail_code"], minlength=12)
                counts = {f"F={v:.1f}": int(np.sum(np.isclose(fitness, v)))
                          for v in np.linspace(0, 1, levels)}
                n_score = int(np.sum(fitness > 0))
                share0 = m["weight_share"][fitness > 0, 0]
                rows.append({
                    "object": obj, "height_cm": height, "peak": peak, "poses": poses,
                    **counts, "scoring": n_score,
                    "at_F1_of_scoring": round(counts["F=1.0"] / n_score, 3) if n_score else None,
                    "placeable": int(np.sum(m["placed"] & m["is_sitting"]
                                            & (m["fail_code"] != protocol.FAIL_SELF_PENETRATION))),
                    "self_penetrating": int(codes[protocol.FAIL_SELF_PENETRATION]),
                    "weight_share_median": round(float(np.median(share0)), 3) if n_score
                    else None,
                    "weight_share_min": round(float(np.min(share0)), 3) if n_score else None,
                    "worlds": cfg.variation.num_worlds, "engine": fitness_fn.engine,
                    "wall_s": round(wall, 2)})
                print(rows[-1], flush=True)
                print("# first failures", {protocol.FAIL_NAMES[c]: int(n)
                                           for c, n in enumerate(codes) if n}, flush=True)
    return rows


def _with_peak(fitness_fn, peak, levels):
    return fitness_fn.params._replace(amplitudes=jnp.asarray(
        protocol.level_amplitudes(peak, levels)))


def main(argv=None):
    from _cli import scene_parser

    ap = scene_parser(__doc__, [], jax_runtime=True)
    ap.add_argument("--poses", type=int, default=64)
    ap.add_argument("--heights", type=float, nargs="+", default=[12.0, 15.0])
    ap.add_argument("--box-peaks", type=float, nargs="+", default=[0.06])
    ap.add_argument("--ball-peaks", type=float, nargs="+", default=[10.0])
    ap.add_argument("--engine", default="c", choices=("c", "mjx"))
    ap.add_argument("--worlds", type=int, default=None, help="variation worlds K per pose")
    ap.add_argument("--chunk", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    cfg = Config()
    if args.worlds:
        cfg = dataclasses.replace(cfg, variation=dataclasses.replace(
            cfg.variation, num_worlds=args.worlds))
    rows = run_benchmark(args.poses, tuple(args.heights), tuple(args.box_peaks),
                         tuple(args.ball_peaks), args.seed, args.engine, args.chunk, cfg)
    write_csv(rows, args.csv)
    print_markdown(rows, ["object", "height_cm", "peak", "F=0.0", "F=0.2", "F=0.4", "F=0.6",
                          "F=0.8", "F=1.0", "scoring", "at_F1_of_scoring", "placeable",
                          "weight_share_median", "wall_s"])


if __name__ == "__main__":
    main()
