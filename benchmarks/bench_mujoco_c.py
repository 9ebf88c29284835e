"""The same shake ladder in MuJoCo C on every CPU core: what a user would pick instead of MJX.

Placement runs host side (``nao_mjx.reference.place``, timed apart); then all pop x L (genome,
level) worlds roll out in one ``mujoco.rollout.rollout`` call with ``nthread`` = the host's
cores, open-loop controls carrying the servo targets, the shake-table target (box) or the push
on the ball (``xfrc_applied``), and framepos sensors for the head, the hips and the object, from
which the survival test and F are computed exactly as in the MJX fitness.

  python benchmarks/bench_mujoco_c.py --object box --height 15 --pops 32 128 --csv c.csv
"""

from __future__ import annotations

import os
import platform
import time

import mujoco
import numpy as np
from _cli import print_markdown, scene_parser, write_csv
from mujoco import rollout as mj_rollout

from nao_mjx import protocol, reference
from nao_mjx import scene as scene_lib
from nao_mjx.config import FitnessConfig


def _sensor_model(scene) -> mujoco.MjModel:
    """The scene's model plus framepos sensors: head top, hips, object centre (9 values)."""
    obj = "box" if scene.object == "box" else "ball"
    sensors = ('<sensor><framepos objtype="site" objname="head"/>'
               '<framepos objtype="site" objname="hips"/>'
               f'<framepos objtype="body" objname="{obj}"/></sensor>')
    return mujoco.MjModel.from_xml_string(scene.xml.replace("</mujoco>", sensors + "</mujoco>"))


def _random_genomes(pop, seed, delta_deg):
    """Random sitting poses (numpy; the same sampler family as the GA)."""
    from nao_mjx import genome as genome_lib

    rng = np.random.default_rng(seed)
    g = rng.uniform(genome_lib.LOWER, genome_lib.UPPER, (pop, genome_lib.NUM_GENES))
    hips = [genome_lib.GENE_INDEX["LHipPitch"], genome_lib.GENE_INDEX["RHipPitch"]]
    g[:, hips] = rng.uniform(genome_lib.LOWER[hips], -np.deg2rad(delta_deg), (pop, 2))
    g[:, genome_lib.R_HIP_YAW_PITCH] = g[:, genome_lib.L_HIP_YAW_PITCH]
    return g


def ladder_in_c(scene, genomes, cfg: FitnessConfig, nthread: int | None = None):
    """F for ``genomes [pop, 22]`` with the ladder in MuJoCo C. Returns (F, timings dict)."""
    m = _sensor_model(scene)
    ids = scene.ids
    nthread = nthread or os.cpu_count()
    dt = m.opt.timestep
    n_settle = int(round(cfg.settle_s / dt))
    n_steps = n_settle + int(round(cfg.shake_s / dt))
    peak = cfg.box_amplitude_max_m if scene.object == "box" else cfg.ball_force_max_n
    amplitudes = protocol.level_amplitudes(peak, cfg.num_levels)
    levels = len(amplitudes)

    t0 = time.perf_counter()
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(m, spec)
    states, ctrls, valid = [], [], []
    for genome in genomes:
        d, info = reference.place(scene, cfg, genome)
        s = np.empty(nstate)
        mujoco.mj_getState(scene.mj_model, d, s, spec)
        states.append(s)
        ctrls.append(d.ctrl.copy())
        valid.append(info["is_sitting"] and info["placed"])
    t_place = time.perf_counter() - t0

    pop = len(genomes)
    tau = (np.arange(n_steps) - n_settle) * dt
    control_spec = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
    ncontrol = m.nu + 6 * m.nbody
    control = np.zeros((pop * levels, n_steps, ncontrol))
    for i in range(pop):
        control[i * levels:(i + 1) * levels, :, :m.nu] = ctrls[i]
    for li, amp in enumerate(amplitudes):
        rows = slice(li, pop * levels, levels)
        if scene.object == "box":
            target = protocol.box_target(tau, amp, cfg.box_frequency_hz, cfg.box_ramp_s,
                                         scene.table_kv_over_kp)
            control[rows, :, ids.table_actuator] = target
        else:
            force = protocol.ball_push(tau, amp, cfg.ball_push_s)
            control[rows, :, m.nu + 6 * ids.object_body] = -force
    initial = np.repeat(np.stack(states), levels, axis=0)
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    # mj_step applies ctrl before stepping; the reference sets the drive then steps: the same.
    t0 = time.perf_counter()
    _, sensordata = mj_rollout.rollout(m, datas, initial, control, control_spec=control_spec)
    t_roll = time.perf_counter() - t0

    head_z = sensordata[..., 2]
    hips = sensordata[..., 3:6]
    centre = sensordata[..., 6:9]
    half = scene.mj_model.geom_size[ids.object_geom]
    if scene.object == "box":
        dist = protocol.point_box_distance(hips, centre, half)
    else:
        dist = protocol.point_sphere_distance(hips, centre, half[0])
    finite = np.all(np.isfinite(sensordata), axis=(1, 2))
    survived = (finite & (np.nan_to_num(head_z, nan=-1).min(1) > cfg.head_min_m)
                & (np.nan_to_num(dist, nan=1e9).max(1) < cfg.hip_object_max_m)
                & (np.nan_to_num(hips[..., 2], nan=-1).min(1) > cfg.hip_floor_min_m))
    survived = survived.reshape(pop, levels)
    fitness, _ = protocol.fitness_from_levels(survived, np.array(valid) & finite.reshape(
        pop, levels).all(1))
    return fitness, {"place_s": t_place, "rollout_s": t_roll, "nthread": nthread,
                     "worlds": pop * levels, "n_steps": n_steps}


def run_benchmark(obj="box", height_cm=15.0, pops=(32,), nthread=None, seed=0,
                  cfg: FitnessConfig | None = None) -> list[dict]:
    """One row per population: placement s, rollout s, poses/s, steps/s on all cores."""
    cfg = cfg or FitnessConfig()
    scene = scene_lib.build_scene(obj, height_cm)
    rows = []
    for pop in pops:
        genomes = _random_genomes(pop, seed, cfg.sitting_delta_deg)
        fitness, t = ladder_in_c(scene, genomes, cfg, nthread)
        total = t["place_s"] + t["rollout_s"]
        row = {"engine": "mujoco-c rollout", "cpu": platform.processor() or platform.machine(),
               "nthread": t["nthread"], "mujoco": mujoco.__version__, "object": obj,
               "pop": pop, "worlds": t["worlds"], "n_steps": t["n_steps"],
               "place_s": round(t["place_s"], 3), "rollout_s": round(t["rollout_s"], 3),
               "poses_per_s": round(pop / total, 2),
               "steps_per_s": round(t["worlds"] * t["n_steps"] / t["rollout_s"]),
               "mean_F": round(float(np.mean(fitness)), 4)}
        print(row, flush=True)
        rows.append(row)
    return rows


def main(argv=None):
    ap = scene_parser(__doc__, [16], jax_runtime=False)
    ap.add_argument("--nthread", type=int, default=None, help="default: all cores")
    args = ap.parse_args(argv)
    rows = run_benchmark(args.object, args.height, tuple(args.pops), args.nthread)
    write_csv(rows, args.csv)
    print_markdown(rows, ["engine", "nthread", "pop", "worlds", "place_s", "rollout_s",
                          "poses_per_s", "steps_per_s"])


if __name__ == "__main__":
    main()
