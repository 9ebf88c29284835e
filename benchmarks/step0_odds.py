"""How often does step 0 end a run, and after how many starts: the atlas's entry at a height,
its alternates (second poses checked there), then its neighbours' poses carried there
(``atlas.starts_for(..., fallback_rings=R)``).

For each object, height and seed it does what ``evolve --init atlas`` does before any search:
discovers the seat height, takes the starts (``--rings`` rings of neighbours after the entry
there), sets the run down where they were, and checks them in order with the run's check
(``loop.make_check``: the 17 worlds, stopping at the first failure, then the screen), as
``start.step_zero`` does, each start on the run's k-th worlds. Step 0's checks are a prefix:
the policy with fewer rings checks the same first starts on the same worlds, so one pass
gives every policy up to ``--rings``. One JSON line a run (``--log``); a table per height:
the seeds step 0 ends for with the entry alone and with each ring of neighbours after it,
and the check seconds each policy spends (a run whose starts all fail pays them all before
its search).

``--jobs N`` runs N seeds at a time with ``--threads`` rollout threads each (a many-core host
standing in for N small machines: say which in every figure; the seconds are of one job).
``--atlas`` takes the starts from another atlas file (a candidate entry, before it is shipped).

  python benchmarks/step0_odds.py --objects box ball --heights 12 16.5 --seeds 16 --rings 1 \\
      --jobs 16 --threads 1 --log step0.jsonl
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import statistics
import sys
import time

from _cli import print_markdown


def run_one(job: dict) -> dict:
    """Step 0 of one (object, height, seed) with every start offered; what each check held."""
    from nao_mjx import atlas, discover, loop, placement
    from nao_mjx import config as config_lib
    from nao_mjx import scene as scene_lib

    cfg = config_lib.load_preset(job["preset"])
    scene = scene_lib.build_scene(job["object"], job["height"], physics=cfg.physics,
                                  config=cfg.scene)
    seat = discover.discover_c(scene, cfg.discovery)[0].height_cm
    book = job.get("atlas") or atlas.SHIPPED
    starts = atlas.starts_for(job["object"], job["height"], path=book,
                              fallback_rings=job["rings"])
    cfg = placement.as_starts_were(cfg, starts)
    checks, began = [], [0.0]

    def on_check_start(candidate):
        began[0] = time.perf_counter()

    def on_check(candidate, v, held):
        screen = v.get("screen") or {}
        checks.append({"start": candidate.get("start"), "held": bool(held),
                       "verified_levels": int(v["verified_levels"]),
                       "screen": screen.get("holding"),
                       "below_floor": bool(screen.get("below_floor")),
                       "seconds": round(time.perf_counter() - began[0], 2)})

    hooks = loop.Callbacks(on_check_start=on_check_start, on_check=on_check)
    check = loop.make_check(scene, cfg, job["seed"], seat, nthread=job["threads"])
    t0 = time.perf_counter()
    zero = loop.step_zero(scene, starts, cfg, check, seat, callbacks=hooks)
    here = bool(starts) and abs(starts[0].height_cm - job["height"]) < atlas.SAME_HEIGHT_CM
    # How many starts each policy offers, from atlas.starts_for itself (fewer a ring at the
    # atlas's ends; the same for every policy where the entry there holds less than F = 1).
    by_ring = [len(atlas.starts_for(job["object"], job["height"], path=book, fallback_rings=r))
               for r in range(job["rings"] + 1)]
    alone = len(atlas.starts_for(job["object"], job["height"], path=book, fallback_rings=0,
                                 second_poses=False))
    return {**{k: job[k] for k in ("object", "height", "seed", "rings", "threads")},
            **({"atlas": str(job["atlas"])} if job.get("atlas") else {}),
            "seat_cm": round(seat, 4), "entry_here": here, "offered_by_ring": by_ring,
            "offered_alone": alone,
            "offered": [s.height_cm for s in starts], "checks": [
                {**c, "place": [s.source for s in zero.starts].index(c["start"])} for c in checks],
            "step0_s": round(time.perf_counter() - t0, 2), "held": zero.held}


def policy_rows(runs: list[dict], rings: int) -> list[dict]:
    """Per (object, height): step 0's end with the entry alone, with its alternates after it
    (where any run was offered some), and with 1..``rings`` rings of neighbours after those
    (a prefix of the starts checked: step 0 stops at the first start that holds), and the
    seconds each spends. Heights with an entry there only. Runs logged before
    ``offered_by_ring`` was (``--rings 1``) offered the entry, then the rest; before
    ``offered_alone`` was, no alternates."""
    table = {}
    for r in (r for r in runs if r["entry_here"]):
        table.setdefault((r["object"], r["height"]), []).append(r)
    out = []
    for (obj, h), rs in sorted(table.items()):
        row = {"object": obj, "height_cm": h, "seeds": len(rs)}
        policies = [("entry alone", lambda r: r.get("offered_alone", 1))]
        if any(_offered(r, 0) > r.get("offered_alone", 1) for r in rs):
            policies.append(("entry, alternates", lambda r: _offered(r, 0)))
        policies += [(f"+{ring} ring{'s' * (ring > 1)}", lambda r, ring=ring: _offered(r, ring))
                     for ring in range(1, rings + 1)]
        for name, offered in policies:
            ended, secs = 0, []
            for r in rs:  # the checks of the first n starts offered (a start skipped as a
                n = offered(r)  # pose checked has none)
                used = [c for c in r["checks"] if c["place"] < n]
                ended += any(c["held"] for c in used)
                secs.append(sum(c["seconds"] for c in used))
            row[f"{name}: ends"] = f"{ended}/{len(rs)}"
            row[f"{name}: check s (median)"] = round(statistics.median(secs), 1)
        out.append(row)
    return out


def _offered(run: dict, ring: int) -> int:
    """How many of ``run``'s starts the policy with ``ring`` rings offers."""
    if "offered_by_ring" in run:
        return run["offered_by_ring"][ring]
    if run["rings"] != 1:
        raise ValueError("a run logged without offered_by_ring must be of --rings 1")
    return 1 if ring == 0 else len(run["offered"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", nargs="+", default=["box", "ball"], choices=("box", "ball"))
    ap.add_argument("--heights", type=float, nargs="+", default=[12.0, 15.0])
    ap.add_argument("--cases", nargs="+", default=None, metavar="OBJECT:HEIGHT",
                    help="instead of --objects x --heights, e.g. box:13.5 ball:12.75")
    ap.add_argument("--seeds", type=int, default=8, help="seeds 0..N-1")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--rings", type=int, default=1, help="rings of neighbours after the entry")
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--threads", type=int, default=None, help="rollout threads a job")
    ap.add_argument("--log", default=None, help="JSON lines, one a run (appended)")
    ap.add_argument("--atlas", default=None, metavar="ATLAS.json",
                    help="the atlas step 0 takes its starts from (default: the shipped one)")
    args = ap.parse_args(argv)
    cases = ([(c.split(":")[0], float(c.split(":")[1])) for c in args.cases] if args.cases
             else [(o, h) for o in args.objects for h in args.heights])
    jobs = [{"object": o, "height": h, "seed": s, "rings": args.rings, "preset": args.preset,
             "threads": args.threads, "atlas": args.atlas}
            for o, h in cases for s in range(args.first_seed, args.first_seed + args.seeds)]
    runs = []
    ctx = multiprocessing.get_context("spawn")  # no fork after JAX's threads start
    with ctx.Pool(max(1, args.jobs)) as pool:
        for r in pool.imap_unordered(run_one, jobs):
            runs.append(r)
            print(json.dumps(r), file=sys.stderr, flush=True)
            if args.log:
                with open(args.log, "a") as f:
                    f.write(json.dumps(r) + "\n")
    rows = policy_rows(runs, args.rings)
    if rows:
        print_markdown(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
