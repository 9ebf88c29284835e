"""What the search loop knows of checked poses, beside the search state: the ``Record`` (the
checks so far and the best checked pose, JSON in checkpoints), the loop's hooks
(``Callbacks``), how checked poses are ordered (``rank``: levels held everywhere, then the
worst world's score in the search's own ranking) and the stop test ``reached``."""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable, NamedTuple

import numpy as np

from nao_mjx.scoring import fitness_of_levels

if TYPE_CHECKING:  # (no JAX at import: the CLI's flags read a Start before any JAX work)
    from nao_mjx.ga import GAState


class Record(NamedTuple):
    """What the loop knows beyond the search state (host data, JSON in checkpoints)."""

    checks: int = 0  # poses checked so far: the next check draws held-out set ``checks``
    rejected: int = 0  # checked poses that held less than they claimed
    best: dict | None = None  # the best checked pose (``_candidate``), None before any check
    # One [generation, claimed F, verified F] per check, in order (pictures, summaries).
    log: tuple = ()
    # The source of the start the search goes on from (``check_starts``), None without one:
    # kept so that a resumed run names the start the uninterrupted one did.
    start: str | None = None
    # One row per generation run (``ga.stats_row``, ``HISTORY_COLUMNS``; floats), grown by the
    # loop and rewritten where a check demoted that generation's best: history.csv.
    history: tuple = ()
    # Every pose checked so far, in order: (genome as floats, its verification). A pose the
    # run has checked is never checked again on fresh worlds (``checked_as``).
    checked: tuple = ()

    @property
    def verified_fitness(self) -> float:
        return -1.0 if self.best is None else self.best["verification"]["verified_fitness"]

    @property
    def verified_levels(self) -> int:
        return -1 if self.best is None else self.best["verification"]["verified_levels"]

    def to_json(self) -> dict:
        return {"checks": self.checks, "rejected": self.rejected, "best": self.best,
                "log": [list(row) for row in self.log], "start": self.start,
                "history": [list(row) for row in self.history],
                "checked": [{"genome": list(g), "verification": v} for g, v in self.checked]}

    @classmethod
    def from_json(cls, data: dict) -> "Record":
        return cls(int(data["checks"]), int(data["rejected"]), data["best"],
                   tuple(tuple(row) for row in data["log"]), data.get("start"),
                   tuple(tuple(row) for row in data.get("history", ())),
                   tuple((tuple(c["genome"]), c["verification"])
                         for c in data.get("checked", ())))

    def with_check(self, candidate: dict, held: bool, num_levels: int, ga_cfg) -> "Record":
        """The record after ``candidate`` (a ``_candidate`` with its ``verification``) was
        checked: counted, logged, kept among the checked poses, and the best checked pose
        where it ranks above it (``rank``). ``held``: it held what it claimed."""
        v = candidate["verification"]
        best = self.best
        if best is None or rank(candidate, num_levels, ga_cfg) > rank(best, num_levels, ga_cfg):
            best = candidate
        return self._replace(
            checks=self.checks + 1, rejected=self.rejected + (not held), best=best,
            log=self.log + ((candidate["generation"], candidate["fitness"],
                             v["verified_fitness"]),),
            checked=self.checked + ((tuple(float(x) for x in candidate["genome"]), v),))

    def checked_as(self, genome) -> dict | None:
        """The verification of ``genome`` where this run has checked that very pose
        (``same_pose``), else None. Checking it again on fresh worlds until a check passes
        would be the winner's curse."""
        for g, v in self.checked:
            if same_pose(genome, g):
                return v
        if self.best is not None and same_pose(genome, self.best["genome"]):
            return self.best["verification"]  # a checkpoint from before ``checked`` was kept
        return None

    def with_row(self, row, generation: int) -> "Record":
        """The record with ``row`` (``HISTORY_COLUMNS`` values) as generation
        ``generation``'s: appended for a new generation, replacing the last for the same."""
        row = tuple(float(x) for x in row)
        rows = self.history[:generation - 1] + (row,)
        return self._replace(history=rows)


class Callbacks(NamedTuple):
    """Optional hooks (brax-style): the loop never prints or writes by itself."""

    # After every generation: (state, history row as a dict, record, seconds it took).
    on_generation: Callable[[GAState, dict, Record, float], None] | None = None
    # Before a check: (the candidate: genome, fitness, levels, generation, check number).
    on_check_start: Callable[[dict], None] | None = None
    # After it: (candidate, the verification dict, whether it held what it claimed).
    on_check: Callable[[dict, dict, bool], None] | None = None
    # Step 0 passing over a start that is a pose it has checked: (its source, that pose's).
    on_start_skipped: Callable[[str, str], None] | None = None
    # Save (state, record): every ``checkpoint_every`` generations and when the loop ends.
    checkpoint: Callable[[GAState, Record], None] | None = None
    # Polled before every generation: True ends the loop (reason "stopped").
    should_stop: Callable[[], bool] | None = None


# Two poses within this of each other in every joint [rad] (0.57 deg) are one pose. Why not
# less: a pose carried to another height and back (``transfer.to_height``) comes back up to
# 3.1e-3 rad off where a joint sits at its limit (ball 17 -> 17.25 -> 17 cm; the shipped
# atlas's other round trips 1e-5 to 9.6e-4), and at 1e-3 such a pose passed for a new one and
# was checked again on fresh worlds (thirty-first session). Distinct atlas poses differ by
# 0.24 rad or more.
SAME_POSE_RAD = 1e-2


def same_pose(a, b) -> bool:
    """Are genomes ``a`` and ``b`` (f32[22] rad) one pose (``SAME_POSE_RAD``)?"""
    return float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64)))) \
        < SAME_POSE_RAD


def levels_of(survived) -> int:
    """Levels passed in a row from level 0 of a per-level survival vector."""
    return int(np.sum(np.cumprod(np.asarray(survived) > 0.5)))


def world_scores(verification: dict, num_levels: int, ga_cfg):
    """(F, score, levels) ``[worlds]`` of a verification's finished worlds (every world where
    it ran to the end), nominal first, in the search's own ranking (``ga.score_fn``)."""
    v = verification
    fitness = np.array([v["nominal"]["fitness"]] + v["held_out_fitness"], np.float32)
    levels = np.array([v["nominal"]["levels_passed"]] + v["held_out_levels_passed"])
    progress = np.array([v["nominal"]["progress"]] + v["held_out_progress"], np.float32)
    level_margin = np.array([v["nominal"]["level_margin"]] + v["held_out_level_margin"],
                            np.float32)
    if v["verified_levels"] < levels.min():
        # The still test lowered the claim (a world crept off its seat at rest after levels it
        # had survived): no world holds more than that.
        levels = np.minimum(levels, v["verified_levels"])
        fitness = np.array([fitness_of_levels(n, num_levels) for n in levels],
                           np.float32)
        progress = np.minimum(progress, levels / num_levels).astype(np.float32)
        level_margin = np.where(np.arange(num_levels)[None, :] < levels[:, None],
                                level_margin, -1.0).astype(np.float32)
    metrics = {"progress": progress,
               "margin": np.array([v["nominal"]["margin"]] + v["held_out_margin"], np.float32),
               "levels_passed": levels,
               "level_margin": level_margin,
               "survived": levels[:, None] > np.arange(num_levels)[None, :]}
    from nao_mjx.ga import score_fn

    rank = score_fn(ga_cfg.strategy, ga_cfg.objective, ga_cfg.robust_margin)
    score = np.asarray(rank(fitness, metrics))
    # A check stopped at its first failure (``verification.verify``) leaves the other worlds
    # unfinished: they say nothing of how far they would have gone, so only the finished ones
    # (the failing ones among them) are scored.
    done = np.asarray(v.get("world_finished", [True] * len(fitness)), bool)
    return fitness[done], score[done], levels[done]


def rank(candidate: dict, num_levels: int, ga_cfg) -> tuple:
    """Order of checked poses: levels held everywhere, then the score of the worst world."""
    v = candidate["verification"]
    _, score, _ = world_scores(v, num_levels, ga_cfg)
    return (v["verified_levels"], float(np.min(score)))


def reached(record: Record, cfg) -> bool:
    """Whether the best checked pose holds the target (``ga.target_fitness``) everywhere."""
    return record.verified_fitness >= cfg.ga.target_fitness - 1e-6
