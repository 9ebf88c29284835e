"""Step 0 of a run: the poses it begins from (``Start``: an atlas entry, a ``--start``
result), carried to the run's seat height (``carry``: ``transfer.to_height``) and checked
first, in order, before the search draws anything (``check_starts``); the search goes on
from the best checked of them (``search_start``). ``step_zero`` is that sequence, the one
every caller runs (``loop.run``, the CLI, ``bench_search``)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from nao_mjx.record import Callbacks, Record, reached, same_pose

# Seat heights closer than this are one [cm]: the atlas's older entries keep discovered
# heights to 4 decimals, so an entry at the run's own height is never carried.
SAME_SEAT_CM = 1e-4


class Start(NamedTuple):
    """A pose a run begins from (step 0)."""

    genome: object  # f32[22] rad
    source: str  # where it came from, in words ("atlas: ball 15 cm (verified F 1.0)")
    # The seat height [cm] it sat at (an atlas entry's discovered height): ``carry`` moves it
    # to the run's; None: it is taken as it is (a ``--start`` result, a bare pose).
    seat_height_cm: float | None = None
    height_cm: float | None = None  # the object height it was found for, where known
    # Where its hips were set down [m ahead of the object's centre] (``nao_mjx.placement``):
    # a run begun from it is set down there too; None: not known (the run's own placement).
    seat_offset_x_m: float | None = None


def as_starts(start) -> tuple[Start, ...]:
    """``start`` as a tuple of ``Start``: None or an empty sequence (none), one pose f32[22],
    one ``Start`` or a sequence of them."""
    if start is None:
        return ()
    if isinstance(start, Start):
        return (start,)
    if isinstance(start, (list, tuple)) and (not start or isinstance(start[0], Start)):
        return tuple(start)
    return (Start(np.asarray(start, np.float32), "the given pose"),)


def from_result(path, objects) -> tuple[str, Start]:
    """(object, ``Start``) of an earlier run's ``result.json`` (its checked pose, at the seat
    height it was found at); ValueError unless a pose of one of ``objects``."""
    from nao_mjx import results

    genome, obj, seat_cm, height_cm, ahead = results.read_start_file(path)
    if obj not in objects:
        raise ValueError(f"--start {path}: a pose for {obj or 'no named object'}, not for "
                         f"{' or '.join(objects)}")
    at = height_cm if height_cm is not None else seat_cm
    return obj, Start(genome, f"{path}" + (f" ({at:g} cm)" if at is not None else ""),
                      seat_cm, height_cm, ahead)


def carry(scene, starts, seat_height_cm: float) -> tuple[Start, ...]:
    """``starts`` with their legs re-solved for the run's seat height ``seat_height_cm`` [cm]
    (``transfer.to_height``); a start at that height, or of no known height, is unchanged."""
    from nao_mjx import transfer

    carried = []
    for s in starts:
        if s.seat_height_cm is None or abs(s.seat_height_cm - seat_height_cm) < SAME_SEAT_CM:
            carried.append(s)
            continue
        genome = transfer.to_height(scene, s.genome, (seat_height_cm - s.seat_height_cm) / 100)
        carried.append(s._replace(genome=genome, seat_height_cm=seat_height_cm,
                                  source=f"{s.source}, legs carried from "
                                         f"{s.seat_height_cm:.2f} to {seat_height_cm:.2f} cm"))
    return tuple(carried)


def check_start(genome, check, cfg, *, record: Record | None = None,
                callbacks: Callbacks | None = None, generation: int = 0,
                source: str | None = None) -> Record:
    """Step 0 of a run continued from a pose (an atlas entry, ``--start``): that pose is
    checked first, on the run's next fresh worlds, as a claim of every level, before the
    search draws anything. Where it holds them the run is done (``reached``) and no search
    runs; else the best checked pose so far is the better of it and ``record.best``, and the
    search (started around it) goes on. The search's state is never told: it never claimed
    the pose. ``source``: where the pose came from (the candidate's ``start``). Returns the
    record with this check added."""
    callbacks = callbacks or Callbacks()
    record = record or Record()
    num_levels = int(cfg.fitness.num_levels)
    genome = np.asarray(genome, np.float64)
    candidate = {"genome": [float(x) for x in genome], "fitness": 1.0, "score": 1.0,
                 "survived": [True] * num_levels, "levels": num_levels,
                 "generation": int(generation), "check": record.checks,
                 "start": source or True}
    if callbacks.on_check_start:
        callbacks.on_check_start(candidate)
    verification = dict(check(genome, 1.0, record.checks), check=record.checks)
    held = verification["verified_levels"] >= num_levels
    candidate = {**candidate, "verification": verification}
    record = record.with_check(candidate, held, num_levels, cfg.ga)
    if callbacks.on_check:
        callbacks.on_check(candidate, verification, held)
    return record


def check_starts(starts, check, cfg, *, callbacks: Callbacks | None = None) -> Record:
    """Step 0 over several starting poses (``Start``, in order): each is checked
    (``check_start``) until one holds every level. A start that is a pose already checked
    here (``same_pose`` as a start checked before it: two neighbouring entries that are one
    pose carried to this height) is not checked again, and ``on_start_skipped`` says so:
    its check stands, and a second draw of fresh worlds for the same pose would be the
    winner's curse. Returns the record of those checks, with the
    start the search goes on from (``search_start``) in ``record.start``."""
    callbacks = callbacks or Callbacks()
    record, checked = Record(), []  # the starts checked so far (step 0's record holds no other)
    for s in starts:
        same = next((c for c in checked if same_pose(c.genome, s.genome)), None)
        if same is not None:
            if callbacks.on_start_skipped:
                callbacks.on_start_skipped(s.source, same.source)
            continue
        checked.append(s)
        record = check_start(s.genome, check, cfg, record=record, callbacks=callbacks,
                             source=s.source)
        if reached(record, cfg):
            break
    chosen = search_start(record, starts)
    return record._replace(start=None if chosen is None else chosen.source)


class StepZero(NamedTuple):
    """What step 0 leaves the run (``step_zero``)."""

    starts: tuple  # the run's starts (``Start``), carried to its seat height
    record: Record | None  # the checks of them; None: none ran (no start, checks off, resumed)
    chosen: Start | None  # the start the search goes on from (``search_start``)
    held: bool  # a start held every level: the run is done, no search needed

    @property
    def genome(self):
        """The chosen start's pose f32[22] rad, or None (the search draws its own G1)."""
        return None if self.chosen is None else self.chosen.genome


def step_zero(scene, starts, cfg, check, seat_height_cm: float | None = None, *,
              callbacks: Callbacks | None = None, run_checks: bool = True) -> StepZero:
    """Step 0: ``starts`` (``as_starts``) carried to ``seat_height_cm`` [cm] (``carry``;
    None: as they are), checked in order with ``check`` (``loop.make_check``; unless
    ``run_checks`` is off, as on resume, whose checkpoint holds them, or
    ``cfg.verify.confirm_target`` is), and the start the search goes on from."""
    starts = as_starts(starts)
    if seat_height_cm is not None:
        starts = carry(scene, starts, seat_height_cm)
    record = None
    if run_checks and starts and cfg.verify.confirm_target:
        record = check_starts(starts, check, cfg, callbacks=callbacks)
    return StepZero(starts, record, search_start(record, starts),
                    record is not None and reached(record, cfg))


def search_start(record: Record | None, starts) -> Start | None:
    """The start the search goes on from: the one ``record.start`` names (a resumed run's),
    else the best checked of ``starts`` (the record's best where that is one of them), else
    the first; None without starts."""
    if not starts:
        return None
    named = None if record is None else record.start
    best = None if record is None or record.best is None else record.best.get("start")
    for source in (named, best):
        for s in starts:
            if source and s.source == source:
                return s
    return starts[0]
