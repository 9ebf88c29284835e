"""Where a pose's hips are set down: ``fitness.seat_offset_x_m`` ahead of the object's centre.

A pose holds where it is set down: on the ball above 17.5 cm the poses found hold with the hips
1.5-3 cm ahead of its top (on its front slope, where the ball pushes forward against the legs'
push back) and fall with the hips over it (NOTES.md, "Pose atlas"). So a placement is part of a
pose: a run is checked, a result written and an atlas entry kept at one, and each records it
(``KEY``), its words saying where to set a real robot down.
"""

from __future__ import annotations

import math

# The key in result.json and in an atlas entry, as in ``FitnessConfig`` [m]; absent: 0.0
# (results and entries from before placements were recorded were all found over the centre).
KEY = "seat_offset_x_m"
MAX_M = 0.1  # FitnessConfig's range for it


def of(record: dict) -> float:
    """The placement [m] a result or atlas entry records (0.0 where it records none);
    ValueError for one that is not a number within ``MAX_M``."""
    value = record.get(KEY, 0.0)
    if (isinstance(value, bool) or not isinstance(value, (int, float))
            or not math.isfinite(value) or abs(value) > MAX_M):
        raise ValueError(f"{KEY} must be a number within ±{MAX_M:g} m, got {value!r}")
    return float(value)


def with_placement(config, offset_m: float):
    """``config`` with its hips set down ``offset_m`` [m] ahead of the object's centre."""
    from nao_mjx import config as config_lib

    if abs(config.fitness.seat_offset_x_m - offset_m) < 1e-9:
        return config
    return config_lib.merge(config, {"fitness": {KEY: float(offset_m)}})


def words(obj: str, offset_m: float) -> str:
    """Where to set the robot down, in words ("hips 3.0 cm ahead of the ball's top")."""
    where = "top face's centre" if obj == "box" else "top"
    if abs(offset_m) < 5e-4:
        return f"hips over the {obj}'s {where}"
    return (f"hips {abs(offset_m) * 100:.1f} cm {'ahead of' if offset_m > 0 else 'behind'} "
            f"the {obj}'s {where}")


def as_starts_were(config, starts, keep: bool = False):
    """``config`` set down where the first of ``starts`` (``start.Start`` values: a run's
    starting poses, all of one placement) was; unchanged where ``keep`` (the user named a
    placement) or where none records one. What ``evolve`` and ``bench_search.py`` run."""
    if keep or not starts or starts[0].seat_offset_x_m is None:
        return config
    return with_placement(config, starts[0].seat_offset_x_m)
