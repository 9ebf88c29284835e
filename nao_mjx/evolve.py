"""``python -m nao_mjx.evolve --object {box,ball} --height CM``: the whole job.

Builds the scene, discovers the object's height with NAO's lowering motion, evolves a sitting
pose with the device GA (fitness: the six-level shake ladder, placed at the *discovered*
height) and writes the results: result.json, history.csv, fitness.png, best_pose.png,
config.toml and naoqi_pose.json. Checkpoints (orbax) every --checkpoint-every generations and on
Ctrl-C / SIGTERM; --resume continues the latest one.

Settings: code defaults, then the preset (--preset; by default ``cpu`` on a CPU and ``gpu`` on
an accelerator, see configs/), then --config TOML, then the flags.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

EXIT_USAGE = 2
EXIT_FAILED = 1


class UsageError(Exception):
    """A user mistake: one line on stderr, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage + message)
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    from nao_mjx.config import PRESETS
    from nao_mjx.scene import HEIGHT_RANGE_CM, OBJECTS

    lo, hi = HEIGHT_RANGE_CM
    p = _Parser(prog="python -m nao_mjx.evolve", description=__doc__,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--object", required=True, metavar="{" + ",".join(OBJECTS) + "}",
                   help="the object to sit on")
    p.add_argument("--height", required=True, metavar="CM",
                   help=f"the object's true height in centimetres, {lo:g} to {hi:g} "
                        "(the robot discovers it; this builds the world)")
    p.add_argument("--preset", default=None, metavar="{" + ",".join(PRESETS) + "}",
                   help="named settings in configs/ (default: cpu on a CPU, gpu on a GPU)")
    p.add_argument("--config", default=None, metavar="PATH.toml",
                   help="TOML overrides applied over the preset (unknown keys are errors)")
    p.add_argument("--seed", default="0", metavar="INT", help="PRNG seed, >= 0 (default 0)")
    p.add_argument("--population", default=None, metavar="N",
                   help="|G|, poses kept per generation (> elites); children = sample_factor x N")
    p.add_argument("--generations", default=None, metavar="N",
                   help="generation limit (the run also stops at F = 1)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default runs/<object><height>cm-<preset>-seed<seed>)")
    p.add_argument("--resume", action="store_true",
                   help="continue from the latest checkpoint in --out")
    p.add_argument("--overwrite", action="store_true",
                   help="start afresh even if --out holds a checkpoint")
    p.add_argument("--devices", default=None, metavar="N",
                   help="split the population over the first N local devices (default all; "
                        "with several processes every device of every process)")
    p.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                   help="several processes/hosts: process 0's address (or "
                        "JAX_COORDINATOR_ADDRESS); needs --num-processes and --process-id")
    p.add_argument("--num-processes", default=None, metavar="N",
                   help="processes in the run (or JAX_NUM_PROCESSES)")
    p.add_argument("--process-id", default=None, metavar="I",
                   help="this process, 0..N-1 (or JAX_PROCESS_ID); process 0 writes --out")
    p.add_argument("--checkpoint-every", default="5", metavar="K",
                   help="generations between checkpoints (default 5)")
    p.add_argument("--interrupt-after", default=None, help=argparse.SUPPRESS)  # tests
    return p


def _positive_int(text, name, minimum=1):
    try:
        value = int(str(text))
    except ValueError:
        raise UsageError(f"{name} must be an integer, got {text!r}") from None
    if value < minimum:
        raise UsageError(f"{name} must be >= {minimum}, got {value}")
    return value


def _writable_folder(path: Path) -> Path:
    """Create ``path`` if needed and prove it is writable (nothing else is written yet)."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".nao_mjx_write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise UsageError(f"cannot write to --out {str(path)!r}: {err.strerror or err}") from None
    return path


def resolve(args, backend: str):
    """(Config, preset name, seed, out folder, checkpoint interval) from parsed flags."""
    from nao_mjx import config as config_lib
    from nao_mjx import scene as scene_lib

    try:
        scene_lib.check_object(args.object)
        height = scene_lib.check_height_cm(args.height)
    except scene_lib.SceneError as err:
        raise UsageError(str(err)) from None
    seed = _positive_int(args.seed, "--seed", minimum=0)
    every = _positive_int(args.checkpoint_every, "--checkpoint-every")
    preset = args.preset or config_lib.default_preset(backend)
    try:
        cfg = config_lib.load_preset(preset)
        if args.config:
            cfg = config_lib.load_toml(args.config, cfg)
        ga = {}
        if args.population is not None:
            ga["population_size"] = _positive_int(args.population, "--population")
        if args.generations is not None:
            ga["generations"] = _positive_int(args.generations, "--generations")
        if ga:
            cfg = config_lib.merge(cfg, {"ga": ga})
    except config_lib.ConfigError as err:
        raise UsageError(str(err)) from None
    out = Path(args.out or f"runs/{args.object}{height:g}cm-{preset}-seed{seed}")
    return cfg, preset, height, seed, out, every


class _Progress:
    """Per-generation progress: a rich bar on a terminal, plain lines otherwise."""

    def __init__(self, total: int, start: int, enabled: bool = True):
        from rich.console import Console

        self.console = Console(stderr=True, quiet=not enabled)
        self.total, self.live = total, enabled and self.console.is_terminal
        self._bar = None
        if self.live:
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                       TimeElapsedColumn, TimeRemainingColumn)
            self._bar = Progress(TextColumn("generation"), MofNCompleteColumn(), BarColumn(),
                                 TextColumn("{task.fields[info]}"), TimeElapsedColumn(),
                                 TextColumn("left"), TimeRemainingColumn(),
                                 console=self.console, transient=False)
            self._task = self._bar.add_task("ga", total=total, completed=start, info="")
            self._bar.start()

    def update(self, row: dict, evals_per_s: float, seconds_left: float):
        info = (f"best {row['best_ever']:.1f}  mean {row['mean']:.2f}  "
                f"{evals_per_s:,.1f} evals/s")
        if self.live:
            self._bar.update(self._task, completed=row["generation"], info=info)
        else:
            self.console.print(f"generation {row['generation']}/{self.total}  {info}  "
                               f"~{seconds_left:.0f} s left", highlight=False)

    def close(self):
        if self._bar is not None:
            self._bar.stop()


def run(args) -> int:
    """The pipeline; returns the exit status. User mistakes raise ``UsageError``."""
    from nao_mjx import runtime

    runtime.prepare_xla_env()
    from nao_mjx import sharding

    try:
        settings = sharding.distributed_settings(args.coordinator, args.num_processes,
                                                 args.process_id)
    except ValueError as err:
        raise UsageError(str(err)) from None
    sharding.initialize_distributed(settings)  # before any other JAX call
    import jax

    backend = jax.default_backend()
    cfg, preset, height, seed, out, every = resolve(args, backend)
    local = jax.local_devices()
    processes = jax.process_count()
    primary = sharding.is_primary()
    if processes > 1:
        if args.devices is not None:
            raise UsageError("--devices: with several processes every device of every "
                             "process is used")
        n_devices = len(jax.devices())
    else:
        n_devices = (len(local) if args.devices is None
                     else _positive_int(args.devices, "--devices"))
        if n_devices > len(local):
            raise UsageError(f"--devices {n_devices}: only {len(local)} local device"
                             f"{'s' if len(local) > 1 else ''} here")
    checkpoints_dir = out / "checkpoints"
    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite exclude each other")
    if args.resume and not checkpoints_dir.is_dir():
        raise UsageError(f"--resume: no checkpoint in {str(out)!r}")
    if not args.resume and not args.overwrite and checkpoints_dir.is_dir():
        raise UsageError(f"{str(out)!r} holds a checkpoint: pass --resume to continue it, "
                         "--overwrite to start afresh, or another --out")
    if primary:  # the only process that writes
        _writable_folder(out)
    interrupt_after = (None if args.interrupt_after is None
                       else _positive_int(args.interrupt_after, "--interrupt-after"))

    if processes == 1:
        # Not with several processes: only process 0 writes the cache, so the others would
        # compile what it loads, reach the first collective late, and gloo allows 30 s.
        runtime.enable_compilation_cache()
    import contextlib
    import io

    import jaxlib
    import mujoco
    import numpy as np
    from rich.console import Console
    from rich.table import Table

    # MJX prints "Failed to import warp" (its optional Warp back end) on import: not news.
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx  # noqa: F401
    from nao_mjx import checkpoint as ckpt_lib
    from nao_mjx import config as config_lib
    from nao_mjx import discover as discover_lib
    from nao_mjx import results as results_lib
    from nao_mjx import scene as scene_lib
    from nao_mjx.fitness import make_fitness_fn
    from nao_mjx.ga import make_ga

    console = Console(stderr=True, quiet=not primary)
    t_start = time.perf_counter()
    if processes > 1:
        mesh = sharding.population_mesh(devices=jax.devices())  # global: every process's
    else:
        mesh = sharding.population_mesh(n_devices, local) if n_devices > 1 else None
    device = local[0]
    device_name = f"{device.platform}:{getattr(device, 'device_kind', '?')}"
    console.print(f"nao_mjx evolve: {args.object} {height:g} cm, preset {preset} "
                  f"(|G| {cfg.ga.population_size}, {cfg.ga.num_children} children, "
                  f"{cfg.ga.generations} generations), seed {seed}, device {device_name} "
                  f"x{n_devices}" + (f" over {processes} processes" if processes > 1 else ""),
                  highlight=False, soft_wrap=True)
    if args.overwrite and checkpoints_dir.is_dir() and primary:
        import shutil

        shutil.rmtree(checkpoints_dir)

    scene = scene_lib.build_scene(args.object, height, physics=cfg.physics, config=cfg.scene)
    console.print("discovering the height (lowering motion, MJX)...", highlight=False)
    try:
        found = discover_lib.discover(scene, cfg.discovery)
    except discover_lib.DiscoveryError as err:
        console.print(f"error: {err}", style="bold red", highlight=False)
        if primary and not any(out.iterdir()):
            out.rmdir()  # nothing was written: leave no empty folder behind
        return EXIT_FAILED
    console.print(f"discovered height {found.height_cm:.2f} cm (true {height:g} cm, error "
                  f"{10 * found.error_cm:+.2f} mm, hips touched at {found.contact_time_s:.2f} s)",
                  highlight=False)

    t_found = time.perf_counter()
    fitness_fn = make_fitness_fn(scene, cfg, seat_height_cm=found.height_cm, mesh=mesh)
    delta = float(np.deg2rad(cfg.fitness.sitting_delta_deg))
    init, step, _ = make_ga(fitness_fn, cfg.ga, delta, valid_fn=fitness_fn.placeable)
    meta = {"object": args.object, "true_height_cm": height, "seed": seed,
            "config": config_lib.to_dict(cfg)}
    checkpointer = ckpt_lib.Checkpointer(checkpoints_dir, meta)

    key = jax.random.PRNGKey(seed)
    if args.resume:
        template = jax.tree.map(lambda a: np.zeros(a.shape, a.dtype), jax.eval_shape(init, key))
        try:
            state = checkpointer.restore(template)
        except ckpt_lib.CheckpointError as err:
            raise UsageError(str(err)) from None
        console.print(f"resumed at generation {int(np.asarray(state.generation))}",
                      highlight=False)
    else:
        state = init(key)
        checkpointer.save(state)
    t_ga = time.perf_counter()

    stop = {"signal": None}

    def on_signal(signum, _frame):
        stop["signal"] = signum

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    host = sharding.to_host  # also gathers what other processes hold
    progress = _Progress(cfg.ga.generations, int(host(state.generation)), enabled=primary)
    gen_times = []
    try:
        progress.update(results_lib.history_rows(host(state.history))[-1], 0.0, 0.0)
        generations_run = 0
        while not bool(host(state.done)):
            t0 = time.perf_counter()
            state, row = step(state)
            row = dict(zip(results_lib.HISTORY_COLUMNS, host(row).tolist()))
            row["generation"] = int(row["generation"])
            dt = time.perf_counter() - t0
            gen_times.append(dt)
            generations_run += 1
            typical = float(np.median(gen_times[-5:]))
            left = typical * (cfg.ga.generations - row["generation"])
            progress.update(row, cfg.ga.num_children / dt, left)
            if interrupt_after is not None and generations_run >= interrupt_after:
                stop["signal"] = signal.SIGINT
            if stop["signal"] is not None or row["generation"] % every == 0:
                checkpointer.save(state)
            if stop["signal"] is not None and not bool(host(state.done)):
                progress.close()
                console.print(f"interrupted: checkpoint at generation {row['generation']} in "
                              f"{checkpoints_dir}; continue with --resume", highlight=False)
                return 128 + int(stop["signal"])  # 130 for SIGINT, 143 for SIGTERM
        checkpointer.save(state)
    finally:
        progress.close()
        checkpointer.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    ga_seconds = time.perf_counter() - t_ga
    state = host(state)  # numpy from here on (every process gathers; process 0 writes)
    if not primary:
        return 0

    # The best pose's per-level result comes with the state (no second evaluation: that
    # would compile the fitness once more, ~45 s on an H100).
    best = np.asarray(state.best_genome)
    survived = (np.asarray(state.best_survived) > 0.5).tolist()
    head = (cfg.fitness.head_yaw_rad, cfg.fitness.head_pitch_rad)
    joints = results_lib.best_pose_result(best, head)
    rows = results_lib.history_rows(np.asarray(state.history))
    wall = time.perf_counter() - t_start
    result = {
        "object": args.object, "true_height_cm": height,
        "discovered_height_cm": round(found.height_cm, 4),
        "discovery_error_mm": round(10 * found.error_cm, 3),
        "best_fitness": float(state.best_fitness),
        "levels_survived": survived,
        "best_pose": results_lib.pose_table(joints),
        "generations": int(state.generation), "evaluations": int(state.evaluations),
        "reached_target": bool(float(state.best_fitness) >= cfg.ga.target_fitness),
        "seed": seed, "preset": preset, "device": device_name,
        "device_count": n_devices, "process_count": processes,
        "versions": {"jax": jax.__version__, "jaxlib": jaxlib.__version__,
                     "mujoco": mujoco.__version__, "python": sys.version.split()[0]},
        "wall_time_s": round(wall, 2), "ga_time_s": round(ga_seconds, 2),
        # Where the wall time went (compiles included in the phase that first runs them).
        "timings_s": {"start_and_discovery": round(t_found - t_start, 2),
                      "initial_set_and_checkpoint": round(t_ga - t_found, 2),
                      "generations": round(ga_seconds, 2)},
        "resumed": bool(args.resume),
    }

    def render(path):
        from nao_mjx import reference
        from nao_mjx.render import render_png

        d, _ = reference.place(scene, cfg.fitness, best, seat_height_cm=found.height_cm)
        render_png(scene, d.qpos.copy(), path, camera=discover_lib.side_camera(),
                   width=640, height=480, settle_s=cfg.fitness.settle_s, ctrl=d.ctrl.copy())

    names = results_lib.write_results(out, result, rows, config_lib.to_dict(cfg), joints,
                                      render=render)
    table = Table(title=f"nao_mjx: {args.object} {height:g} cm", show_header=False)
    table.add_row("discovered height", f"{found.height_cm:.2f} cm "
                                       f"(error {10 * found.error_cm:+.2f} mm)")
    table.add_row("best fitness", f"{float(state.best_fitness):.1f} "
                                  f"(levels {''.join('✓' if s else '✗' for s in survived)})")
    table.add_row("generations", f"{int(state.generation)} of {cfg.ga.generations}"
                                 f"{' (F = 1 reached)' if result['reached_target'] else ''}")
    table.add_row("evaluations", f"{int(state.evaluations):,}")
    table.add_row("preset / seed", f"{preset} / {seed}")
    table.add_row("device", f"{device_name} x{n_devices}")
    table.add_row("wall time", f"{wall:.1f} s (GA {ga_seconds:.1f} s)")
    table.add_row("results", f"{out}/ ({', '.join(names)})")
    Console().print(table)
    return 0


def main(argv=None) -> int:
    from nao_mjx import runtime

    runtime.default_gl_backend()
    try:
        args = build_parser().parse_args(argv)
        return run(args)
    except UsageError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
