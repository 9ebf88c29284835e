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


def pytest_configure(config):
    # Persistent cache: a second test session reuses the MJX rollouts compiled by the first.
    runtime.enable_compilation_cache(CACHE_DIR)


@pytest.fixture(scope="session")
def box_scene():
    return scene_lib.build_scene("box", 15.0)


@pytest.fixture(scope="session")
def ball_scene():
    return scene_lib.build_scene("ball", 15.0)


@pytest.fixture(scope="session")
def floor_scene():
    return scene_lib.build_scene(None)
