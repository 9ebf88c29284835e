"""The MJX ladder's stages and buckets: stages never cross a window's end, the buckets shrink
to the floor they are given (that compacting changes no result: tests/test_fitness.py)."""

import dataclasses

from nao_mjx import protocol
from nao_mjx.config import Config
from nao_mjx.rollout import MJXLadder, stage_steps

from conftest import SHORT


def _schedule(**seconds):
    cfg = dataclasses.replace(Config().fitness, **seconds)
    return protocol.make_schedule(0.004, cfg)


def test_stages_end_on_every_window_end():
    default = _schedule()  # 250 settle steps, windows of 750
    assert stage_steps(default) == 250
    assert stage_steps(_schedule(settle_s=0.2, drive_s=0.5, hold_s=0.2)) == 25
    odd = _schedule(settle_s=0.1, drive_s=0.5, hold_s=0.3)  # 25 and 200: gcd 25
    n = stage_steps(odd)
    assert odd.n_settle % n == 0 and odd.n_window % n == 0 and n == 25
    assert stage_steps(default, cap=100) == 50  # the largest divisor of 250 under the cap


def test_buckets_shrink_to_the_floor(box_scene):
    schedule = protocol.make_schedule(box_scene.mj_model.opt.timestep, SHORT.fitness)
    ladder = MJXLadder(box_scene, SHORT.fitness, schedule, min_bucket=2)
    assert ladder.buckets(14) == [14, 4]
    assert ladder.buckets(1) == [1]
    assert MJXLadder(box_scene, SHORT.fitness, schedule, min_bucket=512).buckets(8192) == [
        8192, 2048, 512]
