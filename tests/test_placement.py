"""placement.py: where a pose's hips are set down, as results, entries and runs record it."""

import numpy as np
import pytest

from nao_mjx import config as config_lib
from nao_mjx import placement, results, start


def test_a_placement_is_read_checked_and_said_in_words():
    assert placement.of({}) == 0.0  # from before placements were recorded: over the centre
    assert placement.of({placement.KEY: 0.03}) == 0.03
    for bad in (True, "0.03", float("nan"), 0.5):
        with pytest.raises(ValueError, match=placement.KEY):
            placement.of({placement.KEY: bad})
    assert placement.words("ball", 0.03) == "hips 3.0 cm ahead of the ball's top"
    assert placement.words("ball", -0.015) == "hips 1.5 cm behind the ball's top"
    assert placement.words("box", 0.0) == "hips over the box's top face's centre"
    naoqi = results.naoqi_pose(np.zeros(24), placement=placement.words("ball", 0.03))
    assert naoqi["placement"] == "hips 3.0 cm ahead of the ball's top"
    assert "placement" not in results.naoqi_pose(np.zeros(24))


def test_a_run_is_set_down_where_its_first_start_was_unless_the_user_said_where():
    cfg = config_lib.load_preset("cpu")
    assert placement.with_placement(cfg, 0.0) is cfg
    moved = placement.with_placement(cfg, 0.03)
    assert moved.fitness.seat_offset_x_m == 0.03 and moved.ga == cfg.ga
    pose = np.zeros(22, np.float32)
    ahead = (start.Start(pose, "a", 18.0, 18.0, 0.03), start.Start(pose, "b", 17.9, 18.0, 0.03))
    assert placement.as_starts_were(cfg, ahead).fitness.seat_offset_x_m == 0.03
    assert placement.as_starts_were(cfg, ahead, keep=True) is cfg
    assert placement.as_starts_were(cfg, ()) is cfg
    assert placement.as_starts_were(cfg, (start.Start(pose, "bare"),)) is cfg
