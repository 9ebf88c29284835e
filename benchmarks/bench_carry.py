"""Step 0 between the atlas's heights: does a neighbour's pose hold as it is, or with its legs
carried to the height (``transfer.to_height``)?

For each object and height it discovers the seat height as the CLI does, takes the atlas's
starts there (``atlas.starts_for``: the entries below and above), and checks each one as it
is and carried (``loop.carry``) in MuJoCo C on the check worlds of ``--seeds`` runs (the
k-th check of seed s: ``verification.verification_key(s, k)``, k = the start's place in step
0's order). One CSV row per check; a table of the verified F per height and variant.
``--worlds N`` checks on N held-out worlds instead of the run's ``verify.num_worlds``: the share
of single worlds a start holds every level in (``worlds_holding``) estimates how often a check
of the run's size passes (about share ** (1 + num_worlds)).

  python benchmarks/bench_carry.py --objects box ball --heights 12.5 13.5 --seeds 0 1 2
  python benchmarks/bench_carry.py --objects ball --heights 13.375 --variants carried --worlds 48
"""

from __future__ import annotations

import argparse
import csv
import sys
import time

from _cli import print_markdown


def main(argv=None) -> int:
    from nao_mjx import atlas, discover, loop, verification
    from nao_mjx import config as config_lib
    from nao_mjx import scene as scene_lib

    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", nargs="+", default=["box", "ball"], choices=("box", "ball"))
    ap.add_argument("--heights", type=float, nargs="+", default=[12.5, 13.5, 14.5, 15.5, 16.5])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--variants", nargs="+", default=["as it is", "carried"],
                    choices=("as it is", "carried"))
    ap.add_argument("--worlds", type=int, default=None,
                    help="held-out worlds a check (default: the preset's verify.num_worlds)")
    ap.add_argument("--atlas", default=None, help="atlas.json (default: the shipped one)")
    ap.add_argument("--csv", default=None)
    args = ap.parse_args(argv)
    cfg = config_lib.load_preset(args.preset)
    if args.worlds is not None:
        cfg = config_lib.merge(cfg, {"verify": {"num_worlds": args.worlds}})
    path = atlas.SHIPPED if args.atlas is None else args.atlas
    rows = []
    for obj in args.objects:
        for h in args.heights:
            scene = scene_lib.build_scene(obj, h, physics=cfg.physics, config=cfg.scene)
            seat = discover.discover_c(scene, cfg.discovery)[0].height_cm
            starts = atlas.starts_for(obj, h, path)
            carried = loop.carry(scene, starts, seat)
            for k, (raw, moved) in enumerate(zip(starts, carried)):
                for seed in args.seeds:
                    key = verification.verification_key(seed, k)
                    for variant, s in (("as it is", raw), ("carried", moved)):
                        if variant not in args.variants:
                            continue
                        t0 = time.perf_counter()
                        v = verification.verify(scene, cfg, s.genome, 1.0, key,
                                                seat_height_cm=seat)
                        row = {"object": obj, "height_cm": h, "from_cm": raw.height_cm,
                               "seed": seed, "variant": variant,
                               "verified_fitness": round(v["verified_fitness"], 1),
                               "held_out_survived": v["held_out_survived"],
                               "worlds": v["held_out_worlds"],
                               # Single held-out worlds in which it holds every level.
                               "worlds_holding": sum(f >= 1.0 for f in v["held_out_fitness"]),
                               "check_s": round(time.perf_counter() - t0, 1)}
                        rows.append(row)
                        print(row, file=sys.stderr, flush=True)
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            w = csv.DictWriter(f, list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    table = {}
    for r in rows:
        key = (r["object"], r["height_cm"], r["from_cm"], r["variant"])
        table.setdefault(key, []).append(r)
    print_markdown([{"object": o, "height_cm": h, "from_cm": f, "variant": v,
                     "F = 1 checks": f"{sum(r['verified_fitness'] >= 1.0 for r in rs)}/{len(rs)}",
                     "verified F": " ".join(f"{r['verified_fitness']:.1f}" for r in rs),
                     "worlds holding": f"{sum(r['worlds_holding'] for r in rs)}/"
                                       f"{sum(r['worlds'] for r in rs)}"}
                    for (o, h, f, v), rs in table.items()])
    return 0


if __name__ == "__main__":
    sys.exit(main())
