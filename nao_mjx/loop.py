"""The search loop as one library call: generations, the MuJoCo C check of the poses the search
proposes, the stop rule, the budgets and the checkpoints.

``run(scene, config, seed=...)`` is what ``python -m nao_mjx.evolve`` runs after discovery: it
builds the fitness, the strategy and the check, and returns the best *verified* pose. The
pieces are public for callers that build their own (the CLI, ``benchmarks/bench_search.py``):
``make_check`` (the check of one pose on fresh held-out worlds) and ``run_loop`` (the loop
over a ``Search`` and its state).

The protocol of the loop, once:

0. **A starting pose is checked first** (``check_start``). A run continued from a pose (an
   atlas entry, a neighbouring height's result) checks that pose before the search draws
   anything: where it holds every level the run is done, no generation run (the outcome's
   state is None); else it is the best checked pose so far and the search goes on.
1. **Check.** The search's best pose is checked (``verification.verify``: the nominal world and
   ``verify.num_worlds`` held-out worlds, float64, a long final hold) whenever it claims more
   levels than the best checked pose holds. The k-th check draws the k-th fresh set of
   held-out worlds (``verification.verification_key``), so no pose is judged on worlds that
   decided about another. What a pose *holds* is its ``verified_fitness``: the most levels
   every one of those worlds survives and then stays seated after when left still (the
   still test).
2. **Keep the best checked pose** (``Record.best``): most levels held, then the highest score
   of its worst world. It is the result, never an unchecked claim.
3. **Tell the search.** A pose that holds less than it claimed is kept by the search at what
   held (``ga.reject_best``: its F, score and levels those of its worst world), so the search
   climbs what holds, not what was lucky in its K worlds.
4. **Stop** at a verified target (F = ``ga.target_fitness`` held everywhere), at the
   generation limit, at the time budget (no generation starts that would end past it), or
   when ``should_stop`` says so (a signal: the caller checkpoints and leaves).

Everything the loop decides depends only on the search state and the ``Record``, both saved at
every checkpoint, so a resumed run makes exactly the calls of an uninterrupted one.
"""

from __future__ import annotations

import time
from typing import Callable, NamedTuple

import numpy as np

from nao_mjx.scoring import fitness_of_levels
from nao_mjx.ga import GAState, Search, reject_best, score_fn
from nao_mjx.types import HISTORY_COLUMNS

# verified: the target held everywhere; target: the search's best reached it (with the checks
# off, then checked once); generations, time: a budget spent; stopped: ``should_stop``.
STOP_REASONS = ("verified", "target", "generations", "time", "stopped")


class Record(NamedTuple):
    """What the loop knows beyond the search state (host data, JSON in checkpoints)."""

    checks: int = 0  # poses checked so far: the next check draws held-out set ``checks``
    rejected: int = 0  # checked poses that held less than they claimed
    best: dict | None = None  # the best checked pose (``_candidate``), None before any check
    # One [generation, claimed F, verified F] per check, in order (pictures, summaries).
    log: tuple = ()

    @property
    def verified_fitness(self) -> float:
        return -1.0 if self.best is None else self.best["verification"]["verified_fitness"]

    @property
    def verified_levels(self) -> int:
        return -1 if self.best is None else self.best["verification"]["verified_levels"]

    def to_json(self) -> dict:
        return {"checks": self.checks, "rejected": self.rejected, "best": self.best,
                "log": [list(row) for row in self.log]}

    @classmethod
    def from_json(cls, data: dict) -> "Record":
        return cls(int(data["checks"]), int(data["rejected"]), data["best"],
                   tuple(tuple(row) for row in data["log"]))


class Callbacks(NamedTuple):
    """Optional hooks (brax-style): the loop never prints or writes by itself."""

    # After every generation: (state, history row as a dict, record, seconds it took).
    on_generation: Callable[[GAState, dict, Record, float], None] | None = None
    # Before a check: (the candidate: genome, fitness, levels, generation, check number).
    on_check_start: Callable[[dict], None] | None = None
    # After it: (candidate, the verification dict, whether it held what it claimed).
    on_check: Callable[[dict, dict, bool], None] | None = None
    # Save (state, record): every ``checkpoint_every`` generations and when the loop ends.
    checkpoint: Callable[[GAState, Record], None] | None = None
    # Polled before every generation: True ends the loop (reason "stopped").
    should_stop: Callable[[], bool] | None = None


class Outcome(NamedTuple):
    # The search state at the end; None where no search ran (the starting pose held every
    # level at step 0: ``check_start``).
    state: GAState | None
    record: Record  # the checks; ``record.best`` is the result
    reason: str  # STOP_REASONS

    @property
    def evaluations(self) -> int:
        return 0 if self.state is None else int(self.state.evaluations)

    @property
    def generations(self) -> int:
        return 0 if self.state is None else int(self.state.generation)


def levels_of(survived) -> int:
    """Levels passed in a row from level 0 of a per-level survival vector."""
    return int(np.sum(np.cumprod(np.asarray(survived) > 0.5)))


def _candidate(state: GAState, check_number: int) -> dict:
    survived = np.asarray(state.best_survived)
    return {"genome": [float(x) for x in np.asarray(state.best_genome)],
            "fitness": float(state.best_fitness), "score": float(state.best_score),
            "survived": [bool(s > 0.5) for s in survived], "levels": levels_of(survived),
            "generation": int(state.generation), "check": check_number}


def world_scores(verification: dict, num_levels: int, ga_cfg):
    """(F, score, levels) ``[1 + held-out]`` of a verification's worlds, nominal first, in
    the search's own ranking (``ga.score_fn``)."""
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
    rank = score_fn(ga_cfg.strategy, ga_cfg.objective, ga_cfg.robust_margin)
    return fitness, np.asarray(rank(fitness, metrics)), levels


def _rank(candidate: dict, num_levels: int, ga_cfg) -> tuple:
    """Order of checked poses: levels held everywhere, then the score of the worst world."""
    v = candidate["verification"]
    _, score, _ = world_scores(v, num_levels, ga_cfg)
    return (v["verified_levels"], float(np.min(score)))


def _check(state: GAState, record: Record, check, cfg, callbacks: Callbacks):
    """Steps 1-3 of the protocol for the current best, a no-op unless it claims more levels
    than the best checked pose holds. Returns (state, record, whether it checked)."""
    num_levels = int(np.asarray(state.best_survived).shape[0])
    candidate = _candidate(state, record.checks)
    if record.best is not None and candidate["levels"] <= record.verified_levels:
        return state, record, False
    if callbacks.on_check_start:
        callbacks.on_check_start(candidate)
    verification = dict(check(np.asarray(state.best_genome), candidate["fitness"],
                              record.checks), check=record.checks)
    held = verification["verified_levels"] >= candidate["levels"]
    candidate = {**candidate, "verification": verification}
    best = record.best
    if best is None or _rank(candidate, num_levels, cfg.ga) > _rank(best, num_levels, cfg.ga):
        best = candidate
    entry = (candidate["generation"], candidate["fitness"], verification["verified_fitness"])
    record = Record(record.checks + 1, record.rejected + (not held), best,
                    record.log + (entry,))
    if not held:
        fitness, score, levels = world_scores(verification, num_levels, cfg.ga)
        worst = int(np.lexsort((score, fitness))[0])
        state = _reject_fn()(state, float(fitness[worst]), float(score[worst]),
                             int(levels[worst]), cfg.ga)
    if callbacks.on_check:
        callbacks.on_check(candidate, verification, held)
    return state, record, True


def check_start(genome, check, cfg, *, record: Record | None = None,
                callbacks: Callbacks | None = None, generation: int = 0) -> Record:
    """Step 0 of a run continued from a pose (an atlas entry, ``--start``): that pose is
    checked first, on the run's first fresh worlds, as a claim of every level, before the
    search draws anything. Where it holds them the run is done (``reached``) and no search
    runs; else it is the best checked pose so far, at what it holds, and the search (started
    around it) goes on. The search's state is never told: it never claimed the pose.
    Returns the record with this check added."""
    callbacks = callbacks or Callbacks()
    record = record or Record()
    num_levels = int(cfg.fitness.num_levels)
    genome = np.asarray(genome, np.float64)
    candidate = {"genome": [float(x) for x in genome], "fitness": 1.0, "score": 1.0,
                 "survived": [True] * num_levels, "levels": num_levels,
                 "generation": int(generation), "check": record.checks, "start": True}
    if callbacks.on_check_start:
        callbacks.on_check_start(candidate)
    verification = dict(check(genome, 1.0, record.checks), check=record.checks)
    held = verification["verified_levels"] >= num_levels
    candidate = {**candidate, "verification": verification}
    entry = (candidate["generation"], 1.0, verification["verified_fitness"])
    record = Record(record.checks + 1, record.rejected + (not held), candidate,
                    record.log + (entry,))
    if callbacks.on_check:
        callbacks.on_check(candidate, verification, held)
    return record


def reached(record: Record, cfg) -> bool:
    """Whether the best checked pose holds the target (``ga.target_fitness``) everywhere."""
    return record.verified_fitness >= cfg.ga.target_fitness - 1e-6


def _check_all(state, record, check, cfg, callbacks, to_host):
    """Check until the search's best claims no more than the best checked pose holds (a
    rejected best may hand over to the one before it, which may claim more too)."""
    for _ in range(MAX_CHECKS_IN_A_ROW):
        state, record, checked = _check(to_host(state), record, check, cfg, callbacks)
        if not checked:
            break
    return state, record


# A rejected best hands over to the pose before it (``ga.reject_best``), which may need its
# own check; two poses swap, so two checks settle it. The bound only guards the loop.
MAX_CHECKS_IN_A_ROW = 3


_REJECT = {}


def _reject_fn():
    """``ga.reject_best`` jitted once per process (the GA config is static)."""
    if "fn" not in _REJECT:
        import jax

        _REJECT["fn"] = jax.jit(reject_best, static_argnums=4)
    return _REJECT["fn"]


def run_loop(search: Search, state: GAState, check, cfg, *, record: Record | None = None,
             time_budget_s: float | None = None, checkpoint_every: int = 5,
             callbacks: Callbacks | None = None, to_host=None) -> Outcome:
    """Run ``search`` from ``state`` under the loop's protocol (module docstring).

    Args:
      search: a strategy's ``Search`` (``search.make_search``); ``state`` its state (after
        ``init``, or restored from a checkpoint together with its ``record``).
      check: ``check(genome f64[22], claimed F, check number) -> verification dict``
        (``make_check``); with ``cfg.verify.confirm_target`` off only the final best is checked.
      cfg: the run's ``Config`` (ga: strategy, objective, target; verify).
      time_budget_s: wall seconds for the loop (None: no limit); no generation starts that
        would end past it (the median of the last generations' times).
      to_host: ``state -> host state`` (gathers a sharded state; default ``jax.device_get``).
    Returns:
      ``Outcome(state, record, reason)``; ``record.best`` is the best checked pose.

    A run continued from a pose checks that pose first (``check_start``, step 0), before
    ``search.init`` draws G1, and passes the record on here (``run`` does).
    """
    import jax

    callbacks = callbacks or Callbacks()
    record = record or Record()
    to_host = to_host or jax.device_get
    gating = cfg.verify.confirm_target
    began, times = time.perf_counter(), []
    reason = None
    while reason is None:
        if callbacks.should_stop and callbacks.should_stop():
            reason = "stopped"
            break
        if gating:
            state, record = _check_all(state, record, check, cfg, callbacks, to_host)
        reason = _stop_reason(to_host(state), record, cfg, time_budget_s, began, times)
        if reason is not None:
            break
        t0 = time.perf_counter()
        state, row = search.step(state)
        row = dict(zip(HISTORY_COLUMNS, np.asarray(to_host(row)).tolist()))
        row["generation"] = int(row["generation"])
        times.append(time.perf_counter() - t0)
        if callbacks.on_generation:
            callbacks.on_generation(state, row, record, times[-1])
        if callbacks.checkpoint and row["generation"] % checkpoint_every == 0:
            callbacks.checkpoint(state, record)
    if reason != "stopped" and not gating:  # the final best, checked once
        state, record, _ = _check(to_host(state), record, check, cfg, callbacks)
    if callbacks.checkpoint:
        callbacks.checkpoint(state, record)
    return Outcome(state, record, reason)


def _stop_reason(host: GAState, record: Record, cfg, time_budget_s, began: float,
                 times: list) -> str | None:
    """Step 4: why the loop stops before the next generation (None: it goes on). The time
    budget stops it when the next generation (the median of the last five) would end past
    it."""
    if reached(record, cfg):
        return "verified"
    if int(host.generation) >= cfg.ga.generations:
        return "generations"
    if not cfg.verify.confirm_target and bool(host.done):  # the best at its target, unchecked
        return "target"
    if time_budget_s is not None and times and (
            time.perf_counter() - began + float(np.median(times[-5:])) > time_budget_s):
        return "time"
    return None


def make_check(scene, config, seed: int, seat_height_cm: float | None = None,
               nthread: int | None = None):
    """``check(genome, claimed F, k)``: ``verification.verify`` of one pose on the k-th fresh set
    of held-out worlds of a run with ``seed``."""
    from nao_mjx import verification

    def check(genome, fitness: float, k: int) -> dict:
        return verification.verify(scene, config, genome, fitness,
                                   verification.verification_key(seed, k),
                                   seat_height_cm=seat_height_cm, nthread=nthread)

    return check


class Setup(NamedTuple):
    """What ``run`` builds (``prepare``), for callers that drive the loop themselves."""

    fitness: object  # nao_mjx.fitness.Fitness
    search: Search
    check: Callable


def prepare(scene, config, *, seed: int = 0, engine: str = "auto",
            seat_height_cm: float | None = None, mesh=None, nthread: int | None = None,
            start=None) -> Setup:
    """The fitness (placed at ``seat_height_cm``: the discovered height), the strategy of
    ``config.ga`` and the check of a run with ``seed``; ``nthread``: MuJoCo C threads of the
    fitness and the check (default: every core); ``start``: a pose ``f32[22]`` to continue
    from (``search.make_search``)."""
    from nao_mjx.fitness import make_fitness_fn
    from nao_mjx.search import make_search

    fitness_fn = make_fitness_fn(scene, config, engine=engine, seat_height_cm=seat_height_cm,
                                 mesh=mesh, nthread=nthread)
    delta = float(np.deg2rad(config.fitness.sitting_delta_deg))
    search = make_search(fitness_fn, config.ga, delta, valid_fn=fitness_fn.placeable,
                         start=start)
    return Setup(fitness_fn, search, make_check(scene, config, seed, seat_height_cm, nthread))


def run(scene, config=None, *, seed: int = 0, engine: str = "auto",
        seat_height_cm: float | None = None, time_budget_s: float | None = None,
        callbacks: Callbacks | None = None, start=None) -> Outcome:
    """Search ``scene`` for a verified sitting pose: what the CLI does after discovery.

    ``time_budget_s`` defaults to ``config.ga.time_budget_min`` (0: none); ``start``: a pose
    to continue from (a verified pose of a neighbouring height). Returns an
    ``Outcome``; ``outcome.record.best`` holds the best verified pose (``genome`` f32[22] rad,
    its search ``fitness`` and the ``verification`` with ``verified_fitness``).
    """
    import jax

    from nao_mjx.config import Config

    config = Config() if config is None else config
    if time_budget_s is None and config.ga.time_budget_min > 0:
        time_budget_s = 60.0 * config.ga.time_budget_min
    record = Record()
    if start is not None and config.verify.confirm_target:  # step 0, before anything is built
        record = check_start(start, make_check(scene, config, seed, seat_height_cm), config,
                             callbacks=callbacks)
        if reached(record, config):
            return Outcome(None, record, "verified")
    setup = prepare(scene, config, seed=seed, engine=engine, seat_height_cm=seat_height_cm,
                    start=start)
    try:
        state = setup.search.init(jax.random.PRNGKey(seed))
        return run_loop(setup.search, state, setup.check, config, record=record,
                        time_budget_s=time_budget_s, callbacks=callbacks)
    finally:
        if setup.fitness.host is not None:
            setup.fitness.host.close()
