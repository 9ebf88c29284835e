"""The evolve CLI's flags and what a run is (``RunSpec``), all checked before any JAX work,
distributed start-up or writing; and the checks that need this machine (devices, engine,
memory). A user mistake raises ``UsageError``: one line, exit status 2."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import NamedTuple

ENGINES = ("auto", "mjx", "c")
# Seeds are jax.random.PRNGKey seeds: one 32-bit word (a larger seed would silently wrap).
MAX_SEED = 2**32 - 1

class UsageError(Exception):
    """A user mistake: one line on stderr, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage + message)
        raise UsageError(message)


def build_parser(description: str | None = None) -> argparse.ArgumentParser:
    from nao_mjx import atlas
    from nao_mjx.config import PRESETS, STRATEGIES
    from nao_mjx.scene import HEIGHT_RANGE_CM, OBJECTS

    lo, hi = HEIGHT_RANGE_CM
    p = _Parser(prog="python -m nao_mjx.evolve", description=description,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--object", required=True, metavar="{" + ",".join(OBJECTS) + "}",
                   help="the object to sit on")
    p.add_argument("--height", required=True, metavar="CM",
                   help=f"the object's true height in centimetres, {lo:g} to {hi:g} "
                        "(the robot discovers it; this builds the world)")
    p.add_argument("--preset", default=None, metavar="{" + ",".join(PRESETS) + "}",
                   help="named settings in configs/ (default: cpu on a CPU, gpu on a GPU)")
    p.add_argument("--config", default=None, nargs="+", action="extend", metavar="PATH.toml",
                   help="TOML overrides applied over the preset, one file after another "
                        "(--config A.toml B.toml: B's keys over A's; unknown keys are errors)")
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
                   help="continue from the pose of an earlier run's result.json for the "
                        "same object (e.g. a neighbouring height's verified pose, its legs "
                        "carried to this height; checked first; the cmaes strategy)")
    p.add_argument("--init", default="atlas", metavar="{atlas,random}",
                   help="where the cmaes search starts: atlas (default): at the shipped "
                        "atlas's pose for the height, or between entries at its neighbours' "
                        "(the nearest below and above within "
                        f"{atlas.REACH_CM:g} cm, then the next pair), each checked first, "
                        "the robot set down where they were (their hips over the object's "
                        "centre or ahead of it, unless --config sets fitness.seat_offset_x_m), "
                        "or random poses where there is none; random: from random sitting "
                        "poses")
    _add_run_flags(p)
    return p


def _add_run_flags(p: argparse.ArgumentParser) -> None:
    """The flags of where a run writes, how it resumes and on which devices it runs."""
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


def positive_int(text, name, minimum=1, maximum=None):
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
    # Poses to begin from (``start.Start``: --start's, or --init atlas's entries around the
    # height), checked in order at step 0; () for none.
    starts: tuple = ()
    started_from: str | None = None  # where they came from, in words (the header)


def resolve(args, backend: str) -> RunSpec:
    """The ``RunSpec`` of parsed flags on a JAX ``backend`` (cpu, gpu, ...)."""
    from nao_mjx import config as config_lib
    from nao_mjx import placement, protocol
    from nao_mjx import scene as scene_lib

    try:
        scene_lib.check_object(args.object)
        height = scene_lib.check_height_cm(args.height)
    except scene_lib.SceneError as err:
        raise UsageError(str(err)) from None
    seed = positive_int(args.seed, "--seed", minimum=0, maximum=MAX_SEED)
    every = positive_int(args.checkpoint_every, "--checkpoint-every")
    if args.engine not in ENGINES:
        raise UsageError(f"--engine must be one of {', '.join(ENGINES)}, got {args.engine!r}")
    preset = config_lib.default_preset(backend) if args.preset is None else args.preset
    try:
        cfg = config_lib.load_preset(preset)  # an empty --preset is an unknown one
        cfg = config_lib.load_tomls(args.config, cfg)
        ga = {}
        if args.strategy is not None:
            ga["strategy"] = args.strategy
        if args.population is not None:
            ga["population_size"] = positive_int(args.population, "--population")
        if args.generations is not None:
            ga["generations"] = positive_int(args.generations, "--generations")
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
    keep = _names_placement(args.config)
    starts, started_from = _starts(args, cfg, height, keep)
    cfg = placement.as_starts_were(cfg, starts, keep=keep)
    out = Path(args.out or f"runs/{args.object}{height:g}cm-{preset}-seed{seed}")
    try:  # orbax and the results' JSON name files in UTF-8: a byte it cannot name is refused
        str(out).encode("utf-8")
    except UnicodeEncodeError:
        raise UsageError(f"--out {ascii(str(out))} is not UTF-8 text") from None
    return RunSpec(cfg, preset, height, seed, out, every, args.engine, starts, started_from)


def _names_placement(paths) -> bool:
    """Does a ``--config`` TOML (already read and checked) set where the hips go
    (``fitness.seat_offset_x_m``)? Then the run keeps it; else it is set down where its
    starting poses were (``nao_mjx.placement``)."""
    import tomllib

    from nao_mjx import placement

    def names(path):
        with open(path, "rb") as f:
            return placement.KEY in tomllib.load(f).get("fitness", {})

    return any(names(path) for path in paths or ())


def _starts(args, cfg, height_cm: float, keep: bool):
    """The poses the run begins from (``start.Start`` values) and where they came from, in words:
    ``--start``'s result (at the seat height it was found at), the atlas's entries at or
    around the height (``--init atlas``, the cmaes strategy: ``atlas.starts_for``; of the
    ``--config``'s placement where ``keep``, else the first start's), or ((), None)."""
    from nao_mjx import start as start_lib

    if args.init not in ("atlas", "random"):
        raise UsageError(f"--init must be atlas or random, got {args.init!r}")
    if args.start is not None:
        try:  # at the seat height it was found at: step 0 carries it to the run's
            _, start = start_lib.from_result(args.start, [args.object])
        except ValueError as err:
            raise UsageError(str(err) if str(err).startswith("--start") else
                             f"--start: {err}") from None
        if cfg.ga.strategy != "cmaes":
            raise UsageError(f"--start continues CMA-ES: the strategy is {cfg.ga.strategy}")
        return (start,), start.source
    if args.init == "random" or cfg.ga.strategy != "cmaes":
        return (), None  # the other strategies draw their own first generation
    from nao_mjx import atlas

    try:
        ahead = cfg.fitness.seat_offset_x_m if keep else None
        starts = tuple(atlas.starts_for(args.object, height_cm, ahead_m=ahead))
    except (OSError, ValueError, KeyError) as err:  # a damaged shipped atlas: say, go on
        print(f"warning: the shipped atlas could not be read ({err}); starting from random "
              "poses", file=sys.stderr)
        return (), None
    return starts, (" or ".join(s.source for s in starts) or None)


def devices(args, jax):
    """(mesh or None, device count) of the flags; the multi-process mesh spans every process."""
    from nao_mjx import sharding

    local = jax.local_devices()
    if jax.process_count() > 1:
        if args.devices is not None:
            raise UsageError("--devices: with several processes every device of every "
                             "process is used")
        return sharding.population_mesh(devices=jax.devices()), len(jax.devices())
    n = len(local) if args.devices is None else positive_int(args.devices, "--devices")
    if n > len(local):
        raise UsageError(f"--devices {n}: only {len(local)} local device"
                         f"{'s' if len(local) > 1 else ''} here")
    return (sharding.population_mesh(n, local) if n > 1 else None), n


def memory_check(spec: RunSpec, scene, jax) -> None:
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


def check_flags(args, settings) -> tuple[int | None, int]:
    """Every flag, the config and ``--out``, checked before any JAX work, distributed
    start-up or writing (the backend only picks the default preset: checked with the CPU's
    first). Returns (``--interrupt-after`` or None, the start-up timeout in s)."""
    from nao_mjx import rundir, sharding

    checked = resolve(args, "cpu")
    interrupt_after = (None if args.interrupt_after is None
                       else positive_int(args.interrupt_after, "--interrupt-after"))
    if args.devices is not None:
        positive_int(args.devices, "--devices")
    if args.engine == "c" and settings is not None and settings[1] > 1:
        raise UsageError("--engine c runs on one host's cores: several processes need "
                         "--engine mjx (or auto)")
    try:
        rundir.inspect(checked.out, resume=args.resume, overwrite=args.overwrite)
    except rundir.RunDirError as err:
        raise UsageError(str(err)) from None
    timeout = (sharding.STARTUP_TIMEOUT_S if args.startup_timeout is None
               else positive_int(args.startup_timeout, "--startup-timeout"))
    return interrupt_after, timeout


def settle_engine(spec: RunSpec, mesh, jax) -> RunSpec:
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
