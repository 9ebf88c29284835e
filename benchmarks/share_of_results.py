"""In how many single held-out worlds do the poses of earlier runs hold F = 1: a screen of
candidates for an atlas entry before ``atlas --start`` checks them.

For each run folder (``evolve``'s ``result.json`` and ``config.toml``) whose result verified F = 1:
``shares.world_share`` of its pose at every level (the nominal world and
``shares.SHARE_WORLDS`` held-out worlds, each on its own: every level, then the minute's
still hold), at the run's seat height and placement, on the worlds of ``--seed`` (a stream of
its own: pick a seed no atlas entry or run of these poses used, so the atlas's later checks are
on worlds the screen never saw). ``--entry OBJECT:HEIGHT`` adds the shipped entry's pose at that
height, checked under the first run's config, for comparison. One row per pose.

``--per-world FILE`` writes one row per pose and world: the world's variation (the hips' offset,
the two frictions, the object's mass, the mean link-mass and servo-stiffness scales, the legs'
servo stiffness) and whether the pose holds there: which of the variation ranges a pose's
failures come from. ``--impratio R`` screens under another friction-to-normal impedance ratio
of MuJoCo's contacts (the model's is 1; with the pyramidal cone a contact's regulariser is
2 mu^2 R0 / impratio), ``--cone elliptic`` under MuJoCo's elliptic friction cone (the model's
is pyramidal; the elliptic cone's normal regulariser does not grow with the friction): both
are sensitivity tests of the contact model, never an entry's check.

  python benchmarks/share_of_results.py RUN_DIR [RUN_DIR ...] [--entry ball:18.5] [--seed 7777]
      [--csv rows.csv] [--per-world worlds.csv] [--impratio 1.69] [--cone elliptic]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from _cli import print_markdown, read_run, write_csv


def main(argv=None) -> int:
    from nao_mjx import atlas, atlas_entry, shares
    from nao_mjx import config as config_lib
    from nao_mjx import scene as scene_lib

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="evolve output folders")
    ap.add_argument("--entry", default=None, metavar="OBJECT:HEIGHT")
    ap.add_argument("--seed", type=int, default=7777)
    ap.add_argument("--csv", default=None)
    ap.add_argument("--per-world", default=None, metavar="FILE")
    ap.add_argument("--impratio", type=float, default=None)
    ap.add_argument("--cone", default=None, choices=("pyramidal", "elliptic"))
    args = ap.parse_args(argv)
    if args.impratio is not None and not args.impratio > 0:
        print(f"error: --impratio must be > 0, got {args.impratio}", file=sys.stderr)
        return 2
    poses = []  # (name, object, height, config, genome, seat height)
    for d in map(Path, args.runs):
        try:  # the run's checked pose and where it was found, read as ``--start`` reads it
            genome, obj, seat, height, cfg, held = read_run(d)
        except (OSError, ValueError, KeyError) as err:
            print(f"error: {d}: {err}", file=sys.stderr)
            return 2
        if not atlas_entry.holds_every_level(held):
            print(f"{d}: verified F {held['verified_fitness']:.1f}, skipped", file=sys.stderr)
            continue
        poses.append((str(d), obj, height, cfg, genome, seat))
    if args.entry and poses:
        obj, _, h = args.entry.partition(":")
        try:
            e = atlas.nearest(atlas.load_atlas(), obj, float(h), atlas.SAME_HEIGHT_CM)
        except ValueError:
            print(f"error: --entry {args.entry}: not OBJECT:HEIGHT", file=sys.stderr)
            return 2
        if e is None:
            print(f"error: the shipped atlas has no {obj} entry at {h} cm", file=sys.stderr)
            return 2
        cfg = atlas_entry.config_for(e, poses[0][3])
        poses.append((f"atlas entry {obj} {e['height_cm']:g} cm", obj, e["height_cm"], cfg,
                      atlas.start_pose(e), poses[0][5]))
    rows, world_rows = [], []
    for name, obj, h, cfg, genome, seat in poses:
        if args.cone:
            cfg = config_lib.merge(cfg, {"physics": {"cone": args.cone}})
        scene = scene_lib.build_scene(obj, h, physics=cfg.physics, config=cfg.scene)
        if args.impratio is not None:  # the C engine's world models are copies of c_model
            scene.c_model.opt.impratio = args.impratio
        t0 = time.perf_counter()
        holds = shares.world_holds(scene, cfg, genome, cfg.fitness.num_levels, args.seed,
                                        seat)
        k, n = int(sum(holds)), len(holds)
        if args.per_world:
            world_rows += _world_rows(scene, cfg, args.seed, name, holds)
        rows.append({"pose": name, "object": obj, "height_cm": h, "seat_height_cm": seat,
                     "seat_offset_x_m": cfg.fitness.seat_offset_x_m, "worlds_holding_f1": k,
                     "worlds": n, "seconds": round(time.perf_counter() - t0, 1)})
        print(f"{name}: F = 1 in {k} of {n} single worlds", file=sys.stderr, flush=True)
    if not rows:
        print("error: no run there verified F = 1", file=sys.stderr)
        return 2
    write_csv(rows, args.csv)
    if args.per_world:
        write_csv(world_rows, args.per_world)
    print_markdown(rows)
    return 0


def _world_rows(scene, cfg, seed, name, holds):
    """One row per world of ``shares.world_holds``'s draw: its variation and the result."""
    import numpy as np

    from nao_mjx import nao, shares, verification

    w = verification.verification_worlds(scene, *shares.share_worlds(cfg, seed))
    names = [nao.ACTUATED_JOINTS[int(a)] for a in scene.ids.variation.servos]
    legs = [i for i, j in enumerate(names) if any(p in j for p in ("Hip", "Knee", "Ankle"))]
    rows = []
    for i, held in enumerate(holds):
        kp = np.asarray(w.servo_kp[i, 0])
        rows.append({"pose": name, "world": i, "holds": int(held),
                     "hips_dx_m": float(w.hips_offset_m[i, 0, 0]),
                     "hips_dy_m": float(w.hips_offset_m[i, 0, 1]),
                     "floor_friction": float(w.floor_friction[i, 0]),
                     "object_friction": float(w.object_friction[i, 0]),
                     "object_mass": float(w.object_mass[i, 0]),
                     "link_mass_mean": float(np.mean(w.link_mass[i, 0])),
                     "servo_kp_mean": float(np.mean(kp)),
                     "leg_kp_mean": float(np.mean(kp[legs])) if legs else float("nan")})
    return rows


if __name__ == "__main__":
    sys.exit(main())
