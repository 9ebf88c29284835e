"""Run folders (``result.json`` + ``config.toml``) of the verified F = 1 runs in a
``bench_search.py`` JSON-lines log: the candidates ``share_of_results.py`` screens and
``python -m nao_mjx.atlas --start`` checks, from runs made on another machine (the lent host's
CPUs) where only the log came back.

Each folder holds the run's checked pose, the object and height, the seat height it was
checked at and where its hips were set down, and the config it was checked under (``--preset``
with that placement: the checks read ``verify``, ``variation`` and ``fitness``, which a
variant's search settings do not touch). Rows written before the log recorded the pose in
radians, its seat and its placement (2026-12-23) give the pose in degrees to 0.01°, within
the joint limits (the pose written is that rounded one: every later check is of it), and
need ``--atlas-start``: the run started from the atlas (``start=atlas``), so it was set down
where the atlas's starts were and checked at the seat discovered at its height, both found
again here.

  python benchmarks/results_of_log.py LOG.jsonl [LOG.jsonl ...] --out DIR [--atlas-start]
      [--variants main frontier] [--preset cpu]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def _rows(paths, variants):
    for path in paths:
        with open(path) as f:
            for n, line in enumerate(f, 1):
                if not line.strip():
                    continue
                try:
                    row = json.loads(line)
                except ValueError:
                    raise ValueError(f"{path}:{n}: not a JSON line") from None
                if variants and row.get("variant") not in variants:
                    continue
                if row.get("verified_F", 0.0) >= 1.0 - 1e-6:
                    yield path, n, row


def folder_of(row: dict, cfg, *, atlas_start: bool, found: dict) -> tuple[dict, object, str]:
    """(result.json's dict, the config it was checked under, how its placement and seat
    were known) of one log row; ``found`` caches (object, height) -> (seat cm, placement m)."""
    from nao_mjx import atlas, discover, genome as genome_lib, placement, results
    from nao_mjx import scene as scene_lib

    obj, height = row["object"], float(row["height_cm"])
    if "best_genome_rad" in row:
        genome = np.asarray(row["best_genome_rad"], np.float32)
        seat, ahead, how = float(row["seat_height_cm"]), float(row["seat_offset_x_m"]), "log"
    elif atlas_start:
        # Rounding to 0.01° can put a joint held at its limit (the ball's ankles) just past
        # it; the run's pose was inside, so the limit is the nearer reading.
        genome = np.clip(np.deg2rad(np.asarray(row["best_genome_deg"], np.float64)),
                         genome_lib.LOWER, genome_lib.UPPER).astype(np.float32)
        if (obj, height) not in found:
            scene = scene_lib.build_scene(obj, height, physics=cfg.physics, config=cfg.scene)
            starts = atlas.starts_for(obj, height)
            found[(obj, height)] = (discover.discover_c(scene, cfg.discovery)[0].height_cm,
                                    placement.as_starts_were(cfg, starts)
                                    .fitness.seat_offset_x_m)
        seat, ahead = found[(obj, height)]
        how = "degrees to 0.01°; seat and placement of the atlas start, found again"
    else:
        raise ValueError("the row has no best_genome_rad (an older log): pass --atlas-start "
                         "if its runs started from the atlas")
    result = {"object": obj, "true_height_cm": height, "discovered_height_cm": seat,
              placement.KEY: ahead,
              "best_pose": results.pose_table(genome_lib.genome_to_joints(genome)),
              "verification": {"verified_fitness": float(row["verified_F"])},
              "from_log": {"variant": row.get("variant"), "seed": row.get("seed"),
                           "evaluations": row.get("evaluations"), "how": how}}
    return result, placement.with_placement(cfg, ahead), how


def main(argv=None) -> int:
    import tomli_w

    from nao_mjx import config as config_lib

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("logs", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--variants", nargs="*", default=None)
    ap.add_argument("--atlas-start", action="store_true",
                    help="older rows: the runs started from the atlas (start=atlas)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    cfg = config_lib.load_preset(args.preset)
    found, todo = {}, []
    try:  # every row read and every folder named before anything is written
        for path, n, row in _rows(args.logs, args.variants):
            result, run_cfg, how = folder_of(row, cfg, atlas_start=args.atlas_start,
                                             found=found)
            name = (f"{row['object']}{row['height_cm']:g}_{row.get('variant', 'run')}_"
                    f"seed{row.get('seed', n)}_{Path(path).stem}")
            todo.append((out / name, result, run_cfg, f"{Path(path).name}:{n}", how))
        taken = [str(d) for d, *_ in todo if d.exists()]
        if taken:
            raise ValueError(f"{taken[0]} exists (a folder is never overwritten)")
    except (OSError, ValueError, KeyError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if not todo:
        print("error: no run in these logs verified F = 1", file=sys.stderr)
        return 2
    for d, result, run_cfg, where, how in todo:
        d.mkdir(parents=True)
        (d / "result.json").write_text(json.dumps(result, indent=1))
        (d / "config.toml").write_text(tomli_w.dumps(config_lib.to_dict(run_cfg)))
        print(f"{d}: {where}, seat {result['discovered_height_cm']:.4f} cm, hips "
              f"{100 * result['seat_offset_x_m']:.1f} cm ahead ({how})")
    print(f"{len(todo)} run folders under {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
