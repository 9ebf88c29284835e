"""In how many of a run's check worlds can each start at a height not be set down at all?

A start that cannot be placed in one world of a check fails that check at once (its first
world's placement: "unplaceable", 0.02 s), whatever it would hold. For each start step 0
offers at OBJECT HEIGHT (``atlas.starts_for``: the entry, its second poses, ``--rings`` of
neighbours carried), this places the pose, nothing rolled out (``CEngine.evaluate(...,
placement_only=True)``), in the worlds of the first ``--checks`` checks of seeds
0..``--seeds``-1 (``verification.verification_key(seed, k)``: the worlds the run's k-th
check draws) and counts the worlds where it is unplaceable (``geometry``'s rule: moved out
of the floor or object by more than ``fitness.max_shift_m``, or ``max_penetration_m``
left), with the largest shift seen: how near the pose sits to the limit.

  python benchmarks/placement_odds.py --object ball --height 16.5 --seeds 16 --checks 3
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def start_odds(obj: str, height_cm: float, seeds: int, checks: int, book=None,
               rings: int = 0) -> list[dict]:
    """One row per start: ``{"start", "worlds", "unplaceable", "max_shift_mm"}``."""
    from nao_mjx import atlas, discover, placement, protocol, verification
    from nao_mjx import config as config_lib
    from nao_mjx import scene as scene_lib
    from nao_mjx.mujoco_c import CEngine

    cfg = config_lib.load_preset("cpu")
    scene = scene_lib.build_scene(obj, height_cm, physics=cfg.physics, config=cfg.scene)
    seat = discover.discover_c(scene, cfg.discovery)[0].height_cm
    starts = atlas.starts_for(obj, height_cm, path=book or atlas.SHIPPED, fallback_rings=rings)
    cfg = placement.as_starts_were(cfg, starts)
    params = protocol.params_from_config(scene.object, cfg.fitness, seat / 100.0)
    worlds = [verification.verification_worlds(scene, cfg, verification.verification_key(s, k))
              for s in range(seeds) for k in range(checks)]
    engine = CEngine(scene, cfg.fitness, nthread=1)
    schedule = protocol.make_schedule(engine.model.opt.timestep, cfg.fitness,
                                      final_hold_s=cfg.verify.final_hold_s)
    rows = []
    try:
        for s in starts:
            genome = np.asarray(s.genome, np.float64)
            bad = total = 0
            top = 0.0
            for w in worlds:
                n = len(w.floor_friction)
                _, m = engine.evaluate(np.repeat(genome[None], n, 0), w, params, schedule,
                                       required=1, placement_only=True)
                shift = np.asarray(m["shift_m"], np.float64).ravel()
                pen = np.asarray(m["penetration_m"], np.float64).ravel()
                bad += int(((shift > float(params.max_shift_m))
                            | (pen > float(params.max_penetration_m))).sum())
                total += n
                top = max(top, float(shift.max()))
            rows.append({"start": s.source, "worlds": total, "unplaceable": bad,
                         "max_shift_mm": round(1000 * top, 2)})
    finally:
        engine.close()
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--object", required=True, choices=("box", "ball"))
    ap.add_argument("--height", type=float, required=True, help="cm")
    ap.add_argument("--seeds", type=int, default=16, help="seeds 0..N-1")
    ap.add_argument("--checks", type=int, default=3, help="each seed's first N checks")
    ap.add_argument("--rings", type=int, default=0, help="rings of neighbours too")
    ap.add_argument("--atlas", default=None, metavar="ATLAS.json")
    args = ap.parse_args(argv)
    if args.seeds < 1 or args.checks < 1 or args.rings < 0:
        print("error: --seeds and --checks must be >= 1, --rings >= 0", file=sys.stderr)
        return 2
    rows = start_odds(args.object, args.height, args.seeds, args.checks, args.atlas,
                      args.rings)
    if not rows:
        print(f"error: the atlas offers no start at {args.object} {args.height:g} cm",
              file=sys.stderr)
        return 2
    for r in rows:
        print(f"{r['start']}: unplaceable in {r['unplaceable']} of {r['worlds']} check worlds; "
              f"largest shift {r['max_shift_mm']:.1f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
