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
