"""The ``cmaes`` strategy: CMA-ES from evosax in the unit box of valid sitting poses.

Each gene is scaled to its joint range (both hip pitches up to -delta, HipYawPitch one gene;
a symmetric box: the 11 genes of a left side and HipYawPitch), the distribution started at
the mean of the initial set (or at a start pose: continuation); samples outside the box are
clipped and pay a small penalty. It spends evaluations only on placeable poses: it draws
``init_oversample`` batches and keeps the first placeable ones (placement-only checks,
counted apart). ``cmaes_mix`` of every generation are fresh random poses, not told to CMA-ES
(with ``cmaes_mix_jump`` a fresh pose that beats every pose so far restarts the distribution
there); ``cmaes_restart_after`` generations without a new best restart it from fresh random
poses. G1 and every later generation are one compiled program (``_generation``).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from nao_mjx import genome as genome_lib
from nao_mjx import operators as ops
from nao_mjx.config import GAConfig
from nao_mjx.ga import (GAState, Search, finish, first_state, jit_for, make_step, race,
                        scan_run, score_fn, with_best)

# The 21 free genes: RHipYawPitch follows LHipYawPitch (one motor).
FREE = np.array([i for i in range(genome_lib.NUM_GENES) if i != genome_lib.R_HIP_YAW_PITCH])
_HIP_PITCH = genome_lib.HIP_PITCH
# Weight of the squared distance outside the box in CMA-ES's objective (progress is in [0, 1]).
BOX_PENALTY = 1.0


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


class _Setup(NamedTuple):
    """What every generation of one CMA-ES search shares (static: closed over by the jit)."""

    cfg: GAConfig
    delta: float
    fitness_fn: Callable
    valid_fn: Callable | None
    rank: Callable
    es: object  # evosax CMA_ES over the CMA-ES share of a generation
    params: object
    box: Box
    m: int  # poses a generation
    mix: int  # of them fresh random ones (CMA-ES's: m - mix)
    rounds: int  # batches drawn a generation, the first placeable kept
    start_u: object  # the start pose in the box (None: no start)
    start_params: object


def make_cmaes(fitness_fn, cfg: GAConfig, delta: float, valid_fn=None, start=None) -> Search:
    """The ``cmaes`` strategy's ``Search`` (module docstring); ``start`` ``f32[22]``: G1 is
    that pose and samples around it, and the distribution starts there."""
    from evosax.algorithms import CMA_ES

    box = box_bounds(delta, cfg.symmetric)
    dim = len(box.genes)
    mix = cfg.num_mixed
    es = CMA_ES(population_size=cfg.num_children - mix, solution=jnp.zeros(dim, jnp.float32))
    params = es.default_params.replace(std_init=jnp.float32(cfg.cmaes_std_init))
    start_u = start_params = None
    if start is not None:  # continuation: G1 and the distribution around the start pose
        start_u = jnp.clip(from_genome(jnp.asarray(start, jnp.float32), box), 0.0, 1.0)
        start_params = params.replace(std_init=jnp.float32(cfg.cmaes_start_std))
    c = _Setup(cfg, delta, fitness_fn, valid_fn, score_fn("cmaes", cfg.objective,
                                                          cfg.robust_margin),
               es, params, box, cfg.num_children, mix,
               cfg.init_oversample if valid_fn is not None else 1, start_u, start_params)
    jit = jit_for(fitness_fn)
    step = jit(make_step(lambda state: _generation(c, state)))
    blank = jit(lambda key: _blank(c, key))
    return Search(lambda key: step(blank(key))[0], step,
                  jit(scan_run(make_step(lambda state: _generation(c, state))),
                      static_argnums=1))


def _pack(es_state, stall=0, fresh=False) -> dict:
    """``GAState.extra``: evosax's own CMA-ES state (``es``, its pytree as it is; orbax saves
    and restores it), ``stall`` (generations since the best improved) and ``fresh`` (the next
    generation restarts from fresh random poses). Strong-typed leaves: evosax's init leaves
    some weak-typed, which would make the second generation's step compile again."""
    es_state = jax.tree.map(lambda leaf: jax.lax.convert_element_type(leaf, leaf.dtype),
                            es_state)
    return {"es": es_state, "stall": jnp.asarray(stall, jnp.int32),
            "fresh": jnp.asarray(fresh, jnp.bool_)}


def _blank(c: _Setup, key) -> GAState:
    """Generation 0: nothing drawn yet. The first ``step`` draws and scores G1, so one
    compiled program (and one compile of the fitness) serves G1 and every later generation;
    every leaf has the dtype and shape of a later state."""
    m, low = c.m, jnp.finfo(jnp.float32).min
    metrics = jax.eval_shape(c.fitness_fn, jnp.zeros((m, genome_lib.NUM_GENES)), key)[1]
    levels = metrics["survived"].shape[1] if "survived" in metrics else 0
    genome = jnp.zeros(genome_lib.NUM_GENES, jnp.float32)
    zero, none = jnp.float32(0.0), jnp.zeros((levels,), jnp.float32)
    es_state = c.es.init(jax.random.PRNGKey(0), jnp.full(len(c.box.genes), 0.5, jnp.float32),
                         c.params)
    count = jnp.int32(0)
    return GAState(
        population=jnp.zeros((m, genome_lib.NUM_GENES), jnp.float32),
        fitness=jnp.zeros(m, jnp.float32), score=jnp.zeros(m, jnp.float32),
        best_genome=genome, best_fitness=zero, best_score=low, best_survived=none,
        generation=count, evaluations=count, placement_checks=count,
        previous={"genome": genome, "fitness": zero, "score": low, "survived": none},
        done=jnp.bool_(False), key=key, extra=_pack(es_state))


def _where(flag, a, b):
    return jax.tree.map(lambda x, y: jnp.where(flag, x, y), a, b)


def _draw(c: _Setup, es_state, first, fresh, key_draw, key_ask):
    """This generation's candidates ``[rounds * m, 22]``: G1's random valid sitting poses (as
    ``ga.initial_set`` draws them; with a start pose: it and samples around it), a restart's
    random ones, or CMA-ES's ``rounds * (m - mix)`` samples then ``rounds * mix`` fresh
    random poses. Returns (candidates, CMA-ES's samples in the box, its state after ask)."""
    cfg, m, mix, box = c.cfg, c.m, c.mix, c.box
    draws = []
    for key_round in jax.random.split(key_ask, c.rounds):
        u_round, asked = c.es.ask(key_round, es_state, c.params)
        draws.append(u_round)
    u_asked = jnp.concatenate(draws)  # ask only refreshes the decomposition: one for all
    fresh_draw = ops.random_sitting_poses(key_draw, c.rounds * m, c.delta, cfg.symmetric)
    if c.start_u is not None:
        noise = jax.random.normal(key_draw, (c.rounds * m, len(box.genes))) * cfg.cmaes_start_std
        around = to_genome(c.start_u + noise.at[0].set(0.0), box)
        fresh_draw = jnp.where(first, around, fresh_draw)
    later_draw = to_genome(u_asked, box)
    if mix:
        later_draw = jnp.concatenate([later_draw, ops.random_sitting_poses(
            jax.random.fold_in(key_ask, 1), c.rounds * mix, c.delta, cfg.symmetric)])
    return _where(fresh, fresh_draw, later_draw), u_asked, asked


def _placeable_order(c: _Setup, candidates, key_valid):
    """(indices of the m candidates to score, placement checks spent): placeable first, in
    draw order: m - mix of CMA-ES's, then mix of the fresh ones."""
    m, mix, rounds = c.m, c.mix, c.rounds
    order = jnp.arange(m - mix)
    if rounds > 1:
        ok = c.valid_fn(candidates, key_valid)
        order = jnp.argsort(~ok[:rounds * (m - mix)], stable=True)[:m - mix]
        if mix:
            order = jnp.concatenate([order, rounds * (m - mix) + jnp.argsort(
                ~ok[rounds * (m - mix):], stable=True)[:mix]])
        return order, rounds * m
    if mix:
        order = jnp.concatenate([order, jnp.arange(mix) + m - mix])
    return order, 0


def _tell(c: _Setup, state: GAState, es_state, u, genomes, score, key_es, key_tell):
    """CMA-ES told its own samples ``u`` (the box penalty added); with the jump, restarted at
    a fresh pose that beats every pose so far and CMA-ES's batch."""
    m, mix = c.m, c.mix
    outside = jnp.sum((u - jnp.clip(u, 0.0, 1.0)) ** 2, axis=-1)
    told, _ = c.es.tell(key_tell, u, -score[:m - mix] + BOX_PENALTY * outside, es_state,
                        c.params)
    if mix and c.cfg.cmaes_mix_jump:
        lucky = m - mix + jnp.argmax(score[m - mix:])
        jump = score[lucky] > jnp.maximum(state.best_score, jnp.max(score[:m - mix]))
        there = c.es.init(key_es, jnp.clip(from_genome(genomes[lucky], c.box), 0.0, 1.0),
                          c.params.replace(std_init=jnp.float32(c.cfg.cmaes_start_std)))
        told = _where(jump, there, told)
    return told


def _generation(c: _Setup, state: GAState) -> GAState:
    """G1 (generation 0 -> 1), later generations and restarts in one program: all drawn,
    checked for placement and scored through the same shapes. ``first`` picks G1's state;
    ``fresh`` (G1 or a restart) random poses and a distribution started at their mean."""
    cfg, m, mix = c.cfg, c.m, c.mix
    first = state.generation == 0
    fresh = first | state.extra["fresh"]
    key_init, key_eval0, key_es, key_next0 = jax.random.split(state.key, 4)
    key, key_ask, key_tell, key_eval, key_valid = jax.random.split(state.key, 5)
    key_draw, key_valid0 = jax.random.split(key_init)
    candidates, u_asked, es_state = _draw(c, state.extra["es"], first, fresh,
                                          key_draw, key_ask)
    order, checks = _placeable_order(c, candidates, _where(first, key_valid0, key_valid))
    genomes = candidates[order]
    key_eval = _where(first, key_eval0, key_eval)
    fitness, metrics = c.fitness_fn(genomes, key_eval)
    score = c.rank(fitness, metrics)
    fitness, metrics, score, raced = race(c.fitness_fn, c.rank, genomes, fitness, metrics,
                                          score, jax.random.fold_in(key_eval, 1),
                                          cfg.race_top, cfg.race_repeats)
    # G1 starts the distribution at its mean (at the start pose, narrower, when given; a
    # restart at its fresh poses' mean); later batches are told to it.
    started = c.es.init(key_es, jnp.mean(from_genome(genomes, c.box), axis=0), c.params)
    if c.start_u is not None:
        started = _where(first, c.es.init(key_es, c.start_u, c.start_params), started)
    told = _tell(c, state, es_state, u_asked[order[:m - mix]], genomes, score, key_es,
                 key_tell)
    g1 = first_state(genomes, fitness, metrics, score, key_next0, checks, cfg, _pack(started))
    g1 = finish(g1._replace(evaluations=g1.evaluations + raced), cfg)
    improved = with_best(state, genomes, fitness, metrics, score)
    # Restart (``cmaes_restart_after`` generations without a new best): the next generation
    # draws fresh random poses; the best and the history carry on.
    stall = jnp.where((improved.best_score > state.best_score) | fresh, 0,
                      state.extra["stall"] + 1)
    restart = (cfg.cmaes_restart_after > 0) & (stall >= cfg.cmaes_restart_after)
    later = finish(improved._replace(
        population=genomes, fitness=fitness, score=score, generation=state.generation + 1,
        evaluations=state.evaluations + m + raced,
        placement_checks=state.placement_checks + checks,
        key=key, extra=_pack(_where(fresh, started, told), stall, restart)), cfg)
    return _where(first, g1, later)
