"""Search strategies behind one interface: ``make_search(fitness_fn, cfg, delta, valid_fn)``.

Every strategy returns a ``ga.Search`` of jitted ``init / step / run`` over the same ``GAState``
(pure JAX on the device, scan-able, the same key the same run, one history row per
generation), so the CLI, checkpoints and history treat them alike. Each spends
``cfg.num_children`` evaluations a generation; the GA's initial set has ``population_size``
poses, the sampling strategies' (whose population is their last batch) ``num_children``:

- ``paper``: Algorithm 1 of the paper, ranking by F (``nao_mjx.ga``).
- ``graded``: the same GA ranking by the fitness's ``progress`` (``nao_mjx.ga``).
- ``random``: each generation, fresh random valid sitting poses that pass ``valid_fn``
  (placement only); the baseline every strategy is measured against.
- ``cmaes``: CMA-ES from evosax on ``progress``, in the box of valid sitting poses (each gene
  scaled to its joint range, both hip pitches up to -delta, HipYawPitch one gene), started at
  the mean of the initial set; samples outside the box are clipped and pay a small penalty.
  Like ``random``, it spends evaluations only on placeable poses: it draws
  ``init_oversample`` batches from its distribution and keeps the first placeable ones
  (placement-only checks, counted apart; resampling is CMA-ES's usual way with infeasible
  points).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from nao_mjx import genome as genome_lib
from nao_mjx import operators as ops
from nao_mjx.config import STRATEGIES, GAConfig
from nao_mjx.ga import (GAState, Search, finish, first_state, initial_set, make_ga, make_step,
                        race, scan_run, score_fn, with_best)
from nao_mjx.types import HISTORY_COLUMNS, FitnessFn, ValidFn

# The 21 free genes: RHipYawPitch follows LHipYawPitch (one motor).
FREE = np.array([i for i in range(genome_lib.NUM_GENES) if i != genome_lib.R_HIP_YAW_PITCH])
_HIP_PITCH = np.array([genome_lib.GENE_INDEX["LHipPitch"], genome_lib.GENE_INDEX["RHipPitch"]])
# Weight of the squared distance outside the box in CMA-ES's objective (progress is in [0, 1]).
BOX_PENALTY = 1.0


def make_search(fitness_fn: FitnessFn, cfg: GAConfig, sitting_delta_rad: float,
                valid_fn: ValidFn | None = None, start=None) -> Search:
    """The strategy ``cfg.strategy`` on ``fitness_fn`` (see the module docstring).

    ``start`` (``f32[22]``, CMA-ES only): continue from a known pose (a verified pose of a
    neighbouring height: continuation). G1 is that pose and samples around it
    (``cmaes_start_std`` of each gene's range), and the distribution starts there."""
    if start is not None and cfg.strategy != "cmaes":
        raise ValueError(f"a start pose needs the cmaes strategy, not {cfg.strategy!r}")
    if cfg.strategy in ("paper", "graded"):
        return make_ga(fitness_fn, cfg, sitting_delta_rad, valid_fn)
    if cfg.strategy == "random":
        return _random_search(fitness_fn, cfg, sitting_delta_rad, valid_fn)
    if cfg.strategy == "cmaes":
        return _cmaes(fitness_fn, cfg, sitting_delta_rad, valid_fn, start)
    raise ValueError(f"strategy must be one of {', '.join(STRATEGIES)}; got {cfg.strategy!r}")


def _random_search(fitness_fn, cfg: GAConfig, delta: float, valid_fn) -> Search:
    n = m = cfg.num_children
    rank = score_fn("random", cfg.objective, cfg.robust_margin)

    def init(key):
        key_init, key_eval, key_next = jax.random.split(key, 3)
        population, checks = initial_set(key_init, n, cfg.init_oversample, delta, valid_fn,
                                         cfg.symmetric)
        fitness, metrics = fitness_fn(population, key_eval)
        return first_state(population, fitness, metrics, rank(fitness, metrics), key_next,
                           checks, cfg)

    def sample(state: GAState) -> GAState:
        key, key_draw, key_eval = jax.random.split(state.key, 3)
        batch, checks = initial_set(key_draw, m, cfg.init_oversample, delta, valid_fn,
                                    cfg.symmetric)
        fitness, metrics = fitness_fn(batch, key_eval)
        score = rank(fitness, metrics)
        improved = with_best(state, batch, fitness, metrics, score)
        return finish(improved._replace(
            population=batch, fitness=fitness, score=score, generation=state.generation + 1,
            evaluations=state.evaluations + m, placement_checks=state.placement_checks + checks,
            key=key), cfg)

    step = make_step(sample, cfg)
    return Search(jax.jit(init), jax.jit(step), jax.jit(scan_run(step), static_argnums=1))


class Box(NamedTuple):
    """The unit box CMA-ES searches: coordinate i in [0, 1] sets gene ``genes[i]`` between
    ``lower[i]`` and ``upper[i]``; the other genes follow (RHipYawPitch its coupled twin, and
    for a symmetric box the right side its mirror image)."""

    lower: jax.Array  # f32[d] rad
    upper: jax.Array  # f32[d] rad
    genes: np.ndarray  # i32[d] the genes the coordinates set
    symmetric: bool


def box_bounds(delta: float, symmetric: bool = False) -> Box:
    """The box of valid sitting poses: 21 free genes, or the 11 of a symmetric pose (its left
    side and HipYawPitch, in ranges both sides can reach); hip pitches up to -delta."""
    genes = genome_lib.SYMMETRIC_SOURCE if symmetric else FREE
    lower = (genome_lib.SYMMETRIC_LOWER if symmetric else genome_lib.LOWER).astype(np.float32)
    upper = (genome_lib.SYMMETRIC_UPPER if symmetric else genome_lib.UPPER).astype(np.float32)
    upper = upper.copy()
    upper[_HIP_PITCH] = np.minimum(upper[_HIP_PITCH], -delta)
    return Box(jnp.asarray(lower[genes]), jnp.asarray(upper[genes]), genes, symmetric)


def to_genome(u, box: Box):
    """Unit-box coordinates ``[..., d]`` (clipped to [0, 1]) -> valid sitting genomes."""
    free = box.lower + jnp.clip(u, 0.0, 1.0) * (box.upper - box.lower)
    genome = jnp.zeros(u.shape[:-1] + (genome_lib.NUM_GENES,), free.dtype)
    genome = genome.at[..., box.genes].set(free)
    if box.symmetric:
        genome = genome_lib.symmetric_genome(free, jnp)
    return jax.vmap(ops.repair)(genome.reshape(-1, genome_lib.NUM_GENES)).reshape(genome.shape)


def from_genome(genome, box: Box):
    """Valid sitting genomes -> unit-box coordinates ``[..., d]`` (a symmetric box reads the
    left side)."""
    return (genome[..., box.genes] - box.lower) / (box.upper - box.lower)


def _cmaes(fitness_fn, cfg: GAConfig, delta: float, valid_fn, start=None) -> Search:
    from evosax.algorithms import CMA_ES

    m = cfg.num_children
    rank = score_fn("cmaes", cfg.objective, cfg.robust_margin)
    box = box_bounds(delta, cfg.symmetric)
    dim = len(box.genes)
    mix = cfg.num_mixed  # of the m poses a generation, fresh random ones; CMA-ES's: m - mix
    es = CMA_ES(population_size=m - mix, solution=jnp.zeros(dim, jnp.float32))
    params = es.default_params.replace(std_init=jnp.float32(cfg.cmaes_std_init))
    if start is not None:  # continuation: G1 and the distribution around the start pose
        start_u = jnp.clip(from_genome(jnp.asarray(start, jnp.float32), box), 0.0, 1.0)
        start_params = params.replace(std_init=jnp.float32(cfg.cmaes_start_std))
    shape = jax.eval_shape(es.init, jax.random.PRNGKey(0), jnp.zeros(dim), params)
    treedef = jax.tree.structure(shape)

    def pack(es_state, stall=0, fresh=False) -> dict:
        # Strong-typed leaves: evosax's init leaves some weak-typed, which would make the
        # second generation's step compile again. ``stall``: generations since the best
        # improved; ``fresh``: the next generation restarts from fresh random poses.
        leaves = {f"cma{i:02d}": jax.lax.convert_element_type(leaf, leaf.dtype)
                  for i, leaf in enumerate(jax.tree.leaves(es_state))}
        return {**leaves, "stall": jnp.asarray(stall, jnp.int32),
                "fresh": jnp.asarray(fresh, jnp.bool_)}

    def unpack(extra: dict):
        return jax.tree.unflatten(treedef, [extra[f"cma{i:02d}"]
                                            for i in range(treedef.num_leaves)])

    rounds = cfg.init_oversample if valid_fn is not None else 1
    low = jnp.finfo(jnp.float32).min

    def blank(key) -> GAState:
        """Generation 0: nothing drawn yet. The first ``step`` draws and scores G1, so one
        compiled program (and one compile of the fitness) serves G1 and every later
        generation; every leaf has the dtype and shape of a later state."""
        metrics = jax.eval_shape(fitness_fn, jnp.zeros((m, genome_lib.NUM_GENES)), key)[1]
        levels = metrics["survived"].shape[1] if "survived" in metrics else 0
        genome = jnp.zeros(genome_lib.NUM_GENES, jnp.float32)
        zero, none = jnp.float32(0.0), jnp.zeros((levels,), jnp.float32)
        es_state = es.init(jax.random.PRNGKey(0), jnp.full(dim, 0.5, jnp.float32), params)
        count = jnp.int32(0)
        return GAState(
            population=jnp.zeros((m, genome_lib.NUM_GENES), jnp.float32),
            fitness=jnp.zeros(m, jnp.float32), score=jnp.zeros(m, jnp.float32),
            best_genome=genome, best_fitness=zero, best_score=low, best_survived=none,
            generation=count, evaluations=count, placement_checks=count,
            previous={"genome": genome, "fitness": zero, "score": low, "survived": none},
            done=jnp.bool_(False), key=key,
            history=jnp.full((cfg.generations, len(HISTORY_COLUMNS)), jnp.nan, jnp.float32),
            extra=pack(es_state))

    def generation(state: GAState) -> GAState:
        # G1 (generation 0 -> 1), later generations and restarts in one program: all are
        # drawn, checked for placement and scored through the same shapes. ``first`` picks
        # G1's state; ``fresh`` (G1 or a restart) random poses and a distribution started at
        # their mean.
        first = state.generation == 0
        fresh = first | state.extra["fresh"]
        pick = lambda a, b: jax.tree.map(lambda x, y: jnp.where(first, x, y), a, b)  # noqa: E731

        def pick_fresh(a, b):
            return jax.tree.map(lambda x, y: jnp.where(fresh, x, y), a, b)

        key_init, key_eval0, key_es, key_next0 = jax.random.split(state.key, 4)
        key, key_ask, key_tell, key_eval, key_valid = jax.random.split(state.key, 5)
        key_draw, key_valid0 = jax.random.split(key_init)
        es_state = unpack(state.extra)
        draws = []
        for key_round in jax.random.split(key_ask, rounds):
            u_round, asked = es.ask(key_round, es_state, params)
            draws.append(u_round)
        es_state = asked  # ask only refreshes the decomposition: the same for every round
        u_asked = jnp.concatenate(draws)
        # G1: random valid sitting poses, as ``ga.initial_set`` draws them (with a start
        # pose: it and samples around it); a restart: random ones.
        fresh_draw = ops.random_sitting_poses(key_draw, rounds * m, delta, cfg.symmetric)
        if start is not None:
            noise = jax.random.normal(key_draw, (rounds * m, dim)) * cfg.cmaes_start_std
            around = to_genome(start_u + noise.at[0].set(0.0), box)
            fresh_draw = jnp.where(first, around, fresh_draw)
        later_draw = to_genome(u_asked, box)
        if mix:  # CMA-ES's rounds * (m - mix) samples, then rounds * mix fresh random poses
            later_draw = jnp.concatenate([later_draw, ops.random_sitting_poses(
                jax.random.fold_in(key_ask, 1), rounds * mix, delta, cfg.symmetric)])
        candidates = pick_fresh(fresh_draw, later_draw)
        checks = 0
        order = jnp.arange(m - mix)
        if rounds > 1:
            ok = valid_fn(candidates, pick(key_valid0, key_valid))
            checks = rounds * m
            # placeable first, in draw order: m - mix of CMA-ES's, mix of the fresh ones
            order = jnp.argsort(~ok[:rounds * (m - mix)], stable=True)[:m - mix]
            if mix:
                order = jnp.concatenate([order, rounds * (m - mix) + jnp.argsort(
                    ~ok[rounds * (m - mix):], stable=True)[:mix]])
        elif mix:
            order = jnp.concatenate([order, jnp.arange(mix) + m - mix])
        genomes = candidates[order]
        key_eval = pick(key_eval0, key_eval)
        fitness, metrics = fitness_fn(genomes, key_eval)
        score = rank(fitness, metrics)
        fitness, metrics, score, raced = race(fitness_fn, rank, genomes, fitness, metrics,
                                              score, jax.random.fold_in(key_eval, 1),
                                              cfg.race_top, cfg.race_repeats)
        # G1 starts the distribution at its mean (at the start pose, narrower, when given; a
        # restart at its fresh poses' mean); later batches are told to it.
        started = es.init(key_es, jnp.mean(from_genome(genomes, box), axis=0), params)
        if start is not None:
            started = jax.tree.map(lambda a, b: jnp.where(first, a, b),
                                   es.init(key_es, start_u, start_params), started)
        u = u_asked[order[:m - mix]]  # CMA-ES is told its own samples only
        outside = jnp.sum((u - jnp.clip(u, 0.0, 1.0)) ** 2, axis=-1)
        told, _ = es.tell(key_tell, u, -score[:m - mix] + BOX_PENALTY * outside, es_state,
                          params)
        if mix and cfg.cmaes_mix_jump:  # a fresh pose better than any so far: restart there
            lucky = m - mix + jnp.argmax(score[m - mix:])
            jump = score[lucky] > jnp.maximum(state.best_score, jnp.max(score[:m - mix]))
            there = es.init(key_es, jnp.clip(from_genome(genomes[lucky], box), 0.0, 1.0),
                            params.replace(std_init=jnp.float32(cfg.cmaes_start_std)))
            told = jax.tree.map(lambda a, b: jnp.where(jump, a, b), there, told)
        g1 = first_state(genomes, fitness, metrics, score, key_next0, checks, cfg,
                         pack(started))
        g1 = finish(g1._replace(evaluations=g1.evaluations + raced), cfg)
        improved = with_best(state, genomes, fitness, metrics, score)
        # Restart (``cmaes_restart_after`` generations without a new best): the next
        # generation draws fresh random poses; the best and the history carry on.
        stall = jnp.where((improved.best_score > state.best_score) | fresh, 0,
                          state.extra["stall"] + 1)
        restart = (cfg.cmaes_restart_after > 0) & (stall >= cfg.cmaes_restart_after)
        later = finish(improved._replace(
            population=genomes, fitness=fitness, score=score, generation=state.generation + 1,
            evaluations=state.evaluations + m + raced,
            placement_checks=state.placement_checks + checks,
            key=key, extra=pack(pick_fresh(started, told), stall, restart)), cfg)
        return pick(g1, later)

    step = jax.jit(make_step(generation, cfg))
    blank = jax.jit(blank)
    return Search(lambda key: step(blank(key))[0], step,
                  jax.jit(scan_run(make_step(generation, cfg)), static_argnums=1))
