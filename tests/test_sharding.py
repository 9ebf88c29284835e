"""The population sharded over 4 virtual CPU devices (a fresh process: XLA_FLAGS must be set
before JAX starts)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import CACHE_DIR


@pytest.mark.slow
def test_one_and_four_devices_agree_and_checkpoint_restores_on_one():
    script = Path(__file__).resolve().parent / "sharded_ga_check.py"
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    proc = subprocess.run([sys.executable, str(script), str(CACHE_DIR)], capture_output=True,
                          text=True, env=env, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["devices"] == 4
    assert out["same"], "GA state differs between 1 device and a 4-device mesh"
    assert out["restores_on_one"]


def test_mesh_sizes():
    from nao_mjx import sharding

    mesh = sharding.population_mesh()
    assert mesh.axis_names == ("pop",) and mesh.devices.size >= 1
    with pytest.raises(ValueError, match="available"):
        sharding.population_mesh(10_000)
