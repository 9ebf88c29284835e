"""A seated pose carried to another seat height: the legs re-solved, everything else kept.

A pose that sits at one height sits half a centimetre higher only if its feet still reach the
floor: placed unchanged, its soles hang ``dh`` above it (or push the seat off the object when
it is lower), and the robot slides off at rest. ``to_height`` keeps the trunk, the arms and the
seat where they are and moves each sole ``dh`` along the torso's vertical, its orientation and
its horizontal place unchanged, by re-solving that leg's five joints below the hip yaw-pitch
(HipPitch, KneePitch, AnklePitch, AnkleRoll, HipRoll; HipYawPitch is one servo for both legs and
stays). The solve is damped Gauss-Newton on the model's own kinematics (MuJoCo C, float64, the
commanded angles, torso upright: what placement sees), within the joint limits. The result is
a candidate, checked like any other pose before anyone is told it holds.
"""

from __future__ import annotations

import mujoco
import numpy as np

from nao_mjx import genome as genome_lib
from nao_mjx import geometry

LEG_JOINTS = ("HipPitch", "KneePitch", "AnklePitch", "AnkleRoll", "HipRoll")
# Metres per radian in the residual: a sole 1° off level weighs as a sole 0.9 mm off place.
ORIENTATION_WEIGHT_M = 0.05
# Weights of the sole's (x, y, z) misplacement: height first (the sole must reach the floor);
# where a joint limit leaves no exact solution (a hip pitch at its limit), the sole gives way
# forward or sideways rather than hanging in the air.
POSITION_WEIGHT = np.array([0.2, 0.2, 1.0])
ITERATIONS = 30
DAMPING = 1e-6  # Levenberg-Marquardt damping [m²]
TOLERANCE_M = 1e-6


def _rotation_error(current, target):
    """The small rotation [3] (rad) that turns ``current`` [3, 3] into ``target``."""
    return 0.5 * sum(np.cross(current[:, i], target[:, i]) for i in range(3))


class _Kinematics:
    """The robot's forward kinematics at a genome, torso upright at the origin."""

    def __init__(self, scene):
        self.m = scene.c_model
        self.d = mujoco.MjData(self.m)
        self.ids = scene.ids
        self.head = np.zeros(2)

    def soles(self, genome):
        """(position [2, 3], orientation [2, 3, 3]) of the left and right soles."""
        m, d, b = self.m, self.d, self.ids.base_qpos
        mujoco.mj_resetData(m, d)
        d.qpos[self.ids.joint_qpos] = genome_lib.genome_to_joints(
            np.asarray(genome, np.float64), self.head)
        d.qpos[b:b + 7] = geometry.UPRIGHT_BASE
        mujoco.mj_kinematics(m, d)
        ids = [self.ids.sites[f"foot_{s}"] for s in "LR"]
        return (d.site_xpos[ids].copy(), d.site_xmat[ids].reshape(2, 3, 3).copy())


def _residual(kin, genome, side: int, target_pos, target_mat):
    pos, mat = kin.soles(genome)
    return np.concatenate([POSITION_WEIGHT * (pos[side] - target_pos),
                           ORIENTATION_WEIGHT_M * _rotation_error(mat[side], target_mat)])


def _step(jac, r, q, lower, upper):
    """A damped Gauss-Newton step of the joints ``q`` that leaves a joint at a limit there when
    the step would push it past (its column drops out and the others make up for it)."""
    free = np.ones(q.size, bool)
    for _ in range(q.size):
        j = jac * free
        step = np.linalg.solve(j.T @ j + DAMPING * np.eye(q.size), -j.T @ r)
        blocked = free & (((q <= lower) & (step < 0)) | ((q >= upper) & (step > 0)))
        if not blocked.any():
            return step * free
        free &= ~blocked
    return np.zeros_like(q)


def to_height(scene, genome, dh_m: float) -> np.ndarray:
    """``genome`` f32[22] with its legs re-solved for a seat ``dh_m`` [m] higher (negative:
    lower); returns a genome f32[22] inside the joint limits."""
    kin = _Kinematics(scene)
    g = np.asarray(genome, np.float64).copy()
    pos0, mat0 = kin.soles(g)
    lower = genome_lib.LOWER.astype(np.float64)
    upper = genome_lib.UPPER.astype(np.float64)
    for side, s in enumerate("LR"):
        idx = np.array([genome_lib.GENE_INDEX[s + j] for j in LEG_JOINTS])
        target = pos0[side] - np.array([0.0, 0.0, dh_m])
        for _ in range(ITERATIONS):
            r = _residual(kin, g, side, target, mat0[side])
            if np.linalg.norm(r) < TOLERANCE_M:
                break
            jac = np.empty((r.size, idx.size))
            for k, i in enumerate(idx):  # central differences: 10 kinematics a step, cheap
                e = np.zeros_like(g)
                e[i] = 1e-6
                jac[:, k] = (_residual(kin, g + e, side, target, mat0[side])
                             - _residual(kin, g - e, side, target, mat0[side])) / 2e-6
            g[idx] = np.clip(g[idx] + _step(jac, r, g[idx], lower[idx], upper[idx]),
                             lower[idx], upper[idx])
    return g.astype(np.float32)


def sole_error_m(scene, genome, moved, dh_m: float) -> np.ndarray:
    """How far [m] ``moved``'s soles are from where ``to_height`` aims them, per axis
    (x, y, z: the largest of the two soles; 0: exact)."""
    kin = _Kinematics(scene)
    pos0, _ = kin.soles(genome)
    pos1, _ = kin.soles(moved)
    return np.abs(pos1 - pos0 + np.array([0.0, 0.0, dh_m])).max(axis=0)
