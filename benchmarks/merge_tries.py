"""Merge the tries of other atlas runs into an atlas, as the atlas command merges its own:
the better of a try and the entry at its height is the entry (``atlas_entry.better``), the
other kept as its alternate where it passes every check an entry passes
(``nao_mjx.alternates``: ranked with the alternates already there, at most
``alternates.PER_HEIGHT``).

Each ``--from`` file is an atlas (``atlas.json``) of tries, e.g. ``gpu_entry_candidates.sh``'s
folders, each holding the shipped atlas less one height searched again: an entry there whose
pose is not the ``--atlas`` entry's at its height is a try. A try that ranks above the entry
replaces it only with ``--replace`` (else it is left out with a word). One line per try; the
atlas file alone is written again (as the atlas command writes it) where anything changed.
A merged entry states what its own checks held; ``recheck_atlas.py --unchecked --annotate``
(``--alternates`` for the alternates) then gives it its fresh worlds.

  python benchmarks/merge_tries.py --atlas nao_mjx/data/atlas.json --from cand/*.json [--replace]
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
    ap.add_argument("--from", dest="sources", nargs="+", required=True, metavar="ATLAS.json")
    ap.add_argument("--replace", action="store_true",
                    help="a try that ranks above the entry becomes the entry")
    args = ap.parse_args(argv)
    try:
        data = json.loads(Path(args.atlas).read_text())
        sources = [(p, json.loads(Path(p).read_text())["entries"]) for p in args.sources]
    except (OSError, ValueError, KeyError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    cfg = config_lib.load_preset("cpu")  # the protocol's fitness settings (limb overlap)
    entries, alts, changed = data["entries"], data.get(alternates.KEY, []), 0
    known = entries + alts  # the atlas's own poses, as it was read

    def known_pose(t):
        return any(alternates.same_height(k, t) and atlas_entry.is_pose_of(
            k, atlas.start_pose(t), t.get("seat_offset_x_m", 0.0)) for k in known)

    for path, tries in sources:
        for t in tries:
            kept = atlas.nearest(entries, t["object"], t["height_cm"], atlas.SAME_HEIGHT_CM)
            if kept is None or known_pose(t):
                continue  # a pose of the atlas already, or a height it lacks
            if "limb_overlap_mm" not in t:  # a try from before the atlas measured it
                t = {**t, "limb_overlap_mm": atlas_entry.limb_overlap_mm(t, cfg)}
            where = f"{path}: {t['object']} {t['height_cm']:g} cm"
            words = (f"{atlas_entry.checks_words(t)}, world share "
                     f"{'/'.join(map(str, t.get('worlds_holding') or ['-']))}, "
                     f"independent check: {t.get('independent_check')}, limbs "
                     + (f"{t['limb_overlap_mm']:.1f} mm inside each other"
                        if atlas_entry.limbs_overlap(t) else "apart"))
            if atlas_entry.better(kept, t):
                if not args.replace:
                    print(f"{where}: ranks above the entry, left out ({words}; --replace "
                          "makes it the entry)")
                    continue
                entries = [t if e is kept else e for e in entries]
                alts, changed = alternates.merged(alts, t, [kept]), changed + 1
                print(f"{where}: the entry now ({words}); the one it replaced is "
                      + ("its alternate" if any(a is kept for a in alts) else "dropped"))
                continue
            new = alternates.merged(alts, kept, [t])
            if any(a is t for a in new):
                changed += 1
                print(f"{where}: an alternate ({words})")
            else:
                print(f"{where}: not an alternate ({words})")
            alts = new
    if changed:
        meta = {k: v for k, v in data.items() if k != "entries"}
        atlas_files.write_json(Path(args.atlas), entries, {**meta, alternates.KEY: alts})
    print(f"{changed} merged")
    return 0

if __name__ == "__main__":
    sys.exit(main())
