"""Reference evaluator in plain MuJoCo (C engine, ``mj_step``; no MJX, no JAX).

Runs the identical protocol — placement, drive signals, survival measurements, scoring — for a
handful of genomes in float64, to cross-check the MJX fitness. Slow by design: one world at a
time on one core.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from nao_mjx import genome as genome_lib
from nao_mjx import nao, protocol
from nao_mjx.config import Config, FitnessConfig
from nao_mjx.rollout import PLACEMENT_ITERS
from nao_mjx.scene import Scene, lowest_robot_point


def _penetration(scene: Scene, d: mujoco.MjData) -> float:
    robot = set(scene.ids.robot_geoms.tolist())
    dists = [c.dist for c in d.contact[:d.ncon] if c.geom1 in robot or c.geom2 in robot]
    return max(0.0, -min(dists)) if dists else 0.0


def place(scene: Scene, cfg: FitnessConfig, genome,
          seat_height_cm: float | None = None) -> tuple[mujoco.MjData, dict]:
    """Seated placement of one genome (no jitter), as ``SeatedLadder.place``; the top at
    ``seat_height_cm`` (discovered; the scene's true height when None)."""
    m, ids, b = scene.mj_model, scene.ids, scene.ids.base_qpos
    d = mujoco.MjData(m)
    joints = genome_lib.genome_to_joints(np.asarray(genome, np.float64),
                                         [cfg.head_yaw_rad, cfg.head_pitch_rad])
    d.qpos[:] = m.qpos0
    d.qpos[ids.joint_qpos] = joints
    d.qpos[b:b + 7] = (0, 0, 1, 1, 0, 0, 0)
    mujoco.mj_kinematics(m, d)
    hips = d.site_xpos[ids.sites["hips"]].copy()
    d.qpos[b:b + 2] += np.array([cfg.seat_offset_x_m, 0.0]) - hips[:2]
    seat_low = lowest_robot_point(scene, d, ids.seat_geoms)
    top_m = scene.height_m if seat_height_cm is None else seat_height_cm / 100.0
    d.qpos[b + 2] += top_m + cfg.clearance_m - seat_low
    lift = 0.0
    for _ in range(PLACEMENT_ITERS):
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        step_up = _penetration(scene, d)
        d.qpos[b + 2] += step_up
        lift += step_up
    d.ctrl[:] = 0.0
    d.ctrl[:len(nao.ACTUATED_JOINTS)] = joints[ids.actuator_joint]
    mujoco.mj_forward(m, d)
    residual = _penetration(scene, d)
    hip_pitch = [genome_lib.GENE_INDEX["LHipPitch"], genome_lib.GENE_INDEX["RHipPitch"]]
    sitting = bool(np.all(np.asarray(genome)[hip_pitch] < -np.deg2rad(cfg.sitting_delta_deg)))
    placed = lift <= cfg.max_lift_m and residual <= cfg.max_penetration_m
    return d, {"is_sitting": sitting, "placed": placed, "lift_m": lift,
               "penetration_m": residual}


def rollout(scene: Scene, cfg: FitnessConfig, d: mujoco.MjData, amplitude: float) -> dict:
    """One level's rollout from a placed state (``d`` is advanced in place)."""
    m, ids = scene.mj_model, scene.ids
    dt = m.opt.timestep
    n_settle = int(round(cfg.settle_s / dt))
    n_steps = n_settle + int(round(cfg.shake_s / dt))
    half = m.geom_size[ids.object_geom]
    kv_over_kp = scene.table_kv_over_kp if scene.object == "box" else 0.0
    head_min, hip_obj_max, hip_floor_min = np.inf, -np.inf, np.inf
    for k in range(n_steps):
        tau = (k - n_settle) * dt
        if scene.object == "box":
            d.ctrl[ids.table_actuator] = protocol.box_target(
                tau, amplitude, cfg.box_frequency_hz, cfg.box_ramp_s, kv_over_kp)
        else:
            d.xfrc_applied[ids.object_body, 0] = -protocol.ball_push(tau, amplitude,
                                                                     cfg.ball_push_s)
        mujoco.mj_step(m, d)
        hips = d.site_xpos[ids.sites["hips"]]
        centre = d.xpos[ids.object_body]
        if scene.object == "box":
            dist = protocol.point_box_distance(hips, centre, half)
        else:
            dist = protocol.point_sphere_distance(hips, centre, half[0])
        head_min = min(head_min, d.site_xpos[ids.sites["head"], 2])
        hip_obj_max, hip_floor_min = max(hip_obj_max, dist), min(hip_floor_min, hips[2])
        if not np.all(np.isfinite(d.qpos)):
            break
    finite = bool(np.all(np.isfinite(d.qpos)))
    return {"min_head_height_m": head_min, "max_hip_object_m": hip_obj_max,
            "min_hip_floor_m": hip_floor_min, "finite": finite}


def evaluate(scene: Scene, genomes, config: Config | FitnessConfig | None = None,
             seat_height_cm: float | None = None):
    """F and metrics for ``genomes [n, 22]`` in MuJoCo C (same names as the MJX metrics);
    ``seat_height_cm`` as in ``nao_mjx.fitness.make_fitness_fn``."""
    cfg = (config.fitness if isinstance(config, Config) else config) or FitnessConfig()
    peak = cfg.box_amplitude_max_m if scene.object == "box" else cfg.ball_force_max_n
    amplitudes = protocol.level_amplitudes(peak, cfg.num_levels)
    rows = []
    for genome in np.asarray(genomes, np.float64):
        placed, info = place(scene, cfg, genome, seat_height_cm)
        stats = [rollout(scene, cfg, copy.copy(placed), float(amplitude))
                 for amplitude in amplitudes]
        table = {k: np.array([s[k] for s in stats]) for k in stats[0]}
        survived = (table["finite"] & (table["min_head_height_m"] > cfg.head_min_m)
                    & (table["max_hip_object_m"] < cfg.hip_object_max_m)
                    & (table["min_hip_floor_m"] > cfg.hip_floor_min_m))
        rows.append({**{k: v for k, v in table.items() if k != "finite"}, **info,
                     "survived": survived, "unstable": not table["finite"].all()})
    metrics = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    valid = metrics["is_sitting"] & metrics["placed"] & ~metrics["unstable"]
    fitness, run = protocol.fitness_from_levels(metrics["survived"], valid)
    metrics["levels_passed"] = run
    return fitness, metrics
