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


def prepare_xla_env() -> None:
    """Add the CPU-safety XLA flags to ``XLA_FLAGS``; call before jax initialises a backend."""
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
