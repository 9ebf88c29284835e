"""The scene as a ``mujoco.MjSpec``: floor, object (box on a shake table, free ball with its
push motor), the explicit contact pairs and the MuJoCo C sensors around the robot
(``nao.add_robot``). Compiled in ``nao_mjx.scene``."""

from __future__ import annotations

import mujoco
import numpy as np

from nao_mjx import nao
from nao_mjx.config import PhysicsConfig, SceneConfig
from nao_mjx.nao import spec_number

# Sensors of the physics model (``Scene.c_model``: MuJoCo C and MJX-Warp), in sensordata
# order: what the survival test reads at every step (MJX-JAX reads the same quantities from its
# Data), and the net force between the robot (its root's subtree) and the object, whose
# negated z is the weight the object carries (MJX-JAX, which has no subtree or net-force
# contact sensor, decodes its constraint forces instead: rollout.MJXLadder).
C_SENSORS = (("head", "framepos", "site", "head"), ("hips", "framepos", "site", "hips"),
             ("torso_z", "framezaxis", "xbody", nao.ROOT_BODY),
             ("object", "framepos", "xbody", None))
SEAT_FORCE_SENSOR = "seat_force"  # f64[3]: force of the robot on the object, world frame

_INTEGRATORS = {"Euler": mujoco.mjtIntegrator.mjINT_EULER,
                "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
                "RK4": mujoco.mjtIntegrator.mjINT_RK4}
_SOLVERS = {"Newton": mujoco.mjtSolver.mjSOL_NEWTON, "CG": mujoco.mjtSolver.mjSOL_CG}
_CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL,
          "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}


def _friction(mu: float) -> list[float]:
    return [mu, mu, 0.005, 0.0001, 0.0001]


def _add_contact_pairs(spec, obj: str | None, cfg: SceneConfig) -> None:
    """The explicit contact pairs: every robot collision geom with the floor and the object
    (and the ball with the floor)."""
    for g in nao.collision_geoms():
        spec.add_pair(geomname1=g, geomname2="floor", condim=3,
                      friction=_friction(cfg.floor_friction))
        if obj is not None:
            spec.add_pair(geomname1=g, geomname2="object", condim=3,
                          friction=_friction(cfg.object_friction))
    if obj == "ball":
        spec.add_pair(geomname1="object", geomname2="floor", condim=3,
                      friction=_friction(cfg.floor_friction))


def _add_object(spec, obj: str | None, height_m: float, cfg: SceneConfig,
                visual: bool) -> None:
    """The object's body; nothing without one."""
    material = {"material": "wood" if obj == "box" else "ball"} if visual else {}
    if obj == "box":
        # A heavy block on a lateral (y) slide joint, driven by a stiff PD "shake table" servo
        # (ctrl = target position): real dynamics, so contact velocities are consistent and the
        # seat drags the robot by friction, and MuJoCo C's rollout can drive it through ctrl.
        # No floor contact: the joint holds it on the floor.
        hz = height_m / 2
        body = spec.worldbody.add_body(name="box", pos=[0.0, 0.0, spec_number(hz)])
        body.add_joint(name="box_slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0.0, 1.0, 0.0])
        body.add_geom(name="object", type=mujoco.mjtGeom.mjGEOM_BOX,
                      size=[spec_number(v) for v in (cfg.box_depth_m / 2, cfg.box_width_m / 2,
                                                     hz)],
                      mass=spec_number(cfg.box_mass_kg), contype=0, conaffinity=0, **material)
    elif obj == "ball":
        r = spec_number(height_m / 2)
        body = spec.worldbody.add_body(name="ball", pos=[0.0, 0.0, r])
        body.add_joint(name="ball_free", type=mujoco.mjtJoint.mjJNT_FREE,
                       damping=[spec_number(cfg.ball_damping), 0.0, 0.0])
        body.add_geom(name="object", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0.0, 0.0],
                      mass=spec_number(cfg.ball_mass_kg), contype=0, conaffinity=0, **material)


def _add_object_drive(spec, obj: str | None, cfg: SceneConfig) -> None:
    """The object's actuator, after the robot's 23 servos (ctrl[23]); none without one."""
    if obj == "box":
        kp = cfg.box_drive_kp
        kv = 2.0 * np.sqrt(kp * cfg.box_mass_kg)  # critically damped table
        a = spec.add_actuator(name="box_drive", target="box_slide",
                              trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=spec_number(kp), kv=spec_number(kv))
    elif obj == "ball":
        # The push of the ball's level: a force along -x (toward the robot's hips) at its
        # centre, as a motor on the free joint's x translation (ctrl = force [N]), so that
        # both engines drive the ball through ctrl as they drive the box.
        a = spec.add_actuator(name="ball_push", target="ball_free",
                              trntype=mujoco.mjtTrn.mjTRN_JOINT, gear=[-1.0, 0, 0, 0, 0, 0])
        a.set_to_motor()


def _add_sensors(spec, obj: str) -> None:
    """The MuJoCo C engine's sensors: ``C_SENSORS`` and the seat's contact force."""
    body = "box" if obj == "box" else "ball"
    for name, kind, objtype, objname in C_SENSORS:
        spec.add_sensor(name=name, type=getattr(mujoco.mjtSensor, f"mjSENS_{kind.upper()}"),
                        objtype=getattr(mujoco.mjtObj, f"mjOBJ_{objtype.upper()}"),
                        objname=objname or body)
    # The net force between the robot's subtree and the object: the robot's root (its subtree)
    # against the object's body; intprm = (data: force, reduce: netforce, one row).
    spec.add_sensor(name=SEAT_FORCE_SENSOR, type=mujoco.mjtSensor.mjSENS_CONTACT,
                    objtype=mujoco.mjtObj.mjOBJ_XBODY, objname=nao.ROOT_BODY,
                    reftype=mujoco.mjtObj.mjOBJ_BODY, refname=body, intprm=[2, 3, 1])


def _set_view(spec) -> None:
    """The offscreen picture's size, default view, shadows and headlight."""
    g = spec.visual.global_
    g.offwidth, g.offheight, g.azimuth, g.elevation = 1280, 960, 150.0, -15.0
    spec.visual.quality.shadowsize = 4096
    h = spec.visual.headlight
    h.ambient, h.diffuse, h.specular = [0.35] * 3, [0.5] * 3, [0.1] * 3


def _add_look(spec) -> None:
    """What only colours the picture: sky, floor grid and the object's materials (the
    same physics with or without them; a copy per variation world is 72 KB without, 2.2 MB
    with)."""
    T, B = mujoco.mjtTexture, mujoco.mjtBuiltin
    spec.add_texture(name="sky", type=T.mjTEXTURE_SKYBOX, builtin=B.mjBUILTIN_GRADIENT,
                     rgb1=[0.55, 0.70, 0.85], rgb2=[0.95, 0.97, 1.0], width=256, height=256)
    spec.add_texture(name="grid", type=T.mjTEXTURE_2D, builtin=B.mjBUILTIN_CHECKER,
                     rgb1=[0.82, 0.84, 0.86], rgb2=[0.72, 0.74, 0.77], width=512, height=512)
    spec.add_texture(name="wood", type=T.mjTEXTURE_CUBE, builtin=B.mjBUILTIN_FLAT,
                     rgb1=[0.62, 0.45, 0.30], rgb2=[0.55, 0.40, 0.26], width=64, height=64,
                     mark=mujoco.mjtMark.mjMARK_RANDOM, random=0.05,
                     markrgb=[0.5, 0.35, 0.22])
    spec.add_texture(name="ball", type=T.mjTEXTURE_CUBE, builtin=B.mjBUILTIN_CHECKER,
                     rgb1=[0.85, 0.15, 0.15], rgb2=[0.95, 0.9, 0.2], width=64, height=64)
    for name, extra in (("grid", {"texrepeat": [8.0, 8.0], "reflectance": 0.05}),
                        ("wood", {}), ("ball", {})):
        textures = [""] * len(mujoco.mjtTextureRole.__members__)
        textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = name
        spec.add_material(name=name, textures=textures, **extra)


def scene_spec(obj: str | None, height_m: float, physics: PhysicsConfig, cfg: SceneConfig,
               visual: bool = True, sensors: bool = False) -> mujoco.MjSpec:
    """The scene's spec: the object's top at ``height_m`` [m]; ``visual``: with the picture's
    textures and materials; ``sensors``: with the MuJoCo C engine's sensors."""
    spec = mujoco.MjSpec()
    spec.modelname = f"nao_{obj}_{height_m * 100:.1f}cm" if obj else "nao_floor"
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    o = spec.option
    o.timestep = spec_number(physics.timestep_s)
    o.integrator, o.solver = _INTEGRATORS[physics.integrator], _SOLVERS[physics.solver]
    o.iterations, o.ls_iterations = physics.iterations, physics.ls_iterations
    o.cone, o.jacobian = _CONES[physics.cone], mujoco.mjtJacobian.mjJAC_DENSE
    _set_view(spec)
    if visual:
        _add_look(spec)
    world = spec.worldbody
    world.add_light(name="key", pos=[1.0, -1.0, 2.5], dir=[-0.4, 0.4, -1.0],
                    diffuse=[0.6] * 3, castshadow=True)
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.05],
                   contype=0, conaffinity=0, **({"material": "grid"} if visual else {}))
    _add_object(spec, obj, height_m, cfg, visual)
    nao.add_robot(spec)
    _add_object_drive(spec, obj, cfg)
    camera = world.add_camera(name="side", pos=[0.2, -1.1, 0.45],
                              mode=mujoco.mjtCamLight.mjCAMLIGHT_FIXED)
    camera.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    camera.alt.xyaxes = [1.0, 0.18, 0.0, 0.0, 0.1, 1.0]
    _add_contact_pairs(spec, obj, cfg)
    if sensors and obj is not None:
        _add_sensors(spec, obj)
    return spec
