"""The fitness protocol, defined once and used by both engines (MJX and MuJoCo C).

Every number and formula of the protocol lives here: the step schedule, the drive signals,
the seated placement geometry, the self-penetration test, the seated-survival checks and their
failure codes, the realistic variation of the worlds, and the scoring. Array functions take
``xp`` (``numpy`` or ``jax.numpy``) so that the MJX rollout and the MuJoCo C engine run the
identical math; only reading the state out of each engine differs.

The protocol (NOTES.md, "Fitness"): a pose is placed with its seat (pelvis and thighs) resting
on the object's surface, lands for ``settle_s``, then runs the levels in sequence on one robot:
level l drives the object for ``drive_s`` with l/(L-1) of the peak (level 0: no drive) and then
holds still for ``hold_s``. A level is survived when every step of its drive and hold passes the
step checks and the end of its hold passes the hold checks. F = (n - 1)/(L - 1) for the n levels
survived in a row from level 0 (0 if level 0 fails), each level counted when it is survived in
``required_fraction`` of the pose's K variation worlds.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

GRAVITY_M_S2 = 9.81
# Windows shorter than this many steps are a configuration error (a 1-step ladder "survives").
MIN_WINDOW_STEPS = 10
# Points sampled along each seat capsule for the resting placement (spacing ~1 cm on a thigh).
SEAT_SAMPLES = 9
# Rounds of "move the robot out of its deepest penetration, along that contact's normal" at
# placement: feet in the floor lift it, calves against the box's front face push it forward,
# a shin against the ball pushes it out; several contacts need several rounds.
PLACEMENT_ROUNDS = 4

# Failure codes (first failure of a pose; 0 = none). Step checks are listed in the priority
# used when several fail on one step.
OK = 0
FAIL_INVALID_GENOME = 1  # a gene outside its limits, HipYawPitch uncoupled, or not finite
FAIL_NOT_SITTING = 2  # a hip pitch not flexed past delta
FAIL_SELF_PENETRATION = 3  # a limb inside another (listed robot-robot pairs) at placement
FAIL_UNPLACEABLE = 4  # seat not over the object, or limbs inside the floor/object
FAIL_UNSTABLE = 5  # the simulation went non-finite (MJX) or reset itself (MuJoCo C)
FAIL_HEAD_LOW = 6
FAIL_TILTED = 7
FAIL_OFF_SEAT = 8  # hips no longer over the seat
FAIL_HIPS_LOW = 9
FAIL_WEIGHT_OFF_SEAT = 10  # end of a hold: the object carries too little of the weight
FAIL_NOT_AT_REST = 11  # end of a hold: still moving
NOT_REACHED = -1  # per-world level code: the world stopped before this level (early exit)
FAIL_NAMES = {OK: "none", FAIL_INVALID_GENOME: "invalid genome", FAIL_NOT_SITTING: "not sitting",
              FAIL_SELF_PENETRATION: "self-penetration", FAIL_UNPLACEABLE: "unplaceable",
              FAIL_UNSTABLE: "unstable", FAIL_HEAD_LOW: "head low", FAIL_TILTED: "tilted",
              FAIL_OFF_SEAT: "off the seat", FAIL_HIPS_LOW: "hips low",
              FAIL_WEIGHT_OFF_SEAT: "weight off the seat", FAIL_NOT_AT_REST: "not at rest"}


# ---------------------------------------------------------------------------------------------
# Schedule (static step counts) and traced parameters.
# ---------------------------------------------------------------------------------------------

class Schedule(NamedTuple):
    """Static step counts of one rollout (Python ints). Step i advances the state from time
    i dt to (i + 1) dt; the checks look at the state after each step of every level."""

    dt: float
    n_settle: int
    n_drive: int
    n_hold: int
    n_final_hold: int  # the last level's hold (= n_hold in the fitness; longer to verify)
    num_levels: int

    @property
    def n_window(self) -> int:
        """Steps of one level (drive + hold), the last level's excepted."""
        return self.n_drive + self.n_hold

    def level_start(self, level: int) -> int:
        return self.n_settle + level * self.n_window

    def level_end(self, level: int) -> int:
        """One past the last step of ``level`` (its hold's end)."""
        if level == self.num_levels - 1:
            return self.level_start(level) + self.n_drive + self.n_final_hold
        return self.level_start(level + 1)

    @property
    def total_steps(self) -> int:
        return self.level_end(self.num_levels - 1)


def _steps(seconds: float, dt: float, what: str) -> int:
    if not math.isfinite(seconds):
        raise ValueError(f"{what} = {seconds!r} s must be finite")
    n = int(round(seconds / dt))
    if n < MIN_WINDOW_STEPS:
        raise ValueError(f"{what} = {seconds:g} s is {n} steps of {dt:g} s; at least "
                         f"{MIN_WINDOW_STEPS} are needed")
    return n


def make_schedule(timestep_s: float, cfg, final_hold_s: float | None = None) -> Schedule:
    """The step counts of a ``FitnessConfig`` at ``timestep_s``; ``final_hold_s`` lengthens the
    last level's hold (verification). Raises ValueError for windows of too few steps."""
    if not (math.isfinite(timestep_s) and timestep_s > 0):
        raise ValueError(f"timestep {timestep_s!r} s must be finite and > 0")
    final = cfg.hold_s if final_hold_s is None else final_hold_s
    return Schedule(dt=float(timestep_s), n_settle=_steps(cfg.settle_s, timestep_s, "settle_s"),
                    n_drive=_steps(cfg.drive_s, timestep_s, "drive_s"),
                    n_hold=_steps(cfg.hold_s, timestep_s, "hold_s"),
                    n_final_hold=_steps(final, timestep_s, "final hold"),
                    num_levels=int(cfg.num_levels))


def level_amplitudes(peak: float, num_levels: int) -> np.ndarray:
    """Level l gets l / (L - 1) of the peak (level 0: none). ``f32[L]``."""
    return (peak * np.arange(num_levels) / (num_levels - 1)).astype(np.float32)


class ProtocolParams(NamedTuple):
    """Traced protocol numbers (f32 scalars unless noted): sweeps over them never recompile.

    Engines receive these as arrays (jax in MJX, numpy in MuJoCo C)."""

    amplitudes: object  # f32[L]: box lateral amplitude [m] or ball peak push [N] per level
    drive_s: object
    frequency_hz: object
    ramp_s: object
    push_s: object
    head_min_m: object
    cos_tilt_max: object  # cos(tilt_max): the torso's z-axis z-component must exceed it
    seat_margin_m: object
    ball_axis_max_m: object
    hip_floor_min_m: object
    weight_share_min: object
    rest_speed_max_m_s: object
    rest_angular_speed_max_rad_s: object
    rest_joint_speed_max_rad_s: object
    sitting_delta_rad: object
    clearance_m: object
    max_shift_m: object
    max_penetration_m: object
    self_penetration_max_m: object
    seat_offset_m: object  # f32[2]: hips' xy offset from the object's centre
    head_rad: object  # f32[2]: HeadYaw, HeadPitch held fixed
    seat_height_m: object  # where placement believes the object's top is (discovered)


def params_from_config(obj: str, cfg, seat_height_m: float) -> ProtocolParams:
    """``ProtocolParams`` (numpy f32) for object ``obj`` from a ``FitnessConfig``, the seat at
    ``seat_height_m`` (the discovered height)."""
    f32 = np.float32
    peak = cfg.box_amplitude_max_m if obj == "box" else cfg.ball_force_max_n
    return ProtocolParams(
        amplitudes=level_amplitudes(peak, cfg.num_levels), drive_s=f32(cfg.drive_s),
        frequency_hz=f32(cfg.box_frequency_hz), ramp_s=f32(cfg.box_ramp_s),
        push_s=f32(cfg.ball_push_s), head_min_m=f32(cfg.head_min_m),
        cos_tilt_max=f32(np.cos(np.deg2rad(cfg.tilt_max_deg))),
        seat_margin_m=f32(cfg.seat_margin_m), ball_axis_max_m=f32(cfg.ball_axis_max_m),
        hip_floor_min_m=f32(cfg.hip_floor_min_m), weight_share_min=f32(cfg.weight_share_min),
        rest_speed_max_m_s=f32(cfg.rest_speed_max_m_s),
        rest_angular_speed_max_rad_s=f32(cfg.rest_angular_speed_max_rad_s),
        rest_joint_speed_max_rad_s=f32(cfg.rest_joint_speed_max_rad_s),
        sitting_delta_rad=f32(np.deg2rad(cfg.sitting_delta_deg)),
        clearance_m=f32(cfg.clearance_m), max_shift_m=f32(cfg.max_shift_m),
        max_penetration_m=f32(cfg.max_penetration_m),
        self_penetration_max_m=f32(cfg.self_penetration_max_m),
        seat_offset_m=np.array([cfg.seat_offset_x_m, 0.0], f32),
        head_rad=np.array([cfg.head_yaw_rad, cfg.head_pitch_rad], f32),
        seat_height_m=f32(seat_height_m))


# ---------------------------------------------------------------------------------------------
# Drive signals: the object actuator's control (box: shake-table target [m]; ball: push [N]).
# ---------------------------------------------------------------------------------------------

def _smoothstep(u, xp):
    u = xp.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _dsmoothstep(u, xp):
    inside = (u > 0.0) & (u < 1.0)
    return xp.where(inside, 6.0 * u * (1.0 - u), 0.0)


def box_target(tau, amplitude, p: ProtocolParams, kv_over_kp, xp=np):
    """Shake-table target [m] at drive time ``tau`` [s]: ``A sin(2 pi f tau)`` under a
    smoothstep envelope that rises over ``ramp_s`` and falls over the last ``ramp_s`` of
    ``drive_s`` (whole cycles: the table starts and ends at rest), plus the velocity
    feed-forward ``(kv/kp) dy/dt`` so that the PD table tracks without lag. 0 outside."""
    w = 2.0 * np.pi * p.frequency_hz
    ramp = xp.maximum(p.ramp_s, 1e-6)  # branch-free under jit; 0 means a hard start
    u_in, u_out = tau / ramp, (p.drive_s - tau) / ramp
    env = _smoothstep(u_in, xp) * _smoothstep(u_out, xp)
    denv = (_dsmoothstep(u_in, xp) * _smoothstep(u_out, xp)
            - _smoothstep(u_in, xp) * _dsmoothstep(u_out, xp)) / ramp
    inside = (tau >= 0.0) & (tau <= p.drive_s)
    y = amplitude * xp.sin(w * tau) * env
    dy = amplitude * (w * xp.cos(w * tau) * env + xp.sin(w * tau) * denv)
    return xp.where(inside, y + kv_over_kp * dy, 0.0)


def ball_push(tau, amplitude, p: ProtocolParams, xp=np):
    """Push [N] along -x (toward the hips) at drive time ``tau``: a half-sine of ``push_s``."""
    inside = (tau >= 0.0) & (tau <= p.push_s)
    return xp.where(inside, amplitude * xp.sin(np.pi * xp.clip(tau, 0.0, p.push_s)
                                               / p.push_s), 0.0)


def drive(obj: str, tau, amplitude, p: ProtocolParams, kv_over_kp: float = 0.0, xp=np):
    """The object actuator's control at drive time ``tau`` [s] of a level of ``amplitude``."""
    if obj == "box":
        return box_target(tau, amplitude, p, kv_over_kp, xp)
    return ball_push(tau, amplitude, p, xp)


# ---------------------------------------------------------------------------------------------
# Placement geometry (engines read geom poses after forward kinematics).
# ---------------------------------------------------------------------------------------------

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
                   p: ProtocolParams, centre_xy=(0.0, 0.0), xp=np):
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


def genome_invalid(genome, lower, upper, l_hyp: int, r_hyp: int, xp=np):
    """True where a genome ``[..., 22]`` cannot be executed on a NAO: a gene outside its joint
    limits (1e-6 rad slack for float round-off), HipYawPitch uncoupled, or not finite."""
    slack = 1e-6
    finite = xp.all(xp.isfinite(genome), axis=-1)
    inside = xp.all((genome >= lower - slack) & (genome <= upper + slack), axis=-1)
    coupled = xp.abs(genome[..., l_hyp] - genome[..., r_hyp]) <= slack
    return ~(finite & inside & coupled)


# ---------------------------------------------------------------------------------------------
# Seated-survival checks.
# ---------------------------------------------------------------------------------------------

def seat_margin(hips, centre, obj: str, object_half_xy, p: ProtocolParams, xp=np):
    """How far [m] the hips (mid hip joints) are inside the seat region, horizontally; <= 0 is
    off the seat. Box: inside the top face shrunk by ``seat_margin_m``; ball: within
    ``ball_axis_max_m`` of the ball's vertical axis."""
    dxy = hips[..., :2] - centre[..., :2]
    if obj == "box":
        return xp.min(object_half_xy - p.seat_margin_m - xp.abs(dxy), axis=-1)
    return p.ball_axis_max_m - xp.sqrt(xp.sum(dxy * dxy, axis=-1))


def step_failure(head_z, hips, centre, torso_zz, finite, obj: str, object_half_xy,
                 p: ProtocolParams, xp=np):
    """The failure code of one state (0 = seated): non-finite, head below gamma, torso tilted
    past the limit, hips off the seat, hips near the floor, in that priority."""
    margin = seat_margin(hips, centre, obj, object_half_xy, p, xp)
    code = xp.where(hips[..., 2] > p.hip_floor_min_m, OK, FAIL_HIPS_LOW)
    code = xp.where(margin > 0.0, code, FAIL_OFF_SEAT)
    code = xp.where(torso_zz > p.cos_tilt_max, code, FAIL_TILTED)
    code = xp.where(head_z > p.head_min_m, code, FAIL_HEAD_LOW)
    return xp.where(finite, code, FAIL_UNSTABLE)


def weight_share(object_force_z_on_robot, robot_mass_kg):
    """Share of the robot's weight the object carries: the vertical force [N] of all
    robot-object contacts on the robot over m g."""
    return object_force_z_on_robot / (robot_mass_kg * GRAVITY_M_S2)


def hold_failure(share, speed, angular_speed, joint_speed, p: ProtocolParams, xp=np):
    """The failure code at the end of a hold (0 = seated at rest): the object carries less than
    ``weight_share_min`` of the weight, or the robot still moves (torso linear or angular speed
    or the fastest hinge over its limit)."""
    moving = ((speed > p.rest_speed_max_m_s) | (angular_speed > p.rest_angular_speed_max_rad_s)
              | (joint_speed > p.rest_joint_speed_max_rad_s) | ~xp.isfinite(speed))
    code = xp.where(moving, FAIL_NOT_AT_REST, OK)
    return xp.where(share >= p.weight_share_min, code, FAIL_WEIGHT_OFF_SEAT)


# ---------------------------------------------------------------------------------------------
# Realistic variation: K worlds per pose, world 0 nominal.
# ---------------------------------------------------------------------------------------------

class Variation(NamedTuple):
    """One or more variation worlds (leading axes ``[...]``); world 0 of a pose is nominal."""

    hips_offset_m: object  # f32[..., 2] placement offset of the hips in x, y
    floor_friction: object  # f32[...] scale of robot-floor and ball-floor friction
    object_friction: object  # f32[...] scale of robot-object friction
    link_mass: object  # f32[..., n_links] scale of each robot body's mass and inertia
    servo_kp: object  # f32[..., n_servos] scale of each servo's stiffness
    object_mass: object  # f32[...] scale of the object's mass and inertia


def draw_variation(key, num_worlds: int, num_links: int, num_servos: int, vcfg) -> Variation:
    """``num_worlds`` worlds from ``key`` (jax): world 0 nominal, the others uniform in the
    ``VariationConfig`` ranges (the object's mass log-uniform). The same key, the same worlds."""
    import jax
    import jax.numpy as jnp

    k = jax.random.split(key, 6)
    shape = (num_worlds,)

    def u(key_i, extra, lo, hi):
        return jax.random.uniform(key_i, shape + extra, jnp.float32, lo, hi)

    drawn = Variation(
        hips_offset_m=u(k[0], (2,), -vcfg.hips_offset_max_m, vcfg.hips_offset_max_m),
        floor_friction=u(k[1], (), vcfg.friction_min, vcfg.friction_max),
        object_friction=u(k[2], (), vcfg.friction_min, vcfg.friction_max),
        link_mass=u(k[3], (num_links,), vcfg.link_mass_min, vcfg.link_mass_max),
        servo_kp=u(k[4], (num_servos,), vcfg.servo_kp_min, vcfg.servo_kp_max),
        object_mass=jnp.exp(u(k[5], (), np.log(vcfg.object_mass_min),
                              np.log(vcfg.object_mass_max))))
    nominal = nominal_variation(num_links, num_servos, xp=jnp)
    first = jnp.arange(num_worlds) == 0

    def pick(d, n):
        mask = first.reshape((num_worlds,) + (1,) * (d.ndim - 1))
        return jnp.where(mask, n, d)

    return Variation(*(pick(d, n) for d, n in zip(drawn, nominal)))


def nominal_variation(num_links: int, num_servos: int, xp=np) -> Variation:
    """The nominal world (no variation), one world without leading axes."""
    f32 = np.float32
    return Variation(xp.zeros(2, f32), xp.ones((), f32), xp.ones((), f32),
                     xp.ones(num_links, f32), xp.ones(num_servos, f32), xp.ones((), f32))


class VariationLayout(NamedTuple):
    """Where each variation lands in the model (numpy indices, resolved once per scene)."""

    floor_pairs: np.ndarray  # i32[*] contact pairs with the floor (robot-floor, ball-floor)
    object_pairs: np.ndarray  # i32[*] robot-object contact pairs
    robot_bodies: np.ndarray  # i32[n_links]
    servos: np.ndarray  # i32[n_servos] the robot's position actuators
    object_body: int


# The model fields the variation changes (the same names in mujoco.MjModel and mjx.Model).
VARIED_FIELDS = ("pair_friction", "body_mass", "body_inertia", "actuator_gainprm",
                 "actuator_biasprm")


def varied_fields(base: dict, layout: VariationLayout, v: Variation, xp=np) -> dict:
    """The ``VARIED_FIELDS`` of one world: ``base`` (the nominal model's arrays) under variation
    ``v`` (one world). Masses and inertias scale together (same shape, same CoM); a servo's
    stiffness kp is gain[0] and -bias[1] of a MuJoCo position actuator."""
    friction = base["pair_friction"]
    scale = xp.ones(friction.shape[0], friction.dtype)
    scale = _set(scale, layout.floor_pairs, v.floor_friction, xp)
    scale = _set(scale, layout.object_pairs, v.object_friction, xp)
    mass_scale = xp.ones(base["body_mass"].shape[0], base["body_mass"].dtype)
    mass_scale = _set(mass_scale, layout.robot_bodies, v.link_mass, xp)
    mass_scale = _set(mass_scale, np.array([layout.object_body]), v.object_mass, xp)
    kp_scale = xp.ones(base["actuator_gainprm"].shape[0], base["actuator_gainprm"].dtype)
    kp_scale = _set(kp_scale, layout.servos, v.servo_kp, xp)
    gain, bias = base["actuator_gainprm"], base["actuator_biasprm"]
    return {"pair_friction": friction * scale[:, None],
            "body_mass": base["body_mass"] * mass_scale,
            "body_inertia": base["body_inertia"] * mass_scale[:, None],
            "actuator_gainprm": _set_col(gain, 0, gain[:, 0] * kp_scale, xp),
            "actuator_biasprm": _set_col(bias, 1, bias[:, 1] * kp_scale, xp)}


def _set(array, index, value, xp):
    if xp is np:
        out = np.array(array, copy=True)
        out[index] = value
        return out
    return array.at[index].set(value)


def _set_col(array, col, value, xp):
    if xp is np:
        out = np.array(array, copy=True)
        out[:, col] = value
        return out
    return array.at[:, col].set(value)


# ---------------------------------------------------------------------------------------------
# Scoring.
# ---------------------------------------------------------------------------------------------

def fitness_from_levels(survived, valid, xp=np):
    """F = 1/(L-1) x the highest level l with levels 0..l all survived; 0 if level 0 fails.

    Args:
      survived: ``bool[..., L]`` per-level survival.
      valid: ``bool[...]`` the pose may score (a valid, sitting, placeable genome).
    Returns:
      (fitness ``f32[...]``, levels passed in a row from 0 ``i32[...]``).
    """
    num_levels = survived.shape[-1]
    run = xp.cumprod(survived.astype(xp.int32), axis=-1).sum(axis=-1)
    run = xp.where(valid, run, 0)
    fitness = xp.where(run > 0, (run - 1) / (num_levels - 1), 0.0).astype(xp.float32)
    return fitness, run.astype(xp.int32)


def required_worlds(num_worlds: int, fraction: float) -> int:
    """Worlds (of K) that must survive a level for it to count."""
    return max(1, int(math.ceil(fraction * num_worlds - 1e-9)))


def pose_survival(level_codes, required: int, xp=np):
    """Per-pose survival ``bool[..., L]`` from per-world per-level codes ``i32[..., K, L]``
    (0 passed, a failure code, or NOT_REACHED): a world survives level l when it passed 0..l;
    the pose survives l when at least ``required`` of its K worlds do."""
    world = xp.cumprod((level_codes == OK).astype(xp.int32), axis=-1)
    return xp.sum(world, axis=-2) >= required


def first_failure(fail_step, fail_code, xp=np):
    """The pose's first failure over its K worlds: (step ``i32[...]``, code ``i32[...]``) of the
    earliest failing world (ties: the lowest world). ``fail_step [..., K]`` is -1 where a world
    never failed."""
    big = np.iinfo(np.int32).max
    step = xp.where(fail_step >= 0, fail_step, big)
    k = xp.argmin(step, axis=-1)
    first_step = xp.take_along_axis(step, k[..., None], axis=-1)[..., 0]
    first_code = xp.take_along_axis(fail_code, k[..., None], axis=-1)[..., 0]
    none = first_step == big
    return xp.where(none, -1, first_step), xp.where(none, OK, first_code)


# Margins: how far a survived level stayed from failing, each scaled to [0, 1] (1 = this far or
# more from its threshold). The seat: the hips this far inside the seat region (the hips offset
# of the variation is up to 1 cm, a slide under a shake a few cm). The weight share and the
# torso's tilt: from their threshold to their best (1.0, upright). The rest speed: from its
# limit to zero. What a pose holds in K worlds, it holds in more with wider margins.
SEAT_MARGIN_FULL_M = 0.04


def level_margin(min_seat_margin_m, weight_share, min_torso_zz, rest_speed_m_s,
                 p: ProtocolParams, xp=np):
    """The weakest margin of each survived level ``[..., L]`` (NaN where not survived): the
    smallest of the seat, weight-share, tilt and rest-speed margins, each in [0, 1]."""
    def unit(x):
        return xp.clip(x, 0.0, 1.0)

    terms = (unit(min_seat_margin_m / SEAT_MARGIN_FULL_M),
             unit((weight_share - p.weight_share_min)
                  / xp.maximum(1.0 - p.weight_share_min, 1e-6)),
             unit((min_torso_zz - p.cos_tilt_max) / xp.maximum(1.0 - p.cos_tilt_max, 1e-6)),
             unit(1.0 - rest_speed_m_s / p.rest_speed_max_m_s))
    out = terms[0]
    for t in terms[1:]:
        out = xp.minimum(out, t)
    return out


# Per-world, per-level measurements every engine reports (``[..., K, L]``), and how the pose's
# value of a level is reduced over its worlds that survived through that level.
LEVEL_MEASURES = {"min_head_height_m": "min", "min_torso_zz": "min",
                  "min_seat_margin_m": "min", "weight_share": "min", "rest_speed_m_s": "max"}


def depenetration(dist, normal, robot_first, xp=np):
    """The move [m] ``[3]`` that takes the robot out of its deepest penetrating contact: the
    contact with the smallest ``dist [n]`` (< 0), along its ``normal [n,3]`` (which points from
    geom 1 to geom 2; ``robot_first [n]``: the robot is geom 1). Zero without penetration."""
    deepest = xp.argmin(dist)
    depth = xp.maximum(-dist[deepest], 0.0)
    sign = xp.where(robot_first[deepest], -1.0, 1.0)
    return sign * depth * normal[deepest]


def score(invalid, sitting, self_pen, placed, shift, penetration, level_code, level_step,
          measures: dict, p: ProtocolParams, schedule: Schedule, required: int, xp=np):
    """F and the metrics of a population from what an engine measured.

    Args:
      invalid, sitting: ``bool[pop]``; self_pen: ``f32[pop]`` (``self_penetration``).
      placed, shift, penetration: ``[pop, K]`` placement of each variation world.
      level_code, level_step: ``i32[pop, K, L]`` each world's first failure code in each level
        (0 passed, NOT_REACHED after an early exit) and its global step (-1 none).
      measures: ``LEVEL_MEASURES`` names -> ``f32[pop, K, L]``.
      schedule: the step counts; required: worlds (of K) that must pass a level.
    Returns:
      (fitness ``f32[pop]``, metrics dict; see ``nao_mjx.fitness.METRIC_DOC``).
    """
    self_bad = self_pen > p.self_penetration_max_m
    all_placed = xp.all(placed, axis=-1)
    valid = ~invalid & sitting & ~self_bad & all_placed
    survived = pose_survival(level_code, required, xp) & valid[..., None]
    fitness, run = fitness_from_levels(survived, valid, xp)
    # Each world's first failure: the first level with a failure code, then over worlds.
    failing = (level_code != OK) & (level_code != NOT_REACHED)
    first_level = xp.argmax(failing, axis=-1)
    any_fail = xp.any(failing, axis=-1)
    w_code = xp.where(any_fail, xp.take_along_axis(level_code, first_level[..., None],
                                                   axis=-1)[..., 0], OK)
    w_step = xp.where(any_fail, xp.take_along_axis(level_step, first_level[..., None],
                                                   axis=-1)[..., 0], -1)
    step, code = first_failure(w_step, w_code, xp)
    pose_code = xp.where(all_placed, code, FAIL_UNPLACEABLE)
    pose_code = xp.where(self_bad, FAIL_SELF_PENETRATION, pose_code)
    pose_code = xp.where(sitting, pose_code, FAIL_NOT_SITTING)
    pose_code = xp.where(invalid, FAIL_INVALID_GENOME, pose_code)
    ladder = valid & (step >= 0)
    fail_time = xp.where(ladder, (step + 1).astype(xp.float32) * np.float32(schedule.dt),
                         np.nan)
    # Progress: levels passed plus the share of the next level survived, over L. The levels
    # run in sequence, so it refines F (more levels passed = later first failure) and grades
    # the poses that F alone ranks equal (search strategies climb it).
    starts = xp.asarray([schedule.level_start(lv) for lv in range(schedule.num_levels)]
                        + [schedule.total_steps])
    nxt = xp.minimum(run, schedule.num_levels - 1)
    window = (starts[nxt + 1] - starts[nxt]).astype(xp.float32)
    within = xp.clip((step - starts[nxt] + 1).astype(xp.float32) / window, 0.0, 1.0)
    within = xp.where(ladder & (step >= starts[nxt]), within, 0.0)
    progress = xp.where(valid, (run.astype(xp.float32) + within) / schedule.num_levels, 0.0)
    progress = xp.where(run == schedule.num_levels, 1.0, progress)
    world_ok = xp.cumprod((level_code == OK).astype(xp.int32), axis=-1) > 0
    metrics = {"levels_passed": run, "progress": progress.astype(xp.float32),
               "survived": survived, "fail_code": pose_code.astype(
        xp.int32), "fail_time_s": fail_time.astype(xp.float32),
               "unstable": valid & (pose_code == FAIL_UNSTABLE), "invalid": invalid,
               "is_sitting": sitting, "placed": all_placed & ~invalid,
               "self_penetration_m": xp.where(invalid, np.nan, self_pen).astype(xp.float32),
               "shift_m": xp.where(invalid, np.nan, xp.max(shift, axis=-1)).astype(xp.float32),
               "penetration_m": xp.where(invalid, np.nan, xp.max(penetration, axis=-1)
                                         ).astype(xp.float32)}
    for name, how in LEVEL_MEASURES.items():
        value = measures[name]
        if how == "min":
            reduced = xp.min(xp.where(world_ok, value, np.inf), axis=-2)
        else:
            reduced = xp.max(xp.where(world_ok, value, -np.inf), axis=-2)
        metrics[name] = xp.where(survived, reduced, np.nan).astype(xp.float32)
    zz = metrics.pop("min_torso_zz")
    # The weakest margin over the survived levels (0 when none): how near the pose came to
    # failing what it passed, in the worst of its worlds.
    margins = level_margin(metrics["min_seat_margin_m"], metrics["weight_share"], zz,
                           metrics["rest_speed_m_s"], p, xp)
    margin = xp.min(xp.where(survived, margins, 1.0), axis=-1)
    metrics["margin"] = xp.where(run > 0, margin, 0.0).astype(xp.float32)
    metrics["level_margin"] = xp.where(survived, margins, np.nan).astype(xp.float32)
    metrics["max_tilt_deg"] = xp.degrees(xp.arccos(xp.clip(zz, -1.0, 1.0))).astype(xp.float32)
    return fitness, metrics
