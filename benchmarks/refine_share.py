"""Refine an F = 1 pose for the share of single worlds it holds, each under the full check (every
level, the minute's still hold, the still test): a search whose fitness is the check itself.

At the ball's frontier the search's F = 1 poses hold 73-96 % of single worlds (NOTES.md, "The
ball's frontier"), and a run's check of 17 worlds passes a pose holding a share p about p ** 17
of the time. The main loop's fitness (4 worlds, 2 s holds) does not see what fails there: creep
at rest in a few worlds. This screens a different lever: a (1 + lambda) evolution strategy over
the 11 genes of a symmetric pose (``genome.symmetric_genome``) whose fitness is the number of
``--worlds`` fixed training worlds (common to every pose: the comparisons are paired) in which
the pose holds every level (``verification.verify``'s ``world_holds``). A child that holds as
many training worlds as the parent replaces it (drift on the plateau), one that holds more
also widens the step (x 1.5), else the step narrows (x 0.85, to ``--sigma-min-deg``). The best
pose is then screened on ``shares.world_share``'s 49 worlds of ``--share-seed``, worlds
the training never saw: the winner's curse of picking among many children on the same worlds
shows as the gap between the two shares. Nothing here is an atlas entry: a pose it finds
becomes one only through ``atlas --start`` (two fresh checks, the independent check).

  python benchmarks/refine_share.py RUN_DIR --worlds 31 --seed 9101 --children 16
      [--chunk 16] [--sigma-deg 0.3] [--sigma-min-deg 0.05] [--time-budget-s 500]
      [--generations N] [--share-seed 7779] [--out DIR]

Writes ``DIR/refine.jsonl`` (one line a generation, then a summary) and ``DIR/best/result.json``
with ``config.toml`` (``--start``-able; its ``verification`` says it was never checked).
Measured at ball 18.75 cm: it climbs its training worlds and not the fresh ones (NOTES.md,
"The ball's frontier").
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

from _cli import read_run

# Training worlds: a check number of the seed's verification stream no run or atlas uses (a
# run's checks count up from 0; the atlas's world shares use ``shares.SHARE_CHECK``).
TRAIN_CHECK = 1 << 22


def main(argv=None) -> int:
    import numpy as np

    from nao_mjx import shares, verification
    from nao_mjx import config as config_lib
    from nao_mjx import genome as genome_lib
    from nao_mjx import results as results_lib
    from nao_mjx import scene as scene_lib

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", help="an evolve output folder whose result verified F = 1")
    ap.add_argument("--worlds", type=int, default=31, help="training worlds, the nominal incl.")
    ap.add_argument("--seed", type=int, default=9101, help="the training worlds' stream")
    ap.add_argument("--children", type=int, default=16)
    ap.add_argument("--chunk", type=int, default=16, help="worlds a chunk (racing)")
    # With every gene 1 deg off (N(0, 1 deg)) an 18.75 cm frontier pose failed the nominal
    # world in 2 draws of 2 (unplaceable, weight off the seat); 0.3 deg held in 2 of 2.
    ap.add_argument("--sigma-deg", type=float, default=0.3)
    ap.add_argument("--sigma-min-deg", type=float, default=0.05)
    ap.add_argument("--time-budget-s", type=float, default=500.0)
    ap.add_argument("--generations", type=int, default=None, help="at most (default: none)")
    ap.add_argument("--share-seed", type=int, default=7779)
    ap.add_argument("--out", default="refine_out")
    args = ap.parse_args(argv)
    if args.worlds < 2 or args.children < 1 or args.chunk < 2 or not args.sigma_deg > 0:
        print("error: --worlds >= 2, --children >= 1, --chunk >= 2, --sigma-deg > 0",
              file=sys.stderr)
        return 2
    run = Path(args.run)
    try:
        genome, obj, seat, height, cfg, _ = read_run(run)
    except (OSError, ValueError, KeyError) as err:
        print(f"error: {run}: {err}", file=sys.stderr)
        return 2
    left = genome[genome_lib.SYMMETRIC_SOURCE]
    if not np.allclose(genome_lib.symmetric_genome(left), genome, atol=1e-5):
        print("error: the pose is not left-right symmetric", file=sys.stderr)
        return 2
    lo = genome_lib.SYMMETRIC_LOWER[genome_lib.SYMMETRIC_SOURCE]
    hi = genome_lib.SYMMETRIC_UPPER[genome_lib.SYMMETRIC_SOURCE]
    scene = scene_lib.build_scene(obj, height, physics=cfg.physics, config=cfg.scene)
    levels = cfg.fitness.num_levels
    # The training worlds in chunks of ``--chunk`` (each a check's nominal world and held-out
    # ones; the nominal counted once): a child stops once it has failed more worlds than the
    # parent (racing: it cannot replace it), the rest of its chunks unrun.
    chunks = -(-(args.worlds - 1) // (args.chunk - 1))
    sizes = [len(c) for c in np.array_split(np.arange(args.worlds - 1), chunks)]
    checks = [(config_lib.merge(cfg, {"verify": {"num_worlds": n}}),
               verification.verification_key(args.seed, TRAIN_CHECK + i))
              for i, n in enumerate(sizes)]

    def holds(left_genes, may_fail: int = 10 ** 9) -> int:
        """Training worlds held; below the parent's count once ``may_fail`` is passed."""
        g = genome_lib.symmetric_genome(np.asarray(left_genes, np.float32))
        held, failed = 0, 0
        for i, (wide, key) in enumerate(checks):
            v = verification.verify(scene, wide, g, 1.0, key, seat_height_cm=seat,
                                    world_levels=levels)
            worlds = v["world_holds"]["worlds"][(0 if i == 0 else 1):]
            held += int(sum(worlds))
            failed += len(worlds) - int(sum(worlds))
            if failed > may_fail:
                break
        return held

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = open(out / "refine.jsonl", "w")
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    best, best_k = left.astype(np.float64), holds(left)
    start_k = best_k
    sigma = np.deg2rad(args.sigma_deg)
    evals, gen = 1, 0
    print(f"start: {best_k} of {args.worlds} training worlds ({time.perf_counter() - t0:.1f} s)",
          flush=True)
    while (time.perf_counter() - t0 < args.time_budget_s
           and (args.generations is None or gen < args.generations)):
        gen += 1
        t_gen = time.perf_counter()
        kids = np.clip(best + sigma * rng.standard_normal((args.children, best.size)), lo, hi)
        ks = []
        for kid in kids:
            ks.append(holds(kid, may_fail=args.worlds - best_k))
            evals += 1
        i = int(np.argmax(ks))
        improved = ks[i] > best_k
        if ks[i] >= best_k:
            best, best_k = kids[i], ks[i]
        sigma = max(np.deg2rad(args.sigma_min_deg), sigma * (1.5 if improved else 0.85))
        line = {"generation": gen, "evaluations": evals, "best_holds": best_k,
                "children_holds": ks, "sigma_deg": round(float(np.rad2deg(sigma)), 4),
                "seconds": round(time.perf_counter() - t0, 1),
                "generation_s": round(time.perf_counter() - t_gen, 1),
                "best_deg": [round(float(x), 3) for x in np.rad2deg(best)]}
        log.write(json.dumps(line) + "\n")
        log.flush()
        print(f"generation {gen}: best {best_k} of {args.worlds}, children "
              f"{sorted(ks, reverse=True)[:6]}..., sigma {np.rad2deg(sigma):.2f} deg, "
              f"{line['generation_s']} s", flush=True)
    g = genome_lib.symmetric_genome(best.astype(np.float32))
    share = shares.world_share(scene, cfg, g, levels, args.share_seed, seat)
    moved = float(np.rad2deg(np.max(np.abs(best - left))))
    summary = {"summary": True, "run": str(run), "object": obj, "height_cm": height,
               "seat_height_cm": seat, "training_worlds": args.worlds,
               "training_holds_start": start_k,
               "training_holds_best": best_k, "share_seed": args.share_seed,
               "share_best": share, "moved_max_deg": round(moved, 3), "evaluations": evals,
               "seconds": round(time.perf_counter() - t0, 1)}
    log.write(json.dumps(summary) + "\n")
    log.close()
    # The refined pose as a run's result: what ``--start`` and ``share_of_results.py`` read.
    (out / "best").mkdir(exist_ok=True)
    result = json.loads((run / "result.json").read_text())
    result["best_pose"] = results_lib.pose_table(genome_lib.genome_to_joints(g))
    result["refined_from"] = str(run)
    result["verification"] = {"note": "not checked: refine_share.py's training worlds only"}
    (out / "best" / "result.json").write_text(json.dumps(result, indent=1))
    shutil.copy(run / "config.toml", out / "best" / "config.toml")
    print(f"best: {best_k} of {args.worlds} training worlds; on the {share[1]} share worlds "
          f"of seed {args.share_seed}: {share[0]}; moved up to {moved:.2f} deg; {evals} "
          f"evaluations, {summary['seconds']} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
