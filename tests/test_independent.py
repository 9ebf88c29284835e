"""independent.py: the protocol-free re-check as the atlas and the CLI call it (the script's
command line is tested in test_benchmarks.py)."""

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


def test_the_cli_checks_an_f1_result_and_nothing_below():
    from nao_mjx.evolve import _independent_check

    box15 = next(e for e in atlas.load_atlas() if e["object"] == "box"
                 and e["height_cm"] == 15.0)
    result = {"object": "box", "true_height_cm": 15.0, "best_pose": box15["pose"],
              "verification": {"verified_fitness": 1.0}}
    assert _independent_check(result) == "seated at rest"
    assert _independent_check({**result, "verification": {"verified_fitness": 0.8}}) is None
