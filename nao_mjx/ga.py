"""The GA of Algorithm 1 on the device: a scan-able generation step over an immutable state.

``make_ga(fitness_fn, cfg)`` closes over the (static) sizes and rates and returns jitted
``init(key) -> GAState``, ``step(state) -> (state, stats)`` and ``run(state, num) -> (state,
stats[num])``; ``run`` is ``lax.scan`` over ``step``, and a finished run (best >= target or the
generation limit) passes through later steps unchanged, so chunks never leave the device.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from nao_mjx import operators as ops
from nao_mjx.config import GAConfig

FitnessFn = Callable[[jax.Array, jax.Array], tuple[jax.Array, dict]]


class GAState(NamedTuple):
    """Evolving data (a pytree; every field on the device)."""

    population: jax.Array  # f32[N, 22] G_t, radians
    fitness: jax.Array  # f32[N]
    best_genome: jax.Array  # f32[22] best ever
    best_fitness: jax.Array  # f32[]
    best_survived: jax.Array  # f32[L] 1/0 per level for the best ever (f32[0]: not reported)
    generation: jax.Array  # i32[] t (1 = the initial set)
    evaluations: jax.Array  # i32[] fitness evaluations so far
    done: jax.Array  # bool[] stop rule met
    key: jax.Array  # PRNG key for the next generation
    history: jax.Array  # f32[generations, 7] STAT_NAMES per generation (row t-1), NaN ahead


STAT_NAMES = ("generation", "best", "mean", "min", "diversity", "evaluations", "best_ever")


def _stats(state: GAState) -> jax.Array:
    """f32[7]: generation; best, mean, min fitness of G_t; diversity (mean per-gene std, rad);
    evaluations so far; best fitness ever (a child that is not resampled still counts)."""
    diversity = jnp.mean(jnp.std(state.population, axis=0))
    return jnp.stack([state.generation.astype(jnp.float32), jnp.max(state.fitness),
                      jnp.mean(state.fitness), jnp.min(state.fitness), diversity,
                      state.evaluations.astype(jnp.float32), state.best_fitness])


ValidFn = Callable[[jax.Array, jax.Array], jax.Array]


def make_ga(fitness_fn: FitnessFn, cfg: GAConfig, sitting_delta_rad: float,
            valid_fn: ValidFn | None = None):
    """Jitted ``init``, ``step`` and ``run`` for one fitness function and GA config.

    Args:
      fitness_fn: ``(genomes f32[k, 22], key) -> (fitness f32[k], metrics)``, maximised;
        a ``survived`` metric (bool[k, L]) is kept for the best genome (``best_survived``),
        so its per-level result needs no second evaluation.
      cfg: sizes, rates and the stop rule.
      sitting_delta_rad: delta; initial poses have both hip pitches flexed past it.
      valid_fn: optional ``(genomes, key) -> bool[k]`` used by ``init`` when
        ``cfg.init_oversample > 1``: of ``init_oversample x N`` random sitting poses, the first
        N that pass it form G1 (the fitness's ``placeable``: poses whose hips can rest on the
        object). With None, or an oversample of 1, G1 is N plain random sitting poses.
    """
    n, m, e = cfg.population_size, cfg.num_children, cfg.num_elites
    max_delta = float(np.deg2rad(cfg.mutation_max_deg))
    oversample = cfg.init_oversample if valid_fn is not None else 1

    def finish(state: GAState) -> GAState:
        done = (state.best_fitness >= cfg.target_fitness) | (state.generation >= cfg.generations)
        state = state._replace(done=done)
        row = jnp.clip(state.generation - 1, 0, cfg.generations - 1)
        return state._replace(history=state.history.at[row].set(_stats(state)))

    def initial_set(key: jax.Array) -> jax.Array:
        key_draw, key_valid = jax.random.split(key)
        candidates = ops.random_sitting_poses(key_draw, n * oversample, sitting_delta_rad)
        if oversample == 1:
            return candidates
        ok = valid_fn(candidates, key_valid)
        # Valid candidates first, in draw order (stable); invalid ones fill any shortfall.
        return candidates[jnp.argsort(~ok, stable=True)[:n]]

    def survived_of(metrics, index):
        if "survived" not in metrics:
            return jnp.zeros((0,), jnp.float32)
        return metrics["survived"][index].astype(jnp.float32)

    def init(key: jax.Array) -> GAState:
        key_init, key_eval, key_next = jax.random.split(key, 3)
        population = initial_set(key_init)
        fitness, metrics = fitness_fn(population, key_eval)
        best = jnp.argmax(fitness)
        history = jnp.full((cfg.generations, len(STAT_NAMES)), jnp.nan, jnp.float32)
        return finish(GAState(population, fitness, population[best], fitness[best],
                              survived_of(metrics, best), jnp.int32(1), jnp.int32(n),
                              jnp.bool_(False), key_next, history))

    def breed(state: GAState) -> GAState:
        key, key_sel, key_cross, key_mut, key_eval, key_res = jax.random.split(state.key, 6)
        parents = jax.vmap(ops.tournament, in_axes=(0, None))(
            jax.random.split(key_sel, 2 * m), state.fitness).reshape(m, 2)
        children = jax.vmap(ops.block_crossover, in_axes=(0, 0, 0, None))(
            jax.random.split(key_cross, m), state.population[parents[:, 0]],
            state.population[parents[:, 1]], cfg.cross_rate)
        children = jax.vmap(ops.mutate, in_axes=(0, 0, None, None))(
            jax.random.split(key_mut, m), children, cfg.mut_rate, max_delta)
        children = jax.vmap(ops.repair)(children)
        child_fitness, child_metrics = fitness_fn(children, key_eval)
        keep = ops.elites(state.fitness, e)
        chosen = ops.residual_resample(key_res, child_fitness, n - e)
        population = jnp.concatenate([state.population[keep], children[chosen]])
        fitness = jnp.concatenate([state.fitness[keep], child_fitness[chosen]])
        best = jnp.argmax(child_fitness)
        better = child_fitness[best] > state.best_fitness
        return finish(GAState(
            population, fitness,
            jnp.where(better, children[best], state.best_genome),
            jnp.where(better, child_fitness[best], state.best_fitness),
            jnp.where(better, survived_of(child_metrics, best), state.best_survived),
            state.generation + 1, state.evaluations + m, state.done, key, state.history))

    def step(state: GAState):
        new = jax.lax.cond(state.done, lambda s: s, breed, state)
        return new, new.history[jnp.clip(new.generation - 1, 0, cfg.generations - 1)]

    def run(state: GAState, num_generations: int):
        return jax.lax.scan(lambda s, _: step(s), state, None, length=num_generations)

    return jax.jit(init), jax.jit(step), jax.jit(run, static_argnums=1)
