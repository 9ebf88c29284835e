"""The atlas CLI's flags (``python -m nao_mjx.atlas``): the parser and the settings it
resolves to (heights, config, output folder), each user mistake a ValueError. The build
itself: ``nao_mjx.atlas``."""

from __future__ import annotations

import argparse
from pathlib import Path

from nao_mjx.atlas_files import ATLAS_FILE


def heights_of(text: str, step: float) -> list[float]:
    """``--heights LOW:HIGH`` with ``--step`` [cm] as the heights, LOW and HIGH included."""
    lo, _, hi = text.partition(":")
    lo = float(lo)
    hi = float(hi) if hi else lo
    if step <= 0 or hi < lo:
        raise ValueError(f"--heights {text}: LOW:HIGH with HIGH >= LOW, --step > 0")
    n = int(round((hi - lo) / step))
    return [round(lo + i * step, 4) for i in range(n + 1)]


def parser(description: str) -> argparse.ArgumentParser:
    """The atlas CLI's flags (``description``: the atlas module's text)."""
    ap = argparse.ArgumentParser(prog="python -m nao_mjx.atlas", description=description,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", nargs="+", default=["box", "ball"])
    ap.add_argument("--heights", default="12:20", help="LOW:HIGH [cm] (inclusive)")
    ap.add_argument("--step", type=float, default=1.0, help="cm between heights")
    ap.add_argument("--preset", default=None, help="settings (default: cpu on a CPU)")
    ap.add_argument("--config", default=None, nargs="+", action="extend", metavar="PATH.toml",
                    help="TOML over the preset, one file after another (B's keys over A's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tries", type=int, default=1,
                    help="searches per entry until one verifies at F = 1, is seated in the "
                         "independent check, holds that under the other contact models and in "
                         "every world of its world shares (seeds seed, seed+1, ...; from the "
                         "neighbouring entries, then from random poses and back in turn); the "
                         "best is kept (more levels held, then seated in the independent "
                         "check, then holding under more other contact models, then the larger "
                         "world shares, then the lower servo load, then symmetric)")
    ap.add_argument("--improve-below", type=float, default=None, metavar="F",
                    help="with --resume: search again for the entries that hold less than F, "
                         "that benchmarks/recheck_atlas.py --annotate saw fall in the "
                         "independent check, or that hold F = 1 but not under every other "
                         "contact model or not in every world of their world shares (both "
                         "measured first where missing); the better of the old and the new "
                         "is kept")
    ap.add_argument("--measure-only", action="store_true",
                    help="with --resume: measure what the entries lack (world shares, the "
                         "other contact models: dropped by recheck_atlas.py --reverify under a "
                         "new protocol) and search nothing")
    ap.add_argument("--time-budget", type=float, default=None, help="minutes per search")
    ap.add_argument("--engine", default="c", choices=("c", "mjx"))
    ap.add_argument("--no-continuation", action="store_true",
                    help="every entry from random poses (no start from the neighbouring entries)")
    ap.add_argument("--start", nargs="+", default=[], metavar="RESULT.json",
                    help="poses of earlier runs (evolve's result.json), checked first in the "
                         "first search of each entry of their object, carried to its height")
    ap.add_argument("--no-grid", action="store_true", help="skip atlas_grid.png")
    ap.add_argument("--out", default="runs/atlas")
    ap.add_argument("--resume", action="store_true", help="keep the entries already in --out")
    return ap


def settings(args):
    """(heights, config, output folder) of the flags, checked, and ``args.given`` set: the
    ``--start`` results as (object, ``start.Start``); ValueError (and the config's, the
    scene's and the run folder's errors) for a user mistake."""
    from nao_mjx import config as config_lib
    from nao_mjx import scene as scene_lib
    from nao_mjx import start as start_lib

    heights = heights_of(args.heights, args.step)
    for obj in args.objects:
        scene_lib.check_object(obj)
    for h in heights:
        scene_lib.check_height_cm(h)
    cfg = config_lib.load_preset(args.preset or "cpu")
    cfg = config_lib.load_tomls(args.config, cfg)
    if args.time_budget is not None:
        cfg = config_lib.merge(cfg, {"ga": {"time_budget_min": args.time_budget}})
    if not 1 <= args.tries <= 64:
        raise ValueError("--tries must be in 1..64")
    for flag, on in (("--improve-below", args.improve_below is not None),
                     ("--measure-only", args.measure_only)):
        if on and not args.resume:
            raise ValueError(f"{flag} needs --resume (an atlas to improve)")
    args.given = [start_lib.from_result(path, args.objects) for path in args.start]
    out = Path(args.out)
    if (out / ATLAS_FILE).exists() and not args.resume:
        raise ValueError(f"{out} holds an atlas: pass --resume to continue it")
    return heights, cfg, out
