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
import tomli_w

from nao_mjx import genome as genome_lib
from nao_mjx import nao, summary
from nao_mjx.types import HISTORY_COLUMNS
# NAOqi takes RHipYawPitch from LHipYawPitch (one motor): it is left out of the motion command.
NAOQI_JOINTS = tuple(n for n in nao.JOINT_NAMES if n != nao.COUPLED_JOINT)


def pose_table(joints: np.ndarray) -> dict:
    """{joint name: {"rad": .., "deg": ..}} for the 24 hinges (NAOqi names)."""
    return {name: {"rad": round(float(q), 6), "deg": round(float(np.rad2deg(q)), 3)}
            for name, q in zip(nao.JOINT_NAMES, joints)}


def genome_of_pose_table(table: dict) -> np.ndarray:
    """``f32[22]`` genome of a ``pose_table`` (``result.json``'s ``best_pose``): every gene's
    joint must be there with a finite angle in radians (ValueError otherwise)."""
    genome = np.empty(genome_lib.NUM_GENES, np.float32)
    for i, name in enumerate(genome_lib.GENE_NAMES):
        entry = table.get(name) if isinstance(table, dict) else None
        q = entry.get("rad") if isinstance(entry, dict) else None
        if isinstance(q, bool) or not isinstance(q, (int, float)) or not math.isfinite(q):
            raise ValueError(f"pose: {name} has no finite angle in radians")
        genome[i] = q
    return genome


def read_pose_file(path) -> np.ndarray:
    """The pose (``f32[22]`` genome) of a ``result.json`` (its ``best_pose``), checked: a small
    regular JSON file, every gene's angle finite and inside its joint limits, HipYawPitch
    coupled. ValueError (one line) otherwise."""
    return read_start_file(path)[0]


def read_start_file(path) -> tuple[np.ndarray, str | None, float | None, float | None,
                                   float | None]:
    """(pose ``f32[22]``, object, seat height [cm] it was found at, object height [cm],
    placement [m]) of a ``result.json``: ``read_pose_file``'s checked pose and where the run
    found it (``object``, ``discovered_height_cm``, ``true_height_cm``, ``seat_offset_x_m``;
    None where missing; ValueError for a placement out of range)."""
    import stat

    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise ValueError(f"{path} is not a regular file")
        with open(path, "rb") as f:
            raw = f.read((1 << 20) + 1)
    except OSError as err:
        raise ValueError(f"cannot read {path}: {err.strerror or err}") from None
    if len(raw) > 1 << 20:
        raise ValueError(f"{path} is larger than 1 MiB")
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise ValueError(f"{path} is not a JSON result") from None
    if not isinstance(data, dict) or "best_pose" not in data:
        raise ValueError(f"{path} holds no best_pose (a run's result.json has one)")
    genome = genome_of_pose_table(data["best_pose"])
    slack = 1e-6
    outside = [genome_lib.GENE_NAMES[i] for i in np.flatnonzero(
        (genome < genome_lib.LOWER - slack) | (genome > genome_lib.UPPER + slack))]
    if outside:
        raise ValueError(f"{path}: {', '.join(outside[:3])} outside the joint limits")
    if abs(genome[genome_lib.L_HIP_YAW_PITCH] - genome[genome_lib.R_HIP_YAW_PITCH]) > slack:
        raise ValueError(f"{path}: RHipYawPitch differs from LHipYawPitch (one motor)")

    def number(key):
        v = data.get(key)
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        return float(v) if ok else None

    from nao_mjx import placement

    obj = data.get("object") if isinstance(data.get("object"), str) else None
    try:
        ahead = placement.of(data) if placement.KEY in data else None
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None
    return genome, obj, number("discovered_height_cm"), number("true_height_cm"), ahead


def naoqi_pose(joints: np.ndarray, seconds: float = 3.0, placement: str | None = None) -> dict:
    """Arguments for ``ALMotion.angleInterpolation(names, angleLists, timeLists, True)``, and
    where the pose was checked set down (``placement.words``), where given."""
    index = {n: i for i, n in enumerate(nao.JOINT_NAMES)}
    return {**({"placement": placement} if placement else {}), "names": list(NAOQI_JOINTS),
            "angleLists": [round(float(joints[index[n]]), 6) for n in NAOQI_JOINTS],
            "timeLists": [seconds] * len(NAOQI_JOINTS), "isAbsolute": True,
            "note": "ALMotion.angleInterpolation(names, angleLists, timeLists, isAbsolute); "
                    "radians, seconds; RHipYawPitch follows LHipYawPitch on the robot"}


def history_rows(history: np.ndarray) -> list[dict]:
    """Rows of a history ``[generations, HISTORY_COLUMNS]`` (``loop.Record.history``; a NaN
    row ends it)."""
    rows = []
    for r in np.asarray(history, np.float64):
        if not np.isfinite(r[0]):
            break
        row = dict(zip(HISTORY_COLUMNS, r.tolist()))
        rows.append({k: int(v) if k in ("generation", "evaluations") else v
                     for k, v in row.items()})
    return rows


def plot_fitness(rows: list[dict], path: Path, title: str, checks=(),
                 num_levels: int = 6) -> None:
    """``fitness.png``: the search's F per generation (best of G_t, mean, the best the search
    holds) and every MuJoCo C check (what the pose claimed, what held everywhere), with the
    best verified F so far as a step line. The legend sits outside the data."""
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gens = [r["generation"] for r in rows]
    fig, ax = plt.subplots(figsize=(7.6, 3.8), dpi=100)
    if rows:
        ax.plot(gens, [r["best"] for r in rows], "o-", label="best of G_t (search)",
                color="tab:blue", markersize=4)
        ax.plot(gens, [r["mean"] for r in rows], "s-", label="mean of G_t",
                color="tab:orange", markersize=3)
        ax.plot(gens, [r["best_ever"] for r in rows], "-", label="best kept by the search",
                color="tab:blue", linewidth=3, alpha=0.3)
    else:  # the starting pose held at step 0
        ax.set_xlim(-0.5, 1.5)
        ax.text(0.5, 0.5, "no generation ran:\nthe starting pose held its check",
                transform=ax.transAxes, ha="center", va="center", color="0.4")
    if len(checks):
        g, claimed, held = (np.array(c, float) for c in zip(*checks))
        ax.vlines(g, held, claimed, color="tab:red", alpha=0.5, linewidth=1)
        ax.plot(g, claimed, "v", color="tab:red", markerfacecolor="none",
                label="checked: claimed F")
        ax.plot(g, held, "o", color="tab:green", label="checked: held everywhere")
        best = np.maximum.accumulate(held)
        last = max(gens[-1] if gens else g[-1], g[-1])
        ax.step(np.append(g, last), np.append(best, best[-1]), where="post",
                color="tab:green", linewidth=2, label="best verified F")
    ax.set_xlabel("generation")
    ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    ax.set_ylabel(f"fitness F (levels survived / {num_levels - 1})")
    ax.set_ylim(-0.05, 1.05)
    ax.set_yticks(np.linspace(0.0, 1.0, num_levels))
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:  # (nothing to label: no generation, no check)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_results(out: Path, result: dict, rows: list[dict], config: dict, joints: np.ndarray,
                  render=None, checks=(), film=None) -> list[str]:
    """Write every output file of a run into ``out`` (all or nothing). Returns the names.

    Args:
      result: the ``result.json`` content.
      rows: ``history_rows``.
      config: the resolved config as a nested dict.
      joints: ``f64[24]`` best pose.
      render: ``render(path)`` draws ``best_pose.png``; skipped (and said so in result.json)
        when None or when it raises.
      checks: the loop's ``Record.log`` (generation, claimed F, verified F) for the plot.
      film: ``film(mp4, gif)`` writes ``best_pose.mp4`` and ``best_pose.gif`` (the check,
        filmed); skipped (and said so in result.json) when None or when it raises.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".writing-", dir=out))
    try:
        with open(tmp / "history.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=HISTORY_COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
        (tmp / "config.toml").write_text(tomli_w.dumps(config))
        (tmp / "naoqi_pose.json").write_text(
            json.dumps(naoqi_pose(joints, placement=result.get("placement")), indent=2) + "\n")
        plot_fitness(rows, tmp / "fitness.png",
                     f"{result['object']} {result['true_height_cm']:g} cm, "
                     f"preset {result['preset']}, seed {result['seed']}", checks,
                     int(config["fitness"]["num_levels"]))
        result = _pictures(tmp, result, render, film)
        (tmp / "result.json").write_text(json.dumps(result, indent=2) + "\n")
        names = sorted(p.name for p in tmp.iterdir())
        for name in names:
            os.replace(tmp / name, out / name)
        return names
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _pictures(tmp: Path, result: dict, render, film) -> dict:
    """``best_pose.png`` (``render``) and the film (``film``) into ``tmp``; ``result`` with a
    note of each that could not be made (no GL, no encoder: the run stays). A full or
    read-only disk is a fault of the run's folder and raises."""
    import warnings

    if render is not None:
        try:
            with warnings.catch_warnings():  # GLFW's "no DISPLAY" where no EGL loads
                warnings.simplefilter("ignore")
                render(tmp / "best_pose.png")
        except OSError:
            raise
        except Exception as err:  # noqa: BLE001 - a missing GL stack must not lose a run
            result = {**result, "best_pose_png": f"not rendered: {err}"}
    if film is not None:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                film(tmp / "best_pose.mp4", tmp / "best_pose.gif")
        except OSError as err:
            if err.errno is not None:
                raise
            result = {**result, "best_pose_mp4": f"not filmed: {err}"}
        except Exception as err:  # noqa: BLE001 - no GL or no encoder: the run stays
            for name in ("best_pose.mp4", "best_pose.gif"):
                (tmp / name).unlink(missing_ok=True)
            result = {**result, "best_pose_mp4": f"not filmed: {str(err).splitlines()[0]}"}
    return result


def best_pose_result(genome: np.ndarray, head_rad) -> np.ndarray:
    """``f64[24]`` hinge angles of a genome with the head held as in the fitness."""
    return genome_lib.genome_to_joints(np.asarray(genome, np.float64), head_rad)


def versions() -> dict:
    """The versions a result was computed with."""
    import sys

    import jax
    import jaxlib
    import mujoco

    return {"jax": jax.__version__, "jaxlib": jaxlib.__version__,
            "mujoco": mujoco.__version__, "python": sys.version.split()[0]}


def _search_counts(state) -> dict:
    """The search's counts in ``result.json``: None and 0 where no search ran (the starting
    pose held at step 0)."""
    none = state is None
    return {"search_best_fitness": None if none else float(state.best_fitness),
            "generations": 0 if none else int(state.generation),
            "evaluations": 0 if none else int(state.evaluations),
            "placement_checks": 0 if none else int(state.placement_checks)}


def _pose_of_run(scene, genome, joints, config, seat_height_cm: float) -> dict:
    """The result's pose (``best_pose``) and how deep two of its limbs lie inside each other
    (``limb_overlap_mm`` [mm], 0: apart; ``c_placement.limb_overlap_mm``: the simulation has
    no self-collision to see it), on the run's ``scene``."""
    from nao_mjx import c_placement

    return {"best_pose": pose_table(joints),
            "limb_overlap_mm": c_placement.limb_overlap_mm(scene, genome, config.fitness,
                                                           seat_height_cm)}


def run_result(spec: dict, obj: str, found, state, record, reason: str, config,
               timings: dict, *, scene, wall_s: float, device: str, engine_detail: str,
               device_count: int, process_count: int, resumed: bool,
               started_from: str | None = None) -> dict:
    """The ``result.json`` content of a finished run: the best checked pose.

    Args:
      spec: ``evolve.RunSpec._asdict()``; scene, found: the run's ``Scene``, ``Discovery``;
        state: the final ``GAState`` (host numpy; None where no search ran); record: the
        ``loop.Record`` (``record.best`` is the result); reason: one of ``loop.STOP_REASONS``.
    """
    from nao_mjx import placement, protocol

    best = record.best
    genome = np.asarray(best["genome"], np.float32)
    joints = best_pose_result(genome, (config.fitness.head_yaw_rad,
                                       config.fitness.head_pitch_rad))
    verification = {k: v for k, v in best["verification"].items() if k != "picture_qpos"}
    return {
        "object": obj, "true_height_cm": spec["height_cm"],
        "discovered_height_cm": float(found.height_cm),  # unrounded: its checks' seat
        "discovery_error_mm": round(10 * found.error_cm, 3),
        # Where the robot was set down in every rollout and check (part of the pose).
        placement.KEY: config.fitness.seat_offset_x_m,
        "placement": placement.words(obj, config.fitness.seat_offset_x_m),
        # The result: the best pose the MuJoCo C check saw hold (what holds everywhere is
        # verification.verified_fitness); its F in the search's K worlds and levels there.
        "best_fitness": best["fitness"],
        "levels_survived": best["survived"],
        "verification": verification,
        "holds": summary.holds_line(verification, obj, config.fitness),
        "found_at_generation": best["generation"],
        # The starting pose itself (checked first, before the search drew anything).
        "result_is_start_pose": bool(best.get("start")),
        "stop_reason": reason,
        "checks": record.checks,
        # Checked poses that held less than they claimed (the search kept them at what held).
        "rejected_by_verification": record.rejected,
        **_pose_of_run(scene, genome, joints, config, found.height_cm),
        **_search_counts(state),
        "config_generations": config.ga.generations, "time_budget_min": config.ga.time_budget_min,
        "reached_target": bool(verification["verified_fitness"]
                               >= config.ga.target_fitness - 1e-6),
        "seed": spec["seed"], "preset": spec["preset"], "strategy": config.ga.strategy,
        "engine": spec["engine"], "engine_detail": engine_detail,
        "worlds_per_pose": config.variation.num_worlds,  # and each joint's offset there [deg]
        "joint_offset_max_deg": config.variation.joint_offset_max_deg,
        "steps_per_world": protocol.make_schedule(config.physics.timestep_s,
                                                  config.fitness).total_steps,
        "device": device, "device_count": device_count, "process_count": process_count,
        "versions": versions(),
        "wall_time_s": round(wall_s, 2), "search_time_s": round(timings["search"], 2),
        # Where the wall time went (compiles included in the phase that first runs them).
        "timings_s": {k: round(v, 2) for k, v in timings.items()},
        "resumed": resumed,
        # Where the run began: the --start result.json, or the atlas entry (--init atlas) that
        # held at step 0 or that the search went on from (with its legs carried to this
        # height where it sat at another), or None (random sitting poses).
        "started_from": started_from,
    }
