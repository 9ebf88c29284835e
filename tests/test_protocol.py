"""The protocol's math, engine-free: schedule, drive signals, placement geometry, checks,
variation and scoring, against values worked out by hand. numpy and jax.numpy alike."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nao_mjx import genome as genome_lib
from nao_mjx import geometry as G
from nao_mjx import protocol as P
from nao_mjx import scoring as S
from nao_mjx import variation as V
from nao_mjx.config import FitnessConfig, VariationConfig

CFG = FitnessConfig()
PARAMS = P.params_from_config("box", CFG, 0.15)


def test_schedule_counts_and_level_windows():
    s = P.make_schedule(0.004, CFG)
    assert (s.n_settle, s.n_drive, s.n_hold, s.n_final_hold) == (250, 250, 500, 500)
    assert s.level_start(0) == 250 and s.level_start(5) == 250 + 5 * 750
    assert s.total_steps == 250 + 6 * 750 == 4750
    long = P.make_schedule(0.004, CFG, final_hold_s=5.0)
    assert long.level_end(5) - long.level_start(5) == 250 + 1250
    assert long.level_end(4) == s.level_end(4)  # only the last hold grows


def test_too_few_steps_is_an_error():
    with pytest.raises(ValueError, match="at least 10"):
        P.make_schedule(1.0, CFG)  # a 1 s step: a one-step ladder must not "survive"
    with pytest.raises(ValueError, match="finite"):
        P.make_schedule(float("nan"), CFG)


@pytest.mark.parametrize("xp", [np, jnp])
def test_box_drive_starts_and_ends_at_rest(xp):
    dt = 1e-4
    tau = np.arange(0.0, CFG.drive_s + 0.5, dt)
    amp = 0.05
    y = np.asarray(P.box_target(xp.asarray(tau), amp, PARAMS, 0.0, xp))
    assert abs(y[0]) < 1e-9 and np.all(np.abs(y[tau > CFG.drive_s]) < 1e-9)
    v = np.gradient(y, dt)
    assert abs(v[1]) < 1e-3 and abs(v[np.searchsorted(tau, CFG.drive_s) - 2]) < 1e-3
    assert 0.9 * amp < np.max(np.abs(y)) <= amp  # the envelope reaches the full amplitude
    # the feed-forward adds (kv/kp) dy/dt
    ff = np.asarray(P.box_target(xp.asarray(tau), amp, PARAMS, 0.01, xp))
    np.testing.assert_allclose(ff - y, 0.01 * v, atol=2e-5)


def test_ball_push_half_sine():
    p = P.params_from_config("ball", CFG, 0.15)
    assert float(P.ball_push(0.25, 10.0, p)) == pytest.approx(10.0)  # peak at the middle
    assert float(P.ball_push(-0.1, 10.0, p)) == 0.0 and float(P.ball_push(0.6, 10.0, p)) == 0.0
    assert list(P.level_amplitudes(10.0, 6)) == pytest.approx([0, 2, 4, 6, 8, 10])


@pytest.mark.parametrize("xp", [np, jnp])
def test_segment_distance_golden(xp):
    f = lambda *a: float(G.segment_distance(*(xp.asarray(x, xp.float32) for x in a), xp))  # noqa
    assert f([0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]) == pytest.approx(1.0)  # parallel
    assert f([0, 0, 0], [1, 0, 0], [0.5, -1, 1], [0.5, 1, 1]) == pytest.approx(1.0)  # crossing
    assert f([0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]) == pytest.approx(1.0)  # collinear
    assert f([0, 0, 0], [0, 0, 0], [3, 4, 0], [3, 4, 0]) == pytest.approx(5.0)  # two points
    assert f([0, 0, 0], [1, 0, 0], [0.5, 0.5, 0], [0.5, 0.5, 0]) == pytest.approx(0.5)


def _capsule(centre, axis, half, n=1):
    """(geom_xpos [n,3], geom_xmat [n,3,3]) of a capsule whose local z is ``axis``."""
    z = np.asarray(axis, float) / np.linalg.norm(axis)
    x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    rot = np.stack([x, np.cross(z, x), z], axis=1)
    return (np.tile(np.asarray(centre, float), (n, 1)), np.tile(rot, (n, 1, 1)),
            np.full(n, half))


def test_seat_rest_lift_box_top_and_edge():
    # A capsule r 3 cm lying across y at 1 m height, centred over the box: it must come down
    # to rest on the top: lowest point at top + clearance.
    xpos, xmat, half = _capsule([0.0, 0.0, 1.0], [0, 1, 0], 0.04)
    r = np.array([0.03])
    dz, ok = G.seat_rest_lift(xpos, xmat, r, half, "box", np.array([0.06, 0.15]), PARAMS)
    assert ok and 1.0 + dz - 0.03 == pytest.approx(0.15 + CFG.clearance_m, abs=1e-7)
    # Beyond the front edge by 2 cm (inside the capsule radius): it rests on the edge, lower.
    xpos2 = xpos + [0.08, 0.0, 0.0]
    dz2, ok2 = G.seat_rest_lift(xpos2, xmat, r, half, "box", np.array([0.06, 0.15]), PARAMS)
    rr = 0.03 + CFG.clearance_m
    assert ok2 and 1.0 + dz2 == pytest.approx(0.15 + np.sqrt(rr**2 - 0.02**2), abs=1e-7)
    # Beyond by 5 cm: nothing under it.
    _, ok3 = G.seat_rest_lift(xpos + [0.11, 0, 0], xmat, r, half, "box",
                              np.array([0.06, 0.15]), PARAMS)
    assert not ok3


def test_seat_rest_lift_ball_surface():
    p = P.params_from_config("ball", CFG, 0.15)
    big = 0.075
    xpos, xmat, half = _capsule([0.03, 0.0, 1.0], [0, 1, 0], 0.0)  # a point 3 cm off axis
    r = np.array([0.03])
    dz, ok = G.seat_rest_lift(xpos, xmat, r, half, "ball", None, p)
    rr = big + 0.03 + CFG.clearance_m
    assert ok and 1.0 + dz == pytest.approx(big + np.sqrt(rr**2 - 0.03**2), abs=1e-7)


def test_self_penetration_beyond_allowance():
    xpos = np.array([[0, 0, 0], [0.05, 0, 0]], float)
    xmat = np.tile(np.eye(3), (2, 1, 1))
    radius, half = np.array([0.03, 0.03]), np.zeros(2)  # two spheres 1 cm into each other
    pairs = np.array([[0, 1]])
    assert G.self_penetration(xpos, xmat, radius, half, pairs, np.zeros(1)) == \
        pytest.approx(0.01)
    assert G.self_penetration(xpos, xmat, radius, half, pairs, np.array([0.01])) == \
        pytest.approx(0.0)


def test_genome_invalid():
    lo, hi = -np.ones(22), np.ones(22)
    good = np.zeros(22)
    bad_limit, bad_hyp, bad_nan = good.copy(), good.copy(), good.copy()
    bad_limit[3], bad_hyp[10], bad_nan[0] = 1.5, 0.2, np.nan
    got = P.genome_invalid(np.stack([good, bad_limit, bad_hyp, bad_nan]), lo, hi, 16, 10)
    assert got.tolist() == [False, True, True, True]


def test_step_failure_codes_and_priority():
    p = PARAMS
    half = np.array([0.06, 0.15])
    ok = dict(head_z=0.45, hips=np.array([0.0, 0.0, 0.19]), centre=np.zeros(3),
              torso_zz=0.95, finite=True)
    assert int(P.step_failure(**ok, obj="box", object_half_xy=half, p=p)) == P.OK
    cases = [({"hips": np.array([0.055, 0, 0.19])}, P.FAIL_OFF_SEAT),  # 1 cm margin
             ({"torso_zz": np.cos(np.deg2rad(50))}, P.FAIL_TILTED),
             ({"head_z": 0.2}, P.FAIL_HEAD_LOW),
             ({"hips": np.array([0.0, 0, 0.03])}, P.FAIL_HIPS_LOW),
             ({"finite": False, "head_z": 0.1}, P.FAIL_UNSTABLE),
             ({"head_z": 0.2, "torso_zz": 0.1}, P.FAIL_HEAD_LOW)]  # head before tilt
    for change, code in cases:
        got = P.step_failure(**{**ok, **change}, obj="box", object_half_xy=half, p=p)
        assert int(got) == code, change
    ball = P.params_from_config("ball", CFG, 0.15)
    far = {**ok, "hips": np.array([0.03, 0.03, 0.19])}  # 4.2 cm from the axis
    assert int(P.step_failure(**far, obj="ball", object_half_xy=half, p=ball)) == P.FAIL_OFF_SEAT


def test_hold_failure():
    p = PARAMS
    assert int(P.hold_failure(0.9, 0.001, 0.01, 0.01, p)) == P.OK
    assert int(P.hold_failure(0.4, 0.001, 0.01, 0.01, p)) == P.FAIL_WEIGHT_OFF_SEAT
    assert int(P.hold_failure(0.9, 0.05, 0.01, 0.01, p)) == P.FAIL_NOT_AT_REST
    assert int(P.hold_failure(0.9, 0.001, 0.01, 1.0, p)) == P.FAIL_NOT_AT_REST
    assert P.weight_share(52.58, 5.36) == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("xp", [np, jnp])
def test_hold_check_weight_share_and_speeds(xp):
    """The end-of-hold check from a state: the share m g carries, the torso's speed, and the
    failure when the base or a hinge still moves."""
    mass, base, joints = 5.0, 2, np.array([0, 1, 8, 9])
    still = xp.zeros(10)
    code, share, speed = P.hold_check(0.6 * mass * P.GRAVITY_M_S2, mass, still, base, joints,
                                      PARAMS, xp)
    assert int(code) == P.OK and float(share) == pytest.approx(0.6) and float(speed) == 0.0
    code, share, _ = P.hold_check(0.4 * mass * P.GRAVITY_M_S2, mass, still, base, joints,
                                  PARAMS, xp)
    assert int(code) == P.FAIL_WEIGHT_OFF_SEAT
    sliding = np.zeros(10)
    sliding[base] = 3.0 * float(PARAMS.rest_speed_max_m_s)
    code, _, speed = P.hold_check(mass * P.GRAVITY_M_S2, mass, xp.asarray(sliding), base,
                                  joints, PARAMS, xp)
    assert int(code) == P.FAIL_NOT_AT_REST and float(speed) == pytest.approx(sliding[base])
    spinning = np.zeros(10)
    spinning[9] = 2.0 * float(PARAMS.rest_joint_speed_max_rad_s)  # a hinge, not the base
    code, _, speed = P.hold_check(mass * P.GRAVITY_M_S2, mass, xp.asarray(spinning), base,
                                  joints, PARAMS, xp)
    assert int(code) == P.FAIL_NOT_AT_REST and float(speed) == 0.0


def test_cannot_pass_counts_failed_worlds_per_pose_alike_in_numpy_and_jax():
    # 3 poses x 4 worlds; a pose needs 3 of its 4: it cannot pass once 2 have failed.
    failed = np.array([1, 0, 0, 0, 1, 1, 0, 0, 1, 1, 1, 1], bool)
    pose_of = np.repeat(np.arange(3), 4)
    expect = [False, True, True]
    assert list(P.cannot_pass(failed, pose_of, 3, 4, 3)) == expect
    assert list(np.asarray(P.cannot_pass(jnp.asarray(failed), jnp.asarray(pose_of), 3, 4, 3,
                                         jnp))) == expect
    assert not P.cannot_pass(failed, pose_of, 3, 4, 0).any()  # none required: never stopped


def test_may_roll_out_and_is_sitting():
    delta = float(PARAMS.sitting_delta_rad)
    g = np.zeros((3, genome_lib.NUM_GENES))
    g[:, genome_lib.HIP_PITCH] = -delta - 0.1  # both flexed past delta
    g[1, genome_lib.HIP_PITCH[1]] = -delta + 0.1  # one hip not flexed enough
    sitting = genome_lib.is_sitting(g, delta)
    assert list(sitting) == [True, False, True]
    assert list(np.asarray(genome_lib.is_sitting(jnp.asarray(g), delta, jnp))) == list(sitting)
    pen = np.array([0.0, 0.0, float(PARAMS.self_penetration_max_m) + 1e-3])
    runs = P.may_roll_out(np.zeros(3, bool), sitting, np.ones(3, bool), pen, PARAMS)
    assert list(runs) == [True, False, False]
    assert not P.may_roll_out(np.ones(3, bool), sitting, np.ones(3, bool), pen, PARAMS).any()
    assert not P.may_roll_out(np.zeros(3, bool), sitting, np.zeros(3, bool), pen, PARAMS).any()


def test_variation_world0_nominal_same_key_same_worlds_in_range():
    v = VariationConfig(num_worlds=8)
    a = V.draw_variation(jax.random.PRNGKey(3), 8, 25, 23, v)
    b = V.draw_variation(jax.random.PRNGKey(3), 8, 25, 23, v)
    c = V.draw_variation(jax.random.PRNGKey(4), 8, 25, 23, v)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert not np.array_equal(np.asarray(a.link_mass), np.asarray(c.link_mass))
    nominal = V.nominal_variation(25, 23)
    for x, n in zip(a, nominal):
        np.testing.assert_array_equal(np.asarray(x)[0], n)
    rest = jax.tree.map(lambda x: np.asarray(x)[1:], a)
    assert np.all(np.abs(rest.hips_offset_m) <= 0.01)
    assert np.all((rest.floor_friction >= 0.7) & (rest.floor_friction <= 1.3))
    assert np.all((rest.link_mass >= 0.9) & (rest.link_mass <= 1.1))
    assert np.all((rest.servo_kp >= 0.7) & (rest.servo_kp <= 1.0))
    assert np.all((rest.object_mass >= 0.5) & (rest.object_mass <= 2.0))
    # each joint up to the default's 0.5 deg off its commanded angle (variation.joint_offsets)
    assert np.all(np.abs(rest.joint_offset_rad) <= np.deg2rad(0.5) + 1e-7)
    assert np.abs(rest.joint_offset_rad).max() > np.deg2rad(0.4)


def test_joint_offsets_in_range_one_motor_for_hip_yaw_pitch_and_nothing_else_moves():
    off = VariationConfig(num_worlds=64, joint_offset_max_deg=0.0)
    on = VariationConfig(num_worlds=64, joint_offset_max_deg=0.5)
    a = V.draw_variation(jax.random.PRNGKey(3), 64, 25, 23, off)
    b = V.draw_variation(jax.random.PRNGKey(3), 64, 25, 23, on)
    for name in V.Variation._fields[:-1]:  # the other fields: the worlds of before
        np.testing.assert_array_equal(np.asarray(getattr(a, name)),
                                      np.asarray(getattr(b, name)))
    j = np.rad2deg(np.asarray(b.joint_offset_rad))
    assert j.shape == (64, genome_lib.NUM_GENES)
    assert np.all(j[0] == 0.0)  # world 0 nominal
    assert np.all(np.abs(j) <= 0.5 + 1e-6) and np.abs(j[1:]).max() > 0.45
    assert abs(np.mean(j[1:])) < 0.05 and np.std(j[1:]) > 0.25  # uniform: sd 0.5 / 3 ** 0.5
    np.testing.assert_array_equal(j[:, genome_lib.L_HIP_YAW_PITCH],
                                  j[:, genome_lib.R_HIP_YAW_PITCH])
    assert len(np.unique(j[1:, 0])) == 63  # each world its own draw


def test_world_pose_adds_the_offsets_inside_the_limits():
    lo, hi = genome_lib.LOWER, genome_lib.UPPER
    genome = np.where(np.arange(genome_lib.NUM_GENES) == 0, hi, 0.5 * (lo + hi))
    offset = np.full(genome_lib.NUM_GENES, np.deg2rad(0.5), np.float32)
    for xp in (np, jnp):
        pose = np.asarray(V.world_pose(xp.asarray(genome), xp.asarray(offset), xp))
        assert pose[0] == genome_lib.UPPER[0]  # at its limit: stays there
        np.testing.assert_allclose(pose[1:], genome[1:] + offset[1:], atol=1e-6)
        np.testing.assert_array_equal(
            np.asarray(V.world_pose(xp.asarray(genome), xp.zeros(genome_lib.NUM_GENES), xp)),
            genome)


def test_varied_fields_scale_the_right_entries():
    layout = V.VariationLayout(floor_pairs=np.array([0]), object_pairs=np.array([1]),
                               robot_bodies=np.array([2, 3]), servos=np.array([0]),
                               object_body=1)
    base = {"pair_friction": np.ones((2, 5)), "body_mass": np.ones(4),
            "body_inertia": np.ones((4, 3)), "actuator_gainprm": np.full((2, 10), 10.0),
            "actuator_biasprm": np.tile([0.0, -10.0, -0.4] + [0.0] * 7, (2, 1))}
    v = V.Variation(np.zeros(2), np.float64(0.8), np.float64(1.2), np.array([0.9, 1.1]),
                    np.array([0.7]), np.float64(2.0), np.zeros(genome_lib.NUM_GENES))
    for xp in (np, jnp):
        out = {k: np.asarray(x) for k, x in V.varied_fields(
            {k: xp.asarray(x) for k, x in base.items()}, layout,
            V.Variation(*(xp.asarray(x) for x in v)), xp).items()}
        np.testing.assert_allclose(out["pair_friction"][:, 0], [0.8, 1.2])
        np.testing.assert_allclose(out["body_mass"], [1, 2, 0.9, 1.1])
        np.testing.assert_allclose(out["body_inertia"][:, 0], [1, 2, 0.9, 1.1])
        np.testing.assert_allclose(out["actuator_gainprm"][:, 0], [7, 10])
        np.testing.assert_allclose(out["actuator_biasprm"][:, 1], [-7, -10])
        np.testing.assert_allclose(out["actuator_biasprm"][:, 2], [-0.4, -0.4])  # kv stays


SCHED3 = P.Schedule(dt=0.004, n_settle=10, n_drive=10, n_hold=10, n_final_hold=10,
                    num_levels=3)


def test_scoring_levels_worlds_and_first_failure():
    ok, fail, nr = P.OK, P.FAIL_TILTED, P.NOT_REACHED
    # 2 poses x 2 worlds x 3 levels
    codes = np.array([[[ok, ok, ok], [ok, fail, nr]],
                      [[ok, ok, ok], [ok, ok, ok]]], np.int32)
    steps = np.array([[[-1, -1, -1], [-1, 40, -1]], [[-1] * 3] * 2], np.int32)
    assert S.pose_survival(codes, 2).tolist() == [[True, False, False], [True, True, True]]
    assert S.pose_survival(codes, 1).tolist() == [[True, True, True], [True, True, True]]
    f, run = S.fitness_from_levels(S.pose_survival(codes, 2), np.array([True, True]))
    assert f.tolist() == [0.0, 1.0] and run.tolist() == [1, 3]
    step, code = S.first_failure(np.array([[-1, 40], [-1, -1]]),
                                 np.array([[ok, fail], [ok, ok]]))
    assert step.tolist() == [40, -1] and code.tolist() == [fail, ok]
    measures = {k: np.ones((2, 2, 3), np.float32) for k in S.LEVEL_MEASURES}
    fitness, m = S.score(np.zeros(2, bool), np.ones(2, bool), np.zeros(2), np.ones((2, 2), bool),
                         np.zeros((2, 2)), np.zeros((2, 2)), codes, steps, measures, PARAMS,
                         SCHED3, 2)
    assert fitness.tolist() == [0.0, 1.0]
    # pose 0 passed level 0 and failed at step 40 of the 3-level schedule (level 1 = steps
    # 30..49): progress (1 + 11/20) / 3; pose 1 never failed: 1.
    assert m["progress"][0] == pytest.approx((1 + 11 / 20) / 3) and m["progress"][1] == 1.0
    assert m["fail_code"].tolist() == [fail, ok]
    assert m["fail_time_s"][0] == pytest.approx(41 * 0.004) and np.isnan(m["fail_time_s"][1])
    assert np.isnan(m["weight_share"][0, 1]) and m["weight_share"][1, 2] == 1.0


def test_required_worlds():
    assert S.required_worlds(4, 1.0) == 4 and S.required_worlds(8, 0.9) == 8
    assert S.required_worlds(8, 0.75) == 6 and S.required_worlds(3, 0.01) == 1


def test_config_rejects_a_drive_that_does_not_end_at_rest():
    from nao_mjx.config import ConfigError

    with pytest.raises(ConfigError, match="whole number of cycles"):
        dataclasses.replace(CFG, drive_s=0.8)
    with pytest.raises(ConfigError, match="fit in"):
        dataclasses.replace(CFG, ball_push_s=2.0)
