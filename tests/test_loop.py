"""The search loop (``nao_mjx.loop``): a pose is checked when it claims more than the best
checked pose holds; one that holds less is kept by the search at what held; the best checked
pose is the result; the stop at a verified target, the generation limit and the time budget;
the record survives a checkpoint and a resumed loop makes the calls of an uninterrupted one."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nao_mjx import config as config_lib
from nao_mjx import loop
from nao_mjx import summary
from nao_mjx.checkpoint import Checkpointer
from nao_mjx.search import make_search

LEVELS = 6
DELTA = np.deg2rad(45.0)


def staircase_fitness(genomes, key):
    """F rises in levels as the left hip pitch flexes: a cheap stand-in with the real
    fitness's metrics (levels, progress, margin, survival)."""
    del key
    from nao_mjx import genome as genome_lib

    hip = genomes[:, genome_lib.GENE_INDEX["LHipPitch"]]
    x = jnp.clip((-hip - DELTA) / (np.deg2rad(88.0) - DELTA), 0.0, 1.0)  # 0..1
    levels = jnp.floor(x * LEVELS + 0.5).astype(jnp.int32)
    fitness = jnp.where(levels > 0, (levels - 1) / (LEVELS - 1), 0.0).astype(jnp.float32)
    survived = jnp.arange(LEVELS)[None, :] < levels[:, None]
    return fitness, {"progress": (levels / LEVELS).astype(jnp.float32),
                     "levels_passed": levels, "margin": x.astype(jnp.float32),
                     "survived": survived}


def fake_check(holds_levels):
    """A check whose poses hold ``holds_levels(claimed levels, k)`` levels in every world
    (the real one: ``loop.make_check``); it records what it was asked."""
    asked = []

    def check(genome, fitness, k):
        claimed = int(round(fitness * (LEVELS - 1))) + 1 if fitness > 0 else 1
        n = holds_levels(claimed, k)
        asked.append((round(float(fitness), 3), k))
        f = max(0.0, (n - 1) / (LEVELS - 1))
        margins = [0.5 if lv < n else -1.0 for lv in range(LEVELS)]
        return {"verified": f >= fitness - 1e-6, "reported_fitness": float(fitness),
                "verified_fitness": f, "verified_levels": n, "final_hold_s": 5.0,
                "nominal": {"fitness": f, "levels_passed": n, "progress": n / LEVELS,
                            "margin": 0.5, "level_margin": margins, "first_failure": "tilted",
                            "first_failure_time_s": 1.0,
                            "seated_at_rest_at_end": n == LEVELS},
                "held_out_worlds": 2, "held_out_survived": 2, "held_out_fitness": [f, f],
                "held_out_progress": [n / LEVELS] * 2, "held_out_margin": [0.5, 0.5],
                "held_out_level_margin": [margins, margins],
                "held_out_levels_passed": [n, n], "held_out_first_failure": ["tilted"] * 2,
                "picture_qpos": None}

    check.asked = asked
    return check


def _cfg(**ga):
    cfg = config_lib.Config()
    return dataclasses.replace(cfg, ga=dataclasses.replace(
        cfg.ga, **{"strategy": "cmaes", "population_size": 8, "sample_factor": 1,
                   "generations": 12, "objective": "margin", **ga}))


def _search(cfg):
    return make_search(staircase_fitness, cfg.ga, DELTA)


def test_stops_at_a_verified_target_and_the_result_is_the_checked_pose():
    cfg = _cfg()
    search = _search(cfg)
    check = fake_check(lambda claimed, k: claimed)  # every pose holds what it claims
    out = loop.run_loop(search, search.init(jax.random.PRNGKey(0)), check, cfg)
    assert out.reason == "verified"
    best = out.record.best
    assert best["verification"]["verified_fitness"] == pytest.approx(1.0)
    assert best["fitness"] == pytest.approx(1.0) and best["levels"] == LEVELS
    # Checked only when the best claimed more than the best checked pose held; the k-th
    # check got held-out set k.
    claims = [f for f, _ in check.asked]
    assert claims == sorted(set(claims)) and [k for _, k in check.asked] == list(
        range(len(claims)))
    assert out.record.checks == len(claims) and out.record.rejected == 0


def test_a_pose_that_holds_less_is_kept_at_what_held_and_the_search_goes_on():
    cfg = _cfg(generations=6)
    search = _search(cfg)
    # Nothing holds more than 3 levels (F = 0.4): every higher claim is rejected.
    check = fake_check(lambda claimed, k: min(claimed, 3))
    out = loop.run_loop(search, search.init(jax.random.PRNGKey(1)), check, cfg)
    assert out.reason == "generations" and int(out.state.generation) == 6
    assert out.record.rejected >= 1
    assert out.record.best["verification"]["verified_levels"] == 3
    # The search's best was brought down to what held: never above the best checked level.
    assert float(out.state.best_fitness) <= 0.4 + 1e-6
    # The loop grew the history: a row a generation, G1 first; a generation whose best was
    # demoted by its check has its row rewritten, so no row claims more than held.
    rows = [dict(zip(loop.HISTORY_COLUMNS, r)) for r in out.record.history]
    assert [r["generation"] for r in rows] == [1, 2, 3, 4, 5, 6]
    assert all(r["best_ever"] <= 0.4 + 1e-6 for r in rows)
    assert rows[0]["evaluations"] == cfg.ga.population_size


def test_a_pose_that_creeps_off_at_rest_is_held_at_what_the_still_test_left():
    """Every world survived 5 levels, but left still after them the robot slid off its seat
    (``verification.still_levels`` lowered the claim to 2): the search is told 2 levels in
    every world, never the 5 of the pushes."""
    v = fake_check(lambda claimed, k: 5)(np.zeros(22), 0.8, 0)
    v = {**v, "verified_fitness": 0.2, "verified_levels": 2, "pushed_levels": 5,
         "still_failures": ["off the seat"]}
    cfg = _cfg()
    fitness, score, levels = loop.world_scores(v, LEVELS, cfg.ga)
    assert list(levels) == [2, 2, 2] and np.allclose(fitness, 0.2)
    plain, plain_score, _ = loop.world_scores(fake_check(lambda c, k: 2)(np.zeros(22), 0.2, 0),
                                              LEVELS, cfg.ga)
    # No more than a pose that passed 2 levels with the same margins scores.
    assert np.all(score <= plain_score + 1e-6) and np.all(score < 3 / LEVELS)


def test_a_starting_pose_is_checked_first_and_ends_the_run_where_it_holds():
    cfg = _cfg()
    search = _search(cfg)
    start = np.zeros(22, np.float32)
    check = fake_check(lambda claimed, k: LEVELS if k == 0 else 1)  # only the start holds
    record = loop.check_start(start, check, cfg)
    assert loop.reached(record, cfg) and record.checks == 1
    assert check.asked == [(1.0, 0)]  # claimed every level, on the first fresh worlds
    assert record.best["start"] and record.best["genome"] == [0.0] * 22
    assert record.best["generation"] == 0  # before G1 was drawn
    # Where it holds less it is the best so far and the search goes on from the record; the
    # loop never checks it again.
    check = fake_check(lambda claimed, k: 2 if k == 0 else min(claimed, 3))
    record = loop.check_start(start, check, cfg)
    assert not loop.reached(record, cfg) and record.rejected == 1
    state = search.init(jax.random.PRNGKey(5))
    out = loop.run_loop(search, state, check, _cfg(generations=4), record=record)
    assert check.asked[0] == (1.0, 0) and all(k > 0 for _, k in check.asked[1:])
    assert out.record.best["verification"]["verified_levels"] == 3


def test_starts_are_checked_in_order_until_one_holds_and_the_best_is_kept():
    """``check_starts``: each start claims every level on the next fresh worlds; the first
    that holds ends step 0; where none holds, the best checked of them is the record's best
    and the start the search goes on from (``search_start``)."""
    cfg = _cfg()
    a = loop.Start(np.zeros(22, np.float32), "pose a")
    b = loop.Start(np.full(22, -0.1, np.float32), "pose b")
    check = fake_check(lambda claimed, k: 2 if k == 0 else LEVELS)  # only b holds
    record = loop.check_starts((a, b), check, cfg)
    assert loop.reached(record, cfg) and record.checks == 2 and record.rejected == 1
    assert check.asked == [(1.0, 0), (1.0, 1)]
    assert record.best["start"] == "pose b" and loop.search_start(record, (a, b)) is b
    check = fake_check(lambda claimed, k: LEVELS)  # a holds: b is never checked
    record = loop.check_starts((a, b), check, cfg)
    assert record.checks == 1 and record.best["start"] == "pose a"
    check = fake_check(lambda claimed, k: 2 if k == 0 else 4)  # neither: b holds more
    record = loop.check_starts((a, b), check, cfg)
    assert not loop.reached(record, cfg) and record.checks == 2
    assert record.best["verification"]["verified_levels"] == 4
    assert loop.search_start(record, (a, b)) is b
    assert loop.search_start(loop.Record(), (a, b)) is a  # unchecked: the first
    assert loop.search_start(record, ()) is None
    assert loop.as_starts(None) == () == loop.as_starts(()) and loop.as_starts(a) == (a,)
    assert loop.as_starts(np.zeros(22))[0].seat_height_cm is None  # a bare pose: as it is


def test_run_checks_the_start_before_drawing_g1_and_runs_no_search_where_it_holds():
    """``loop.run`` (the library call): a start that holds ends the run with no search state,
    0 evaluations; one that does not is followed by the search."""
    from nao_mjx import scene as scene_lib

    cfg = _cfg()
    drawn = []

    def counting(genomes, key):
        drawn.append(1)
        return staircase_fitness(genomes, key)

    scene = scene_lib.build_scene("box", 15.0)

    def fake_check_factory(holds):
        check = fake_check(holds)
        return check, lambda *a, **k: check

    import nao_mjx.fitness as fitness_mod

    check, make_check = fake_check_factory(lambda claimed, k: LEVELS)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(loop, "make_check", make_check)
        built = []
        mp.setattr(fitness_mod, "make_fitness_fn",
                   lambda *a, **k: built.append(1) or _FakeFitness(counting))
        out = loop.run(scene, cfg, seed=0, start=np.zeros(22, np.float32))
        assert out.reason == "verified" and out.state is None and out.evaluations == 0
        assert drawn == [] and built == [] and check.asked == [(1.0, 0)]  # nothing built
        assert out.start.source == "the given pose"  # the start that held
        check, make_check = fake_check_factory(lambda claimed, k: min(claimed, 3))
        mp.setattr(loop, "make_check", make_check)
        out = loop.run(scene, _cfg(generations=2), seed=0, start=np.zeros(22, np.float32))
        assert out.state is not None and out.generations == 2 and drawn
        assert out.start.source == "the given pose"  # the start the search went on from
        assert check.asked[0] == (1.0, 0)


class _FakeFitness:
    """``make_fitness_fn``'s shape for ``loop.prepare``: callable, ``placeable``, ``host``."""

    host = None

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, genomes, key):
        return self.fn(genomes, key)

    def placeable(self, genomes, key):
        return jnp.ones(genomes.shape[0], bool)


def test_the_time_budget_ends_the_loop_before_the_generation_limit():
    cfg = _cfg(generations=1000)
    search = _search(cfg)
    check = fake_check(lambda claimed, k: 1)  # never verified: only a budget stops it
    out = loop.run_loop(search, search.init(jax.random.PRNGKey(2)), check, cfg,
                        time_budget_s=0.5)
    assert out.reason == "time" and 2 <= int(out.state.generation) < 1000


def test_should_stop_ends_the_loop_and_checkpoints_the_state_and_record():
    cfg = _cfg()
    search = _search(cfg)
    saved, generations = [], []
    hooks = loop.Callbacks(on_generation=lambda s, row, r, dt: generations.append(row),
                           checkpoint=lambda s, r: saved.append((int(s.generation), r)),
                           should_stop=lambda: len(generations) >= 2)
    out = loop.run_loop(search, search.init(jax.random.PRNGKey(3)),
                        fake_check(lambda c, k: 1), cfg, callbacks=hooks)
    assert out.reason == "stopped" and int(out.state.generation) == 3
    assert saved[-1][0] == 3 and saved[-1][1] == out.record


def test_resumed_from_a_checkpoint_equals_an_uninterrupted_loop(tmp_path):
    """Stop after 2 generations, checkpoint state and record through orbax, restore, run on:
    the same checks, state and result as one uninterrupted loop."""
    cfg = _cfg(generations=8)
    search = _search(cfg)
    holds = lambda claimed, k: min(claimed, 2 + k % 3)  # noqa: E731 - depends on k
    whole_check = fake_check(holds)
    whole = loop.run_loop(search, search.init(jax.random.PRNGKey(4)), whole_check, cfg)
    ck = Checkpointer(tmp_path / "ck", {"run": "loop"})
    count = []
    first_check = fake_check(holds)
    half = loop.run_loop(search, search.init(jax.random.PRNGKey(4)), first_check, cfg,
                         callbacks=loop.Callbacks(
                             on_generation=lambda *a: count.append(1),
                             checkpoint=ck.save, should_stop=lambda: len(count) >= 2))
    ck.close()
    template = jax.tree.map(lambda a: np.zeros(a.shape, a.dtype),
                            jax.eval_shape(search.init, jax.random.PRNGKey(4)))
    state, saved = Checkpointer(tmp_path / "ck", {"run": "loop"}).restore(template)
    record = loop.Record.from_json(saved)
    assert record == half.record
    rest_check = fake_check(holds)
    resumed = loop.run_loop(search, state, rest_check, cfg, record=record)
    assert first_check.asked + rest_check.asked == whole_check.asked
    assert resumed.record == whole.record and resumed.reason == whole.reason
    for a, b in zip(jax.tree.leaves(resumed.state), jax.tree.leaves(whole.state)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_record_json_round_trip():
    record = loop.Record(3, 1, {"genome": [0.0] * 22, "verification": {
        "verified_fitness": 0.4, "verified_levels": 3}}, ((1, 0.4, 0.2),), "atlas: box 15 cm",
        ((1.0, 0.4, 0.1, 0.0, 0.3, 48.0, 0.4), (2.0, 0.6, 0.2, 0.0, 0.3, 96.0, 0.6)))
    import json

    assert loop.Record.from_json(json.loads(json.dumps(record.to_json()))) == record
    assert record.verified_fitness == 0.4 and loop.Record().verified_levels == -1


# A symmetric variation of the demo pose that passes levels 0-4 in the nominal world and
# fails level 3 in one of two held-out worlds (found by perturbing the demo pose, degrees).
WEAK_DEG = (9, 31, 53, -9, 36, -9, 31, -53, 9, -36, -15, -88, 67, 24, 2, 12,
            -15, -88, 67, 24, -2, -12)


def test_verified_fitness_is_what_every_checked_world_reaches(box_scene):
    """``verified_fitness`` on hand-made poses, the real MuJoCo C check: the demo pose holds
    all six levels everywhere (1.0); the weak pose claims 0.8 (its nominal world), survives 3
    levels in every world and stays seated at rest after 2 of them, so it verifies at 0.2."""
    from nao_mjx import genome as genome_lib
    from nao_mjx import verification

    cfg = config_lib.Config()
    # The worlds these levels were read on: the joints as commanded (the default offsets them,
    # and the hand-made poses hold other levels there).
    cfg = dataclasses.replace(cfg, verify=dataclasses.replace(cfg.verify, num_worlds=2,
                                                              final_hold_s=1.0),
                              variation=dataclasses.replace(cfg.variation,
                                                            joint_offset_max_deg=0.0))
    check = loop.make_check(box_scene, cfg, seed=0)
    demo = check(genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG), 1.0, 0)
    assert demo["verified"] and demo["verified_fitness"] == pytest.approx(1.0)
    assert demo["verified_levels"] == LEVELS
    weak = check(genome_lib.genome_from_degrees(WEAK_DEG), 0.8, 0)
    # The run's check stops at the first failure (the third world, in level 3); checked to
    # the end the same worlds pass 5, 6 and 3 levels, to the same verdict.
    levels = [weak["nominal"]["levels_passed"]] + weak["held_out_levels_passed"]
    assert levels == [3, 3, 3] and weak["world_finished"] == [False, False, True]
    assert weak["pushed_levels"] == 3 and weak["stopped_early"]
    whole = verification.verify(box_scene, cfg, genome_lib.genome_from_degrees(WEAK_DEG), 0.8,
                                verification.verification_key(0, 0))
    assert [whole["nominal"]["levels_passed"]] + whole["held_out_levels_passed"] == [5, 6, 3]
    for name in ("verified_levels", "still_failures", "still_reruns"):
        assert whole[name] == weak[name], name
    # Every world survived levels 0-2; left still after level 2 (the drive off from level 3
    # on), the third world's robot slides off the seat: the claim falls to 2 levels (0.2).
    assert weak["verified_levels"] == 2 and weak["verified_fitness"] == pytest.approx(0.2)
    assert weak["still_failures"] == ["off the seat"] and weak["still_reruns"] == 3  # 3, 1, 2
    assert not weak["verified"]  # it claimed 0.8
    line = summary.holds_line(weak, "box", cfg.fitness)
    assert line == ("holds levels 0–1 (shakes up to 0.8 cm) in the nominal world and 2/2 "
                    "held-out worlds; after level 2 (shakes up to 1.6 cm), left still for "
                    "10 s, it does not stay seated in 1 of 3 worlds (off the seat); the check "
                    "stopped at the first failure"), line
    assert summary.holds_line(whole, "box", cfg.fitness) == line.split("; the check")[0]


def test_a_start_that_is_a_checked_pose_carried_again_is_not_checked_twice():
    """Two neighbouring atlas entries are often one pose, carried to the run's height from
    either side (within ``SAME_POSE_RAD``). Step 0 checks that pose once: checking it again
    on the next fresh worlds until one check passes is the winner's curse."""
    cfg = _cfg()
    a = loop.Start(np.zeros(22, np.float32), "pose a, from below")
    a_again = loop.Start(np.full(22, 2e-4, np.float32), "pose a, from above")
    b = loop.Start(np.full(22, -0.1, np.float32), "pose b")
    check = fake_check(lambda claimed, k: 2 if k == 0 else LEVELS)  # only the 1st check fails
    skipped = []
    hooks = loop.Callbacks(on_start_skipped=lambda *names: skipped.append(names))
    record = loop.check_starts((a, a_again, b), check, cfg, callbacks=hooks)
    assert check.asked == [(1.0, 0), (1.0, 1)]  # a, then b: a's second copy was not checked
    assert skipped == [("pose a, from above", "pose a, from below")]  # and the run says so
    assert loop.reached(record, cfg) and record.best["start"] == "pose b"
    check = fake_check(lambda claimed, k: 2 if k == 0 else LEVELS)
    record = loop.check_starts((a, a_again), check, cfg)
    assert check.asked == [(1.0, 0)] and not loop.reached(record, cfg)
    assert record.checks == 1 and loop.search_start(record, (a, a_again)) is a


def test_step_zero_checks_the_starts_and_names_the_one_the_search_goes_on_from():
    """``step_zero``: the sequence every caller runs (``loop.run``, the CLI, the search
    benchmark): the starts checked in order, ``held`` where one holds every level, and the
    chosen start's pose for the search; on resume (``run_checks=False``) nothing is checked.
    Starts of no known seat height are taken as they are (no scene is needed to carry them)."""
    cfg = _cfg()
    a = loop.Start(np.zeros(22, np.float32), "pose a")
    b = loop.Start(np.full(22, -0.1, np.float32), "pose b")
    check = fake_check(lambda claimed, k: 2 if k == 0 else 4)  # neither holds: b holds more
    zero = loop.step_zero(None, (a, b), cfg, check, 15.0)
    assert not zero.held and zero.record.checks == 2 and zero.chosen is b
    assert zero.starts == (a, b) and zero.genome is b.genome
    assert zero.record.start == "pose b"  # a resumed run names it too
    check = fake_check(lambda claimed, k: LEVELS)
    zero = loop.step_zero(None, (a, b), cfg, check, 15.0)
    assert zero.held and zero.record.checks == 1 and zero.chosen is a
    zero = loop.step_zero(None, (a, b), cfg, check, 15.0, run_checks=False)
    assert zero.record is None and not zero.held and zero.chosen is a and check.asked == [(1.0, 0)]
    for none in (None, (), []):  # no start (``--init random``): nothing checked
        zero = loop.step_zero(None, none, cfg, check, 15.0)
        assert zero == loop.StepZero((), None, None, False) and zero.genome is None
    off = dataclasses.replace(cfg, verify=dataclasses.replace(cfg.verify, confirm_target=False))
    assert loop.step_zero(None, (a,), off, check).record is None  # checks off: none
    assert check.asked == [(1.0, 0)]


def test_a_start_back_in_the_search_is_not_checked_again_on_fresh_worlds():
    """A start that held 5 levels at step 0 comes back in CMA-ES's G1 (continuation), where
    the search claims every level for it: it holds what its check held, so it is not checked
    again until a check on other worlds passes (the winner's curse); the search goes on."""
    from nao_mjx import genome as genome_lib
    from nao_mjx import operators as ops

    cfg = _cfg(generations=4)
    start = np.array(ops.random_sitting_pose(jax.random.PRNGKey(5), DELTA))
    for name in ("LHipPitch", "RHipPitch"):
        start[genome_lib.GENE_INDEX[name]] = -np.deg2rad(88.0)  # the staircase's top: F = 1
    fake = fake_check(lambda claimed, k: LEVELS - 1 if k == 0 else claimed)
    checked = []

    def check(genome, fitness, k):
        checked.append(np.asarray(genome, np.float64))
        return fake(genome, fitness, k)

    record = loop.check_start(start, check, cfg)
    assert record.verified_levels == LEVELS - 1
    search = make_search(staircase_fitness, cfg.ga, DELTA, start=start)
    out = loop.run_loop(search, search.init(jax.random.PRNGKey(0)), check, cfg, record=record)
    assert not any(loop.same_pose(g, start) for g in checked[1:])
    assert not loop.same_pose(out.record.best["genome"], start) or (
        out.record.best["verification"]["verified_levels"] == LEVELS - 1)


def test_no_pose_the_run_checked_is_checked_again_not_only_the_best():
    """Two starts checked at step 0: the first holds 5 levels (the best checked pose), the
    second 2. A search continued from the second puts it in G1, where it claims every level:
    it holds the 2 levels its check held and is not checked again (before, only the best
    checked pose was recognised, so it would have been checked on fresh worlds and passed).
    The checked poses survive a checkpoint's JSON."""
    import json

    from nao_mjx import genome as genome_lib
    from nao_mjx import operators as ops

    cfg = _cfg(generations=4)
    other = np.array(ops.random_sitting_pose(jax.random.PRNGKey(6), DELTA))
    start = np.array(ops.random_sitting_pose(jax.random.PRNGKey(5), DELTA))
    for name in ("LHipPitch", "RHipPitch"):
        start[genome_lib.GENE_INDEX[name]] = -np.deg2rad(88.0)  # the staircase's top: F = 1
    fake = fake_check(lambda claimed, k: {0: LEVELS - 1, 1: 2}.get(k, claimed))
    checked = []

    def check(genome, fitness, k):
        checked.append(np.asarray(genome, np.float64))
        return fake(genome, fitness, k)

    record = loop.check_start(other, check, cfg)
    record = loop.check_start(start, check, cfg, record=record)
    assert record.verified_levels == LEVELS - 1 and loop.same_pose(record.best["genome"], other)
    assert [loop.same_pose(g, p) for (g, _), p in zip(record.checked, (other, start))] == [
        True, True]
    assert record.checked_as(start)["verified_levels"] == 2
    assert loop.Record.from_json(json.loads(json.dumps(record.to_json()))) == record
    search = make_search(staircase_fitness, cfg.ga, DELTA, start=start)
    out = loop.run_loop(search, search.init(jax.random.PRNGKey(0)), check, cfg, record=record)
    assert not any(loop.same_pose(g, start) for g in checked[2:])
    assert len(out.record.checked) == out.record.checks == len(checked)
    assert not loop.same_pose(out.record.best["genome"], start)
