"""verification.py: the MuJoCo C check of a pose on the nominal and held-out worlds."""

import dataclasses

import numpy as np

from nao_mjx import genome as genome_lib
from nao_mjx import summary, verification
from nao_mjx.config import Config

from conftest import genes

DEMO = genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG)
# The demo pose with the right arm down and the elbow bent in: the hand 3.4 cm inside the
# pelvis capsule (as in test_mujoco_c.py).
HAND_IN_PELVIS = genes(DEMO, RShoulderPitch=60, RShoulderRoll=-5, RElbowYaw=-45,
                       RElbowRoll=88)


def test_verification_on_held_out_worlds(box_scene):
    cfg = dataclasses.replace(Config(), verify=dataclasses.replace(
        Config().verify, num_worlds=3, final_hold_s=3.0))
    key = verification.verification_key(0)
    assert not np.array_equal(np.asarray(key), np.asarray(verification.verification_key(1)))
    v = verification.verify(box_scene, cfg, DEMO, 0.2, key)
    assert v["held_out_worlds"] == 3 and len(v["held_out_fitness"]) == 3
    assert v["nominal"]["levels_passed"] >= 2 and v["verified"]
    assert v["held_out_survived"] == 3 and v["picture_qpos"] is not None
    assert len(v["picture_qpos"]) == box_scene.mj_model.nq
    again = verification.verify(box_scene, cfg, DEMO, 0.2, key)
    assert again["held_out_fitness"] == v["held_out_fitness"]  # same key, same worlds
    claim = verification.verify(box_scene, cfg, HAND_IN_PELVIS, 1.0, key)
    assert not claim["verified"] and claim["nominal"]["first_failure"] == "self-penetration"


def test_a_check_stopped_at_its_first_failure_reaches_the_same_verdict():
    """The ball 18.5 cm entry fails level 5 (the 25 N push) in one world of its second
    check: stopped at the first failure, the check states the same verified F, the same rank
    among checked poses and the same words for what holds, and marks the worlds it left
    unfinished (none of them reported as failing). (Until 2026-12-24 the 17 cm entry carried
    down to 16.83 cm; today's 17 cm entry holds every level there.)"""
    from nao_mjx import atlas, atlas_entry, record
    from nao_mjx import scene as scene_lib

    e = atlas.nearest(atlas.load_atlas(), "ball", 18.5, atlas.SAME_HEIGHT_CM)
    seat = e["discovered_height_cm"]
    cfg = atlas_entry.config_for(e, dataclasses.replace(
        Config(), verify=dataclasses.replace(Config().verify, final_hold_s=3.0)))
    scene = scene_lib.build_scene("ball", 18.5, physics=cfg.physics, config=cfg.scene)
    genome = atlas.start_pose(e)
    key = verification.verification_key(e["seed"], atlas_entry.SECOND_CHECK)
    full, stopped = (verification.verify(scene, cfg, genome, 1.0, key, seat_height_cm=seat,
                                         stop_at_first_failure=stop) for stop in (False, True))
    for name in ("verified", "verified_fitness", "verified_levels", "pushed_levels",
                 "still_reruns"):
        assert full[name] == stopped[name], name
    n = full["verified_levels"]
    assert 0 < n < 6 and not full["stopped_early"] and all(full["world_finished"])
    assert stopped["stopped_early"] and 0 < sum(stopped["world_finished"]) < 17
    assert record.rank({"verification": full}, 6, cfg.ga) == record.rank(
        {"verification": stopped}, 6, cfg.ga)
    levels = [stopped["nominal"]["levels_passed"]] + stopped["held_out_levels_passed"]
    reasons = [stopped["nominal"]["first_failure"]] + stopped["held_out_first_failure"]
    for done, lv, why in zip(stopped["world_finished"], levels, reasons):
        assert lv == n and (why != "none") == done  # the unfinished: no failure, level n
    words = summary.holds_line(stopped, "ball", cfg.fitness)
    assert words.startswith(summary.holds_line(full, "ball", cfg.fitness).split(";")[0])
    assert words.endswith("the check stopped at the first failure"), words


class _FakeEngine:
    """Every world sits still to the end exactly when at most ``holds`` levels drive."""

    def __init__(self, holds: int):
        self.holds, self.calls = holds, 0

    def evaluate(self, genomes, worlds, params, schedule, required, stop_at_first_failure=False):
        self.calls += 1
        driven = int(np.count_nonzero(params.amplitudes[1:]))  # level 0 never drives
        ok = driven + 1 <= self.holds
        return (np.full(len(genomes), 1.0 if ok else 0.2),
                {"fail_code": np.full(len(genomes), 0 if ok else 8)})


def _params(levels=6):
    from nao_mjx.protocol import ProtocolParams

    amps = np.arange(levels, dtype=np.float64)
    return ProtocolParams(*([amps] + [0.0] * (len(ProtocolParams._fields) - 1)))


def test_still_levels_lowers_a_claim_to_what_sits_still_after_it():
    genomes = np.zeros((3, 22))
    for pushed, holds, want in [(6, 0, (6, 0)),   # the full ladder's final hold was the test
                                (0, 6, (0, 0)),   # nothing to claim
                                (4, 6, (4, 1)),   # still after level 3: kept, one re-run
                                (4, 2, (2, 4)),   # 4 no, 1 yes; bisected: 2 yes, 3 no
                                (5, 4, (4, 4)),   # 5 no, 1 yes, 3 yes, 4 yes
                                (2, 1, (1, 2)),   # 2 no, 1 yes
                                (1, 1, (1, 1)),   # 1 yes: that was the claim
                                (1, 0, (0, 1)),   # 1 no: nothing else to try
                                (5, 0, (0, 2))]:  # creeps off at rest: 5 no, 1 no, nothing
        engine = _FakeEngine(holds)
        n, runs, crept = verification.still_levels(engine, genomes, None, _params(), None,
                                                   pushed)
        assert (n, runs) == want and engine.calls == runs, (pushed, holds, n, runs)
        assert crept == (None if n == pushed else ["off the seat"] * 3)


def test_a_world_holds_levels_below_the_ladder_only_if_it_sits_still_after_them():
    genomes = np.zeros((3, 22))
    fitness, passed = np.array([1.0, 0.8, 0.6]), np.array([6, 5, 4])
    for holds, levels, want, calls in [(6, 5, [True, True, False], 1),
                                       (4, 5, [False] * 3, 1),  # creeps off after 5 levels
                                       (0, 6, [True, False, False], 0),  # the final hold
                                       (0, 0, [True] * 3, 0)]:
        engine = _FakeEngine(holds)
        got = verification.world_holds(engine, genomes, None, _params(), None, fitness, passed,
                                       levels)
        assert got.tolist() == want and engine.calls == calls, (holds, levels)


def _creeping():
    import json
    from pathlib import Path

    from nao_mjx import results

    r = json.loads((Path(__file__).parent / "data" / "creeping_ball175.json").read_text())
    return r, results.genome_of_pose_table(r["best_pose"])


def test_a_pose_that_creeps_off_the_ball_holds_nothing():
    """The 17.5 cm ball pose of 2026-12-17: it passes every level and a 5 s final hold, then
    slides off the ball at ~2 mm/s once left still; a minute's hold finds it."""
    from nao_mjx import scene as scene_lib

    r, genome = _creeping()
    scene = scene_lib.build_scene("ball", r["true_height_cm"])
    key = verification.verification_key(0)
    for hold, want in [(5.0, 1.0), (60.0, 0.0)]:
        cfg = dataclasses.replace(Config(), verify=dataclasses.replace(
            Config().verify, num_worlds=1, final_hold_s=hold))
        v = verification.verify(scene, cfg, genome, 1.0, key,
                                seat_height_cm=r["discovered_height_cm"],
                                world_levels=None if hold == 5.0 else 5)
        assert v["pushed_levels"] == (6 if hold == 5.0 else 5)
        assert v["verified_fitness"] == want and v["verified"] == (want == 1.0), hold
    assert v["nominal"]["first_failure"] == "off the seat" and v["still_reruns"] == 2  # 5 no, 1 no
    assert v["still_failures"] == ["off the seat"] * 2
    # Each world's first run holds 5 levels (F 0.8), and no world holds them on its own: it
    # creeps off at rest after them.
    assert np.allclose([v["nominal"]["fitness"]] + v["held_out_fitness"], 0.8)
    assert v["world_holds"] == {"levels": 5, "worlds": [False, False]}
    words = summary.holds_line(v, "ball", cfg.fitness)
    assert words.startswith("holds no level") and "left still for 75 s" in words, words


def test_the_independent_check_sees_the_creep_too():
    from nao_mjx import independent

    r, _ = _creeping()
    joints = {name: row["rad"] for name, row in r["best_pose"].items()}
    assert independent.FINAL_HOLD_S >= 60.0
    assert independent.check_pose("ball", r["true_height_cm"], joints).startswith("fell")
