"""Does one object's MJX fitness at two heights lower to the same program?

Lowers ``fitness.make_fitness_fn(..., engine="mjx").evaluate`` for each height (no compile,
JAX on the CPU is enough) and prints how many lines of the StableHLO text differ, with the
first few. Identical text is one compile for every height (JAX's persistent cache keys on
the program); differing constants mean each new height compiles its programs again, which is
what an atlas built in MJX pays per entry.

  PYTHONPATH=. JAX_PLATFORMS=cpu python benchmarks/mjx_heights_hlo.py --object box --heights 12 13
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp

from nao_mjx import fitness
from nao_mjx import genome as genome_lib
from nao_mjx import scene as scene_lib
from nao_mjx.config import Config


def lowered_text(obj: str, height_cm: float) -> str:
    """The StableHLO text of the MJX fitness for a 2-pose batch at one height."""
    f = fitness.make_fitness_fn(scene_lib.build_scene(obj, height_cm), Config(), engine="mjx")
    genomes = jnp.zeros((2, genome_lib.NUM_GENES), jnp.float32)
    return f.evaluate.lower(f.params, genomes, jax.random.PRNGKey(0)).as_text()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--object", default="box", choices=["box", "ball"])
    ap.add_argument("--heights", nargs=2, type=float, default=[12.0, 13.0], help="cm")
    ap.add_argument("--show", type=int, default=3, help="differing lines to print")
    args = ap.parse_args(argv)
    texts = []
    for h in args.heights:
        t0 = time.perf_counter()
        texts.append(lowered_text(args.object, h).splitlines())
        print(f"{args.object} {h:g} cm: lowered in {time.perf_counter() - t0:.1f} s, "
              f"{len(texts[-1])} lines")
    a_lines, b_lines = texts
    diff = [(a, b) for a, b in zip(a_lines, b_lines) if a != b]
    diff += [("", b) for b in b_lines[len(a_lines):]] + [(a, "") for a in a_lines[len(b_lines):]]
    print(f"{len(diff)} lines differ")
    for a, b in diff[:args.show]:
        print(f"- {a.strip()[:160]}\n+ {b.strip()[:160]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
