"""Does one object's MJX fitness at two heights lower to the same program?

Lowers a jitted call of ``fitness.make_fitness_fn(..., engine="mjx")`` that closes over the
fitness as the search's step does (its model and protocol numbers captured, not passed) for
each height (no compile, JAX on the CPU is enough) and prints how many lines of the
StableHLO text differ, with the first few. Identical text is one compile for every height
(JAX's persistent cache keys on the program). With ``runtime.HOIST_CONSTANTS`` (the entry
points' default) it prints 0; ``JAX_USE_SIMPLIFIED_JAXPR_CONSTANTS=False`` shows what it was
before: the object's size and place, and the seat height, written into the text, so each
new height compiled its programs again.

  PYTHONPATH=. JAX_PLATFORMS=cpu python benchmarks/mjx_heights_hlo.py --object box --heights 12 13
  (``--program search``: the GA's jitted init and step instead, about 25 s a height)
"""

from __future__ import annotations

import argparse
import time

from nao_mjx import runtime


def lowered_text(obj: str, height_cm: float) -> str:
    """The StableHLO text of a program that calls the MJX fitness on a 2-pose batch at one
    height, the fitness closed over (placed 3 mm under the top, as a discovered height is)."""
    import jax
    import jax.numpy as jnp

    from nao_mjx import fitness
    from nao_mjx import genome as genome_lib
    from nao_mjx import scene as scene_lib
    from nao_mjx.config import Config

    f = fitness.make_fitness_fn(scene_lib.build_scene(obj, height_cm), Config(), engine="mjx",
                                seat_height_cm=height_cm - 0.3)
    genomes = jnp.zeros((2, genome_lib.NUM_GENES), jnp.float32)
    return jax.jit(lambda g, k: f(g, k)).lower(genomes, jax.random.PRNGKey(0)).as_text()


def search_texts(obj: str, height_cm: float) -> list[str]:
    """The StableHLO texts of the GA's jitted ``init`` and ``step`` (``loop.prepare``, MJX,
    4 poses a generation) at one height, placed 3 mm under the top."""
    import jax

    from nao_mjx import loop
    from nao_mjx import scene as scene_lib
    from nao_mjx.config import Config, merge

    cfg = merge(Config(), {"ga": {"population_size": 4, "strategy": "paper"}})
    s = loop.prepare(scene_lib.build_scene(obj, height_cm), cfg, engine="mjx",
                     seat_height_cm=height_cm - 0.3)
    key = jax.random.PRNGKey(0)
    state = jax.eval_shape(s.search.init, key)
    return [s.search.init.lower(key).as_text(), s.search.step.lower(state).as_text()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--object", default="box", choices=["box", "ball"])
    ap.add_argument("--heights", nargs=2, type=float, default=[12.0, 13.0], help="cm")
    ap.add_argument("--show", type=int, default=3, help="differing lines to print")
    ap.add_argument("--program", default="fitness", choices=["fitness", "search"],
                    help="the fitness closed over, or the GA's init and step (slower)")
    args = ap.parse_args(argv)
    runtime.prepare_xla_env()  # before jax is imported: the hoisting is read then
    import jax

    print(f"jax {jax.__version__}, constants hoisted: "
          f"{jax.config.jax_use_simplified_jaxpr_constants}")
    texts = []
    for h in args.heights:
        t0 = time.perf_counter()
        texts.append(search_texts(args.object, h) if args.program == "search"
                     else [lowered_text(args.object, h)])
        print(f"{args.object} {h:g} cm: lowered in {time.perf_counter() - t0:.1f} s")
    names = ["init", "step"] if args.program == "search" else ["fitness"]
    for name, a_text, b_text in zip(names, *texts):
        a_lines, b_lines = a_text.splitlines(), b_text.splitlines()
        diff = [(a, b) for a, b in zip(a_lines, b_lines) if a != b]
        diff += ([("", b) for b in b_lines[len(a_lines):]]
                 + [(a, "") for a in a_lines[len(b_lines):]])
        print(f"{name}: {len(diff)} of {len(a_lines)} lines differ")
        for a, b in diff[:args.show]:
            print(f"- {a.strip()[:160]}\n+ {b.strip()[:160]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
