"""``python -m nao_mjx.evolve --object {box,ball} --height CM``: the whole job.

Builds the scene, discovers the object's height with NAO's lowering motion, searches for a
sitting pose (fitness: the six-level shake ladder, placed at the *discovered* height), checks
every pose that claims more than the best checked one holds in plain MuJoCo on fresh held-out
worlds, stops at a verified F = 1 or its budget (--time-budget, --generations) and writes the
best verified pose: result.json, history.csv, fitness.png, best_pose.png, best_pose.mp4 and
.gif (its check, filmed), config.toml and naoqi_pose.json. Checkpoints (orbax) every
--checkpoint-every generations and on Ctrl-C / SIGTERM; --resume continues the latest one.

Settings: code defaults, then the preset (--preset; by default ``cpu`` on a CPU and ``gpu`` on
an accelerator, see configs/), then --config TOML, then the flags.

Exit status: 0 a pose verified at the target (F = 1 by default) was found; 3 the run ended (its
time budget or generations spent) and its result holds less: the summary says what it holds;
2 a user mistake (one line, nothing written); 1 a fault of the machine (a full disk, a
missing peer, discovery failed); 130/143 Ctrl-C/SIGTERM (resumable). JAX's compilation cache
lives in ~/.cache/nao_mjx/jax (NAO_MJX_JAX_CACHE moves it): later runs start faster.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path
from typing import NamedTuple

EXIT_USAGE = 2
EXIT_FAILED = 1
EXIT_BELOW_TARGET = 3  # finished; the result holds less than the target (the summary says what)
ENGINES = ("auto", "mjx", "c")
# Seeds are jax.random.PRNGKey seeds: one 32-bit word (a larger seed would silently wrap).
MAX_SEED = 2**32 - 1


class UsageError(Exception):
    """A user mistake: one line on stderr, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage + message)
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    from nao_mjx import atlas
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
                   help="generation limit (the run also stops at a verified F = 1)")
    p.add_argument("--time-budget", default=None, metavar="MIN",
                   help="minutes for the search (no generation starts that would end past "
                        "it; 0: none; default: the preset's, 2.5 on a CPU)")
    p.add_argument("--start", default=None, metavar="RESULT.json",
                   help="continue from the pose of an earlier run's result.json (e.g. a "
                        "neighbouring height's verified pose; the cmaes strategy)")
    p.add_argument("--init", default="atlas", metavar="{atlas,random}",
                   help="where the cmaes search starts: atlas (default): at the shipped "
                        "atlas's verified pose nearest in height (within "
                        f"{atlas.REACH_CM:g} cm; random where there is none); random: from "
                        "random sitting poses")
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
    p.add_argument("--video", action="store_true",
                   help="also film the result's check: best_pose.mp4 and best_pose.gif (about "
                        "1.5 min more on a 2-core CPU; later: python -m nao_mjx.render "
                        "--result RUN/result.json --video out.mp4)")
    p.add_argument("--no-video", action="store_true", help=argparse.SUPPRESS)  # the default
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


def _minutes(text, name) -> float:
    import math

    try:
        value = float(str(text)) if str(text).isascii() else math.nan
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value < 0:
        raise UsageError(f"{name} must be a number of minutes >= 0, got {text!r}")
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
    start: object = None  # f32[22] pose to continue from (--start, --init atlas), or None
    started_from: str | None = None  # where ``start`` came from, in words (result.json)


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
    preset = config_lib.default_preset(backend) if args.preset is None else args.preset
    try:
        cfg = config_lib.load_preset(preset)  # an empty --preset is an unknown one
        if args.config is not None:
            if not args.config:
                raise config_lib.ConfigError("--config: an empty path names no file")
            cfg = config_lib.load_toml(args.config, cfg)
        ga = {}
        if args.strategy is not None:
            ga["strategy"] = args.strategy
        if args.population is not None:
            ga["population_size"] = _positive_int(args.population, "--population")
        if args.generations is not None:
            ga["generations"] = _positive_int(args.generations, "--generations")
        if args.time_budget is not None:
            ga["time_budget_min"] = _minutes(args.time_budget, "--time-budget")
        if ga:
            cfg = config_lib.merge(cfg, {"ga": ga})
        protocol.make_schedule(cfg.physics.timestep_s, cfg.fitness,
                               final_hold_s=cfg.verify.final_hold_s)
    except config_lib.ConfigError as err:
        raise UsageError(str(err)) from None
    except ValueError as err:  # a protocol window of too few steps
        raise UsageError(f"config: {err}") from None
    start, started_from = _start(args, cfg, height)
    out = Path(args.out or f"runs/{args.object}{height:g}cm-{preset}-seed{seed}")
    try:  # orbax and the results' JSON name files in UTF-8: a byte it cannot name is refused
        str(out).encode("utf-8")
    except UnicodeEncodeError:
        raise UsageError(f"--out {ascii(str(out))} is not UTF-8 text") from None
    return RunSpec(cfg, preset, height, seed, out, every, args.engine, start, started_from)


def _start(args, cfg, height_cm: float):
    """The pose the search continues from and where it came from: ``--start``'s result, the
    atlas's nearest verified pose (``--init atlas``, the cmaes strategy), or (None, None)."""
    from nao_mjx import results as results_lib

    if args.init not in ("atlas", "random"):
        raise UsageError(f"--init must be atlas or random, got {args.init!r}")
    if args.start is not None:
        try:
            start = results_lib.read_pose_file(args.start)
        except ValueError as err:
            raise UsageError(f"--start: {err}") from None
        if cfg.ga.strategy != "cmaes":
            raise UsageError(f"--start continues CMA-ES: the strategy is {cfg.ga.strategy}")
        return start, str(args.start)
    if args.init == "random" or cfg.ga.strategy != "cmaes":
        return None, None  # the other strategies draw their own first generation
    from nao_mjx import atlas

    try:
        entry = atlas.start_for(args.object, height_cm)
    except (OSError, ValueError, KeyError) as err:  # a damaged shipped atlas: say, go on
        print(f"warning: the shipped atlas could not be read ({err}); starting from random "
              "poses", file=sys.stderr)
        return None, None
    if entry is None:
        return None, None
    return (atlas.start_pose(entry),
            f"atlas: {entry['object']} {entry['height_cm']:g} cm (verified F "
            f"{entry['verified_fitness']:.1f})")


class _Progress:
    """Per-generation progress: a rich bar on a terminal, plain lines otherwise. It shows the
    search's best F and the best *verified* F (what a checked pose holds everywhere); with a
    time budget the bar runs over the budget's seconds, else over the generations."""

    def __init__(self, total: int, start: int, budget_s: float | None, enabled: bool = True):
        from rich.console import Console

        self.console = Console(stderr=True, quiet=not enabled)
        self.total, self.budget = total, budget_s
        self.live = enabled and self.console.is_terminal
        self.started = time.perf_counter()
        self._bar = None
        if self.live:
            from rich.progress import (BarColumn, Progress, TextColumn, TimeElapsedColumn,
                                       TimeRemainingColumn)
            self._bar = Progress(TextColumn("{task.fields[gen]}"), BarColumn(),
                                 TextColumn("{task.fields[info]}"), TextColumn("elapsed"),
                                 TimeElapsedColumn(), TextColumn("left"),
                                 TimeRemainingColumn(), console=self.console, transient=False)
            self._task = self._bar.add_task("search", total=budget_s or total,
                                            completed=0 if budget_s else start, info="",
                                            gen=f"generation {start}")
            self._bar.start()

    def update(self, row: dict, verified: str, evals_per_s: float, seconds_left: float):
        info = (f"best {row['best_ever']:.1f}  verified {verified}  mean {row['mean']:.2f}  "
                f"{evals_per_s:,.1f} evals/s")
        gen = f"generation {row['generation']}"
        if self.live:
            done = (min(self.budget, time.perf_counter() - self.started) if self.budget
                    else row["generation"])
            self._bar.update(self._task, completed=done, info=info, gen=gen)
        else:
            limit = f"/{self.total}" if not self.budget else ""
            self.console.print(f"{gen}{limit}  {info}  ~{seconds_left:.0f} s left",
                               highlight=False)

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
    from nao_mjx import motion

    name = "MJX" if engine == "mjx" else "MuJoCo C"
    console.print(f"discovering the height (lowering motion, {name})...", highlight=False)
    try:
        if engine != "mjx":
            found, _ = discover_lib.discover_c(scene, spec.config.discovery)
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


class _LoopCallbacks:
    """The CLI's side of ``loop.run_loop``: progress lines, what each check found, checkpoints
    and signals (``--interrupt-after`` stands in for a signal in tests)."""

    def __init__(self, spec: RunSpec, obj: str, console, progress: _Progress, checkpointer,
                 signals, interrupt_after: int | None, time_budget_s: float | None):
        self.spec, self.obj, self.console, self.progress = spec, obj, console, progress
        self.checkpointer, self.signals, self.interrupt_after = (checkpointer, signals,
                                                                 interrupt_after)
        self.budget, self.started, self.generations_run = time_budget_s, time.perf_counter(), 0
        self.times = []

    def callbacks(self):
        from nao_mjx import loop

        return loop.Callbacks(on_generation=self.on_generation,
                              on_check_start=self.on_check_start, on_check=self.on_check,
                              checkpoint=self.checkpointer.save,
                              should_stop=lambda: self.signals.pending is not None)

    def on_generation(self, state, row, record, seconds):
        import numpy as np

        from nao_mjx import results as results_lib

        self.times.append(seconds)
        self.generations_run += 1
        per_generation = float(np.median(self.times[-5:]))
        left = per_generation * (self.spec.config.ga.generations - row["generation"])
        if self.budget is not None:
            left = min(left, max(0.0, self.budget - (time.perf_counter() - self.started)))
        self.progress.update(row, results_lib.verified_short(record.best),
                             self.spec.config.ga.num_children / seconds, left)
        if self.interrupt_after is not None and self.generations_run >= self.interrupt_after:
            self.signals.pending = signal.SIGINT

    def on_check_start(self, candidate):
        vcfg = self.spec.config.verify
        what = (f"the starting pose ({self.spec.started_from})" if candidate.get("start")
                else f"the best pose (F = {candidate['fitness']:.1f})")
        self.console.print(f"checking {what} in MuJoCo "
                           f"C: the nominal world and {vcfg.num_worlds} held-out worlds, "
                           f"{vcfg.final_hold_s:g} s final hold...", highlight=False,
                           soft_wrap=True)

    def on_check(self, candidate, verification, held):
        from nao_mjx import results as results_lib

        line = results_lib.holds_line(verification, self.obj, self.spec.config.fitness)
        if held:
            self.console.print(f"  it holds what it claimed: {line}", highlight=False,
                               soft_wrap=True)
        else:
            claim = ("every level" if candidate.get("start")
                     else f"its F = {candidate['fitness']:.1f}")
            self.console.print(f"  it holds less than {claim}: "
                               f"{line}; searching on", style="yellow", highlight=False,
                               soft_wrap=True)


def _evolve(spec: RunSpec, setup, state, record, checkpointer, console, interrupt_after,
            primary, signals, obj: str, first_seconds: float | None):
    """The generation loop (``loop.run_loop``) with the CLI's progress, check lines,
    checkpoints and signals; ``first_seconds``: how long G1 took (its line; None on resume).
    Returns the ``loop.Outcome``."""
    from nao_mjx import loop, sharding
    from nao_mjx import results as results_lib

    ga = spec.config.ga
    budget = 60.0 * ga.time_budget_min if ga.time_budget_min > 0 else None
    host = sharding.to_host(state)
    progress = _Progress(ga.generations, int(host.generation), budget, enabled=primary)
    if first_seconds is not None:  # G1's line (its time includes compiling the step)
        progress.update(results_lib.history_rows(host.history)[-1], "-",
                        int(host.evaluations) / first_seconds, 0.0)
    hooks = _LoopCallbacks(spec, obj, console, progress, checkpointer, signals,
                           interrupt_after, budget)
    try:
        return loop.run_loop(setup.search, state, setup.check, spec.config, record=record,
                             time_budget_s=budget, checkpoint_every=spec.checkpoint_every,
                             callbacks=hooks.callbacks(), to_host=sharding.to_host,
                             start=spec.start)
    finally:
        progress.close()
        checkpointer.close()


def _memory_check(spec: RunSpec, scene, jax) -> None:
    """Refuse, with one line, a run whose worlds (``cost.estimate``) cannot fit this
    machine's host (MuJoCo C) or device (MJX) memory."""
    from nao_mjx import cost as cost_lib

    cost = cost_lib.estimate(spec.config, spec.engine, scene.c_model.nbuffer)
    have = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    if spec.engine != "c":
        have = (jax.local_devices()[0].memory_stats() or {}).get("bytes_limit") or have
    why = cost_lib.check_fits(cost, have)
    if why is not None:
        raise UsageError(f"--population {spec.config.ga.population_size}: {why}")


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

    try:
        backend = jax.default_backend()
    except RuntimeError as err:  # JAX_PLATFORMS naming a backend that is not here
        raise UsageError(f"JAX could not start a backend ({str(err).splitlines()[0]}); check "
                         "JAX_PLATFORMS") from None
    spec = resolve(args, backend)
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
    # What makes the run: a resume with other settings is refused (the time budget may change:
    # it only says when to stop).
    identity = config_lib.to_dict(cfg)
    identity["ga"].pop("time_budget_min")
    meta = {"object": args.object, "true_height_cm": spec.height_cm, "seed": spec.seed,
            "engine": spec.engine, "config": identity,
            "start_pose": None if spec.start is None else [float(x) for x in spec.start]}
    checkpointer = ckpt_lib.Checkpointer(spec.out / rundir.CHECKPOINTS, meta,
                                         leaving_on_error=True)
    if args.resume:
        try:
            checkpointer.check_meta()  # another run's or damaged: say so before discovery
        except ckpt_lib.CheckpointError as err:
            _leave_quietly(f"error: {err}", EXIT_USAGE, checkpointer.error_fd)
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
    from nao_mjx import cost as cost_lib
    from nao_mjx import independent, loop, mujoco_c, runtime, sharding
    from nao_mjx import results as results_lib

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
                  f"pose), seed {spec.seed}, fitness: {engine_name}, search from "
                  f"{spec.started_from or 'random sitting poses'}"
                  + (f" over {jax.process_count()} processes" if jax.process_count() > 1
                     else ""), highlight=False, soft_wrap=True)
    console.print(cost_lib.estimate(cfg, spec.engine, scene.c_model.nbuffer).summary(),
                  highlight=False, soft_wrap=True)
    found = _discover(spec, scene, console, args.engine)
    if found is None:
        return EXIT_FAILED

    t_found = time.perf_counter()
    setup = loop.prepare(scene, cfg, seed=spec.seed, engine=spec.engine,
                         seat_height_cm=found.height_cm, mesh=mesh, start=spec.start)
    key = jax.random.PRNGKey(spec.seed)
    record = loop.Record()
    if args.resume:
        template = jax.tree.map(lambda a: np.zeros(a.shape, a.dtype),
                                jax.eval_shape(setup.search.init, key))
        try:
            state, saved = checkpointer.restore(template)
        except ckpt_lib.CheckpointError as err:
            _leave_quietly(f"error: {err}", EXIT_USAGE, checkpointer.error_fd)
        record = loop.Record.from_json(saved) if saved is not None else record
        console.print(f"resumed at generation {int(np.asarray(state.generation))}",
                      highlight=False)
    else:
        console.print(f"generation 1: drawing {cfg.ga.num_children} placeable poses and "
                      "scoring them (the first call compiles the search step)...",
                      highlight=False, soft_wrap=True)
        state = setup.search.init(key)
        jax.block_until_ready(state)
    first_seconds = None if args.resume else time.perf_counter() - t_found
    signals.deferred = True  # from here on a signal ends the running generation first
    try:
        if not args.resume:
            checkpointer.save(state, record)
        t_ga = time.perf_counter()
        outcome = _evolve(spec, setup, state, record, checkpointer, console, interrupt_after,
                          primary, signals, args.object, first_seconds)
    except ckpt_lib.CheckpointError as err:
        # orbax's writer threads may still touch the failed save and its closed event loop
        # (tracebacks, sent nowhere by ``save``) while its unfinished folder is removed: the
        # one line goes to the terminal's stderr (``error_fd``); then leave at once.
        sys.stdout.flush()
        os.write(checkpointer.error_fd, f"error: {err}\n".encode(errors="backslashreplace"))
        checkpointer.drop_unfinished()
        os._exit(EXIT_FAILED)
    finally:
        if setup.fitness.host is not None:
            setup.fitness.host.close()
    if outcome.reason == "stopped":
        console.print(f"interrupted: checkpoint at generation "
                      f"{int(sharding.to_host(outcome.state.generation))} in "
                      f"{checkpointer.directory}; continue with --resume", highlight=False)
        return 128 + int(signals.pending)  # 130 SIGINT, 143 SIGTERM
    t_done = time.perf_counter()
    state = sharding.to_host(outcome.state)  # numpy from here on (every process gathers)
    reached = outcome.record.verified_fitness >= cfg.ga.target_fitness - 1e-6
    if not primary:  # every process ran the same checks: the same status
        return 0 if reached else EXIT_BELOW_TARGET
    timings = {"start_and_discovery": t_found - t_start,
               "initial_set_and_checkpoint": t_ga - t_found, "search": t_done - t_ga}
    result = results_lib.run_result(
        spec._asdict(), args.object, found, state, outcome.record, outcome.reason, cfg,
        timings, wall_s=t_done - t_start, device=device_name, engine_detail=engine_name,
        device_count=n_devices, process_count=jax.process_count(), resumed=bool(args.resume),
        started_from=spec.started_from)
    # A verified F = 1 re-tested apart from the protocol (a harsher test, ~2 s); None below.
    result["independent_check"] = independent.vouch(
        args.object, spec.height_cm, result["best_pose"],
        result["verification"]["verified_fitness"])
    if not _write_outputs(spec, scene, found, state, outcome.record, result, console,
                          no_video=not args.video):
        return EXIT_FAILED
    if signals.pending is not None:  # it came while the results were written: they are whole
        console.print("interrupted: the results above were written in full first",
                      highlight=False)
        return 128 + int(signals.pending)
    return 0 if result["reached_target"] else EXIT_BELOW_TARGET


def _write_outputs(spec: RunSpec, scene, found, state, record, result: dict, console,
                   no_video: bool = False) -> bool:
    """The run's files (all or nothing) and the summary table: the result is the best
    checked pose (``record.best``). False when the files could not be written (one line)."""
    import numpy as np
    from rich.console import Console

    from nao_mjx import config as config_lib
    from nao_mjx import verification
    from nao_mjx import results as results_lib

    cfg = spec.config
    best = np.asarray(record.best["genome"], np.float32)
    joints = results_lib.best_pose_result(best, (cfg.fitness.head_yaw_rad,
                                                 cfg.fitness.head_pitch_rad))
    picture = record.best["verification"]["picture_qpos"]

    def render(path):
        from nao_mjx import discover as discover_lib
        from nao_mjx.render import render_png

        if picture is None:
            qpos, ctrl = verification.seated_state(scene, cfg, best, found.height_cm, settle=False)
        else:
            qpos, ctrl = np.asarray(picture), None
        render_png(scene, qpos, path, camera=discover_lib.side_camera(), width=640,
                   height=480, ctrl=ctrl)

    def film(mp4, gif):
        from nao_mjx import video

        console.print("filming the check of the result (best_pose.mp4, best_pose.gif)...",
                      highlight=False)
        key = verification.verification_key(spec.seed, record.best["verification"]["check"])
        trace = video.record(scene, cfg, best, key, 0, seat_height_cm=found.height_cm)
        video.write_video(scene, trace, mp4, gif=gif)

    rows = results_lib.history_rows(np.asarray(state.history))
    try:
        names = results_lib.write_results(spec.out, result, rows, config_lib.to_dict(cfg),
                                          joints, render=render, checks=record.log,
                                          film=None if no_video else film)
    except OSError as err:
        console.print(f"error: cannot write the results to {spec.out}: "
                      f"{err.strerror or err}; the checkpoints stay (--resume writes them "
                      "again)", style="bold red", highlight=False, soft_wrap=True)
        return False
    if result["verification"]["verified_fitness"] < cfg.ga.target_fitness - 1e-6:
        console.print(f"note: {results_lib.short_of_target_line(result, cfg)}",
                      style="bold yellow", highlight=False, soft_wrap=True)
    if str(result.get("independent_check") or "").startswith("fell"):
        console.print(f"note: the pose holds the protocol's levels, but the independent check "
                      f"(a harsher test written apart from it) says: it "
                      f"{result['independent_check']}; another --seed or a longer "
                      "--time-budget may find a sturdier pose",
                      style="bold yellow", highlight=False, soft_wrap=True)
    Console().print(results_lib.summary_table(result, names, spec.out))
    return True


def _leave_quietly(line: str, status: int, fd: int = 2):
    """Say ``line`` on ``fd`` (the terminal's stderr: ``Checkpointer.error_fd``) and end the
    process now: orbax's threads, left over from a failed read, would print tracebacks at a
    normal exit (and the run's lock goes with the process)."""
    sys.stdout.flush()
    sys.stderr.flush()
    os.write(fd, (line + "\n").encode(errors="backslashreplace"))
    os.dup2(os.open(os.devnull, os.O_WRONLY), 2)
    os._exit(status)


# What MuJoCo accepts in MUJOCO_GL (its import fails on anything else).
GL_BACKENDS = ("egl", "osmesa", "glfw", "glx", "disable")


def main(argv=None) -> int:
    gl = os.environ.get("MUJOCO_GL")
    if gl is not None and gl.lower() not in GL_BACKENDS:
        print(f"error: MUJOCO_GL={gl!r} is not one of {', '.join(GL_BACKENDS)} (unset it to "
              "let nao_mjx pick EGL where it loads)", file=sys.stderr)
        return EXIT_USAGE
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
