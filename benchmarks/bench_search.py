"""Search strategies against each other at an equal budget of fitness evaluations.

For each strategy (``--strategies``) and seed (``--seeds``), the strategy runs on the project's
fitness (``--engine c``: MuJoCo C on every core; ``mjx`` on a GPU) generation by generation
until ``--budget`` evaluations are spent or F = 1; placement-only checks (the sampling
strategies' and the initial sets' filter) are counted apart. Per strategy: seeds that reach
F = 1, evaluations to the first F = 1 (median, range), best F, final mean F of the
population, diversity, wall time; a Mann-Whitney U test of evaluations-to-F = 1 (a seed that
never reaches it counts as budget + 1) of every strategy against ``random``; a plot of the
best F so far against evaluations (median and quartiles over seeds).

  python benchmarks/bench_search.py --object box --height 15 --seeds 15 --budget 960 \
      --strategies random paper graded cmaes --csv search.csv --plot search.png
"""

from __future__ import annotations

import dataclasses
import json
import time

import jax
import numpy as np
from _cli import device_info, print_markdown, scene_parser, write_csv

from nao_mjx import scene as scene_lib
from nao_mjx.config import Config
from nao_mjx.fitness import make_fitness_fn
from nao_mjx.search import make_search


def run_one(search, strategy: str, seed: int, budget: int) -> dict:
    """One (strategy, seed): the best-so-far curve and the summary numbers."""
    t0 = time.perf_counter()
    state = search.init(jax.random.PRNGKey(seed))
    curve = [(int(state.evaluations), float(state.best_fitness))]
    while int(state.evaluations) < budget and float(state.best_fitness) < 1.0:
        state, _ = search.step(state)
        curve.append((int(state.evaluations), float(state.best_fitness)))
    wall = time.perf_counter() - t0
    first = next((e for e, f in curve if f >= 1.0), None)
    return {"strategy": strategy, "seed": seed, "reached": first is not None,
            "evals_to_f1": first, "best_F": curve[-1][1],
            "final_mean_F": round(float(np.mean(np.asarray(state.fitness))), 4),
            "diversity_rad": round(float(np.mean(np.std(np.asarray(state.population), 0))), 4),
            "evaluations": int(state.evaluations),
            "placement_checks": int(state.placement_checks), "wall_s": round(wall, 1),
            "curve": curve}


def mann_whitney(a, b) -> float | None:
    """Two-sided p of the Mann-Whitney U test (scipy); None when it cannot be computed."""
    try:
        from scipy.stats import mannwhitneyu
    except ImportError:
        return None
    if len(set(a) | set(b)) < 2:
        return 1.0
    return float(mannwhitneyu(a, b, alternative="two-sided").pvalue)


def summarise(runs: list[dict], budget: int) -> list[dict]:
    """One row per strategy."""
    rows = []
    by = {}
    for r in runs:
        by.setdefault(r["strategy"], []).append(r)
    censored = {s: [r["evals_to_f1"] if r["reached"] else budget + 1 for r in rs]
                for s, rs in by.items()}
    for s, rs in by.items():
        reached = [r["evals_to_f1"] for r in rs if r["reached"]]
        rows.append({
            "strategy": s, "seeds": len(rs), "reached_F1": sum(r["reached"] for r in rs),
            "evals_to_F1_median": float(np.median(censored[s])) if rs else None,
            "evals_to_F1_range": f"{min(reached)}-{max(reached)}" if reached else "-",
            "best_F_median": float(np.median([r["best_F"] for r in rs])),
            "final_mean_F_median": float(np.median([r["final_mean_F"] for r in rs])),
            "diversity_median": float(np.median([r["diversity_rad"] for r in rs])),
            "placement_checks_median": float(np.median([r["placement_checks"] for r in rs])),
            "wall_s_median": float(np.median([r["wall_s"] for r in rs])),
            "p_vs_random": (mann_whitney(censored[s], censored["random"])
                            if "random" in censored and s != "random" else None)})
    return rows


def plot(runs: list[dict], budget: int, path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = np.arange(0, budget + 1, max(1, budget // 100))
    fig, ax = plt.subplots(figsize=(6.4, 3.8), dpi=110)
    for s in dict.fromkeys(r["strategy"] for r in runs):
        curves = []
        for r in (r for r in runs if r["strategy"] == s):
            e, f = np.array(r["curve"]).T
            # best so far at each budget point (F = 1 runs stop early and stay at 1)
            curves.append([f[e <= g].max() if np.any(e <= g) else np.nan for g in grid])
        curves = np.array(curves, float)
        med = np.nanmedian(curves, 0)
        lo, hi = np.nanpercentile(curves, 25, 0), np.nanpercentile(curves, 75, 0)
        (line,) = ax.step(grid, med, where="post", label=f"{s} (median)")
        ax.fill_between(grid, lo, hi, step="post", alpha=0.2, color=line.get_color())
    ax.set_xlabel("fitness evaluations")
    ax.set_ylabel("best F so far")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def run_benchmark(obj="box", height_cm=15.0, strategies=("random", "paper"), seeds=(0,),
                  budget=96, engine="c", population=12, children=48,
                  config: Config | None = None, log=None):
    """(per-run rows, per-strategy rows)."""
    cfg = config or Config()
    scene = scene_lib.build_scene(obj, height_cm, physics=cfg.physics, config=cfg.scene)
    fitness_fn = make_fitness_fn(scene, cfg, engine=engine)
    delta = float(np.deg2rad(cfg.fitness.sitting_delta_deg))
    runs = []
    for strategy in strategies:
        ga = dataclasses.replace(cfg.ga, strategy=strategy, population_size=population,
                                 sample_factor=children // population,
                                 generations=budget // children + 2, target_fitness=1.0)
        search = make_search(fitness_fn, ga, delta, valid_fn=fitness_fn.placeable)
        for seed in seeds:
            r = run_one(search, strategy, seed, budget)
            runs.append(r)
            print({k: v for k, v in r.items() if k != "curve"}, flush=True)
            if log:
                with open(log, "a") as f:
                    f.write(json.dumps(r) + "\n")
    if fitness_fn.host is not None:
        fitness_fn.host.close()
    return runs, summarise(runs, budget)


def main(argv=None):
    ap = scene_parser(__doc__, [])
    ap.add_argument("--strategies", nargs="+", default=["random", "paper", "graded", "cmaes"])
    ap.add_argument("--seeds", type=int, default=15)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--budget", type=int, default=960, help="fitness evaluations per run")
    ap.add_argument("--population", type=int, default=12, help="|G| of the GA strategies")
    ap.add_argument("--children", type=int, default=48, help="evaluations per generation")
    ap.add_argument("--engine", default="c", choices=("c", "mjx"))
    ap.add_argument("--plot", default=None, help="PNG of best F against evaluations")
    ap.add_argument("--log", default=None, help="append every run (JSON lines) here")
    ap.add_argument("--from-logs", nargs="+", default=None,
                    help="summarise and plot the runs of these JSON-lines logs (no new runs; "
                         "the last run of a (strategy, seed) counts)")
    args = ap.parse_args(argv)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    if args.from_logs:
        runs = {}
        for path in args.from_logs:
            with open(path) as f:
                for line in f:
                    r = json.loads(line)
                    if r["strategy"] in args.strategies and r["seed"] in seeds:
                        runs[(r["strategy"], r["seed"])] = r
        runs = [runs[k] for k in sorted(runs, key=lambda k: (args.strategies.index(k[0]),
                                                           k[1]))]
        rows = summarise(runs, args.budget)
    else:
        runs, rows = run_benchmark(args.object, args.height, tuple(args.strategies), seeds,
                                   args.budget, args.engine, args.population, args.children,
                                   log=args.log)
    info = device_info()
    for r in rows:
        r.update(object=args.object, height_cm=args.height, budget=args.budget,
                 device=info["device"], host_cores=info["host_cores"])
    write_csv(rows, args.csv)
    if args.plot:
        plot(runs, args.budget, args.plot, f"{args.object} {args.height:g} cm, "
             f"{args.seeds} seeds, {args.children} evaluations a generation")
    print_markdown(rows, ["strategy", "seeds", "reached_F1", "evals_to_F1_median",
                          "evals_to_F1_range", "best_F_median", "final_mean_F_median",
                          "diversity_median", "placement_checks_median", "wall_s_median",
                          "p_vs_random"])


if __name__ == "__main__":
    main()
