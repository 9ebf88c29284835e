"""The MJX engine: seated placement and the sequential shake ladder, pure JAX.

``MJXLadder`` resolves everything static once (ids, sizes, the step schedule) from a host-side
``Scene``. ``place`` is a pure function of one (genome, variation world), to be vmapped;
``ladder`` rolls a whole batch of placed worlds through the settle and the levels in stages of
``stage_steps`` steps, and between stages drops the worlds that failed (and the poses that can
no longer pass their level, as MuJoCo C's early exit does): the live ones are gathered into the
smallest of a few static batch sizes (``buckets``), so a random population, most of which falls
in the first second, costs little more than its survivors. The protocol itself (drive signals
and checks: ``nao_mjx.protocol``; placement geometry: ``geometry``; the worlds' variation:
``variation``) is defined apart; this module only reads MJX's state for it.

Two MJX implementations roll out (``PhysicsConfig.impl``): ``jax`` and ``warp`` (MuJoCo Warp).
Placement always runs on ``jax`` (it reads MJX-JAX's contact list; a one-off per world); the
rollout reads only implementation-neutral fields (site, body and joint state) and, for the
weight on the seat, decodes MJX-JAX's constraint forces or reads the model's contact sensor
(Warp, as MuJoCo C does).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import support as mjx_support

from nao_mjx import genome as genome_lib
from nao_mjx import geometry, protocol, runtime, warp_room
from nao_mjx import variation as variation_lib
from nao_mjx.protocol import ProtocolParams
from nao_mjx.variation import Variation
from nao_mjx.scene import Scene


# A stage runs the live worlds for at most this many steps (1 s at the default 4 ms) before the
# dead ones are dropped; the buckets shrink by this factor down to the ladder's ``min_bucket``.
STAGE_STEPS_MAX = 250
COMPACTION_FACTOR = 4
MIN_BUCKET = 512  # worlds: below this a GPU batch costs about the same (launch-bound)


class WorldState(NamedTuple):
    """What carries one world from a stage to the next: its physics state and the running
    checks of the level it is in (leaves batched ``[N, ...]`` between stages)."""

    qpos: jax.Array
    qvel: jax.Array
    act: jax.Array
    ctrl: jax.Array
    qacc_warmstart: jax.Array
    time: jax.Array
    overflow: jax.Array  # bool: Warp lost contacts or rows in this world
    code: jax.Array  # i32: first failure in the current level (0 none yet)
    fail_step: jax.Array
    head_min: jax.Array
    zz_min: jax.Array
    margin_min: jax.Array


def stage_steps(schedule: protocol.Schedule, cap: int = STAGE_STEPS_MAX) -> int:
    """Steps of a stage: the largest divisor of gcd(settle, window) not over ``cap``, so a stage
    never crosses the settle's end or a window's end."""
    g = math.gcd(schedule.n_settle, schedule.n_window)
    return max(k for k in range(1, min(g, cap) + 1) if g % k == 0)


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

    def __init__(self, scene: Scene, cfg, schedule: protocol.Schedule,
                 min_bucket: int | None = None):
        from nao_mjx.scene import resolve_impl

        if scene.object not in ("box", "ball"):
            raise ValueError("the fitness needs a box or ball scene")
        if schedule.n_final_hold != schedule.n_hold:
            raise ValueError("the MJX ladder holds every level alike (the longer final hold "
                             "is MuJoCo C's verification)")
        self.stage_steps = stage_steps(schedule)
        self.min_bucket = MIN_BUCKET if min_bucket is None else max(1, int(min_bucket))
        m = scene.mj_model
        self.scene, self.obj, self.ids = scene, scene.object, scene.ids
        self.schedule = schedule
        self.impl = resolve_impl(scene.physics.impl)
        self.mjx_model = scene.mjx_model_of("jax")  # placement
        self.roll_model = scene.mjx_model_of(self.impl)  # the ladder
        self.seat = SeatGeoms(m, scene.ids.seat_geoms)
        # geometry.PlacementEngine's sizes (its readers: robot_contacts, settle)
        self.seat_ids, self.base_qpos, self.nu = self.seat.ids, scene.ids.base_qpos, m.nu
        self.seat_radius, self.seat_half_length = self.seat.radius, self.seat.half_length
        self.actuator_joint = scene.ids.actuator_joint
        g = scene.ids.object_geom
        self.object_half_xy = m.geom_size[g, :2].astype(np.float32)  # box half sizes
        self.kv_over_kp = scene.object_kv_over_kp
        self.data0 = mjx.make_data(m, device=runtime.local_device())
        self.qpos0 = jnp.asarray(m.qpos0, jnp.float32)
        self.base_fields = {k: getattr(self.roll_model, k) for k in variation_lib.VARIED_FIELDS}
        if self.impl == "warp":
            c = scene.c_model
            sensor = c.sensor("seat_force").id
            self.seat_force = slice(int(c.sensor_adr[sensor]), int(c.sensor_adr[sensor]) + 3)
        layout = scene.ids.variation
        self.layout = layout
        self.robot_bodies = layout.robot_bodies
        self.self_pairs = scene.ids.self_pairs
        self.self_allowance = scene.ids.self_allowance_m.astype(np.float32)
        self.robot_geoms = scene.ids.robot_geoms
        self.object_geom = scene.ids.object_geom

    def uncommit(self) -> None:
        """Make the device arrays the ladder closes over (models, the blank data) uncommitted
        (``sharding.uncommitted``), for a population split over several devices: each reads
        them."""
        from nao_mjx import sharding

        for name in ("mjx_model", "roll_model", "data0", "qpos0"):
            setattr(self, name, sharding.uncommitted(getattr(self, name)))
        self.base_fields = {k: getattr(self.roll_model, k) for k in variation_lib.VARIED_FIELDS}

    # -- placement ------------------------------------------------------------------------
    def _robot_contacts(self, d):
        contact = d._impl.contact
        robot = jnp.isin(contact.geom, self.robot_geoms)
        return contact, jnp.any(robot, axis=-1), robot[:, 0]

    def penetration(self, d) -> jax.Array:
        """Deepest penetration [m] of any robot geom into the floor or the object (>= 0)."""
        contact, robot, _ = self._robot_contacts(d)
        return jnp.maximum(0.0, -jnp.min(jnp.where(robot, contact.dist, jnp.inf)))

    def upright(self, genome: jax.Array, params: ProtocolParams) -> geometry.Upright:
        """A genome's pose, torso upright at the origin, after kinematics (``mjx.Data`` kept
        out: ``geometry.Upright`` of arrays)."""
        ids, b = self.ids, self.ids.base_qpos
        joints = genome_lib.genome_to_joints(genome, params.head_rad, xp=jnp)
        qpos = self.qpos0.at[ids.joint_qpos].set(joints)
        qpos = qpos.at[b:b + 7].set(jnp.array(geometry.UPRIGHT_BASE, jnp.float32))
        d = mjx.kinematics(self.mjx_model, self.data0.replace(qpos=qpos))
        return geometry.Upright(qpos, joints, d.geom_xpos, d.geom_xmat,
                                d.site_xpos[ids.sites["hips"]])

    def robot_contacts(self, qpos):
        """``geometry.PlacementEngine.robot_contacts``: MJX-JAX's contact slots (+inf where a
        slot is no robot contact)."""
        d = mjx.collision(self.mjx_model, mjx.kinematics(self.mjx_model,
                                                         self.data0.replace(qpos=qpos)))
        contact, robot, robot_first = self._robot_contacts(d)
        return jnp.where(robot, contact.dist, jnp.inf), contact.frame[:, 0], robot_first

    def settle(self, qpos, ctrl):
        """``geometry.PlacementEngine.settle``: ``mjx.forward`` at qpos; the placed data."""
        d = mjx.forward(self.mjx_model, self.data0.replace(qpos=qpos, ctrl=ctrl))
        return self.penetration(d), d

    def place(self, params: ProtocolParams, genome: jax.Array, hips_offset: jax.Array):
        """One genome ``f32[22]``, hips offset ``f32[2]`` -> (placed ``mjx.Data``, info):
        ``geometry.place`` on MJX-JAX, with the pose's sitting and self-penetration checks."""
        seat = self.seat
        up = self.upright(genome, params)
        self_pen = geometry.self_penetration(up.geom_xpos, up.geom_xmat, seat.all_radius,
                                             seat.all_half_length, self.self_pairs,
                                             self.self_allowance, jnp)
        placed, shift_m, residual, d, _ = geometry.place(self, up, hips_offset, params, jnp)
        sitting = genome_lib.is_sitting(genome, params.sitting_delta_rad, jnp)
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

    # -- the ladder of a batch of worlds, compacted --------------------------------------
    def _stage_world(self, params: ProtocolParams, fields: dict, s: WorldState, stage, level,
                     template):
        """One world, one stage of ``stage_steps`` steps from global step ``stage x
        stage_steps``: the settle (object still, nothing checked) or part of ``level``'s window
        (the drive, every step checked), ending with the hold's checks where the window ends.
        Returns (the world's new state, its record of this stage)."""
        sch, ids = self.schedule, self.ids
        mx = self.roll_model.replace(**fields)
        act, n = ids.object_actuator, self.stage_steps
        g0 = stage * n
        start = sch.level_start(level)
        amplitude = params.amplitudes[level]
        warp = self.impl == "warp"
        d = template.replace(qpos=s.qpos, qvel=s.qvel, ctrl=s.ctrl,
                             qacc_warmstart=s.qacc_warmstart, time=s.time)
        if s.act.shape[-1]:  # the NAO's servos have no activation state (na = 0)
            d = d.replace(act=s.act)

        def step(carry, g):
            d, flag, code, fail_step, head_min, zz_min, margin_min = carry
            on = g >= sch.n_settle  # a level's window (the settle checks nothing)
            tau = (g - start).astype(jnp.float32) * sch.dt
            ctrl_obj = protocol.drive(self.obj, tau, amplitude, params, self.kv_over_kp, jnp)
            ctrl = jnp.where(on, d.ctrl.at[act].set(ctrl_obj), d.ctrl)
            d = mjx.step(mx, d.replace(ctrl=ctrl))
            if warp:  # Warp drops what does not fit its buffers and says so: never score it
                flag = flag | ((d._impl.overflow & warp_room.OVERFLOW_MASK) != 0)
            c, head, zz, margin = self._measure(params, d)
            new = on & (code == protocol.OK) & (c != protocol.OK)
            code = jnp.where(new, c, code)
            fail_step = jnp.where(new, g, fail_step)
            head_min = jnp.where(on, jnp.minimum(head_min, head), head_min)
            zz_min = jnp.where(on, jnp.minimum(zz_min, zz), zz_min)
            margin_min = jnp.where(on, jnp.minimum(margin_min, margin), margin_min)
            return (d, flag, code, fail_step, head_min, zz_min, margin_min), None

        init = (d, s.overflow, s.code, s.fail_step, s.head_min, s.zz_min, s.margin_min)
        (d, flag, code, fail_step, head_min, zz_min, margin_min), _ = jax.lax.scan(
            step, init, g0 + jnp.arange(n, dtype=jnp.int32))
        g_end = g0 + n
        ends = (g_end > sch.n_settle) & ((g_end - sch.n_settle) % sch.n_window == 0)
        code, fail_step, share, speed = self._window_end(params, fields, mx, d, ends, code,
                                                         fail_step, g_end)
        nan = jnp.float32(jnp.nan)
        record = {"code": code, "fail_step": fail_step, "min_head_height_m": head_min,
                  "min_torso_zz": zz_min, "min_seat_margin_m": margin_min,
                  "weight_share": jnp.where(ends, share, nan),
                  "rest_speed_m_s": jnp.where(ends, speed, nan), "overflow": flag}
        inf = jnp.float32(jnp.inf)
        def fresh(x, v):  # the next level starts clean
            return jnp.where(ends, v, x)

        state = WorldState(d.qpos, d.qvel, d.act, d.ctrl, d.qacc_warmstart, d.time, flag,
                           fresh(code, protocol.OK), fresh(fail_step, -1),
                           fresh(head_min, inf), fresh(zz_min, inf), fresh(margin_min, inf))
        return state, record

    def _window_end(self, params, fields, mx, d, ends, code, fail_step, g_end):
        """The hold's check where a level's window ends (``ends``): the final state's contact
        forces and speeds (``protocol.hold_check``); a first failure recorded at the window's
        last step. Returns (code, fail_step, weight share, torso speed)."""
        ids = self.ids
        df = mjx.forward(mx, d)
        robot_mass = jnp.sum(fields["body_mass"][self.robot_bodies])
        hold, share, speed = protocol.hold_check(self._object_force_z(mx, df), robot_mass,
                                                 df.qvel, ids.base_dof, ids.joint_dof, params,
                                                 jnp)
        new = ends & (code == protocol.OK) & (hold != protocol.OK)
        return (jnp.where(new, hold, code), jnp.where(new, g_end - 1, fail_step), share,
                speed)

    def buckets(self, num_worlds: int) -> list[int]:
        """The batch sizes a stage runs at (largest first): the live worlds go to the
        smallest that holds them. Each size compiles the stage once."""
        sizes = [num_worlds]
        while -(-sizes[-1] // COMPACTION_FACTOR) >= self.min_bucket:
            sizes.append(-(-sizes[-1] // COMPACTION_FACTOR))
        return sizes

    def _blank(self, qpos, ctrl, levels: int):
        """(``WorldState`` at placement, the per-level record, nothing reached) of ``[N]``
        placed worlds."""
        m, n_all = self.scene.mj_model, qpos.shape[0]
        inf = jnp.full(n_all, jnp.inf, jnp.float32)
        state = WorldState(qpos, jnp.zeros((n_all, m.nv), jnp.float32),
                           jnp.zeros((n_all, m.na), jnp.float32), ctrl,
                           jnp.zeros((n_all, m.nv), jnp.float32),
                           jnp.zeros(n_all, jnp.float32), jnp.zeros(n_all, bool),
                           jnp.zeros(n_all, jnp.int32), jnp.full(n_all, -1, jnp.int32), inf,
                           inf, inf)
        nan = jnp.full((n_all, levels), jnp.nan, jnp.float32)
        rec = {"code": jnp.full((n_all, levels), protocol.NOT_REACHED, jnp.int32),
               "fail_step": jnp.full((n_all, levels), -1, jnp.int32),
               "min_head_height_m": nan, "min_torso_zz": nan, "min_seat_margin_m": nan,
               "weight_share": nan, "rest_speed_m_s": nan,
               "overflow": jnp.zeros((n_all, levels), bool)}
        return state, rec

    def _bucket(self, size: int, params, fields, stage_level, world_map):
        """A ``lax.switch`` branch ``(stage, state, rec, alive) -> (state, rec)``: one stage of
        the live worlds gathered into a batch of ``size`` (padding repeats the last world and
        is dropped when the batch is scattered back)."""
        template = (self.data0 if self.impl == "jax"
                    else warp_room.warp_data(self.scene.c_model, size))

        def run(stage, state, rec, alive):
            n_all = alive.shape[0]
            idx = jnp.nonzero(alive, size=size, fill_value=n_all)[0]
            take = jnp.minimum(idx, n_all - 1)
            sub = jax.tree.map(lambda x: x[take], (fields, state))
            level = jnp.maximum(stage_level[stage], 0)  # the settle: level 0's numbers
            new, out = world_map(lambda p, f, s: self._stage_world(p, f, s, stage, level,
                                                                   template),
                                 params, sub)
            state = jax.tree.map(lambda a, b: a.at[idx].set(b, mode="drop"), state, new)
            on = stage_level[stage] >= 0
            rec = {k: jnp.where(on, rec[k].at[idx, level].set(out[k], mode="drop"), rec[k])
                   for k in rec}
            return state, rec
        return run

    def ladder(self, params: ProtocolParams, fields: dict, qpos, ctrl, alive, num_worlds: int,
               required: int, world_map) -> dict:
        """Every world of a batch through the settle and the levels, stage by stage, only the
        live ones stepped (compacted into the smallest bucket that holds them).

        Args:
          fields: the varied model fields of each world (``[N, ...]``); qpos, ctrl: the
            placed states ``[N, nq]``, ``[N, nu]``; alive: ``bool[N]`` worlds to roll out (a
            pose's worlds are ``num_worlds`` in a row); required: worlds of a pose that must
            pass a level (a pose that can no longer stops, as in MuJoCo C).
        Returns:
          Per-world per-level arrays ``[N, L]``: ``code`` (first failure in the level, 0
          passed, ``NOT_REACHED`` not run), ``fail_step`` (its global step, -1 none),
          ``min_head_height_m``, ``min_torso_zz``, ``min_seat_margin_m``, ``weight_share``
          and ``rest_speed_m_s`` (end of the hold), ``overflow`` (Warp ran out of room).
        """
        sch = self.schedule
        n_all, levels = qpos.shape[0], sch.num_levels
        n_stages = sch.total_steps // self.stage_steps
        first = np.arange(n_stages) * self.stage_steps  # each stage's first global step
        stage_level = jnp.asarray(np.where(first >= sch.n_settle,
                                           (first - sch.n_settle) // sch.n_window, -1), jnp.int32)
        state, rec = self._blank(qpos, ctrl, levels)

        branches = [lambda stage, state, rec, alive: (state, rec)]  # nothing left alive
        sizes = self.buckets(n_all)
        branches += [self._bucket(size, params, fields, stage_level, world_map)
                     for size in reversed(sizes)]  # smallest first
        bounds = jnp.asarray(list(reversed(sizes)), jnp.int32)
        pose_of = jnp.arange(n_all) // num_worlds

        def body(carry):
            stage, state, rec, alive, failed = carry
            n_live = jnp.sum(alive.astype(jnp.int32))
            branch = jnp.where(n_live == 0, 0, 1 + jnp.searchsorted(bounds, n_live))
            state, rec = jax.lax.switch(branch, branches, stage, state, rec, alive)
            level = jnp.maximum(stage_level[stage], 0)
            code = rec["code"][:, level]
            bad = alive & (stage_level[stage] >= 0) & (
                (code != protocol.OK) | state.overflow)
            failed = failed | bad
            capped = protocol.cannot_pass(failed, pose_of, n_all // num_worlds, num_worlds,
                                          required, jnp)
            alive = alive & ~failed & ~capped[pose_of]
            return stage + 1, state, rec, alive, failed

        def more(carry):
            stage, _, _, alive, _ = carry
            return (stage < n_stages) & jnp.any(alive)

        init = (jnp.int32(0), state, rec, alive, jnp.zeros(n_all, bool))
        _, _, rec, _, _ = jax.lax.while_loop(more, body, init)
        return rec

    def fields_of(self, variation: Variation) -> dict:
        """The varied model fields of a batch of worlds (``variation`` leaves ``[N, ...]``)."""
        return jax.vmap(lambda v: variation_lib.varied_fields(self.base_fields, self.layout, v,
                                                         jnp))(variation)
