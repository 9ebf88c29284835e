"""Where one batched ``mjx.step`` of the seated NAO spends its time, phase by phase.

The batch is the fitness's own: P random sitting poses placed on the object, each repeated for
its K variation worlds (P x K worlds), after one ``mjx.forward`` so every phase has its inputs.
Each phase (MJX's own functions, as ``mjx.step`` calls them for the implicitfast integrator) is
jitted and
vmapped alone over the batch and timed (median of ``--repeats`` calls, compile apart); the
phases' sum is shown against the full step. A phase profile, not a trace: it names the cost
without a trace viewer.

  python benchmarks/profile_step.py --object box --height 15 --pops 1024 --csv profile.csv
"""

from __future__ import annotations

import jax
from _cli import device_info, print_markdown, random_poses, scene_parser, seated_worlds
from _cli import timed, write_csv
from mujoco import mjx
from mujoco.mjx._src import collision_driver, forward, smooth, solver

from nao_mjx import scene as scene_lib
from nao_mjx.config import Config
from nao_mjx.fitness import world_map_fn

# (name, fn(m, d) -> d); fwd_position includes kinematics, inertia, collision and the
# constraint rows; collision and kinematics are also timed alone (they are inside it).
PHASES = (
    ("step", mjx.step),
    ("fwd_position", forward.fwd_position),
    ("  kinematics", smooth.kinematics),
    ("  collision", collision_driver.collision),
    ("fwd_velocity", forward.fwd_velocity),
    ("fwd_actuation", forward.fwd_actuation),
    ("fwd_acceleration", forward.fwd_acceleration),
    ("solve", solver.solve),
    ("implicit", forward.implicit),
)
PARTS = ("fwd_position", "fwd_velocity", "fwd_actuation", "fwd_acceleration", "solve",
         "implicit")


def run_benchmark(obj="box", height_cm=15.0, pops=(8,), repeats=10) -> list[dict]:
    """One row per (population, phase): compile s, ms per batched call, share of the step."""
    cfg = Config()
    scene = scene_lib.build_scene(obj, height_cm)
    mx = scene.mjx_model_of("jax")  # MJX-JAX's own phases
    world_map = world_map_fn("auto")
    info = device_info()
    rows = []
    for pop in pops:
        batch = seated_worlds(scene, cfg, random_poses(pop, seed=0))
        batch = jax.jit(lambda b: world_map(lambda _, d: mjx.forward(mx, d), None,
                                            (b,)))(batch)
        worlds = pop * cfg.variation.num_worlds
        seconds_of = {}
        for name, fn in PHASES:
            phase = jax.jit(lambda b, fn=fn: world_map(lambda _, d: fn(mx, d), None, (b,)))
            first, seconds = timed(phase, batch, repeats=repeats, stat="median")
            compile_s = first - seconds
            seconds_of[name.strip()] = seconds
            rows.append({**info, "object": obj, "pop": pop, "worlds": worlds, "phase": name,
                         "compile_s": round(compile_s, 2), "ms": round(1e3 * seconds, 3)})
            print(rows[-1], flush=True)
        step = seconds_of["step"]
        for row in rows[-len(PHASES):]:
            row["share_of_step"] = round(seconds_of[row["phase"].strip()] / step, 3)
        parts = sum(seconds_of[p] for p in PARTS)
        rows.append({**info, "object": obj, "pop": pop, "worlds": worlds,
                     "phase": "sum of parts", "ms": round(1e3 * parts, 3),
                     "share_of_step": round(parts / step, 3)})
    return rows


def main(argv=None):
    ap = scene_parser(__doc__, [8])
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args(argv)
    rows = run_benchmark(args.object, args.height, tuple(args.pops), args.repeats)
    write_csv(rows, args.csv)
    print_markdown(rows, ["device", "pop", "worlds", "phase", "compile_s", "ms",
                          "share_of_step"])


if __name__ == "__main__":
    main()
