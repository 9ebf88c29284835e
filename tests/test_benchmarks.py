"""Benchmarks stay importable and runnable (tiny sizes; speed is never asserted here)."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_fitness  # noqa: E402


@pytest.mark.slow
def test_bench_fitness_smoke():
    rows = bench_fitness.run_benchmark("box", 15.0, pops=(6,), repeats=1)
    (row,) = rows
    for key in ("device", "jax", "mujoco", "compile_s", "steady_s", "poses_per_s",
                "steps_per_s", "bare_steps_per_s", "fitness_over_bare"):
        assert key in row, key
    assert row["worlds"] == 36 and row["steps_per_s"] > 0 and row["bare_steps_per_s"] > 0


def test_mujoco_c_ladder_matches_the_reference_evaluator():
    """The all-cores MuJoCo C ladder scores like nao_mjx.reference (same protocol)."""
    import bench_mujoco_c

    from nao_mjx import genome as genome_lib
    from nao_mjx import reference
    from nao_mjx import scene as scene_lib
    from nao_mjx.config import FitnessConfig

    cfg = FitnessConfig()
    for obj in ("box", "ball"):
        scene = scene_lib.build_scene(obj, 15.0)
        genomes = bench_mujoco_c._random_genomes(5, 3, cfg.sitting_delta_deg)
        genomes[0] = genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG)
        fitness, timing = bench_mujoco_c.ladder_in_c(scene, genomes, cfg, nthread=2)
        expected, _ = reference.evaluate(scene, genomes, cfg)
        assert fitness.tolist() == expected.tolist()
        assert timing["worlds"] == 30 and timing["rollout_s"] > 0
    rows = bench_mujoco_c.run_benchmark("box", 15.0, pops=(2,), nthread=2)
    assert rows[0]["steps_per_s"] > 0 and rows[0]["nthread"] == 2


def test_physics_sweep_c_side_fixed_poses_and_rows():
    """The sweep's fixed pose set is placeable and the same on every call; the C side scores
    it under each variant (MuJoCo C only: MJX's side is the GPU's job)."""
    import numpy as np
    import sweep_physics

    rows, scores = sweep_physics.run_benchmark("box", 15.0, n_poses=3,
                                               variants=("base", "ls8"), mjx=False, c=True,
                                               c_variants=True)
    assert [r["variant"] for r in rows] == ["base", "ls8"]
    assert rows[1]["ls_iterations"] == 8 and rows[0]["ls_iterations"] == 4
    assert scores["poses"].shape == (3, 22)
    assert scores["c:base"].shape == scores["c:ls8"].shape == (3,)
    assert rows[1]["c_differ_vs_c_base"] == int(np.sum(scores["c:ls8"] != scores["c:base"]))
    again, _ = sweep_physics.run_benchmark("box", 15.0, n_poses=3, variants=("base",),
                                           mjx=False, c=True)
    assert again[0]["c_mean_F"] == rows[0]["c_mean_F"]
    from nao_mjx import reference, scene as scene_lib
    from nao_mjx.config import FitnessConfig

    scene = scene_lib.build_scene("box", 15.0)
    for genome in scores["poses"]:
        _, info = reference.place(scene, FitnessConfig(), genome)
        assert info["is_sitting"] and info["placed"]
    assert np.array_equal(sweep_physics.fixed_poses(scene, FitnessConfig(), 3), scores["poses"])
