"""README's atlas table from an atlas.json: per height, each object's verified F (bold where
F = 1), its fresh worlds (``recheck_atlas.py --annotate``'s third check: single worlds holding
the stated level), its world share (of 49 single worlds, ``atlas_entry.with_share``), the worst
servo load at rest, and its run's check under the other contact models; † where the hips
were set down ahead of the ball's top (``nao_mjx.placement``).

  python benchmarks/atlas_table.py [--atlas nao_mjx/data/atlas.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _cells(e: dict | None) -> list[str]:
    """[F, fresh worlds, world share, servo load, other contact models] of one entry."""
    if e is None:
        return ["–"] * 5
    f = e["verified_fitness"]
    fresh = e.get("third_check_worlds")
    share = e.get("worlds_holding")
    other = e.get("other_contact_models") or {}
    return [f"**{f:.1f}**" if f >= 1 - 1e-6 else f"{f:.1f}",
            f"{fresh[0]} of {fresh[1]}" if fresh and e["verified_levels"] else "–",
            f"{share[0]} of {share[1]}" if share else "–",
            f"{e['servo_load_max']:.2f}",
            ", ".join(f"{other[k]:.1f}" for k in sorted(other)) or "–"]


def table(entries: list[dict]) -> str:
    """The Markdown table, one row a height of either object, in height order."""
    from nao_mjx import placement

    by = {(e["object"], e["height_cm"]): e for e in entries}
    rows = ["| height [cm] | ball: verified F | ball: fresh worlds | ball: world share | "
            "box: verified F | box: fresh worlds | box: world share | servo load max, "
            "ball / box | other contact models (elliptic, noslip), ball / box |",
            "|" + "---|" * 9]
    for h in sorted({h for _, h in by}):
        ball, box = by.get(("ball", h)), by.get(("box", h))
        b, x = _cells(ball), _cells(box)
        ahead = " †" if ball is not None and placement.of(ball) else ""
        rows.append(f"| {h:g}{ahead} | " + " | ".join(b[:3] + x[:3]) +
                    f" | {b[3]} / {x[3]} | {b[4]} / {x[4]} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    from nao_mjx import atlas

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--atlas", default=str(atlas.SHIPPED))
    args = ap.parse_args(argv)
    try:
        entries = json.loads(Path(args.atlas).read_text())["entries"]
    except (OSError, ValueError, KeyError) as err:
        print(f"error: {args.atlas}: {err}", file=sys.stderr)
        return 2
    print(table(entries))
    return 0


if __name__ == "__main__":
    sys.exit(main())
