"""The pose atlas: entries ordered by what they hold, then servo load; the nearest entry;
servo load at rest; a tiny atlas built end to end and resumed; the shipped atlas re-checked."""

import json
from pathlib import Path

import numpy as np
import pytest

from nao_mjx import atlas, atlas_entry, atlas_files, atlas_notes, contact_models, shares
from nao_mjx import config as config_lib
from nao_mjx import genome as genome_lib
from nao_mjx import rundir

TINY = Path(__file__).resolve().parent / "data" / "tiny.toml"


def _entry(obj="box", h=15.0, levels=6, load=0.5, symmetric=True, share=None):
    e = {"object": obj, "height_cm": h, "verified_levels": levels,
         "verified_fitness": max(0.0, (levels - 1) / 5), "servo_load_max": load,
         "symmetric": symmetric}
    return e if share is None else {**e, "worlds_holding": share}


def test_more_levels_then_lower_servo_load_then_symmetry():
    assert atlas.better(None, _entry())
    assert atlas.better(_entry(levels=5, load=0.1), _entry(levels=6, load=0.9))
    assert not atlas.better(_entry(levels=6, load=0.9), _entry(levels=5, load=0.1))
    assert atlas.better(_entry(load=0.6), _entry(load=0.4))
    assert atlas.better(_entry(symmetric=False), _entry(symmetric=True))
    assert not atlas.better(_entry(), _entry())
    fell = {**_entry(load=0.1), "independent_check": "fell at level 0"}
    assert atlas.better(fell, _entry(load=0.9)) and not atlas.better(_entry(load=0.9), fell)


def test_the_larger_world_share_comes_before_servo_load_and_settles_an_entry():
    every, most = [49, 49], [47, 49]
    assert atlas.better(_entry(load=0.1, share=most), _entry(load=0.9, share=every))
    assert not atlas.better(_entry(load=0.9, share=every), _entry(load=0.1, share=most))
    # More levels still come first; an unmeasured share leaves the servo load to decide.
    assert atlas.better(_entry(levels=5, share=every), _entry(levels=6, share=[45, 49]))
    assert atlas.better(_entry(load=0.6), _entry(load=0.4, share=most))
    assert atlas.settled(_entry(share=every)) and not atlas.settled(_entry(share=most))
    # The share is pooled over the entry's height and its pose carried either way.
    edge = {**_entry(load=0.1, share=every), "side_shares": {"below": [40, 49], "above": every}}
    wide = {**_entry(load=0.9, share=every), "side_shares": {"below": every, "above": None}}
    assert shares.band_share(edge) == (49 + 40 + 49) / 147
    assert atlas.better(edge, wide) and not atlas.better(wide, edge)
    assert atlas.settled(wide) and not atlas.settled(edge)
    assert not atlas.settled(_entry(levels=5, share=every))
    # --improve-below searches again for an F = 1 entry short of every world, not for one
    # that holds them all, and for one below the level asked for.
    assert atlas_entry.improvable(_entry(share=most), 1.0)
    assert not atlas_entry.improvable(_entry(share=every), 1.0)
    assert atlas_entry.improvable(_entry(levels=5, share=every), 1.0)
    assert not atlas_entry.improvable(_entry(levels=5), 0.8)
    # An entry that holds no level has no share to measure (nothing is run).
    nothing = {**_entry(levels=0), "seed": 0, "discovered_height_cm": 15.0}
    assert atlas_entry.with_share(nothing, config_lib.Config())["worlds_holding"] is None


def test_a_level_held_in_fewer_than_nine_worlds_in_ten_ranks_behind_every_other_entry():
    """``shares.SHARE_FLOOR``: an entry whose world share at its level is below the floor
    (the thirty-sixth session's ball 18.625 cm pose: F = 1 in both checks, 41 of 49 single
    worlds) is not kept over any entry that is not below it, even one holding no level, and
    ``--improve-below`` searches again for it whatever level it states."""
    weak, nothing = _entry(levels=6, share=[41, 49]), _entry(levels=0)
    assert shares.below_floor(weak) and not shares.below_floor(nothing)
    assert atlas.better(weak, nothing) and not atlas.better(nothing, weak)
    assert not shares.below_floor(_entry(levels=6, share=[45, 49]))  # 0.918
    assert not shares.below_floor(_entry(levels=6))  # not measured: its level stands
    # Two entries below the floor: the usual order (more levels first).
    assert atlas.better(_entry(levels=5, share=[30, 49]), weak)
    assert atlas_entry.improvable(weak, 0.8) and not atlas.settled(weak)
    assert "41 of 49 single worlds" in shares.floor_words(weak)


def test_a_pose_with_limbs_inside_each_other_ranks_behind_and_none_is_shipped():
    """``atlas_entry.limb_overlap_mm``: the placement check lets a pose through with limbs up
    to 5 mm inside each other, and the simulation has no self-collision; such a pose (the
    forty-second session's ball 12 cm try: heels 4.9 mm inside each other) ranks behind any
    whose limbs are apart, and no shipped pose, entry or alternate, has any."""
    over = {**_entry(load=0.1, share=[49, 49]), "limb_overlap_mm": 4.874}
    apart = {**_entry(load=0.9, share=[45, 49]), "limb_overlap_mm": 0.0}
    assert atlas.better(over, apart) and not atlas.better(apart, over)
    assert atlas.better(over, _entry(levels=0))  # like a level below the floor
    assert atlas_entry.improvable(over, 0.8) and not atlas.settled(over)
    data = json.loads(atlas.SHIPPED.read_text())
    records = data["entries"] + data["alternates"]
    assert all(r["limb_overlap_mm"] == 0.0 for r in records)
    cfg = config_lib.load_preset("cpu")
    box = _shipped("box", 15.0)
    assert atlas_entry.limb_overlap_mm(box, cfg) == 0.0
    crossed = {k: dict(v) for k, v in box["pose"].items()}  # thighs rolled into each other
    crossed["LHipRoll"]["rad"], crossed["RHipRoll"]["rad"] = -0.3, 0.3
    assert atlas_entry.limb_overlap_mm({**box, "pose": crossed}, cfg) > 5.0


def test_no_shipped_entry_is_below_the_share_floor():
    entries = atlas.load_atlas(atlas.SHIPPED)
    assert all(not shares.below_floor(e) for e in entries)
    assert sum(e.get("worlds_holding") is not None for e in entries) > 40


def test_holding_under_the_other_contact_models_comes_before_the_world_share():
    """Among entries of one level the atlas keeps the one whose level holds under more of the
    other contact models (``contact_models.standing``), before the larger world share; one
    that fails under one is not settled, so ``--improve-below`` searches again for it."""
    key = contact_models.OTHER_MODELS
    both = {**_entry(load=0.9, share=[45, 49]), key: {"elliptic": 1.0, "noslip20": 1.0}}
    one = {**_entry(load=0.1, share=[49, 49]), key: {"elliptic": 0.6, "noslip20": 1.0}}
    less = {**_entry(load=0.1, share=[49, 49]), key: {"elliptic": 0.0, "noslip20": 0.8}}
    assert atlas.better(one, both) and not atlas.better(both, one)
    assert atlas.better(less, one) and not atlas.better(one, less)  # same count: the sum
    # More levels, and a fall in the independent check, still come first.
    assert atlas.better(both, {**_entry(levels=7, share=[45, 49]), key: {"elliptic": 0.0}})
    assert atlas.better({**both, "independent_check": "fell at level 2"}, one)
    # Where one of the two records no model, the world share decides as before.
    assert atlas.better(_entry(load=0.9, share=[45, 49]), one)
    assert not atlas.settled(one) and atlas_entry.improvable(one, 1.0)
    assert atlas.settled({**both, "worlds_holding": [49, 49]})


@pytest.mark.slow
def test_world_share_of_a_shipped_entry_that_held_every_fresh_world():
    """The box 15 cm entry held all 101 worlds of its third check: it holds every world of
    its share too, the nominal one first (49 = 1 + SHARE_WORLDS)."""
    from nao_mjx import scene as scene_lib

    e = _shipped("box", 15.0)
    data = json.loads(atlas.SHIPPED.read_text())
    cfg = config_lib.from_dict(config_lib.Config, data["config"])
    scene = scene_lib.build_scene("box", 15.0, physics=cfg.physics, config=cfg.scene)
    share = shares.world_share(scene, cfg, atlas.start_pose(e), cfg.fitness.num_levels,
                                    e["seed"],
                                    e["discovered_height_cm"])
    assert share == [1 + shares.SHARE_WORLDS] * 2


def test_a_pose_checked_again_at_its_height_is_not_kept_over_its_earlier_check(monkeypatch):
    """The ball 17.5 cm entry holds 0.8 in its checks; the same pose found there again (carried
    away and back), which fresh worlds may pass at F = 1, is the pose checked before: the atlas
    keeps the 0.8."""
    import argparse

    old = _shipped("ball", 17.5)
    assert old["verified_levels"] == 5
    nudged = {k: {"rad": v["rad"] + 1e-4} for k, v in old["pose"].items()}
    again = {**old, "pose": nudged, "verified_levels": 6, "verified_fitness": 1.0,
             "worlds_holding": [49, 49], "side_shares": {"below": [49, 49], "above": [49, 49]}}
    other = {**again, "pose": {k: {"rad": v["rad"] + 0.05} for k, v in old["pose"].items()}}
    elsewhere = {**again, "seat_offset_x_m": old.get("seat_offset_x_m", 0.0) + 0.01}
    assert atlas_entry.checked_before(again, [None, old])
    assert not atlas_entry.checked_before(other, [old])
    assert not atlas_entry.checked_before(elsewhere, [old])
    for found, kept in [(again, old), (other, other)]:
        monkeypatch.setattr(atlas, "build_entry", lambda *a, found=found, **k: found)
        args = argparse.Namespace(no_continuation=True, given=[], tries=1, seed=0, engine="c")
        kept_now, others = atlas._search_entry(args, None, "ball", 17.5, [], old)
        assert kept_now is kept and all(e is not kept for e in others)


def test_a_start_that_is_the_pose_checked_here_is_not_offered_again(capsys):
    """The box 15.5 cm entry is the 15 cm entry's pose carried up, held at step 0: a further
    try there offers the 15 cm pose no more (its step 0 would check the kept pose again), and
    still offers the 16 cm one."""
    here, low, high = (_shipped("box", h) for h in (15.5, 15.0, 16.0))
    assert here["evaluations"] == 0 and here["started_from_cm"] == 15.0
    cfg = config_lib.load_preset("cpu")
    starts = [atlas.as_start(low), atlas.as_start(high)]
    assert atlas._untried(starts, [None, here], "box", 15.5, cfg) == starts[1:]
    assert "not offered again: atlas: box 15 cm" in capsys.readouterr().err
    assert atlas._untried(starts, [None], "box", 15.5, cfg) == starts
    moved = {**here, "seat_offset_x_m": 0.01}  # the same pose set down elsewhere is another
    assert atlas._untried(starts, [moved], "box", 15.5, cfg) == starts


def test_nearest_entry_of_the_object():
    entries = [_entry("box", 12), _entry("box", 14), _entry("ball", 15)]
    assert atlas.nearest(entries, "box", 13.2)["height_cm"] == 14
    assert atlas.nearest(entries, "ball", 12)["height_cm"] == 15
    assert atlas.nearest(entries, "box", 13.0, max_cm=0.5) is None
    assert atlas.nearest([], "box", 15) is None


def test_servo_load_of_the_demo_pose_seated_at_rest(box_scene):
    from nao_mjx import verification

    demo = genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG)
    qpos, _ = verification.seated_state(box_scene, config_lib.Config(), demo)
    load = atlas_entry.servo_load(box_scene, demo, qpos)
    assert len(load) == 23 and all(0.0 <= x <= 1.0 for x in load.values())
    # Seated, the legs carry little: the hips hold the trunk upright, the knees the shins.
    assert load["LHipPitch"] > load["LWristYaw"]


@pytest.mark.slow
def test_a_tiny_atlas_is_built_resumed_and_drawn(tmp_path, capsys):
    out = tmp_path / "atlas"
    args = ["--objects", "box", "--heights", "14:15", "--config", str(TINY), "--out",
            str(out), "--no-grid"]
    assert atlas.main(args) == 0
    data = json.loads((out / atlas.ATLAS_FILE).read_text())
    entries = data["entries"]
    assert [(e["object"], e["height_cm"]) for e in entries] == [("box", 14.0), ("box", 15.0)]
    for e in entries:
        assert 0.0 <= e["verified_fitness"] <= 1.0 and e["holds"].startswith("holds")
        assert set(e["pose"]) >= set(genome_lib.GENE_NAMES) and e["symmetric"]
        # What its run's check holds under the other contact models, where it holds a level.
        other = e.get(contact_models.OTHER_MODELS)
        assert (sorted(other) == sorted(contact_models.MODELS) if e["verified_levels"] > 0
                else other is None)
    # Each at the seat its checks ran at, unrounded (the discovery again gives exactly it).
    from nao_mjx import discover
    from nao_mjx import scene as scene_lib

    cfg = config_lib.from_dict(config_lib.Config, data["config"])
    for e in entries:
        scene = scene_lib.build_scene("box", e["height_cm"], physics=cfg.physics,
                                      config=cfg.scene)
        assert e["discovered_height_cm"] == discover.discover_c(scene, cfg.discovery)[0].height_cm
    # Continued from a neighbour that holds something (as ``--init atlas`` starts a run).
    usable = entries[0]["verified_fitness"] > 0
    assert entries[0]["started_from_cm"] is None
    assert entries[1]["started_from_cm"] == (14.0 if usable else None)
    assert (out / "atlas.csv").read_text().startswith("object,height_cm,verified_fitness")
    assert (out / "atlas.png").read_bytes()[:4] == b"\x89PNG"
    assert atlas.main(args) == 2  # an atlas is there: --resume or another --out
    assert "pass --resume" in capsys.readouterr().err
    assert atlas.main(args + ["--resume"]) == 0  # nothing left to do: the same entries
    assert json.loads((out / atlas.ATLAS_FILE).read_text())["entries"] == entries
    # --measure-only (after recheck_atlas.py --reverify dropped what a new protocol voids): the
    # world shares and other contact models measured again, nothing searched (13 cm, where
    # there is no entry, gets none).
    bare = [{k: v for k, v in e.items() if k not in atlas_entry.SHARE_KEYS} for e in entries]
    atlas_files.write_atlas(out, bare, {k: v for k, v in data.items() if k != "entries"})
    assert atlas.main(["--objects", "box", "--heights", "13:15", "--config", str(TINY),
                       "--out", str(out), "--no-grid", "--resume", "--measure-only"]) == 0
    measured = json.loads((out / atlas.ATLAS_FILE).read_text())["entries"]
    assert [e["height_cm"] for e in measured] == [14.0, 15.0]
    for e, old in zip(measured, entries):
        assert e["pose"] == old["pose"] and "worlds_holding" in e and "side_shares" in e
        assert (contact_models.OTHER_MODELS in e) == (e["verified_levels"] > 0)
    assert atlas.main(["--objects", "box", "--heights", "14", "--out", str(out),
                       "--measure-only"]) == 2  # --measure-only needs --resume
    # A height between two entries starts from both (the shipped box 14 and 15 cm entries),
    # the nearer first (the lower at a tie), and the entry names the one its search went on
    # from.
    two = tmp_path / "two"
    two.mkdir()
    # Its build ran other settings (seed 3, a 7 s last hold): a resume keeps them as what the
    # atlas was built with, and its entry records its own where they differ.
    built = config_lib.to_dict(config_lib.load_toml(TINY, config_lib.load_preset("cpu")))
    tiny_hold = built["fitness"]["final_hold_s"]
    built["fitness"]["final_hold_s"] = tiny_hold + 7.0
    meta = {"tool": "nao_mjx.atlas", "preset": "cpu", "seed": 3, "config": built}
    atlas_files.write_atlas(two, [_shipped("box", 14.0), _shipped("box", 15.0)], meta)
    (two / rundir.MARKER).write_text("{}\n")
    # An earlier run's result (--start) is checked first, carried from its seat height.
    low = _shipped("box", 14.0)
    result = tmp_path / "result.json"
    result.write_text(json.dumps({"object": "box", "true_height_cm": 14.0, "best_pose": low["pose"],
                                  "discovered_height_cm": low["discovered_height_cm"]}))
    capsys.readouterr()
    assert atlas.main(["--objects", "box", "--heights", "14.5:14.5", "--config", str(TINY),
                       "--out", str(two), "--no-grid", "--resume", "--start", str(result)]) == 0
    err = capsys.readouterr().err
    assert f"search 1/1 from {result} (14 cm) and the 14 and 15 cm poses" in err
    assert "search 1/1 found: verified F" in err and "; kept" in err
    data = json.loads((two / atlas.ATLAS_FILE).read_text())
    entries = data["entries"]
    assert {k: v for k, v in data.items() if k != "entries"} == meta
    assert [e["height_cm"] for e in entries] == [14.0, 14.5, 15.0]
    assert entries[1]["search_settings"] == {"seed": 0, "fitness.final_hold_s": tiny_hold}
    assert entries[1]["started_from_cm"] in (14.0, 15.0)
    assert entries[1]["started_from"].startswith((str(result), "atlas: box 1"))
    # The try's line says which start the pose came from.
    assert (f"the starting pose {entries[1]['started_from']} itself" in err
            if entries[1]["evaluations"] == 0
            else f"searched on from {entries[1]['started_from']}" in err)


def test_bad_atlas_arguments_are_one_line(tmp_path, capsys):
    ball = tmp_path / "ball.json"
    ball.write_text(json.dumps({"object": "ball", "best_pose": _shipped("ball", 15.0)["pose"]}))
    for args, message in ((["--heights", "20:12"], "HIGH >= LOW"),
                          (["--objects", "box", "--start", str(ball)], "not for box"),
                          (["--start", str(tmp_path / "none.json")], "cannot read"),
                          (["--heights", "9:12"], "outside the accepted range"),
                          (["--objects", "chair"], "unknown object"),
                          (["--tries", "0"], "--tries"),
                          (["--improve-below", "1"], "needs --resume"),
                          (["--config", str(ball.with_suffix(".toml"))], "not found"),
                          (["--config", ""], "an empty path names no file")):
        assert atlas.main(args + ["--out", str(tmp_path / "a")]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1
    assert not (tmp_path / "a").exists()


def _shipped(obj, height_cm):
    entry = atlas.nearest(atlas.load_atlas(), obj, height_cm, atlas.SAME_HEIGHT_CM)
    assert entry is not None, f"the shipped atlas has no {obj} {height_cm} cm entry"
    return entry


def test_the_shipped_atlas_covers_box_and_ball_over_12_to_20_cm():
    """Every centimetre 12-20 for both objects, every half centimetre between where a
    neighbour holds something to start from (box 12.5-19.5, ball 12.5-17.5), the ball's
    quarter centimetres where it holds (12.25-17.25), 16.625 and 17.375 (where the neighbours
    carried held less: 2026-12-25, 2026-12-24) and its eighths 17.625-18.75."""
    data = json.loads(atlas.SHIPPED.read_text())
    entries = data["entries"]
    whole = [(obj, float(h)) for obj in ("box", "ball") for h in range(12, 21)]
    half = ([("box", h + 0.5) for h in range(12, 20)]
            + [("ball", h + 0.5) for h in range(12, 18)])
    quarter = [("ball", h + q) for h in range(12, 18) for q in (0.25, 0.75) if h + q < 17.5]
    eighth = [("ball", h) for h in (16.625, 17.375, 17.625, 17.75, 17.875, 18.125, 18.25,
                                      18.375, 18.5, 18.625, 18.75)]  # 17.625 up: 3 cm ahead
    assert sorted((e["object"], e["height_cm"]) for e in entries) == sorted(
        whole + half + quarter + eighth)
    for e in entries:
        assert e["holds"].startswith("holds") and 0.0 <= e["verified_fitness"] <= 1.0
        assert abs(e["verified_fitness"] - max(0.0, (e["verified_levels"] - 1) / 5)) < 1e-6
        assert set(e["servo_load"]) >= {"LHipPitch", "RKneePitch"}
        genome = atlas.start_pose(e)
        assert genome.shape == (22,) and np.all(np.isfinite(genome))
        assert e["naoqi"] == atlas_files.naoqi_of(e) and len(e["naoqi"]["names"]) == 23


@pytest.mark.parametrize("obj,height_cm", [
    ("box", 15.0), ("ball", 15.0), ("box", 12.5),
    pytest.param("ball", 16.25, marks=pytest.mark.slow),  # a quarter centimetre
    pytest.param("ball", 17.75, marks=pytest.mark.slow),  # set down 3 cm ahead of the top
    pytest.param("ball", 18.0, marks=pytest.mark.slow)])  # searched again under the offsets
def test_a_shipped_entry_holds_what_it_states_in_mujoco_c(obj, height_cm):
    """The entry's two checks, re-run in MuJoCo C with the atlas's settings and the entry's
    placement (its run's check: the worlds of its seed and check number; its second check):
    the level it states."""
    from nao_mjx import verification
    from nao_mjx import scene as scene_lib

    data = json.loads(atlas.SHIPPED.read_text())
    e = _shipped(obj, height_cm)
    cfg = atlas_entry.config_for(e, config_lib.from_dict(config_lib.Config, data["config"]))
    scene = scene_lib.build_scene(obj, height_cm, physics=cfg.physics, config=cfg.scene)
    v = verification.verify(scene, cfg, atlas.start_pose(e), e["search_fitness"],
                            verification.verification_key(e["seed"], e["check"]),
                            seat_height_cm=e["discovered_height_cm"])
    second = atlas_entry.second_check(scene, cfg, atlas.start_pose(e), e["search_fitness"],
                                e["seed"], e["discovered_height_cm"])
    held = min(v["verified_levels"], second["verified_levels"])
    assert held == e["verified_levels"]
    assert abs(min(v["verified_fitness"], second["verified_fitness"])
               - e["verified_fitness"]) < 1e-6


def test_starts_for_offers_the_entry_there_then_the_neighbours_either_side(tmp_path):
    """At an entry's height that entry, then its nearest neighbours (``FALLBACK_RINGS``
    rings where it holds F = 1, ``RINGS`` where it holds less); between entries the nearest
    below and above (nearer first, the lower at a tie), then the next pair, as ``loop.Start``
    values at their discovered heights; nothing beyond reach, and never an entry seen to
    fall. (Over the shipped entries at whole centimetres, so the heights asked are between
    entries whatever else the atlas holds.)"""
    whole = tmp_path / "atlas.json"
    # Without their side shares: the order at a tie is then the lower first.
    whole.write_text(json.dumps({"entries": [
        {k: v for k, v in e.items() if k != "side_shares"} for e in atlas.load_atlas()
        if float(e["height_cm"]).is_integer()]}))
    here = atlas.starts_for("box", 15.0, whole)
    assert atlas.FALLBACK_RINGS == 1
    assert [s.height_cm for s in here] == [15.0, 14.0, 16.0]
    assert [s.height_cm for s in atlas.starts_for("box", 15.0, whole, fallback_rings=0)] == [15]
    assert here[0].seat_height_cm == _shipped("box", 15.0)["discovered_height_cm"]
    assert here[0].source.startswith("atlas: box 15 cm (verified F ")
    assert np.array_equal(here[0].genome, atlas.start_pose(_shipped("box", 15.0)))
    assert [s.height_cm for s in atlas.starts_for("ball", 15.4, whole)] == [15, 16, 14, 17]
    assert [s.height_cm for s in atlas.starts_for("ball", 15.6, whole)] == [16, 15, 17, 14]
    assert [s.height_cm for s in atlas.starts_for("box", 13.5, whole)] == [13, 14, 12, 15]
    assert [s.height_cm for s in atlas.starts_for("box", 13.5, whole, rings=1)] == [13, 14]
    # Ball 19 and 20 cm hold nothing: the ball 19 cm run starts from 18 cm's alone (17 cm's
    # pose was found over the ball's top, 18 cm's 3 cm ahead of it: one placement a run).
    assert [s.height_cm for s in atlas.starts_for("ball", 19.0, whole)] == [18.0]
    assert atlas.starts_for("ball", 20.0 + atlas.REACH_CM + 0.5, whole) == []
    # An entry that holds less than F = 1 there (a frontier entry) first, then its neighbours.
    entries = json.loads(whole.read_text())["entries"]
    for e in entries:
        if (e["object"], e["height_cm"]) == ("box", 15.0):
            e["verified_fitness"] = 0.8
    frontier = tmp_path / "frontier.json"
    frontier.write_text(json.dumps({"entries": entries}))
    assert [s.height_cm for s in atlas.starts_for("box", 15.0, frontier)] == [15, 14, 16, 13, 17]
    for e in atlas.load_atlas():  # never one seen to fall outside the project's protocol
        if str(e.get("independent_check") or "").startswith("fell"):
            offered = atlas.starts_for(e["object"], e["height_cm"])
            assert all(s.height_cm != e["height_cm"] for s in offered)
    assert atlas.lookup("box", 15.0) == _shipped("box", 15.0)  # an entry: no search


def test_equally_near_starts_go_by_the_worlds_they_hold_carried_that_way():
    """At a tie in distance the start whose pose, carried towards the height, holds more of
    its side share's worlds is checked first; nearer still comes first, and without both
    shares the lower goes first."""
    def at(h, below=None, above=None):
        return {**_entry("ball", h), "independent_check": "seated at rest",
                "side_shares": {"below": below, "above": above}}

    weak_up, strong_down = at(13.25, above=[40, 49]), at(13.5, below=[49, 49])
    order = atlas.neighbours([weak_up, strong_down], "ball", 13.375)
    assert [e["height_cm"] for e in order] == [13.5, 13.25]
    order = atlas.neighbours([at(13.25, above=[49, 49]), strong_down], "ball", 13.375)
    assert [e["height_cm"] for e in order] == [13.25, 13.5]  # the same: the lower
    order = atlas.neighbours([weak_up, strong_down], "ball", 13.3)
    assert [e["height_cm"] for e in order] == [13.25, 13.5]  # nearer first
    order = atlas.neighbours([weak_up, at(13.5)], "ball", 13.375)
    assert [e["height_cm"] for e in order] == [13.25, 13.5]  # one unmeasured: the lower
    # The next ring is ordered the same way.
    order = atlas.neighbours([weak_up, strong_down, at(13.0, above=[1, 49]),
                              at(13.75, below=[2, 49])], "ball", 13.375)
    assert [e["height_cm"] for e in order] == [13.5, 13.25, 13.75, 13.0]


@pytest.mark.slow
def test_side_shares_carry_the_pose_an_eighth_of_a_centimetre_each_way():
    """The ball 12 cm entry has no side below the accepted heights; above, its pose carried
    to 12.125 cm is checked on 49 worlds, and what the shipped entry records comes out again
    (MuJoCo C is deterministic: the discovery, the carry and the worlds are the same)."""
    data = json.loads(atlas.SHIPPED.read_text())
    cfg = config_lib.from_dict(config_lib.Config, data["config"])
    entry = _shipped("ball", 12.0)
    sides = atlas_entry.side_shares(entry, cfg)
    assert sides["below"] is None
    assert sides["above"][1] == 1 + shares.SHARE_WORLDS
    assert sides == entry["side_shares"]


def test_every_f1_entry_is_seated_in_the_independent_check():
    """The shipped F = 1 entries state "seated at rest" in the protocol-free check, and two of
    them (the box entry that fell at landing before the atlas required it, and the highest
    ball F = 1) are re-checked now rather than read."""
    f1 = [e for e in atlas.load_atlas() if e["verified_fitness"] >= 1.0 - 1e-6]
    assert len(f1) >= 14
    assert all(e["independent_check"] == "seated at rest" for e in f1)
    # Each states its world share: in how many of 49 single worlds it holds F = 1.
    assert all(e["worlds_holding"][1] == 1 + shares.SHARE_WORLDS
               and 0 < e["worlds_holding"][0] <= e["worlds_holding"][1] for e in f1)
    # Each entry that holds a level records what it holds under the other contact models.
    assert all(sorted(e[contact_models.OTHER_MODELS]) == sorted(contact_models.MODELS)
               for e in atlas.load_atlas() if e["verified_levels"] > 0)
    for obj, height_cm in (("box", 18.0), ("ball", 16.0)):
        assert atlas.independent_verdict(_shipped(obj, height_cm)) == "seated at rest"
    below = {**_shipped("ball", 19.0)}
    assert below["verified_fitness"] < 1.0 and atlas.independent_verdict(below) is None


def test_the_picture_grid_puts_each_object_in_rows_of_its_own_in_height_order():
    entries = [_entry("box", h) for h in (12.0, 13.0, 12.5)] + [_entry("ball", h)
                                                               for h in (12.25, 12.0)]
    places = atlas_files._grid_places(entries, columns=2)
    assert places == {4: (0, 0), 3: (0, 1),  # ball 12, 12.25
                      0: (1, 0), 2: (1, 1), 1: (2, 0)}  # box 12, 12.5; 13 on a row of its own


def test_contact_note_says_where_another_contact_model_holds_less(tmp_path):
    """The CLI's note when the atlas's entry at a height holds less under another contact
    model than it states (``contact_models.annotate``, the 17 cm entry of 2026-12-24's
    second pass); nothing where it holds as much, where the entry records no other model, or
    off the entries."""
    import json

    assert atlas_notes.contact_note("ball", 17.0) == (
        "the atlas's ball 17 cm pose holds F 1.0 in these checks but F 0.8 on MuJoCo's "
        "elliptic friction cone and F 0.6 with noslip (README, \"Other contact models\"): "
        "on a real ball it may hold less")
    for obj, height_cm in (("ball", 15.0), ("box", 15.0), ("ball", 19.0), ("ball", 17.1)):
        assert atlas_notes.contact_note(obj, height_cm) is None
    data = json.loads(atlas.SHIPPED.read_text())
    for e in data["entries"]:
        e.pop(contact_models.OTHER_MODELS, None)
    bare = tmp_path / "atlas.json"
    bare.write_text(json.dumps(data))
    assert atlas_notes.contact_note("ball", 17.0, path=bare) is None


def test_outlook_says_where_the_atlas_found_nothing_that_holds():
    """The CLI's note when a run begins from the atlas where its own searches held less than
    the target: the entry there, or both neighbours when each holds less; nothing elsewhere."""
    assert atlas_notes.outlook("ball", 19.0) == (
        "the atlas's ball entry at 19 cm holds F 0.0: the atlas has no pose that holds "
        "F = 1 there, so this run may end without one")
    assert "entries at 19 and 20 cm hold F 0.0 and 0.0" in atlas_notes.outlook("ball", 19.5)
    assert "entry at 17.5 cm holds F 0.8" in atlas_notes.outlook("ball", 17.5)
    assert "entries at 18.75 and 19 cm hold F 0.0 and 0.0" in atlas_notes.outlook(
        "ball", 18.875)
    # Where the entry or a neighbour holds F = 1 (ball 17.4375 cm: 17.375 cm does, 17.5 cm 0.8)
    for obj, height_cm in (("ball", 17.4375), ("ball", 17.7), ("ball", 17.625), ("ball", 15.0),
                           ("box", 18.0), ("box", 12.1)):
        assert atlas_notes.outlook(obj, height_cm) is None


def test_an_entry_checked_again_under_other_settings_drops_its_world_shares():
    """``reverify`` (``benchmarks/recheck_atlas.py --reverify``): the checks run again under
    the new settings, and the world shares, measured under the old ones, are dropped rather
    than kept beside a verdict they were not measured for."""
    entry = _shipped("box", 12.0)
    assert all(entry.get(k) for k in atlas_entry.SHARE_KEYS)
    tiny = config_lib.load_toml(TINY, config_lib.Config())
    new = atlas_entry.reverify(entry, tiny)
    assert not any(k in new for k in atlas_entry.SHARE_KEYS)
    assert 0.0 <= new["verified_fitness"] <= 1.0 and new["pose"] == entry["pose"]
    # The run's check and the second one, each over the new settings' held-out worlds.
    assert new["held_out_worlds"] == 2 * tiny.verify.num_worlds != entry["held_out_worlds"]


def test_a_run_is_offered_the_starts_of_one_placement(tmp_path):
    """An entry records where its hips were set down; the starts step 0 offers are all of one
    placement (the first's, or the one asked for), each carrying it."""
    from nao_mjx import placement

    entries = [e for e in atlas.load_atlas() if float(e["height_cm"]).is_integer()]
    ahead = [{**e, placement.KEY: 0.03} if (e["object"], e["height_cm"]) == ("ball", 16.0)
             else {k: v for k, v in e.items() if k != "side_shares"} for e in entries]
    path = tmp_path / "atlas.json"
    path.write_text(json.dumps({"entries": ahead}))
    (first,) = atlas.starts_for("ball", 15.6, path)  # 16 cm's alone: 15, 17, 14 are over it
    assert first.height_cm == 16.0 and first.seat_offset_x_m == 0.03
    assert "hips 3.0 cm ahead of the ball's top" in first.source
    over = atlas.starts_for("ball", 15.6, path, ahead_m=0.0)
    assert [s.height_cm for s in over] == [15.0, 17.0, 14.0]
    assert {s.seat_offset_x_m for s in over} == {0.0}
    assert atlas_entry.config_for(ahead[0], config_lib.load_preset("cpu")).fitness == (
        config_lib.load_preset("cpu").fitness)
