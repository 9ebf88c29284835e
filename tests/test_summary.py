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
