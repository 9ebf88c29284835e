"""A result in words (``nao_mjx.summary``): the holds line says what held in every world,
the strongest drive among it and what failed the next level where."""

from nao_mjx import summary


def _verification(levels, reasons, final_hold_s=5.0):
    """A check's report of worlds (nominal first) that passed ``levels`` levels."""
    f = [max(0.0, (n - 1) / 5) for n in levels]
    return {"verified_levels": min(levels), "verified_fitness": min(f),
            "final_hold_s": final_hold_s, "held_out_worlds": len(levels) - 1,
            "nominal": {"levels_passed": levels[0], "first_failure": reasons[0]},
            "held_out_levels_passed": levels[1:], "held_out_first_failure": reasons[1:]}


def test_holds_line_says_what_held_everywhere_and_what_failed_next():
    from nao_mjx.config import FitnessConfig

    cfg = FitnessConfig()
    v = _verification([5, 5, 6, 5], ["tilted", "off the seat", "none", "off the seat"])
    line = summary.holds_line(v, "ball", cfg)
    assert line == ("holds levels 0–4 (pushes up to 20 N) in the nominal world and 3/3 "
                    "held-out worlds; level 5 (pushes up to 25 N) fails in 3 of 4 worlds "
                    "(off the seat x2, tilted)")
    every = summary.holds_line(_verification([6, 6], ["none", "none"]), "box", cfg)
    assert every == ("holds levels 0–5 (shakes up to 4 cm) in the nominal world and 1/1 "
                     "held-out worlds, seated at rest after a 5 s final hold")
    none = summary.holds_line(_verification([0, 1], ["head low", "tilted"]), "box", cfg)
    assert none == ("holds no level in every world; level 0 (no shake) fails in 1 of 2 "
                    "worlds (head low)")
    one = summary.holds_line(_verification([1, 3], ["tilted", "tilted"]), "box", cfg)
    assert one.startswith("holds level 0 (no shake) in the nominal world")


def test_the_summary_says_how_near_a_real_robot_must_hold_the_angles():
    """Every object has its measured joint tolerance; the summary shows it under a pose that
    holds a level, and not under one that holds none."""
    import io

    from rich.console import Console

    from nao_mjx import scene

    assert set(summary.JOINT_TOLERANCE) == set(scene.OBJECTS)
    assert "0.25°" in summary.JOINT_TOLERANCE["ball"]

    def table_text(obj, fitness, **extra):
        result = {**extra, "object": obj, "true_height_cm": 15.0, "discovered_height_cm": 14.98,
                  "discovery_error_mm": -0.2, "levels_survived": [True] * 6,
                  "verification": {"verified_fitness": fitness}, "holds": "holds",
                  "result_is_start_pose": True, "rejected_by_verification": 0, "checks": 1,
                  "time_budget_min": 2.5, "generations": 0, "config_generations": 200,
                  "stop_reason": "verified", "evaluations": 0, "preset": "cpu",
                  "strategy": "cmaes", "seed": 0, "engine_detail": "MuJoCo C",
                  "wall_time_s": 9.0, "search_time_s": 0.0}
        console = Console(file=io.StringIO(), width=400)
        console.print(summary.summary_table(result, ["result.json"], "runs/x"))
        return console.file.getvalue()

    assert "on a real NAO" in table_text("ball", 1.0) and "0.25°" in table_text("ball", 1.0)
    assert "N(0, 1°)" in table_text("box", 0.4)
    assert "on a real NAO" not in table_text("ball", 0.0)
    offset = table_text("ball", 1.0, joint_offset_max_deg=0.5)  # its worlds moved the joints
    assert "within 0.5°" in offset and "0.25°" not in offset
    assert "inside each other" not in table_text("ball", 1.0, limb_overlap_mm=0.0)
    heels = table_text("ball", 1.0, limb_overlap_mm=4.874)  # press on each other on a robot
    assert "4.9 mm inside each other" in heels and "press on each other" in heels
