"""video.py: the check of one world recorded frame by frame, the final hold sped up."""

import dataclasses

import numpy as np

from nao_mjx import genome as genome_lib
from nao_mjx import verification, video
from nao_mjx.config import Config


def test_the_final_hold_is_filmed_faster_and_says_so(box_scene):
    cfg = Config()
    cfg = dataclasses.replace(cfg, verify=dataclasses.replace(cfg.verify, num_worlds=1,
                                                              final_hold_s=8.0))
    demo = genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG)
    trace = video.record(box_scene, cfg, demo, verification.verification_key(0), fps=25.0)
    s = trace.schedule
    gaps = np.diff(trace.time_s)
    assert np.all(gaps > 0)
    fast_s = (s.level_start(s.num_levels - 1) + s.n_drive + s.n_hold) * s.dt
    slow, fast = gaps[trace.time_s[1:] <= fast_s], gaps[trace.time_s[:-1] >= fast_s]
    assert np.allclose(slow[1:], 0.04) and len(fast) > 0
    assert np.allclose(fast, 0.04 * video.FINAL_HOLD_SPEEDUP)
    lines, _ = video._caption(trace, float(trace.time_s[-2]))
    assert f"{video.FINAL_HOLD_SPEEDUP}x speed" in lines[0], lines
    lines, _ = video._caption(trace, 0.5 * fast_s)
    assert "speed" not in lines[0], lines
