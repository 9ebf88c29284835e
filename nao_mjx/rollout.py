"""Pure device side: place genomes seated on the object, then roll out the shake ladder in MJX.

``SeatedLadder`` resolves everything static once (ids, sizes, step counts) from a host-side
``Scene``; its ``place`` and ``rollout`` are pure functions of one genome / one world, to be
vmapped. Traced numbers (amplitudes, thresholds) live in ``LadderParams`` so sweeps over them do
not recompile.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from nao_mjx import genome as genome_lib
from nao_mjx import nao, protocol, runtime
from nao_mjx.config import FitnessConfig
from nao_mjx.scene import Scene

# Rounds of "lift the robot out of its deepest penetration" at placement: a contact normal that
# is not vertical (a thigh on the box's front edge, a shin against the ball) needs more than one.
PLACEMENT_ITERS = 3


class LadderParams(NamedTuple):
    """Traced protocol numbers (each an f32 scalar unless noted)."""

    amplitudes: jax.Array  # f32[L]: box lateral amplitude [m] or ball peak push [N] per level
    frequency_hz: jax.Array
    ramp_s: jax.Array
    push_s: jax.Array
    head_min_m: jax.Array
    hip_object_max_m: jax.Array
    hip_floor_min_m: jax.Array
    sitting_delta_rad: jax.Array
    clearance_m: jax.Array
    max_lift_m: jax.Array
    max_penetration_m: jax.Array
    jitter_m: jax.Array
    seat_offset_m: jax.Array  # f32[2]: hips' xy offset from the object's centre
    head_rad: jax.Array  # f32[2]: HeadYaw, HeadPitch held fixed
    seat_height_m: jax.Array  # where placement believes the object's top is (discovered)


def params_from_config(scene: Scene, cfg: FitnessConfig,
                       seat_height_cm: float | None = None) -> LadderParams:
    """``LadderParams`` for a scene's object from a ``FitnessConfig``.

    Args:
      seat_height_cm: the object's top as discovered (``nao_mjx.discover``); the scene's true
        height when None (tests, benchmarks).
    """
    seat = scene.height_cm if seat_height_cm is None else float(seat_height_cm)
    peak = cfg.box_amplitude_max_m if scene.object == "box" else cfg.ball_force_max_n
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return LadderParams(
        amplitudes=jnp.asarray(protocol.level_amplitudes(peak, cfg.num_levels)),
        frequency_hz=f32(cfg.box_frequency_hz), ramp_s=f32(cfg.box_ramp_s),
        push_s=f32(cfg.ball_push_s), head_min_m=f32(cfg.head_min_m),
        hip_object_max_m=f32(cfg.hip_object_max_m), hip_floor_min_m=f32(cfg.hip_floor_min_m),
        sitting_delta_rad=f32(np.deg2rad(cfg.sitting_delta_deg)),
        clearance_m=f32(cfg.clearance_m), max_lift_m=f32(cfg.max_lift_m),
        max_penetration_m=f32(cfg.max_penetration_m), jitter_m=f32(cfg.placement_jitter_m),
        seat_offset_m=jnp.asarray([cfg.seat_offset_x_m, 0.0], jnp.float32),
        head_rad=jnp.asarray([cfg.head_yaw_rad, cfg.head_pitch_rad], jnp.float32),
        seat_height_m=f32(seat / 100.0))


class GeomSet(NamedTuple):
    """Static sizes of a set of sphere/capsule geoms (numpy)."""

    ids: np.ndarray
    radius: np.ndarray
    half_length: np.ndarray
    is_capsule: np.ndarray

    @classmethod
    def of(cls, m: mujoco.MjModel, ids) -> "GeomSet":
        ids = np.asarray(ids, np.int32)
        return cls(ids, m.geom_size[ids, 0].astype(np.float32),
                   m.geom_size[ids, 1].astype(np.float32),
                   m.geom_type[ids] == mujoco.mjtGeom.mjGEOM_CAPSULE)

    def lowest_z(self, geom_xpos, geom_xmat, xp=jnp):
        return protocol.lowest_point_z(geom_xpos[self.ids], geom_xmat[self.ids], self.radius,
                                       self.half_length, self.is_capsule, xp)


class SeatedLadder:
    """Seated placement + shake-ladder rollout for one scene (static structure only)."""

    def __init__(self, scene: Scene, cfg: FitnessConfig):
        if scene.object not in ("box", "ball"):
            raise ValueError("the fitness needs a box or ball scene")
        m = scene.mj_model
        self.scene, self.cfg = scene, cfg
        self.mjx_model = scene.mjx_model
        self.ids = scene.ids
        self.num_levels = cfg.num_levels
        self.dt = float(m.opt.timestep)
        self.n_settle = int(round(cfg.settle_s / self.dt))
        self.n_steps = self.n_settle + int(round(cfg.shake_s / self.dt))
        self.seat = GeomSet.of(m, scene.ids.seat_geoms)
        g = scene.ids.object_geom
        self.object_half = m.geom_size[g].astype(np.float32)  # box half sizes / ball radius
        if scene.object == "box":
            self.table_kv_over_kp = scene.table_kv_over_kp
        self.hip_pitch = np.array([genome_lib.GENE_INDEX["LHipPitch"],
                                   genome_lib.GENE_INDEX["RHipPitch"]])
        self.data0 = mjx.make_data(m, device=runtime.local_device())
        self.qpos0 = jnp.asarray(m.qpos0, jnp.float32)

    # -- placement ------------------------------------------------------------------------
    def penetration(self, d) -> jax.Array:
        """Deepest penetration [m] of any robot geom into the floor or the object (>= 0)."""
        contact = d._impl.contact
        robot = jnp.any(jnp.isin(contact.geom, self.ids.robot_geoms), axis=-1)
        return jnp.maximum(0.0, -jnp.min(jnp.where(robot, contact.dist, jnp.inf)))

    def place(self, params: LadderParams, genome: jax.Array, key: jax.Array):
        """One genome ``f32[22]`` -> (placed, forwarded ``mjx.Data``, info dict of scalars).

        The torso is upright, the hips (mid hip joints) are centred over the object (plus the
        optional jitter) and the lowest seat geom is ``clearance_m`` above the top where
        ``params.seat_height_m`` (the discovered height) puts it. Limbs that
        would then be inside the floor or the object lift the whole robot out
        (``PLACEMENT_ITERS`` rounds on MJX's own contact distances); a pose that needs more
        than ``max_lift_m``, or still penetrates by more than ``max_penetration_m``, is
        unplaceable and scores 0.
        """
        ids, b = self.ids, self.ids.base_qpos
        joints = genome_lib.genome_to_joints(genome, params.head_rad, xp=jnp)
        qpos = self.qpos0.at[ids.joint_qpos].set(joints)
        qpos = qpos.at[b:b + 7].set(jnp.array([0, 0, 1, 1, 0, 0, 0], jnp.float32))
        d = mjx.kinematics(self.mjx_model, self.data0.replace(qpos=qpos))
        hips = d.site_xpos[ids.sites["hips"]]
        seat_low = self.seat.lowest_z(d.geom_xpos, d.geom_xmat)
        dz = params.seat_height_m + params.clearance_m - seat_low
        jitter = jax.random.uniform(key, (2,), minval=-1.0, maxval=1.0) * params.jitter_m
        offset = jitter + params.seat_offset_m
        qpos = qpos.at[b:b + 2].add(offset - hips[:2]).at[b + 2].add(dz)
        lift = jnp.float32(0.0)
        for _ in range(PLACEMENT_ITERS):
            d = mjx.collision(self.mjx_model, mjx.kinematics(self.mjx_model,
                                                             d.replace(qpos=qpos)))
            step_up = self.penetration(d)
            qpos, lift = qpos.at[b + 2].add(step_up), lift + step_up
        ctrl = jnp.zeros(self.scene.mj_model.nu, jnp.float32)
        ctrl = ctrl.at[:len(nao.ACTUATED_JOINTS)].set(joints[ids.actuator_joint])
        d = mjx.forward(self.mjx_model, d.replace(qpos=qpos, ctrl=ctrl))
        residual = self.penetration(d)
        sitting = jnp.all(genome[self.hip_pitch] < -params.sitting_delta_rad)
        placed = (lift <= params.max_lift_m) & (residual <= params.max_penetration_m)
        return d, {"is_sitting": sitting, "placed": placed, "lift_m": lift,
                   "penetration_m": residual}

    # -- one world's rollout --------------------------------------------------------------
    def measure(self, d):
        """(head height, hip-object distance, hip height) [m] from a state's kinematics."""
        ids = self.ids
        hips = d.site_xpos[ids.sites["hips"]]
        centre = d.xpos[ids.object_body]
        if self.scene.object == "box":
            dist = protocol.point_box_distance(hips, centre, self.object_half, jnp)
        else:
            dist = protocol.point_sphere_distance(hips, centre, self.object_half[0], jnp)
        return d.site_xpos[ids.sites["head"], 2], dist, hips[2]

    def drive(self, params: LadderParams, d, amplitude, tau):
        """Apply the shake of one level at shake time ``tau`` [s] (< 0 during the settle)."""
        ids = self.ids
        if self.scene.object == "box":
            target = protocol.box_target(tau, amplitude, params.frequency_hz, params.ramp_s,
                                         self.table_kv_over_kp, jnp)
            return d.replace(ctrl=d.ctrl.at[ids.table_actuator].set(target))
        force = protocol.ball_push(tau, amplitude, params.push_s, jnp)
        return d.replace(xfrc_applied=d.xfrc_applied.at[ids.object_body, 0].set(-force))

    def rollout(self, params: LadderParams, d, amplitude):
        """One world: settle + shake under ``lax.scan``. Returns the survival extrema."""
        def step(carry, k):
            d, head_min, hip_obj_max, hip_floor_min = carry
            tau = (k - self.n_settle).astype(jnp.float32) * self.dt
            d = mjx.step(self.mjx_model, self.drive(params, d, amplitude, tau))
            head, hip_obj, hip_z = self.measure(d)
            # jnp.minimum/maximum propagate NaN, so an unstable world stays visible to the end.
            return (d, jnp.minimum(head_min, head), jnp.maximum(hip_obj_max, hip_obj),
                    jnp.minimum(hip_floor_min, hip_z)), None

        inf = jnp.float32(jnp.inf)
        init = (d, inf, -inf, inf)
        (d, head_min, hip_obj_max, hip_floor_min), _ = jax.lax.scan(
            step, init, jnp.arange(self.n_steps))
        finite = (jnp.all(jnp.isfinite(d.qpos)) & jnp.isfinite(head_min)
                  & jnp.isfinite(hip_obj_max) & jnp.isfinite(hip_floor_min))
        return {"min_head_height_m": head_min, "max_hip_object_m": hip_obj_max,
                "min_hip_floor_m": hip_floor_min, "finite": finite}

    def survived(self, params: LadderParams, stats) -> jax.Array:
        """Per-rollout survival from its extrema (the paper's three distances)."""
        return (stats["finite"] & (stats["min_head_height_m"] > params.head_min_m)
                & (stats["max_hip_object_m"] < params.hip_object_max_m)
                & (stats["min_hip_floor_m"] > params.hip_floor_min_m))
