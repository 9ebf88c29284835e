"""What a user sees and does while a run goes: the run's first lines (``header``), the
per-generation progress (``Progress``), the lines of each check (``CheckLines``; the starting
poses', before G1: ``step_zero``), the checkpoints (``LoopCallbacks``, the CLI's side of
``loop.run_loop``), and Ctrl-C / SIGTERM (``Signals``)."""

from __future__ import annotations

import os
import signal
import sys
import time


def header(args, spec, scene, n_devices: int, console) -> tuple[str, str]:
    """The run's first lines (what runs where, what it costs); returns (device, engine) in
    words for result.json."""
    import jax

    from nao_mjx import cost as cost_lib
    from nao_mjx import mujoco_c
    from nao_mjx.scene import resolve_impl

    cfg = spec.config
    device = jax.local_devices()[0]
    device_name = f"{device.platform}:{getattr(device, 'device_kind', '?')}"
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
    if spec.starts and args.start is None:  # begun from the atlas: what it found there
        from nao_mjx import atlas_notes

        for line in (atlas_notes.outlook(args.object, spec.height_cm,
                                         target=cfg.ga.target_fitness),
                     atlas_notes.contact_note(args.object, spec.height_cm)):
            if line:
                console.print(f"note: {line}", highlight=False, soft_wrap=True)
    console.print(cost_lib.estimate(cfg, spec.engine, scene.c_model.nbuffer).summary(),
                  highlight=False, soft_wrap=True)
    return device_name, engine_name


class Progress:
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


class Signals:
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


class CheckLines:
    """What each MuJoCo C check found, in a line or two (the hooks ``on_check_start`` and
    ``on_check`` of ``loop.Callbacks``; also for the starting poses' checks before G1, and
    ``on_start_skipped`` for a start that is a pose step 0 has checked)."""

    def __init__(self, spec, obj: str, console):
        self.spec, self.obj, self.console = spec, obj, console

    def callbacks(self):
        from nao_mjx import loop

        return loop.Callbacks(on_check_start=self.on_check_start, on_check=self.on_check,
                              on_start_skipped=self.on_start_skipped)

    def on_start_skipped(self, source, same_as):
        self.console.print(f"not checked again: the starting pose ({source}) is the pose "
                           f"({same_as}) checked above, and that check stands",
                           highlight=False, soft_wrap=True)

    def on_check_start(self, candidate):
        vcfg = self.spec.config.verify
        start = candidate.get("start")
        what = (f"the starting pose ({start if isinstance(start, str) else self.spec.started_from})"
                if start else f"the best pose (F = {candidate['fitness']:.1f})")
        from nao_mjx.shares import SHARE_FLOOR

        screen = (f"; where it holds every level, {vcfg.screen_worlds} fresh worlds more, "
                  f"each on its own ({SHARE_FLOOR * 100:g} % must hold)" if vcfg.screen_worlds
                  else "")
        self.console.print(f"checking {what} in MuJoCo "
                           f"C: the nominal world and {vcfg.num_worlds} held-out worlds, "
                           f"{vcfg.final_hold_s:g} s final hold{screen}...", highlight=False,
                           soft_wrap=True)

    def on_check(self, candidate, verification, held):
        from nao_mjx import summary

        line = summary.holds_line(verification, self.obj, self.spec.config.fitness)
        if held:
            self.console.print(f"  it holds what it claimed: {line}", highlight=False,
                               soft_wrap=True)
        else:
            claim = ("every level" if candidate.get("start")
                     else f"its F = {candidate['fitness']:.1f}")
            self.console.print(f"  it holds less than {claim}: "
                               f"{line}; searching on", style="yellow", highlight=False,
                               soft_wrap=True)


class LoopCallbacks:
    """The CLI's side of ``loop.run_loop``: progress lines, what each check found
    (``CheckLines``), checkpoints and signals (``--interrupt-after`` stands in for a signal in
    tests)."""

    def __init__(self, spec, obj: str, console, progress: Progress, checkpointer,
                 signals, interrupt_after: int | None, time_budget_s: float | None):
        self.spec, self.progress = spec, progress
        self.checkpointer, self.signals, self.interrupt_after = (checkpointer, signals,
                                                                 interrupt_after)
        self.budget, self.started, self.generations_run = time_budget_s, time.perf_counter(), 0
        self.times = []
        self.lines = CheckLines(spec, obj, console)

    def callbacks(self):
        from nao_mjx import loop

        return loop.Callbacks(on_generation=self.on_generation,
                              on_check_start=self.lines.on_check_start,
                              on_check=self.lines.on_check,
                              checkpoint=self.checkpointer.save,
                              should_stop=lambda: self.signals.pending is not None)

    def on_generation(self, state, row, record, seconds):
        import numpy as np

        from nao_mjx import summary

        self.times.append(seconds)
        self.generations_run += 1
        per_generation = float(np.median(self.times[-5:]))
        left = per_generation * (self.spec.config.ga.generations - row["generation"])
        if self.budget is not None:
            left = min(left, max(0.0, self.budget - (time.perf_counter() - self.started)))
        self.progress.update(row, summary.verified_short(record.best),
                             self.spec.config.ga.num_children / seconds, left)
        if self.interrupt_after is not None and self.generations_run >= self.interrupt_after:
            self.signals.pending = signal.SIGINT


def discover(spec, scene, console, engine: str):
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


def step_zero(spec, scene, seat_height_cm: float, check, obj: str, console, *,
              run_checks: bool = True):
    """Step 0 of a run (``start.step_zero`` of ``spec.starts``, carried to the discovered
    ``seat_height_cm``, with ``check``: ``loop.make_check``), before the fitness is built and
    G1 drawn, with its lines: each starting pose checked. Returns the ``start.StepZero``."""
    from nao_mjx import start

    lines = CheckLines(spec, obj, console)
    zero = start.step_zero(scene, spec.starts, spec.config, check, seat_height_cm,
                           callbacks=lines.callbacks(), run_checks=run_checks)
    if zero.held:
        console.print("the starting pose holds every level: no search needed",
                      highlight=False)
    return zero


def run_loop(spec, setup, state, record, checkpointer, console, interrupt_after,
             primary, signals, obj: str, first_seconds: float | None):
    """The generation loop (``loop.run_loop``) with the CLI's progress, check lines,
    checkpoints and signals; ``first_seconds``: how long G1 took (its line; None on resume).
    Returns the ``loop.Outcome``."""
    from nao_mjx import loop, sharding
    from nao_mjx import results as results_lib

    ga = spec.config.ga
    budget = 60.0 * ga.time_budget_min if ga.time_budget_min > 0 else None
    host = sharding.to_host(state)
    progress = Progress(ga.generations, int(host.generation), budget, enabled=primary)
    if first_seconds is not None:  # G1's line (its time includes compiling the step)
        record = loop.with_stats(record or loop.Record(), host)
        progress.update(results_lib.history_rows([record.history[-1]])[0], "-",
                        int(host.evaluations) / first_seconds, 0.0)
    hooks = LoopCallbacks(spec, obj, console, progress, checkpointer, signals,
                          interrupt_after, budget)
    try:
        return loop.run_loop(setup.search, state, setup.check, spec.config, record=record,
                             time_budget_s=budget, checkpoint_every=spec.checkpoint_every,
                             callbacks=hooks.callbacks(), to_host=sharding.to_host)
    finally:
        progress.close()
        checkpointer.close()
