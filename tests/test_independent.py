"""independent.py: the protocol-free re-check as the atlas and the CLI call it (the script's
command line is tested in test_benchmarks.py)."""

import numpy as np

from nao_mjx import atlas, independent, nao


def _joints(entry):
    return {name: row["rad"] for name, row in entry["pose"].items()}


def test_a_seated_entry_passes_and_a_standing_robot_falls():
    box15 = next(e for e in atlas.load_atlas() if e["object"] == "box"
                 and e["height_cm"] == 15.0)
    assert independent.check_pose("box", 15.0, _joints(box15)) == "seated at rest"
    stand = {name: 0.0 for name in nao.JOINT_NAMES}
    assert independent.check_pose("box", 15.0, stand) == "fell at level 0"


def test_the_verdict_needs_every_level_and_rest_after_the_last():
    seated = {"seated": True, "at_rest": True}
    levels = len(independent.BOX_CM)
    rows = [{"level": i, **seated} for i in range(levels)]
    assert independent.verdict(rows) == "seated at rest"
    assert independent.verdict(rows[:3]) == "fell at level 2"
    assert independent.verdict(rows[:-1] + [{"level": levels - 1, "seated": True,
                                             "at_rest": False}]) == f"fell at level {levels - 1}"
    assert "5 cm" in independent.describe("box") and "25 N" in independent.describe("ball")


def test_an_f1_result_is_vouched_for_and_nothing_below():
    """What the CLI writes into result.json (``independent_check``) and the atlas into an
    entry: the verdict of an F = 1 pose, None below."""
    box15 = next(e for e in atlas.load_atlas() if e["object"] == "box"
                 and e["height_cm"] == 15.0)
    assert independent.vouch("box", 15.0, box15["pose"], 1.0) == "seated at rest"
    assert independent.vouch("box", 15.0, box15["pose"], 0.8) is None
    assert atlas.independent_verdict(box15) == "seated at rest"


def test_the_robot_is_set_down_where_the_result_says():
    """A result's placement (``seat_offset_x_m``) is part of its instructions: the hips go
    that far ahead of the object's centre before the robot is lowered; a bad one is refused."""
    import pytest

    ball15 = next(e for e in atlas.load_atlas() if e["object"] == "ball"
                  and e["height_cm"] == 15.0)
    for ahead in (0.0, 0.02):
        world = independent.World("ball", 15.0)
        world.pose(_joints(ball15))
        world.place(ahead)
        hips = world.d.site_xpos[world.hips][:2] - world.d.xpos[world.object][:2]
        np.testing.assert_allclose(hips, [ahead, 0.0], atol=1e-9)
    result = {"object": "ball", "true_height_cm": 15.0, "best_pose": ball15["pose"]}
    assert independent.read_result_data(result)["seat_offset_x_m"] == 0.0
    assert independent.read_result_data({**result, "seat_offset_x_m": 0.03})[
        "seat_offset_x_m"] == 0.03
    with pytest.raises(independent.BadResult, match="seat_offset_x_m"):
        independent.read_result_data({**result, "seat_offset_x_m": "far"})
