"""The fitness F(p) (paper §V-A) as a jitted, batched MJX function. F is maximised.

``make_fitness_fn(scene, config)`` returns ``fitness_fn(genomes f32[pop, 22], key) ->
(fitness f32[pop], metrics)``: every (genome, level) pair of the population is its own world of
one batched simulation (pop x num_levels worlds), with no host round trip.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from nao_mjx import protocol
from nao_mjx.config import Config, FitnessConfig
from nao_mjx.rollout import LadderParams, SeatedLadder, params_from_config
from nao_mjx.scene import Scene

FitnessFn = Callable[[jax.Array, jax.Array], tuple[jax.Array, dict]]

METRIC_DOC = {
    "levels_passed": "i32[pop] levels survived in a row from level 0 (F = (n-1)/(L-1))",
    "survived": "bool[pop, L] each level's rollout survived",
    "min_head_height_m": "f32[pop, L] lowest head-top height over the rollout",
    "max_hip_object_m": "f32[pop, L] largest hips-to-object-surface distance",
    "min_hip_floor_m": "f32[pop, L] lowest hips height above the floor",
    "is_sitting": "bool[pop] both hip pitches flexed past delta",
    "placed": "bool[pop] placement needed no excess lift or penetration",
    "lift_m": "f32[pop] lift applied to keep the feet out of the floor",
    "penetration_m": "f32[pop] deepest limb penetration into the object at placement",
    "unstable": "bool[pop] some level's rollout went non-finite (scored 0)",
}


def _fitness_config(config: Config | FitnessConfig | None) -> FitnessConfig:
    if config is None:
        return FitnessConfig()
    return config.fitness if isinstance(config, Config) else config


def world_map_fn(batching: str = "auto"):
    """``map_fn(fn, params, xs)``: apply ``fn(params, *x)`` to every world ``x`` of ``xs`` by
    ``vmap`` (accelerators) or ``lax.map`` (CPU; see NOTES.md, "XLA:CPU deadlock").

    On XLA:CPU (jaxlib 0.10.2, 2 cores) a vmapped MJX step can deadlock: MJX's implicit
    integrator and Newton solver each call a batched LAPACK Cholesky, XLA runs the two
    concurrently, and each parks one of the pool's two threads waiting for its own sub-tasks.
    Unbatched Cholesky runs inline, so on the CPU worlds go one after another under lax.map.
    """
    if batching == "auto":
        batching = "map" if jax.default_backend() == "cpu" else "vmap"
    if batching == "vmap":
        return lambda fn, params, xs: jax.vmap(fn, in_axes=(None, 0, 0))(params, *xs)
    if batching == "map":
        return lambda fn, params, xs: jax.lax.map(lambda x: fn(params, *x), xs)
    raise ValueError(f"batching must be auto, vmap or map; got {batching!r}")


def make_evaluate(scene: Scene, config: Config | FitnessConfig | None = None,
                  batching: str = "auto", seat_height_cm: float | None = None, mesh=None):
    """The un-jitted evaluator and its default parameters, for sweeps over ``LadderParams``.

    Args:
      seat_height_cm: the discovered height that places the poses (the scene's true height
        when None).
      batching: ``auto`` (vmap on accelerators, lax.map on the CPU), ``vmap`` or ``map``.
      mesh: a ``nao_mjx.sharding.population_mesh``: the population is split over its devices.
    Returns:
      (``evaluate(params, genomes, key) -> (fitness, metrics)``, default ``LadderParams``).
    """
    cfg = _fitness_config(config)
    ladder = SeatedLadder(scene, cfg)
    num_levels = cfg.num_levels
    world_map = world_map_fn(batching)

    def evaluate_keys(params: LadderParams, genomes: jax.Array, keys: jax.Array):
        pop = genomes.shape[0]
        data, info = world_map(ladder.place, params, (genomes, keys))
        # (genome, level) worlds: genome-major, so reshape(pop, L) recovers the table.
        worlds = jax.tree.map(lambda x: jnp.repeat(x, num_levels, axis=0), data)
        amplitudes = jnp.tile(params.amplitudes, pop)
        stats = world_map(ladder.rollout, params, (worlds, amplitudes))
        stats = jax.tree.map(lambda x: x.reshape(pop, num_levels), stats)
        survived = ladder.survived(params, stats)
        unstable = ~jnp.all(stats["finite"], axis=-1)
        valid = info["is_sitting"] & info["placed"] & ~unstable
        fitness, run = protocol.fitness_from_levels(survived, valid, jnp)
        metrics = {"levels_passed": run, "survived": survived,
                   "min_head_height_m": stats["min_head_height_m"],
                   "max_hip_object_m": stats["max_hip_object_m"],
                   "min_hip_floor_m": stats["min_hip_floor_m"], "unstable": unstable, **info}
        return fitness, metrics

    def placeable_keys(params: LadderParams, genomes: jax.Array, keys: jax.Array):
        _, info = world_map(ladder.place, params, (genomes, keys))
        return info["is_sitting"] & info["placed"]

    if mesh is not None:
        from nao_mjx import sharding

        evaluate_keys = sharding.over_population(evaluate_keys, mesh)
        placeable_keys = sharding.over_population(placeable_keys, mesh)

    def evaluate(params: LadderParams, genomes: jax.Array, key: jax.Array):
        # One key per genome, split before any sharding: results do not depend on devices.
        return evaluate_keys(params, genomes, jax.random.split(key, genomes.shape[0]))

    def placeable(params: LadderParams, genomes: jax.Array, key: jax.Array):
        """bool[pop]: sitting and placeable (placement only, no rollout)."""
        return placeable_keys(params, genomes, jax.random.split(key, genomes.shape[0]))

    evaluate.placeable = placeable
    return evaluate, params_from_config(scene, cfg, seat_height_cm)


def make_fitness_fn(scene: Scene, config: Config | FitnessConfig | None = None,
                    batching: str = "auto", seat_height_cm: float | None = None,
                    mesh=None) -> FitnessFn:
    """Build the jitted fitness for a scene (maximised; F in {0, 1/(L-1), ..., 1}).

    Args:
      scene: a box or ball ``Scene`` (the physical world, with the object's true height).
      config: a ``Config`` or its ``FitnessConfig`` section; defaults when None.
      batching: ``auto`` (vmap on accelerators, lax.map on the CPU), ``vmap`` or ``map``.
      seat_height_cm: where placement puts the object's top: the height found by
        ``nao_mjx.discover`` (the scene's true height when None).
      mesh: split the population over a ``nao_mjx.sharding.population_mesh`` (one device
        when None).
    Returns:
      ``fitness_fn(genomes f32[pop, 22] rad, key) -> (fitness f32[pop], metrics)``; metric
      names and shapes in ``METRIC_DOC``. Each new ``pop`` compiles once. The protocol numbers
      are a traced argument of the jitted ``fitness_fn.evaluate(params, genomes, key)``, so
      ``fitness_fn.evaluate`` with other ``LadderParams`` (``fitness_fn.params._replace(...)``)
      reuses the same executable. Inside another ``jax.jit`` (the GA step) it simply inlines.
      ``fitness_fn.placeable(genomes, key) -> bool[pop]`` runs the placement alone (sitting
      and placeable), for the GA's initial set.
    """
    evaluate, params = make_evaluate(scene, config, batching, seat_height_cm, mesh)
    evaluate_jit = jax.jit(evaluate)
    placeable_jit = jax.jit(evaluate.placeable)

    def fitness_fn(genomes: jax.Array, key: jax.Array):
        return evaluate_jit(params, genomes, key)

    def placeable(genomes: jax.Array, key: jax.Array):
        return placeable_jit(params, genomes, key)

    fitness_fn.placeable = placeable
    fitness_fn.evaluate = evaluate_jit
    fitness_fn.params = params
    fitness_fn.num_levels = params.amplitudes.shape[0]
    return fitness_fn
