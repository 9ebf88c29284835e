"""NAO H25 facts -> the robot in a ``mujoco.MjSpec``: names, kinematic tree, inertia, servos and
collision primitives.

Host side only (numpy and `mujoco.MjSpec`). Every number that is a reference figure is read from
``nao_mjx/data/nao_h25.json`` (a copy of the team's reference sheet, which cites the Aldebaran
V6 documentation and URDF). Every number written in this module is a modelling choice and is
listed, with its reason, in NOTES.md ("Robot model").

Frames: X forward, Y left, Z up. Each body frame sits at its parent joint and is parallel to the
torso at the zero pose, so offsets, CoMs and inertias are used exactly as published.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from importlib import resources

import mujoco
import numpy as np

FACTS_FILE = "nao_h25.json"

# Hinge joints of the model, in MuJoCo's depth-first tree order (= qpos order after the free
# base). LHand/RHand have no rotation axis (open/close grippers); the SPEC holds the hands fixed,
# so each hand is one rigid solid on its WristYaw joint. 24 hinges, with RHipYawPitch slaved to
# LHipYawPitch by an equality, plus the two hand grippers are NAO's 25 DOF.
HEAD_CHAIN = ("HeadYaw", "HeadPitch")
ARM_CHAIN = ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll", "WristYaw")
LEG_CHAIN = ("HipYawPitch", "HipRoll", "HipPitch", "KneePitch", "AnklePitch", "AnkleRoll")
JOINT_NAMES: tuple[str, ...] = (
    HEAD_CHAIN
    + tuple("L" + j for j in ARM_CHAIN)
    + tuple("R" + j for j in ARM_CHAIN)
    + tuple("L" + j for j in LEG_CHAIN)
    + tuple("R" + j for j in LEG_CHAIN)
)
NUM_JOINTS = len(JOINT_NAMES)  # 24
# The coupled hip: one motor on the real robot, LHipYawPitch wins (reference sheet, notes).
COUPLED_JOINT, COUPLED_MASTER = "RHipYawPitch", "LHipYawPitch"
# Joints with a position servo (the slaved RHipYawPitch has none): 23 actuators.
ACTUATED_JOINTS: tuple[str, ...] = tuple(j for j in JOINT_NAMES if j != COUPLED_JOINT)

# Solid (body) carried by each joint, as named in the reference masses table.
ROOT_BODY = "Torso"


@functools.lru_cache(maxsize=1)
def load_facts() -> dict:
    """The NAO H25 reference figures (parsed ``nao_h25.json``)."""
    text = resources.files("nao_mjx.data").joinpath(FACTS_FILE).read_text()
    return json.loads(text)


def joint_limits_rad(name: str) -> tuple[float, float]:
    """(min, max) of a joint in radians, from the Aldebaran joint table."""
    j = load_facts()["joints"][name]
    return float(j["min_rad"]), float(j["max_rad"])


def posture_rad(posture: str) -> dict[str, float]:
    """A NAOqi posture (e.g. ``"Stand"``, ``"Crouch"``) as {joint: radians} for the 24 hinges."""
    table = load_facts()["postures"]
    if posture not in table:
        raise ValueError(f"unknown posture {posture!r}; known: {', '.join(table)}")
    return {name: float(np.deg2rad(table[posture][name])) for name in JOINT_NAMES}


# ---------------------------------------------------------------------------------------------
# Modelling choices (not reference figures): servos, passive joint terms, collision primitives.
# ---------------------------------------------------------------------------------------------

# Position-servo stiffness: the servo reaches the NAOqi torque limit (URDF <limit effort>) at
# SERVO_SATURATION_RAD of position error, a stiff position loop like NAO's at full stiffness.
SERVO_SATURATION_RAD = 0.05
# Servo damping as a fraction of kp [s]: about critical for the leg joints carrying the trunk.
SERVO_KV_PER_KP_S = 0.04
# Reflected rotor inertia (armature) [kg m^2]: not documented; a DC micro-motor rotor of order
# 1e-7 kg m^2 times the gear ratio squared (ratios 50..201) gives 3e-4..4e-3. It also keeps the
# light wrist and head links numerically stiff-stable at the chosen timestep.
ARMATURE_KGM2 = {"Wrist": 3e-4, "Head": 2e-3, "Shoulder": 2e-3, "Elbow": 2e-3, "Hip": 4e-3,
                 "Knee": 4e-3, "Ankle": 4e-3}
# Passive joint damping [N m s/rad] (gearbox friction stand-in), small against the servo's kv.
JOINT_DAMPING = 0.05


def _armature(joint: str) -> float:
    for key, value in ARMATURE_KGM2.items():
        if key in joint:
            return value
    raise KeyError(joint)


@dataclasses.dataclass(frozen=True)
class Servo:
    """A position servo on one joint."""

    joint: str
    kp: float  # N m / rad
    kv: float  # N m s / rad
    torque_limit: float  # N m, |force| clamp
    ctrl_range: tuple[float, float]  # rad


def servos() -> tuple[Servo, ...]:
    """The 23 position servos, gains from the NAOqi torque limits (see SERVO_SATURATION_RAD)."""
    motors = load_facts()["motors"]["per_joint"]
    out = []
    for joint in ACTUATED_JOINTS:
        effort = float(motors[joint]["naoqi_urdf_max_torque_Nm"])
        kp = effort / SERVO_SATURATION_RAD
        out.append(Servo(joint, kp, SERVO_KV_PER_KP_S * kp, effort, joint_limits_rad(joint)))
    return tuple(out)


@dataclasses.dataclass(frozen=True)
class Prim:
    """A primitive geom in its body's frame (metres). ``kind``: collision role or 'visual'."""

    name: str
    body: str
    type: str  # "capsule" | "sphere" | "box"
    size: tuple[float, ...]
    pos: tuple[float, float, float] | None = None
    fromto: tuple[float, ...] | None = None
    collide: bool = True
    rgba: str = "0.93 0.93 0.95 1"


WHITE = "0.93 0.93 0.95 1"
GREY = "0.35 0.37 0.40 1"
DARK = "0.10 0.10 0.12 1"
ORANGE = "0.95 0.55 0.10 1"
BLUE_EYE = "0.35 0.65 1.0 1"


def _side(sign: float, v: tuple[float, ...]) -> tuple[float, ...]:
    """Mirror y components (every 2nd of 3) for the right side (sign=-1)."""
    return tuple(c * sign if i % 3 == 1 else c for i, c in enumerate(v))


def primitives() -> tuple[Prim, ...]:
    """Collision and visual primitives. Collision shapes follow the URDF self-collision shapes,
    the link lengths and the sole contact points of the reference sheet (see NOTES.md)."""
    sole_z = -load_facts()["links_mm"]["named_lengths"]["FootHeight"] / 1000.0
    out = [
        # Trunk: a capsule for the chest shell (URDF TorsoUp/TorsoUpBack spheres r 60-64 mm).
        Prim("torso", "Torso", "capsule", (0.052,), fromto=(-0.01, 0, 0.0, -0.01, 0, 0.065)),
        # Buttock/pelvis shell: lowest point 100 mm below the torso origin, as the URDF's lowest
        # torso sphere (TorsoDownBack r 40 mm at (-30, 0, -60) mm); a capsule across the hips.
        Prim("pelvis", "Torso", "capsule", (0.035,), fromto=(-0.02, -0.045, -0.065,
                                                             -0.02, 0.045, -0.065)),
        # Head: sphere whose top is 574.6 mm above the soles at the zero pose (datasheet 574).
        Prim("head", "Head", "sphere", (0.0575,), pos=(0.0, 0.0, 0.0575)),
        # Visual details of the head and chest (no collision).
        Prim("eye_l", "Head", "sphere", (0.012,), pos=(0.05, 0.025, 0.065), collide=False,
             rgba=BLUE_EYE),
        Prim("eye_r", "Head", "sphere", (0.012,), pos=(0.05, -0.025, 0.065), collide=False,
             rgba=BLUE_EYE),
        Prim("ear_l", "Head", "capsule", (0.03,), fromto=(0, 0.05, 0.055, 0, 0.062, 0.055),
             collide=False, rgba=GREY),
        Prim("ear_r", "Head", "capsule", (0.03,), fromto=(0, -0.05, 0.055, 0, -0.062, 0.055),
             collide=False, rgba=GREY),
        Prim("neck", "Neck", "capsule", (0.02,), fromto=(0, 0, -0.03, 0, 0, 0.0), collide=False,
             rgba=GREY),
        Prim("chest_plate", "Torso", "box", (0.01, 0.04, 0.035), pos=(0.043, 0, 0.045),
             collide=False, rgba=GREY),
        Prim("chest_button", "Torso", "sphere", (0.012,), pos=(0.05, 0, 0.065), collide=False,
             rgba=ORANGE),
        Prim("belly", "Torso", "box", (0.04, 0.055, 0.025), pos=(-0.005, 0, -0.04),
             collide=False, rgba=GREY),
    ]
    for sign, s in ((1.0, "L"), (-1.0, "R")):
        out += [
            Prim(f"shoulder_{s}", f"{s}Shoulder", "sphere", (0.03,), pos=(0, 0, 0),
                 collide=False, rgba=GREY),
            # Upper arm (105 mm, elbow 15 mm outward), forearm (55.95 mm) and hand (57.75 mm
            # forward, 12.31 mm down to the effector point).
            Prim(f"upper_arm_{s}", f"{s}Biceps", "capsule", (0.026,),
                 fromto=_side(sign, (0.015, 0.002, 0, 0.09, 0.013, 0))),
            Prim(f"forearm_{s}", f"{s}ForeArm", "capsule", (0.024,),
                 fromto=(0.0, 0, 0, 0.05595, 0, 0)),
            Prim(f"hand_{s}", f"{s}Hand", "capsule", (0.022,),
                 fromto=(0.01, 0, 0, 0.05775, 0, -0.01231), rgba=GREY),
            # Thigh (100 mm) and tibia (102.9 mm): capsules inside the URDF cylinders (r 45/47).
            Prim(f"thigh_{s}", f"{s}Thigh", "capsule", (0.035,), fromto=(0, 0, -0.01, 0, 0, -0.09)),
            Prim(f"tibia_{s}", f"{s}Tibia", "capsule", (0.031,), fromto=(0, 0, -0.01, 0, 0, -0.09)),
            Prim(f"knee_{s}", f"{s}Tibia", "sphere", (0.03,), pos=(0.008, 0, 0), collide=False,
                 rgba=GREY),
            # Sole: two transverse capsules at heel and toe whose bottoms lie on the sole plane,
            # spanning the FSR points (x -30.25..70.25 mm, toe bumpers at 87.6 mm).
            Prim(f"heel_{s}", f"{s}Foot", "capsule", (0.012, 0.03),
                 pos=_side(sign, (-0.035, 0.0034, sole_z + 0.012))),
            Prim(f"toe_{s}", f"{s}Foot", "capsule", (0.012, 0.03),
                 pos=_side(sign, (0.085, 0.0034, sole_z + 0.012))),
            Prim(f"foot_shell_{s}", f"{s}Foot", "box", (0.062, 0.042, 0.012),
                 pos=_side(sign, (0.025, 0.0034, sole_z + 0.014)), collide=False),
            Prim(f"ankle_{s}", f"{s}Foot", "capsule", (0.022,),
                 fromto=(-0.01, 0, -0.015, 0.03, 0, -0.02), collide=False, rgba=GREY),
        ]
    return tuple(out)


# What rests on the seat when NAO sits: the buttock shell and the backs of both thighs.
SEAT_GEOMS = ("pelvis", "thigh_L", "thigh_R")


def self_check_pairs() -> tuple[tuple[str, str], ...]:
    """Robot-robot geom pairs checked for interpenetration at placement: a hand or forearm
    inside the trunk, the head or a leg; an arm through the other arm; a leg through the other
    leg; a foot inside the trunk or head. Pairs joined at one joint (upper arm-torso,
    thigh-pelvis, thigh-tibia, ...) overlap by construction and are not listed; what listed
    pairs overlap at the zero pose is allowed (``scene.SceneIds.self_allowance_m``)."""
    pairs = []
    legs = ("thigh_L", "thigh_R", "tibia_L", "tibia_R")
    for s, o in (("L", "R"), ("R", "L")):
        for g in (f"forearm_{s}", f"hand_{s}"):
            pairs += [(g, t) for t in ("torso", "pelvis", "head") + legs]
        pairs += [(f"upper_arm_{s}", t) for t in ("head",) + legs]
        for foot in (f"heel_{s}", f"toe_{s}"):
            pairs += [(foot, t) for t in ("torso", "pelvis", "head", f"thigh_{o}", f"tibia_{o}",
                                          f"heel_{o}", f"toe_{o}")]
        pairs.append((f"tibia_{s}", f"thigh_{o}"))
    for a in ("upper_arm", "forearm", "hand"):
        pairs += [(f"{a}_L", f"{b}_R") for b in ("upper_arm", "forearm", "hand")]
    pairs += [("thigh_L", "thigh_R"), ("tibia_L", "tibia_R"), ("head", "thigh_L"),
              ("head", "thigh_R"), ("head", "tibia_L"), ("head", "tibia_R")]
    unique = []
    for a, b in pairs:
        if (a, b) not in unique and (b, a) not in unique:
            unique.append((a, b))
    return tuple(unique)


def collision_geoms() -> tuple[str, ...]:
    """Names of the robot's collision primitives (each gets robot-floor/robot-object pairs)."""
    return tuple(p.name for p in primitives() if p.collide)


# Sites used by later measurements (body, position in metres).
def sites() -> dict[str, tuple[str, tuple[float, float, float]]]:
    """Measurement sites: head top, hips (mid hip joints, each hip joint), buttock, soles."""
    lengths = load_facts()["links_mm"]["named_lengths"]
    hip_y, hip_z = lengths["HipOffsetY"] / 1000.0, -lengths["HipOffsetZ"] / 1000.0
    sole_z = -lengths["FootHeight"] / 1000.0
    return {
        "head": ("Head", (0.0, 0.0, 0.115)),
        "hips": ("Torso", (0.0, 0.0, hip_z)),
        "hip_L": ("Torso", (0.0, hip_y, hip_z)),
        "hip_R": ("Torso", (0.0, -hip_y, hip_z)),
        "buttock": ("Torso", (-0.02, 0.0, -0.1)),
        "torso": ("Torso", (0.0, 0.0, 0.0)),
        "foot_L": ("LFoot", (0.025, 0.0, sole_z)),
        "foot_R": ("RFoot", (0.025, 0.0, sole_z)),
    }


# ---------------------------------------------------------------------------------------------
# The robot in a mujoco.MjSpec
# ---------------------------------------------------------------------------------------------

def spec_number(value) -> float:
    """``value`` at 9 significant digits: the precision every model number has had since the
    model was first written as MJCF text, kept so that results (and the shipped atlas) stay
    bit-identical; the reference figures the model uses have at most 7 digits, so only
    derived numbers (kp, kv, half-heights) move, by at most 5e-9 relative."""
    return float(f"{float(value):.9g}")


def _numbers(values) -> list[float]:
    return [spec_number(v) for v in values]


def _rgba(text: str) -> list[float]:
    return [float(c) for c in text.split()]


def _tree() -> dict[str, list[tuple[str, tuple[float, float, float]]]]:
    """parent joint (or 'Torso') -> [(child joint, offset in metres)] from the links table."""
    children: dict[str, list] = {}
    for link in load_facts()["links_mm"]["offsets"]:
        child = link["to"]
        if "effector" in child:
            continue
        offset = (link["x"] / 1000.0, link["y"] / 1000.0, link["z"] / 1000.0)
        children.setdefault(link["from"], []).append((child, offset))
    return children


def _body_of_joint() -> dict[str, str]:
    """joint name -> solid name carried by that joint (masses table 'parent_joint')."""
    out = {}
    for solid, m in load_facts()["masses"].items():
        if solid != ROOT_BODY:
            out[m["parent_joint"]] = solid
    return out


def _set_inertial(body, solid: str) -> None:
    """Mass, CoM and the about-CoM inertia tensor of ``solid`` as published (the compiler
    diagonalises it, as for MJCF's ``fullinertia``)."""
    m = load_facts()["masses"][solid]
    inertia = np.asarray(m["inertia_kgm2"], dtype=float)
    body.explicitinertial = True
    body.mass = spec_number(m["mass_kg"])
    body.ipos = _numbers(m["com_m"])
    body.fullinertia = _numbers((inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1],
                                 inertia[0, 2], inertia[1, 2]))


def _add_geom(body, p: Prim) -> None:
    g = body.add_geom(name=p.name, type=getattr(mujoco.mjtGeom, f"mjGEOM_{p.type.upper()}"),
                      rgba=_rgba(p.rgba), group=0 if p.collide else 1,
                      # All collisions come from explicit pairs (scene_spec): none implicit.
                      contype=0, conaffinity=0)
    size = np.zeros(3)
    size[:len(p.size)] = _numbers(p.size)
    g.size = size
    if p.fromto is not None:
        g.fromto = _numbers(p.fromto)
        return
    g.pos = _numbers(p.pos)
    if p.type == "capsule":  # a capsule given by pos + half-length lies along y
        g.alt.type = mujoco.mjtOrientation.mjORIENTATION_ZAXIS
        g.alt.zaxis = [0.0, 1.0, 0.0]


def _fill_body(body, solid: str, prims: dict, site_table: dict) -> None:
    """Inertial, geoms and measurement sites of one solid."""
    _set_inertial(body, solid)
    for p in prims.get(solid, []):
        _add_geom(body, p)
    for name, pos in site_table.get(solid, []):
        s = body.add_site(name=name, pos=_numbers(pos), rgba=[1.0, 0.0, 0.0, 0.5], group=4)
        size = np.array(s.size)
        size[0] = 0.008
        s.size = size


def add_robot(spec, base_name: str = "base") -> None:
    """Add the robot to ``spec`` (a ``mujoco.MjSpec`` with ``compiler.degree`` off): its
    kinematic tree under the world body (free base ``base_name``), the hip coupling and the 23
    position servos (``servos``), in ``JOINT_NAMES`` and ``ACTUATED_JOINTS`` order."""
    facts = load_facts()
    tree, body_of = _tree(), _body_of_joint()
    prims: dict[str, list[Prim]] = {}
    for p in primitives():
        prims.setdefault(p.body, []).append(p)
    site_table: dict[str, list] = {}
    for name, (body, pos) in sites().items():
        site_table.setdefault(body, []).append((name, pos))

    def subtree(parent, joint: str, offset) -> None:
        solid = body_of[joint]
        body = parent.add_body(name=solid, pos=_numbers(offset))
        lo, hi = joint_limits_rad(joint)
        body.add_joint(name=joint, type=mujoco.mjtJoint.mjJNT_HINGE,
                       axis=_numbers(facts["joint_axes"][joint]), range=_numbers((lo, hi)),
                       armature=spec_number(_armature(joint)),
                       damping=[spec_number(JOINT_DAMPING), 0.0, 0.0])
        _fill_body(body, solid, prims, site_table)
        for child, child_offset in tree.get(joint, []):
            subtree(body, child, child_offset)

    torso = spec.worldbody.add_body(name=ROOT_BODY, pos=[0.0, 0.0, 0.4])
    torso.add_freejoint(name=base_name)
    _fill_body(torso, ROOT_BODY, prims, site_table)
    # Children of the torso in JOINT_NAMES order (head, left arm, right arm, left leg, right
    # leg) so that MuJoCo's qpos order equals JOINT_NAMES.
    roots = dict(tree[ROOT_BODY])
    for first in ("HeadYaw", "LShoulderPitch", "RShoulderPitch", "LHipYawPitch",
                  "RHipYawPitch"):
        subtree(torso, first, roots[first])
    # RHipYawPitch = LHipYawPitch (one shared motor on the real robot).
    spec.add_equality(name="hip_yaw_pitch_coupling", type=mujoco.mjtEq.mjEQ_JOINT,
                      name1=COUPLED_JOINT, name2=COUPLED_MASTER)
    for s in servos():
        a = spec.add_actuator(name=s.joint, target=s.joint, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                              ctrlrange=_numbers(s.ctrl_range),
                              forcerange=_numbers((-s.torque_limit, s.torque_limit)))
        a.set_to_position(kp=spec_number(s.kp), kv=spec_number(s.kv))
