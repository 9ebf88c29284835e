"""The main command as a user runs it, over objects, heights and seeds: what each run ends with.

For every object, height and seed it runs ``python -m nao_mjx.evolve --object O --height H
--seed S`` (the defaults: ``--init atlas``, the backend's preset; ``--extra`` flags added) in a
fresh output folder, times the process (wall, start to exit), and reads its ``result.json``:
the verified F, where it started, evaluations, checks, the stop reason and the independent
check. One CSV row per run (``--csv``, appended as each run ends), a Markdown table at the end.
Heights run one after another: a figure from a loaded machine is not a figure.

  python benchmarks/bench_heights.py --objects box ball --heights 12.5:19.5 --step 1 \\
      --csv benchmarks/logs/main_half_heights.csv
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _cli import print_markdown

COLUMNS = ("object", "height_cm", "seed", "discovered_height_cm", "started_from",
           "verified_fitness", "evaluations", "checks", "stop_reason", "exit", "process_wall_s",
           "independent_check")


def _heights(text: str, step: float) -> list[float]:
    lo, _, hi = text.partition(":")
    lo, hi = float(lo), float(hi or lo)
    n = int(round((hi - lo) / step))
    return [round(lo + i * step, 4) for i in range(n + 1)]


def run_one(obj: str, height: float, seed: int, extra: list[str], out: Path) -> dict:
    """One main command; its row (``COLUMNS``)."""
    cmd = [sys.executable, "-m", "nao_mjx.evolve", "--object", obj, "--height", f"{height:g}",
           "--seed", str(seed), "--out", str(out), *extra]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    row = {"object": obj, "height_cm": height, "seed": seed, "exit": proc.returncode,
           "process_wall_s": round(wall, 2)}
    try:
        r = json.loads((out / "result.json").read_text())
    except (OSError, ValueError):
        print(proc.stderr[-2000:], file=sys.stderr)
        return row
    return {**row, "discovered_height_cm": r["discovered_height_cm"],
            "started_from": r.get("started_from"),
            "verified_fitness": r["verification"]["verified_fitness"],
            "evaluations": r["evaluations"], "checks": r["checks"],
            "stop_reason": r["stop_reason"], "independent_check": r.get("independent_check")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", nargs="+", default=["box", "ball"], choices=("box", "ball"))
    ap.add_argument("--heights", default="12.5:19.5", help="LO:HI [cm]")
    ap.add_argument("--step", type=float, default=1.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--extra", nargs=argparse.REMAINDER, default=[],
                    help="flags passed on to evolve (last on the line)")
    ap.add_argument("--csv", default=None)
    ap.add_argument("--keep", default=None, metavar="DIR",
                    help="keep each run's output folder as DIR/OBJECTHEIGHT-SEED (default: "
                         "a temporary folder, removed at the end)")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        parent = Path(args.keep) if args.keep else Path(tmp)
        for obj in args.objects:
            for h in _heights(args.heights, args.step):
                for seed in args.seeds:
                    out = parent / f"{obj}{h:g}-{seed}"
                    if args.keep and out.exists():
                        print(f"error: {out} exists; --keep needs a fresh folder",
                              file=sys.stderr)
                        return 2
                    row = run_one(obj, h, seed, args.extra, out)
                    rows.append(row)
                    print(json.dumps(row), file=sys.stderr, flush=True)
                    if args.csv:
                        new = not os.path.exists(args.csv)
                        with open(args.csv, "a", newline="") as f:
                            w = csv.DictWriter(f, COLUMNS)
                            if new:
                                w.writeheader()
                            w.writerow(row)
    print_markdown([{k: r.get(k) for k in COLUMNS if k != "discovered_height_cm"}
                    for r in rows])
    within = sum(1 for r in rows if (r.get("verified_fitness") or 0) >= 1 - 1e-6
                 and r["process_wall_s"] <= 60)
    print(f"\n{within}/{len(rows)} runs ended with a verified F = 1 within 60 s process wall")
    return 0


if __name__ == "__main__":
    sys.exit(main())
