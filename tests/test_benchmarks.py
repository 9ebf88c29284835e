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
