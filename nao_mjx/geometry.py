"""The seated placement, one definition for both engines (``xp``: numpy or jax.numpy): the
sequence (``place``, over a small engine interface: ``Upright`` and ``PlacementEngine``), where
a pose's seat capsules come to rest on the object (``seat_rest_lift``), the move out of the
deepest penetrating contact (``depenetration``), and how deep a limb sits inside another
(``self_penetration``), over the robot's capsules and spheres."""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np

from nao_mjx.types import updated

# Points sampled along each seat capsule for the resting placement (spacing ~1 cm on a thigh).
SEAT_SAMPLES = 9
# Rounds of "move the robot out of its deepest penetration, along that contact's normal" at
# placement: feet in the floor lift it, calves against the box's front face push it forward,
# a shin against the ball pushes it out; several contacts need several rounds.
PLACEMENT_ROUNDS = 4
# The free base's qpos where a pose's kinematics is read before placement (``Upright``): the
# torso upright, 1 m above the origin (clear of everything), identity orientation.
UPRIGHT_BASE = (0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0)


def capsule_segments(geom_xpos, geom_xmat, half_length):
    """Segment end points ``([k,3], [k,3])`` of capsules (spheres: half_length 0). The capsule
    axis is the geom's local z: column 2 of its rotation matrix ``geom_xmat [k,3,3]``."""
    axis = geom_xmat[..., :, 2]
    return geom_xpos - axis * half_length[..., None], geom_xpos + axis * half_length[..., None]


def lowest_point_z(geom_xpos, geom_xmat, radius, half_length, is_capsule, xp=np):
    """Lowest z [m] of spheres/capsules: ``geom_xpos [k,3]``, ``geom_xmat [k,3,3]``, sizes [k]."""
    axis_z = xp.abs(geom_xmat[..., 2, 2])  # capsule axis = local z
    return xp.min(geom_xpos[..., 2] - radius - xp.where(is_capsule, axis_z * half_length, 0.0),
                  axis=-1)


def seat_rest_lift(geom_xpos, geom_xmat, radius, half_length, obj: str, object_half_xy,
                   p, centre_xy=(0.0, 0.0), xp=np):
    """Vertical shift [m] that puts the seat capsules in resting contact with the object.

    The seat rests where it meets the surface under it: each capsule is sampled at
    ``SEAT_SAMPLES`` points; a point of a capsule of radius r over the object needs the height
    at which a ball of radius r (+ clearance) centred there touches the object: ``top +
    sqrt(r'^2 - e^2)`` for a box (e = horizontal distance outside the top face: an edge),
    ``c_z + sqrt((R + r')^2 - h^2)`` for a ball of radius R = seat height / 2 (h = horizontal
    distance from its axis). The shift is the largest need. The object is where placement
    believes it: centred at ``centre_xy``, top at ``p.seat_height_m`` (discovered).

    Returns:
      (dz [m] to add to the robot's height, supported: some seat point is over the object).
    """
    p0, p1 = capsule_segments(geom_xpos, geom_xmat, half_length)
    s = xp.linspace(0.0, 1.0, SEAT_SAMPLES)[:, None]
    points = p0[:, None, :] + (p1 - p0)[:, None, :] * s  # [k, n, 3]
    r = (radius + p.clearance_m)[:, None]
    dxy = points[..., :2] - xp.asarray(centre_xy)
    if obj == "box":
        outside = xp.maximum(xp.abs(dxy) - object_half_xy, 0.0)
        e2 = xp.sum(outside * outside, axis=-1)
        need2 = r * r - e2
        z_need = p.seat_height_m + xp.sqrt(xp.maximum(need2, 0.0))
    else:
        big_r = 0.5 * p.seat_height_m
        need2 = (big_r + r) ** 2 - xp.sum(dxy * dxy, axis=-1)
        z_need = big_r + xp.sqrt(xp.maximum(need2, 0.0))
    supported = need2 > 0.0
    lift = xp.where(supported, z_need - points[..., 2], -xp.inf)
    return xp.max(lift), xp.any(supported)


def segment_distance(p1, q1, p2, q2, xp=np):
    """Distance between segments ``p1q1`` and ``p2q2`` (``[..., 3]`` each), branch-free
    (closest points by clamped parameters; Ericson, Real-Time Collision Detection, 5.1.9)."""
    eps = 1e-12

    def dot(a, b):
        return xp.sum(a * b, axis=-1)

    def safe_div(num, den):
        ok = den > eps
        return xp.where(ok, num / xp.where(ok, den, 1.0), 0.0)

    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = dot(d1, d1), dot(d2, d2), dot(d2, r)
    c, b = dot(d1, r), dot(d1, d2)
    s = xp.clip(safe_div(b * f - c * e, a * e - b * b), 0.0, 1.0)  # parallel: s = 0
    s = xp.where(e > eps, s, xp.clip(safe_div(-c, a), 0.0, 1.0))  # the second is a point
    t = safe_div(b * s + f, e)
    s = xp.where(t < 0.0, xp.clip(safe_div(-c, a), 0.0, 1.0), s)
    s = xp.where(t > 1.0, xp.clip(safe_div(b - c, a), 0.0, 1.0), s)
    t = xp.clip(t, 0.0, 1.0)
    gap = p1 + d1 * s[..., None] - (p2 + d2 * t[..., None])
    return xp.sqrt(dot(gap, gap))


def self_penetration(geom_xpos, geom_xmat, radius, half_length, pairs, allowance, xp=np):
    """Deepest interpenetration [m] of the listed robot-robot geom ``pairs [n,2]`` beyond what
    they already overlap at the zero pose (``allowance [n]``); 0 when apart. Geoms are capsules
    or spheres (half_length 0); sizes are ``[ngeom]``."""
    p0, p1 = capsule_segments(geom_xpos, geom_xmat, half_length)
    a, b = pairs[:, 0], pairs[:, 1]
    dist = segment_distance(p0[a], p1[a], p0[b], p1[b], xp) - radius[a] - radius[b]
    return xp.maximum(xp.max(-dist - allowance), 0.0)


def depenetration(dist, normal, robot_first, xp=np):
    """The move [m] ``[3]`` that takes the robot out of its deepest penetrating contact: the
    contact with the smallest ``dist [n]`` (< 0), along its ``normal [n,3]`` (which points from
    geom 1 to geom 2; ``robot_first [n]``: the robot is geom 1). Zero without penetration."""
    deepest = xp.argmin(dist)
    depth = xp.maximum(-dist[deepest], 0.0)
    sign = xp.where(robot_first[deepest], -1.0, 1.0)
    return sign * depth * normal[deepest]


class Upright(NamedTuple):
    """A genome's pose, torso upright at the origin, after forward kinematics (one world)."""

    qpos: Any  # [nq]: the joints set, the free base at the origin, upright
    joints: Any  # [24]: the joint angles (``genome.genome_to_joints``)
    geom_xpos: Any  # [ngeom, 3]
    geom_xmat: Any  # [ngeom, 3, 3]
    hips: Any  # [3]: the hips site (mid hip joints)


class PlacementEngine(Protocol):
    """What ``place`` needs of an engine: static sizes and three state readers."""

    obj: str  # "box" or "ball"
    object_half_xy: Any  # the box's half sizes [2] (unused for the ball)
    base_qpos: int  # the free base's first qpos index
    seat_ids: Any  # the seat capsules' geom ids; their radius and half length:
    seat_radius: Any
    seat_half_length: Any
    actuator_joint: Any  # per actuator: its joint's index in ``Upright.joints``
    nu: int

    def robot_contacts(self, qpos):
        """(dist [n], normal [n, 3], robot is geom 1 [n]) of the contacts that touch the robot
        at ``qpos`` (kinematics and collision run; dist +inf where a slot is no such contact)."""

    def settle(self, qpos, ctrl):
        """(deepest penetration [m] left, the engine's placed state) after forward dynamics at
        ``qpos`` with the servos' targets ``ctrl``."""


def place(engine: PlacementEngine, up: Upright, hips_offset, p, xp=np):
    """Seated placement of one pose in one world: the sequence both engines run.

    The hips go over the object's centre (+ ``p.seat_offset_m`` + the world's ``hips_offset``
    [2]), the seat resting on the object's surface where the discovered height puts it
    (``seat_rest_lift``); limbs then inside the floor or the object move the whole robot out
    along the contact normal (``depenetration``, ``PLACEMENT_ROUNDS`` rounds); the servos hold
    the pose. Unplaceable: no seat point over the object, a total move over
    ``p.max_shift_m``, or ``p.max_penetration_m`` left.

    Returns:
      (placed, shift [m], residual penetration [m], the engine's placed state, ctrl [nu]).
    """
    b = engine.base_qpos
    shift = p.seat_offset_m + hips_offset - up.hips[:2]
    xpos = updated(up.geom_xpos, (slice(None), slice(0, 2)), shift, xp, add=True)
    seat = engine.seat_ids
    dz, supported = seat_rest_lift(xpos[seat], up.geom_xmat[seat], engine.seat_radius,
                                   engine.seat_half_length, engine.obj, engine.object_half_xy,
                                   p, xp=xp)
    qpos = updated(up.qpos, slice(b, b + 2), shift, xp, add=True)
    qpos = updated(qpos, b + 2, xp.where(supported, dz, 0.0), xp, add=True)
    moved = xp.zeros(3, qpos.dtype)
    for _ in range(PLACEMENT_ROUNDS):
        dist, normal, robot_first = engine.robot_contacts(qpos)
        if dist.shape[0]:  # (MuJoCo C lists only the contacts there are)
            move = depenetration(dist, normal, robot_first, xp)
            qpos, moved = updated(qpos, slice(b, b + 3), move, xp, add=True), moved + move
    ctrl = xp.zeros(engine.nu, qpos.dtype)
    actuated = up.joints[engine.actuator_joint]
    ctrl = updated(ctrl, slice(0, actuated.shape[0]), actuated, xp)
    residual, placed_state = engine.settle(qpos, ctrl)
    shift_m = xp.linalg.norm(moved)
    placed = supported & (shift_m <= p.max_shift_m) & (residual <= p.max_penetration_m)
    return placed, shift_m, residual, placed_state, ctrl

