"""The scene's MJCF text: floor, object (box on a shake table, free ball with its push
motor), the explicit contact pairs, the MuJoCo C sensors, around the robot's own MJCF
(``nao.robot_body_xml`` and its equality and actuators). Compiled in ``nao_mjx.scene``."""

from __future__ import annotations

import numpy as np

from nao_mjx import nao
from nao_mjx.config import PhysicsConfig, SceneConfig

# Sensors of the physics model (``Scene.c_model``: MuJoCo C and MJX-Warp), in sensordata
# order: what the survival test reads at every step (MJX-JAX reads the same quantities from its
# Data), and the net force between the robot (its root's subtree) and the object, whose
# negated z is the weight the object carries (MJX-JAX, which has no subtree or net-force
# contact sensor, decodes its constraint forces instead: rollout.MJXLadder).
C_SENSORS = (("head", "framepos", "site", "head"), ("hips", "framepos", "site", "hips"),
             ("torso_z", "framezaxis", "xbody", nao.ROOT_BODY),
             ("object", "framepos", "xbody", None))
SEAT_FORCE_SENSOR = "seat_force"  # f64[3]: force of the robot on the object, world frame

def _friction(mu: float) -> str:
    return f"{mu} {mu} 0.005 0.0001 0.0001"


def _contact_pairs(obj: str | None, cfg: SceneConfig) -> list[str]:
    """The explicit contact pairs: every robot collision geom with the floor and the object
    (and the ball with the floor)."""
    pairs = []
    for g in nao.collision_geoms():
        pairs.append(f'<pair geom1="{g}" geom2="floor" condim="3" '
                     f'friction="{_friction(cfg.floor_friction)}"/>')
        if obj is not None:
            pairs.append(f'<pair geom1="{g}" geom2="object" condim="3" '
                         f'friction="{_friction(cfg.object_friction)}"/>')
    if obj == "ball":
        pairs.append(f'<pair geom1="object" geom2="floor" condim="3" '
                     f'friction="{_friction(cfg.floor_friction)}"/>')
    return pairs


def _object_xml(obj: str | None, height_m: float, cfg: SceneConfig) -> tuple[str, str]:
    """(the object's body, its actuator) as MJCF; empty strings without an object."""
    if obj == "box":
        # A heavy block on a lateral (y) slide joint, driven by a stiff PD "shake table" servo
        # (ctrl = target position): real dynamics, so contact velocities are consistent and the
        # seat drags the robot by friction, and MuJoCo C's rollout can drive it through ctrl.
        # No floor contact: the joint holds it on the floor.
        hx, hy, hz = cfg.box_depth_m / 2, cfg.box_width_m / 2, height_m / 2
        object_xml = (f'<body name="box" pos="0 0 {hz:.9g}">'
                      '<joint name="box_slide" type="slide" axis="0 1 0"/>'
                      f'<geom name="object" type="box" size="{hx:.9g} {hy:.9g} {hz:.9g}" '
                      f'mass="{cfg.box_mass_kg:.9g}" material="wood" '
                      'contype="0" conaffinity="0"/></body>')
        kp = cfg.box_drive_kp
        kv = 2.0 * np.sqrt(kp * cfg.box_mass_kg)  # critically damped table
        return object_xml, (f'<position name="box_drive" joint="box_slide" kp="{kp:.9g}" '
                            f'kv="{kv:.9g}"/>')
    if obj == "ball":
        r = height_m / 2
        object_xml = (f'<body name="ball" pos="0 0 {r:.9g}">'
                      f'<joint name="ball_free" type="free" damping="{cfg.ball_damping:.9g}"/>'
                      f'<geom name="object" type="sphere" size="{r:.9g}" '
                      f'mass="{cfg.ball_mass_kg:.9g}" material="ball" '
                      'contype="0" conaffinity="0"/></body>')
        # The push of the ball's level: a force along -x (toward the robot's hips) at its
        # centre, as a motor on the free joint's x translation (ctrl = force [N]), so that
        # both engines drive the ball through ctrl as they drive the box.
        return object_xml, '<motor name="ball_push" joint="ball_free" gear="-1 0 0 0 0 0"/>'
    return "", ""


def _sensor_xml(obj: str | None, sensors: bool) -> str:
    """The MuJoCo C engine's sensors (``C_SENSORS`` and the seat's contact force), or ''."""
    if not sensors or obj is None:
        return ""
    body = "box" if obj == "box" else "ball"
    return "<sensor>" + "".join(
        f'<{kind} name="{n}" objtype="{t}" objname="{o or body}"/>'
        for n, kind, t, o in C_SENSORS) + (
        f'<contact name="{SEAT_FORCE_SENSOR}" subtree1="{nao.ROOT_BODY}" body2="{body}" '
        'data="force" reduce="netforce"/>') + "</sensor>"


def scene_xml(obj: str | None, height_m: float, physics: PhysicsConfig,
               cfg: SceneConfig, visual: bool = True, sensors: bool = False) -> str:
    pairs = _contact_pairs(obj, cfg)
    object_xml, table_xml = _object_xml(obj, height_m, cfg)
    sensor_xml = _sensor_xml(obj, sensors)
    name = f"nao_{obj}_{height_m * 100:.1f}cm" if obj else "nao_floor"
    xml = f"""<mujoco model="{name}">
<compiler angle="radian" autolimits="true"/>
<option timestep="{physics.timestep_s:.9g}" integrator="{physics.integrator}"
        solver="{physics.solver}" iterations="{physics.iterations}"
        ls_iterations="{physics.ls_iterations}" cone="{physics.cone}" jacobian="dense"/>
<visual>
  <global offwidth="1280" offheight="960" azimuth="150" elevation="-15"/>
  <quality shadowsize="4096"/>
  <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
</visual>
<asset>
  <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.70 0.85" rgb2="0.95 0.97 1.0"
           width="256" height="256"/>
  <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.84 0.86" rgb2="0.72 0.74 0.77"
           width="512" height="512"/>
  <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.05"/>
  <texture name="wood" type="cube" builtin="flat" rgb1="0.62 0.45 0.30" rgb2="0.55 0.40 0.26"
           width="64" height="64" mark="random" random="0.05" markrgb="0.5 0.35 0.22"/>
  <material name="wood" texture="wood" rgba="1 1 1 1"/>
  <texture name="ball" type="cube" builtin="checker" rgb1="0.85 0.15 0.15" rgb2="0.95 0.9 0.2"
           width="64" height="64"/>
  <material name="ball" texture="ball"/>
</asset>
<worldbody>
  <light name="key" pos="1 -1 2.5" dir="-0.4 0.4 -1" diffuse="0.6 0.6 0.6" castshadow="true"/>
  <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="0" conaffinity="0"/>
  {object_xml}
  {nao.robot_body_xml()}
  <camera name="side" pos="0.2 -1.1 0.45" xyaxes="1 0.18 0 0 0.1 1" mode="fixed"/>
</worldbody>
<contact>
  {chr(10).join('  ' + p for p in pairs)}
</contact>
{nao.robot_equality_xml()}
{nao.robot_actuator_xml().replace("</actuator>", table_xml + "</actuator>")}
{sensor_xml}
</mujoco>
"""
    if not visual:  # materials and textures only colour the picture: same physics
        import re

        xml = re.sub(r"<asset>.*?</asset>", "", xml, flags=re.S)
        xml = re.sub(r' material="[^"]*"', "", xml)
    return xml
