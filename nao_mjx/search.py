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
- ``cmaes``: CMA-ES from evosax in the box of valid sitting poses, with fresh random poses
  mixed in and restarts (``nao_mjx.cmaes``).
"""

from __future__ import annotations

import jax

from nao_mjx.config import STRATEGIES, GAConfig
from nao_mjx.ga import (GAState, Search, finish, first_state, initial_set, jit_for, make_ga,
                        make_step, scan_run, score_fn, with_best)
from nao_mjx.types import FitnessFn, ValidFn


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
        from nao_mjx.cmaes import make_cmaes  # evosax: imported only where CMA-ES runs

        return make_cmaes(fitness_fn, cfg, sitting_delta_rad, valid_fn, start)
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

    step = make_step(sample)
    jit = jit_for(fitness_fn)
    return Search(jit(init), jit(step), jit(scan_run(step), static_argnums=1))
