"""The MJX engine: seated placement and the sequential shake ladder of one world, pure JAX.

``MJXLadder`` resolves everything static once (ids, sizes, the step schedule) from a host-side
``Scene``; ``place`` and ``rollout`` are pure functions of one (genome, variation world), to be
vmapped. The protocol itself (drive signals, checks, placement geometry, variation) is
``nao_mjx.protocol``; this module only reads MJX's state for it.

Two MJX implementations roll out (``PhysicsConfig.impl``): ``jax`` and ``warp`` (MuJoCo Warp).
Placement always runs on ``jax`` (it reads MJX-JAX's contact list; a one-off per world); the
rollout reads only implementation-neutral fields (site, body and joint state) and, for the
weight on the seat, decodes MJX-JAX's constraint forces or reads the model's contact sensor
(Warp, as MuJoCo C does).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import support as mjx_support

from nao_mjx import genome as genome_lib
from nao_mjx import nao, protocol, runtime
from nao_mjx.protocol import ProtocolParams, Variation
from nao_mjx.scene import Scene


def _overflow_mask() -> int:
    """Warp's overflow bits that mean lost contacts or constraints (not the solver's
    iteration count)."""
    try:
        from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType
    except Exception:  # noqa: BLE001 - no warp-lang: the bits are never read
        return 0
    return int(OverflowType.NEFC | OverflowType.NARROWPHASE | OverflowType.BROADPHASE
               | OverflowType.NJMAX_NNZ | OverflowType.CONTACT_MATCH)


OVERFLOW_MASK = _overflow_mask()


class SeatGeoms:
    """Static sizes of the seat capsules and of every robot collision geom (numpy)."""

    def __init__(self, m: mujoco.MjModel, seat_ids):
        self.ids = np.asarray(seat_ids, np.int32)
        self.radius = m.geom_size[self.ids, 0].astype(np.float32)
        self.half_length = m.geom_size[self.ids, 1].astype(np.float32)
        capsule = m.geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE
        self.all_radius = m.geom_size[:, 0].astype(np.float32)
        self.all_half_length = np.where(capsule, m.geom_size[:, 1], 0.0).astype(np.float32)


class MJXLadder:
    """Placement + sequential ladder for one scene in MJX (static structure only)."""

    def __init__(self, scene: Scene, cfg, schedule: protocol.Schedule):
        from nao_mjx.scene import resolve_impl

        if scene.object not in ("box", "ball"):
            raise ValueError("the fitness needs a box or ball scene")
        m = scene.mj_model
        self.scene, self.obj, self.ids = scene, scene.object, scene.ids
        self.schedule = schedule
        self.impl = resolve_impl(scene.physics.impl)
        self.mjx_model = scene.mjx_model_of("jax")  # placement
        self.roll_model = scene.mjx_model_of(self.impl)  # the ladder
        self.seat = SeatGeoms(m, scene.ids.seat_geoms)
        g = scene.ids.object_geom
        self.object_half_xy = m.geom_size[g, :2].astype(np.float32)  # box half sizes
        self.kv_over_kp = scene.object_kv_over_kp
        self.hip_pitch = np.array([genome_lib.GENE_INDEX["LHipPitch"],
                                   genome_lib.GENE_INDEX["RHipPitch"]])
        self.data0 = mjx.make_data(m, device=runtime.local_device())
        self.qpos0 = jnp.asarray(m.qpos0, jnp.float32)
        self.base_fields = {k: getattr(self.roll_model, k) for k in protocol.VARIED_FIELDS}
        if self.impl == "warp":
            c = scene.c_model
            sensor = mujoco.mj_name2id(c, mujoco.mjtObj.mjOBJ_SENSOR, "seat_force")
            self.seat_force = slice(int(c.sensor_adr[sensor]), int(c.sensor_adr[sensor]) + 3)
        layout = scene.ids.variation
        self.layout = layout
        self.robot_bodies = layout.robot_bodies
        self.self_pairs = scene.ids.self_pairs
        self.self_allowance = scene.ids.self_allowance_m.astype(np.float32)
        self.robot_geoms = scene.ids.robot_geoms
        self.object_geom = scene.ids.object_geom

    # -- placement ------------------------------------------------------------------------
    def _robot_contacts(self, d):
        contact = d._impl.contact
        robot = jnp.isin(contact.geom, self.robot_geoms)
        return contact, jnp.any(robot, axis=-1), robot[:, 0]

    def penetration(self, d) -> jax.Array:
        """Deepest penetration [m] of any robot geom into the floor or the object (>= 0)."""
        contact, robot, _ = self._robot_contacts(d)
        return jnp.maximum(0.0, -jnp.min(jnp.where(robot, contact.dist, jnp.inf)))

    def place(self, params: ProtocolParams, genome: jax.Array, hips_offset: jax.Array):
        """One genome ``f32[22]``, hips offset ``f32[2]`` -> (placed ``mjx.Data``, info).

        Torso upright, hips over the object's centre (+ ``seat_offset_m`` + the world's
        offset), the seat resting on the object's surface where the discovered height puts it
        (``protocol.seat_rest_lift``); limbs then inside the floor or the object move the
        whole robot out along the contact normal (``protocol.depenetration``, for
        ``PLACEMENT_ROUNDS`` rounds on MJX's contacts). Unplaceable: no seat point over the
        object, a total move over ``max_shift_m``, or ``max_penetration_m`` left.
        """
        ids, b, seat = self.ids, self.ids.base_qpos, self.seat
        joints = genome_lib.genome_to_joints(genome, params.head_rad, xp=jnp)
        qpos = self.qpos0.at[ids.joint_qpos].set(joints)
        qpos = qpos.at[b:b + 7].set(jnp.array([0, 0, 1, 1, 0, 0, 0], jnp.float32))
        d = mjx.kinematics(self.mjx_model, self.data0.replace(qpos=qpos))
        self_pen = protocol.self_penetration(d.geom_xpos, d.geom_xmat, seat.all_radius,
                                             seat.all_half_length, self.self_pairs,
                                             self.self_allowance, jnp)
        hips = d.site_xpos[ids.sites["hips"]]
        shift = params.seat_offset_m + hips_offset - hips[:2]
        xpos = d.geom_xpos.at[:, :2].add(shift)
        dz, supported = protocol.seat_rest_lift(
            xpos[seat.ids], d.geom_xmat[seat.ids], seat.radius, seat.half_length, self.obj,
            self.object_half_xy, params, xp=jnp)
        dz = jnp.where(supported, dz, 0.0)
        qpos = qpos.at[b:b + 2].add(shift).at[b + 2].add(dz)
        moved = jnp.zeros(3, jnp.float32)
        for _ in range(protocol.PLACEMENT_ROUNDS):
            d = mjx.collision(self.mjx_model, mjx.kinematics(self.mjx_model,
                                                             d.replace(qpos=qpos)))
            contact, robot, robot_first = self._robot_contacts(d)
            move = protocol.depenetration(jnp.where(robot, contact.dist, jnp.inf),
                                          contact.frame[:, 0], robot_first, jnp)
            qpos, moved = qpos.at[b:b + 3].add(move), moved + move
        ctrl = jnp.zeros(self.scene.mj_model.nu, jnp.float32)
        ctrl = ctrl.at[:len(nao.ACTUATED_JOINTS)].set(joints[ids.actuator_joint])
        d = mjx.forward(self.mjx_model, d.replace(qpos=qpos, ctrl=ctrl))
        residual = self.penetration(d)
        shift_m = jnp.linalg.norm(moved)
        sitting = jnp.all(genome[self.hip_pitch] < -params.sitting_delta_rad)
        placed = supported & (shift_m <= params.max_shift_m) & (
            residual <= params.max_penetration_m)
        return d, {"is_sitting": sitting, "placed": placed, "shift_m": shift_m,
                   "penetration_m": residual, "self_penetration_m": self_pen}

    # -- one world's rollout --------------------------------------------------------------
    def _measure(self, params, d):
        ids = self.ids
        hips = d.site_xpos[ids.sites["hips"]]
        centre = d.xpos[ids.object_body]
        head = d.site_xpos[ids.sites["head"], 2]
        torso_zz = d.xmat[ids.torso_body, 2, 2]
        finite = jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(hips))
        code = protocol.step_failure(head, hips, centre, torso_zz, finite, self.obj,
                                     self.object_half_xy, params, jnp)
        margin = protocol.seat_margin(hips, centre, self.obj, self.object_half_xy, params, jnp)
        return code, head, torso_zz, margin

    def roll_data(self, num_worlds: int):
        """An initial ``mjx.Data`` of the rollout's implementation for a batch of
        ``num_worlds`` worlds (MuJoCo Warp sizes its contact and constraint buffers: contacts
        over all worlds, constraint rows per world; ``MJXLadder.contact_room``)."""
        if self.impl == "jax":
            return None
        naconmax, njmax = self.contact_room(num_worlds)
        return mjx.make_data(self.scene.c_model, impl="warp", naconmax=naconmax, njmax=njmax,
                             device=runtime.local_device())

    # MuJoCo Warp's buffers: up to this many active contacts a world (the seated robot has
    # 3-12; a fallen one up to ~30) and constraint rows a world (4 per pyramidal contact,
    # plus joint limits and the coupling).
    WARP_CONTACTS_PER_WORLD = 48
    WARP_ROWS_PER_WORLD = 240

    def contact_room(self, num_worlds: int):
        return (self.WARP_CONTACTS_PER_WORLD * num_worlds, self.WARP_ROWS_PER_WORLD)

    def _object_force_z(self, mx, d) -> jax.Array:
        """Vertical force [N] of all robot-object contacts on the robot."""
        if self.impl == "warp":  # the model's contact sensor: force of the robot on the object
            return -d.sensordata[self.seat_force][2]
        contact = d._impl.contact
        force, index = mjx_support.contact_force_dim(mx, d, 3)  # every contact is condim 3
        geom = contact.geom[index]
        frame = contact.frame[index]
        # World-frame force on geom[1] (the normal points from geom[0] to geom[1]); geom[0]
        # feels the opposite.
        world = jnp.einsum("ci,cij->cj", force[:, :3], frame)
        robot0 = jnp.isin(geom[:, 0], self.robot_geoms)
        robot1 = jnp.isin(geom[:, 1], self.robot_geoms)
        with_object = jnp.any(geom == self.object_geom, axis=-1) & (robot0 | robot1)
        on_robot = jnp.where(robot0, -world[:, 2], world[:, 2])
        return jnp.sum(jnp.where(with_object, on_robot, 0.0))

    def rollout(self, params: ProtocolParams, fields: dict, d, roll_data=None):
        """One world (its model ``fields``, its placed ``d``): settle, then every level's drive
        and hold under ``lax.scan``.

        Returns per-level arrays ``[L]``: ``code`` (first failure in the level, 0 passed),
        ``fail_step`` (its global step, -1 none), ``min_head_height_m``, ``min_torso_zz``,
        ``min_seat_margin_m``, ``weight_share`` and ``rest_speed_m_s`` (end of the hold).
        """
        sch, ids = self.schedule, self.ids
        mx = self.roll_model.replace(**fields)
        robot_mass = jnp.sum(fields["body_mass"][self.robot_bodies])
        act = ids.object_actuator
        if roll_data is not None:  # another implementation: its own Data, the placed state
            d = roll_data.replace(qpos=d.qpos, qvel=jnp.zeros_like(roll_data.qvel),
                                  ctrl=d.ctrl)

        warp = self.impl == "warp"

        def overflowed(d, acc):
            # Warp drops contacts or constraint rows that do not fit its buffers and says so
            # in a per-world bitmask: never score such a world.
            if not warp:
                return acc
            return acc | ((d._impl.overflow & OVERFLOW_MASK) != 0)

        def settle(carry, _):
            d, flag = carry
            d = mjx.step(mx, d)
            return (d, overflowed(d, flag)), None

        (d, flag), _ = jax.lax.scan(settle, (d, jnp.bool_(False)), None, length=sch.n_settle)

        def level(carry, xs):
            d, flag = carry
            amplitude, start = xs

            def step(carry, k):
                d, flag, code, fail_step, head_min, zz_min, margin_min = carry
                tau = k.astype(jnp.float32) * sch.dt
                ctrl_obj = protocol.drive(self.obj, tau, amplitude, params, self.kv_over_kp,
                                          jnp)
                d = mjx.step(mx, d.replace(ctrl=d.ctrl.at[act].set(ctrl_obj)))
                c, head, zz, margin = self._measure(params, d)
                new = (code == protocol.OK) & (c != protocol.OK)
                code = jnp.where(new, c, code)
                fail_step = jnp.where(new, start + k, fail_step)
                return (d, overflowed(d, flag), code, fail_step, jnp.minimum(head_min, head),
                        jnp.minimum(zz_min, zz), jnp.minimum(margin_min, margin)), None

            inf = jnp.float32(jnp.inf)
            init = (d, flag, jnp.int32(protocol.OK), jnp.int32(-1), inf, inf, inf)
            (d, flag, code, fail_step, head_min, zz_min, margin_min), _ = jax.lax.scan(
                step, init, jnp.arange(sch.n_window))
            # End of the hold: the final state's contact forces and speeds.
            df = mjx.forward(mx, d)
            share = protocol.weight_share(self._object_force_z(mx, df), robot_mass)
            qvel = df.qvel
            speed = jnp.linalg.norm(qvel[ids.base_dof:ids.base_dof + 3])
            ang = jnp.linalg.norm(qvel[ids.base_dof + 3:ids.base_dof + 6])
            joint = jnp.max(jnp.abs(qvel[ids.joint_dof]))
            hold = protocol.hold_failure(share, speed, ang, joint, params, jnp)
            end_step = start + sch.n_window - 1
            new = (code == protocol.OK) & (hold != protocol.OK)
            code = jnp.where(new, hold, code)
            fail_step = jnp.where(new, end_step, fail_step)
            out = {"code": code, "fail_step": fail_step, "min_head_height_m": head_min,
                   "min_torso_zz": zz_min, "min_seat_margin_m": margin_min,
                   "weight_share": share, "rest_speed_m_s": speed, "overflow": flag}
            return (d, flag), out

        starts = jnp.asarray([sch.level_start(lv) for lv in range(sch.num_levels)], jnp.int32)
        _, out = jax.lax.scan(level, (d, flag), (params.amplitudes, starts))
        return out

    def world(self, params: ProtocolParams, genome: jax.Array, variation: Variation,
              roll_data=None):
        """Place and roll out one (genome, variation world): (placement info, rollout out).
        ``roll_data``: the rollout implementation's initial Data (``roll_data``) for Warp."""
        fields = protocol.varied_fields(self.base_fields, self.layout, variation, jnp)
        d, info = self.place(params, genome, variation.hips_offset_m)
        return info, self.rollout(params, fields, d, roll_data)
