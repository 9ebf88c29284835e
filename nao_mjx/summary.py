"""A result in words: what a checked pose holds (``holds_line``), why a run ends below its
target (``short_of_target_line``), the verified F of a progress line (``verified_short``) and
the summary table printed at the end of a run (``summary_table``)."""

from __future__ import annotations

from pathlib import Path


def _drive_words(obj: str, level: int, fitness_cfg) -> str:
    """The drive of ``level`` in words (the protocol's amplitudes)."""
    from nao_mjx import protocol

    peak = fitness_cfg.box_amplitude_max_m if obj == "box" else fitness_cfg.ball_force_max_n
    amplitude = float(protocol.level_amplitudes(peak, fitness_cfg.num_levels)[level])
    if level == 0:
        return "no shake"
    return (f"shakes up to {100 * amplitude:.2g} cm" if obj == "box"
            else f"pushes up to {amplitude:.3g} N")


def holds_line(v: dict, obj: str, fitness_cfg) -> str:
    """What a checked pose holds, in words a robot owner reads: the levels that held in the
    nominal world and every held-out world, the strongest drive among them, and what failed
    the next level where."""
    from collections import Counter

    screen = v.get("screen")
    if screen:  # the screen of a pose that held every level in its check (shares.screened)
        k, m = screen["holding"]
        rest = holds_line({key: x for key, x in v.items() if key != "screen"}, obj,
                          fitness_cfg)
        if not screen.get("below_floor"):
            return rest + f"; on their own, {k} of {m} fresh worlds of its screen hold it too"
        from nao_mjx.shares import SHARE_FLOOR

        worlds = 1 + screen["check"]["held_out_worlds"]
        return (f"held every level in the {worlds} worlds of its check, but on their own only "
                f"{k} of {m} fresh worlds of its screen hold it (fewer than "
                f"{SHARE_FLOOR * 100:g} %); the "
                f"screen's worlds together: {rest}")
    n, num_levels = v["verified_levels"], fitness_cfg.num_levels
    worlds = 1 + v["held_out_worlds"]
    levels = [v["nominal"]["levels_passed"]] + v["held_out_levels_passed"]
    reasons = [v["nominal"]["first_failure"]] + v.get("held_out_first_failure",
                                                        ["?"] * v["held_out_worlds"])
    if n == 0:
        text = "holds no level in every world"
    else:
        strongest = "" if n == 1 else f"–{n - 1}"
        text = (f"holds level{'s' if n > 1 else ''} 0{strongest} "
                f"({_drive_words(obj, n - 1, fitness_cfg)}) in the nominal world and "
                f"{v['held_out_worlds']}/{v['held_out_worlds']} held-out worlds")
    if n == num_levels:
        return text + f", seated at rest after a {v['final_hold_s']:g} s final hold"
    done = v.get("world_finished", [True] * worlds)
    # A check stopped at its first failure (``verification.verify``) counts the failures it saw.
    stopped = ("; the check stopped at the first failure" if v.get("stopped_early") else "")
    crept = v.get("still_failures")
    if crept:  # the next level was survived, but the robot did not stay seated still after it
        why = ", ".join(f"{r}" + (f" x{k}" if k > 1 else "")
                        for r, k in Counter(crept).most_common())
        return (text + f"; after level {n} ({_drive_words(obj, n, fitness_cfg)}), left still "
                f"for {v['still_after_s']:g} s, it does not stay seated in {len(crept)} of "
                f"{worlds} worlds ({why}){stopped}")
    failing = Counter(r for lv, r, d in zip(levels, reasons, done) if lv == n and d)
    count = sum(failing.values())
    why = ", ".join(f"{r}" + (f" x{k}" if k > 1 else "") for r, k in failing.most_common())
    return (text + f"; level {n} ({_drive_words(obj, n, fitness_cfg)}) fails in {count} of "
            f"{worlds} worlds ({why}){stopped}")


def verified_short(best: dict | None) -> str:
    """The best checked pose's verified F for a progress line ("-" before any check)."""
    return "-" if best is None else f"{best['verification']['verified_fitness']:.1f}"


def short_of_target_line(result: dict, config) -> str:
    """Why a run ends below a verified target, in one line."""
    target = config.ga.target_fitness
    why = {"time": "the time budget ran out", "generations": "the generations ran out",
           "target": "the search stopped at its target"}.get(result["stop_reason"],
                                                            result["stop_reason"])
    return (f"no pose found held F = {target:g} in every world ({why}; {result['checks']} "
            f"pose{'s' * (result['checks'] != 1)} checked); the result is the best that held: "
            f"F = {result['verification']['verified_fitness']:.1f} everywhere")


# What the atlas's F = 1 poses held with every joint off its angle by a draw from N(0, sigma),
# each draw in 8 worlds on its own (benchmarks/joint_offsets.py, 2026-12-24): the default's
# worlds never move a joint, and a real NAO's joints sit a little off (README, "Joints a
# little off"). The summary's "on a real NAO" row.
JOINT_TOLERANCE = {
    "ball": "set its joints within about 0.25° of these angles, the hip pitches above all "
            "(the atlas's ball poses with every joint off by N(0, 0.5°) held 90 % of worlds, "
            "at 1° 60 %: README, \"Joints a little off\")",
    "box": "the atlas's box poses with every joint off by N(0, 1°) held 95 % of worlds "
           "(README, \"Joints a little off\")"}


def real_nao_line(result: dict) -> str:
    """How near its angles a real NAO must hold the result's pose: what its checks' worlds
    tolerated where they offset the joints (``variation.joint_offset_max_deg``), else the
    atlas's measured ``JOINT_TOLERANCE``."""
    offset = result.get("joint_offset_max_deg") or 0.0
    if offset > 0:
        return (f"set its joints within {offset:g}° of these angles (it held its checks with "
                f"every joint up to {offset:g}° off in each held-out world)")
    return JOINT_TOLERANCE[result["object"]]


def limbs_line(result: dict) -> str | None:
    """Where two limbs of the result's pose lie inside each other (``limb_overlap_mm``), what
    that means on a robot; None where they are apart (or it was not measured)."""
    mm = result.get("limb_overlap_mm") or 0.0
    if mm <= 0:
        return None
    return (f"two limbs of this pose lie {mm:.1f} mm inside each other (the placement check "
            "lets that much through, and the simulation has no self-collision): on a robot "
            "they would press on each other, which no check here saw")


def summary_table(result: dict, names: list[str], out: Path):
    """The rich summary table printed at the end of a run."""
    from rich.table import Table

    table = Table(title=f"nao_mjx: {result['object']} {result['true_height_cm']:g} cm",
                  show_header=False)
    v = result["verification"]
    levels = "".join("✓" if s else "✗" for s in result["levels_survived"])
    table.add_row("discovered height", f"{result['discovered_height_cm']:.2f} cm "
                                       f"(error {result['discovery_error_mm']:+.2f} mm)")
    if result.get("placement"):
        table.add_row("placement", result["placement"])
    table.add_row("result", f"verified F = {v['verified_fitness']:.1f}: {result['holds']}")
    if result.get("independent_check"):
        from nao_mjx import independent

        table.add_row("independent check", f"{result['independent_check']} "
                                           f"({independent.describe(result['object'])})")
    if v["verified_fitness"] > 0 and result["object"] in JOINT_TOLERANCE:
        table.add_row("on a real NAO", real_nao_line(result))
    if limbs_line(result):
        table.add_row("limbs", limbs_line(result))
    if result.get("result_is_start_pose"):
        table.add_row("in the search", "the starting pose itself, checked before the search "
                                       "drew any pose")
    else:
        table.add_row("in the search", f"F = {result['best_fitness']:.1f} (levels {levels}, "
                                       f"{result['worlds_per_pose']} worlds a pose), found in "
                                       f"generation {result['found_at_generation']}")
    rejected = result["rejected_by_verification"]
    table.add_row("MuJoCo C checks", f"{result['checks']} pose{'s' * (result['checks'] != 1)} "
                  f"checked on fresh held-out worlds"
                  + (f", {rejected} held less than claimed" if rejected else ""))
    stop = {"verified": "a verified target", "time": "the time budget",
            "generations": "the generation limit", "target": "the search's target"}
    budget = (f", budget {result['time_budget_min']:g} min" if result["time_budget_min"]
              else "")
    table.add_row("generations", f"{result['generations']} of {result['config_generations']}"
                                 f"{budget} (stopped at {stop.get(result['stop_reason'])})")
    table.add_row("evaluations", f"{result['evaluations']:,}")
    table.add_row("search started from", result.get("started_from") or "random sitting poses")
    table.add_row("preset / strategy / seed",
                  f"{result['preset']} / {result['strategy']} / {result['seed']}")
    table.add_row("fitness engine", result["engine_detail"])
    table.add_row("wall time", f"{result['wall_time_s']:.1f} s (search "
                               f"{result['search_time_s']:.1f} s)")
    table.add_row("results", f"{out}/ ({', '.join(names)})")
    return table
