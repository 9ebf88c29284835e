"""Search variants against each other on the CLI's criterion: verified poses.

Each variant (``--variants``: a name, optionally ``name:key=value,key=value`` with config keys
such as ``ga.strategy=random`` or ``ga.symmetric=true``, applied over ``--preset``;
``start=RESULT.json`` continues from that result's pose, ``start=atlas`` from the shipped
atlas's entries around the height, discovered and carried to it as ``evolve --init atlas``
does) runs the
CLI's loop (``nao_mjx.loop.run_loop``: the search, the MuJoCo C check of every pose that claims
more than the best checked pose holds, the stop at a verified target) for each seed, with the
preset's budget (``--generations``; ``--time-budget`` minutes where given). Per variant: the
seeds that end with a verified F = 1, evaluations and wall seconds to the first verified F = 1
(median; a seed that never gets there counts as the budget + 1), the verified F at the end
(median), and Mann-Whitney U tests against ``--baseline`` of the evaluations to a verified
F = 1 and of the final verified F (two-sided). ``--jobs N`` runs N seeds at a time, each on
``cores / N`` threads (a many-core host standing in for N small machines: say which in every
figure). A plot of the best verified F so far against evaluations (median, quartiles).

  python benchmarks/bench_search.py --object ball --height 15 --seeds 15 \\
      --variants random:ga.strategy=random cmaes cmaes-sym:ga.symmetric=true \\
      --baseline random --log runs.jsonl --plot search.png
"""

from __future__ import annotations

import json
import os
import time

import numpy as np
from _cli import device_info, print_markdown, scene_parser, write_csv

TARGET = 1.0


def parse_variant(text: str) -> tuple[str, dict]:
    """``name[:sec.key=value,...]`` -> (name, nested overrides); values are TOML scalars, or
    bare words for strings (``ga.strategy=random``)."""
    import tomllib

    name, _, spec = text.partition(":")
    overrides: dict = {}
    for item in filter(None, spec.split(",")):
        key, _, value = item.partition("=")
        if key.strip() == "start":  # continuation from a result.json's pose
            overrides["start"] = value.strip()
            continue
        section, _, field = key.strip().partition(".")
        if not field:
            raise ValueError(f"variant {name}: {key!r} is not section.key")
        try:
            parsed = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            parsed = value.strip()
        overrides.setdefault(section, {})[field] = parsed
    return name, overrides


def atlas_starts(job: dict, cfg):
    """(the atlas's starts for the job's object and height, ``cfg`` set down where they were),
    as ``evolve --init atlas``: a placement the variant or ``extra`` names
    (``job["named_placement"]``) is kept and only entries set down there are offered; else
    the run is set down where the nearest entries were (3 cm ahead of the ball's top at the
    frontier)."""
    from nao_mjx import atlas, placement

    named = bool(job.get("named_placement"))
    starts = atlas.starts_for(job["object"], job["height"],
                              ahead_m=cfg.fitness.seat_offset_x_m if named else None)
    return starts, placement.as_starts_were(cfg, starts, keep=named)


def run_one(job: dict) -> dict:
    """One (variant, seed) through the loop; a dict of what it reached (JSON-ready)."""
    import jax

    from nao_mjx import config as config_lib
    from nao_mjx import loop
    from nao_mjx import scene as scene_lib
    from nao_mjx import summary

    from nao_mjx import results as results_lib

    cfg = config_lib.merge(config_lib.load_preset(job["preset"]), job["overrides"])
    scene = scene_lib.build_scene(job["object"], job["height"], physics=cfg.physics,
                                  config=cfg.scene)
    starts, seat_cm = (), None
    t0 = time.perf_counter()
    if job.get("start") == "atlas":  # as evolve --init atlas: the atlas's entries around the
        from nao_mjx import discover  # height, their legs carried to the discovered height

        seat_cm = discover.discover_c(scene, cfg.discovery)[0].height_cm
        starts, cfg = atlas_starts(job, cfg)
    elif job.get("start"):
        with open(job["start"]) as f:
            starts = loop.as_starts(results_lib.genome_of_pose_table(json.load(f)["best_pose"]))
    curve, first, state_evals = [], {}, [0]

    def on_check(candidate, verification, held):
        curve.append((state_evals[0], verification["verified_fitness"],
                      round(time.perf_counter() - t0, 2)))

    def on_generation(state, row, record, seconds):
        state_evals[0] = int(row["evaluations"])

    hooks = loop.Callbacks(on_generation=on_generation, on_check=on_check)
    setup = None  # step 0, before anything is built, as the CLI: the starts carried, checked
    check = loop.make_check(scene, cfg, job["seed"], seat_cm, nthread=job.get("nthread"))
    zero = loop.step_zero(scene, starts, cfg, check, seat_cm, callbacks=hooks)
    record = zero.record or loop.Record()
    if zero.held:
        out = loop.Outcome(None, record, "verified")
    else:
        setup = loop.prepare(scene, cfg, seed=job["seed"], engine=job["engine"],
                             seat_height_cm=seat_cm, nthread=job.get("nthread"),
                             start=zero.genome)
        state = setup.search.init(jax.random.PRNGKey(job["seed"]))
        state_evals[0] = int(state.evaluations)
        budget = 60.0 * cfg.ga.time_budget_min if cfg.ga.time_budget_min > 0 else None
        out = loop.run_loop(setup.search, state, setup.check, cfg, record=record,
                            time_budget_s=budget, callbacks=hooks)
    if setup is not None and setup.fitness.host is not None:
        setup.fitness.host.close()
    wall = time.perf_counter() - t0
    best_so_far, curve_max = -1.0, []
    for e, f, t in curve:
        best_so_far = max(best_so_far, f)
        curve_max.append((e, best_so_far, t))
        first.setdefault(round(best_so_far, 1), (e, t))
    hit = next(((e, t) for e, f, t in curve_max if f >= TARGET - 1e-6), None)
    verification = out.record.best["verification"]
    return {"variant": job["variant"], "seed": job["seed"], "object": job["object"],
            "height_cm": job["height"], "verified_F": verification["verified_fitness"],
            "search_F": out.record.best["fitness"], "reached": hit is not None,
            "evals_to_verified_f1": None if hit is None else hit[0],
            "wall_to_verified_f1": None if hit is None else hit[1],
            "evaluations": out.evaluations, "generations": out.generations,
            "checks": out.record.checks, "rejected": out.record.rejected,
            "stop": out.reason, "wall_s": round(wall, 1),
            "best_genome_deg": [round(float(np.rad2deg(g)), 2) for g in out.record.best["genome"]],
            # The pose as checked (full float32, rad), where its hips were set down and the
            # seat it was checked at: what ``results_of_log.py`` turns into a result.json.
            "best_genome_rad": [float(g) for g in np.asarray(out.record.best["genome"])],
            "seat_offset_x_m": float(cfg.fitness.seat_offset_x_m),
            "seat_height_cm": float(job["height"] if seat_cm is None else seat_cm),
            "held_out_levels": verification["held_out_levels_passed"],
            "held_out_first_failure": verification["held_out_first_failure"],
            # What each check of the run held, in order ("holds no level ...; ... (unplaceable
            # x2)"): which check a frontier search's poses fail.
            "check_holds": [summary.holds_line(v, job["object"], cfg.fitness)
                            for _, v in out.record.checked],
            "curve": curve_max}


def mann_whitney(a, b) -> float | None:
    """Two-sided p of the Mann-Whitney U test (scipy); None when it cannot be computed."""
    try:
        from scipy.stats import mannwhitneyu
    except ImportError:
        return None
    if len(a) == 0 or len(b) == 0:
        return None
    if len(set(a) | set(b)) < 2:
        return 1.0
    return float(mannwhitneyu(a, b, alternative="two-sided").pvalue)


def summarise(runs: list[dict], budget_evals: int, baseline: str | None) -> list[dict]:
    """One row per variant. A run that never reached a verified F = 1 counts as the most
    evaluations (and wall seconds) any run of the table spent, plus one: a time budget ends
    runs at different counts."""
    by: dict[str, list[dict]] = {}
    for r in runs:
        by.setdefault(r["variant"], []).append(r)
    budget_evals = max([budget_evals] + [r["evaluations"] for r in runs])
    budget_wall = max([r["wall_s"] for r in runs] + [0.0])
    evals = {v: [r["evals_to_verified_f1"] if r["reached"] else budget_evals + 1 for r in rs]
             for v, rs in by.items()}
    walls = {v: [r["wall_to_verified_f1"] if r["reached"] else budget_wall + 1 for r in rs]
             for v, rs in by.items()}
    final = {v: [r["verified_F"] for r in rs] for v, rs in by.items()}
    rows = []
    for v, rs in by.items():
        reached_walls = [r["wall_to_verified_f1"] for r in rs if r["reached"]]
        rows.append({
            "variant": v, "seeds": len(rs), "verified_F1": sum(r["reached"] for r in rs),
            "verified_F_ge_0.8": sum(r["verified_F"] >= 0.8 - 1e-6 for r in rs),
            "verified_F_median": float(np.median(final[v])),
            "evals_to_verified_F1_median": float(np.median(evals[v])),
            "wall_to_verified_F1_median": float(np.median(walls[v])),
            "wall_to_verified_F1_of_reached": (float(np.median(reached_walls)) if reached_walls
                                               else None),
            "wall_s_median": float(np.median([r["wall_s"] for r in rs])),
            "wall_s_max": float(np.max([r["wall_s"] for r in rs])),
            "checks_median": float(np.median([r["checks"] for r in rs])),
            "p_evals_vs_baseline": (mann_whitney(evals[v], evals[baseline])
                                    if baseline in evals and v != baseline else None),
            "p_wall_vs_baseline": (mann_whitney(walls[v], walls[baseline])
                                   if baseline in walls and v != baseline else None),
            "p_final_F_vs_baseline": (mann_whitney(final[v], final[baseline])
                                      if baseline in final and v != baseline else None)})
    return rows


def plot(runs: list[dict], budget_evals: int, path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = np.arange(0, budget_evals + 1, max(1, budget_evals // 100))
    fig, ax = plt.subplots(figsize=(6.4, 3.8), dpi=110)
    for v in dict.fromkeys(r["variant"] for r in runs):
        curves = []
        for r in (r for r in runs if r["variant"] == v):
            pts = np.array([(e, f) for e, f, _ in r["curve"]] or [(0, 0.0)], float)
            curves.append([pts[pts[:, 0] <= g, 1].max() if np.any(pts[:, 0] <= g) else 0.0
                           for g in grid])
        curves = np.array(curves, float)
        (line,) = ax.step(grid, np.median(curves, 0), where="post", label=f"{v} (median)")
        ax.fill_between(grid, np.percentile(curves, 25, 0), np.percentile(curves, 75, 0),
                        step="post", alpha=0.2, color=line.get_color())
    ax.set_xlabel("fitness evaluations")
    ax.set_ylabel("best verified F so far")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def make_jobs(obj, height_cm, variants, seeds, preset="cpu", extra: dict | None = None,
              engine="c", jobs=1) -> list[dict]:
    """One job (``run_one``'s argument) per seed x variant, seed-major: a benchmark stopped
    part way (a time limit) still holds every variant for the seeds it reached."""
    from nao_mjx import config as config_lib
    from nao_mjx import placement

    cores = os.cpu_count() or 1
    resolved = []
    for name, overrides in (parse_variant(v) for v in variants):
        overrides = dict(overrides)
        start = overrides.pop("start", None)
        merged = config_lib.to_dict(config_lib.merge(config_lib.load_preset(preset),
                                                     extra or {}))
        merged = config_lib.to_dict(config_lib.merge(config_lib.from_dict(
            config_lib.Config, merged), overrides))
        # Whether the variant (or ``extra``) names the placement, as ``evolve --config``
        # does; ``merged`` is the whole config, where every key is named.
        named = any(placement.KEY in d.get("fitness", {}) for d in (overrides, extra or {}))
        resolved.append((name, merged, start, named))
    return [{"variant": name, "seed": seed, "object": obj, "height": height_cm,
             "preset": preset, "overrides": merged, "engine": engine, "start": start,
             "named_placement": named, "nthread": max(1, cores // jobs) if jobs > 1 else None}
            for seed in seeds for name, merged, start, named in resolved]


def run_benchmark(obj="box", height_cm=15.0, variants=("cmaes",), seeds=(0,), preset="cpu",
                  extra: dict | None = None, engine="c", jobs=1, log=None,
                  baseline: str | None = None):
    """(per-run rows, per-variant rows, evaluation budget) of every variant x seed."""
    from nao_mjx import config as config_lib

    work = make_jobs(obj, height_cm, variants, seeds, preset, extra, engine, jobs)
    cfg = config_lib.merge(config_lib.load_preset(preset), extra or {})
    budget_evals = cfg.ga.generations * cfg.ga.num_children
    runs = []

    def keep(r):
        runs.append(r)
        print(json.dumps({k: v for k, v in r.items() if k not in ("curve", "best_genome_rad")}),
              flush=True)
        if log:
            with open(log, "a") as f:
                f.write(json.dumps(r) + "\n")

    if jobs > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(jobs, initializer=_worker_init) as pool:
            for r in pool.imap_unordered(run_one, work):
                keep(r)
    else:
        for w in work:
            keep(run_one(w))
    names = list(dict.fromkeys(w["variant"] for w in work))
    runs.sort(key=lambda r: (names.index(r["variant"]), r["seed"]))  # variant by variant
    return runs, summarise(runs, budget_evals, baseline or names[0]), budget_evals


def _worker_init() -> None:
    """A worker process (spawned: its own JAX and MuJoCo; the compiled search step comes
    from the persistent cache after the first run)."""
    from nao_mjx import runtime

    runtime.prepare_xla_env()
    runtime.enable_compilation_cache()


def main(argv=None):
    ap = scene_parser(__doc__, [])
    ap.add_argument("--variants", nargs="+", default=["cmaes"])
    ap.add_argument("--baseline", default=None, help="variant the others are tested against "
                                                     "(default: the first)")
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--generations", type=int, default=None)
    ap.add_argument("--time-budget", type=float, default=None, help="minutes (0: none)")
    ap.add_argument("--seeds", type=int, default=15)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--engine", default="c", choices=("c", "mjx"))
    ap.add_argument("--jobs", type=int, default=1, help="seeds at a time (cores / jobs each)")
    ap.add_argument("--plot", default=None, help="PNG of the best verified F against "
                                                 "evaluations")
    ap.add_argument("--log", default=None, help="append every run (JSON lines) here")
    ap.add_argument("--from-logs", nargs="+", default=None,
                    help="summarise and plot these JSON-lines logs (no new runs; the last run "
                         "of a (variant, seed) counts)")
    args = ap.parse_args(argv)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    extra = {"ga": {}}
    if args.generations:
        extra["ga"]["generations"] = args.generations
    if args.time_budget is not None:
        extra["ga"]["time_budget_min"] = args.time_budget
    names = [parse_variant(v)[0] for v in args.variants]
    if args.from_logs:
        from nao_mjx import config as config_lib

        found = {}
        for path in args.from_logs:
            with open(path) as f:
                for line in f:
                    r = json.loads(line)
                    if (r["variant"] in names and r["seed"] in seeds
                            and r["object"] == args.object and r["height_cm"] == args.height):
                        found[(r["variant"], r["seed"])] = r
        runs = [found[k] for k in sorted(found, key=lambda k: (names.index(k[0]), k[1]))]
        cfg = config_lib.merge(config_lib.load_preset(args.preset), extra)
        budget = cfg.ga.generations * cfg.ga.num_children
        rows = summarise(runs, budget, args.baseline or names[0])
    else:
        runs, rows, budget = run_benchmark(args.object, args.height, args.variants, seeds,
                                           args.preset, extra, args.engine, args.jobs,
                                           args.log, args.baseline)
    info = device_info()
    for r in rows:
        r.update(object=args.object, height_cm=args.height, device=info["device"],
                 host_cores=info["host_cores"], jobs=args.jobs)
    write_csv(rows, args.csv)
    if args.plot:
        plot(runs, budget, args.plot, f"{args.object} {args.height:g} cm, {args.seeds} seeds, "
                                      f"preset {args.preset}")
    for r in rows:
        for k, v in r.items():
            if isinstance(v, float):
                r[k] = round(v, 3 if k.startswith("p_") else 2)
    print_markdown(rows, ["variant", "seeds", "verified_F1", "verified_F_ge_0.8",
                          "verified_F_median", "evals_to_verified_F1_median",
                          "wall_to_verified_F1_median", "wall_s_median", "wall_s_max",
                          "checks_median", "p_evals_vs_baseline", "p_wall_vs_baseline",
                          "p_final_F_vs_baseline"])


if __name__ == "__main__":
    main()
