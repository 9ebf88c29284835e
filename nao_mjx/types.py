"""Type aliases and shared layouts of the package (no JAX import: host modules use them too)."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

Array = Any  # a jax.Array or numpy.ndarray
# (genomes f32[pop, 22] rad, key) -> (fitness f32[pop], metrics {name: array}); maximised.
FitnessFn = Callable[[Array, Array], "tuple[Array, dict]"]
# (genomes f32[pop, 22], key) -> bool[pop]: may the pose be scored (placement only)?
ValidFn = Callable[[Array, Array], Array]
# Columns of a search state's history (one row per generation) and of history.csv.
HISTORY_COLUMNS = ("generation", "best", "mean", "min", "diversity", "evaluations",
                   "best_ever")


def updated(x, index, value, xp, add: bool = False):
    """``x`` with ``x[index]`` set to ``value`` (or ``value`` added: ``add``), as a new array:
    numpy copies, jax.numpy ``.at[]`` (one way to write it for the math both engines share)."""
    if xp is np:
        out = np.array(x, copy=True)
        if add:
            out[index] += value
        else:
            out[index] = value
        return out
    return x.at[index].add(value) if add else x.at[index].set(value)

