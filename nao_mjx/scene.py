"""Host side: floor + NAO + object (box or ball) at a height -> compiled MuJoCo models, cached ids.

The object's top is at ``height_cm`` above the floor and its centre at the world origin. The box
is a block on a lateral slide joint driven by a shake-table servo; the ball (diameter = height)
is a free body that can roll, pushed by a force actuator along -x. Every contact is an explicit
contact pair: robot-floor, robot-object and (ball only) object-floor; no self-collision (limbs
inside limbs are caught at placement: ``geometry.self_penetration``).
"""

from __future__ import annotations

import dataclasses
import functools
import re

import mujoco
import numpy as np

from nao_mjx import geometry, nao, runtime
from nao_mjx import variation as variation_lib
from nao_mjx.config import PhysicsConfig, SceneConfig
from nao_mjx.scene_spec import scene_spec

MJX_IMPLS = ("jax", "warp")

OBJECTS = ("box", "ball")
# Accepted object heights [cm]. The height-discovery crouch (feet flat, CoM over them) reaches
# a box down to 9 cm and a ball down to 10 cm (NOTES.md, "Height discovery"): NAO's knees
# (121 deg) and hips (-88 deg) stop it there; 12 cm keeps a margin. Above 20 cm the hips (24.8 cm
# above the soles when standing) would barely flex, so no pose would count as sitting.
HEIGHT_RANGE_CM = (12.0, 20.0)


class SceneError(ValueError):
    """Bad scene request (unknown object, height out of range)."""


def _quiet_solver_iterations(mx):
    """MuJoCo Warp prints a line per world and step where Newton or its line search stops at
    its iteration cap (4 each, as in MuJoCo C and MJX-JAX, by choice: NOTES.md, "Speed
    levers"; 227 such lines in one GPU-preset generation); keep its other overflow warnings
    (lost contacts or constraint rows), which the fitness also flags."""
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType

    impl = mx.opt._impl
    quiet = int(impl.warn_overflow) & ~int(OverflowType.ITERATIONS) & ~int(
        OverflowType.LS_ITERATIONS)
    return mx.replace(opt=mx.opt.replace(_impl=impl.replace(warn_overflow=quiet)))


def resolve_impl(impl: str) -> str:
    """``auto`` -> ``warp`` where warp-lang imports and JAX runs on a CUDA GPU, else ``jax``."""
    if impl != "auto":
        return impl
    import importlib.util

    import jax

    if jax.default_backend() == "gpu" and importlib.util.find_spec("warp") is not None:
        return "warp"
    return "jax"


def check_object(name) -> str:
    """Validate an object name; returns it."""
    if name not in OBJECTS:
        raise SceneError(f"unknown object {name!r}; choose one of: {', '.join(OBJECTS)}")
    return name


_NUMBER = re.compile(r"[+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]+)?")


def check_height_cm(height_cm) -> float:
    """Validate an object height in cm; returns it as float. Text must be a plain decimal
    number (no underscores, no non-ASCII digits: Python's float() would take those)."""
    if isinstance(height_cm, str) and not _NUMBER.fullmatch(height_cm.strip()):
        raise SceneError(f"height must be a number of centimetres, got {height_cm!r}")
    try:
        value = float(height_cm)
    except (TypeError, ValueError):
        raise SceneError(f"height must be a number of centimetres, got {height_cm!r}") from None
    lo, hi = HEIGHT_RANGE_CM
    if not np.isfinite(value) or not lo <= value <= hi:
        raise SceneError(f"height {height_cm} cm is outside the accepted range {lo:g}..{hi:g} cm")
    return value


@dataclasses.dataclass(frozen=True)
class SceneIds:
    """Indices resolved once at build time (all numpy, usable as static data on device)."""

    base_qpos: int  # qpos address of the robot's free joint (7 values: xyz, quat wxyz)
    base_dof: int  # dof address of the robot's free joint (6 values)
    joint_qpos: np.ndarray  # i32[24] qpos address of each hinge, nao.JOINT_NAMES order
    joint_dof: np.ndarray  # i32[24] dof address of each hinge
    actuator_joint: np.ndarray  # i32[23] index into nao.JOINT_NAMES for each robot servo
    object_actuator: int  # box: shake-table servo (ctrl = target [m]); ball: push [N] along -x
    torso_body: int
    object_body: int  # -1 when absent
    object_qpos: int  # qpos address of the ball's free joint / the box's slide, -1 when absent
    object_dof: int
    object_geom: int  # -1 when absent
    floor_geom: int
    robot_geoms: np.ndarray  # i32[k] collision geoms of the robot
    seat_geoms: np.ndarray  # i32[3] pelvis and thighs: what rests on the object when seated
    sites: dict  # name -> site id
    self_pairs: np.ndarray  # i32[n, 2] robot-robot geom pairs checked at placement
    self_allowance_m: np.ndarray  # f64[n] what those pairs overlap at the zero pose
    variation: variation_lib.VariationLayout  # where the realistic variation lands in the model


@dataclasses.dataclass(frozen=True)
class Scene:
    """A compiled scene. ``object`` is None for the floor-only scene used in tests.

    Its models, one per purpose (the physics of all of them is bit-identical: tested):
      ``mj_model``: with textures, no sensors: pictures and video, host-side kinematics
        (placement helpers, discovery), and MJX-JAX (``mjx_model_of("jax")``), which has no
        contact sensor with subtree matching;
      ``c_model``: no textures (72 KB: a copy per variation world), with ``C_SENSORS`` and
        the seat's contact force: MuJoCo C (fitness, checks, the independent check) and
        MJX-Warp (``mjx_model_of("warp")``).
    """

    object: str | None
    height_cm: float
    mj_model: mujoco.MjModel
    ids: SceneIds
    physics: PhysicsConfig
    config: SceneConfig

    @property
    def height_m(self) -> float:
        return self.height_cm / 100.0

    def spec(self, *, visual: bool = True, sensors: bool = False) -> mujoco.MjSpec:
        """A fresh ``mujoco.MjSpec`` of this scene (``scene_spec``): ``mj_model`` by default,
        ``c_model`` with ``visual=False, sensors=True``; ``.to_xml()`` gives its MJCF."""
        return scene_spec(self.object, self.height_m, self.physics, self.config,
                          visual=visual, sensors=sensors)

    @property
    def mjx_model(self):
        """The MJX model of ``physics.impl`` (device side), built once per scene."""
        return self.mjx_model_of(resolve_impl(self.physics.impl))

    def mjx_model_of(self, impl: str):
        """The MJX model for implementation ``jax`` (from ``mj_model``) or ``warp`` (from
        ``c_model``, whose contact sensor Warp computes), built once per scene and impl."""
        cache = self.__dict__.setdefault("_mjx_models", {})
        if impl not in cache:
            from mujoco import mjx  # device side stays an import away from model building

            source = self.mj_model if impl == "jax" else self.c_model
            mx = mjx.put_model(source, impl=impl, device=runtime.local_device())
            if impl == "warp":
                mx = _quiet_solver_iterations(mx)
            cache[impl] = mx
        return cache[impl]

    @functools.cached_property
    def c_model(self) -> mujoco.MjModel:
        """The same physics without textures and with the ``scene_spec.C_SENSORS`` (class
        docstring); ids equal ``ids``."""
        m = self.spec(visual=False, sensors=True).compile()
        assert (m.nbody, m.ngeom, m.nu, m.npair) == (self.mj_model.nbody, self.mj_model.ngeom,
                                                     self.mj_model.nu, self.mj_model.npair)
        return m

    @property
    def object_kv_over_kp(self) -> float:
        """kv/kp [s] of the box's shake-table servo (its velocity feed-forward gain); 0 for the
        ball's force actuator."""
        if self.object != "box":
            return 0.0
        a = self.ids.object_actuator
        return float(-self.mj_model.actuator_biasprm[a, 2] / self.mj_model.actuator_gainprm[a, 0])

    def joints_to_ctrl(self, joints, xp=np):
        """Hinge vector ``[..., 24]`` -> servo targets ``[..., 23]``."""
        return xp.asarray(joints)[..., self.ids.actuator_joint]


def _ids(m: mujoco.MjModel, obj: str | None) -> SceneIds:
    """The ids the engines read, by MuJoCo's named accessors (``m.geom(name).id``: a name
    the model lacks is a KeyError naming it, never a silent -1)."""
    def geom(name):
        return m.geom(name).id

    def jid(name):
        return m.joint(name).id

    self_pairs = np.array([(geom(a), geom(b)) for a, b in nao.self_check_pairs()], np.int32)
    joint_ids = [jid(n) for n in nao.JOINT_NAMES]
    base = jid("base")
    actuator_joint = np.array([nao.JOINT_NAMES.index(
        m.joint(int(m.actuator_trnid[a, 0])).name)
        for a in range(len(nao.ACTUATED_JOINTS))], dtype=np.int32)
    drive = {"box": "box_drive", "ball": "ball_push"}.get(obj)
    obj_act = m.actuator(drive).id if drive else -1
    obj_joint = {"ball": "ball_free", "box": "box_slide"}.get(obj)
    obj_jid = jid(obj_joint) if obj_joint else -1
    return SceneIds(
        base_qpos=int(m.jnt_qposadr[base]), base_dof=int(m.jnt_dofadr[base]),
        joint_qpos=np.array([m.jnt_qposadr[j] for j in joint_ids], dtype=np.int32),
        joint_dof=np.array([m.jnt_dofadr[j] for j in joint_ids], dtype=np.int32),
        actuator_joint=actuator_joint,
        object_actuator=int(obj_act),
        torso_body=m.body(nao.ROOT_BODY).id,
        object_body=int(m.jnt_bodyid[obj_jid]) if obj_jid >= 0 else -1,
        object_qpos=int(m.jnt_qposadr[obj_jid]) if obj_jid >= 0 else -1,
        object_dof=int(m.jnt_dofadr[obj_jid]) if obj_jid >= 0 else -1,
        object_geom=geom("object") if obj is not None else -1,
        floor_geom=geom("floor"),
        robot_geoms=np.array([geom(g) for g in nao.collision_geoms()], dtype=np.int32),
        seat_geoms=np.array([geom(g) for g in nao.SEAT_GEOMS], dtype=np.int32),
        sites={name: m.site(name).id for name in nao.sites()},
        self_pairs=self_pairs,
        self_allowance_m=_zero_pose_overlap(m, self_pairs),
        variation=_variation_layout(m, obj),
    )


def _zero_pose_overlap(m: mujoco.MjModel, pairs: np.ndarray) -> np.ndarray:
    """What each listed robot-robot pair already overlaps [m] at the zero pose (>= 0)."""
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    half = np.where(m.geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE, m.geom_size[:, 1], 0.0)
    p0, p1 = geometry.capsule_segments(d.geom_xpos, d.geom_xmat.reshape(-1, 3, 3), half)
    a, b = pairs[:, 0], pairs[:, 1]
    dist = (geometry.segment_distance(p0[a], p1[a], p0[b], p1[b]) - m.geom_size[a, 0]
            - m.geom_size[b, 0])
    return np.maximum(-dist, 0.0)


def _variation_layout(m: mujoco.MjModel, obj: str | None) -> variation_lib.VariationLayout:
    floor = m.geom("floor").id
    pair_geoms = np.stack([m.pair_geom1, m.pair_geom2], axis=1)
    with_floor = np.any(pair_geoms == floor, axis=1)
    torso = m.body(nao.ROOT_BODY).id
    robot = np.array([b for b in range(m.nbody) if b == torso or m.body_rootid[b] == torso],
                     np.int32)
    body = {"box": "box", "ball": "ball"}.get(obj)
    return variation_lib.VariationLayout(
        floor_pairs=np.flatnonzero(with_floor).astype(np.int32),
        object_pairs=np.flatnonzero(~with_floor).astype(np.int32),
        robot_bodies=robot, servos=np.arange(len(nao.ACTUATED_JOINTS), dtype=np.int32),
        object_body=m.body(body).id if body else -1)


def build_scene(obj: str | None, height_cm: float = 15.0, *,
                physics: PhysicsConfig | None = None,
                config: SceneConfig | None = None) -> Scene:
    """Compile floor + NAO + object.

    Args:
      obj: ``"box"``, ``"ball"``, or None for the floor alone.
      height_cm: the object's top above the floor [cm], inside ``HEIGHT_RANGE_CM``.
      physics, config: solver and scene settings (the defaults when None).
    Returns:
      A ``Scene`` with the compiled ``mj_model`` and resolved ids.
    Raises:
      SceneError: unknown object or height out of range.
    """
    physics = PhysicsConfig() if physics is None else physics
    config = SceneConfig() if config is None else config
    if obj is not None:
        check_object(obj)
        height_cm = check_height_cm(height_cm)
    mj_model = scene_spec(obj, height_cm / 100.0, physics, config).compile()
    return Scene(obj, float(height_cm), mj_model, _ids(mj_model, obj), physics, config)


# ---------------------------------------------------------------------------------------------
# Host-side placement helpers (plain MuJoCo).
# ---------------------------------------------------------------------------------------------

def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def lowest_robot_point(scene: Scene, data: mujoco.MjData, geoms=None) -> float:
    """Lowest z [m] of the robot's collision geoms (capsules and spheres) after kinematics.

    Args:
      geoms: geom ids to consider; all robot collision geoms when None.
    """
    m = scene.mj_model
    ids = scene.ids.robot_geoms if geoms is None else np.asarray(geoms)
    return float(geometry.lowest_point_z(
        data.geom_xpos[ids], data.geom_xmat[ids].reshape(-1, 3, 3), m.geom_size[ids, 0],
        m.geom_size[ids, 1], m.geom_type[ids] == mujoco.mjtGeom.mjGEOM_CAPSULE))


def standing_qpos(scene: Scene, posture: str = "Stand", xy=(-0.5, 0.0), yaw: float = 0.0,
                  clearance_m: float = 0.001) -> np.ndarray:
    """qpos with the robot in a NAOqi posture, soles ``clearance_m`` above the floor.

    Args:
      posture: a posture name of the reference sheet (``Stand``, ``StandInit``, ...).
      xy: torso position on the floor [m]; yaw: heading [rad] (0 = facing +x).
    """
    m = scene.mj_model
    d = mujoco.MjData(m)
    qpos = m.qpos0.copy()
    angles = nao.posture_rad(posture)
    qpos[scene.ids.joint_qpos] = [angles[n] for n in nao.JOINT_NAMES]
    b = scene.ids.base_qpos
    qpos[b:b + 3] = (xy[0], xy[1], 1.0)
    qpos[b + 3:b + 7] = _yaw_quat(yaw)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    qpos[b + 2] -= lowest_robot_point(scene, d) - clearance_m
    return qpos


def posture_ctrl(scene: Scene, qpos: np.ndarray) -> np.ndarray:
    """All actuator targets ``[nu]``: the servos hold the joint angles of ``qpos``; the shake
    table (box scenes) holds the box where it is; the ball is not pushed."""
    ctrl = np.zeros(scene.mj_model.nu)
    ctrl[:len(nao.ACTUATED_JOINTS)] = scene.joints_to_ctrl(qpos[scene.ids.joint_qpos])
    if scene.object == "box":
        ctrl[scene.ids.object_actuator] = qpos[scene.ids.object_qpos]
    return ctrl
