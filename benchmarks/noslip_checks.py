"""Each atlas entry's own run's check again under another contact model: how much does its
stated level depend on it?

Every check the project runs (both engines' protocol, the independent check) uses MuJoCo's
soft contacts without noslip, which let a body slip slowly inside the friction cone, on the
pyramidal friction cone. Here the same worlds (the entry's run's check: its seed and check
number, its placement) run in MuJoCo C with ``noslip_iterations`` set (``--noslip N``), or on
the elliptic cone (``--cone elliptic``, with ``--iterations``: 4 solver iterations, the
protocol's, left the elliptic cone unstable in some worlds), and each row says what holds
then: F over all worlds and the worlds that hold the stated level each on its own
(``verification.world_holds``).

  PYTHONPATH=. python benchmarks/noslip_checks.py --objects box ball --csv noslip.csv
  PYTHONPATH=. python benchmarks/noslip_checks.py --noslip 0 --cone elliptic --iterations 100

``--annotate`` writes each F into its entry of ``--atlas`` (``contact_models.OTHER_MODELS``:
the model's name -> F), which the CLI's start note reads (``atlas_notes.contact_note``).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from pathlib import Path

from nao_mjx import atlas, contact_models
from nao_mjx import config as config_lib


model_name = contact_models.model_name


def check_noslip(entry: dict, base, iterations: int, cone: str | None = None,
                 solver_iterations: int | None = None) -> dict:
    """One row: the entry's run's check with ``iterations`` noslip iterations, on the ``cone``
    (the protocol's where None) with ``solver_iterations`` (and as many line-search ones)."""
    t0 = time.perf_counter()
    v = contact_models.check_under(entry, base, contact_models.Model(cone, solver_iterations,
                                                                     iterations))
    held = v["world_holds"]["worlds"]
    return {"object": entry["object"], "height_cm": entry["height_cm"],
            "stated_F": round(entry["verified_fitness"], 1),
            f"{model_name(iterations, cone)}_F": round(v["verified_fitness"], 1),
            "worlds_holding_stated": f"{sum(held)}/{len(held)}",
            "seconds": round(time.perf_counter() - t0, 1)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--atlas", default=str(atlas.SHIPPED))
    ap.add_argument("--objects", nargs="+", default=["box", "ball"], choices=["box", "ball"])
    ap.add_argument("--noslip", type=int, default=20, help="noslip iterations (0: none)")
    ap.add_argument("--cone", default=None, choices=["pyramidal", "elliptic"])
    ap.add_argument("--iterations", type=int, default=None, help="solver iterations")
    ap.add_argument("--csv")
    ap.add_argument("--annotate", action="store_true",
                    help="write each entry's F under this model into --atlas")
    args = ap.parse_args(argv)
    if args.noslip < 0 or (args.iterations is not None and args.iterations < 1):
        print("error: --noslip must be >= 0 and --iterations >= 1", file=sys.stderr)
        return 2
    name = model_name(args.noslip, args.cone)
    data = json.loads(Path(args.atlas).read_text())
    base = config_lib.from_dict(config_lib.Config, data["config"])
    rows = []
    for e in sorted(data["entries"], key=lambda e: (e["object"], e["height_cm"])):
        if e["object"] in args.objects and e["verified_levels"] > 0:
            rows.append(check_noslip(e, base, args.noslip, args.cone, args.iterations))
            print(rows[-1], file=sys.stderr, flush=True)
            if args.annotate:
                e.setdefault(contact_models.OTHER_MODELS, {})[name] = rows[-1][f"{name}_F"]
    if not rows:
        print("error: no entry holding a level", file=sys.stderr)
        return 2
    if args.annotate:  # the whole file again, as the atlas writes it (then moved into place)
        tmp = Path(args.atlas + ".tmp")
        tmp.write_text(json.dumps(data, indent=1) + "\n")
        os.replace(tmp, args.atlas)
    kept = sum(r[f"{name}_F"] >= r["stated_F"] for r in rows)
    print(f"{kept} of {len(rows)} entries hold their stated level under {name}")
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
