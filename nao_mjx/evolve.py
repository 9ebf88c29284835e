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

import os
import signal
import sys
import time

from nao_mjx.flags import (RunSpec, UsageError, build_parser, check_flags, devices,
                           memory_check, resolve, settle_engine)
from nao_mjx import progress
from nao_mjx.progress import Signals

EXIT_USAGE = 2
EXIT_FAILED = 1
EXIT_BELOW_TARGET = 3  # finished; the result holds less than the target (the summary says what)


def _start_jax(args):
    """Distributed start-up (before any other JAX call) and the flags checked first; returns
    (jax, ``--interrupt-after``) or None when a peer could not be reached (said)."""
    from nao_mjx import runtime

    runtime.prepare_xla_env()
    from nao_mjx import sharding

    try:
        settings = sharding.distributed_settings(args.coordinator, args.num_processes,
                                                 args.process_id)
    except ValueError as err:
        raise UsageError(str(err)) from None
    interrupt_after, timeout = check_flags(args, settings)
    try:
        sharding.initialize_distributed(settings, timeout)
    except sharding.DistributedError as err:
        print(f"error: {err}", file=sys.stderr)
        return None
    import jax

    try:
        jax.default_backend()
    except RuntimeError as err:  # JAX_PLATFORMS naming a backend that is not here
        raise UsageError(f"JAX could not start a backend ({str(err).splitlines()[0]}); check "
                         "JAX_PLATFORMS") from None
    return jax, interrupt_after


def _checkpointer(args, spec: RunSpec):
    """The run's checkpointer; on ``--resume`` its meta is checked before discovery (another
    run's or a damaged one: one line, exit 2). A resume with other settings is refused (the
    time budget may change: it only says when to stop)."""
    from nao_mjx import checkpoint as ckpt_lib
    from nao_mjx import config as config_lib
    from nao_mjx import rundir

    identity = config_lib.to_dict(spec.config)
    identity["ga"].pop("time_budget_min")
    meta = {"object": args.object, "true_height_cm": spec.height_cm, "seed": spec.seed,
            "engine": spec.engine, "config": identity,
            "start_poses": [[float(x) for x in s.genome] for s in spec.starts]}
    checkpointer = ckpt_lib.Checkpointer(spec.out / rundir.CHECKPOINTS, meta,
                                         leaving_on_error=True)
    if args.resume:
        try:
            checkpointer.check_meta()
        except ckpt_lib.CheckpointError as err:
            ckpt_lib.leave_quietly(f"error: {err}", EXIT_USAGE, checkpointer.error_fd)
    return checkpointer


def run(args, signals: Signals) -> int:
    """The pipeline; returns the exit status. User mistakes raise ``UsageError``."""
    started = _start_jax(args)
    if started is None:
        return EXIT_FAILED
    jax, interrupt_after = started
    from nao_mjx import rundir, sharding

    spec = resolve(args, jax.default_backend())
    mesh, n_devices = devices(args, jax)
    spec = settle_engine(spec, mesh, jax)
    primary = sharding.is_primary()
    import contextlib
    import io

    # MJX prints "Failed to import warp" (its optional Warp back end) on import: not news.
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx  # noqa: F401
    from nao_mjx import scene as scene_lib

    scene = scene_lib.build_scene(args.object, spec.height_cm, physics=spec.config.physics,
                                  config=spec.config.scene)
    memory_check(spec, scene, jax)
    checkpointer = _checkpointer(args, spec)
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


def _first_state(args, spec: RunSpec, setup, checkpointer, console):
    """(search state, loop record) to start the loop from: the latest checkpoint on
    ``--resume``, else G1 drawn and scored (the first call compiles the search step)."""
    import jax
    import numpy as np

    from nao_mjx import checkpoint as ckpt_lib
    from nao_mjx import loop

    key = jax.random.PRNGKey(spec.seed)
    if not args.resume:
        console.print(f"generation 1: drawing {spec.config.ga.num_children} placeable poses "
                      "and scoring them (the first call compiles the search step)...",
                      highlight=False, soft_wrap=True)
        return jax.block_until_ready(setup.search.init(key)), loop.Record()
    template = jax.tree.map(lambda a: np.zeros(a.shape, a.dtype),
                            jax.eval_shape(setup.search.init, key))
    try:
        state, saved = checkpointer.restore(template)
    except ckpt_lib.CheckpointError as err:
        ckpt_lib.leave_quietly(f"error: {err}", EXIT_USAGE, checkpointer.error_fd)
    console.print(f"resumed at generation {int(np.asarray(state.generation))}",
                  highlight=False)
    return state, loop.Record.from_json(saved) if saved is not None else loop.Record()


def _pipeline(args, spec, scene, mesh, n_devices, primary, checkpointer, interrupt_after,
              signals) -> int:
    """Discovery, the search, verification and the results of a claimed run."""
    import jax
    from rich.console import Console

    from nao_mjx import checkpoint as ckpt_lib
    from nao_mjx import loop, runtime

    if jax.process_count() == 1:
        # Not with several processes: only process 0 writes the cache, so the others would
        # compile what it loads, reach the first collective late, and gloo allows 30 s.
        runtime.enable_compilation_cache()
    console = Console(stderr=True, quiet=not primary)
    t_start = time.perf_counter()
    names = progress.header(args, spec, scene, n_devices, console)
    found = progress.discover(spec, scene, console, args.engine)
    if found is None:
        return EXIT_FAILED
    t_found = time.perf_counter()
    setup = None  # step 0, before G1: the starting poses are carried and checked first
    check = loop.make_check(scene, spec.config, spec.seed, found.height_cm)
    zero = progress.step_zero(spec, scene, found.height_cm, check, args.object, console,
                              run_checks=not args.resume)  # (a resumed run's checkpoint has them)
    record = zero.record
    spec = spec._replace(starts=zero.starts)  # carried: the result names the one it began from
    t_checked = time.perf_counter()
    outcome = loop.Outcome(None, record, "verified") if zero.held else None
    try:
        if outcome is None:
            setup = loop.prepare(scene, spec.config, seed=spec.seed, engine=spec.engine,
                                 seat_height_cm=found.height_cm, mesh=mesh,
                                 start=zero.genome)
            state, restored = _first_state(args, spec, setup, checkpointer, console)
            record = record or restored
            first_seconds = None if args.resume else time.perf_counter() - t_checked
            signals.deferred = True  # from here on a signal ends the running generation first
            if not args.resume:
                checkpointer.save(state, record)
        t_ga = time.perf_counter()
        if outcome is None:
            outcome = progress.run_loop(spec, setup, state, record, checkpointer, console,
                                        interrupt_after, primary, signals, args.object,
                                        first_seconds)
    except ckpt_lib.CheckpointError as err:
        checkpointer.leave_after_failed_save(err, EXIT_FAILED)
    finally:
        if setup is not None and setup.fitness.host is not None:
            setup.fitness.host.close()
    timings = {"start_and_discovery": t_found - t_start,
               "start_pose_check": t_checked - t_found,
               "initial_set_and_checkpoint": t_ga - t_checked,
               "search": time.perf_counter() - t_ga}
    return _finish(args, spec, scene, found, outcome, timings, names, n_devices, primary,
                   console, checkpointer, signals)


def _finish(args, spec: RunSpec, scene, found, outcome, timings: dict, names, n_devices,
            primary, console, checkpointer, signals) -> int:
    """The ended loop's exit status, and on the primary process its result written (the best
    verified pose, re-tested apart from the protocol where it holds F = 1)."""
    import jax

    from nao_mjx import independent, loop, outputs, sharding
    from nao_mjx import results as results_lib

    if outcome.reason == "stopped":
        console.print(f"interrupted: checkpoint at generation "
                      f"{int(sharding.to_host(outcome.state.generation))} in "
                      f"{checkpointer.directory}; continue with --resume", highlight=False)
        return 128 + int(signals.pending)  # 130 SIGINT, 143 SIGTERM
    state = sharding.to_host(outcome.state)  # numpy from here on (every process gathers)
    reached = outcome.record.verified_fitness >= spec.config.ga.target_fitness - 1e-6
    if not primary:  # every process ran the same checks: the same status
        return 0 if reached else EXIT_BELOW_TARGET
    result = results_lib.run_result(
        spec._asdict(), args.object, found, state, outcome.record, outcome.reason,
        spec.config, timings, scene=scene, wall_s=sum(timings.values()), device=names[0],
        engine_detail=names[1], device_count=n_devices, process_count=jax.process_count(),
        resumed=bool(args.resume),
        started_from=getattr(loop.search_start(outcome.record, spec.starts), "source", None))
    # A verified F = 1 re-tested apart from the protocol (a harsher test, ~2 s); None below.
    result["independent_check"] = independent.vouch(
        args.object, spec.height_cm, result["best_pose"],
        result["verification"]["verified_fitness"], spec.config.fitness.seat_offset_x_m)
    if not outputs.write_outputs(spec, scene, found, state, outcome.record, result, console,
                                 no_video=not args.video):
        return EXIT_FAILED
    if signals.pending is not None:  # it came while the results were written: they are whole
        console.print("interrupted: the results above were written in full first",
                      highlight=False)
        return 128 + int(signals.pending)
    return 0 if result["reached_target"] else EXIT_BELOW_TARGET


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
    signals = Signals()
    try:
        args = build_parser(__doc__).parse_args(argv)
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
