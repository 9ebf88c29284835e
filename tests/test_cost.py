"""cost.py: a run's size from its config alone, and the refusal of one that cannot fit."""

from nao_mjx import config as config_lib
from nao_mjx import cost


def test_the_estimate_counts_the_protocols_steps_and_worlds():
    cfg = config_lib.load_preset("cpu")  # 48 samples, 4 worlds, the 19 s protocol at 4 ms
    c = cost.estimate(cfg, "c", c_buffer_bytes=70_000)
    assert c.rollouts_per_evaluation == 48 * 4
    assert c.steps_per_rollout == round(19.0 / 0.004)  # settle 1 s, 6 levels of 1 s + 2 s
    assert c.steps_per_generation == 48 * 4 * c.steps_per_rollout
    # A check: the ladder with the minute's final hold (19 s - 2 s + 60 s).
    assert c.check_rollouts == 17 and c.steps_per_check == 17 * round(77.0 / 0.004)
    assert c.world_bytes == 192 * (70_000 + cost.C_WORLD_EXTRA_BYTES)
    assert c.memory == "host memory"
    assert "0.91 M physics steps" in c.summary() and "17 rollouts of 19,250" in c.summary()
    raced = config_lib.merge(cfg, {"ga": {"race_top": 8, "race_repeats": 3}})
    assert cost.estimate(raced, "c", 70_000).steps_per_generation == (48 + 24) * 4 * 4750


def test_a_run_that_cannot_fit_is_refused_in_one_line():
    cfg = config_lib.merge(config_lib.load_preset("gpu"),
                           {"ga": {"population_size": 65536}, "variation": {"num_worlds": 64}})
    c = cost.estimate(cfg, "mjx", c_buffer_bytes=70_000)
    assert c.memory == "device memory" and c.world_bytes == 65536 * 4 * 64 * cost.MJX_WORLD_BYTES
    why = cost.check_fits(c, available_bytes=80 * 2**30)
    assert why is not None and "GiB of device memory" in why and "\n" not in why
    assert cost.check_fits(cost.estimate(config_lib.load_preset("gpu"), "mjx", 70_000),
                           80 * 2**30) is None
