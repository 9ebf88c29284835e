"""A pose atlas: verified sitting poses for each object over a range of heights.

``python -m nao_mjx.atlas --objects box ball --heights 12:20 [--step 1] --out DIR`` runs, for
each object and height in order, what ``evolve`` runs after its height discovery
(``loop.run``), continued from its ``neighbours``' poses where there are any (the nearest
entries below and above within ``REACH_CM``, then the next pair, carried to its height: what
``evolve --init atlas`` starts from), and records each entry: the pose (NAOqi joint names),
what it holds in its MuJoCo C check (``verified_fitness`` and levels over the nominal and
held-out worlds), for an F = 1 entry the verdict of the independent check
(``nao_mjx.independent``: a harsher test written apart from the protocol; ``--tries`` go on
until an F = 1 entry is also seated there and holds in every single world of its world
shares, 49 at its height and 49 each with its pose carried 0.125 cm down and up: a start that
fails a world in 25 fails a run's check of 17 worlds about half the time), what its run's
check holds under the other contact models (``contact_models``: among entries of one level
the atlas keeps one that holds under them, where a try finds one), its margins, the
sustained servo load at rest (each servo's torque holding the pose after the final hold, over
its limit: what heats a real NAO's servos), the evaluations, seed, engine and versions. It
keeps the other tries of a height that pass every check as the entry's ``alternates``
(second poses step 0 offers after it). It
writes ``atlas.json``, ``atlas.csv``, ``atlas.png`` (the verified level against the height,
per object) and ``atlas_grid.png`` (a picture per entry) after every entry: a stopped atlas
resumes where it stopped (``--resume``).

``lookup(object, height_cm)`` answers from the atlas shipped in ``nao_mjx/data/atlas.json``:
the entry at that height, or, between entries, a pose found by a short search started from the
neighbours' poses and checked before it is returned: never an unchecked interpolation.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from nao_mjx import alternates, atlas_flags, contact_models, placement
from nao_mjx.atlas_entry import (better, checked_before, checks_words, entry_of, found_from,
                                 holds_every_level, improvable, independent_verdict,
                                 is_pose_of, limb_overlap_mm, limbs_overlap, settled,
                                 side_shares, start_pose, with_share)
from nao_mjx.atlas_files import (ATLAS_FILE, SHIPPED, load_atlas, picture_grid, plot_atlas,
                                 resumed_meta, write_atlas)
from nao_mjx.shares import below_floor, floor_words, share_of

# Heights closer than this are the same entry [cm].
SAME_HEIGHT_CM = 0.05
# The farthest an entry's pose is taken as a search's start (``evolve --init atlas``) [cm]:
# neighbouring heights' poses are a short search apart; farther ones are not known to help.
REACH_CM = 2.0
# How many entries a side step 0 may begin from between entries: the nearest below and above
# first; where both fail on a run's worlds the next pair is a few seconds' check more (a
# neighbouring pose that fails in some worlds often holds a little farther on).
RINGS = 2
# The same after an entry at the run's height that holds F = 1 (``starts_for``): where it
# fails a run's check, its nearest neighbours' poses carried to the height are checked
# before the search (``benchmarks/step0_odds.py``: NOTES, "Where a run starts").
FALLBACK_RINGS = 1


def nearest(entries: list[dict], obj: str, height_cm: float, max_cm: float = math.inf):
    """The entry of ``obj`` nearest in height (verified at its best level first), or None."""
    same = [e for e in entries if e["object"] == obj
            and abs(e["height_cm"] - height_cm) <= max_cm + 1e-9]
    if not same:
        return None
    return min(same, key=lambda e: (abs(e["height_cm"] - height_cm), -e["verified_levels"]))


def build_entry(obj: str, height_cm: float, config, *, seed: int, engine: str = "c",
                start=None, callbacks=None, shares: bool = True,
                other_models: bool = False) -> dict:
    """Discover the height, search (from ``start``: ``start.Start`` values, carried to the
    discovered height, checked first) and record the entry; with ``shares`` its world
    shares too (own and ``side_shares``: about a minute of MuJoCo C on 2 cores), with
    ``other_models`` what its run's check holds under the other contact models
    (``contact_models.annotate``: 5-30 s)."""
    from nao_mjx import c_placement, loop
    from nao_mjx import discover as discover_lib
    from nao_mjx import scene as scene_lib

    scene = scene_lib.build_scene(obj, height_cm, physics=config.physics, config=config.scene)
    t0 = time.perf_counter()
    found, _ = discover_lib.discover_c(scene, config.discovery)
    outcome = loop.run(scene, config, seed=seed, engine=engine,
                       seat_height_cm=found.height_cm, start=start, callbacks=callbacks)
    entry = entry_of(scene, config, outcome, seed, engine, time.perf_counter() - t0,
                     found.height_cm)
    # Unrounded: its checks ran at this seat, and a world at the edge of what the pose holds
    # can turn on 1e-6 cm (ball 17.25 cm's second check, thirty-ninth session), so what the
    # entry states must be re-run at the seat it was found at.
    entry["discovered_height_cm"] = float(found.height_cm)
    entry["limb_overlap_mm"] = c_placement.limb_overlap_mm(scene, start_pose(entry),
                                                          config.fitness, found.height_cm)
    # The start the search went on from (or that held), by the height it was found for.
    entry["started_from_cm"] = None if outcome.start is None else outcome.start.height_cm
    entry["started_from"] = None if outcome.start is None else outcome.start.source
    if shares:
        entry = with_share(entry, config)
        entry["side_shares"] = side_shares(entry, config)
    entry["independent_check"] = independent_verdict(entry)
    if other_models:
        entry = contact_models.annotate(entry, config)
    return entry


def as_start(entry: dict, second: bool = False):
    """An entry (``second``: one of its ``alternates``) as a ``start.Start``: its pose, named,
    at its seat height and placement."""
    from nao_mjx.start import Start

    ahead = placement.of(entry)
    return Start(start_pose(entry),
                 f"atlas: {entry['object']} {entry['height_cm']:g} cm"
                 + (", second pose" if second else "") + " (verified F "
                 f"{entry['verified_fitness']:.1f}"
                 + (f", {placement.words(entry['object'], ahead)}" if ahead else "") + ")",
                 float(entry.get("discovered_height_cm", entry["height_cm"])),
                 float(entry["height_cm"]), ahead)


def usable(entries: list[dict]) -> list[dict]:
    """The entries a run may begin from: holding at least level 1 everywhere and not seen to
    fall in the independent check (``benchmarks/recheck_atlas.py``)."""
    return [e for e in entries if e["verified_fitness"] > 0
            and not str(e.get("independent_check") or "").startswith("fell")]


def _sides(entries: list[dict], obj: str, height_cm: float,
           reach_cm: float) -> tuple[list[dict], list[dict]]:
    """(below, above): the entries of ``obj`` within ``reach_cm`` of ``height_cm`` and not at
    it, on each side, nearest first."""
    near = [e for e in entries if e["object"] == obj
            and SAME_HEIGHT_CM < abs(e["height_cm"] - height_cm) <= reach_cm + 1e-9]
    near.sort(key=lambda e: abs(e["height_cm"] - height_cm))
    return ([e for e in near if e["height_cm"] < height_cm],
            [e for e in near if e["height_cm"] > height_cm])


def neighbours(entries: list[dict], obj: str, height_cm: float, reach_cm: float = REACH_CM,
               rings: int = RINGS) -> list[dict]:
    """Of ``usable(entries)`` of ``obj`` within ``reach_cm`` of ``height_cm`` and not at it, the
    nearest below and the nearest above (ring 1, nearer first; at a tie the one that holds
    more worlds carried this way, else the lower: ``_facing_order``), then the next below and
    above (ring 2, the same order), ... up to ``rings``."""
    sides = _sides(usable(entries), obj, height_cm, reach_cm)
    found = []
    for ring in range(rings):
        found += _facing_order([side[ring] for side in sides if ring < len(side)], height_cm)
    return found


# Two starts whose distances differ by less than this are equally near [cm].
TIE_CM = 0.01


def _facing_order(pair: list[dict], height_cm: float) -> list[dict]:
    """One ring's entries (at most one below, one above) in the order step 0 checks them:
    the nearer first; equally near (``TIE_CM``), the one whose pose holds more worlds carried
    towards ``height_cm`` (its ``side_shares``, where both are measured), else the lower."""
    pair = sorted(pair, key=lambda e: (abs(e["height_cm"] - height_cm), e["height_cm"]))
    if len(pair) == 2 and abs(abs(pair[0]["height_cm"] - height_cm)
                              - abs(pair[1]["height_cm"] - height_cm)) < TIE_CM:
        facing = [share_of(e, "above" if e["height_cm"] < height_cm else "below")
                  for e in pair]
        if None not in facing and facing[1] > facing[0] + 1e-9:
            pair.reverse()
    return pair


def starts_for(obj: str, height_cm: float, path=SHIPPED, reach_cm: float = REACH_CM,
               rings: int = RINGS, ahead_m: float | None = None,
               fallback_rings: int | None = None, second_poses: bool = True) -> list:
    """The atlas entries to begin a run for ``obj`` at ``height_cm`` from, as ``start.Start``
    values in the order step 0 checks them: the entry at that height (where it holds F = 1,
    then with ``second_poses`` its ``alternates``: poses checked there that the atlas ranked
    below it), then its ``neighbours`` (within ``reach_cm``: the nearest below and above,
    then the next pair): ``rings`` of them where the entry there holds less than F = 1 or
    there is none (a neighbour's pose carried here may hold more on a run's worlds, for a
    few seconds' check), ``fallback_rings`` (default ``FALLBACK_RINGS``) where it holds
    F = 1 (a pose holding a share p of single worlds fails a run's check 1 - p ** 17 of the
    time). Only ``usable`` entries are offered, and of one placement (a run is set down at
    one): ``ahead_m``, or where None that of the first (``nao_mjx.placement``)."""
    entries = [e for e in load_atlas(path) if ahead_m is None
               or abs(placement.of(e) - ahead_m) < 1e-9]
    here = nearest(usable(entries), obj, height_cm, SAME_HEIGHT_CM)
    found, seconds = ([] if here is None else [here]), []
    if here is not None and holds_every_level(here):
        seconds = alternates.ranked(alternates.load(path), here) if second_poses else []
        rings = FALLBACK_RINGS if fallback_rings is None else fallback_rings
    found += seconds
    if rings > 0:
        found += neighbours(entries, obj, height_cm, reach_cm, rings)
    return [as_start(e, any(e is a for a in seconds)) for e in found
            if abs(placement.of(e) - placement.of(found[0])) < 1e-9]


class AtlasError(LookupError):
    """No entry of that object in the atlas to answer from."""


def lookup(obj: str, height_cm: float, *, path=SHIPPED, config=None, seed: int = 0,
           engine: str = "c") -> dict:
    """The atlas entry of ``obj`` at ``height_cm``; between entries, a new entry found by a
    search started from its ``neighbours``' poses (``config``: the cpu preset by default) and
    checked in MuJoCo C like every entry: what it holds is its ``verified_fitness``, never an
    interpolation of its neighbours'. Raises ``AtlasError`` when the atlas has no entry of
    ``obj``."""
    from nao_mjx import config as config_lib
    from nao_mjx import scene as scene_lib

    scene_lib.check_object(obj)
    height_cm = scene_lib.check_height_cm(height_cm)
    entries = load_atlas(path)
    here = nearest(entries, obj, height_cm, SAME_HEIGHT_CM)
    if here is not None:
        return here
    if nearest(entries, obj, height_cm) is None:
        raise AtlasError(f"the atlas {path} has no {obj} entry")
    starts = starts_for(obj, height_cm, path) or [as_start(nearest(entries, obj, height_cm))]
    config = config_lib.load_preset("cpu") if config is None else config
    config = placement.as_starts_were(config, starts)  # set down where its starts were
    # Its world shares are not measured: a minute more, and they only order an atlas.
    return build_entry(obj, height_cm, config, seed=seed, engine=engine, start=starts,
                       shares=False)


def _untried(starts: list, tried: list, obj: str, h: float, cfg) -> list:
    """``starts`` less those whose pose, carried to this height's seat, is the pose of one of
    ``tried`` (entries already checked here, None skipped): step 0 would check that pose
    again, and ``checked_before`` never keeps it (at ball 17.75 cm the neighbour the kept
    entry was carried from held step 0 first, every try)."""
    from nao_mjx import scene as scene_lib
    from nao_mjx import start as start_lib

    tried = [e for e in tried if e is not None]
    if not starts or not tried:
        return starts
    scene = scene_lib.build_scene(obj, h, physics=cfg.physics, config=cfg.scene)
    left = []
    for s in starts:
        carried = start_lib.carry(scene, [s], tried[0]["discovered_height_cm"])[0]
        if not any(is_pose_of(e, carried.genome, s.seat_offset_x_m or 0.0) for e in tried):
            left.append(s)
        else:
            print(f"atlas: {obj} {h:g} cm: not offered again: {s.source} is the pose checked "
                  "here before", file=sys.stderr, flush=True)
    return left


def _search_entry(args, cfg, obj: str, h: float, entries: list[dict], kept: dict | None):
    """Up to ``--tries`` searches for one entry (from its ``neighbours`` among ``entries`` first,
    as ``evolve --init atlas`` starts, then random poses and back: a start that holds little
    can trap the search where fresh poses would not): (the best of them and ``kept``, the entry
    there before or None; the others, the candidates for its ``alternates``)."""
    continued = None
    if not args.no_continuation:
        continued = [as_start(e) for e in neighbours(entries, obj, h)] or None
    given = [s for o, s in args.given if o == obj]
    tried = [kept]
    for t in range(args.tries):
        start = _untried(continued if t % 2 == 0 else [], tried, obj, h, cfg) or None
        first = _untried(given if t == 0 else [], tried, obj, h, cfg)
        words = [s.source for s in first] + (
            ["the " + " and ".join(f"{s.height_cm:g}" for s in start) + " cm poses"]
            if start else [])
        start = (first + (start or [])) or None
        print(f"atlas: {obj} {h:g} cm, search {t + 1}/{args.tries}"
              + (" from " + " and ".join(words) if words else "") + "...",
              file=sys.stderr, flush=True)
        e = build_entry(obj, h, cfg, seed=args.seed + t, engine=args.engine, start=start,
                        other_models=True)
        bettered = better(kept, e)
        keep = bettered and not checked_before(e, tried)
        fell = str(e.get("independent_check") or "").startswith("fell")
        verdict = ("kept" if keep else "not kept: its pose was checked here before"
                   if bettered else floor_words(e) if below_floor(e) else
                   f"not kept: two limbs {e['limb_overlap_mm']:.1f} mm inside each other"
                   if limbs_overlap(e) else
                   f"not kept: in the independent check it {e['independent_check']}"
                   if fell else "not kept: the one kept holds as much")
        print(f"atlas: {obj} {h:g} cm, search {t + 1}/{args.tries} found: {checks_words(e)}, "
              f"{e['seconds']:.0f} s{found_from(e)}; {verdict}", file=sys.stderr,
              flush=True)
        if keep:
            kept = e
        tried.append(e)
        if settled(kept):
            break
    print(f"atlas: {obj} {h:g} cm: the entry: verified F {kept['verified_fitness']:.1f}"
          + (f", independent check: {kept['independent_check']}"
             if kept.get("independent_check") else "")
          + f", servo load max {kept['servo_load_max']}, {kept['seconds']:.0f} s",
          file=sys.stderr, flush=True)
    if below_floor(kept):  # kept only for want of any other: say it is no pose to hand on
        print(f"atlas: {obj} {h:g} cm: warning: the entry holds its level in only "
              f"{kept['worlds_holding'][0]} of {kept['worlds_holding'][1]} single worlds; "
              "search again (--resume --improve-below 1) before handing it on",
              file=sys.stderr, flush=True)
    if limbs_overlap(kept):  # likewise: on a robot those limbs would press on each other
        print(f"atlas: {obj} {h:g} cm: warning: two limbs of the entry's pose lie "
              f"{kept['limb_overlap_mm']:.1f} mm inside each other; search again "
              "(--resume --improve-below 1) before handing it on", file=sys.stderr, flush=True)
    return kept, [t for t in tried if t is not None and t is not kept]


def _build(args, heights, cfg, out: Path, entries: list[dict], meta: dict,
           settings: dict) -> list[dict]:
    """Every object and height in order, the atlas's files written after each entry; an
    entry already there is kept unless ``--improve-below`` asks for a better one (its
    world shares, own and ``side_shares``, its other contact models and its
    ``limb_overlap_mm``, measured first where it has none, and kept in the atlas;
    ``--measure-only``: that alone). A new entry records ``settings`` (where this run's
    differ from ``meta``'s) as its ``search_settings``."""
    measure = args.improve_below is not None or args.measure_only
    for obj in args.objects:
        for h in heights:
            done = nearest(entries, obj, h, SAME_HEIGHT_CM)
            if done is not None and measure and not (
                    "worlds_holding" in done and "side_shares" in done
                    and contact_models.OTHER_MODELS in done and "limb_overlap_mm" in done):
                measured = with_share(done, cfg)
                measured.setdefault("limb_overlap_mm", limb_overlap_mm(measured, cfg))
                measured.setdefault("side_shares", side_shares(measured, cfg))
                if contact_models.OTHER_MODELS not in measured:
                    measured = contact_models.annotate(measured, cfg)
                entries = [measured if e is done else e for e in entries]
                done = measured
                write_atlas(out, entries, meta)
            if args.measure_only or done is not None and (
                    args.improve_below is None or not improvable(done, args.improve_below)):
                continue
            kept, others = _search_entry(args, cfg, obj, h, entries, done)
            if settings:  # this run's tries record where its settings differ
                def mark(e):
                    return e if e is done else {**e, "search_settings": settings}
                kept, others = mark(kept), [mark(e) for e in others]
            entries = [e for e in entries if e is not done] + [kept]
            # The other poses checked here that pass every check, as the entry's seconds.
            seconds = alternates.merged(meta.get(alternates.KEY, []), kept, others)
            if seconds or alternates.KEY in meta:
                meta = {**meta, alternates.KEY: seconds}
            write_atlas(out, entries, meta)
            plot_atlas(entries, out / "atlas.png")
    return entries


def main(argv=None) -> int:
    from nao_mjx import runtime

    runtime.default_gl_backend()
    args = atlas_flags.parser(__doc__).parse_args(argv)
    runtime.prepare_xla_env()
    from nao_mjx import config as config_lib
    from nao_mjx import rundir
    from nao_mjx import scene as scene_lib

    try:
        heights, cfg, out = atlas_flags.settings(args)
        folder = rundir.claim(out, resume=False, overwrite=False)  # marker and lock
    except (ValueError, config_lib.ConfigError, scene_lib.SceneError,
            rundir.RunDirError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    runtime.enable_compilation_cache()
    entries = load_atlas(out / ATLAS_FILE) if args.resume else []
    meta = {"tool": "nao_mjx.atlas", "preset": args.preset or "cpu", "seed": args.seed,
            # Stated over the centre: each entry records its placement (config_for applies it).
            "config": config_lib.to_dict(placement.with_placement(cfg, 0.0))}
    # Resumed: what its build ran; this run's entries record where theirs differ.
    meta, settings = resumed_meta(out / ATLAS_FILE, meta) if args.resume else (meta, {})
    try:
        entries = _build(args, heights, cfg, out, entries, meta, settings)
        if not args.no_grid:
            picture_grid(entries, out / "atlas_grid.png", cfg)
    except KeyboardInterrupt:
        print("interrupted: the entries so far are in the atlas; --resume continues",
              file=sys.stderr)
        return 130
    finally:
        folder.release()
    print(f"wrote {out / ATLAS_FILE} ({len(entries)} entries)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
