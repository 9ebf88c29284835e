"""The fitness protocol, defined once and used by both engines (MJX and MuJoCo C).

Every number and formula of the protocol lives here: the step schedule, the drive signals,
the seated-survival checks and their failure codes, and the scoring; the placement geometry
and the self-penetration test are in ``nao_mjx.geometry``, the worlds' variation in
``nao_mjx.variation``. Array functions take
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
    """The step counts of a ``FitnessConfig`` at ``timestep_s``; the last level's hold is
    ``final_hold_s`` where given (verification), else the config's ``final_hold_s`` (0:
    ``hold_s``). Raises ValueError for windows of too few steps."""
    if not (math.isfinite(timestep_s) and timestep_s > 0):
        raise ValueError(f"timestep {timestep_s!r} s must be finite and > 0")
    if final_hold_s is None:
        final_hold_s = getattr(cfg, "final_hold_s", 0.0) or cfg.hold_s
    final = final_hold_s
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
# Which genomes may roll out.
# ---------------------------------------------------------------------------------------------

def genome_invalid(genome, lower, upper, l_hyp: int, r_hyp: int, xp=np):
    """True where a genome ``[..., 22]`` cannot be executed on a NAO: a gene outside its joint
    limits (1e-6 rad slack for float round-off), HipYawPitch uncoupled, or not finite."""
    slack = 1e-6
    finite = xp.all(xp.isfinite(genome), axis=-1)
    inside = xp.all((genome >= lower - slack) & (genome <= upper + slack), axis=-1)
    coupled = xp.abs(genome[..., l_hyp] - genome[..., r_hyp]) <= slack
    return ~(finite & inside & coupled)


def may_roll_out(invalid, sitting, placed, self_penetration_m, p: ProtocolParams):
    """Which poses roll out (every engine): a valid genome that sits (``genome.is_sitting``),
    placed in every world (``placed``: all its worlds) and whose limbs overlap no more than
    ``self_penetration_max_m`` beyond the zero pose's. The others score 0 unrolled."""
    return ~invalid & sitting & placed & (self_penetration_m <= p.self_penetration_max_m)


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


def hold_check(object_force_z_on_robot, robot_mass_kg, qvel, base_dof: int, joint_dof,
               p: ProtocolParams, xp=np):
    """The end-of-hold check of one world, from its state after the hold's last step (forces
    computed): (failure code, weight share, torso speed [m/s]). ``qvel [nv]``: the free
    base's 6 speeds at ``base_dof``; ``joint_dof``: the hinges' dof indices. Both engines'."""
    share = weight_share(object_force_z_on_robot, robot_mass_kg)
    speed = xp.linalg.norm(qvel[base_dof:base_dof + 3])
    angular = xp.linalg.norm(qvel[base_dof + 3:base_dof + 6])
    joint = xp.max(xp.abs(qvel[joint_dof]))
    return hold_failure(share, speed, angular, joint, p, xp), share, speed


# ---------------------------------------------------------------------------------------------
# When a pose's rollout stops.
# ---------------------------------------------------------------------------------------------

def cannot_pass(failed, pose_of, num_poses: int, num_worlds: int, required: int, xp=np):
    """``bool[num_poses]``: poses that can no longer pass the level they are in, because more
    than ``num_worlds - required`` of their worlds failed (``failed bool[N]``, world j of pose
    ``pose_of[j]``). Both engines stop such a pose's worlds: none of them can change its F."""
    ones = failed.astype(xp.int32)
    if xp is np:
        lost = np.zeros(num_poses, np.int32)
        np.add.at(lost, pose_of, ones)
    else:
        lost = xp.zeros(num_poses, xp.int32).at[pose_of].add(ones)
    return lost > num_worlds - required

