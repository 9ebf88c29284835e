"""The MuJoCo C check of a pose: the nominal world and held-out worlds, a long final hold.

``verify`` re-runs one pose with the C engine (``nao_mjx.mujoco_c.CEngine``, float64) on the
nominal world and ``config.verify.num_worlds`` variation worlds drawn from a key the search
never draws from (``verification_key``: a fresh set per check number), with
``config.verify.final_hold_s`` still after the strongest level, and reports what holds in
every world (``verified_fitness``): levels 0..n-1 survived *and* the robot still seated after
at least ``final_hold_s`` more without a drive (``still_levels``: a pose that creeps off its
seat at rest holds nothing, whatever pushes it survived first). ``seated_state`` places a pose
for pictures.
"""

from __future__ import annotations

import mujoco
import numpy as np

from nao_mjx import protocol, scoring
from nao_mjx.mujoco_c import FULLPHYSICS, CEngine
from nao_mjx import variation as variation_lib
from nao_mjx.variation import Variation
from nao_mjx.scene import Scene


# Folded into the run's root key for the verification worlds: a stream the GA never draws
# from (it only splits the root key), so the worlds are held out.
VERIFY_STREAM = 0x5EED_C0DE


def verification_key(seed: int, attempt: int = 0):
    """The key of the held-out verification worlds of a run with ``seed``: a fresh set for
    each ``attempt`` (the k-th best pose checked at the target), so no pose is judged on
    worlds that already decided about another."""
    import jax

    key = jax.random.fold_in(jax.random.PRNGKey(seed), VERIFY_STREAM)
    return key if attempt == 0 else jax.random.fold_in(key, attempt)


def verification_worlds(scene: Scene, config, key) -> Variation:
    """The worlds of a check: the nominal world and ``config.verify.num_worlds`` held-out
    worlds drawn from ``key``, as a ``Variation`` with leading axes ``[1 + n, 1]`` (each world
    its own "pose" row, so each fails on its own)."""
    import jax

    layout = scene.ids.variation
    drawn = variation_lib.draw_variation(key, config.verify.num_worlds + 1,
                                    len(layout.robot_bodies), len(layout.servos),
                                    config.variation)
    return Variation(*(np.asarray(jax.device_get(v))[:, None] for v in drawn))


def still_levels(engine: CEngine, genomes, worlds: Variation, params, schedule,
                 levels: int, stop_at_first_failure: bool = False
                 ) -> tuple[int, int, list[str] | None]:
    """The most levels n <= ``levels`` that every world survives and then sits through the
    rest of the ladder with the drive off (levels n.. at amplitude 0) and its final hold.

    ``levels`` is what every world survived with the drive on; at the full ladder its final
    hold already was the still test, so nothing is re-run. The engine is deterministic, so
    each re-run is the first run up to level n - 1. The re-runs ask n = ``levels`` first (it
    sits still after every push it survived: one re-run, as a descent level by level), then
    n = 1 (no push at all: a pose that creeps off at rest holds nothing), then bisect between
    the two. Those two are how claims fall: in the checks of three ball runs at 17.3-18.75 cm,
    15 of the 19 lowered claims fell to 0 and 4 held what they pushed, none in between; a
    creeping pose pushed through 5 levels costs 2 re-runs, where the descent took 5. Where
    more pushes never steady a pose, the answer is the descent's; where they do, it may be
    lower, never higher: every n it returns was itself re-run and sat still in every world
    (or is 0).
    Returns:
      (n, ladder re-runs, the first failures of the worlds that did not sit still after level
      n, i.e. at claim n + 1: None where nothing was lowered).
    """
    if not 0 < levels < len(params.amplitudes):
        return levels, 0, None
    runs, failures = 0, {}

    def sits_still(n: int) -> bool:
        nonlocal runs
        fitness, metrics = _quiet_run(engine, genomes, worlds, params, schedule, n,
                                      stop_at_first_failure)
        runs += 1
        if np.all(fitness >= 1.0 - 1e-6):
            return True
        failures[n] = [protocol.FAIL_NAMES[int(c)] for c, f in zip(metrics["fail_code"], fitness)
                       if f < 1.0 - 1e-6 and int(c) != protocol.OK]  # not those stopped unfailed
        return False

    if sits_still(levels):
        return levels, runs, None
    if levels == 1 or not sits_still(1):
        return 0, runs, failures[1]
    lo, hi = 1, levels  # sits still after lo levels, not after hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if sits_still(mid):
            lo = mid
        else:
            hi = mid
    return lo, runs, failures[hi]


def _quiet_run(engine: CEngine, genomes, worlds, params, schedule, levels: int,
               stop_at_first_failure: bool = False):
    """The ladder with the drive on for levels 0..levels-1 and off after them (amplitude 0):
    a world sits still after ``levels`` where its F is 1 here."""
    amps = np.asarray(params.amplitudes, np.float64)
    quiet = params._replace(amplitudes=np.where(np.arange(len(amps)) < levels, amps, 0.0))
    return engine.evaluate(genomes, worlds, quiet, schedule, required=1,
                           stop_at_first_failure=stop_at_first_failure)


def world_holds(engine: CEngine, genomes, worlds, params, schedule, fitness, levels_passed,
                levels: int) -> np.ndarray:
    """``bool[worlds]``: the worlds that hold ``levels`` levels each on its own, given the
    first run's ``fitness`` and ``levels_passed``: at the full ladder its F is 1 (every level
    and the final hold); below it they survived the levels *and* sit still after them with the
    drive off (one more run: ``still_levels``' test, world by world). A world's first-run F
    alone would count a world that survives the pushes and then creeps off at rest."""
    n_levels = len(params.amplitudes)
    if levels <= 0:
        return np.ones(len(fitness), bool)
    if levels >= n_levels:
        return np.asarray(fitness) >= 1.0 - TOLERANCE
    still, _ = _quiet_run(engine, genomes, worlds, params, schedule, levels)
    return (np.asarray(levels_passed) >= levels) & (np.asarray(still) >= 1.0 - TOLERANCE)


def _first_run(engine: CEngine, scene: Scene, config, genome, key, seat_height_cm,
               stop_at_first_failure: bool):
    """A check's first run, the whole ladder and the final hold in every world of ``key``:
    (fitness, metrics, genomes, worlds, params, schedule)."""
    cfg = config.fitness
    schedule = protocol.make_schedule(engine.model.opt.timestep, cfg,
                                      final_hold_s=config.verify.final_hold_s)
    seat = scene.height_cm if seat_height_cm is None else float(seat_height_cm)
    params = protocol.params_from_config(scene.object, cfg, seat / 100.0)
    drawn = verification_worlds(scene, config, key)
    genomes = np.repeat(np.asarray(genome, np.float64)[None], len(drawn.floor_friction), axis=0)
    fitness, metrics = engine.evaluate(genomes, drawn, params, schedule, required=1,
                                       record_level_qpos=True,
                                       stop_at_first_failure=stop_at_first_failure)
    return fitness, metrics, genomes, drawn, params, schedule


def every_level_worlds(scene: Scene, config, genome, key, seat_height_cm: float | None = None,
                       nthread: int | None = None) -> list[bool]:
    """``bool[1 + n]``, nominal first: the worlds of ``key``'s check that each, on its own,
    hold every level and sit through the final hold (``world_holds`` at the full ladder),
    from the first run alone: no ``still_levels`` re-runs, which a world share of every
    level does not need (a run's screen: ``shares.screened``)."""
    engine = CEngine(scene, config.fitness, nthread=nthread)
    try:
        fitness, metrics, genomes, drawn, params, schedule = _first_run(
            engine, scene, config, genome, key, seat_height_cm, False)
        return world_holds(engine, genomes, drawn, params, schedule, fitness,
                           metrics["levels_passed"], len(params.amplitudes)).tolist()
    finally:
        engine.close()


def _run_check(engine: CEngine, scene: Scene, config, genome, key, seat_height_cm,
               stop_at_first_failure: bool, world_levels: int | None):
    """``verify``'s runs: (first run's fitness and metrics, levels every world survived,
    ``still_levels``' result, seconds left still after the verified levels, ``world_holds``'
    report or None)."""
    fitness, metrics, genomes, drawn, params, schedule = _first_run(
        engine, scene, config, genome, key, seat_height_cm, stop_at_first_failure)
    pushed = int(np.min(metrics["levels_passed"]))
    still = still_levels(engine, genomes, drawn, params, schedule, pushed,
                         stop_at_first_failure)
    holds = None if world_levels is None else {
        "levels": int(world_levels),
        "worlds": world_holds(engine, genomes, drawn, params, schedule, fitness,
                              metrics["levels_passed"], int(world_levels)).tolist()}
    # How long the robot was left still after level n's drive when the claim n + 1 failed.
    still_after_s = (schedule.total_steps - schedule.level_start(still[0])
                     - schedule.n_drive) * schedule.dt
    return fitness, metrics, pushed, still, still_after_s, holds


def verify(scene: Scene, config, genome, reported_fitness: float, key,
           seat_height_cm: float | None = None, nthread: int | None = None,
           stop_at_first_failure: bool = False, world_levels: int | None = None) -> dict:
    """Re-run one pose in plain MuJoCo on the nominal world and on held-out variation worlds,
    with a hold of ``config.verify.final_hold_s`` after the strongest level.

    With ``stop_at_first_failure`` every world stops once one fails (first run and still
    re-runs): the same verdict and ``verified_fitness`` (the worlds roll in lockstep, so all
    passed the levels before the first failure: the minimum is the same), at a fraction of a
    failing check's cost, but the per-world report covers only what ran (``stopped_early``,
    ``world_finished``): a world share needs every world run to its end.

    Args:
      config: a ``Config`` (fitness, variation ranges, verify).
      genome: ``[22]`` the pose; reported_fitness: the F the search reported for it.
      key: the held-out worlds' key (``verification_key``).
      world_levels: also report which worlds, each on its own, hold that many levels
        (``world_holds``: ``{"levels": n, "worlds": [bool]}``, nominal first; a world share).
    Returns:
      A JSON-ready dict: ``verified`` (the nominal world and every held-out world reach the
      reported F and sit still after it: ``still_levels``), the nominal world's F, levels,
      first failure and whether it sits at rest at the end, the held-out worlds survived,
      ``picture_qpos`` (the nominal world's state after its last survived level; or None).
    """
    if world_levels is not None and stop_at_first_failure:
        raise ValueError("world_levels needs every world run to its end")
    cfg = config.fitness
    engine = CEngine(scene, cfg, nthread=nthread)
    try:
        fitness, metrics, pushed, still, still_after_s, holds = _run_check(
            engine, scene, config, genome, key, seat_height_cm, stop_at_first_failure,
            world_levels)
    finally:
        engine.close()
    # What holds everywhere: the levels every world survives and then sits still after.
    verified_fitness = scoring.fitness_of_levels(still[0], cfg.num_levels)
    return {
        "engine": "mujoco-c float64",
        "verified": bool(verified_fitness >= reported_fitness - TOLERANCE),
        "reported_fitness": float(reported_fitness),
        "verified_fitness": verified_fitness,
        "verified_levels": still[0],
        "final_hold_s": float(config.verify.final_hold_s),
        # Levels every world survived with the drive on, and the ladder re-runs with the drive
        # off after fewer of them until every world sat still (more than verified_levels: the
        # pose crept off at rest after the pushes it survived).
        "pushed_levels": pushed, "still_reruns": still[1], "still_failures": still[2],
        "still_after_s": None if still[2] is None else round(still_after_s, 3),
        "stopped_early": bool(stop_at_first_failure and pushed < cfg.num_levels),
        "world_holds": holds,
        **_worlds_report(fitness, metrics, reported_fitness, cfg.num_levels),
    }


# Slack of an F comparison (float32 F against a float claim).
TOLERANCE = 1e-6


def _worlds_report(fitness, metrics, reported_fitness: float, num_levels: int) -> dict:
    """The JSON-ready per-world part of ``verify``'s report: the nominal world (row 0) and the
    held-out worlds, from the first run's fitness and metrics."""
    held = fitness[1:]
    progress = np.asarray(metrics["progress"], np.float64)
    margin = np.asarray(metrics["margin"], np.float64)
    level_margin = np.nan_to_num(np.asarray(metrics["level_margin"], np.float64), nan=-1.0)
    levels = np.asarray(metrics["levels_passed"], np.int64)
    passed = int(levels[0])
    picture = (metrics["level_qpos"][0, 0, passed - 1] if passed > 0 else None)
    code = int(metrics["fail_code"][0])
    time_s = float(metrics["fail_time_s"][0])
    return {
        "nominal": {"fitness": float(fitness[0]), "levels_passed": passed,
                    "progress": float(progress[0]), "margin": float(margin[0]),
                    "level_margin": [round(float(x), 5) for x in level_margin[0]],
                    "first_failure": protocol.FAIL_NAMES[code],
                    "first_failure_time_s": None if np.isnan(time_s) else round(time_s, 3),
                    "seated_at_rest_at_end": bool(passed == num_levels)},
        "held_out_worlds": len(held),
        "held_out_survived": int(np.sum(held >= reported_fitness - TOLERANCE)),
        "held_out_fitness": [float(f) for f in held],
        "held_out_progress": [float(f) for f in progress[1:]],
        "held_out_margin": [float(f) for f in margin[1:]],
        # Each world's weakest margin in each level (-1: the level was not survived).
        "held_out_level_margin": [[round(float(x), 5) for x in row] for row in level_margin[1:]],
        "held_out_levels_passed": [int(n) for n in levels[1:]],
        "held_out_first_failure": [protocol.FAIL_NAMES[int(c)]
                                   for c in metrics["fail_code"][1:]],
        # Each world, nominal first: ran to its end (failed, or held every level); False only
        # for a world stopped at another's first failure (``stop_at_first_failure``).
        "world_finished": world_finished(metrics["fail_code"], levels, num_levels).tolist(),
        "picture_qpos": None if picture is None else picture.tolist(),
    }


def world_finished(fail_code, levels_passed, num_levels: int) -> np.ndarray:
    """``bool[worlds]``: the worlds that ran to their end, failing or holding every level; a
    world stopped at another's first failure has neither a failure nor every level."""
    return ((np.asarray(fail_code) != protocol.OK)
            | (np.asarray(levels_passed) >= num_levels))


def seated_state(scene: Scene, config, genome, seat_height_cm: float | None = None,
                 settle: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(qpos, ctrl) of a pose placed seated in the nominal world, after the settle when
    ``settle`` (pictures)."""
    cfg = config.fitness
    engine = CEngine(scene, cfg, nthread=1)
    try:
        seat = scene.height_cm if seat_height_cm is None else float(seat_height_cm)
        params = protocol.params_from_config(scene.object, cfg, seat / 100.0)
        placement = engine.place(genome, np.zeros(2), params)
        m, d = engine.model, mujoco.MjData(engine.model)
        mujoco.mj_setState(m, d, placement.state, FULLPHYSICS)
        d.ctrl[:] = placement.ctrl
        if settle:
            mujoco.mj_step(m, d, nstep=engine.schedule.n_settle)
        return d.qpos.copy(), placement.ctrl
    finally:
        engine.close()
