"""The height-discovery motion (paper §IV, Fig. 2), engine-free: what both engines run.

NAO stands with its back to the object, heels ``heel_gap_m`` in front of the object's near
surface (the paper leaves walking up to the object out of scope). A precomputed, cosine-eased
path bends both knees, dorsiflexes both ankles (``ankle_share`` of the knee, so the feet stay
flat) and flexes both hips so that the whole-body centre of mass stays over the feet, moving
from where it stands to ``com_end_x_m`` ahead of the ankles (the support polygon is the soles,
x -30..+70 mm). The arms point forward, as in the paper's zero pose. The path is computed once,
host side, from the robot's kinematics alone: it knows nothing of the object.

The motion stops at the first contact of the hips (pelvis shell or the backs of the thighs,
``nao.SEAT_GEOMS``) with the object; the servos then hold that crouch, the paper's "initial
sitting pose" (Fig. 2(e)). The discovered height is read from that contact as a touch sensor
would (``height_from_contact``). The engines: ``nao_mjx.discover`` (MJX, batched over scenes)
and ``nao_mjx.discover.discover_c`` (plain MuJoCo).
"""

from __future__ import annotations

import dataclasses
import functools

import mujoco
import numpy as np

from nao_mjx import geometry, nao, scene as scene_lib
from nao_mjx.config import DiscoveryConfig

# Geoms allowed on the floor: the soles. Any other robot geom on the floor is a fall.
SOLE_GEOMS = ("heel_L", "toe_L", "heel_R", "toe_R")
# Height of the heel capsules' tops above the sole [m]: the level at which the start stance
# measures the gap to the object's near surface.
_HEEL_TOP_M = 0.024


class DiscoveryError(RuntimeError):
    """The lowering motion touched nothing, or the robot fell."""


@dataclasses.dataclass(frozen=True)
class Discovery:
    """What one discovery run found (heights in cm; times in s)."""

    object: str | None
    true_height_cm: float
    height_cm: float  # discovered (NaN when nothing was touched)
    touched: bool
    fallen: bool
    contact_time_s: float
    phase: float  # path phase at contact (0 standing .. 1 deepest crouch)
    joints: np.ndarray  # f64[24] servo targets held at the end: the initial sitting pose
    qpos: np.ndarray  # f64[nq] final state
    engine: str  # "mjx" or "mujoco"

    @property
    def error_cm(self) -> float:
        return self.height_cm - self.true_height_cm

    def check(self) -> "Discovery":
        """Raise ``DiscoveryError`` unless the hips touched the object and the robot stood."""
        where = (f"{self.object} of {self.true_height_cm:g} cm" if self.object
                 else "a scene without an object")
        if self.fallen:
            raise DiscoveryError(f"height discovery failed on {where}: the robot fell during "
                                 "the lowering motion")
        if not self.touched:
            lo, hi = scene_lib.HEIGHT_RANGE_CM
            raise DiscoveryError(
                f"height discovery failed on {where}: the hips touched nothing during the "
                f"lowering motion (object absent, out of reach, or outside {lo:g}..{hi:g} cm)")
        return self


# ---------------------------------------------------------------------------------------------
# Host side: the predefined path and the start stance.
# ---------------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=1)
def _limits():
    lo, hi = zip(*(nao.joint_limits_rad(n) for n in nao.JOINT_NAMES))
    return np.array(lo), np.array(hi)


def _joint_vector(knee, ankle, hip) -> np.ndarray:
    """24 hinge angles: legs as given (both sides), arms forward, everything else zero (the
    zero pose; ElbowRoll's range stops 2 deg short of zero, so clipped to it)."""
    q = np.zeros(nao.NUM_JOINTS)
    index = {n: i for i, n in enumerate(nao.JOINT_NAMES)}
    for s in "LR":
        q[index[s + "KneePitch"]] = knee
        q[index[s + "AnklePitch"]] = ankle
        q[index[s + "HipPitch"]] = hip
    return np.clip(q, *_limits())


class _Kinematics:
    """Feet-flat forward kinematics of the floor-only model (host, float64)."""

    def __init__(self):
        self.scene = scene_lib.build_scene(None)
        m = self.scene.mj_model
        self.m, self.d = m, mujoco.MjData(m)
        self.foot = m.body("LFoot").id
        self.heel = m.geom("heel_L").id

    def stand(self, joints) -> np.ndarray:
        """qpos with ``joints``, the soles flat on the floor, the ankles at x = 0."""
        ids, b, m, d = self.scene.ids, self.scene.ids.base_qpos, self.m, self.d
        qpos = m.qpos0.copy()
        qpos[ids.joint_qpos] = joints
        qpos[b:b + 7] = geometry.UPRIGHT_BASE
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        rot = d.xmat[self.foot].reshape(3, 3)
        pitch = np.arctan2(rot[0, 2], rot[0, 0])  # the foot's pitch about y
        qpos[b + 3:b + 7] = (np.cos(-pitch / 2), 0.0, np.sin(-pitch / 2), 0.0)
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        qpos[b] -= d.xpos[self.foot][0]
        qpos[b + 2] -= scene_lib.lowest_robot_point(self.scene, d)
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        return qpos

    def com_x(self, joints) -> float:
        self.stand(joints)
        return float(self.d.subtree_com[self.scene.ids.torso_body][0])

    def heel_back_x(self, joints) -> float:
        self.stand(joints)
        return float(self.d.geom_xpos[self.heel][0] - self.m.geom_size[self.heel, 0])


@functools.lru_cache(maxsize=1)
def _kinematics() -> _Kinematics:
    """One floor-only model for all host-side path and stance computations."""
    return _Kinematics()


@functools.lru_cache(maxsize=8)
def _path_cached(cfg: DiscoveryConfig) -> np.ndarray:
    kin = _kinematics()
    hip_lo, hip_hi = nao.joint_limits_rad("LHipPitch")
    ankle_lo, _ = nao.joint_limits_rad("LAnklePitch")
    com_start = kin.com_x(_joint_vector(0.0, 0.0, 0.0))
    rows = []
    for s in np.linspace(0.0, 1.0, cfg.path_points):
        knee = s * np.deg2rad(cfg.knee_max_deg)
        ankle = max(-cfg.ankle_share * knee, ankle_lo)
        target = com_start + (cfg.com_end_x_m - com_start) * (3 * s * s - 2 * s ** 3)
        # CoM x falls monotonically as the hip flexes (the trunk leans forward): bisection.
        lo, hi = hip_lo, hip_hi
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if kin.com_x(_joint_vector(knee, ankle, mid)) > target:
                lo = mid
            else:
                hi = mid
        rows.append(_joint_vector(knee, ankle, 0.5 * (lo + hi)))
    return np.asarray(rows)


def motion_path(cfg: DiscoveryConfig | None = None) -> np.ndarray:
    """The predefined path ``f64[path_points, 24]`` of hinge angles [rad], phase 0 -> 1."""
    return _path_cached(DiscoveryConfig() if cfg is None else cfg).copy()


def start_qpos(scene, cfg: DiscoveryConfig | None = None) -> np.ndarray:
    """qpos: the path's first pose, back to the object, heels ``heel_gap_m`` from its near
    surface (measured at heel height, as a range sensor at the feet would)."""
    cfg = DiscoveryConfig() if cfg is None else cfg
    kin = _kinematics()
    joints = motion_path(cfg)[0]
    heel_back = kin.heel_back_x(joints)  # relative to the ankles
    m = scene.mj_model
    if scene.object == "box":
        near = float(m.geom_size[scene.ids.object_geom, 0])
    elif scene.object == "ball":
        r = float(m.geom_size[scene.ids.object_geom, 0])
        near = float(np.sqrt(r * r - (r - min(_HEEL_TOP_M, r)) ** 2))
    else:
        near = 0.06  # floor only: stand where a box's front face would be
    ankle_x = near + cfg.heel_gap_m - heel_back
    qpos = scene.mj_model.qpos0.copy()
    qpos_kin = kin.stand(joints)
    ids, b = scene.ids, scene.ids.base_qpos
    qpos[ids.joint_qpos] = joints
    qpos[b:b + 7] = qpos_kin[kin.scene.ids.base_qpos:kin.scene.ids.base_qpos + 7]
    qpos[b] += ankle_x
    qpos[b + 2] += 0.001
    return qpos


def ease(t, duration):
    """Cosine ease 0 -> 1 over ``duration`` (zero velocity at both ends), then 1."""
    u = np.clip(t / duration, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * u)


def path_at(path, phase, xp=np):
    """Linear interpolation of the path table at phase in [0, 1] -> ``[24]``."""
    n = path.shape[0] - 1
    x = xp.clip(phase, 0.0, 1.0) * n
    i = xp.clip(xp.floor(x), 0, n - 1).astype(np.int32)
    w = x - i
    return path[i] * (1 - w) + path[i + 1] * w


def height_from_contact(obj, z, normal_z, xp=np):
    """Object top [m] from a touch at height ``z`` with surface normal z-component."""
    if obj == "ball":
        return 2.0 * z / (1.0 + xp.abs(normal_z))
    return z


class Static:
    """Everything static a discovery rollout needs from a scene."""

    def __init__(self, scene, cfg: DiscoveryConfig):
        m = scene.mj_model
        self.object = scene.object
        self.dt = float(m.opt.timestep)
        self.n_steps = int(round((cfg.duration_s + cfg.hold_s) / self.dt))
        self.duration = cfg.duration_s
        self.head_min = cfg.head_min_m
        self.ids = scene.ids
        soles = {m.geom(g).id for g in SOLE_GEOMS}
        self.non_sole = np.array([g for g in scene.ids.robot_geoms if g not in soles], np.int32)
        self.nu_robot = len(nao.ACTUATED_JOINTS)
        self.nu = m.nu
