"""The search loop as one library call: generations, the MuJoCo C check of the poses the search
proposes, the stop rule, the budgets and the checkpoints.

``run(scene, config, seed=...)`` is what ``python -m nao_mjx.evolve`` runs after discovery: it
builds the fitness, the strategy and the check, and returns the best *verified* pose. The
pieces are public for callers that build their own (the CLI, ``benchmarks/bench_search.py``):
``make_check`` (the check of one pose on fresh held-out worlds) and ``run_loop`` (the loop
over a ``Search`` and its state).

The protocol of the loop, once:

0. **Starting poses are checked first** (``check_starts``, in ``nao_mjx.start``). A run
   continued from poses (the atlas's entries at or around its height, a result) checks them
   before the search draws anything, those of another seat height with their legs carried
   to the run's first (``carry``: ``transfer.to_height``): where one holds every level the
   run is done, no generation run (the outcome's state is None); else the best of them is
   the best checked pose so far and the search goes on from it.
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

from nao_mjx.ga import GAState, Search, reject_best, stats_row
# The loop's public names defined beside it (``loop.Record``, ``loop.check_starts``, ...):
from nao_mjx.record import (Callbacks, Record, levels_of, rank, reached,  # noqa: F401
                            same_pose, world_scores)
from nao_mjx.start import (Start, StepZero, as_starts, carry, check_start,  # noqa: F401
                           check_starts, search_start, step_zero)
from nao_mjx.types import HISTORY_COLUMNS

# verified: the target held everywhere; target: the search's best reached it (with the checks
# off, then checked once); generations, time: a budget spent; stopped: ``should_stop``.
STOP_REASONS = ("verified", "target", "generations", "time", "stopped")


class Outcome(NamedTuple):
    # The search state at the end; None where no search ran (the starting pose held every
    # level at step 0: ``check_start``).
    state: GAState | None
    record: Record  # the checks; ``record.best`` is the result
    reason: str  # STOP_REASONS
    # The start (``Start``, carried) that held at step 0 or that the search went on from;
    # None without one. ``run`` sets it; ``run_loop`` knows no starts.
    start: Start | None = None

    @property
    def evaluations(self) -> int:
        return 0 if self.state is None else int(self.state.evaluations)

    @property
    def generations(self) -> int:
        return 0 if self.state is None else int(self.state.generation)


def _candidate(state: GAState, check_number: int) -> dict:
    survived = np.asarray(state.best_survived)
    return {"genome": [float(x) for x in np.asarray(state.best_genome)],
            "fitness": float(state.best_fitness), "score": float(state.best_score),
            "survived": [bool(s > 0.5) for s in survived], "levels": levels_of(survived),
            "generation": int(state.generation), "check": check_number}


def _check(state: GAState, record: Record, check, cfg, callbacks: Callbacks):
    """Steps 1-3 of the protocol for the current best, a no-op unless it claims more levels
    than the best checked pose holds. Returns (state, record, whether it checked)."""
    num_levels = int(np.asarray(state.best_survived).shape[0])
    candidate = _candidate(state, record.checks)
    if record.best is not None and candidate["levels"] <= record.verified_levels:
        return state, record, False
    seen = record.checked_as(candidate["genome"])
    if seen is not None:
        # A pose this run already checked (a start, back in the search's G1; an elite carried
        # over): it holds what that check held. Demoted as a failed check is, without a new one.
        state = _demote(state, seen, num_levels, cfg)
        return state, with_stats(record, state), True
    if callbacks.on_check_start:
        callbacks.on_check_start(candidate)
    verification = dict(check(np.asarray(state.best_genome), candidate["fitness"],
                              record.checks), check=record.checks)
    held = verification["verified_levels"] >= candidate["levels"]
    candidate = {**candidate, "verification": verification}
    record = record.with_check(candidate, held, num_levels, cfg.ga)
    if not held:
        state = _demote(state, verification, num_levels, cfg)
        record = with_stats(record, state)  # the generation's row with the demoted best
    if callbacks.on_check:
        callbacks.on_check(candidate, verification, held)
    return state, record, True


def _demote(state: GAState, verification: dict, num_levels: int, cfg) -> GAState:
    """The search's best scored as its weakest checked world holds (``ga.reject_best``)."""
    fitness, score, levels = world_scores(verification, num_levels, cfg.ga)
    worst = int(np.lexsort((score, fitness))[0])
    return _reject_fn()(state, float(fitness[worst]), float(score[worst]), int(levels[worst]),
                        cfg.ga)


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


def with_stats(record: Record, state: GAState) -> Record:
    """``record`` with the history row of ``state``'s generation (``ga.stats_row``) written:
    G1's before the loop's first generation, a generation's again after a check demoted its
    best."""
    if "stats" not in _REJECT:
        import jax

        _REJECT["stats"] = jax.jit(stats_row)
    return record.with_row(np.asarray(_REJECT["stats"](state)), int(state.generation))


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
    if len(record.history) < int(to_host(state.generation)):  # G1's row (a fresh run)
        record = with_stats(record, to_host(state))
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
        values = np.asarray(to_host(row))
        row = dict(zip(HISTORY_COLUMNS, values.tolist()))
        row["generation"] = int(row["generation"])
        record = record.with_row(values, row["generation"])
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
    of held-out worlds of a run with ``seed``, and where it holds every level its screen
    (``shares.screened``). It stops at the first failing world: a run needs what holds
    everywhere (the same verified F), not how the other worlds would end, and most checked
    poses fail one."""
    from nao_mjx import shares, verification

    def check(genome, fitness: float, k: int) -> dict:
        v = verification.verify(scene, config, genome, fitness,
                                verification.verification_key(seed, k),
                                seat_height_cm=seat_height_cm, nthread=nthread,
                                stop_at_first_failure=True)
        return shares.screened(scene, config, genome, v, seed, k, seat_height_cm, nthread)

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

    ``time_budget_s`` defaults to ``config.ga.time_budget_min`` (0: none); ``start``: poses
    to begin from (``as_starts``: a pose f32[22] or ``Start`` values; those of a known seat height
    carried to ``seat_height_cm``), checked first (step 0). Returns an
    ``Outcome``; ``outcome.record.best`` holds the best verified pose (``genome`` f32[22] rad,
    its search ``fitness`` and the ``verification`` with ``verified_fitness``).
    """
    import jax

    from nao_mjx.config import Config

    config = Config() if config is None else config
    if time_budget_s is None and config.ga.time_budget_min > 0:
        time_budget_s = 60.0 * config.ga.time_budget_min
    zero = step_zero(scene, start, config, make_check(scene, config, seed, seat_height_cm),
                     seat_height_cm, callbacks=callbacks)  # before anything is built
    record = zero.record or Record()
    if zero.held:
        return Outcome(None, record, "verified", zero.chosen)
    setup = prepare(scene, config, seed=seed, engine=engine, seat_height_cm=seat_height_cm,
                    start=zero.genome)
    try:
        state = setup.search.init(jax.random.PRNGKey(seed))
        return run_loop(setup.search, state, setup.check, config, record=record,
                        time_budget_s=time_budget_s, callbacks=callbacks
                        )._replace(start=zero.chosen)
    finally:
        if setup.fitness.host is not None:
            setup.fitness.host.close()
