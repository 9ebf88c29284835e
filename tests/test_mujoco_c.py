"""The MuJoCo C engine: what the seated-survival test accepts and rejects, early exit, keyed
variation worlds (the check of a result: test_verification.py)."""


import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from nao_mjx import genome as genome_lib
from nao_mjx import mujoco_c, protocol
from nao_mjx import variation as variation_lib
from nao_mjx.config import Config
from nao_mjx.fitness import make_fitness_fn

from conftest import genes

DEMO = genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG)
SIT = genome_lib.posture_genome("Sit")
# The genome that scored F = 1 on ball 15 cm in the old default run (CPU preset, seed 0), in
# Table I order, radians (the seated-survival issue).
OLD_BALL_F1 = np.array([
    -0.909587, 0.749124, -0.456338, 0.027295, 0.597695, 0.539676, -1.263465, -0.691354,
    -0.844268, -0.381242, -0.264734, -1.399480, 0.552435, 0.000817, -0.154897, -0.087387,
    -0.264734, -1.431141, 1.228462, -0.831741, -0.100526, 0.476714], np.float32)
# The demo pose with the right arm down and the elbow bent in: the hand 3.4 cm inside the
# pelvis capsule (found by a grid search over the right arm's genes).
HAND_IN_PELVIS = genes(DEMO, RShoulderPitch=60, RShoulderRoll=-5, RElbowYaw=-45,
                       RElbowRoll=88)


@pytest.fixture(scope="module")
def box_c(box_scene):
    return make_fitness_fn(box_scene, Config(), engine="c")


@pytest.fixture(scope="module")
def ball_c(ball_scene):
    return make_fitness_fn(ball_scene, Config(), engine="c")


def _score(fitness_fn, genomes, key=0):
    f, m = fitness_fn(jnp.asarray(np.stack(genomes)), jax.random.PRNGKey(key))
    return np.asarray(f), jax.tree.map(np.asarray, m)


def _detail(scene, genomes, num_worlds=1, early_exit=True, key=0, **kw):
    """The C engine directly, with the raw per-world arrays."""
    cfg = Config()
    engine = mujoco_c.CEngine(scene, cfg.fitness)
    layout = scene.ids.variation
    keys = jax.random.split(jax.random.PRNGKey(key), len(genomes))
    variation = jax.vmap(lambda k: variation_lib.draw_variation(
        k, num_worlds, len(layout.robot_bodies), len(layout.servos), cfg.variation))(keys)
    params = protocol.params_from_config(scene.object, cfg.fitness, scene.height_m)
    try:
        return engine.evaluate(np.stack(genomes), variation, params, early_exit=early_exit,
                               world_detail=True, **kw)
    finally:
        engine.close()


def test_old_ball_f1_genome_fails_below_level_5(ball_c):
    f, m = _score(ball_c, [OLD_BALL_F1])
    assert f[0] < 1.0 and m["levels_passed"][0] < 6
    # What fails it: at the end of level 0's hold the ball carries under half of the weight
    # (the heels carry the rest).
    assert m["fail_code"][0] == protocol.FAIL_WEIGHT_OFF_SEAT


def test_hand_inside_the_pelvis_is_unplaceable(box_c):
    f, m = _score(box_c, [HAND_IN_PELVIS, DEMO])
    assert m["self_penetration_m"][0] > 0.02 and m["fail_code"][0] == \
        protocol.FAIL_SELF_PENETRATION and f[0] == 0.0
    assert m["self_penetration_m"][1] == 0.0  # the demo's hands are clear
    placeable = np.asarray(box_c.placeable(jnp.asarray(np.stack([HAND_IN_PELVIS, DEMO])),
                                           jax.random.PRNGKey(0)))
    assert placeable.tolist() == [False, True]


def test_demo_pose_sits_on_the_box_weight_on_the_seat(box_scene):
    f, m = _detail(box_scene, [DEMO])
    assert m["survived"][0, 0] and m["weight_share"][0, 0] > 0.95
    assert m["max_tilt_deg"][0, 0] < 20 and m["rest_speed_m_s"][0, 0] < 0.005


def test_a_worlds_joint_offsets_are_the_pose_it_places_and_holds(box_scene):
    """A world's joint offsets move the pose it sets down and the servos' targets alike: the
    demo seat in a world with offsets rolls out exactly as the offset pose does in the
    nominal world, and unlike the demo seat itself."""
    cfg = Config()
    layout = box_scene.ids.variation
    nominal = variation_lib.nominal_variation(len(layout.robot_bodies), len(layout.servos))
    offset = np.deg2rad(2.0) * np.random.default_rng(1).uniform(-1, 1, genome_lib.NUM_GENES)
    offset[genome_lib.R_HIP_YAW_PITCH] = offset[genome_lib.L_HIP_YAW_PITCH]
    offset = offset.astype(np.float32)
    moved = nominal._replace(joint_offset_rad=offset)
    params = protocol.params_from_config("box", cfg.fitness, box_scene.height_m)
    engine = mujoco_c.CEngine(box_scene, cfg.fitness)

    def run(genome, world):
        one = variation_lib.Variation(*(np.asarray(v)[None, None] for v in world))
        return engine.evaluate(genome[None], one, params, early_exit=False,
                               world_detail=True, record_level_qpos=True)[1]

    try:
        in_world = run(DEMO, moved)
        as_pose = run(variation_lib.world_pose(DEMO.astype(np.float64),  # as the engine adds
                                               offset.astype(np.float64)), nominal)
        plain = run(DEMO, nominal)
    finally:
        engine.close()
    for k in ("world_code", "world_step", "level_qpos", "shift_m", "world_weight_share"):
        np.testing.assert_array_equal(in_world[k], as_pose[k], err_msg=k)
    assert in_world["survived"][0, 0]  # 2 deg off, the demo still sits on the box
    assert np.abs(in_world["level_qpos"] - plain["level_qpos"]).max() > 1e-3


def test_sit_posture_rests_on_the_front_edge_with_its_toes_on_the_floor(box_scene):
    """NAOqi's Sit (a floor posture) on the 12 cm deep box: placeable and sitting, it stays
    upright through level 0 but tips onto the box's front edge and its toes, whose floor
    contact then carries half of the weight, so the weight test fails it (NOTES.md, "Fitness";
    the issue expected it to pass with the weight mostly on the box)."""
    _, m = _detail(box_scene, [SIT], early_exit=False)
    assert m["placed"][0] and m["is_sitting"][0]
    assert m["fail_code"][0] == protocol.FAIL_WEIGHT_OFF_SEAT
    share = m["world_weight_share"][0, 0, 0]
    assert 0.40 < share < 0.50
    assert m["world_code"][0, 0, 0] == protocol.FAIL_WEIGHT_OFF_SEAT  # not a fall or a tilt
    assert m["world_min_head_height_m"][0, 0, 0] > 0.4


@pytest.mark.parametrize("name", ["box", "ball"])
def test_early_exit_scores_like_the_full_rollout(name, request):
    scene = request.getfixturevalue(f"{name}_scene")
    rng = np.random.default_rng(0)
    from nao_mjx import operators

    random = np.asarray(operators.random_sitting_poses(jax.random.PRNGKey(5), 24,
                                                       np.deg2rad(45)))
    mutants = [np.asarray(operators.repair(jnp.asarray(
        DEMO + rng.normal(0, 0.05, 22).astype(np.float32)))) for _ in range(6)]
    # The shipped atlas's 15 cm pose of this object: one that holds in worlds whose joints
    # sit off their angles (the default's), where the hand-made poses may hold nothing.
    from nao_mjx import atlas

    shipped = atlas.start_pose(atlas.nearest(atlas.load_atlas(), name, 15.0))
    genomes = list(random) + mutants + [DEMO, SIT, OLD_BALL_F1, shipped]
    fast = _detail(scene, genomes, num_worlds=2, early_exit=True)
    full = _detail(scene, genomes, num_worlds=2, early_exit=False)
    np.testing.assert_array_equal(fast[0], full[0])
    for k in ("levels_passed", "survived", "fail_code", "fail_time_s", "weight_share",
              "min_head_height_m"):
        np.testing.assert_array_equal(fast[1][k], full[1][k], err_msg=k)
    assert fast[0].max() > 0  # some poses do score: the comparison is not all zeros


def test_same_key_same_worlds_other_key_other_worlds(box_c):
    genomes = [DEMO, genes(DEMO, LHipPitch=-70, RHipPitch=-70)]
    a, ma = _score(box_c, genomes, key=1)
    b, mb = _score(box_c, genomes, key=1)
    _, mc = _score(box_c, genomes, key=2)
    np.testing.assert_array_equal(a, b)
    for k in ma:
        np.testing.assert_array_equal(ma[k], mb[k], err_msg=k)
    assert not np.array_equal(ma["min_head_height_m"], mc["min_head_height_m"],
                              equal_nan=True)


def test_invalid_genomes_score_zero_flagged(box_c):
    out_of_limit = DEMO.copy()
    out_of_limit[genome_lib.GENE_INDEX["RWristYaw"]] += 20 * np.pi
    uncoupled = DEMO.copy()
    uncoupled[genome_lib.R_HIP_YAW_PITCH] = 0.2
    poisoned = DEMO.copy()
    poisoned[5] = np.nan
    f, m = _score(box_c, [out_of_limit, uncoupled, poisoned, DEMO])
    assert f[:3].tolist() == [0, 0, 0] and m["invalid"].tolist() == [True, True, True, False]
    assert (m["fail_code"][:3] == protocol.FAIL_INVALID_GENOME).all() and f[3] > 0


def test_a_diverging_world_shows_as_a_time_jump(box_scene):
    """MuJoCo resets a diverging simulation to the model's initial state (time 0) and the
    rollout then repeats that state: the time jump is what the engine checks to score such a
    world ``unstable`` instead of scoring the reset robot."""
    engine = mujoco_c.CEngine(box_scene, Config().fitness, nthread=1)
    placement = engine.place(DEMO, np.zeros(2), protocol.params_from_config(
        "box", Config().fitness, 0.15))
    state = placement.state.copy()
    state[0] = 2.0  # time
    state[1 + engine.model.nq] = 1e20  # a base velocity MuJoCo calls divergent
    control = np.tile(placement.ctrl, (1, 5, 1))
    mujoco.set_mju_user_warning(lambda msg: None)
    try:
        states, _ = engine._rollout.rollout([engine.model], engine.datas, state[None], control)
    finally:
        mujoco.set_mju_user_warning(None)
        engine.close()
    expected = 2.0 + engine.model.opt.timestep * np.arange(1, 6)
    assert np.any(np.abs(states[0, :, 0] - expected) > 0.5 * engine.model.opt.timestep)


def test_the_fitness_is_safe_to_call_from_several_threads(box_c):
    """Two Python threads calling the C fitness at once (same genomes, same key) get exactly
    the sequential result each: the engine's shared state is used by one call at a time."""
    import threading

    genomes = jnp.asarray(np.stack([DEMO, SIT, DEMO, HAND_IN_PELVIS]))
    key = jax.random.PRNGKey(3)
    expected = np.asarray(box_c(genomes, key)[0])
    results, errors = [None] * 4, []

    def call(i):
        try:
            results[i] = np.asarray(box_c(genomes, key)[0])
        except Exception as err:  # noqa: BLE001 - reported below
            errors.append(err)

    threads = [threading.Thread(target=call, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    for r in results:
        np.testing.assert_array_equal(r, expected)


@pytest.mark.parametrize("dtype", [np.complex64, np.int32, bool])
def test_genomes_must_be_real_floating_point(box_c, dtype):
    with pytest.raises(ValueError, match="real floating-point"):
        box_c(np.zeros((2, 22), dtype), jax.random.PRNGKey(0))


def test_a_longer_search_hold_sees_the_creep_the_check_sees():
    """``fitness.final_hold_s`` (0: ``hold_s``) lengthens the search's last hold: the 17.5 cm
    ball pose that creeps off at rest (tests/data/creeping_ball175.json) passes every level
    with the 2 s hold and fails the last one, off the seat, with 20 s."""
    import dataclasses
    import json
    from pathlib import Path

    from nao_mjx import results
    from nao_mjx import scene as scene_lib
    from nao_mjx import verification

    r = json.loads((Path(__file__).parent / "data" / "creeping_ball175.json").read_text())
    genome = results.genome_of_pose_table(r["best_pose"])[None].astype(np.float64)
    scene = scene_lib.build_scene("ball", r["true_height_cm"])
    one = dataclasses.replace(Config(), verify=dataclasses.replace(Config().verify,
                                                                   num_worlds=1))
    drawn = verification.verification_worlds(scene, one, verification.verification_key(0))
    world = type(drawn)(*(v[:1] for v in drawn))  # the nominal world alone
    for hold, want, why in [(0.0, 1.0, "none"), (20.0, 0.8, "off the seat")]:
        cfg = dataclasses.replace(Config().fitness, final_hold_s=hold)
        engine = mujoco_c.CEngine(scene, cfg, nthread=1)
        try:
            assert engine.schedule.n_final_hold == round((hold or cfg.hold_s) / 0.004)
            params = protocol.params_from_config("ball", cfg, r["discovered_height_cm"] / 100)
            f, m = engine.evaluate(genome, world, params)
        finally:
            engine.close()
        assert float(f[0]) == pytest.approx(want)
        assert protocol.FAIL_NAMES[int(m["fail_code"][0])] == why
