"""The settings' sections as frozen dataclasses, each checked on construction (ranges, units
in the field names, choices): physics, scene, fitness, variation, verify, discovery, ga. The
whole ``Config`` and its TOML files: ``nao_mjx.config``."""

from __future__ import annotations

import dataclasses
import math
import typing


class ConfigError(ValueError):
    """A config file or override that does not fit the schema."""


def _check_numbers(obj):
    """Every float field finite (inf or NaN would only fail later, after minutes of work),
    and every number inside the range its class states (``RANGES``: what means something
    physically or fits a machine; a timestep of 1e-300 s would never end a rollout)."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{type(obj).__name__}.{f.name} must be a finite number, got "
                              f"{value!r}")
    for name, (lo, hi, why) in getattr(obj, "RANGES", {}).items():
        value = getattr(obj, name)
        if not lo <= value <= hi:
            section = type(obj).__name__.removesuffix("Config").lower()
            raise ConfigError(f"{section}.{name} = {value!r} is outside {lo:g}..{hi:g} ({why})")


def _check_choice(obj, name, choices):
    if getattr(obj, name) not in choices:
        raise ConfigError(f"{type(obj).__name__}.{name} must be one of {', '.join(choices)}; "
                          f"got {getattr(obj, name)!r}")


@dataclasses.dataclass(frozen=True)
class PhysicsConfig:
    """Simulation settings shared by MuJoCo C and MJX (see NOTES.md, "Solver settings")."""

    RANGES: typing.ClassVar[dict] = {
        "timestep_s": (0.0005, 0.01, "0.5-10 ms: stable servos, checks every few ms"),
        "iterations": (1, 100, "solver iterations a step"),
        "ls_iterations": (1, 100, "line-search iterations a solver iteration")}

    timestep_s: float = 0.004
    integrator: str = "implicitfast"  # position servos with kv: damping handled implicitly
    solver: str = "Newton"
    iterations: int = 4
    ls_iterations: int = 4  # 4, not 8: 1.21x in MJX, the same F (NOTES.md, "Speed levers")
    cone: str = "pyramidal"
    # MJX back end: jax; warp (MuJoCo Warp: needs warp-lang, pip install '.[warp]', and an
    # NVIDIA GPU); auto: warp where it imports on a CUDA GPU, else jax (Warp agrees with C
    # better than MJX-JAX and runs 5x faster on an H100: NOTES.md, "Throughput"). Placement
    # and discovery always run on jax.
    impl: str = "auto"

    def __post_init__(self):
        _check_numbers(self)
        _check_choice(self, "integrator", ("Euler", "implicitfast", "RK4"))  # what MJX runs
        _check_choice(self, "solver", ("Newton", "CG"))
        _check_choice(self, "cone", ("pyramidal", "elliptic"))
        _check_choice(self, "impl", ("jax", "warp", "auto"))


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """The floor and the objects (see NOTES.md, "Scene")."""

    RANGES: typing.ClassVar[dict] = {
        "box_depth_m": (0.05, 0.5, "a seat NAO's hips and thighs fit on"),
        "box_width_m": (0.1, 1.0, "a seat NAO's hips and thighs fit on"),
        "box_mass_kg": (1.0, 1000.0, "heavier than a toy, lighter than furniture"),
        "box_drive_kp": (1e3, 1e7, "N/m: a shake table that tracks 2 Hz, stable at 4 ms"),
        "ball_mass_kg": (0.05, 50.0, "a ball the robot can sit on"),
        "ball_damping": (0.0, 10.0, "rolling loss"),
        "floor_friction": (0.05, 3.0, "friction coefficients"),
        "object_friction": (0.05, 3.0, "friction coefficients")}

    box_depth_m: float = 0.12  # along the robot's forward axis when seated
    box_width_m: float = 0.30
    box_mass_kg: float = 20.0  # heavy against the robot (5.36 kg): the table sets the motion
    box_drive_kp: float = 1.0e5  # N/m shake-table stiffness: 11 Hz bandwidth for a 2 Hz shake
    ball_mass_kg: float = 1.0
    ball_damping: float = 0.01  # N s/m and N m s/rad on the ball's free joint: rolling loss
    floor_friction: float = 1.0
    object_friction: float = 0.8

    def __post_init__(self):
        _check_numbers(self)


@dataclasses.dataclass(frozen=True)
class FitnessConfig:
    """Seated placement, the sequential shake ladder and the seated-survival test.

    One robot per (pose, variation world) lands (``settle_s``), then runs the levels in
    sequence: level l drives the object for ``drive_s`` with l / (num_levels - 1) of the peak
    (level 0: no drive) and holds still for ``hold_s``. Checked at every step of every drive
    and hold: head top above ``head_min_m``, torso tilt under ``tilt_max_deg``, hips over the
    seat, hips above the floor; at the end of every hold: the object carries at least
    ``weight_share_min`` of the robot's weight and the robot is at rest. The reasons for each
    number are in NOTES.md ("Fitness").
    """

    RANGES: typing.ClassVar[dict] = {
        "num_levels": (2, 20, "shake levels"),
        "settle_s": (0.1, 10.0, "seconds of landing"),
        "drive_s": (0.1, 10.0, "seconds of each level's drive"),
        "hold_s": (0.1, 30.0, "seconds still after each drive"),
        "final_hold_s": (0.0, 600.0, "the search's last hold (0: hold_s)"),
        "box_amplitude_max_m": (0.0, 0.2, "the table's peak travel"),
        "box_frequency_hz": (0.1, 20.0, "a shake the table servo can follow"),
        "box_ramp_s": (0.0, 5.0, "seconds"),
        "ball_force_max_n": (0.0, 200.0, "up to ~4 robot weights"),
        "ball_push_s": (0.01, 10.0, "seconds"),
        "head_min_m": (0.05, 0.6, "NAO stands 0.57 m tall"),
        "tilt_max_deg": (1.0, 89.0, "degrees from upright"),
        "seat_margin_m": (0.0, 0.1, "inside the box's top face"),
        "ball_axis_max_m": (0.005, 0.2, "from the ball's axis"),
        "hip_floor_min_m": (0.0, 0.3, "above the floor"),
        "weight_share_min": (0.0, 1.0, "a share"),
        "rest_speed_max_m_s": (1e-4, 1.0, "m/s"),
        "rest_angular_speed_max_rad_s": (1e-3, 10.0, "rad/s"),
        "rest_joint_speed_max_rad_s": (1e-3, 10.0, "rad/s"),
        "sitting_delta_deg": (1.0, 88.0, "hip flexion; the hips reach 88 deg"),
        "clearance_m": (0.0, 0.02, "gap under the seat at placement"),
        "max_shift_m": (0.0, 0.1, "move out of the floor or object at placement"),
        "max_penetration_m": (0.0, 0.05, "left after placement"),
        "self_penetration_max_m": (0.0, 0.05, "limb inside limb at placement"),
        "seat_offset_x_m": (-0.1, 0.1, "hips from the object's centre"),
        "head_yaw_rad": (-2.0857, 2.0857, "HeadYaw's joint limits"),
        "head_pitch_rad": (-0.6720, 0.5149, "HeadPitch's joint limits")}

    num_levels: int = 6
    settle_s: float = 1.0  # land: servos hold the pose until it rests on the seat
    drive_s: float = 1.0  # each level's drive window (box: whole cycles of the shake)
    hold_s: float = 2.0  # still after each drive: a pose on its way to falling shows it here
    # The search's hold after the strongest level (0: hold_s). Longer lets the search see a
    # slow creep off the seat that only the check's minute would (MuJoCo C engine only: the
    # MJX ladder holds every level alike).
    final_hold_s: float = 0.0
    # Box: lateral (robot y) sinusoid of the shake table, both sides, smooth in and out.
    box_amplitude_max_m: float = 0.04  # calibrated: NOTES.md, "Calibration"
    box_frequency_hz: float = 2.0
    box_ramp_s: float = 0.25  # smoothstep envelope at both ends: no velocity step
    # Ball: a half-sine push along the robot's forward axis, toward the hips (-x).
    ball_force_max_n: float = 25.0  # calibrated: NOTES.md, "Calibration"
    ball_push_s: float = 0.5
    # Seated-survival thresholds (every step of every drive and hold).
    head_min_m: float = 0.25  # gamma: head top above the floor
    tilt_max_deg: float = 45.0  # torso z-axis from the vertical
    seat_margin_m: float = 0.01  # box: hips (mid hip joints) inside the top face by this
    ball_axis_max_m: float = 0.04  # ball: hips within this of the ball's vertical axis
    hip_floor_min_m: float = 0.05  # hips above the floor
    # At the end of every hold.
    weight_share_min: float = 0.5  # the object carries this share of the robot's weight
    rest_speed_max_m_s: float = 0.01  # torso linear speed
    rest_angular_speed_max_rad_s: float = 0.1  # torso angular speed
    rest_joint_speed_max_rad_s: float = 0.2  # fastest hinge
    sitting_delta_deg: float = 45.0  # delta: both hip pitches flexed past -delta
    # Placement: the seat (pelvis, thighs) rests on the object's surface under it.
    clearance_m: float = 0.001  # gap left under the seat
    max_shift_m: float = 0.015  # limbs inside the floor/object move the robot out up to this
    max_penetration_m: float = 0.005  # residual penetration after the lift: unplaceable
    self_penetration_max_m: float = 0.005  # limb inside limb (listed pairs): unplaceable
    seat_offset_x_m: float = 0.0  # hips ahead (+) / behind (-) the object's centre
    head_yaw_rad: float = 0.0
    head_pitch_rad: float = 0.0

    def __post_init__(self):
        _check_numbers(self)
        if self.ball_push_s > self.drive_s:
            raise ConfigError("fitness.ball_push_s must fit in fitness.drive_s")
        if 2 * self.box_ramp_s > self.drive_s:
            raise ConfigError("fitness.box_ramp_s: the in and out ramps must fit in drive_s")
        cycles = self.box_frequency_hz * self.drive_s
        if abs(cycles - round(cycles)) > 1e-6:
            raise ConfigError("fitness.box_frequency_hz x drive_s must be a whole number of "
                              f"cycles (the table ends at rest), got {cycles:g}")


@dataclasses.dataclass(frozen=True)
class VariationConfig:
    """Realistic variation: every (pose, level) runs in ``num_worlds`` worlds, world 0 nominal
    and the others drawn from the evaluation key (NOTES.md, "Variation")."""

    RANGES: typing.ClassVar[dict] = {
        "num_worlds": (1, 1024, "worlds a pose"),
        "required_fraction": (0.01, 1.0, "a share of the worlds"),
        "hips_offset_max_m": (0.0, 0.05, "placement error"),
        "friction_min": (0.1, 3.0, "friction scale"), "friction_max": (0.1, 3.0, "friction scale"),
        "link_mass_min": (0.5, 2.0, "mass scale"), "link_mass_max": (0.5, 2.0, "mass scale"),
        "servo_kp_min": (0.1, 2.0, "stiffness scale"),
        "servo_kp_max": (0.1, 2.0, "stiffness scale"),
        "object_mass_min": (0.1, 10.0, "mass scale"),
        "object_mass_max": (0.1, 10.0, "mass scale"),
        "joint_offset_max_deg": (0.0, 5.0, "joint offset")}

    num_worlds: int = 4  # K per pose (world 0 is the nominal world)
    required_fraction: float = 1.0  # a level counts when this share of the K worlds passes it
    hips_offset_max_m: float = 0.01  # placement: hips +- this in x and y
    friction_min: float = 0.7  # floor and seat friction scales (drawn apart)
    friction_max: float = 1.3
    link_mass_min: float = 0.9  # each robot link's mass (and inertia) scale
    link_mass_max: float = 1.1
    servo_kp_min: float = 0.7  # each servo's stiffness scale (weaker or worn servos)
    servo_kp_max: float = 1.0
    object_mass_min: float = 0.5  # box or ball mass scale (log-uniform)
    object_mass_max: float = 2.0
    joint_offset_max_deg: float = 0.5  # each joint +- this off its commanded angle [deg]
    # The search's worlds only (``fitness.search_variation``); a check draws its own, always
    # independent and in the ranges above. ``common_worlds``: the poses of one evaluation
    # share their K worlds (common random numbers), so a generation is ranked on one set of
    # worlds, not each pose on its own draw. ``grip_world``: world 1 of the K has the
    # robot-object friction at ``friction_max`` (where the ball frontier's F = 1 poses fail
    # most: NOTES.md, "The ball's frontier"). ``place_range``: a pose must also place at the
    # corners and edge midpoints of the hips-offset square (``variation.range_offsets``), or
    # it scores as unplaceable: the checks' worlds reach the range's edges, where many of the
    # search's F = 1 poses at the ball's frontier could not be set down.
    common_worlds: bool = False
    grip_world: bool = False
    place_range: bool = False

    def __post_init__(self):
        _check_numbers(self)
        if self.grip_world and self.num_worlds < 2:
            raise ConfigError("variation.grip_world needs num_worlds >= 2 (world 0 is nominal)")
        for lo, hi in (("friction_min", "friction_max"), ("link_mass_min", "link_mass_max"),
                       ("servo_kp_min", "servo_kp_max"),
                       ("object_mass_min", "object_mass_max")):
            if getattr(self, hi) < getattr(self, lo):
                raise ConfigError(f"variation.{hi} must be >= variation.{lo}")


@dataclasses.dataclass(frozen=True)
class VerifyConfig:
    """The CLI's re-check of the best pose in plain MuJoCo (float64) on held-out worlds."""

    RANGES: typing.ClassVar[dict] = {
        "num_worlds": (1, 1024, "held-out worlds a check"),
        "final_hold_s": (0.1, 600.0, "seconds still after the strongest level"),
        "screen_worlds": (0, 1024, "fresh worlds a pose that holds every level is screened "
                                   "on (0: none)")}

    num_worlds: int = 16  # held-out variation worlds, besides the nominal one
    # Still after the strongest level, and after the verified level (verification.still_levels):
    # a minute, since a pose can pass a 5 s hold and creep off a ball at ~2 mm/s (NOTES.md).
    final_hold_s: float = 60.0
    # A best pose at the target stops the search only once it verifies; one that fails is
    # kept at what held in every world of its check, and the search goes on (fresh held-out
    # worlds for each pose checked: verification.verification_key).
    confirm_target: bool = True
    # A pose that holds every level in its check is screened on this many fresh worlds more
    # (besides the nominal one), each on its own, and must hold every level in 90 % of them
    # (``shares.screened``, ``shares.SHARE_FLOOR``): a 17-world check alone passes a pose
    # failing one world in ten 17 % of the time. 48, as the atlas's world share.
    screen_worlds: int = 48

    def __post_init__(self):
        _check_numbers(self)


@dataclasses.dataclass(frozen=True)
class DiscoveryConfig:
    """The predefined lowering motion that discovers the object's height (paper §IV)."""

    RANGES: typing.ClassVar[dict] = {
        "duration_s": (0.5, 30.0, "seconds of the lowering motion"),
        "hold_s": (0.05, 10.0, "seconds after it"),
        "knee_max_deg": (10.0, 121.0, "the knee reaches 121 deg"),
        "ankle_share": (0.0, 1.0, "a share of the knee flexion"),
        "com_end_x_m": (-0.05, 0.05, "over the soles"),
        "path_points": (2, 1000, "samples of the path"),
        "heel_gap_m": (0.0, 0.2, "heels from the object"),
        "head_min_m": (0.05, 0.6, "NAO stands 0.57 m tall")}

    duration_s: float = 4.0  # standing -> deepest crouch, cosine-eased (quasi-static for NAO)
    hold_s: float = 0.6  # physics after the motion stops: the robot must stay up
    knee_max_deg: float = 120.0  # deepest knee flexion of the path (limit 121.04 deg)
    ankle_share: float = 0.2  # ankle dorsiflexion = share x knee flexion (feet stay flat)
    com_end_x_m: float = -0.012  # CoM target at the deepest crouch, ahead (+) of the ankles
    path_points: int = 41  # samples of the precomputed path (linear between them)
    heel_gap_m: float = 0.02  # start: heels this far in front of the object's near surface
    head_min_m: float = 0.25  # fallen if the head top comes lower than this

    def __post_init__(self):
        _check_numbers(self)


STRATEGIES = ("paper", "graded", "random", "cmaes")
# What the graded strategies (graded, random, cmaes) rank poses by (``ga.score_fn``): the
# fitness's ``progress`` (levels passed and time survived in the next); ``margin``: the same
# with half the weight of the time moved to the margins of the levels passed; ``robust``: a
# level counts only when passed with a margin of ``robust_margin`` (ga.score_fn).
OBJECTIVES = ("progress", "margin", "robust")


@dataclasses.dataclass(frozen=True)
class GAConfig:
    """The search: Algorithm 1 of the paper by default (the ``paper`` preset, |I| = 12), or
    another strategy on the same budget (NOTES.md, "Search")."""

    RANGES: typing.ClassVar[dict] = {
        "population_size": (1, 65536, "poses a generation keeps"),
        "sample_factor": (1, 64, "children per kept pose"),
        "elite_fraction": (0.0, 1.0, "a share"), "cross_rate": (0.0, 1.0, "a probability"),
        "mut_rate": (0.0, 1.0, "a probability"),
        "mutation_max_deg": (0.01, 90.0, "degrees a mutation moves a joint"),
        "generations": (1, 100000, "the history holds a row each"),
        "target_fitness": (0.0, 2.0, "F is in 0..1 (above 1: never reached)"),
        "time_budget_min": (0.0, 10080.0, "minutes, up to a week"),
        "init_oversample": (1, 64, "placement checks per evaluated pose"),
        "cmaes_std_init": (0.001, 1.0, "of each gene's range"),
        "cmaes_restart_after": (0, 100000, "generations"),
        "cmaes_start_std": (0.001, 1.0, "of each gene's range"),
        "cmaes_mix": (0.0, 0.9, "a share of each batch"),
        "race_top": (0, 65536, "poses a generation scored again"),
        "race_repeats": (1, 64, "more sets of K worlds for each"),
        "robust_margin": (0.01, 1.0, "of scoring.level_margin's 0..1")}

    # paper: Algorithm 1 on F; graded: its operators ranking by the fitness's progress;
    # random: fresh placeable random poses each generation; cmaes: CMA-ES (evosax) on progress.
    strategy: str = "paper"
    population_size: int = 12  # |G|, kept constant
    sample_factor: int = 4  # children per generation = sample_factor x |G| (paper: 4)
    elite_fraction: float = 0.2  # E
    cross_rate: float = 0.9
    mut_rate: float = 0.6
    mutation_max_deg: float = 5.0  # |beta| <= 5 deg
    generations: int = 50  # generation limit
    target_fitness: float = 1.0  # stop when the best reaches it (in the CLI: verified)
    # Wall minutes for the search loop (0: none): no generation starts that would end past it.
    time_budget_min: float = 0.0
    # G1 from init_oversample x |G| random sitting poses, placeable ones first (1 = the paper's
    # plain random set; most uniform poses cannot rest on the object: NOTES.md, "GA").
    init_oversample: int = 8
    cmaes_std_init: float = 0.2  # CMA-ES step size in units of each gene's range
    # CMA-ES restarts from fresh random poses after this many generations without a new best
    # (0: never); the best found so far and the history carry on.
    cmaes_restart_after: int = 0
    # CMA-ES step size around a start pose (continuation from a neighbouring height's pose).
    cmaes_start_std: float = 0.05
    # cmaes: this share of each generation's poses (``num_mixed``) are fresh random placeable
    # ones (as the random strategy draws them), the rest CMA-ES's (0: all CMA-ES's). With
    # ``cmaes_mix_jump`` a fresh pose that beats every pose so far restarts the distribution
    # there (``cmaes_start_std``): random sampling's luck with CMA-ES's climbing.
    cmaes_mix: float = 0.0
    cmaes_mix_jump: bool = False
    # Racing over worlds (cmaes): the race_top best of each batch are scored again on
    # race_repeats more sets of K fresh worlds and keep the worst (0: off).
    race_top: int = 0
    race_repeats: int = 1
    objective: str = "progress"  # what graded, random and cmaes rank by (OBJECTIVES)
    robust_margin: float = 0.2  # objective "robust": the margin a level must be passed with
    # random and cmaes: draw and search left-right symmetric poses only (11 genes: the left
    # side and HipYawPitch; the right side mirrors it).
    symmetric: bool = False

    def __post_init__(self):
        _check_numbers(self)
        _check_choice(self, "strategy", STRATEGIES)
        _check_choice(self, "objective", OBJECTIVES)
        if self.num_elites >= self.population_size:
            raise ConfigError("ga.elite_fraction leaves no room for resampled children")

    @property
    def num_elites(self) -> int:
        return int(round(self.elite_fraction * self.population_size))

    @property
    def num_children(self) -> int:
        return self.sample_factor * self.population_size

    @property
    def num_mixed(self) -> int:
        """Fresh random poses in each CMA-ES generation (``cmaes_mix`` of the batch; CMA-ES
        keeps at least 2, or the whole batch when it has fewer than 3)."""
        m = self.num_children
        return min(int(round(self.cmaes_mix * m)), max(0, m - 2))
