"""Type aliases and shared layouts of the package (no JAX import: host modules use them too)."""

from __future__ import annotations

from typing import Any, Callable

Array = Any  # a jax.Array or numpy.ndarray
# (genomes f32[pop, 22] rad, key) -> (fitness f32[pop], metrics {name: array}); maximised.
FitnessFn = Callable[[Array, Array], "tuple[Array, dict]"]
# (genomes f32[pop, 22], key) -> bool[pop]: may the pose be scored (placement only)?
ValidFn = Callable[[Array, Array], Array]
# Columns of a search state's history (one row per generation) and of history.csv.
HISTORY_COLUMNS = ("generation", "best", "mean", "min", "diversity", "evaluations",
                   "best_ever")
