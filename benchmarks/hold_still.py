"""Atlas entries left still for minutes in plain MuJoCo: do they stay put?

Each entry's pose is set down where it was found (its placement) in ``nao_mjx.independent``'s
world (the nominal model, none of the protocol's code), lands for 2 s, and is then left with
its servos holding the pose and no drive for ``--seconds``. Printed every ``--every`` seconds:
the hips' distance from the object's centre [cm] (a pose creeping off a ball drifts outward),
the torso's tilt, the share of the weight on the object, and the torso's speed. A real NAO
holds a pose for minutes; the protocol's longest rest is its final minute. ``--noslip N``
runs MuJoCo's noslip solver after each step (the checks do not): soft contacts let a body
slide slowly under a force well inside the friction cone, and noslip removes that slip.

  PYTHONPATH=. python benchmarks/hold_still.py --objects ball --heights 18.375 18.5 --seconds 300
  PYTHONPATH=. python benchmarks/hold_still.py --objects box ball --seconds 600 --every 120
  PYTHONPATH=. python benchmarks/hold_still.py --objects box --heights 13 --seconds 900 --noslip 20
  PYTHONPATH=. python benchmarks/hold_still.py --results RUN_DIR [RUN_DIR ...] --seconds 600

``--results`` holds runs' result poses instead (``evolve``'s folders, or
``results_of_log.py``'s), each set down where its run set it, a row set named by its folder.
"""

from __future__ import annotations

import argparse
import csv
import sys

import mujoco
import numpy as np

from nao_mjx import atlas, independent, placement


def hold(entry: dict, seconds: float, every: float, noslip: int = 0) -> list[dict]:
    """Rows (t, hips from the centre, tilt, weight share, speed, on the seat) of one entry;
    ``noslip``: MuJoCo's noslip iterations (0: the project's model, which has none)."""
    world = independent.World(entry["object"], float(entry["height_cm"]))
    world.m.opt.noslip_iterations = noslip
    world.pose({name: row["rad"] for name, row in entry["pose"].items()})
    world.place(placement.of(entry))
    m, d = world.m, world.d
    mujoco.mj_step(m, d, nstep=round(independent.LAND_S / m.opt.timestep))
    rows, t0 = [], d.time
    for k in range(int(round(seconds / every)) + 1):
        if k:
            mujoco.mj_step(m, d, nstep=round(every / m.opt.timestep))
        state, (share, speed) = world.state(), world.share_and_speed()
        rel = d.site_xpos[world.hips][:2] - d.xpos[world.object][:2]
        rows.append({"object": entry["object"], "height_cm": entry["height_cm"],
                     "t_s": round(d.time - t0, 1),
                     "hips_from_centre_cm": round(100 * float(np.linalg.norm(rel)), 2),
                     "tilt_deg": round(state["tilt_deg"], 1),
                     "weight_share": round(float(share), 3),
                     "speed_m_s": float(f"{speed:.2g}"), "on_seat": state["on_seat"]})
    return rows


def result_entry(run_dir) -> dict:
    """An entry-like dict (``hold``'s argument) of a run folder's ``result.json``: its pose,
    object, height and placement, named by the folder."""
    import json
    from pathlib import Path

    r = json.loads((Path(run_dir) / "result.json").read_text())
    return {"object": r["object"], "height_cm": float(r["true_height_cm"]),
            "pose": r["best_pose"], placement.KEY: placement.of(r), "name": Path(run_dir).name}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--atlas", default=str(atlas.SHIPPED))
    ap.add_argument("--objects", nargs="+", default=["ball"], choices=["box", "ball"])
    ap.add_argument("--heights", nargs="+", type=float, help="cm (default: every entry)")
    ap.add_argument("--seconds", type=float, default=300.0)
    ap.add_argument("--every", type=float, default=60.0)
    ap.add_argument("--noslip", type=int, default=0,
                    help="MuJoCo noslip iterations (0: the model as the checks run it); "
                         "tells soft-contact slip from a pose that really slides")
    ap.add_argument("--results", nargs="+", metavar="RUN_DIR",
                    help="hold these runs' result poses instead of atlas entries")
    ap.add_argument("--csv")
    args = ap.parse_args(argv)
    rows, missing = [], []
    if args.results:
        try:
            found = [result_entry(d) for d in args.results]
        except (OSError, ValueError, KeyError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        for e in found:
            held = [{"pose": e["name"], **r} for r in hold(e, args.seconds, args.every,
                                                           args.noslip)]
            rows += held
            print(f"{e['name']}: {held[-1]}", file=sys.stderr, flush=True)
    entries = [] if args.results else atlas.load_atlas(args.atlas)
    for obj in [] if args.results else args.objects:
        heights = args.heights or sorted(e["height_cm"] for e in entries if e["object"] == obj)
        for h in heights:
            e = atlas.nearest(entries, obj, h, atlas.SAME_HEIGHT_CM)
            if e is None:
                missing.append(f"{obj} {h:g} cm")
                continue
            rows += hold(e, args.seconds, args.every, args.noslip)
            print(f"{obj} {h:g} cm: {rows[-1]}", file=sys.stderr, flush=True)
    if missing:
        print(f"error: no atlas entry for {', '.join(missing)}", file=sys.stderr)
    if rows:
        print("| " + " | ".join(rows[0]) + " |\n|" + "---|" * len(rows[0]))
        for r in rows:
            print("| " + " | ".join(str(v) for v in r.values()) + " |")
        if args.csv:
            with open(args.csv, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(rows[0]))
                w.writeheader()
                w.writerows(rows)
    return 2 if missing else 0


if __name__ == "__main__":
    sys.exit(main())
