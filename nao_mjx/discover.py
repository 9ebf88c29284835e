"""Height discovery (paper §IV, Fig. 2): a predefined lowering motion finds the object's top.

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
would: the contact point's height ``z`` for the flat-topped box; for the ball, which rests on
the floor, the sphere through the contact point with the sensed surface normal ``n``
(height = 2 z / (1 + n_z)), so a touch off the ball's crown still gives its top.

``discover(scene)`` runs it as one jitted MJX rollout (``discover_batch`` for several scenes of
one object at once); ``nao_mjx.mujoco_c.discover(scene)`` runs the same motion in plain
MuJoCo C. Both raise ``DiscoveryError`` when nothing is touched or the robot falls: never a silent
fallback to the true height.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from nao_mjx import nao, runtime, scene as scene_lib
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
        self.foot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "LFoot")
        self.heel = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "heel_L")

    def stand(self, joints) -> np.ndarray:
        """qpos with ``joints``, the soles flat on the floor, the ankles at x = 0."""
        ids, b, m, d = self.scene.ids, self.scene.ids.base_qpos, self.m, self.d
        qpos = m.qpos0.copy()
        qpos[ids.joint_qpos] = joints
        qpos[b:b + 7] = (0, 0, 1, 1, 0, 0, 0)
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


# ---------------------------------------------------------------------------------------------
# Device side: one jitted MJX rollout per scene (batched over scenes of one object).
# ---------------------------------------------------------------------------------------------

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
        geom = functools.partial(mujoco.mj_name2id, m, mujoco.mjtObj.mjOBJ_GEOM)
        soles = {geom(g) for g in SOLE_GEOMS}
        self.non_sole = np.array([g for g in scene.ids.robot_geoms if g not in soles], np.int32)
        self.nu_robot = len(nao.ACTUATED_JOINTS)
        self.nu = m.nu


def _stack_models(scenes):
    """One batched ``mjx.Model`` for scenes of one object type.

    Scenes of one object differ only in array fields (object size, its body's position and
    inertia, bounds) and in their name string, a static field of no physical meaning; the
    first scene's static fields serve all.
    """
    if len({s.object for s in scenes}) != 1:
        raise ValueError("discover_batch needs scenes of one object type")
    # Discovery reads MJX-JAX's contact list: it runs on the jax implementation whatever
    # physics.impl says (one rollout per scene; its speed does not matter).
    leaves0, treedef = jax.tree.flatten(scenes[0].mjx_model_of("jax"))
    others = [jax.tree.leaves(s.mjx_model_of("jax")) for s in scenes[1:]]
    if any(len(o) != len(leaves0) for o in others):
        raise ValueError("discover_batch needs scenes built with the same settings")
    return jax.tree.unflatten(treedef, [jnp.stack(xs) for xs in zip(leaves0, *others)])


def _mjx_rollout(static: Static, path: jax.Array):
    ids = static.ids
    obj_geom, floor_geom = ids.object_geom, ids.floor_geom

    def world(mx, qpos0):
        d = mjx.make_data(mx)
        ctrl0 = jnp.zeros(static.nu, jnp.float32).at[:static.nu_robot].set(
            path_at(path, 0.0, jnp)[ids.actuator_joint])
        d = mjx.forward(mx, d.replace(qpos=qpos0, ctrl=ctrl0))

        def step(carry, k):
            d, touched, phase, z, nz, t_c, fallen = carry
            t = k.astype(jnp.float32) * static.dt
            free_phase = 0.5 - 0.5 * jnp.cos(jnp.pi * jnp.clip(t / static.duration, 0.0, 1.0))
            phase = jnp.where(touched, phase, free_phase)
            target = path_at(path, phase, jnp)[ids.actuator_joint]
            d = mjx.step(mx, d.replace(ctrl=d.ctrl.at[:static.nu_robot].set(target)))
            c = d._impl.contact
            on_object = jnp.any(c.geom == obj_geom, axis=-1) & jnp.any(
                jnp.isin(c.geom, ids.seat_geoms), axis=-1) & (c.dist < 0)
            deepest = jnp.argmin(jnp.where(on_object, c.dist, jnp.inf))
            new = jnp.any(on_object) & ~touched
            z = jnp.where(new, c.pos[deepest, 2], z)
            nz = jnp.where(new, c.frame[deepest, 0, 2], nz)
            t_c = jnp.where(new, t, t_c)
            on_floor = jnp.any(c.geom == floor_geom, axis=-1) & jnp.any(
                jnp.isin(c.geom, static.non_sole), axis=-1) & (c.dist < 0)
            head = d.site_xpos[ids.sites["head"], 2]
            fallen = fallen | jnp.any(on_floor) | (head < static.head_min) | ~jnp.all(
                jnp.isfinite(d.qpos))
            return (d, touched | new, phase, z, nz, t_c, fallen), None

        nan = jnp.float32(jnp.nan)
        init = (d, jnp.bool_(False), jnp.float32(0.0), nan, nan, nan, jnp.bool_(False))
        (d, touched, phase, z, nz, t_c, fallen), _ = jax.lax.scan(
            step, init, jnp.arange(static.n_steps))
        return {"touched": touched, "phase": phase, "z": z, "normal_z": nz,
                "contact_time_s": t_c, "fallen": fallen, "qpos": d.qpos,
                "height_m": height_from_contact(static.object, z, nz, jnp),
                "joints": path_at(path, phase, jnp)}

    return world


# One executable per (object, motion, physics, scene settings, batching): scenes of one object
# differ only in array fields (object size, position), so they share it. Keyed by the settings
# themselves (frozen dataclasses compare by value), never by their hash alone.
_RUNNERS: dict = {}


def _batch_runner(scene, cfg: DiscoveryConfig, batching: str):
    if batching == "auto":
        batching = "map" if jax.default_backend() == "cpu" else "vmap"
    key = (scene.object, cfg, scene.physics, scene.config, batching)
    if key not in _RUNNERS:
        world = _mjx_rollout(Static(scene, cfg), jnp.asarray(motion_path(cfg), jnp.float32))
        if batching == "vmap":
            _RUNNERS[key] = jax.jit(jax.vmap(world))
        else:
            # lax.map on XLA:CPU: vmapped MJX steps can deadlock there (NOTES.md, "XLA:CPU
            # deadlock").
            _RUNNERS[key] = jax.jit(lambda mx, q: jax.lax.map(lambda a: world(*a), (mx, q)))
    return _RUNNERS[key]


def discover_batch(scenes, cfg: DiscoveryConfig | None = None, *,
                   batching: str = "auto", check: bool = True) -> list[Discovery]:
    """Discover the height in several scenes of one object type in one jitted MJX call.

    Args:
      scenes: ``Scene``s of one object (heights may differ; their models are stacked).
      cfg: the motion.
      batching: ``auto`` (vmap on accelerators, lax.map on the CPU), ``vmap`` or ``map``.
      check: raise ``DiscoveryError`` for the first scene where nothing was touched or the
        robot fell; with False the caller inspects ``Discovery.touched``/``fallen``.
    Returns:
      One ``Discovery`` per scene, in order.
    """
    cfg = DiscoveryConfig() if cfg is None else cfg
    scenes = list(scenes)
    models = _stack_models(scenes)
    run = _batch_runner(scenes[0], cfg, batching)
    qpos = jnp.asarray(np.stack([start_qpos(s, cfg) for s in scenes]), jnp.float32)
    out = jax.device_get(run(models, qpos))
    results = []
    for i, s in enumerate(scenes):
        touched = bool(out["touched"][i])
        results.append(Discovery(
            object=s.object, true_height_cm=s.height_cm,
            height_cm=float(out["height_m"][i]) * 100.0 if touched else float("nan"),
            touched=touched, fallen=bool(out["fallen"][i]),
            contact_time_s=float(out["contact_time_s"][i]), phase=float(out["phase"][i]),
            joints=np.asarray(out["joints"][i], np.float64),
            qpos=np.asarray(out["qpos"][i], np.float64), engine="mjx"))
    if check:
        for r in results:
            r.check()
    return results


def discover(scene, cfg: DiscoveryConfig | None = None, *, batching: str = "auto",
             check: bool = True) -> Discovery:
    """Discover the object's height in ``scene`` with one jitted MJX rollout."""
    return discover_batch([scene], cfg, batching=batching, check=check)[0]


# ---------------------------------------------------------------------------------------------
# Command line: python -m nao_mjx.discover --object box --height 15 [--frames DIR]
# ---------------------------------------------------------------------------------------------

def main(argv=None) -> int:
    import argparse
    import os
    import sys

    parser = argparse.ArgumentParser(
        prog="python -m nao_mjx.discover",
        description="Discover an object's height with NAO's lowering motion (MJX and MuJoCo C).")
    parser.add_argument("--object", required=True, help="box or ball")
    parser.add_argument("--height", required=True,
                        help="true object height [cm], %g..%g" % scene_lib.HEIGHT_RANGE_CM)
    parser.add_argument("--frames", default=None,
                        help="folder for PNG frames of the motion (MuJoCo C run)")
    args = parser.parse_args(argv)
    runtime.default_gl_backend()
    try:
        scene = scene_lib.build_scene(args.object, args.height)
    except scene_lib.SceneError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    cfg = DiscoveryConfig()
    try:
        r = discover(scene, cfg)
        times = frame_times(cfg, r.contact_time_s)
        from nao_mjx import mujoco_c

        c, frames = mujoco_c.discover(scene, cfg, frame_times_s=times)
    except DiscoveryError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(f"{scene.object} true {scene.height_cm:.2f} cm | MJX {r.height_cm:.2f} cm "
          f"(error {10 * r.error_cm:+.2f} mm, contact at {r.contact_time_s:.2f} s) | MuJoCo C "
          f"{c.height_cm:.2f} cm (error {10 * c.error_cm:+.2f} mm)")
    if args.frames:
        from nao_mjx.render import render_png

        os.makedirs(args.frames, exist_ok=True)
        for i, (t, qpos) in enumerate(zip(times, frames)):
            path = os.path.join(args.frames, f"discover_{i}.png")
            render_png(scene, qpos, path, camera=side_camera(), width=400, height=440)
            print(f"wrote {path} (t = {t:.2f} s)")
    return 0


def frame_times(cfg: DiscoveryConfig, contact_time_s: float) -> list[float]:
    """Four moments worth a picture: standing, two stages of the crouch, the contact."""
    return [0.0, round(contact_time_s / 3, 2), round(2 * contact_time_s / 3, 2),
            round(contact_time_s + 0.3, 2)]


def side_camera():
    """A free camera from the robot's left, framing robot and object."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = (0.0, 0.0, 0.24)
    cam.distance, cam.azimuth, cam.elevation = 0.95, 90.0, -6.0
    return cam


if __name__ == "__main__":
    import sys

    sys.exit(main())
