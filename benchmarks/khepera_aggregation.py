"""Aggregation co-learning (seed 000, "Co-learning Aggregation", "MA algorithms for MR
systems", "Sample results - strategy comparison"): N Kheperas sensing the centre of
mass of the robots within 40 cm learn to aggregate
(:mod:`evojax_swarm.tasks.khepera_aggregation`), with

* homogeneous GA / PSO: one candidate cloned on all N robots (team_size 1; one
  episode evaluates one candidate; its fitness is the mean over the robots);
* heterogeneous HGA / HPSO: each robot carries a different population member
  (team_size N; one episode evaluates N candidates, each scored on its robot);

each with the individual and with the group fitness (the lecture's i-pu-ho,
g-pu-ho, i-pu-he, g-pu-he mappings; one public population of 20).

Fair test (the lecture's): the same total evaluation time on the multi-robot
platform, i.e. the same number of episodes (``--episodes``, all N robots running
for ``n_steps``) for every method. A heterogeneous generation of 20 candidates
takes 20 / N episodes, a homogeneous one 20, so the heterogeneous algorithms run
N times as many generations (N = 20: 5 homogeneous generations per 100
heterogeneous ones). ``--fair candidates`` instead gives each the same number of
candidate evaluations (same number of generations).

Tables over ``--seeds`` runs (``Trainer.replicate``), mean (std):

* best controllers: each run's reported best, post-evaluated cloned on all N robots
  (a homogeneous swarm) over ``--post-trials`` episodes: individual and group
  fitness (mean over robots and episodes);
* average of the final population: every member (GA: population, PSO: personal
  bests) post-evaluated the same way over ``--pop-trials`` episodes, averaged.

One JSON line per (method, fitness) goes to the results file; the plot has the
two bar charts and the population fitness during evolution against episodes.

    python benchmarks/khepera_aggregation.py          # defaults: ~7-8 min on 2 CPU cores (8 runs x 4 seeds)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import Trainer, make_strategy, make_task

ROOT = Path(__file__).resolve().parent
BOX = dict(lo=-10.0, hi=10.0)
POP = 20
METHODS = {  # label: (strategy config, heterogeneous)
    "GA": (dict(name="ga", pop_size=POP, n_parents=5, encoding="real", crossover="uniform", **BOX), False),
    "PSO": (dict(name="pso", pop_size=POP, topology="ring", ring_k=1, **BOX), False),
    "HGA": (dict(name="ga", pop_size=POP, n_parents=5, encoding="real", crossover="uniform", **BOX), True),
    "HPSO": (dict(name="pso", pop_size=POP, topology="ring", ring_k=1, **BOX), True),
}
GA_PARAMS = dict(mutation_rate=0.15, sigma=2.0, crossover_rate=0.6)
COLORS = {"GA": "tab:blue", "PSO": "tab:red", "HGA": "tab:cyan", "HPSO": "tab:orange"}

_POST: dict = {}


def post_evaluator(task, n_trials: int):
    """jit: (key, thetas f32[c, dim]) -> (individual f32[c], group f32[c]), each theta
    cloned on all robots (homogeneous), mean over n_trials episodes."""
    fn = _POST.get((task, n_trials))
    if fn is None:

        def one(key, theta):
            ev = jax.vmap(lambda k: task.evaluate(k, theta[None]))(jax.random.split(key, n_trials))
            return jnp.mean(ev.components["individual"]), jnp.mean(ev.components["group"])

        fn = _POST[task, n_trials] = jax.jit(
            lambda key, thetas: jax.vmap(one)(jax.random.split(key, thetas.shape[0]), thetas))
    return fn


def population(state):
    s = state.strategy_state
    return s.pbest_pos if hasattr(s, "pbest_pos") else s.population


def run(method, fitness, args, base):
    cfg, hetero = METHODS[method]
    cfg = dict(cfg)
    name = cfg.pop("name")
    task = make_task("khepera_aggregation", heterogeneous=hetero, fitness=fitness, **base)
    strategy = make_strategy(name, dim=task.dim, **cfg)
    params = strategy.default_params()
    if name == "ga":
        params = type(params)(**{**params.__dict__, **GA_PARAMS})
    trainer = Trainer(strategy, task, params=params)
    if args.fair == "episodes":
        n_gen = args.episodes // trainer.n_teams
    else:
        n_gen = trainer.generations_for_budget(args.candidates)
    keys = jax.random.split(jax.random.key(100 * list(METHODS).index(method) + FITNESS.index(fitness)), args.seeds)
    t0 = time.perf_counter()
    states, hist = trainer.replicate(keys, n_gen)
    jax.block_until_ready(states)
    t_train = time.perf_counter() - t0

    best_theta, best_fit = jax.vmap(strategy.best)(states.strategy_state)
    pop = strategy.decode(population(states)) if name == "ga" else population(states)
    ptask = make_task("khepera_aggregation", heterogeneous=False, fitness="individual", **base)
    t0 = time.perf_counter()
    b_ind, b_grp = map(np.asarray, post_evaluator(ptask, args.post_trials)(jax.random.key(7), best_theta))
    p_ind, p_grp = map(np.asarray, post_evaluator(ptask, args.pop_trials)(jax.random.key(8),
                                                                           pop.reshape(-1, pop.shape[-1])))
    p_ind = p_ind.reshape(args.seeds, -1).mean(1)
    p_grp = p_grp.reshape(args.seeds, -1).mean(1)
    t_post = time.perf_counter() - t0
    row = {
        "benchmark": "khepera_aggregation",
        "method": method,
        "heterogeneous": hetero,
        "fitness": fitness,
        "fair": args.fair,
        "n_agents": task.n_agents,
        "sense_range": task.sense_range,
        "generations": n_gen,
        "episodes": int(hist["episodes"][0, -1]),
        "candidate_evaluations": int(hist["evaluations"][0, -1]),
        "seeds": args.seeds,
        "n_steps": task.n_steps,
        "arena_size": task.arena_size,
        "post_trials": args.post_trials,
        "pop_trials": args.pop_trials,
        "best_individual_mean": float(b_ind.mean()), "best_individual_std": float(b_ind.std()),
        "best_group_mean": float(b_grp.mean()), "best_group_std": float(b_grp.std()),
        "best_reported_mean": float(np.mean(np.asarray(best_fit))),
        "population_individual_mean": float(p_ind.mean()), "population_individual_std": float(p_ind.std()),
        "population_group_mean": float(p_grp.mean()), "population_group_std": float(p_grp.std()),
        "train_s": t_train,
        "post_s": t_post,
        "device": str(jax.devices()[0].device_kind),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "jax": jax.__version__,
        "command": " ".join(sys.argv),
    }
    return row, hist, np.asarray(best_theta)[int(np.argmax(b_grp))]


FITNESS = ("individual", "group")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=600, help="episodes per run (--fair episodes)")
    p.add_argument("--candidates", type=int, default=2000, help="candidate evaluations per run (--fair candidates)")
    p.add_argument("--fair", choices=["episodes", "candidates"], default="episodes")
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--n-agents", type=int, default=10)
    p.add_argument("--n-steps", type=int, default=200)
    p.add_argument("--arena-size", type=float, default=1.2)
    p.add_argument("--sense-range", type=float, default=0.4)
    p.add_argument("--post-trials", type=int, default=50)
    p.add_argument("--pop-trials", type=int, default=5)
    p.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    p.add_argument("--fitness", nargs="+", default=list(FITNESS), choices=list(FITNESS))
    p.add_argument("--out", default=str(ROOT / "results" / "khepera_aggregation.jsonl"))
    p.add_argument("--plot", default=str(ROOT / "results" / "khepera_aggregation.png"))
    p.add_argument("--best-out", default=str(ROOT / "results" / "khepera_aggregation_best.json"))
    args = p.parse_args(argv)
    base = dict(n_agents=args.n_agents, n_steps=args.n_steps, arena_size=args.arena_size,
                sense_range=args.sense_range)

    rows, hists, best = [], {}, (-np.inf, None, None)
    t_all = time.perf_counter()
    with open(args.out, "a") as out:
        for fitness in args.fitness:
            for method in args.methods:
                row, hist, theta = run(method, fitness, args, base)
                rows.append(row)
                hists[method, fitness] = hist
                line = json.dumps(row)
                print(line, flush=True)
                out.write(line + "\n")
                if row["best_group_mean"] > best[0]:
                    best = (row["best_group_mean"], f"{method}/{fitness}", theta)
    total = time.perf_counter() - t_all
    Path(args.best_out).write_text(json.dumps({"from": best[1], "weights": best[2].tolist()}) + "\n")

    _plot(args, rows, hists)
    print(f"\nAggregation, N = {args.n_agents} robots, range {args.sense_range} m, fair test: same number of "
          f"{args.fair}. Best controllers cloned on all robots, post-evaluated over {args.post_trials} episodes; "
          f"population: every member over {args.pop_trials} episodes; mean (std) over {args.seeds} seeds.")
    print(f"{'method':6} {'trained on':11} {'gens':>5} {'episodes':>8} {'cands':>6}"
          f" {'best: individual':>17} {'best: group':>15} {'pop: individual':>16} {'pop: group':>15}")
    for r in rows:
        print(f"{r['method']:6} {r['fitness']:11} {r['generations']:5d} {r['episodes']:8d}"
              f" {r['candidate_evaluations']:6d}"
              f" {r['best_individual_mean']:8.3f} ({r['best_individual_std']:.3f})"
              f" {r['best_group_mean']:6.3f} ({r['best_group_std']:.3f})"
              f" {r['population_individual_mean']:7.3f} ({r['population_individual_std']:.3f})"
              f" {r['population_group_mean']:6.3f} ({r['population_group_std']:.3f})")
    print(f"\ntotal {total:.0f} s; wrote {args.out}, {args.plot} and {args.best_out}")


def _plot(args, rows, hists):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fits = list(args.fitness)
    methods = list(args.methods)
    fig, axes = plt.subplots(1, 2 + len(fits), figsize=(4.8 * (2 + len(fits)), 4), dpi=110)
    width = 0.8 / len(methods)
    for ax, what, title in [(axes[0], "best", "best controllers (post-evaluated)"),
                            (axes[1], "population", "average of the final population")]:
        for j, m in enumerate(methods):
            xs = np.arange(len(fits)) + (j - (len(methods) - 1) / 2) * width
            sub = [next(r for r in rows if r["method"] == m and r["fitness"] == f) for f in fits]
            ax.bar(xs, [r[f"{what}_group_mean"] for r in sub], width, yerr=[r[f"{what}_group_std"] for r in sub],
                   color=COLORS[m], label=m, capsize=2)
        ax.set_xticks(np.arange(len(fits)), [f"trained on {f} fitness" for f in fits])
        ax.set_ylabel("group fitness, all robots running it")
        ax.set_title(title)
    axes[0].legend(fontsize=7)
    for ax, f in zip(axes[2:], fits):
        for m in methods:
            h = hists[m, f]
            curve = h["fitness_mean"]
            ax.plot(h["episodes"][0], curve.mean(0), color=COLORS[m], label=m)
            ax.fill_between(h["episodes"][0], *np.percentile(curve, [25, 75], axis=0), color=COLORS[m],
                            alpha=0.15, lw=0)
        ax.set_title(f"{f} fitness of the evaluated candidates")
        ax.set_xlabel("episodes on the platform (evaluation time)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.plot)


if __name__ == "__main__":
    main()
