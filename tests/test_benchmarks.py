"""Every benchmark script stays importable and runs end to end at tiny sizes (speed is never
asserted here)."""

import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import SHORT

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))


def test_bench_fitness_c_engine_both_pose_sets_and_full_rollout():
    import bench_fitness

    rows = bench_fitness.run_benchmark("box", 15.0, pops=(4,), engines=("c",),
                                       sets=("random", "late"), repeats=1,
                                       early_exit_off=True, config=SHORT)
    assert [(r["engine"], r["poses"]) for r in rows] == [
        ("c", "random"), ("c", "late"), ("c-full", "random"), ("c-full", "late")]
    for r in rows:
        for key in ("device", "host_cores", "jaxlib", "compile_s", "steady_s", "poses_per_s",
                    "protocol_steps_per_s", "simulated_steps_per_s", "mean_F"):
            assert key in r, key
        assert r["worlds"] == 8 and r["steps_per_world"] == 50 + 6 * 175
    early, full = rows[0], rows[2]
    assert early["mean_F"] == full["mean_F"]  # early exit keeps F
    assert early["simulated_steps_per_pose"] <= full["simulated_steps_per_pose"]


@pytest.mark.slow
def test_bench_fitness_mjx_with_bare_baseline():
    import bench_fitness

    rows = bench_fitness.run_benchmark("box", 15.0, pops=(6,), engines=("mjx",),
                                       repeats=1, bare=True, config=SHORT)
    (row,) = rows
    assert row["engine"] == "mjx" and row["bare_steps_per_s"] > 0 and row["fitness_over_bare"]


def test_late_generation_is_near_its_parent_and_valid():
    from _cli import late_generation

    from nao_mjx import genome as genome_lib
    from nao_mjx import operators

    pop = np.asarray(late_generation(16, seed=3))
    parent = genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG)
    assert pop.shape == (16, 22)
    assert np.abs(pop - parent).max() <= np.deg2rad(10.0) + 1e-6  # 2 mutations of <= 5 deg
    import jax

    np.testing.assert_array_equal(np.asarray(jax.vmap(operators.repair)(pop)), pop)


def test_calibrate_ladder_rows(tmp_path):
    import calibrate_ladder

    rows = calibrate_ladder.run_benchmark(poses=8, heights=(15.0,), box_peaks=(0.04, 0.06),
                                          ball_peaks=(25.0,), engine="c", config=SHORT)
    assert [(r["object"], r["peak"]) for r in rows] == [("box", 0.04), ("box", 0.06),
                                                        ("ball", 25.0)]
    assert all(sum(r[f"F={v:.1f}"] for v in np.linspace(0, 1, 6)) == 8 for r in rows)


@pytest.mark.slow
def test_discovery_table_runs():
    import discovery_table

    rows = discovery_table.run_table(objects=("box",), heights=(15.0,))
    assert abs(rows[0]["mjx_err_mm"]) < 1 and abs(rows[0]["c_err_mm"]) < 1


def test_physics_sweep_c_side_fixed_poses_and_rows():
    """The sweep's fixed pose set is placeable and the same on every call; the C side scores
    it under each variant (MuJoCo C only: MJX's side is the GPU's job)."""
    import sweep_physics

    rows, scores = sweep_physics.run_benchmark("box", 15.0, n_poses=3, variants=("base", "ls8"),
                                               mjx=False, c=True, c_variants=True, config=SHORT)
    assert [r["variant"] for r in rows] == ["base", "ls8"]
    assert rows[1]["ls_iterations"] == 8 and rows[0]["ls_iterations"] == 4
    assert scores["poses"].shape == (3, 22)
    assert rows[1]["c_differ_vs_c_base"] == int(np.sum(scores["c:ls8"] != scores["c:base"]))
    from nao_mjx import scene as scene_lib

    again = sweep_physics.fixed_poses(scene_lib.build_scene("box", 15.0), SHORT, 3)
    np.testing.assert_array_equal(again, scores["poses"])


@pytest.mark.slow
def test_bench_ga_c_engine():
    import bench_ga

    (row,) = bench_ga.run_benchmark("box", 15.0, pops=(2,), sample_factor=2, repeats=1,
                                    engine="c", config=SHORT)
    assert row["engine"] == "c" and row["children"] == 4 and row["generation_s"] > 0


@pytest.mark.slow
def test_profile_step_phases():
    import profile_step

    rows = profile_step.run_benchmark("box", 15.0, pops=(2,), repeats=1)
    phases = [r["phase"].strip() for r in rows]
    assert "step" in phases and "solve" in phases and phases[-1] == "sum of parts"


@pytest.mark.slow
def test_bench_search_runs_the_loop_and_summarises(tmp_path):
    """Two variants x two seeds through the CLI's loop at tiny sizes: every run ends with a
    checked pose, the summary counts the verified ones and tests the variant against the
    baseline, the log and the plot are written."""
    import json

    import bench_search

    tiny = {"fitness": {"settle_s": 0.2, "drive_s": 0.5, "hold_s": 0.2},
            "variation": {"num_worlds": 2}, "verify": {"num_worlds": 2, "final_hold_s": 0.4},
            "ga": {"population_size": 4, "sample_factor": 1, "generations": 2,
                   "init_oversample": 2}}
    variants = ("random:ga.strategy=random", "sym:ga.symmetric=true,ga.objective='margin'")
    log = tmp_path / "runs.jsonl"
    runs, rows, budget = bench_search.run_benchmark(
        "box", 15.0, variants, seeds=(0, 1), extra=tiny, log=str(log))
    assert budget == 8 and [(r["variant"], r["seed"]) for r in runs] == [
        ("random", 0), ("random", 1), ("sym", 0), ("sym", 1)]
    for r in runs:
        assert r["checks"] >= 1 and 0.0 <= r["verified_F"] <= 1.0
        assert r["reached"] == (r["verified_F"] >= 1.0) and r["generations"] <= 2
        # what each check held, in words, one a check
        assert len(r["check_holds"]) == r["checks"]
        assert all(h.startswith("holds ") for h in r["check_holds"])
    sym = next(r for r in rows if r["variant"] == "sym")
    assert sym["seeds"] == 2 and sym["verified_F1"] == sum(
        r["reached"] for r in runs if r["variant"] == "sym")
    assert sym["p_final_F_vs_baseline"] is not None
    bench_search.plot(runs, budget, str(tmp_path / "p.png"), "smoke")
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
    # The log is written seed by seed (a benchmark cut short holds every variant per seed).
    assert [(json.loads(x)["variant"], json.loads(x)["seed"])
            for x in log.read_text().splitlines()] == [
        ("random", 0), ("sym", 0), ("random", 1), ("sym", 1)]
    assert bench_search.parse_variant("a:ga.symmetric=true,ga.population_size=3") == (
        "a", {"ga": {"symmetric": True, "population_size": 3}})


def test_bench_search_sets_an_atlas_start_down_where_the_entries_were():
    """``start=atlas`` as ``evolve --init atlas``: at the ball's frontier the entries are set
    down 3 cm ahead, so the run is too, from the 18.5 and 18.375 cm poses (the nearest that
    hold a level: 18.625 and 18.75 cm hold nothing with the joints offset); only a placement the
    variant names is kept (then only entries set down there are offered). Every job's
    config names every key, so the named placement must come from the variant itself."""
    import bench_search
    from nao_mjx import config as config_lib

    jobs = bench_search.make_jobs("ball", 18.6875, ["main:start=atlas",
                                                     "top:start=atlas,fitness.seat_offset_x_m=0.0"],
                                  seeds=(0,))
    got = {}
    for job in jobs:
        cfg = config_lib.merge(config_lib.load_preset(job["preset"]), job["overrides"])
        starts, cfg = bench_search.atlas_starts(job, cfg)
        got[job["variant"]] = ([s.height_cm for s in starts], cfg.fitness.seat_offset_x_m)
    assert got["main"] == ([18.5, 18.375], pytest.approx(0.03))
    assert got["top"][1] == 0.0 and not {18.5, 18.375} & set(got["top"][0])


def test_engines_agree_c_only():
    import engines_agree

    rows = engines_agree.run_benchmark("box", 15.0, poses=2, impls=(), worlds=1)
    assert rows[0]["engine"] == "mujoco-c" and rows[0]["poses"] == 5


def test_independent_check_seats_the_demo_pose_and_drops_the_standing_one(tmp_path, capsys):
    """The protocol-free re-check: the hand-made seat stays seated at rest through every
    shake on the 15 cm box; the standing pose falls at once; a missing file is one line."""
    import json

    import independent_check

    from nao_mjx import genome as genome_lib
    from nao_mjx import results

    def result(genome):
        joints = np.asarray(genome_lib.genome_to_joints(genome, 0.0))
        path = tmp_path / "result.json"
        path.write_text(json.dumps({"object": "box", "true_height_cm": 15.0,
                                    "best_pose": results.pose_table(joints)}))
        return str(path)

    demo = genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG)
    rows_path = tmp_path / "rows.json"
    assert independent_check.main([result(demo), "--json", str(rows_path)]) == 0
    rows = json.loads(rows_path.read_text())
    assert len(rows) == 6 and all(r["seated"] for r in rows) and rows[-1]["at_rest"]
    assert "seated at rest" in capsys.readouterr().out
    assert independent_check.main([result(genome_lib.posture_genome("Stand"))]) == 1
    assert "NOT seated: fell at level 0" in capsys.readouterr().out
    assert independent_check.main([str(tmp_path / "missing.json")]) == 2
    assert capsys.readouterr().err.startswith("error: cannot check")


def _pose_with(**changes):
    from nao_mjx import genome as genome_lib
    from nao_mjx import results

    demo = genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG)
    pose = results.pose_table(np.asarray(genome_lib.genome_to_joints(demo, 0.0)))
    for name, value in changes.items():
        if value is None:
            pose.pop(name)
        else:
            pose[name] = value
    return pose


@pytest.mark.parametrize("content,message", [
    ("[1, 2]", "a result is a JSON object"),
    ({"best_pose": []}, "best_pose must be an object"),
    ({"best_pose": _pose_with(RKneePitch={"deg": 3})}, "RKneePitch.rad must be a finite"),
    ({"best_pose": _pose_with(RKneePitch={"rad": "abc"})}, "must be a finite number"),
    ({"best_pose": _pose_with(RKneePitch={"rad": float("nan")})}, "must be a finite number"),
    ({"best_pose": _pose_with(RKneePitch={"rad": float("inf")})}, "must be a finite number"),
    ({"best_pose": _pose_with(RKneePitch={"rad": None})}, "must be a finite number"),
    ({"best_pose": _pose_with(RKneePitch={"rad": 1e6})}, "outside the joint's limits"),
    ({"best_pose": {}}, "missing joints"),
    ({"best_pose": _pose_with(RKneePitch=None, RKneePich={"rad": 0.1})}, "unknown joints"),
    ({"true_height_cm": 99}, "true_height_cm must be a number in 12..20"),
    ({"true_height_cm": "abc"}, "true_height_cm must be a number"),
    ({"true_height_cm": float("nan")}, "true_height_cm must be a number"),
    ({"object": "chair"}, "object must be box or ball"),
    ("[" * 100000 + "]" * 100000, "not JSON"),
    ("/dev/zero", "not a regular file"),
])
def test_independent_check_refuses_what_it_cannot_check(tmp_path, capsys, content, message):
    """A result it cannot check is one line and exit 2, before any simulation: a check that
    vouches for results never simulates a broken pose as another one."""
    import json

    import independent_check

    if content == "/dev/zero":
        path = "/dev/zero"
    else:
        path = tmp_path / "result.json"
        if isinstance(content, dict):
            base = {"object": "box", "true_height_cm": 15.0, "best_pose": _pose_with()}
            content = json.dumps({**base, **content})
        path.write_text(content)
    assert independent_check.main([str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: cannot check") and message in err, err
    assert err.strip().count("\n") == 0


def test_independent_check_refuses_an_unwritable_json_at_once(tmp_path, capsys):
    import json

    import independent_check

    path = tmp_path / "result.json"
    path.write_text(json.dumps({"object": "box", "true_height_cm": 15.0,
                                "best_pose": _pose_with()}))
    assert independent_check.main([str(path), "--json", str(tmp_path / "no" / "x.json")]) == 2
    assert capsys.readouterr().err.startswith("error: cannot write --json")


def test_hold_still_tells_soft_contact_slip_from_a_pose_that_stays():
    """The box 13 cm entry slides on its seat at rest in the checks' contact model (off it
    by 12 min) and not with MuJoCo's noslip solver on; rows every ``every`` seconds."""
    import hold_still
    from nao_mjx import atlas

    e = atlas.nearest(atlas.load_atlas(), "box", 13.0, atlas.SAME_HEIGHT_CM)
    plain = hold_still.hold(e, 120.0, 60.0)
    rigid = hold_still.hold(e, 120.0, 60.0, noslip=20)
    assert [r["t_s"] for r in plain] == [0.0, 60.0, 120.0] and all(r["on_seat"] for r in plain)
    moved = [abs(r[-1]["hips_from_centre_cm"] - r[0]["hips_from_centre_cm"])
             for r in (plain, rigid)]
    assert moved[0] > 0.1 > 0.02 > moved[1], moved


def test_hold_still_holds_a_run_result_where_its_run_set_it_down(tmp_path, capsys):
    """``--results``: a run folder's pose (here the main command's ball 18.5 cm seed 5 result,
    set down 3 cm ahead) is held as an entry would be, its rows named by the folder; a folder
    without a result is one line and exit 2."""
    import shutil

    import hold_still

    logs = Path(__file__).resolve().parents[1] / "benchmarks" / "logs"
    run = tmp_path / "ball185_seed5"
    run.mkdir()
    shutil.copy(logs / "result_ball185_seed5_2026-12-22.json", run / "result.json")
    e = hold_still.result_entry(run)
    assert (e["object"], e["height_cm"], e["name"]) == ("ball", 18.5, "ball185_seed5")
    assert e["seat_offset_x_m"] == pytest.approx(0.03)
    csv_path = tmp_path / "rows.csv"
    assert hold_still.main(["--results", str(run), "--seconds", "4", "--every", "2",
                            "--csv", str(csv_path)]) == 0
    rows = csv_path.read_text().splitlines()
    assert rows[0].startswith("pose,object,height_cm,t_s") and len(rows) == 4
    assert all(r.startswith("ball185_seed5,ball,18.5,") and r.endswith("True") for r in rows[1:])
    capsys.readouterr()
    assert hold_still.main(["--results", str(tmp_path / "none")]) == 2
    assert capsys.readouterr().err.startswith("error:")


def test_noslip_checks_annotates_a_copy_of_the_atlas(tmp_path, capsys):
    """``--annotate`` writes each entry's F under the model into the atlas file it read."""
    import json

    import noslip_checks
    from nao_mjx import atlas, contact_models

    data = json.loads(atlas.SHIPPED.read_text())
    data["entries"] = [atlas.nearest(data["entries"], "box", 15.0, atlas.SAME_HEIGHT_CM)]
    data["entries"][0].pop(contact_models.OTHER_MODELS, None)
    path = tmp_path / "atlas.json"
    path.write_text(json.dumps(data, indent=1) + "\n")
    assert noslip_checks.main(["--atlas", str(path), "--objects", "box", "--annotate"]) == 0
    written = json.loads(path.read_text())["entries"][0]
    assert written[contact_models.OTHER_MODELS] == {"noslip20": 1.0}  # as measured 2026-12-20
    assert "1 of 1 entries hold their stated level under noslip20" in capsys.readouterr().out


def test_recheck_atlas_joint_offsets_reach_every_check(tmp_path, monkeypatch, capsys):
    """``--joint-offset-deg``: every check of an entry (its run's, the second, the fresh one)
    runs with the joints that far off in its worlds; out of range, or with ``--annotate``
    (it measures another protocol, it never rewrites an entry): exit 2, the atlas untouched."""
    import json

    import recheck_atlas
    from nao_mjx import atlas, verification

    data = json.loads(atlas.SHIPPED.read_text())
    data["entries"] = [atlas.nearest(data["entries"], "box", 15.0, atlas.SAME_HEIGHT_CM)]
    path = tmp_path / "atlas.json"
    path.write_text(json.dumps(data, indent=1) + "\n")
    before = path.read_bytes()
    for bad in (["--joint-offset-deg", "6"], ["--joint-offset-deg", "0.5", "--annotate"]):
        assert recheck_atlas.main(["--atlas", str(path), *bad]) == 2
    assert "--joint-offset-deg" in capsys.readouterr().err and path.read_bytes() == before
    seen, real = [], verification.verify

    def verify(scene, config, *args, **kw):
        seen.append(config.variation.joint_offset_max_deg)
        return real(scene, config, *args, **kw)

    monkeypatch.setattr(verification, "verify", verify)
    recheck_atlas.main(["--atlas", str(path), "--fresh-worlds", "1", "--joint-offset-deg", "0.5"])
    assert seen == [0.5, 0.5, 0.5]
    assert "box 15 cm" in capsys.readouterr().err


def test_recheck_atlas_annotates_the_file_it_was_given(tmp_path):
    """``--annotate`` writes the ``--atlas`` file itself, whatever its name; an atlas.json
    beside it (a copy kept next to another atlas) is left as it was."""
    import json

    import recheck_atlas
    from nao_mjx import atlas

    data = json.loads(atlas.SHIPPED.read_text())
    entry = atlas.nearest(data["entries"], "box", 15.0, atlas.SAME_HEIGHT_CM)
    data["entries"] = [{k: v for k, v in entry.items() if not k.startswith("third_check")}]
    copy, beside = tmp_path / "candidate.json", tmp_path / "atlas.json"
    copy.write_text(json.dumps(data, indent=1) + "\n")
    beside.write_text("{}\n")
    assert recheck_atlas.main(["--atlas", str(copy), "--fresh-worlds", "1", "--annotate"]) == 0
    written = json.loads(copy.read_text())["entries"][0]
    assert written["third_check_worlds"] == [2, 2] and beside.read_text() == "{}\n"


def test_share_of_results_screens_f1_results_and_skips_the_rest(tmp_path, monkeypatch, capsys):
    """A run that verified F = 1 gets a row (here the main command's ball 18.5 cm seed 5
    result, and the atlas's F = 1 entry at 18.375 cm, set down 3 cm ahead too: both hold
    every world of a 3-world screen); one below F = 1 is skipped; nothing to screen is an
    error."""
    import json

    import share_of_results
    from nao_mjx import shares

    monkeypatch.setattr(shares, "SHARE_WORLDS", 2)
    logs = Path(__file__).resolve().parents[1] / "benchmarks" / "logs"
    result = json.loads((logs / "result_ball185_seed5_2026-12-22.json").read_text())
    held, fell = tmp_path / "held", tmp_path / "fell"
    for d, f in ((held, 1.0), (fell, 0.8)):
        d.mkdir()
        r = {**result, "verification": {**result["verification"], "verified_fitness": f}}
        (d / "result.json").write_text(json.dumps(r))
        (d / "config.toml").write_text("[fitness]\nseat_offset_x_m = 0.03\n")
    csv_path, worlds_path = tmp_path / "rows.csv", tmp_path / "worlds.csv"
    assert share_of_results.main([str(held), str(fell), "--entry", "ball:18.375",
                                  "--csv", str(csv_path), "--per-world", str(worlds_path)]) == 0
    rows = csv_path.read_text().splitlines()
    assert len(rows) == 3 and all(r.endswith(",3,3," + r.split(",")[-1]) for r in rows[1:])
    import csv

    worlds = list(csv.DictReader(worlds_path.open()))  # 2 poses x (nominal + 2 worlds)
    assert [(w["world"], w["holds"]) for w in worlds] == [(str(i), "1") for i in range(3)] * 2
    nominal = {k: float(v) for k, v in worlds[0].items() if k not in ("pose", "world", "holds")}
    assert nominal == {**{k: 1.0 for k in nominal}, "hips_dx_m": 0.0, "hips_dy_m": 0.0}
    assert worlds[1]["object_friction"] == worlds[4]["object_friction"] != "1.0"
    assert "verified F 0.8, skipped" in capsys.readouterr().err
    assert share_of_results.main([str(fell)]) == 2
    assert "no run there verified F = 1" in capsys.readouterr().err
    assert share_of_results.main([str(tmp_path / "nothing")]) == 2
    assert capsys.readouterr().err.startswith("error:")
    assert share_of_results.main([str(held), "--impratio", "0"]) == 2
    assert "--impratio must be > 0" in capsys.readouterr().err


def test_results_of_log_turns_verified_rows_into_run_folders(tmp_path, capsys):
    """A bench_search row that verified F = 1 becomes a run folder ``--start`` and the screen
    read: the pose as logged (radians), its seat and placement. An older row (degrees to
    0.01°, an ankle rounded past its limit) needs ``--atlas-start`` and then carries the
    atlas start's placement, within the joint limits; a row below F = 1 is skipped; nothing
    is written where any row or folder is wrong."""
    import json

    import results_of_log
    from nao_mjx import config as config_lib
    from nao_mjx import genome as genome_lib
    from nao_mjx import results

    logs = Path(__file__).resolve().parents[1] / "benchmarks" / "logs"
    pose = results.read_pose_file(logs / "result_ball185_seed5_2026-12-22.json")
    deg = [round(float(np.rad2deg(g)), 2) for g in pose]
    ankle = genome_lib.GENE_NAMES.index("LAnklePitch")
    deg[ankle] = round(float(np.rad2deg(genome_lib.UPPER[ankle])) + 0.004, 2)  # rounded past
    base = {"object": "ball", "height_cm": 18.75, "seed": 0, "variant": "main"}
    new = {**base, "verified_F": 1.0, "best_genome_rad": [float(g) for g in pose],
           "seat_height_cm": 18.7011, "seat_offset_x_m": 0.03, "best_genome_deg": deg}
    old = {**base, "seed": 1, "verified_F": 1.0, "best_genome_deg": deg}
    short = {**base, "seed": 2, "verified_F": 0.8, "best_genome_deg": deg}
    log = tmp_path / "runs.jsonl"
    log.write_text("".join(json.dumps(r) + "\n" for r in (new, old, short)))
    out = tmp_path / "out"
    assert results_of_log.main([str(log), "--out", str(out)]) == 2  # the old row: no rad
    assert "--atlas-start" in capsys.readouterr().err and not out.exists()
    assert results_of_log.main([str(log), "--out", str(out), "--atlas-start"]) == 0
    folders = sorted(out.iterdir())
    assert [d.name.split("_")[2] for d in folders] == ["seed0", "seed1"]
    for d in folders:
        genome, obj, seat, height, ahead = results.read_start_file(d / "result.json")
        assert obj == "ball" and height == 18.75 and ahead == pytest.approx(0.03)
        assert config_lib.load_toml(d / "config.toml").fitness.seat_offset_x_m == ahead
        assert np.all(genome <= genome_lib.UPPER + 1e-6)
    seed0 = results.read_start_file(folders[0] / "result.json")
    assert np.allclose(seed0[0], pose, atol=1e-6) and seed0[2] == 18.7011
    assert abs(results.read_start_file(folders[1] / "result.json")[2] - 18.7) < 0.1
    assert results_of_log.main([str(log), "--out", str(out), "--atlas-start"]) == 2
    assert "exists" in capsys.readouterr().err  # never overwritten


def test_bench_heights_rows_kept_folders_and_a_used_keep_folder(tmp_path, monkeypatch, capsys):
    """One row a run from its ``result.json`` (the main command stood in for: the physics is
    the CLI's own tests'), each run's folder kept under ``--keep``, and a ``--keep`` folder
    that already holds a run refused before anything runs."""
    import json
    import subprocess

    import bench_heights

    logs = Path(__file__).resolve().parents[1] / "benchmarks" / "logs"
    result = json.loads((logs / "result_ball185_seed5_2026-12-22.json").read_text())
    ran = []

    def main_command(cmd, **_):
        out = Path(cmd[cmd.index("--out") + 1])
        out.mkdir(parents=True)
        (out / "result.json").write_text(json.dumps(result))
        ran.append(cmd)
        return subprocess.CompletedProcess(cmd, 0, "", "")

    monkeypatch.setattr(bench_heights.subprocess, "run", main_command)
    keep, csv_path = tmp_path / "keep", tmp_path / "rows.csv"
    assert bench_heights.main(["--objects", "ball", "--heights", "18.5:18.625", "--step",
                               "0.125", "--seeds", "0", "1", "--keep", str(keep),
                               "--csv", str(csv_path)]) == 0
    assert sorted(p.name for p in keep.iterdir()) == [
        "ball18.5-0", "ball18.5-1", "ball18.625-0", "ball18.625-1"]
    rows = csv_path.read_text().splitlines()
    assert len(rows) == 5 and rows[1].startswith("ball,18.5,0,")
    assert ["--seed", "1"] == ran[1][ran[1].index("--seed"):ran[1].index("--seed") + 2]
    assert "4/4 runs ended with a verified F = 1" in capsys.readouterr().out
    assert bench_heights.main(["--objects", "ball", "--heights", "18.5", "--keep",
                               str(keep)]) == 2
    assert "--keep needs a fresh folder" in capsys.readouterr().err
    assert len(ran) == 4


def test_joint_offsets_offsets_every_joint_within_its_limits_and_one_hip_motor(tmp_path, capsys):
    """``offset_genome`` moves every gene, the two HipYawPitch hinges by one offset, never past
    a limit; the sigma 0 row is the entry's own pose; the rows say why the failing worlds
    failed."""
    import csv

    import joint_offsets
    from nao_mjx import atlas
    from nao_mjx import genome as genome_lib

    pose = atlas.start_pose(atlas.nearest(atlas.load_atlas(), "box", 15.0, atlas.SAME_HEIGHT_CM))
    moved = joint_offsets.offset_genome(pose, np.deg2rad(1.0), np.random.default_rng(0))
    inside = (pose > genome_lib.LOWER + 0.1) & (pose < genome_lib.UPPER - 0.1)
    assert np.all(moved[inside] != pose[inside]) and np.all(np.abs(moved - pose) < np.deg2rad(6))
    assert moved[genome_lib.L_HIP_YAW_PITCH] == moved[genome_lib.R_HIP_YAW_PITCH]
    far = joint_offsets.offset_genome(pose, 10.0, np.random.default_rng(1))
    assert np.all(far >= genome_lib.LOWER) and np.all(far <= genome_lib.UPPER)
    assert np.any(far == genome_lib.LOWER) and np.any(far == genome_lib.UPPER)
    rows_path = tmp_path / "rows.csv"
    assert joint_offsets.main(["--objects", "box", "--heights", "15", "--sigmas-deg", "20",
                               "--draws", "1", "--worlds", "2", "--csv", str(rows_path)]) == 0
    own, off = list(csv.DictReader(rows_path.open()))
    # box 15 cm holds 101 of 101 fresh worlds (recheck_atlas.py): its own pose holds both
    assert (own["sigma_deg"], own["worlds_holding"], own["worlds"]) == ("0.0", "2", "2")
    assert off["sigma_deg"] == "20.0" and off["worlds_holding"] == "0"  # 20 deg: no pose left
    assert off["failures"].startswith("2 ")
    assert joint_offsets.main(["--objects", "box", "--heights", "12.1"]) == 2
    assert "no F = 1 entry there" in capsys.readouterr().err


def test_joint_offsets_one_joint_moves_that_joint_alone_either_way():
    """``--one-joint``: a row a motor (the HipYawPitch pair as one), each the pose with that
    joint alone off by the offset, up and down, inside its limits (here a stand-in check that
    records what it was asked)."""
    import joint_offsets
    from nao_mjx import atlas
    from nao_mjx import genome as genome_lib

    entry = atlas.nearest(atlas.load_atlas(), "ball", 15.0, atlas.SAME_HEIGHT_CM)
    pose = atlas.start_pose(entry)
    asked = []

    def held(genome):
        asked.append(np.asarray(genome) - pose)
        return (1 if asked[-1].sum() > 0 else 0), ["off the seat"]

    rows = joint_offsets._joint_rows(entry, pose, held, np.deg2rad(1.0), worlds=8)
    assert len(rows) == genome_lib.NUM_GENES - 1 == len(asked) // 2
    assert [r["joint"] for r in rows].count("HipYawPitch") == 1
    assert not {"LHipYawPitch", "RHipYawPitch"} & {r["joint"] for r in rows}
    for moved, row in zip(asked[::2], rows):
        i = genome_lib.GENE_NAMES.index(row["joint"]) if row["joint"] != "HipYawPitch" else (
            genome_lib.L_HIP_YAW_PITCH)
        others = np.delete(moved, [i, genome_lib.R_HIP_YAW_PITCH])
        assert np.all(others == 0) and 0 <= moved[i] <= np.deg2rad(1.0) + 1e-6
    coupled = asked[2 * [r["joint"] for r in rows].index("HipYawPitch")]
    assert coupled[genome_lib.L_HIP_YAW_PITCH] == coupled[genome_lib.R_HIP_YAW_PITCH] != 0
    assert all(p + pose[i] <= genome_lib.UPPER[i] + 1e-6 for d in asked for i, p in enumerate(d))
    assert rows[0]["worlds"] == 16 and rows[0]["failures"].startswith("2 off the seat")


def test_refine_share_keeps_the_parent_unless_a_child_holds_as_many(tmp_path, monkeypatch):
    """One generation over 2 training worlds from the main command's ball 18.5 cm seed 5
    result: the best never holds fewer training worlds than the start, the log has the
    generation and a summary with the fresh-world share, and the refined pose reads back as a
    ``--start`` of that object, height and placement."""
    import json

    import refine_share
    from nao_mjx import results as results_lib
    from nao_mjx import shares

    monkeypatch.setattr(shares, "SHARE_WORLDS", 1)
    logs = Path(__file__).resolve().parents[1] / "benchmarks" / "logs"
    run = tmp_path / "run"
    run.mkdir()
    (run / "result.json").write_text((logs / "result_ball185_seed5_2026-12-22.json").read_text())
    (run / "config.toml").write_text("[fitness]\nseat_offset_x_m = 0.03\n")
    out = tmp_path / "out"
    assert refine_share.main([str(run), "--worlds", "2", "--chunk", "2", "--children", "1",
                              "--generations", "1", "--out", str(out)]) == 0
    lines = [json.loads(line) for line in (out / "refine.jsonl").read_text().splitlines()]
    assert [line.get("generation") for line in lines] == [1, None]
    summary = lines[-1]
    assert summary["training_holds_best"] >= summary["training_holds_start"]
    assert summary["share_best"][1] == 2 and summary["evaluations"] == 2
    _, obj, _, height, ahead = results_lib.read_start_file(out / "best" / "result.json")
    assert (obj, height, ahead) == ("ball", 18.5, 0.03)
    assert refine_share.main([str(run), "--worlds", "1"]) == 2
    assert refine_share.main([str(tmp_path / "nothing")]) == 2


def test_atlas_table_has_a_row_a_height_and_bolds_f1_alone(tmp_path, capsys):
    """``atlas_table.py``: README's table from the shipped atlas, a row for each height of
    either object, F = 1 in bold and nothing else; a missing file is one line and exit 2."""
    import json

    import atlas_table
    from nao_mjx import atlas

    entries = json.loads(atlas.SHIPPED.read_text())["entries"]
    assert atlas_table.main([]) == 0
    rows = capsys.readouterr().out.strip().splitlines()[2:]
    assert len(rows) == len({e["height_cm"] for e in entries})
    for e in entries:
        row = next(r for r in rows if r.startswith(f"| {e['height_cm']:g} "))
        cells = [c.strip() for c in row.split("|")[1:-1]]
        f = cells[1 if e["object"] == "ball" else 4]
        assert f == (f"**{e['verified_fitness']:.1f}**" if e["verified_fitness"] >= 1 - 1e-6
                     else f"{e['verified_fitness']:.1f}")
    assert atlas_table.main(["--atlas", str(tmp_path / "none.json")]) == 2
    assert capsys.readouterr().err.startswith("error: ")


def test_step0_odds_counts_each_policy_as_a_prefix_of_the_checks():
    """``step0_odds.policy_rows``: the entry alone ends a run only where its own check held; one
    ring more where the entry's or a neighbour's did (a start skipped as a pose already
    checked has no check); the seconds are those of the checks each policy runs; heights
    without an entry there are left out."""
    import step0_odds

    def run(seed, checks, here=True):
        return {"object": "ball", "height": 17.25, "seed": seed, "entry_here": here,
                "rings": 1, "offered": [17.25, 17.375, 17.0], "offered_by_ring": [1, 3],
                "checks": [{"place": p, "held": h, "seconds": s} for p, h, s in checks]}

    runs = [run(0, [(0, True, 30.0)]),
            run(1, [(0, False, 5.0), (1, True, 28.0)]),
            run(2, [(0, False, 4.0), (2, True, 27.0)]),  # 17.375 cm's skipped: one pose
            run(3, [(0, False, 6.0), (1, False, 8.0), (2, False, 2.0)]),
            run(4, [(0, True, 1.0)], here=False)]
    (row,) = step0_odds.policy_rows(runs, 1)
    assert row["seeds"] == 4
    assert row["entry alone: ends"] == "1/4" and row["+1 ring: ends"] == "3/4"
    assert row["entry alone: check s (median)"] == 5.5  # of 30, 5, 4, 6
    assert row["+1 ring: check s (median)"] == 30.5  # of 30, 33, 31, 16
    assert "entry, alternates: ends" not in row  # none offered
    # An entry with one alternate after it: a policy of its own between the two.
    second = [{**r, "offered": [17.25, 17.25, 17.375, 17.0], "offered_by_ring": [2, 4],
               "offered_alone": 1} for r in runs]
    second[3]["checks"].append({"place": 3, "held": True, "seconds": 9.0})
    (row,) = step0_odds.policy_rows(second, 1)
    assert row["entry alone: ends"] == "1/4"
    assert row["entry, alternates: ends"] == "2/4"  # seed 1's second start held
    assert row["+1 ring: ends"] == "4/4"


def test_wide_share_model_interval_and_mcnemar():
    """``wide_share``: step 0's odds of a share p are the check's p ** n times the screen's
    binomial tail at the floor, the nominal world counted as held (of 5 worlds at a floor of
    one half: 2 of the 4 held-out ones); the exact McNemar p of 6 against 0 is 2 / 64."""
    import wide_share

    assert wide_share.step0_model(1.0, 16, 48, 0.9) == pytest.approx(1.0)
    assert wide_share.step0_model(0.5, 0, 4, 0.5) == pytest.approx(11 / 16)
    assert wide_share.step0_model(0.5, 3, 4, 0.5) == pytest.approx(11 / 16 / 8)
    odds = [wide_share.step0_model(p, 16, 48, 0.9) for p in (0.9, 0.95, 0.98, 0.995)]
    assert odds == sorted(odds) and odds[2] < 0.98 ** 16
    lo, hi = wide_share.wilson(47, 48)
    assert lo < 47 / 48 < hi <= 1.0
    assert wide_share.wilson(0, 0) == (0.0, 1.0)
    assert wide_share.mcnemar_p(0, 6) == pytest.approx(2 / 64)
    assert wide_share.mcnemar_p(3, 3) == 1.0 and wide_share.mcnemar_p(0, 0) == 1.0


def test_wide_share_pairs_entries_on_one_set_of_worlds(tmp_path, capsys):
    """The same pose in two atlas files is rolled once and compared with itself (no world
    only one holds); a bad case is an error and exit 2."""
    import wide_share

    from nao_mjx import atlas

    csv_path = tmp_path / "rows.csv"
    assert wide_share.main(["--cases", "box:15", "--atlas", str(atlas.SHIPPED),
                            str(atlas.SHIPPED), "--worlds", "1", "--threads", "2",
                            "--csv", str(csv_path)]) == 0
    rows = csv_path.read_text().splitlines()
    assert len(rows) == 3
    second = dict(zip(rows[0].split(","), rows[2].split(",")))
    assert second["same_pose_as"] == str(atlas.SHIPPED)
    assert second["only_first"] == "0" and second["only_this"] == "0"
    assert wide_share.main(["--cases", "box"]) == 2
    assert "error:" in capsys.readouterr().err


def test_placement_odds_counts_the_world_a_start_cannot_be_set_down_in(capsys):
    import placement_odds

    # Ball 16.5 cm's entry is set down 15.3 mm out of the ball in one world of seed 5's
    # first check (the limit is 15 mm: that check failed at once); its second pose is not.
    rows = placement_odds.start_odds("ball", 16.5, seeds=6, checks=1)
    entry, second = rows[0], rows[1]
    assert "second pose" in second["start"] and "second pose" not in entry["start"]
    assert entry["worlds"] == second["worlds"] == 6 * 17
    assert entry["unplaceable"] >= 1 and entry["max_shift_mm"] > 15.0
    assert second["unplaceable"] == 0 and second["max_shift_mm"] < 15.0
    assert placement_odds.main(["--object", "box", "--height", "12", "--seeds", "1",
                                "--checks", "1"]) == 0
    assert "of 17 check worlds" in capsys.readouterr().out
    assert placement_odds.main(["--object", "box", "--height", "12", "--seeds", "0"]) == 2
