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
import functools
import os
import signal
import sys
import time
from pathlib import Path
from typing import NamedTuple

EXIT_USAGE = 2
EXIT_FAILED = 1
ENGINES = ("auto", "mjx", "c")
# Seeds are jax.random.PRNGKey seeds: one 32-bit word (a larger seed would silently wrap).
MAX_SEED = 2**32 - 1


class UsageError(Exception):
    """A user mistake: one line on stderr, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage + message)
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    from nao_mjx.config import PRESETS, STRATEGIES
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
    p.add_argument("--seed", default="0", metavar="INT",
                   help=f"PRNG seed, 0 to {MAX_SEED} (default 0)")
    p.add_argument("--engine", default="auto", metavar="{" + ",".join(ENGINES) + "}",
                   help="physics of the fitness: mjx (batched on the device), c (plain "
                        "MuJoCo on every core, early exit); auto: mjx on a GPU, c on a CPU")
    p.add_argument("--strategy", default=None, metavar="{" + ",".join(STRATEGIES) + "}",
                   help="search strategy (default: the preset's; paper = Algorithm 1)")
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
    p.add_argument("--startup-timeout", default=None, help=argparse.SUPPRESS)  # tests
    return p


def _positive_int(text, name, minimum=1, maximum=None):
    text = str(text)
    if not text.isascii() or not text.lstrip("-").isdigit():
        raise UsageError(f"{name} must be an integer, got {text!r}")
    value = int(text)
    if value < minimum:
        raise UsageError(f"{name} must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise UsageError(f"{name} must be <= {maximum}, got {value}")
    return value


class RunSpec(NamedTuple):
    """What a run is, resolved from the flags before any JAX work."""

    config: "object"  # nao_mjx.config.Config
    preset: str
    height_cm: float
    seed: int
    out: Path
    checkpoint_every: int
    engine: str  # "auto", "mjx" or "c" ("auto" is settled by ``run`` once devices are known)


def resolve(args, backend: str) -> RunSpec:
    """The ``RunSpec`` of parsed flags on a JAX ``backend`` (cpu, gpu, ...)."""
    from nao_mjx import config as config_lib
    from nao_mjx import protocol
    from nao_mjx import scene as scene_lib

    try:
        scene_lib.check_object(args.object)
        height = scene_lib.check_height_cm(args.height)
    except scene_lib.SceneError as err:
        raise UsageError(str(err)) from None
    seed = _positive_int(args.seed, "--seed", minimum=0, maximum=MAX_SEED)
    every = _positive_int(args.checkpoint_every, "--checkpoint-every")
    if args.engine not in ENGINES:
        raise UsageError(f"--engine must be one of {', '.join(ENGINES)}, got {args.engine!r}")
    preset = args.preset or config_lib.default_preset(backend)
    try:
        cfg = config_lib.load_preset(preset)
        if args.config:
            cfg = config_lib.load_toml(args.config, cfg)
        ga = {}
        if args.strategy is not None:
            ga["strategy"] = args.strategy
        if args.population is not None:
            ga["population_size"] = _positive_int(args.population, "--population")
        if args.generations is not None:
            ga["generations"] = _positive_int(args.generations, "--generations")
        if ga:
            cfg = config_lib.merge(cfg, {"ga": ga})
        protocol.make_schedule(cfg.physics.timestep_s, cfg.fitness,
                               final_hold_s=cfg.verify.final_hold_s)
    except config_lib.ConfigError as err:
        raise UsageError(str(err)) from None
    except ValueError as err:  # a protocol window of too few steps
        raise UsageError(f"config: {err}") from None
    out = Path(args.out or f"runs/{args.object}{height:g}cm-{preset}-seed{seed}")
    return RunSpec(cfg, preset, height, seed, out, every, args.engine)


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


def _devices(args, jax):
    """(mesh or None, device count) of the flags; the multi-process mesh spans every process."""
    from nao_mjx import sharding

    local = jax.local_devices()
    if jax.process_count() > 1:
        if args.devices is not None:
            raise UsageError("--devices: with several processes every device of every "
                             "process is used")
        return sharding.population_mesh(devices=jax.devices()), len(jax.devices())
    n = len(local) if args.devices is None else _positive_int(args.devices, "--devices")
    if n > len(local):
        raise UsageError(f"--devices {n}: only {len(local)} local device"
                         f"{'s' if len(local) > 1 else ''} here")
    return (sharding.population_mesh(n, local) if n > 1 else None), n


def _discover(spec: RunSpec, scene, console, engine: str):
    """The discovered height, or None on failure. ``engine`` (the ``--engine`` flag): MJX for
    ``mjx``; its MuJoCo C twin otherwise, on any host: one rollout of one robot, 0.7 s on 2
    cores against an MJX compile of 21-29 s there; the same height within 0.01 mm (NOTES.md)."""
    from nao_mjx import discover as discover_lib
    from nao_mjx import motion, mujoco_c

    name = "MJX" if engine == "mjx" else "MuJoCo C"
    console.print(f"discovering the height (lowering motion, {name})...", highlight=False)
    try:
        if engine != "mjx":
            found, _ = mujoco_c.discover(scene, spec.config.discovery)
        else:
            found = discover_lib.discover(scene, spec.config.discovery)
    except motion.DiscoveryError as err:
        console.print(f"error: {err}", style="bold red", highlight=False, soft_wrap=True)
        return None
    console.print(f"discovered height {found.height_cm:.2f} cm (true {spec.height_cm:g} cm, "
                  f"error {10 * found.error_cm:+.2f} mm, hips touched at "
                  f"{found.contact_time_s:.2f} s)", highlight=False)
    return found


class _Signals:
    """SIGINT/SIGTERM at any moment. Before the generation loop (discovery, compiles, the
    initial set) a signal ends the run at once: one line, exit 128 + signal, and the run's
    marker and lock taken away again where nothing else was written. From the first
    checkpoint on it is deferred to the end of the running generation (``pending``), which is
    then checkpointed. A second signal while one is pending ends the process at once (the last
    checkpoint stays valid). Never a traceback: nothing is raised from the handler."""

    def __init__(self):
        self.pending = None
        self.deferred = False
        self.folder = None  # the claimed rundir.RunDir
        self.resume = False
        self._previous = {s: signal.signal(s, self._on) for s in (signal.SIGINT,
                                                                   signal.SIGTERM)}

    def _on(self, signum, _frame):
        if self.pending is not None:
            print("stopped at once (second signal); the last checkpoint stays valid",
                  file=sys.stderr, flush=True)
            os._exit(128 + signum)
        self.pending = signum
        if not self.deferred:
            if self.folder is not None:
                self.folder.release(remove_if_unused=True)
            print("interrupted before this run's first checkpoint: "
                  + ("the earlier checkpoints stay; --resume continues them" if self.resume
                     else "nothing to resume"), file=sys.stderr, flush=True)
            os._exit(128 + signum)

    def restore(self):
        for s, handler in self._previous.items():
            signal.signal(s, handler)


class _Verifier:
    """The MuJoCo C check of best poses (``mujoco_c.verify``), run on every process (it is
    deterministic: each reaches the same state); the k-th pose checked gets the k-th fresh set
    of held-out worlds (``GAState.rejected`` counts the poses before it)."""

    def __init__(self, spec: RunSpec, scene, seat_height_cm: float, console):
        self.spec, self.scene, self.seat, self.console = spec, scene, seat_height_cm, console
        self._done = {}  # (attempt, genome bytes, F) -> the verification

    def check(self, state) -> dict:
        """The verification of ``state``'s best pose (host numpy state)."""
        import numpy as np

        from nao_mjx import mujoco_c

        genome = np.asarray(state.best_genome)
        fitness, attempt = float(state.best_fitness), int(state.rejected)
        key = (attempt, genome.tobytes(), fitness)
        if key not in self._done:
            vcfg = self.spec.config.verify
            self.console.print(f"verifying the best pose (F = {fitness:.1f}) in MuJoCo C "
                               f"({vcfg.num_worlds} held-out worlds, {vcfg.final_hold_s:g} s "
                               "final hold)...", highlight=False)
            self._done[key] = mujoco_c.verify(
                self.scene, self.spec.config, genome, fitness,
                mujoco_c.verification_key(self.spec.seed, attempt), seat_height_cm=self.seat)
        return self._done[key]

    def confirm(self, state):
        """``state`` unchanged unless its best pose reached the target and failed its check:
        then ``ga.reject_best`` keeps it at what held in every world tried, and the search
        goes on (``VerifyConfig.confirm_target``)."""
        import numpy as np

        from nao_mjx import ga as ga_lib
        from nao_mjx import results as results_lib
        from nao_mjx import sharding

        cfg = self.spec.config
        host = sharding.to_host(state)
        if (not cfg.verify.confirm_target
                or float(host.best_fitness) < cfg.ga.target_fitness):
            return state
        v = self.check(host)
        if v["verified"]:
            return state
        fitness = np.array([v["nominal"]["fitness"]] + v["held_out_fitness"])
        progress = np.array([v["nominal"]["progress"]] + v["held_out_progress"])
        levels = np.array([v["nominal"]["levels_passed"]] + v["held_out_levels_passed"])
        score = ga_lib.score_fn(cfg.ga.strategy)(fitness, {"progress": progress})
        worst = int(np.lexsort((score, fitness))[0])
        state = _reject(state, float(fitness[worst]), float(score[worst]),
                        int(levels[worst]), cfg.ga)
        self.console.print(
            f"generation {int(host.generation)}: the F = {float(host.best_fitness):.1f} pose "
            f"failed its MuJoCo C check ({results_lib.verification_line(v)}); it holds "
            f"F = {fitness[worst]:.1f}; best now F = "
            f"{float(sharding.to_host(state.best_fitness)):.1f}, searching on", style="yellow",
            highlight=False, soft_wrap=True)
        return state


@functools.cache
def _reject_fn():
    import jax

    from nao_mjx import ga as ga_lib

    return jax.jit(ga_lib.reject_best, static_argnums=4)  # compiled once a run


def _reject(state, fitness: float, score: float, levels_passed: int, ga_cfg):
    return _reject_fn()(state, fitness, score, levels_passed, ga_cfg)


def _evolve(spec: RunSpec, state, step, checkpointer, console, interrupt_after, primary,
            signals: _Signals, verifier: _Verifier):
    """The generation loop: progress, checkpoints, signals, and the check of a best pose at
    the target. Returns (state, exit status or None when finished)."""
    import numpy as np

    from nao_mjx import results as results_lib
    from nao_mjx import sharding

    host = sharding.to_host  # also gathers what other processes hold
    ga = spec.config.ga
    progress = _Progress(ga.generations, int(host(state.generation)), enabled=primary)
    gen_times = []
    try:
        progress.update(results_lib.history_rows(host(state.history))[-1], 0.0, 0.0)
        generations_run = 0
        while not bool(host((state := verifier.confirm(state)).done)):
            t0 = time.perf_counter()
            state, row = step(state)
            row = dict(zip(results_lib.HISTORY_COLUMNS, host(row).tolist()))
            row["generation"] = int(row["generation"])
            dt = time.perf_counter() - t0
            gen_times.append(dt)
            generations_run += 1
            left = float(np.median(gen_times[-5:])) * (ga.generations - row["generation"])
            progress.update(row, ga.num_children / dt, left)
            if interrupt_after is not None and generations_run >= interrupt_after:
                signals.pending = signal.SIGINT
            if signals.pending is not None or row["generation"] % spec.checkpoint_every == 0:
                checkpointer.save(state)
            if signals.pending is not None and not bool(host(state.done)):
                progress.close()
                console.print(f"interrupted: checkpoint at generation {row['generation']} in "
                              f"{checkpointer.directory}; continue with --resume",
                              highlight=False)
                return state, 128 + int(signals.pending)  # 130 SIGINT, 143 SIGTERM
        checkpointer.save(state)
    finally:
        progress.close()
        checkpointer.close()
    return state, None


def _memory_check(spec: RunSpec, scene, jax) -> None:
    """Refuse a population that cannot fit: the MuJoCo C engine keeps one model copy per
    world of an evaluation; MJX about 100 KB of device memory per world (NOTES.md, "CLI")."""
    import os as _os

    cfg = spec.config
    worlds = max(cfg.ga.num_children, cfg.ga.population_size) * cfg.variation.num_worlds
    if spec.engine == "c":
        need = worlds * (scene.c_model.nbuffer + 64 * 1024)
        have = _os.sysconf("SC_PHYS_PAGES") * _os.sysconf("SC_PAGE_SIZE")
        where = "host memory"
    else:
        need = worlds * 100 * 1024
        stats = jax.local_devices()[0].memory_stats() or {}
        have = stats.get("bytes_limit") or (_os.sysconf("SC_PHYS_PAGES")
                                            * _os.sysconf("SC_PAGE_SIZE"))
        where = "device memory"
    if need > 0.8 * have:
        raise UsageError(f"--population {cfg.ga.population_size}: {worlds:,} worlds an "
                         f"evaluation need about {need / 2**30:.1f} GiB, more than this "
                         f"machine's {have / 2**30:.1f} GiB of {where} allows")


def _check_flags(args, settings) -> tuple[int | None, int]:
    """Every flag, the config and ``--out``, checked before any JAX work, distributed
    start-up or writing (the backend only picks the default preset: checked with the CPU's
    first). Returns (``--interrupt-after`` or None, the start-up timeout in s)."""
    from nao_mjx import rundir, sharding

    checked = resolve(args, "cpu")
    interrupt_after = (None if args.interrupt_after is None
                       else _positive_int(args.interrupt_after, "--interrupt-after"))
    if args.devices is not None:
        _positive_int(args.devices, "--devices")
    if args.engine == "c" and settings is not None and settings[1] > 1:
        raise UsageError("--engine c runs on one host's cores: several processes need "
                         "--engine mjx (or auto)")
    try:
        rundir.inspect(checked.out, resume=args.resume, overwrite=args.overwrite)
    except rundir.RunDirError as err:
        raise UsageError(str(err)) from None
    timeout = (sharding.STARTUP_TIMEOUT_S if args.startup_timeout is None
               else _positive_int(args.startup_timeout, "--startup-timeout"))
    return interrupt_after, timeout


def _settle_engine(spec: RunSpec, mesh, jax) -> RunSpec:
    """``--engine auto`` settled (MuJoCo C on one CPU device, MJX on accelerators and
    meshes), and what the engine and ``physics.impl`` need checked on this machine."""
    if spec.engine == "auto":
        spec = spec._replace(engine="c" if jax.default_backend() == "cpu" and mesh is None
                             else "mjx")
    if spec.engine == "c" and mesh is not None:
        raise UsageError("--engine c runs on the host's cores: it takes no device mesh (pass "
                         "--devices 1 or --engine mjx)")
    if spec.config.physics.impl == "warp" and spec.engine == "mjx":
        import importlib.util

        if importlib.util.find_spec("warp") is None:
            raise UsageError("physics.impl = \"warp\" needs warp-lang (pip install "
                             "'nao_mjx[warp]'); or impl = \"jax\"")
        if jax.default_backend() != "gpu":
            raise UsageError("physics.impl = \"warp\" runs on an NVIDIA GPU only; here the "
                             f"backend is {jax.default_backend()}: use impl = \"jax\"")
    return spec


def run(args, signals: _Signals) -> int:
    """The pipeline; returns the exit status. User mistakes raise ``UsageError``."""
    from nao_mjx import runtime

    runtime.prepare_xla_env()
    from nao_mjx import rundir, sharding

    try:
        settings = sharding.distributed_settings(args.coordinator, args.num_processes,
                                                 args.process_id)
    except ValueError as err:
        raise UsageError(str(err)) from None
    interrupt_after, timeout = _check_flags(args, settings)
    try:
        sharding.initialize_distributed(settings, timeout)  # before any other JAX call
    except sharding.DistributedError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_FAILED
    import jax

    spec = resolve(args, jax.default_backend())
    mesh, n_devices = _devices(args, jax)
    spec = _settle_engine(spec, mesh, jax)
    primary = sharding.is_primary()
    import contextlib
    import io

    # MJX prints "Failed to import warp" (its optional Warp back end) on import: not news.
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx  # noqa: F401
    from nao_mjx import checkpoint as ckpt_lib
    from nao_mjx import config as config_lib
    from nao_mjx import scene as scene_lib

    cfg = spec.config
    scene = scene_lib.build_scene(args.object, spec.height_cm, physics=cfg.physics,
                                  config=cfg.scene)
    _memory_check(spec, scene, jax)
    meta = {"object": args.object, "true_height_cm": spec.height_cm, "seed": spec.seed,
            "engine": spec.engine, "config": config_lib.to_dict(cfg)}
    checkpointer = ckpt_lib.Checkpointer(spec.out / rundir.CHECKPOINTS, meta)
    if args.resume:
        try:
            checkpointer.check_meta()  # another run's checkpoint: say so before discovery
        except ckpt_lib.CheckpointError as err:
            raise UsageError(str(err)) from None
    folder = None
    signals.resume = bool(args.resume)
    if primary:  # the only process that writes
        try:
            folder = rundir.claim(spec.out, resume=args.resume, overwrite=args.overwrite)
        except rundir.RunDirError as err:
            raise UsageError(str(err)) from None
        signals.folder = folder
    try:
        return _pipeline(args, spec, scene, mesh, n_devices, primary, checkpointer,
                         interrupt_after, signals)
    except BaseException:
        if folder is not None:
            folder.release(remove_if_unused=True)
            folder = None
        raise
    finally:
        if folder is not None:
            folder.release()


def _pipeline(args, spec, scene, mesh, n_devices, primary, checkpointer, interrupt_after,
              signals) -> int:
    """Discovery, the search, verification and the results of a claimed run."""
    import jax
    import numpy as np
    from rich.console import Console

    from nao_mjx import checkpoint as ckpt_lib
    from nao_mjx import mujoco_c, runtime, sharding
    from nao_mjx import results as results_lib
    from nao_mjx.fitness import make_fitness_fn
    from nao_mjx.search import make_search

    cfg = spec.config
    if jax.process_count() == 1:
        # Not with several processes: only process 0 writes the cache, so the others would
        # compile what it loads, reach the first collective late, and gloo allows 30 s.
        runtime.enable_compilation_cache()
    console = Console(stderr=True, quiet=not primary)
    t_start = time.perf_counter()
    device = jax.local_devices()[0]
    device_name = f"{device.platform}:{getattr(device, 'device_kind', '?')}"
    from nao_mjx.scene import resolve_impl

    engine_name = (f"MuJoCo C, float64, {mujoco_c.host_threads()} cores" if spec.engine == "c"
                   else f"MJX-{resolve_impl(cfg.physics.impl)} on {device_name} x{n_devices}")
    console.print(f"nao_mjx evolve: {args.object} {spec.height_cm:g} cm, preset {spec.preset} "
                  f"(strategy {cfg.ga.strategy}, |G| {cfg.ga.population_size}, "
                  f"{cfg.ga.num_children} children, "
                  f"{cfg.ga.generations} generations, {cfg.variation.num_worlds} worlds a "
                  f"pose), seed {spec.seed}, fitness: {engine_name}"
                  + (f" over {jax.process_count()} processes" if jax.process_count() > 1
                     else ""), highlight=False, soft_wrap=True)
    found = _discover(spec, scene, console, args.engine)
    if found is None:
        return EXIT_FAILED

    t_found = time.perf_counter()
    fitness_fn = make_fitness_fn(scene, cfg, engine=spec.engine,
                                 seat_height_cm=found.height_cm, mesh=mesh)
    delta = float(np.deg2rad(cfg.fitness.sitting_delta_deg))
    init, step, _ = make_search(fitness_fn, cfg.ga, delta, valid_fn=fitness_fn.placeable)
    key = jax.random.PRNGKey(spec.seed)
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
    verifier = _Verifier(spec, scene, found.height_cm, console)
    signals.deferred = True  # from here on a signal ends the running generation first
    try:
        if not args.resume:
            checkpointer.save(state)
        t_ga = time.perf_counter()
        state, status = _evolve(spec, state, step, checkpointer, console, interrupt_after,
                                primary, signals, verifier)
    except ckpt_lib.CheckpointError as err:
        # orbax's writer threads may still touch the failed save and its closed event loop
        # (tracebacks, sent nowhere by ``save``) while its unfinished folder is removed: the
        # one line goes to the terminal's stderr (``error_fd``); then leave at once.
        sys.stdout.flush()
        os.write(checkpointer.error_fd, f"error: {err}\n".encode())
        checkpointer.drop_unfinished()
        os._exit(EXIT_FAILED)
    if status is not None:
        return status
    ga_seconds = time.perf_counter() - t_ga
    state = sharding.to_host(state)  # numpy from here on (every process gathers)
    if not primary:
        return 0

    t_verify = time.perf_counter()
    verification = dict(verifier.check(state), attempt=int(state.rejected))
    t_done = time.perf_counter()
    timings = {"start_and_discovery": t_found - t_start,
               "initial_set_and_checkpoint": t_ga - t_found, "generations": ga_seconds,
               "verification": t_done - t_verify}
    result = results_lib.run_result(
        spec._asdict(), args.object, found, state, cfg, verification, timings,
        wall_s=t_done - t_start, device=device_name, engine_detail=engine_name,
        device_count=n_devices,
        process_count=jax.process_count(), resumed=bool(args.resume))
    if not _write_outputs(spec, scene, found, state, result, verification, console):
        return EXIT_FAILED
    if signals.pending is not None:
        return 128 + int(signals.pending)
    return 0


def _write_outputs(spec: RunSpec, scene, found, state, result: dict, verification: dict,
                   console) -> bool:
    """The run's files (all or nothing), the verification warning and the summary table;
    False when the files could not be written (said in one line)."""
    import numpy as np
    from rich.console import Console

    from nao_mjx import config as config_lib
    from nao_mjx import mujoco_c
    from nao_mjx import results as results_lib

    cfg = spec.config
    best = np.asarray(state.best_genome)
    joints = results_lib.best_pose_result(best, (cfg.fitness.head_yaw_rad,
                                                 cfg.fitness.head_pitch_rad))
    picture = verification.pop("picture_qpos")

    def render(path):
        from nao_mjx import discover as discover_lib
        from nao_mjx.render import render_png

        if picture is None:
            qpos, ctrl = mujoco_c.seated_state(scene, cfg, best, found.height_cm, settle=False)
        else:
            qpos, ctrl = np.asarray(picture), None
        render_png(scene, qpos, path, camera=discover_lib.side_camera(), width=640,
                   height=480, ctrl=ctrl)

    rows = results_lib.history_rows(np.asarray(state.history))
    try:
        names = results_lib.write_results(spec.out, result, rows, config_lib.to_dict(cfg),
                                          joints, render=render)
    except OSError as err:
        console.print(f"error: cannot write the results to {spec.out}: "
                      f"{err.strerror or err}; the checkpoints stay (--resume writes them "
                      "again)", style="bold red", highlight=False, soft_wrap=True)
        return False
    if not verification["verified"]:
        console.print(f"warning: the best pose (F = {float(state.best_fitness):.1f}) did not "
                      "hold in the MuJoCo C verification: "
                      f"{results_lib.verification_line(verification)}", style="bold yellow",
                      highlight=False, soft_wrap=True)
    Console().print(results_lib.summary_table(result, names, spec.out))
    return True


def main(argv=None) -> int:
    from nao_mjx import runtime

    runtime.default_gl_backend()
    runtime.quiet_library_logs()
    signals = _Signals()
    try:
        args = build_parser().parse_args(argv)
        return run(args, signals)
    except UsageError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:  # a SIGINT that came before the handler was installed
        print("interrupted", file=sys.stderr)
        return 128 + int(signal.SIGINT)
    finally:
        signals.restore()


if __name__ == "__main__":
    sys.exit(main())
