"""The chromosome layout is the paper's Table I; genome <-> joint vector helpers round-trip."""

import jax.numpy as jnp
import numpy as np

from nao_mjx import genome, nao

TABLE_I = {
    "RArm": ["RShoulderRoll", "RShoulderPitch", "RElbowYaw", "RWristYaw", "RElbowRoll"],
    "LArm": ["LShoulderRoll", "LShoulderPitch", "LElbowYaw", "LWristYaw", "LElbowRoll"],
    "RLeg": ["RHipYawPitch", "RHipPitch", "RKneePitch", "RAnklePitch", "RAnkleRoll", "RHipRoll"],
    "LLeg": ["LHipYawPitch", "LHipPitch", "LKneePitch", "LAnklePitch", "LAnkleRoll", "LHipRoll"],
}


def test_layout_is_table_one_in_block_order():
    assert genome.NUM_GENES == 22
    assert genome.BLOCK_NAMES == ("RArm", "LArm", "RLeg", "LLeg")
    expected = [j for b in genome.BLOCK_NAMES for j in TABLE_I[b]]
    assert list(genome.GENE_NAMES) == expected
    assert [hi - lo for lo, hi in genome.BLOCK_SLICES] == [5, 5, 6, 6]
    for gene in genome.GENES:
        assert gene.joint in TABLE_I[gene.block]
        ref = nao.load_facts()["joints"][gene.joint]
        assert (gene.lower, gene.upper) == (ref["min_rad"], ref["max_rad"])
        assert genome.BLOCK_NAMES[genome.BLOCK_OF_GENE[gene.index]] == gene.block
    np.testing.assert_array_less(genome.LOWER, genome.UPPER)


def test_genome_joint_round_trip_numpy_and_jax():
    rng = np.random.default_rng(0)
    g = rng.uniform(genome.LOWER, genome.UPPER, size=(7, 22)).astype(np.float32)
    fixed = np.array([0.1, -0.2], np.float32)
    for xp in (np, jnp):
        joints = genome.genome_to_joints(xp.asarray(g), fixed, xp=xp)
        assert joints.shape == (7, 24)
        np.testing.assert_array_equal(np.asarray(genome.joints_to_genome(joints, xp=xp)), g)
        named = dict(zip(nao.JOINT_NAMES, np.asarray(joints)[3]))
        assert named["HeadYaw"] == np.float32(0.1) and named["HeadPitch"] == np.float32(-0.2)
        assert named["RWristYaw"] == g[3, genome.GENE_INDEX["RWristYaw"]]


def test_table_two_child_reads_back_by_name():
    child = [-28, 58, 84, 3, 89, 44, -2, -82, -101, -38, -1, -100, 0, 4, 0, 0,
             -1, -100, 0, 4, 0, 0]
    named = genome.as_named(genome.genome_from_degrees(child))
    assert abs(np.rad2deg(named["RWristYaw"]) - 3) < 1e-5
    assert abs(np.rad2deg(named["LWristYaw"]) + 101) < 1e-4
    assert abs(np.rad2deg(named["RHipPitch"]) + 100) < 1e-4


def test_posture_genome_matches_reference():
    g = genome.posture_genome("Crouch")
    ref = nao.load_facts()["postures"]["Crouch"]
    for name, value in genome.as_named(g).items():
        assert abs(np.rad2deg(value) - ref[name]) < 1e-4
