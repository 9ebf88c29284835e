"""The chromosome layout of the paper's Table I, as data, and genome <-> joint-vector helpers.

A genome is ``f32[22]`` in radians: right arm (5), left arm (5), right leg (6), left leg (6),
each block in Table I's order. Helpers are written with ``numpy``-style indexing that works on
``numpy`` and ``jax.numpy`` arrays alike, for one genome or a batch (leading axes).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from nao_mjx import nao

# Table I (block order of §V-B: right arm, left arm, right leg, left leg; in-block order as in
# Table I, which lists HipRoll last).
BLOCKS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("RArm", ("RShoulderRoll", "RShoulderPitch", "RElbowYaw", "RWristYaw", "RElbowRoll")),
    ("LArm", ("LShoulderRoll", "LShoulderPitch", "LElbowYaw", "LWristYaw", "LElbowRoll")),
    ("RLeg", ("RHipYawPitch", "RHipPitch", "RKneePitch", "RAnklePitch", "RAnkleRoll",
              "RHipRoll")),
    ("LLeg", ("LHipYawPitch", "LHipPitch", "LKneePitch", "LAnklePitch", "LAnkleRoll",
              "LHipRoll")),
)


@dataclasses.dataclass(frozen=True)
class Gene:
    """One gene: the joint it drives, its block, and the joint's limits (rad)."""

    index: int
    joint: str
    block: str
    lower: float
    upper: float


GENES: tuple[Gene, ...] = tuple(
    Gene(i, joint, block, *nao.joint_limits_rad(joint))
    for i, (block, joint) in enumerate(
        (block, joint) for block, joints in BLOCKS for joint in joints)
)
NUM_GENES = len(GENES)  # 22
GENE_NAMES: tuple[str, ...] = tuple(g.joint for g in GENES)
BLOCK_NAMES: tuple[str, ...] = tuple(name for name, _ in BLOCKS)
NUM_BLOCKS = len(BLOCKS)
# block id of each gene, i32[22]; and (start, stop) slices per block.
BLOCK_OF_GENE = np.array([BLOCK_NAMES.index(g.block) for g in GENES], dtype=np.int32)
BLOCK_SLICES: tuple[tuple[int, int], ...] = tuple(
    (int(np.flatnonzero(BLOCK_OF_GENE == b)[0]), int(np.flatnonzero(BLOCK_OF_GENE == b)[-1]) + 1)
    for b in range(NUM_BLOCKS))
LOWER = np.array([g.lower for g in GENES], dtype=np.float32)  # rad, f32[22]
UPPER = np.array([g.upper for g in GENES], dtype=np.float32)  # rad, f32[22]

# Where each gene lands in the model's 24-hinge joint vector (nao.JOINT_NAMES order).
GENE_TO_JOINT = np.array([nao.JOINT_NAMES.index(n) for n in GENE_NAMES], dtype=np.int32)
# The two hinges the genome does not hold (HeadYaw, HeadPitch): fixed at the rest values.
FIXED_JOINTS: tuple[str, ...] = tuple(n for n in nao.JOINT_NAMES if n not in GENE_NAMES)
FIXED_TO_JOINT = np.array([nao.JOINT_NAMES.index(n) for n in FIXED_JOINTS], dtype=np.int32)
GENE_INDEX = {name: i for i, name in enumerate(GENE_NAMES)}
# A hand-made seated pose (Table I order, degrees) for pictures and tests: thighs level to the
# front, shins hanging, arms forward for balance.
SEATED_DEMO_DEG = (-10, 40, 60, 0, 40,  # right arm
                   10, 40, -60, 0, -40,  # left arm
                   0, -80, 75, 5, 0, 0,  # right leg
                   0, -80, 75, 5, 0, 0)  # left leg
L_HIP_YAW_PITCH = GENE_INDEX[nao.COUPLED_MASTER]
R_HIP_YAW_PITCH = GENE_INDEX[nao.COUPLED_JOINT]
HIP_PITCH = np.array([GENE_INDEX["LHipPitch"], GENE_INDEX["RHipPitch"]], dtype=np.int32)


def is_sitting(genome, sitting_delta_rad, xp=np):
    """``bool[...]``: a genome ``[..., 22]`` sits: both hip pitches flexed past delta (the
    protocol's and the search's test of a sitting pose, paper §V)."""
    return xp.all(genome[..., HIP_PITCH] < -sitting_delta_rad, axis=-1)


def _mirror_of(name: str) -> tuple[str, float]:
    """The joint a gene's mirror image (left <-> right through the sagittal plane) takes its
    angle from, and the sign: pitch axes (lateral) keep their angle, roll and yaw axes flip it
    (NAO's left and right limbs share their frames' axes, so LShoulderRoll = -RShoulderRoll in
    a symmetric pose: the demo pose's arms). HipYawPitch is one motor for both sides."""
    other = {"L": "R", "R": "L"}[name[0]] + name[1:]
    return other, (1.0 if "Pitch" in name else -1.0)


# The mirror image of genome g is g[MIRROR_INDEX] * MIRROR_SIGN (``mirror``).
MIRROR_INDEX = np.array([GENE_INDEX[_mirror_of(n)[0]] for n in GENE_NAMES], np.int32)
MIRROR_SIGN = np.array([_mirror_of(n)[1] for n in GENE_NAMES], np.float32)
# A left-right symmetric pose is set by its left arm, left leg and the shared HipYawPitch:
# 11 genes (the left side's; LHipYawPitch drives both hips). Their ranges are where the left
# joint and the mirrored right joint can both go (the V6 limits differ by up to 0.5 deg).
SYMMETRIC_SOURCE = np.array([i for i, n in enumerate(GENE_NAMES) if n[0] == "L"], np.int32)
SYMMETRIC_LOWER = np.maximum(LOWER, np.minimum(MIRROR_SIGN * LOWER[MIRROR_INDEX],
                                               MIRROR_SIGN * UPPER[MIRROR_INDEX]))
SYMMETRIC_UPPER = np.minimum(UPPER, np.maximum(MIRROR_SIGN * LOWER[MIRROR_INDEX],
                                               MIRROR_SIGN * UPPER[MIRROR_INDEX]))


def mirror(genome, xp=np):
    """The mirror image of genome(s) ``[..., 22]`` (left and right swapped; rolls and yaws
    negated). A symmetric pose is its own mirror image."""
    return xp.asarray(genome)[..., MIRROR_INDEX] * MIRROR_SIGN


def symmetric_genome(left, xp=np):
    """The symmetric genome(s) ``[..., 22]`` of the 11 ``SYMMETRIC_SOURCE`` genes ``[..., 11]``
    (left arm, left leg with LHipYawPitch): each right gene is its left twin's mirror."""
    left = xp.asarray(left)
    full = xp.zeros(left.shape[:-1] + (NUM_GENES,), left.dtype)
    full = (full.at[..., SYMMETRIC_SOURCE].set(left) if xp is not np
            else _np_set(full, SYMMETRIC_SOURCE, left))
    return xp.where(np.isin(np.arange(NUM_GENES), SYMMETRIC_SOURCE), full, mirror(full, xp))


def _np_set(array, index, value):
    array = np.array(array, copy=True)
    array[..., index] = value
    return array


def genome_to_joints(genome, fixed=None, xp=np):
    """Genome(s) -> the model's hinge vector.

    Args:
      genome: ``[..., 22]`` radians, Table I order.
      fixed: ``[2]`` radians for (HeadYaw, HeadPitch); zeros when None.
      xp: ``numpy`` or ``jax.numpy``.
    Returns:
      ``[..., 24]`` radians in ``nao.JOINT_NAMES`` (= qpos) order.
    """
    genome = xp.asarray(genome)
    fixed = xp.zeros(len(FIXED_JOINTS), genome.dtype) if fixed is None else xp.asarray(fixed)
    out = xp.zeros(genome.shape[:-1] + (nao.NUM_JOINTS,), genome.dtype)
    fixed = xp.broadcast_to(fixed, genome.shape[:-1] + fixed.shape[-1:]).astype(genome.dtype)
    if xp is np:
        out[..., GENE_TO_JOINT] = genome
        out[..., FIXED_TO_JOINT] = fixed
        return out
    return out.at[..., GENE_TO_JOINT].set(genome).at[..., FIXED_TO_JOINT].set(fixed)


def joints_to_genome(joints, xp=np):
    """The model's hinge vector ``[..., 24]`` -> genome(s) ``[..., 22]`` (Table I order)."""
    return xp.asarray(joints)[..., GENE_TO_JOINT]


def posture_genome(posture: str) -> np.ndarray:
    """A NAOqi posture (e.g. ``"Crouch"``) as a genome ``f32[22]`` in radians."""
    angles = nao.posture_rad(posture)
    return np.array([angles[n] for n in GENE_NAMES], dtype=np.float32)


def genome_from_degrees(values_deg) -> np.ndarray:
    """Genome from degrees in Table I order, e.g. a row of the paper's Table II."""
    values = np.asarray(values_deg, dtype=np.float32)
    if values.shape[-1] != NUM_GENES:
        raise ValueError(f"a genome has {NUM_GENES} genes, got {values.shape[-1]}")
    return np.deg2rad(values).astype(np.float32)


def as_named(genome) -> dict[str, float]:
    """One genome -> {NAOqi joint name: radians}."""
    genome = np.asarray(genome, dtype=float)
    return {name: float(genome[i]) for i, name in enumerate(GENE_NAMES)}
