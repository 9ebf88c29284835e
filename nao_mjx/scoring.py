"""Scoring, one definition for both engines (``xp``: numpy or jax.numpy): how the per-level
results of a pose's K worlds become its fitness F (the levels survived in a row, each counted
when ``required_fraction`` of the worlds survive it), its first failure, the margins of the
levels it passed (``level_margin``) and the metrics dict every engine returns (``score``)."""

from __future__ import annotations

import math

import numpy as np

from nao_mjx.protocol import (FAIL_INVALID_GENOME, FAIL_NOT_SITTING, FAIL_SELF_PENETRATION,
                              FAIL_UNPLACEABLE, FAIL_UNSTABLE, NOT_REACHED, OK, ProtocolParams,
                              Schedule)

def fitness_from_levels(survived, valid, xp=np):
    """F = 1/(L-1) x the highest level l with levels 0..l all survived; 0 if level 0 fails.

    Args:
      survived: ``bool[..., L]`` per-level survival.
      valid: ``bool[...]`` the pose may score (a valid, sitting, placeable genome).
    Returns:
      (fitness ``f32[...]``, levels passed in a row from 0 ``i32[...]``).
    """
    num_levels = survived.shape[-1]
    run = xp.cumprod(survived.astype(xp.int32), axis=-1).sum(axis=-1)
    run = xp.where(valid, run, 0)
    fitness = xp.where(run > 0, (run - 1) / (num_levels - 1), 0.0).astype(xp.float32)
    return fitness, run.astype(xp.int32)


def fitness_of_levels(levels: int, num_levels: int) -> float:
    """F of ``levels`` survived in a row (``fitness_from_levels`` of one pose)."""
    survived = np.arange(num_levels) < levels
    return float(fitness_from_levels(survived, np.bool_(True))[0])


def required_worlds(num_worlds: int, fraction: float) -> int:
    """Worlds (of K) that must survive a level for it to count."""
    return max(1, int(math.ceil(fraction * num_worlds - 1e-9)))


def pose_survival(level_codes, required: int, xp=np):
    """Per-pose survival ``bool[..., L]`` from per-world per-level codes ``i32[..., K, L]``
    (0 passed, a failure code, or NOT_REACHED): a world survives level l when it passed 0..l;
    the pose survives l when at least ``required`` of its K worlds do."""
    world = xp.cumprod((level_codes == OK).astype(xp.int32), axis=-1)
    return xp.sum(world, axis=-2) >= required


def first_failure(fail_step, fail_code, xp=np):
    """The pose's first failure over its K worlds: (step ``i32[...]``, code ``i32[...]``) of the
    earliest failing world (ties: the lowest world). ``fail_step [..., K]`` is -1 where a world
    never failed."""
    big = np.iinfo(np.int32).max
    step = xp.where(fail_step >= 0, fail_step, big)
    k = xp.argmin(step, axis=-1)
    first_step = xp.take_along_axis(step, k[..., None], axis=-1)[..., 0]
    first_code = xp.take_along_axis(fail_code, k[..., None], axis=-1)[..., 0]
    none = first_step == big
    return xp.where(none, -1, first_step), xp.where(none, OK, first_code)


# Margins: how far a survived level stayed from failing, each scaled to [0, 1] (1 = this far or
# more from its threshold). The seat: the hips this far inside the seat region (the hips offset
# of the variation is up to 1 cm, a slide under a shake a few cm). The weight share and the
# torso's tilt: from their threshold to their best (1.0, upright). The rest speed: from its
# limit to zero. What a pose holds in K worlds, it holds in more with wider margins.
SEAT_MARGIN_FULL_M = 0.04


def level_margin(min_seat_margin_m, weight_share, min_torso_zz, rest_speed_m_s,
                 p: ProtocolParams, xp=np):
    """The weakest margin of each survived level ``[..., L]`` (NaN where not survived): the
    smallest of the seat, weight-share, tilt and rest-speed margins, each in [0, 1]."""
    def unit(x):
        return xp.clip(x, 0.0, 1.0)

    terms = (unit(min_seat_margin_m / SEAT_MARGIN_FULL_M),
             unit((weight_share - p.weight_share_min)
                  / xp.maximum(1.0 - p.weight_share_min, 1e-6)),
             unit((min_torso_zz - p.cos_tilt_max) / xp.maximum(1.0 - p.cos_tilt_max, 1e-6)),
             unit(1.0 - rest_speed_m_s / p.rest_speed_max_m_s))
    out = terms[0]
    for t in terms[1:]:
        out = xp.minimum(out, t)
    return out


# Per-world, per-level measurements every engine reports (``[..., K, L]``), and how the pose's
# value of a level is reduced over its worlds that survived through that level.
LEVEL_MEASURES = {"min_head_height_m": "min", "min_torso_zz": "min",
                  "min_seat_margin_m": "min", "weight_share": "min", "rest_speed_m_s": "max"}


def _ladder_failure(level_code, level_step, xp):
    """(step, code) ``[pop]`` of the pose's first failure in the ladder: each world's first
    level with a failure code, then the earliest world (``first_failure``)."""
    failing = (level_code != OK) & (level_code != NOT_REACHED)
    first_level = xp.argmax(failing, axis=-1)
    any_fail = xp.any(failing, axis=-1)
    w_code = xp.where(any_fail, xp.take_along_axis(level_code, first_level[..., None],
                                                   axis=-1)[..., 0], OK)
    w_step = xp.where(any_fail, xp.take_along_axis(level_step, first_level[..., None],
                                                   axis=-1)[..., 0], -1)
    return first_failure(w_step, w_code, xp)


def _progress(run, step, valid, ladder, schedule: Schedule, xp):
    """Levels passed plus the share of the next level survived, over L. The levels run in
    sequence, so it refines F (more levels passed = later first failure) and grades the poses
    that F alone ranks equal (search strategies climb it)."""
    starts = xp.asarray([schedule.level_start(lv) for lv in range(schedule.num_levels)]
                        + [schedule.total_steps])
    nxt = xp.minimum(run, schedule.num_levels - 1)
    window = (starts[nxt + 1] - starts[nxt]).astype(xp.float32)
    within = xp.clip((step - starts[nxt] + 1).astype(xp.float32) / window, 0.0, 1.0)
    within = xp.where(ladder & (step >= starts[nxt]), within, 0.0)
    progress = xp.where(valid, (run.astype(xp.float32) + within) / schedule.num_levels, 0.0)
    return xp.where(run == schedule.num_levels, 1.0, progress)


def score(invalid, sitting, self_pen, placed, shift, penetration, level_code, level_step,
          measures: dict, p: ProtocolParams, schedule: Schedule, required: int, xp=np):
    """F and the metrics of a population from what an engine measured.

    Args:
      invalid, sitting: ``bool[pop]``; self_pen: ``f32[pop]`` (``self_penetration``).
      placed, shift, penetration: ``[pop, K]`` placement of each variation world.
      level_code, level_step: ``i32[pop, K, L]`` each world's first failure code in each level
        (0 passed, NOT_REACHED after an early exit) and its global step (-1 none).
      measures: ``LEVEL_MEASURES`` names -> ``f32[pop, K, L]``.
      schedule: the step counts; required: worlds (of K) that must pass a level.
    Returns:
      (fitness ``f32[pop]``, metrics dict; see ``nao_mjx.fitness.METRIC_DOC``).
    """
    self_bad = self_pen > p.self_penetration_max_m
    all_placed = xp.all(placed, axis=-1)
    valid = ~invalid & sitting & ~self_bad & all_placed
    survived = pose_survival(level_code, required, xp) & valid[..., None]
    fitness, run = fitness_from_levels(survived, valid, xp)
    step, code = _ladder_failure(level_code, level_step, xp)
    pose_code = xp.where(all_placed, code, FAIL_UNPLACEABLE)
    pose_code = xp.where(self_bad, FAIL_SELF_PENETRATION, pose_code)
    pose_code = xp.where(sitting, pose_code, FAIL_NOT_SITTING)
    pose_code = xp.where(invalid, FAIL_INVALID_GENOME, pose_code)
    ladder = valid & (step >= 0)
    fail_time = xp.where(ladder, (step + 1).astype(xp.float32) * np.float32(schedule.dt),
                         np.nan)
    progress = _progress(run, step, valid, ladder, schedule, xp)
    world_ok = xp.cumprod((level_code == OK).astype(xp.int32), axis=-1) > 0
    metrics = {"levels_passed": run, "progress": progress.astype(xp.float32),
               "survived": survived, "fail_code": pose_code.astype(
        xp.int32), "fail_time_s": fail_time.astype(xp.float32),
               "unstable": valid & (pose_code == FAIL_UNSTABLE), "invalid": invalid,
               "is_sitting": sitting, "placed": all_placed & ~invalid,
               "self_penetration_m": xp.where(invalid, np.nan, self_pen).astype(xp.float32),
               "shift_m": xp.where(invalid, np.nan, xp.max(shift, axis=-1)).astype(xp.float32),
               "penetration_m": xp.where(invalid, np.nan, xp.max(penetration, axis=-1)
                                         ).astype(xp.float32)}
    for name, how in LEVEL_MEASURES.items():
        value = measures[name]
        if how == "min":
            reduced = xp.min(xp.where(world_ok, value, np.inf), axis=-2)
        else:
            reduced = xp.max(xp.where(world_ok, value, -np.inf), axis=-2)
        metrics[name] = xp.where(survived, reduced, np.nan).astype(xp.float32)
    zz = metrics.pop("min_torso_zz")
    # The weakest margin over the survived levels (0 when none): how near the pose came to
    # failing what it passed, in the worst of its worlds.
    margins = level_margin(metrics["min_seat_margin_m"], metrics["weight_share"], zz,
                           metrics["rest_speed_m_s"], p, xp)
    margin = xp.min(xp.where(survived, margins, 1.0), axis=-1)
    metrics["margin"] = xp.where(run > 0, margin, 0.0).astype(xp.float32)
    metrics["level_margin"] = xp.where(survived, margins, np.nan).astype(xp.float32)
    metrics["max_tilt_deg"] = xp.degrees(xp.arccos(xp.clip(zz, -1.0, 1.0))).astype(xp.float32)
    return fitness, metrics
