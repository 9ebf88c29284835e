"""nao_mjx: stable sitting poses for NAO by a genetic algorithm over batched MJX rollouts.

The import surface (loaded lazily, so ``import nao_mjx`` stays light):

- ``make_fitness_fn(scene, config) -> fitness_fn``: the jitted, batched fitness (maximised),
  ``fitness_fn(genomes f32[pop, 22], key) -> (fitness f32[pop], metrics)``.
- ``build_scene(object, height_cm)``: floor + NAO + box/ball, compiled.
- ``search(scene, config, seed=...)``: what the CLI runs after discovery (``nao_mjx.loop.run``):
  the search with its MuJoCo C checks, stopped at a verified F = 1 or its budget; returns the
  best verified pose (``outcome.record.best``). ``Callbacks`` hook progress and checkpoints.
- ``Config`` / ``load_toml`` / ``load_preset``: settings.
"""

__version__ = "0.1.0"

_LAZY = {
    "make_fitness_fn": ("nao_mjx.fitness", "make_fitness_fn"),
    "build_scene": ("nao_mjx.scene", "build_scene"),
    "Config": ("nao_mjx.config", "Config"),
    "FitnessConfig": ("nao_mjx.config", "FitnessConfig"),
    "load_toml": ("nao_mjx.config", "load_toml"),
    "load_preset": ("nao_mjx.config", "load_preset"),
    "search": ("nao_mjx.loop", "run"),
    "Callbacks": ("nao_mjx.loop", "Callbacks"),
}

__all__ = sorted(_LAZY)


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'nao_mjx' has no attribute {name!r}")
