"""The GA of Algorithm 1 on the device: a scan-able generation step over an immutable state.

``make_ga(fitness_fn, cfg, delta)`` closes over the (static) sizes and rates and returns a
``Search`` of jitted ``init(key) -> GAState``, ``step(state) -> (state, stats)`` and
``run(state, num) -> (state, stats[num])``; ``run`` is ``lax.scan`` over ``step``, and a
finished run (best >= target or the generation limit) passes through later steps unchanged, so
chunks never leave the device.

Two strategies share this code (``GAConfig.strategy``): ``paper``, the paper's Algorithm 1 as
published (tournaments, elites and resampling on F), and ``graded``, the same operators with
selection on the fitness's ``progress`` metric (a refinement of F that also ranks the poses F
scores equal, most of all the many at F = 0). ``nao_mjx.search`` builds the other strategies
with the same state and interface.
"""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from nao_mjx import operators as ops
from nao_mjx.config import GAConfig
from nao_mjx.types import FitnessFn, ValidFn


class GAState(NamedTuple):
    """Evolving data of every search strategy (a pytree; every field on the device)."""

    population: jax.Array  # f32[N, 22] G_t (the last batch for sampling strategies), rad
    fitness: jax.Array  # f32[N] F of the population
    score: jax.Array  # f32[N] what selection ranks (F for paper, progress otherwise)
    best_genome: jax.Array  # f32[22] best ever (by score)
    best_fitness: jax.Array  # f32[] its F
    best_score: jax.Array  # f32[] its score
    best_survived: jax.Array  # f32[L] 1/0 per level for the best ever (f32[0]: not reported)
    generation: jax.Array  # i32[] t (1 = the initial set)
    evaluations: jax.Array  # i32[] fitness evaluations so far
    placement_checks: jax.Array  # i32[] placement-only checks (valid_fn) so far
    previous: dict  # the best before the current one (genome, fitness, score, survived)
    done: jax.Array  # bool[] stop rule met
    key: jax.Array  # PRNG key for the next generation
    extra: dict  # strategy data (CMA-ES's distribution); {} for the GA


class Search(NamedTuple):
    """A strategy's jitted functions."""

    init: Callable  # (key) -> GAState
    step: Callable  # (state) -> (state, stats f32[7])
    run: Callable  # (state, num: static int) -> (state, stats f32[num, 7])


def stats_row(state: GAState) -> jax.Array:
    """f32[7] in ``HISTORY_COLUMNS`` order: generation; best, mean, min F of G_t;
    diversity (mean per-gene std, rad); evaluations so far; best F ever."""
    diversity = jnp.mean(jnp.std(state.population, axis=0))
    return jnp.stack([state.generation.astype(jnp.float32), jnp.max(state.fitness),
                      jnp.mean(state.fitness), jnp.min(state.fitness), diversity,
                      state.evaluations.astype(jnp.float32), state.best_fitness])


def score_fn(strategy: str, objective: str = "progress", robust_margin: float = 0.2):
    """``(fitness, metrics) -> f32[k]``: what a strategy ranks poses by.

    ``paper`` ranks by F. The others by ``progress`` (levels passed + the share of the next
    level survived, over L); with ``objective = "margin"`` by
    ``(levels + (share + margin) / 2) / L``: the time survived in the level that failed and the
    weakest margin of the levels passed (``scoring.level_margin``) count half each, so a
    level more always ranks higher, and among poses that pass the same levels the ones that
    passed them with room to spare rank higher (F = 1 poses too: ``1 + margin / 2L``); with
    ``"robust"`` a level counts only when it was passed with a margin of at least
    ``robust_margin`` (a search that asks more than the check, so that what it finds in K
    worlds holds in many): ``(counted levels + credit / 2 + room / 2) / L``, the credit being
    the next level's margin over ``robust_margin`` where it was passed narrowly, else the share
    of it survived, and the room the weakest margin of the counted levels. A fitness without
    these metrics is ranked by ``progress`` or F."""
    if strategy == "paper":
        return lambda fitness, metrics: fitness

    def progress(fitness, metrics):
        return metrics.get("progress", fitness)

    if objective == "progress":
        return progress

    def margin(fitness, metrics):
        if "margin" not in metrics or "levels_passed" not in metrics:
            return progress(fitness, metrics)
        num_levels = metrics["survived"].shape[-1]
        levels = metrics["levels_passed"].astype(jnp.float32) / num_levels
        within = progress(fitness, metrics) - levels  # the next level's share, over L
        return levels + 0.5 * within + 0.5 * metrics["margin"] / num_levels

    def robust(fitness, metrics):
        if "level_margin" not in metrics:
            return margin(fitness, metrics)
        xp = jnp if isinstance(fitness, jax.Array) else np
        survived = xp.asarray(metrics["survived"], bool)
        num_levels = survived.shape[-1]
        level_margin = xp.nan_to_num(xp.asarray(metrics["level_margin"], xp.float32), nan=-1.0)
        strong = survived & (level_margin >= robust_margin)
        n = xp.sum(xp.cumprod(strong.astype(xp.int32), axis=-1), axis=-1)
        levels = xp.asarray(metrics["levels_passed"])
        nxt = xp.minimum(n, num_levels - 1)
        narrow = xp.take_along_axis(level_margin, nxt[..., None], axis=-1)[..., 0]
        within = progress(fitness, metrics) * num_levels - levels  # share of the failed level
        credit = xp.where(n < levels, xp.clip(narrow / robust_margin, 0.0, 1.0), within)
        credit = xp.where(n >= num_levels, 0.0, credit)
        # The room the counted levels were passed with (the narrow ones are in the credit).
        counted = xp.arange(num_levels) < n[..., None]
        room = xp.where(n > 0, xp.min(xp.where(counted, level_margin, 1.0), axis=-1), 0.0)
        return ((n + 0.5 * credit + 0.5 * room) / num_levels).astype(xp.float32)

    return margin if objective == "margin" else robust


def survived_of(metrics, index) -> jax.Array:
    """The per-level survival of pose ``index`` (f32[L]; f32[0] when not reported)."""
    if "survived" not in metrics:
        return jnp.zeros((0,), jnp.float32)
    return metrics["survived"][index].astype(jnp.float32)


def race(fitness_fn: FitnessFn, rank, genomes, fitness, metrics, score, key, top: int,
         repeats: int):
    """Racing over worlds: the ``top`` poses by score are scored again on ``repeats`` more
    sets of K fresh worlds (``key``), and keep the worst of every set they met (F, score and
    survival: what holds in all of them), so the ranking at the top, where selection looks,
    is robustness rather than luck in K worlds. Returns (fitness, metrics, score, extra
    evaluations); ``top = 0`` changes nothing."""
    if top <= 0 or repeats <= 0:
        return fitness, metrics, score, 0
    top = min(top, genomes.shape[0])
    best = jnp.argsort(-score, stable=True)[:top]
    again = jnp.tile(genomes[best], (repeats, 1))
    f2, m2 = fitness_fn(again, key)
    s2 = rank(f2, m2).reshape(repeats, top)
    fitness = fitness.at[best].set(jnp.minimum(fitness[best],
                                               jnp.min(f2.reshape(repeats, top), axis=0)))
    score = score.at[best].set(jnp.minimum(score[best], jnp.min(s2, axis=0)))
    if "survived" in metrics:
        held = jnp.all(m2["survived"].reshape((repeats, top) + m2["survived"].shape[1:]),
                       axis=0)
        metrics = {**metrics, "survived": metrics["survived"].at[best].set(
            metrics["survived"][best] & held)}
    return fitness, metrics, score, top * repeats


def initial_set(key, n: int, oversample: int, delta: float, valid_fn: ValidFn | None,
                symmetric: bool = False):
    """G1: the first ``n`` of ``oversample x n`` random sitting poses (left-right symmetric
    ones with ``symmetric``) that pass ``valid_fn`` (in draw order; invalid ones fill a
    shortfall). Returns (poses f32[n, 22], checks)."""
    key_draw, key_valid = jax.random.split(key)
    oversample = oversample if valid_fn is not None else 1
    candidates = ops.random_sitting_poses(key_draw, n * oversample, delta, symmetric)
    if oversample == 1:
        return candidates, 0
    ok = valid_fn(candidates, key_valid)
    # Valid candidates first, in draw order (stable); invalid ones fill any shortfall.
    return candidates[jnp.argsort(~ok, stable=True)[:n]], n * oversample


def finish(state: GAState, cfg: GAConfig) -> GAState:
    """Apply the stop rule."""
    done = (state.best_fitness >= cfg.target_fitness) | (state.generation >= cfg.generations)
    return state._replace(done=done)


def first_state(population, fitness, metrics, score, key, checks, cfg: GAConfig,
                extra=None) -> GAState:
    """The state after G1 was evaluated."""
    best = jnp.argmax(score)
    survived = survived_of(metrics, best)
    # The runner-up of G1 stands behind the best (none, at the lowest score, for one pose).
    second = jnp.argsort(-score, stable=True)[min(1, score.shape[0] - 1)]
    previous = {"genome": population[second], "fitness": fitness[second],
                "score": jnp.where(score.shape[0] > 1, score[second],
                                   jnp.finfo(jnp.float32).min),
                "survived": survived_of(metrics, second)}
    return finish(GAState(population, fitness, score, population[best], fitness[best],
                          score[best], survived, jnp.int32(1),
                          jnp.int32(population.shape[0]), jnp.int32(checks), previous,
                          jnp.bool_(False), key, extra or {}), cfg)


def with_best(state: GAState, genomes, fitness, metrics, score) -> GAState:
    """Keep the best ever (by score; F consistent with it) over a freshly scored batch."""
    best = jnp.argmax(score)
    better = score[best] > state.best_score
    held = {"genome": state.best_genome, "fitness": state.best_fitness,
            "score": state.best_score, "survived": state.best_survived}
    return state._replace(
        previous=jax.tree.map(lambda a, b: jnp.where(better, a, b), held, state.previous),
        best_genome=jnp.where(better, genomes[best], state.best_genome),
        best_fitness=jnp.where(better, fitness[best], state.best_fitness),
        best_score=jnp.where(better, score[best], state.best_score),
        best_survived=jnp.where(better, survived_of(metrics, best), state.best_survived))


def reject_best(state: GAState, fitness, score, levels_passed, cfg: GAConfig) -> GAState:
    """The best pose held less than it claimed in an independent check (``nao_mjx.loop``'s
    MuJoCo C check on held-out worlds): it keeps ``fitness``, ``score`` and ``levels_passed``
    (in a row), what held in every world of that check (never more than before), or the best
    before it comes back where that scores higher; the search goes on unless the generations
    are spent."""
    levels = jnp.arange(state.best_survived.shape[0]) < levels_passed
    demoted = {"genome": state.best_genome,
               "fitness": jnp.minimum(state.best_fitness, jnp.float32(fitness)),
               "score": jnp.minimum(state.best_score, jnp.float32(score)),
               "survived": jnp.minimum(state.best_survived, levels.astype(jnp.float32))}
    back = state.previous["score"] > demoted["score"]
    # The two swap places when the one before comes back, so that ``previous`` is always the
    # other pose: a second rejection cannot bring back the same pose twice.
    kept = jax.tree.map(lambda a, b: jnp.where(back, a, b), state.previous, demoted)
    other = jax.tree.map(lambda a, b: jnp.where(back, a, b), demoted, state.previous)
    state = state._replace(best_genome=kept["genome"], best_fitness=kept["fitness"],
                           best_score=kept["score"], best_survived=kept["survived"],
                           previous=other)
    return finish(state, cfg)


def scan_run(step):
    """``run(state, num)``: ``num`` steps under ``lax.scan``."""
    def run(state: GAState, num_generations: int):
        return jax.lax.scan(lambda s, _: step(s), state, None, length=num_generations)
    return run


# Compile options of a search over a fitness that calls MuJoCo C back on the host
# (``engine == "c"``). JAX's persistent cache keeps no program with a host callback (the
# callback is baked into it), so every such run compiles its search again, and the program's
# own arithmetic is small beside the C physics it calls: XLA's backend optimisation costs
# seconds there and buys nothing. Level 0 compiles the cpu preset's CMA-ES step in 2.8 s
# instead of 7.9 s, a generation as fast (NOTES, Throughput).
HOST_FITNESS_COMPILE = {"xla_backend_optimization_level": 0}


def jit_for(fitness_fn: FitnessFn) -> Callable:
    """``jax.jit`` for a search's functions over ``fitness_fn``; where it runs on the host,
    ``host_jit``."""
    return host_jit if getattr(fitness_fn, "engine", None) == "c" else jax.jit


def host_jit(fn: Callable, **kw) -> Callable:
    """``jax.jit(fn, **kw)`` compiled with ``HOST_FITNESS_COMPILE`` where it is called at the
    top level. Called inside another trace (``jax.eval_shape`` of a search's ``init``, for a
    checkpoint's template; another ``jit``), where JAX refuses compiler options on a nested
    jit, it is the plain jit, which that trace inlines."""
    top = jax.jit(fn, compiler_options=HOST_FITNESS_COMPILE, **kw)
    inner = jax.jit(fn, **kw)

    @functools.wraps(fn)
    def call(*args):
        traced = any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(args))
        return (inner if traced else top)(*args)

    call.lower = top.lower
    return call


def make_step(breed):
    """``step(state)``: ``breed`` unless done (a finished state passes through unchanged);
    returns (state, its ``stats_row``: the generation's history row)."""
    def step(state: GAState):
        new = jax.lax.cond(state.done, lambda s: s, breed, state)
        return new, stats_row(new)
    return step


def make_ga(fitness_fn: FitnessFn, cfg: GAConfig, sitting_delta_rad: float,
            valid_fn: ValidFn | None = None) -> Search:
    """The GA (``cfg.strategy``: ``paper`` or ``graded``) for one fitness function and config.

    Args:
      fitness_fn: ``(genomes f32[k, 22], key) -> (fitness f32[k], metrics)``, maximised;
        a ``survived`` metric (bool[k, L]) is kept for the best genome (``best_survived``), so
        its per-level result needs no second evaluation; ``graded`` ranks by the ``progress``
        metric (by F where there is none).
      cfg: sizes, rates, strategy and the stop rule.
      sitting_delta_rad: delta; initial poses have both hip pitches flexed past it.
      valid_fn: optional ``(genomes, key) -> bool[k]`` used by ``init`` when
        ``cfg.init_oversample > 1``: of ``init_oversample x N`` random sitting poses, the first
        N that pass it form G1 (the fitness's ``placeable``: poses whose seat can rest on the
        object). With None, or an oversample of 1, G1 is N plain random sitting poses.
    """
    if cfg.strategy not in ("paper", "graded"):
        raise ValueError(f"make_ga runs the paper and graded strategies, not {cfg.strategy!r}")
    n, m, e = cfg.population_size, cfg.num_children, cfg.num_elites
    max_delta = float(np.deg2rad(cfg.mutation_max_deg))
    rank = score_fn(cfg.strategy, cfg.objective, cfg.robust_margin)

    def init(key: jax.Array) -> GAState:
        key_init, key_eval, key_next = jax.random.split(key, 3)
        population, checks = initial_set(key_init, n, cfg.init_oversample, sitting_delta_rad,
                                         valid_fn)
        fitness, metrics = fitness_fn(population, key_eval)
        score = rank(fitness, metrics)
        return first_state(population, fitness, metrics, score, key_next, checks, cfg)

    def breed(state: GAState) -> GAState:
        key, key_sel, key_cross, key_mut, key_eval, key_res = jax.random.split(state.key, 6)
        parents = jax.vmap(ops.tournament, in_axes=(0, None))(
            jax.random.split(key_sel, 2 * m), state.score).reshape(m, 2)
        children = jax.vmap(ops.block_crossover, in_axes=(0, 0, 0, None))(
            jax.random.split(key_cross, m), state.population[parents[:, 0]],
            state.population[parents[:, 1]], cfg.cross_rate)
        children = jax.vmap(ops.mutate, in_axes=(0, 0, None, None))(
            jax.random.split(key_mut, m), children, cfg.mut_rate, max_delta)
        children = jax.vmap(ops.repair)(children)
        child_fitness, child_metrics = fitness_fn(children, key_eval)
        child_score = rank(child_fitness, child_metrics)
        keep = ops.elites(state.score, e)
        chosen = ops.residual_resample(key_res, child_score, n - e)
        improved = with_best(state, children, child_fitness, child_metrics, child_score)
        return finish(improved._replace(
            population=jnp.concatenate([state.population[keep], children[chosen]]),
            fitness=jnp.concatenate([state.fitness[keep], child_fitness[chosen]]),
            score=jnp.concatenate([state.score[keep], child_score[chosen]]),
            generation=state.generation + 1, evaluations=state.evaluations + m, key=key), cfg)

    step = make_step(breed)
    jit = jit_for(fitness_fn)
    return Search(jit(init), jit(step), jit(scan_run(step), static_argnums=1))
