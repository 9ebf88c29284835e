"""Step 0 between the atlas's heights: does a neighbour's pose hold as it is, or with its legs
carried to the height (``transfer.to_height``)?

For each object and height it discovers the seat height as the CLI does, takes the atlas's
starts there (``atlas.starts_for``: the entries below and above), and checks each one as it
is and carried (``loop.carry``) in MuJoCo C on the check worlds of ``--seeds`` runs (the
k-th check of seed s: ``verification.verification_key(s, k)``, k = the start's place in step
0's order). One CSV row per check; a table of the verified F per height and variant.

  python benchmarks/bench_carry.py --objects box ball --heights 12.5 13.5 --seeds 0 1 2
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
    ap.add_argument("--csv", default=None)
    args = ap.parse_args(argv)
    cfg = config_lib.load_preset(args.preset)
    rows = []
    for obj in args.objects:
        for h in args.heights:
            scene = scene_lib.build_scene(obj, h, physics=cfg.physics, config=cfg.scene)
            seat = discover.discover_c(scene, cfg.discovery)[0].height_cm
            starts = atlas.starts_for(obj, h)
            carried = loop.carry(scene, starts, seat)
            for k, (raw, moved) in enumerate(zip(starts, carried)):
                for seed in args.seeds:
                    key = verification.verification_key(seed, k)
                    for variant, s in (("as it is", raw), ("carried", moved)):
                        t0 = time.perf_counter()
                        v = verification.verify(scene, cfg, s.genome, 1.0, key,
                                                seat_height_cm=seat)
                        row = {"object": obj, "height_cm": h, "from_cm": raw.height_cm,
                               "seed": seed, "variant": variant,
                               "verified_fitness": round(v["verified_fitness"], 1),
                               "held_out_survived": v["held_out_survived"],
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
        table.setdefault(key, []).append(r["verified_fitness"])
    print_markdown([{"object": o, "height_cm": h, "from_cm": f, "variant": v,
                     "F = 1 checks": f"{sum(x >= 1.0 for x in fs)}/{len(fs)}",
                     "verified F": " ".join(f"{x:.1f}" for x in fs)}
                    for (o, h, f, v), fs in table.items()])
    return 0


if __name__ == "__main__":
    sys.exit(main())
