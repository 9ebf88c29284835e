"""Run by tests/test_sharding.py in a fresh process with 4 virtual CPU devices.

Prints one JSON line: whether the GA run on 1 device and on a 4-device population mesh agree
bit for bit, and whether a checkpoint written from the 4-device state restores on 1 device.
"""

import json
import os
import sys
import tempfile

os.environ["XLA_FLAGS"] = ("--xla_force_host_platform_device_count=4 "
                           "--xla_cpu_multi_thread_eigen=false")

import jax  # noqa: E402
import numpy as np  # noqa: E402

from nao_mjx import runtime, sharding  # noqa: E402
from nao_mjx import scene as scene_lib  # noqa: E402
from nao_mjx.checkpoint import Checkpointer  # noqa: E402
import dataclasses  # noqa: E402

from nao_mjx.config import Config, GAConfig, VariationConfig  # noqa: E402
from nao_mjx.fitness import make_fitness_fn  # noqa: E402
from nao_mjx.ga import make_ga  # noqa: E402


def main():
    runtime.enable_compilation_cache(sys.argv[1] if len(sys.argv) > 1 else None)
    assert len(jax.devices()) == 4
    scene = scene_lib.build_scene("box", 15.0)
    cfg = dataclasses.replace(Config(), fitness=dataclasses.replace(
        Config().fitness, settle_s=0.2, drive_s=0.5, hold_s=0.2),
        variation=VariationConfig(num_worlds=2))
    # 6 poses: not a multiple of 4 devices, so the padding path runs too.
    ga_cfg = GAConfig(population_size=6, sample_factor=1, generations=3, init_oversample=2,
                      target_fitness=1.1)
    delta = float(np.deg2rad(cfg.fitness.sitting_delta_deg))
    states = {}
    for name, mesh in (("one", None), ("four", sharding.population_mesh(4))):
        fitness_fn = make_fitness_fn(scene, cfg, engine="mjx", mesh=mesh)
        init, _, run = make_ga(fitness_fn, ga_cfg, delta, valid_fn=fitness_fn.placeable)
        state, _ = run(init(jax.random.PRNGKey(5)), 2)
        states[name] = jax.device_get(state)
    same = all(np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
               for a, b in zip(jax.tree.leaves(states["one"]), jax.tree.leaves(states["four"])))
    with tempfile.TemporaryDirectory() as tmp:
        ck = Checkpointer(tmp, {"run": "sharded"})
        ck.save(states["four"])
        ck.close()
        template = jax.tree.map(np.zeros_like, states["one"])
        with jax.default_device(jax.devices()[0]):
            restored, _ = Checkpointer(tmp, {"run": "sharded"}).restore(template)
        restores = all(np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
                       for a, b in zip(jax.tree.leaves(restored),
                                       jax.tree.leaves(states["four"])))
    print(json.dumps({"devices": len(jax.devices()), "same": bool(same),
                      "restores_on_one": bool(restores),
                      "best": float(states["four"].best_fitness)}))


if __name__ == "__main__":
    main()
