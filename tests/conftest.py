"""Shared fixtures: scenes compiled once per session, JAX's persistent compilation cache."""

import os
from pathlib import Path

# Headless GL must be chosen before mujoco is first imported (EGL through Mesa needs no GPU).
os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import pytest  # noqa: E402

from nao_mjx import scene as scene_lib  # noqa: E402

CACHE_DIR = Path(os.environ.get("NAO_MJX_JAX_CACHE",
                                Path(__file__).resolve().parents[1] / ".cache" / "jax"))


def pytest_configure(config):
    # Persistent cache: a second test session reuses the MJX rollouts compiled by the first.
    CACHE_DIR.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(CACHE_DIR))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


@pytest.fixture(scope="session")
def box_scene():
    return scene_lib.build_scene("box", 15.0)


@pytest.fixture(scope="session")
def ball_scene():
    return scene_lib.build_scene("ball", 15.0)


@pytest.fixture(scope="session")
def floor_scene():
    return scene_lib.build_scene(None)
