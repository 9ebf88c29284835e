"""The pose atlas: entries ordered by what they hold, then servo load; the nearest entry;
servo load at rest; a tiny atlas built end to end and resumed; the shipped atlas re-checked."""

import json
from pathlib import Path

import numpy as np
import pytest

from nao_mjx import atlas, atlas_entry, atlas_files
from nao_mjx import config as config_lib
from nao_mjx import genome as genome_lib
from nao_mjx import rundir

TINY = Path(__file__).resolve().parent / "data" / "tiny.toml"


def _entry(obj="box", h=15.0, levels=6, load=0.5, symmetric=True):
    return {"object": obj, "height_cm": h, "verified_levels": levels,
            "verified_fitness": max(0.0, (levels - 1) / 5), "servo_load_max": load,
            "symmetric": symmetric}


def test_more_levels_then_lower_servo_load_then_symmetry():
    assert atlas.better(None, _entry())
    assert atlas.better(_entry(levels=5, load=0.1), _entry(levels=6, load=0.9))
    assert not atlas.better(_entry(levels=6, load=0.9), _entry(levels=5, load=0.1))
    assert atlas.better(_entry(load=0.6), _entry(load=0.4))
    assert atlas.better(_entry(symmetric=False), _entry(symmetric=True))
    assert not atlas.better(_entry(), _entry())
    fell = {**_entry(load=0.1), "independent_check": "fell at level 0"}
    assert atlas.better(fell, _entry(load=0.9)) and not atlas.better(_entry(load=0.9), fell)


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
    # A height between two entries starts from both (the shipped box 14 and 15 cm entries),
    # the nearer first (the lower at a tie), and the entry names the one its search went on
    # from.
    two = tmp_path / "two"
    two.mkdir()
    atlas_files.write_atlas(two, [_shipped("box", 14.0), _shipped("box", 15.0)],
                            {"tool": "nao_mjx.atlas"})
    (two / rundir.MARKER).write_text("{}\n")
    capsys.readouterr()
    assert atlas.main(["--objects", "box", "--heights", "14.5:14.5", "--config", str(TINY),
                       "--out", str(two), "--no-grid", "--resume"]) == 0
    assert "search 1/1 from the 14 and 15 cm poses" in capsys.readouterr().err
    entries = json.loads((two / atlas.ATLAS_FILE).read_text())["entries"]
    assert [e["height_cm"] for e in entries] == [14.0, 14.5, 15.0]
    assert entries[1]["started_from_cm"] in (14.0, 15.0)


def test_bad_atlas_arguments_are_one_line(tmp_path, capsys):
    for args, message in ((["--heights", "20:12"], "HIGH >= LOW"),
                          (["--heights", "9:12"], "outside the accepted range"),
                          (["--objects", "chair"], "unknown object"),
                          (["--tries", "0"], "--tries"),
                          (["--improve-below", "1"], "needs --resume")):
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
    neighbour holds something to start from (box 12.5-19.5, ball 12.5-17.5), and the
    ball's quarter centimetres where it holds (12.25-17.25)."""
    data = json.loads(atlas.SHIPPED.read_text())
    entries = data["entries"]
    whole = [(obj, float(h)) for obj in ("box", "ball") for h in range(12, 21)]
    half = ([("box", h + 0.5) for h in range(12, 20)]
            + [("ball", h + 0.5) for h in range(12, 18)])
    quarter = [("ball", h + q) for h in range(12, 18) for q in (0.25, 0.75) if h + q < 17.5]
    assert sorted((e["object"], e["height_cm"]) for e in entries) == sorted(
        whole + half + quarter)
    for e in entries:
        assert e["holds"].startswith("holds") and 0.0 <= e["verified_fitness"] <= 1.0
        assert abs(e["verified_fitness"] - max(0.0, (e["verified_levels"] - 1) / 5)) < 1e-6
        assert set(e["servo_load"]) >= {"LHipPitch", "RKneePitch"}
        genome = atlas.start_pose(e)
        assert genome.shape == (22,) and np.all(np.isfinite(genome))
        assert e["naoqi"] == atlas_files.naoqi_of(e) and len(e["naoqi"]["names"]) == 23


@pytest.mark.parametrize("obj,height_cm", [
    ("box", 15.0), ("ball", 15.0), ("box", 12.5),
    pytest.param("ball", 16.25, marks=pytest.mark.slow)])  # a quarter centimetre
def test_a_shipped_entry_holds_what_it_states_in_mujoco_c(obj, height_cm):
    """The entry's two checks, re-run in MuJoCo C with the atlas's settings (its run's check:
    the worlds of its seed and check number; its second check): the level it states."""
    from nao_mjx import verification
    from nao_mjx import scene as scene_lib

    data = json.loads(atlas.SHIPPED.read_text())
    cfg = config_lib.from_dict(config_lib.Config, data["config"])
    e = _shipped(obj, height_cm)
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


def test_starts_for_offers_the_entry_there_or_the_neighbours_either_side(tmp_path):
    """At an entry's height only that entry; between entries the nearest below and above
    (nearer first, the lower at a tie), then the next pair, as ``loop.Start`` values at their
    discovered heights; nothing beyond reach, and never an entry seen to fall. (Over the
    shipped entries at whole centimetres, so the heights asked are between entries whatever
    else the atlas holds.)"""
    whole = tmp_path / "atlas.json"
    whole.write_text(json.dumps({"entries": [e for e in atlas.load_atlas()
                                             if float(e["height_cm"]).is_integer()]}))
    here = atlas.starts_for("box", 15.0, whole)
    assert [s.height_cm for s in here] == [15.0]
    assert here[0].seat_height_cm == _shipped("box", 15.0)["discovered_height_cm"]
    assert here[0].source.startswith("atlas: box 15 cm (verified F ")
    assert np.array_equal(here[0].genome, atlas.start_pose(_shipped("box", 15.0)))
    assert [s.height_cm for s in atlas.starts_for("ball", 15.4, whole)] == [15, 16, 14, 17]
    assert [s.height_cm for s in atlas.starts_for("ball", 15.6, whole)] == [16, 15, 17, 14]
    assert [s.height_cm for s in atlas.starts_for("box", 13.5, whole)] == [13, 14, 12, 15]
    assert [s.height_cm for s in atlas.starts_for("box", 13.5, whole, rings=1)] == [13, 14]
    # Ball 18-20 hold nothing: the ball 19 cm run has no start within reach but 17 cm's.
    assert [s.height_cm for s in atlas.starts_for("ball", 19.0, whole)] == [17.0]
    assert atlas.starts_for("ball", 20.0 + atlas.REACH_CM + 0.5, whole) == []
    for e in atlas.load_atlas():  # never one seen to fall outside the project's protocol
        if str(e.get("independent_check") or "").startswith("fell"):
            offered = atlas.starts_for(e["object"], e["height_cm"])
            assert all(s.height_cm != e["height_cm"] for s in offered)
    assert atlas.lookup("box", 15.0) == _shipped("box", 15.0)  # an entry: no search


def test_every_f1_entry_is_seated_in_the_independent_check():
    """The shipped F = 1 entries state "seated at rest" in the protocol-free check, and two of
    them (the box entry that fell at landing before the atlas required it, and the highest
    ball F = 1) are re-checked now rather than read."""
    f1 = [e for e in atlas.load_atlas() if e["verified_fitness"] >= 1.0 - 1e-6]
    assert len(f1) >= 14
    assert all(e["independent_check"] == "seated at rest" for e in f1)
    assert all(atlas.settled(e) for e in f1)
    for obj, height_cm in (("box", 18.0), ("ball", 16.0)):
        assert atlas.independent_verdict(_shipped(obj, height_cm)) == "seated at rest"
    below = {**_shipped("ball", 18.0)}
    assert below["verified_fitness"] < 1.0 and atlas.independent_verdict(below) is None


def test_the_picture_grid_puts_each_object_in_rows_of_its_own_in_height_order():
    entries = [_entry("box", h) for h in (12.0, 13.0, 12.5)] + [_entry("ball", h)
                                                               for h in (12.25, 12.0)]
    places = atlas_files._grid_places(entries, columns=2)
    assert places == {4: (0, 0), 3: (0, 1),  # ball 12, 12.25
                      0: (1, 0), 2: (1, 1), 1: (2, 0)}  # box 12, 12.5; 13 on a row of its own


def test_outlook_says_where_the_atlas_found_nothing_that_holds():
    """The CLI's note when a run begins from the atlas where its own searches held less than
    the target: the entry there, or both neighbours when each holds less; nothing elsewhere."""
    assert atlas.outlook("ball", 18.0) == (
        "the atlas's ball entry at 18 cm holds F 0.0: its searches found no pose that holds "
        "F = 1 there, so this run may end without one")
    assert "entries at 17.5 and 18 cm hold F 0.0 and 0.0" in atlas.outlook("ball", 17.7)
    for obj, height_cm in (("ball", 17.3), ("ball", 15.0), ("box", 18.0), ("box", 12.1)):
        assert atlas.outlook(obj, height_cm) is None
