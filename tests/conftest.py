"""Shared fixtures: scenes compiled once per session, JAX's persistent compilation cache."""

import os
from pathlib import Path

from nao_mjx import runtime

# Process settings before jax or mujoco start: headless GL (EGL through Mesa needs no GPU), and
# the XLA:CPU flags that keep large vmapped MJX graphs from wedging the thread pool.
os.environ.setdefault("MUJOCO_GL", "egl")
runtime.prepare_xla_env()

import pytest  # noqa: E402

from nao_mjx import scene as scene_lib  # noqa: E402

CACHE_DIR = Path(os.environ.get("NAO_MJX_JAX_CACHE",
                                Path(__file__).resolve().parents[1] / ".cache" / "jax"))


def _short_config():
    import dataclasses

    from nao_mjx.config import Config, VariationConfig

    return dataclasses.replace(Config(), fitness=dataclasses.replace(
        Config().fitness, settle_s=0.2, drive_s=0.5, hold_s=0.2),
        variation=VariationConfig(num_worlds=2))


# A short protocol (one shake cycle, 0.2 s holds, 2 worlds a pose) for the contract tests:
# the same program, fewer steps. The one definition every test module imports.
SHORT = _short_config()


def pytest_configure(config):
    # Persistent cache: a second test session reuses the MJX rollouts compiled by the first.
    runtime.enable_compilation_cache(CACHE_DIR)


def genes(base, **degrees):
    """A copy of genome ``base`` with the named genes set in degrees (Table I names; setting
    LHipYawPitch sets its coupled RHipYawPitch too): gene lookups by name, never by index."""
    import numpy as np

    from nao_mjx import genome as genome_lib

    out = np.array(base, np.float32, copy=True)
    for name, value in degrees.items():
        out[genome_lib.GENE_INDEX[name]] = np.deg2rad(value)
        if name == "LHipYawPitch":
            out[genome_lib.R_HIP_YAW_PITCH] = np.deg2rad(value)
    return out


@pytest.fixture(scope="session")
def box_scene():
    return scene_lib.build_scene("box", 15.0)


@pytest.fixture(scope="session")
def ball_scene():
    return scene_lib.build_scene("ball", 15.0)


@pytest.fixture(scope="session")
def floor_scene():
    return scene_lib.build_scene(None)
