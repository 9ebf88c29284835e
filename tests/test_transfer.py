"""A seated pose carried to another seat height (``nao_mjx.transfer``): the soles move by the
height change and nothing else does; the joint limits hold; a start is carried only where its
height differs (``loop.carry``)."""

import numpy as np
import pytest

from nao_mjx import atlas, loop, transfer
from nao_mjx import genome as genome_lib


def _leg_genes():
    return [genome_lib.GENE_INDEX[s + j] for s in "LR" for j in transfer.LEG_JOINTS]


@pytest.mark.parametrize("dh_m", [0.005, -0.005, 0.01])
def test_the_soles_move_by_the_height_change_and_only_the_legs_below_the_hips_do(
        box_scene, dh_m):
    g = np.asarray(genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG), np.float32)
    moved = transfer.to_height(box_scene, g, dh_m)
    err = transfer.sole_error_m(box_scene, g, moved, dh_m)
    assert err[2] < 2e-4 and err[:2].max() < 1e-3  # [m] where no joint limit is in the way
    others = np.setdiff1d(np.arange(genome_lib.NUM_GENES), _leg_genes())
    assert np.array_equal(moved[others], g[others])  # arms and HipYawPitch (one servo) kept
    assert np.all(moved >= genome_lib.LOWER) and np.all(moved <= genome_lib.UPPER)
    assert np.abs(moved - g).max() > 1e-3  # something moved
    # a higher seat: the knees open (the shins reach down further)
    knee = genome_lib.GENE_INDEX["LKneePitch"]
    assert (moved[knee] < g[knee]) == (dh_m > 0)


def test_a_hip_at_its_limit_stays_there_and_the_sole_still_reaches_its_height(box_scene):
    """The ball 13 cm entry flexes its hips to the limit; half a centimetre lower the sole
    must come up with the hip pitch held at its limit: it gives way forward or sideways, not
    in height (within 1 mm)."""
    e = next(e for e in atlas.load_atlas() if e["object"] == "ball" and e["height_cm"] == 13.0)
    g = atlas.start_pose(e)
    moved = transfer.to_height(box_scene, g, -0.005)
    hip = genome_lib.GENE_INDEX["LHipPitch"]
    assert moved[hip] >= genome_lib.LOWER[hip] - 1e-6
    assert transfer.sole_error_m(box_scene, g, moved, -0.005)[2] < 1e-3


def test_carry_moves_only_starts_of_another_known_height(box_scene):
    g = np.asarray(genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG), np.float32)
    bare = loop.Start(g, "a pose")
    same = loop.Start(g, "same height", 15.0, 15.0)
    lower = loop.Start(g, "atlas: box 14 cm", 14.0, 14.0)
    out = loop.carry(box_scene, (bare, same, lower), 15.0)
    assert out[0] is bare and out[1] is same
    assert out[2].seat_height_cm == 15.0 and out[2].height_cm == 14.0
    assert out[2].source == "atlas: box 14 cm, legs carried from 14.00 to 15.00 cm"
    assert np.array_equal(out[2].genome, transfer.to_height(box_scene, g, 0.01))
