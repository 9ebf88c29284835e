"""Height-discovery error table: object x true height -> discovered height, MJX and MuJoCo C.

One batched MJX call per object (all heights at once, compile timed apart), then the MuJoCo C
twin one scene at a time. Prints a Markdown table and optionally writes CSV.

  python benchmarks/discovery_table.py --heights 12 13 14 15 16 17 18 19 20 --csv disc.csv
"""

from __future__ import annotations

import argparse
import csv
import time

from nao_mjx import runtime


def run_table(objects=("box", "ball"), heights=(12.0, 14.0, 16.0, 18.0, 20.0)) -> list[dict]:
    """Rows: object, true_cm, mjx_cm, mjx_err_mm, c_cm, c_err_mm, contact_s, fallen."""
    import jax

    from nao_mjx import discover as discover_lib
    from nao_mjx import scene as scene_lib

    rows = []
    for obj in objects:
        scenes = [scene_lib.build_scene(obj, h) for h in heights]
        t0 = time.perf_counter()
        mjx_results = discover_lib.discover_batch(scenes, check=False)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        discover_lib.discover_batch(scenes, check=False)
        steady = time.perf_counter() - t0
        print(f"# {obj}: {len(scenes)} scenes in one MJX call on {jax.devices()[0].device_kind}: "
              f"first call {first:.1f} s (compile), then {steady:.2f} s", flush=True)
        for scene, r in zip(scenes, mjx_results):
            c, _ = discover_lib.discover_c(scene, check=False)
            rows.append({"object": obj, "true_cm": scene.height_cm,
                         "mjx_cm": r.height_cm, "mjx_err_mm": 10 * r.error_cm,
                         "c_cm": c.height_cm, "c_err_mm": 10 * c.error_cm,
                         "contact_s": r.contact_time_s, "fallen": r.fallen or c.fallen})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", nargs="+", default=["box", "ball"])
    ap.add_argument("--heights", type=float, nargs="+", default=[12, 14, 16, 18, 20])
    ap.add_argument("--csv", default=None)
    args = ap.parse_args(argv)
    runtime.prepare_xla_env()
    runtime.enable_compilation_cache()
    rows = run_table(args.objects, args.heights)
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    print("| object | true [cm] | MJX [cm] | MJX error [mm] | MuJoCo C [cm] | C error [mm] "
          "| contact at [s] | fell |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['object']} | {r['true_cm']:.1f} | {r['mjx_cm']:.2f} | {r['mjx_err_mm']:+.2f} "
              f"| {r['c_cm']:.2f} | {r['c_err_mm']:+.2f} | {r['contact_s']:.2f} "
              f"| {'yes' if r['fallen'] else 'no'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
