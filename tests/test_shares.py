"""World shares and the screen of a run's check (``nao_mjx.shares``): a pose that holds every
level in its check is screened on fresh single worlds and kept at F = 1 only where 90 % of
them hold it; the floor's words."""

import json
from pathlib import Path

from nao_mjx import atlas, atlas_entry, loop, shares, summary
from nao_mjx import config as config_lib
from nao_mjx import scene as scene_lib

LOGS = Path(__file__).resolve().parents[1] / "benchmarks" / "logs"
# The thirty-sixth session's ball 18.625 cm pose: F = 1 in both its atlas checks, 41 of 49
# single worlds of its world share (NOTES, "The ball's frontier").
WEAK = LOGS / "atlas_ball18625_candidate_entry_not_shipped_h200host_2026-12-24.json"


def _check_of(entry, **verify):
    data = json.loads(atlas.SHIPPED.read_text())
    base = config_lib.from_dict(config_lib.Config, data["config"])
    cfg = config_lib.merge(atlas_entry.config_for(entry, base), {"verify": verify})
    scene = scene_lib.build_scene(entry["object"], entry["height_cm"], physics=cfg.physics,
                                  config=cfg.scene)
    return cfg, loop.make_check(scene, cfg, entry["seed"], entry["discovered_height_cm"])


def test_a_pose_that_passes_its_check_and_fails_the_screen_holds_what_the_screen_held():
    """The weak pose passes its run's check again (the same worlds) and then holds every
    level in fewer than 90 % of the screen's 49 worlds: the check reports what held in every
    world of the screen, below F = 1, so the loop demotes it as a failed check."""
    entry = json.loads(WEAK.read_text())
    cfg, check = _check_of(entry)
    v = check(atlas_entry.start_pose(entry), 1.0, entry["check"])
    k, n = v["screen"]["holding"]
    assert n == 1 + cfg.verify.screen_worlds == 49 and k < shares.SHARE_FLOOR * n
    assert v["screen"]["below_floor"] and v["screen"]["check"]["verified_levels"] == 6
    assert v["verified_levels"] < 6 and v["held_out_worlds"] == 48
    words = summary.holds_line(v, "ball", cfg.fitness)
    assert words.startswith("held every level in the 17 worlds of its check")
    assert f"only {k} of 49 fresh worlds" in words


def test_a_pose_that_holds_its_screen_keeps_its_check_and_no_screen_when_off():
    entry = atlas.nearest(atlas.load_atlas(atlas.SHIPPED), "ball", 15.0, 0.05)
    cfg, check = _check_of(entry, screen_worlds=3)
    v = check(atlas_entry.start_pose(entry), 1.0, entry["check"])
    assert v["verified_fitness"] == 1.0 and v["held_out_worlds"] == 16
    assert v["screen"] == {"holding": [4, 4]}
    assert "4 of 4 fresh worlds of its screen" in summary.holds_line(v, "ball", cfg.fitness)
    # Nothing to screen: a check below every level, or screen_worlds = 0.
    low = {"verified_levels": 5, "held_out_worlds": 16}
    assert shares.screened(None, cfg, None, low, 0, 0) is low
    off = config_lib.merge(cfg, {"verify": {"screen_worlds": 0}})
    assert shares.screened(None, off, None, v, 0, 0) is v
