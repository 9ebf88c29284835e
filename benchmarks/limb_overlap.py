"""How deep two limbs of each atlas pose lie inside each other (``atlas_entry.limb_overlap_mm``:
the placement check's self-penetration of the commanded pose, beyond the zero pose's), entries
and alternates, one row each, the deepest first; ``--annotate`` writes each record's
``limb_overlap_mm`` into the atlas (where it differs). Kinematics only: about a second for
the whole atlas on the 2-core dev CPU.

Why: the placement check lets a search pose through with limbs up to 5 mm inside each other
(``fitness.self_penetration_max_m``) and self-collision is off in the simulation, so such a
pose holds there as if its limbs were apart; on a robot they would press on each other. The
atlas keeps no such pose as an alternate and ranks one behind any pose whose limbs are apart.

  python benchmarks/limb_overlap.py [--atlas nao_mjx/data/atlas.json] [--annotate]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv=None) -> int:
    from nao_mjx import alternates, atlas, atlas_entry, atlas_files
    from nao_mjx import config as config_lib

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--atlas", default=str(atlas.SHIPPED))
    ap.add_argument("--annotate", action="store_true",
                    help="write each record's limb_overlap_mm into the atlas")
    args = ap.parse_args(argv)
    try:
        data = json.loads(Path(args.atlas).read_text())
        lists = {"entry": data["entries"], "alternate": data.get(alternates.KEY, [])}
    except (OSError, ValueError, KeyError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    cfg = config_lib.load_preset("cpu")
    rows, changed = [], 0
    for kind, records in lists.items():
        for i, e in enumerate(records):
            mm = atlas_entry.limb_overlap_mm(e, cfg)
            rows.append((mm, kind, e))
            if e.get("limb_overlap_mm") != mm:
                records[i], changed = {**e, "limb_overlap_mm": mm}, changed + 1
    print("| limbs inside each other [mm] | record | object | height_cm | seed | verified_F |")
    print("|---|---|---|---|---|---|")
    for mm, kind, e in sorted(rows, key=lambda r: -r[0]):
        print(f"| {mm:.3f} | {kind} | {e['object']} | {e['height_cm']:g} | {e['seed']} "
              f"| {e['verified_fitness']:.1f} |")
    over = sum(1 for mm, _, _ in rows if mm > 0)
    print(f"{len(rows)} poses; {over} with limbs inside each other; "
          f"{changed} records {'written' if args.annotate and changed else 'differ'}")
    if args.annotate and changed:
        meta = {k: v for k, v in data.items() if k != "entries"}
        atlas_files.write_json(Path(args.atlas), lists["entry"],
                               {**meta, alternates.KEY: lists["alternate"]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
