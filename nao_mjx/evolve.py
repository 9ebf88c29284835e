"""``python -m nao_mjx.evolve --object {box,ball} --height CM``: the whole job.

Until the GA lands (issues 3-6) this validates the request, builds the scene and says what is
not there yet.
"""

from __future__ import annotations

import argparse
import sys

from nao_mjx import scene as scene_lib


def main(argv=None) -> int:
    lo, hi = scene_lib.HEIGHT_RANGE_CM
    parser = argparse.ArgumentParser(prog="python -m nao_mjx.evolve", description=__doc__)
    parser.add_argument("--object", required=True, help=f"one of: {', '.join(scene_lib.OBJECTS)}")
    parser.add_argument("--height", required=True, help=f"object top above the floor, cm "
                                                        f"({lo:g}..{hi:g})")
    args = parser.parse_args(argv)
    try:
        scene = scene_lib.build_scene(args.object, args.height)
    except scene_lib.SceneError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    m = scene.mj_model
    print(f"scene: NAO + {scene.object} with its top at {scene.height_cm:g} cm "
          f"({m.nbody} bodies, {m.nv} dofs, {m.nu} actuators, {m.npair} contact pairs)")
    print("not yet: the fitness, height discovery and GA land with issues 3-6")
    return 0


if __name__ == "__main__":
    sys.exit(main())
