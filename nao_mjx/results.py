"""Host side: a finished run's files (JSON, CSV, TOML, PNG). No JAX in here.

``write_results`` writes into a temporary folder beside ``out`` and moves each file into place
only when all of them exist, so a crash while writing never leaves half a result set.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from nao_mjx import genome as genome_lib
from nao_mjx import nao
from nao_mjx.types import HISTORY_COLUMNS
# NAOqi takes RHipYawPitch from LHipYawPitch (one motor): it is left out of the motion command.
NAOQI_JOINTS = tuple(n for n in nao.JOINT_NAMES if n != nao.COUPLED_JOINT)


def pose_table(joints: np.ndarray) -> dict:
    """{joint name: {"rad": .., "deg": ..}} for the 24 hinges (NAOqi names)."""
    return {name: {"rad": round(float(q), 6), "deg": round(float(np.rad2deg(q)), 3)}
            for name, q in zip(nao.JOINT_NAMES, joints)}


def naoqi_pose(joints: np.ndarray, seconds: float = 3.0) -> dict:
    """Arguments for ``ALMotion.angleInterpolation(names, angleLists, timeLists, True)``."""
    index = {n: i for i, n in enumerate(nao.JOINT_NAMES)}
    return {"names": list(NAOQI_JOINTS),
            "angleLists": [round(float(joints[index[n]]), 6) for n in NAOQI_JOINTS],
            "timeLists": [seconds] * len(NAOQI_JOINTS), "isAbsolute": True,
            "note": "ALMotion.angleInterpolation(names, angleLists, timeLists, isAbsolute); "
                    "radians, seconds; RHipYawPitch follows LHipYawPitch on the robot"}


def history_rows(history: np.ndarray) -> list[dict]:
    """Rows of the filled part of a ``GAState.history`` (NaN rows are generations not run)."""
    rows = []
    for r in np.asarray(history, np.float64):
        if not np.isfinite(r[0]):
            break
        row = dict(zip(HISTORY_COLUMNS, r.tolist()))
        rows.append({k: int(v) if k in ("generation", "evaluations") else v
                     for k, v in row.items()})
    return rows


def toml_text(config: dict) -> str:
    """A resolved config (nested dict of scalars) as TOML."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, float):
            return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else
                                                     ("inf" if v > 0 else "-inf"))
        return str(v)

    lines = []
    for section, fields in config.items():
        lines.append(f"[{section}]")
        lines += [f"{k} = {value(v)}" for k, v in fields.items()]
        lines.append("")
    return "\n".join(lines)


def plot_fitness(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gens = [r["generation"] for r in rows]
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=100)
    ax.plot(gens, [r["best_ever"] for r in rows], "-", label="best ever", color="tab:green",
            linewidth=3, alpha=0.5)
    ax.plot(gens, [r["best"] for r in rows], "o-", label="best of G_t", color="tab:blue")
    ax.plot(gens, [r["mean"] for r in rows], "s-", label="mean of G_t", color="tab:orange")
    ax.plot(gens, [r["min"] for r in rows], ":", label="min of G_t", color="tab:gray")
    ax.set_xlabel("generation")
    ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    ax.set_ylabel("fitness F (levels survived / 5)")
    ax.set_ylim(-0.05, 1.05)
    ax.set_yticks([0, 0.2, 0.4, 0.6, 0.8, 1.0])
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_results(out: Path, result: dict, rows: list[dict], config: dict, joints: np.ndarray,
                  render=None) -> list[str]:
    """Write every output file of a run into ``out`` (all or nothing). Returns the names.

    Args:
      result: the ``result.json`` content.
      rows: ``history_rows``.
      config: the resolved config as a nested dict.
      joints: ``f64[24]`` best pose.
      render: ``render(path)`` draws ``best_pose.png``; skipped (and said so in result.json)
        when None or when it raises.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".writing-", dir=out))
    try:
        with open(tmp / "history.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=HISTORY_COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
        (tmp / "config.toml").write_text(toml_text(config))
        (tmp / "naoqi_pose.json").write_text(json.dumps(naoqi_pose(joints), indent=2) + "\n")
        plot_fitness(rows, tmp / "fitness.png",
                     f"{result['object']} {result['true_height_cm']:g} cm, "
                     f"preset {result['preset']}, seed {result['seed']}")
        if render is not None:
            try:
                import warnings

                with warnings.catch_warnings():  # GLFW's "no DISPLAY" where no EGL loads
                    warnings.simplefilter("ignore")
                    render(tmp / "best_pose.png")
            except OSError:
                raise  # a full or read-only disk is a fault of the run's folder, not of GL
            except Exception as err:  # noqa: BLE001 - a missing GL stack must not lose a run
                result = {**result, "best_pose_png": f"not rendered: {err}"}
        (tmp / "result.json").write_text(json.dumps(result, indent=2) + "\n")
        names = sorted(p.name for p in tmp.iterdir())
        for name in names:
            os.replace(tmp / name, out / name)
        return names
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def best_pose_result(genome: np.ndarray, head_rad) -> np.ndarray:
    """``f64[24]`` hinge angles of a genome with the head held as in the fitness."""
    return genome_lib.genome_to_joints(np.asarray(genome, np.float64), head_rad)


def verification_line(v: dict) -> str:
    """One line on the MuJoCo C verification of a result."""
    nominal = v["nominal"]
    if v["reported_fitness"] <= 0.0:
        return "nothing to verify (F = 0)"
    held = f"{v['held_out_survived']}/{v['held_out_worlds']} held-out worlds"
    end = ("seated at rest after a %g s hold" % v["final_hold_s"]
           if nominal["seated_at_rest_at_end"] else
           f"first failure: {nominal['first_failure']} at {nominal['first_failure_time_s']} s")
    return (f"{'verified' if v['verified'] else 'NOT verified'}: nominal F "
            f"{nominal['fitness']:.1f}, {held} reach F {v['reported_fitness']:.1f}; {end}")


def run_result(spec: dict, obj: str, found, state, config, verification: dict,
               timings: dict, *, wall_s: float, device: str, engine_detail: str,
               device_count: int, process_count: int, resumed: bool) -> dict:
    """The ``result.json`` content of a finished run.

    Args:
      spec: ``evolve.RunSpec._asdict()``; found: the ``Discovery``; state: the final
        ``GAState`` (host numpy); verification: ``mujoco_c.verify`` (without the picture).
    """
    import sys

    import jax
    import jaxlib
    import mujoco

    from nao_mjx import protocol

    best = np.asarray(state.best_genome)
    joints = best_pose_result(best, (config.fitness.head_yaw_rad, config.fitness.head_pitch_rad))
    survived = np.asarray(state.best_survived).astype(bool).tolist()
    return {
        "object": obj, "true_height_cm": spec["height_cm"],
        "discovered_height_cm": round(found.height_cm, 4),
        "discovery_error_mm": round(10 * found.error_cm, 3),
        "best_fitness": float(state.best_fitness),
        "levels_survived": survived,
        "verification": verification,
        # Best poses that reached the target but failed their check (the search went on).
        "rejected_by_verification": int(state.rejected),
        "best_pose": pose_table(joints),
        "generations": int(state.generation), "config_generations": config.ga.generations,
        "evaluations": int(state.evaluations),
        "reached_target": bool(float(state.best_fitness) >= config.ga.target_fitness),
        "seed": spec["seed"], "preset": spec["preset"], "strategy": config.ga.strategy,
        "engine": spec["engine"], "engine_detail": engine_detail,
        "placement_checks": int(state.placement_checks),
        "worlds_per_pose": config.variation.num_worlds,
        "steps_per_world": protocol.make_schedule(config.physics.timestep_s,
                                                  config.fitness).total_steps,
        "device": device, "device_count": device_count, "process_count": process_count,
        "versions": {"jax": jax.__version__, "jaxlib": jaxlib.__version__,
                     "mujoco": mujoco.__version__, "python": sys.version.split()[0]},
        "wall_time_s": round(wall_s, 2), "ga_time_s": round(timings["generations"], 2),
        # Where the wall time went (compiles included in the phase that first runs them).
        "timings_s": {k: round(v, 2) for k, v in timings.items()},
        "resumed": resumed,
    }


def summary_table(result: dict, names: list[str], out: Path):
    """The rich summary table printed at the end of a run."""
    from rich.table import Table

    table = Table(title=f"nao_mjx: {result['object']} {result['true_height_cm']:g} cm",
                  show_header=False)
    levels = "".join("✓" if s else "✗" for s in result["levels_survived"])
    table.add_row("discovered height", f"{result['discovered_height_cm']:.2f} cm "
                                       f"(error {result['discovery_error_mm']:+.2f} mm)")
    table.add_row("best fitness", f"{result['best_fitness']:.1f} (levels {levels}, "
                                  f"{result['worlds_per_pose']} worlds a pose)")
    rejected = result["rejected_by_verification"]
    table.add_row("MuJoCo C check", verification_line(result["verification"])
                  + (f" ({rejected} earlier F = 1 pose{'s' * (rejected > 1)} rejected)"
                     if rejected else ""))
    table.add_row("generations", f"{result['generations']} of {result['config_generations']}"
                                 f"{' (F = 1 reached)' if result['reached_target'] else ''}")
    table.add_row("evaluations", f"{result['evaluations']:,}")
    table.add_row("preset / strategy / seed",
                  f"{result['preset']} / {result['strategy']} / {result['seed']}")
    table.add_row("fitness engine", result["engine_detail"])
    table.add_row("wall time", f"{result['wall_time_s']:.1f} s (GA {result['ga_time_s']:.1f} s)")
    table.add_row("results", f"{out}/ ({', '.join(names)})")
    return table
