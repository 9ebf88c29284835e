"""Re-check every entry of an atlas: its own check again, fresh held-out worlds, and the
independent check on each F = 1 entry.

For each entry (``nao_mjx/data/atlas.json`` by default): (1) its two MuJoCo C checks re-run on
the worlds it was verified on (its run's check and ``atlas_entry.second_check``: the level it states
must come out, or the model or protocol changed under it); (2) a third check on a fresh set of
held-out worlds (``--fresh-check``, a stream no search drew from; ``--fresh-worlds`` of them
besides the nominal one): the level it holds there, and in how many of those worlds alone
the stated level holds (for an F = 1 entry: every level, then the minute's still hold);
(3) for F = 1 entries, ``independent_check.py`` (none of the project's protocol code).
``--annotate`` writes (2) and (3) into each entry (``third_check_fitness``,
``independent_check``). ``--reverify`` runs (1) under the current protocol (``VerifyConfig``'s
defaults and ``VariationConfig``'s joint offsets, not the atlas's own: a protocol made stricter
since the atlas was computed) and, with ``--annotate``, rewrites each entry with what holds now
and the atlas's config with that protocol (``atlas_entry.reverify``; the fresh worlds are then
asked about the level it holds now). ``--joint-offset-deg D``: every check's worlds (not the
nominal one) with each joint up to D off its commanded angle (``variation.joint_offsets``):
what the entries would hold under that protocol, on the same worlds otherwise (not with
``--annotate``).
``--alternates`` re-checks the atlas's second poses (``nao_mjx.alternates``) instead of its
entries, the same way. One row per entry; exit 1 when an entry does not reproduce its stated
level or an F = 1 entry fails the independent check.

  python benchmarks/recheck_atlas.py [--atlas PATH] [--objects box ball] [--unchecked]
      [--alternates] [--joint-offset-deg D] [--csv rows.csv]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from _cli import print_markdown, write_csv

FRESH_CHECK = 1_000_000  # the check number of the fresh worlds: far from any run's checks


def main(argv=None) -> int:
    from nao_mjx import atlas, atlas_entry, atlas_files, scoring, shares, verification
    from nao_mjx import config as config_lib
    from nao_mjx import scene as scene_lib

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--atlas", default=str(atlas.SHIPPED))
    ap.add_argument("--objects", nargs="+", default=["box", "ball"])
    ap.add_argument("--fresh-check", type=int, default=FRESH_CHECK)
    ap.add_argument("--fresh-worlds", type=int, default=None,
                    help="held-out worlds of the fresh check (default: the atlas's "
                         "verify.num_worlds): more worlds estimate how often a pose fails")
    ap.add_argument("--unchecked", action="store_true",
                    help="only the entries with no third check yet (new ones)")
    ap.add_argument("--csv", default=None)
    ap.add_argument("--alternates", action="store_true",
                    help="the atlas's alternates (second poses at an entry's height), not its "
                         "entries")
    ap.add_argument("--annotate", action="store_true",
                    help="write each entry's independent check and third check into the atlas")
    ap.add_argument("--reverify", action="store_true",
                    help="check under the current protocol (verification settings, joint "
                         "offsets; with --annotate: rewrite the entries and the atlas's "
                         "config with the outcome)")
    ap.add_argument("--joint-offset-deg", type=float, default=None, metavar="D",
                    help="every check's worlds with the joints up to D deg off (a protocol "
                         "that varies them): what each entry holds then")
    args = ap.parse_args(argv)
    if args.joint_offset_deg is not None and (args.annotate or not (
            0 <= args.joint_offset_deg <= 5)):
        print("error: --joint-offset-deg is 0..5 and measures only (no --annotate)",
              file=sys.stderr)
        return 2
    data = json.loads(Path(args.atlas).read_text())
    cfg = config_lib.from_dict(config_lib.Config, data["config"])
    if args.joint_offset_deg is not None:
        cfg = config_lib.merge(cfg, {"variation": {"joint_offset_max_deg": args.joint_offset_deg}})
    if args.reverify:  # the protocol of today: its verification and its joint offsets
        now = config_lib.to_dict(config_lib.Config())
        cfg = config_lib.merge(cfg, {"verify": now["verify"], "variation": {
            "joint_offset_max_deg": now["variation"]["joint_offset_max_deg"]}})
        data["config"] = config_lib.to_dict(cfg)
    atlas_cfg = cfg
    rows, bad = [], 0
    from nao_mjx import alternates

    poses = data.get(alternates.KEY, []) if args.alternates else data["entries"]
    for e in sorted(poses, key=lambda e: (e["object"], e["height_cm"])):
        if e["object"] not in args.objects or (args.unchecked and "third_check_worlds" in e):
            continue
        t0 = time.perf_counter()
        cfg = atlas_entry.config_for(e, atlas_cfg)  # set down where the entry was found
        fresh_cfg = (cfg if args.fresh_worlds is None else
                     config_lib.merge(cfg, {"verify": {"num_worlds": args.fresh_worlds}}))
        scene = scene_lib.build_scene(e["object"], e["height_cm"], physics=cfg.physics,
                                      config=cfg.scene)
        genome = atlas.start_pose(e)
        seat = e["discovered_height_cm"]
        stated = e["verified_fitness"]
        levels = e["verified_levels"]  # the level the fresh worlds are asked about
        if args.reverify:
            new = atlas_entry.reverify(e, cfg)
            own = {"verified_fitness": new["verified_fitness"]}
            levels = new["verified_levels"]  # what it holds now, not what it stated
        else:
            run_check = verification.verify(scene, cfg, genome, e["search_fitness"],
                                            verification.verification_key(e["seed"], e["check"]),
                                            seat_height_cm=seat)
            second = atlas_entry.second_check(scene, cfg, genome, e["search_fitness"],
                                              e["seed"], seat)
            own = min(run_check, second, key=lambda v: v["verified_levels"])
        fresh = verification.verify(scene, fresh_cfg, genome, e["search_fitness"],
                                    verification.verification_key(e["seed"], args.fresh_check),
                                    seat_height_cm=seat, world_levels=levels)
        # Of an F = 1 entry (reverify: of what it holds now, checked there already)
        independent = (new["independent_check"] if args.reverify
                       else atlas.independent_verdict(e)) or "-"
        bad += independent.startswith("fell")
        e["independent_check"] = independent if independent != "-" else None
        e["third_check_fitness"] = fresh["verified_fitness"]
        # Worlds where the stated level holds, each on its own (at F = 1 with the minute's
        # hold; below it, then at rest: verification.world_holds).
        e["third_check_worlds"] = shares.holding(fresh, levels)
        if args.reverify:  # what holds now (its own independent verdict: None below F = 1)
            for key in atlas_entry.SHARE_KEYS:  # measured under the old settings
                e.pop(key, None)
            e.update(new, third_check_fitness=fresh["verified_fitness"],
                     third_check_worlds=e["third_check_worlds"])
        same = abs(own["verified_fitness"] - stated) < 1e-6
        bad += not same
        rows.append({"object": e["object"], "height_cm": e["height_cm"],
                     "stated_F": stated, "own_check_F": own["verified_fitness"],
                     "fresh_worlds_F": fresh["verified_fitness"],
                     "fresh_worlds": fresh["held_out_worlds"] + 1,
                     "fresh_worlds_holding": e["third_check_worlds"][0],
                     "independent_check": independent,
                     "servo_load_max": e["servo_load_max"],
                     "seconds": round(time.perf_counter() - t0, 1)})
        print(f"{e['object']} {e['height_cm']:g} cm: stated {stated:.1f}, own "
              f"check {own['verified_fitness']:.1f}, fresh worlds {fresh['verified_fitness']:.1f}"
              f" ({e['third_check_worlds'][0]}/{e['third_check_worlds'][1]} hold"
              f" {scoring.fitness_of_levels(levels, cfg.fitness.num_levels):.1f}), "
              f"independent: {independent}",
              file=sys.stderr, flush=True)
    if args.annotate:  # the --atlas file itself (a copy's folder may hold another atlas.json)
        atlas_files.write_json(Path(args.atlas), data["entries"],
                               {k: v for k, v in data.items() if k != "entries"})
    if rows:
        print_markdown(rows)
    write_csv(rows, args.csv)
    held = sum(r["fresh_worlds_F"] >= r["stated_F"] - 1e-6 for r in rows)
    print(f"\n{len(rows)} entries; {len(rows) - bad} reproduce (own check, independent check of "
          f"F = 1); the stated level holds on fresh worlds in {held}/{len(rows)}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
