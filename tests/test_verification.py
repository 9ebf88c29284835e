"""verification.py: the MuJoCo C check of a pose on the nominal and held-out worlds."""

import dataclasses

import numpy as np

from nao_mjx import genome as genome_lib
from nao_mjx import verification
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
