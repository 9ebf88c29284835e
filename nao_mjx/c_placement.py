"""Seated placement in plain MuJoCo: the half of ``nao_mjx.mujoco_c.CEngine`` that puts a pose
on its seat (``geometry.place`` on MuJoCo's kinematics and contacts, float64) before the ladder
rolls it out. ``CPlacement`` holds the scene's model, ids, capsule sizes and a scratch
``MjData``; ``CEngine`` is one, with the ladder added."""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from nao_mjx import genome as genome_lib
from nao_mjx import geometry
from nao_mjx.protocol import ProtocolParams

FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS


class Placement(NamedTuple):
    """One placed world (host, float64)."""

    state: np.ndarray  # f64[nstate] FULLPHYSICS state
    ctrl: np.ndarray  # f64[nu] servo targets (object actuator 0)
    placed: bool
    shift_m: float  # how far the robot was moved out of the floor/object
    penetration_m: float


class CPlacement:
    """Seated placement of a box or ball ``Scene`` (``geometry.PlacementEngine`` in plain
    MuJoCo, on its ``c_model``): the base of ``CEngine``."""

    def __init__(self, scene):
        self.scene, self.obj, self.ids = scene, scene.object, scene.ids
        self.model = m = scene.c_model
        self._scratch = mujoco.MjData(m)
        self.nstate = mujoco.mj_stateSize(m, FULLPHYSICS)
        capsule = m.geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE
        self.radius = m.geom_size[:, 0].copy()  # every geom's [m]; spheres: half length 0
        self.half_length = np.where(capsule, m.geom_size[:, 1], 0.0)
        self.seat = self.ids.seat_geoms
        # geometry.PlacementEngine's sizes (its readers: robot_contacts, settle)
        self.seat_ids, self.base_qpos, self.nu = self.seat, self.ids.base_qpos, m.nu
        self.seat_radius = self.radius[self.seat]
        self.seat_half_length = self.half_length[self.seat]
        self.actuator_joint = self.ids.actuator_joint
        self.object_half_xy = m.geom_size[self.ids.object_geom, :2].copy()
        self.is_robot = np.zeros(m.ngeom, bool)
        self.is_robot[self.ids.robot_geoms] = True

    def _robot_contacts(self, d: mujoco.MjData):
        """(dist [n], normal [n, 3], robot is geom 1 [n]) of the contacts that touch the
        robot (copies of MuJoCo's contact list)."""
        c = d.contact
        first, second = self.is_robot[c.geom1], self.is_robot[c.geom2]
        robot = first | second
        return c.dist[robot], c.frame[robot, :3], first[robot]

    def _penetration(self, d: mujoco.MjData) -> float:
        dist = self._robot_contacts(d)[0]
        return max(0.0, -float(dist.min())) if dist.size else 0.0

    def self_penetration(self, genome, params: ProtocolParams) -> float:
        """``geometry.self_penetration`` of a genome's pose (kinematics only)."""
        up = self.upright(genome, params)
        return float(geometry.self_penetration(
            up.geom_xpos, up.geom_xmat, self.radius, self.half_length, self.ids.self_pairs,
            self.ids.self_allowance_m))

    def upright(self, genome, params: ProtocolParams) -> geometry.Upright:
        """A genome's pose, torso upright at the origin, after kinematics (float64)."""
        m, d, ids, b = self.model, self._scratch, self.ids, self.ids.base_qpos
        joints = genome_lib.genome_to_joints(np.asarray(genome, np.float64),
                                             np.asarray(params.head_rad, np.float64))
        mujoco.mj_resetData(m, d)
        d.qpos[ids.joint_qpos] = joints
        d.qpos[b:b + 7] = geometry.UPRIGHT_BASE
        mujoco.mj_kinematics(m, d)
        return geometry.Upright(d.qpos.copy(), d.qpos[ids.joint_qpos].copy(),
                                d.geom_xpos.copy(), d.geom_xmat.reshape(-1, 3, 3).copy(),
                                d.site_xpos[ids.sites["hips"]].copy())

    def robot_contacts(self, qpos):
        """``geometry.PlacementEngine.robot_contacts`` (kinematics and collision at qpos)."""
        m, d = self.model, self._scratch
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        return tuple(np.array(x) for x in self._robot_contacts(d))

    def settle(self, qpos, ctrl):
        """``geometry.PlacementEngine.settle``: forward at qpos; the FULLPHYSICS state."""
        m, d = self.model, self._scratch
        d.qpos[:] = qpos
        d.ctrl[:] = ctrl
        mujoco.mj_forward(m, d)
        state = np.empty(self.nstate)
        mujoco.mj_getState(m, d, state, FULLPHYSICS)
        return self._penetration(d), state

    def place(self, genome, hips_offset, params: ProtocolParams) -> Placement:
        """Seated placement of one genome in one world (``geometry.place``)."""
        p = as_f64(params)
        placed, shift, residual, state, ctrl = geometry.place(
            self, self.upright(genome, p), np.asarray(hips_offset, np.float64), p)
        return Placement(state, ctrl, bool(placed), float(shift), float(residual))


def as_f64(params: ProtocolParams) -> ProtocolParams:
    """``params`` as float64 numpy arrays (what plain MuJoCo runs on)."""
    return ProtocolParams(*(np.asarray(v, np.float64) for v in params))


def limb_overlap_mm(scene, genome, fitness_cfg, seat_height_cm: float) -> float:
    """How deep [mm] two limbs of ``genome``'s pose (the pairs of ``nao.self_check_pairs``)
    lie inside each other beyond what they do at the zero pose: the placement check's
    ``geometry.self_penetration`` of the commanded pose. That check passes a pose up to
    ``fitness.self_penetration_max_m`` (5 mm), and self-collision is off in the simulation,
    so two heels 5 mm inside each other sit there as if apart; on a robot they would press on
    each other (``atlas_entry.limbs_overlap``, ``summary.limbs_line``). Kinematics only."""
    from nao_mjx import protocol

    p = protocol.params_from_config(scene.object, fitness_cfg, seat_height_cm / 100.0)
    return round(1000.0 * CPlacement(scene).self_penetration(genome, p), 3)
