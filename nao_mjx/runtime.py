"""Process-level runtime settings, for entry points only (CLI, benchmarks, test conftest).

Library modules never call these at import: XLA flags and caches belong to the process.
"""

from __future__ import annotations

import os
from pathlib import Path

# XLA:CPU's multi-threaded Eigen pool can wedge (every thread parked, the caller waiting
# forever) on the large vmapped MJX graphs of this project; seen here with jax 0.10.2 on the
# 2-core machine. Single-threaded Eigen avoids it. It is a CPU-only flag: GPUs ignore it.
CPU_SAFE_XLA_FLAGS = ("--xla_cpu_multi_thread_eigen=false",)


# Pass the arrays a jitted function closes over as arguments of its compiled program instead
# of writing them into its text (JAX's simplified constants; not yet JAX's default in 0.10,
# read when jax is imported). Why: MJX's programs close over the scene's model, whose object
# size and place change with the height, so without it every height is another program and
# another compile (NOTES, "One compile for every height"); with it the programs of one object
# are one text, and the persistent cache serves every height.
HOIST_CONSTANTS = ("JAX_USE_SIMPLIFIED_JAXPR_CONSTANTS", "True")


def prepare_xla_env() -> None:
    """Add the CPU-safety XLA flags to ``XLA_FLAGS`` and hoist constants (``HOIST_CONSTANTS``,
    unless set); call before jax is imported."""
    os.environ.setdefault(*HOIST_CONSTANTS)
    flags = os.environ.get("XLA_FLAGS", "")
    for flag in CPU_SAFE_XLA_FLAGS:
        if flag.split("=")[0] not in flags:
            flags = f"{flags} {flag}".strip()
    os.environ["XLA_FLAGS"] = flags


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path:
    """Turn on JAX's persistent compilation cache (default ``~/.cache/nao_mjx/jax``)."""
    import jax

    path = Path(path or os.environ.get("NAO_MJX_JAX_CACHE",
                                       Path.home() / ".cache" / "nao_mjx" / "jax"))
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


# Headless GL back ends, in the order tried when MUJOCO_GL is unset and no display is set:
# EGL (Mesa's on a CPU, the driver's on a GPU), then OSMesa (software).
HEADLESS_GL = (("egl", ("libEGL.so.1", "libEGL.so")), ("osmesa", ("libOSMesa.so.8",
                                                                  "libOSMesa.so")))


def default_gl_backend() -> str | None:
    """Pick ``MUJOCO_GL`` when it is unset: with no ``DISPLAY``, the first headless back end
    whose library loads (EGL, then OSMesa); call before mujoco is imported. Where none loads it
    stays unset: MuJoCo then imports fine and only rendering fails, which callers report
    instead of crashing."""
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        import ctypes

        for backend, names in HEADLESS_GL:
            for name in names:
                try:
                    ctypes.CDLL(name)
                except OSError:
                    continue
                os.environ["MUJOCO_GL"] = backend
                return backend
    return os.environ.get("MUJOCO_GL")


def local_device():
    """The device host-built arrays go to: ``jax_default_device`` when set, else this
    process's first device. (MJX's ``put_model``/``make_data`` pick global device 0, which
    another process owns in a multi-process run.)"""
    import jax

    device = jax.config.jax_default_device
    if isinstance(device, str):
        return jax.local_devices(backend=device)[0]
    return device if device is not None else jax.local_devices()[0]


def quiet_library_logs() -> None:
    """Silence absl's ERROR lines (orbax logs each unreadable file before raising, and the CLI
    reports the error in one line of its own)."""
    import logging

    logging.getLogger("absl").setLevel(logging.CRITICAL)
