"""How many of many single held-out worlds atlas entries hold F = 1 in, at their own height:
a sharper rank of candidate entries than their own 49-world shares.

A run's step 0 ends at a start that holds every level in all 17 worlds of its check and then in
45 or more of the 49 worlds of its screen (``shares.screened``): a pose holding a share p of
single worlds does that about p ** 16 × P(Binomial(48, p) ≥ 44) of the time (the nominal world
held: ``step0_model``), 0.72 at p = 0.98, 0.92 at p = 0.995. An entry's own 49 worlds cannot
tell those apart (47 against 49 of 49). For each ``--cases`` OBJECT:HEIGHT and each atlas file
of ``--atlas`` (the first is the one the others are compared with), the F = 1 entry there on
``--worlds`` held-out worlds besides the nominal one, each on its own, every level and the
minute's hold (``verification.every_level_worlds``: what a screen runs), at the entry's seat
and placement, under its atlas's config. Every entry of a height meets the same worlds (check
``WIDE_CHECK`` of ``--seed``'s stream, which no run, entry or screen draws from), so two
entries compare paired: the worlds only one of them holds, and the exact McNemar p. A pose met
in an earlier file at that height is not rolled again. Nothing here changes an atlas: a pose
picked by these worlds is measured again on worlds no pick has seen
(``step0_odds.py --atlas``).

  python benchmarks/wide_share.py --cases ball:14.25 box:12 --atlas nao_mjx/data/atlas.json \\
      cand/atlas.json [--worlds 192] [--seed 7781] [--threads N] [--csv rows.csv]
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import time
from pathlib import Path

from _cli import print_markdown, write_csv

# The check number of these worlds in ``--seed``'s verification stream: past the second check
# (1 << 20), the world shares (1 << 21) and the run's screens (1 << 22 + k).
WIDE_CHECK = 1 << 23


def step0_model(p: float, check_worlds: int, screen_worlds: int, floor: float) -> float:
    """The chance that a pose holding a share ``p`` of single worlds (each independently, the
    nominal one held) passes a run's check (``check_worlds`` held-out worlds, all) and then its
    screen (at least ``floor`` of the nominal world and ``screen_worlds`` more)."""
    need = math.ceil(floor * (screen_worlds + 1) - 1e-9) - 1  # of the screen's held-out ones
    screen = sum(math.comb(screen_worlds, k) * p ** k * (1 - p) ** (screen_worlds - k)
                 for k in range(max(0, need), screen_worlds + 1))
    return p ** check_worlds * screen


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95 % Wilson interval of a share k of n."""
    if n == 0:
        return 0.0, 1.0
    p, z2 = k / n, z * z
    mid, half = (p + z2 / (2 * n)), z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, (mid - half) / (1 + z2 / n)), min(1.0, (mid + half) / (1 + z2 / n))


def mcnemar_p(only_a: int, only_b: int) -> float:
    """The exact two-sided McNemar p of discordant counts ``only_a``, ``only_b``."""
    n = only_a + only_b
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(only_a, only_b) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def main(argv=None) -> int:
    from nao_mjx import atlas, atlas_entry, shares, verification
    from nao_mjx import config as config_lib
    from nao_mjx import scene as scene_lib

    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", required=True, metavar="OBJECT:HEIGHT")
    ap.add_argument("--atlas", nargs="+", default=[str(atlas.SHIPPED)], metavar="ATLAS.json")
    ap.add_argument("--worlds", type=int, default=192, help="held-out worlds an entry")
    ap.add_argument("--seed", type=int, default=7781)
    ap.add_argument("--threads", type=int, default=None, help="rollout threads")
    ap.add_argument("--csv", default=None)
    args = ap.parse_args(argv)
    try:
        cases = [(c.split(":")[0], float(c.split(":")[1])) for c in args.cases]
        books = [(p, json.loads(Path(p).read_text())) for p in args.atlas]
    except (IndexError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.worlds < 1:
        print("error: --worlds must be at least 1", file=sys.stderr)
        return 2
    rows = []
    for obj, h in cases:
        met = []  # (entry, holds, atlas path) of this height, in --atlas order
        for path, data in books:
            e = atlas.nearest(data["entries"], obj, h, atlas.SAME_HEIGHT_CM)
            if e is None or not atlas_entry.holds_every_level(e):
                continue
            genome, offset = atlas.start_pose(e), e.get("seat_offset_x_m", 0.0)
            seen = next((m for m in met if atlas_entry.is_pose_of(m[0], genome, offset)), None)
            t0 = time.perf_counter()
            cfg = config_lib.from_dict(config_lib.Config, data["config"])
            odds = functools.partial(step0_model, check_worlds=cfg.verify.num_worlds,
                                     screen_worlds=cfg.verify.screen_worlds,
                                     floor=shares.SHARE_FLOOR)
            if seen is None:
                cfg = config_lib.merge(atlas_entry.config_for(e, cfg),
                                       {"verify": {"num_worlds": args.worlds}})
                scene = scene_lib.build_scene(obj, e["height_cm"], physics=cfg.physics,
                                              config=cfg.scene)
                holds = verification.every_level_worlds(
                    scene, cfg, genome, verification.verification_key(args.seed, WIDE_CHECK),
                    e["discovered_height_cm"], args.threads)
            else:
                holds = seen[1]
            met.append((e, holds, path))
            k, n = int(sum(holds[1:])), len(holds) - 1
            lo, hi = wilson(k, n)
            row = {"object": obj, "height_cm": e["height_cm"], "atlas": path,
                   "same_pose_as": seen[2] if seen else "",
                   "seed": e["seed"], "evaluations": e.get("evaluations"),
                   "own_share": "/".join(map(str, e.get("worlds_holding") or [])),
                   "nominal": bool(holds[0]), "held_out": f"{k}/{n}",
                   "share_95": f"{lo:.3f}-{hi:.3f}",
                   "step0_model": round(odds(k / n) if holds[0] else 0.0, 3),
                   "seconds": round(time.perf_counter() - t0, 1)}
            if met[0][0] is not e:  # paired against the first atlas's entry, world by world
                first = met[0][1]
                a = sum(1 for x, y in zip(first, holds) if x and not y)
                b = sum(1 for x, y in zip(first, holds) if y and not x)
                row.update({"only_first": a, "only_this": b,
                            "mcnemar_p": round(mcnemar_p(a, b), 4)})
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    if not rows:
        print("error: no entry holding F = 1 at those heights", file=sys.stderr)
        return 2
    write_csv(rows, args.csv)
    print_markdown(rows, list(dict.fromkeys(k for r in rows for k in r)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
