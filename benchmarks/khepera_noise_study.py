"""Pugh, Zhang & Martinoli's systematic noise study (seed 000, "A systematic study on
obstacle avoidance"): GA, PSO, noise-resistant GA and noise-resistant PSO learning
Khepera obstacle avoidance (Floreano & Mondada's fitness) at the **same number of
candidate evaluations**, in three scenarios of rising noise:

1. one robot learning;
2. one robot learning, one robot running a pre-evolved controller (the best
   scenario-1 controller of this run, by post-evaluation, unless ``--pre-evolved``);
3. two robots co-learning, both candidates from one population (heterogeneous team
   of two, individual fitness).

Tables, as on the lecture's "Results" slides, over ``--seeds`` independent runs
(run together with ``Trainer.replicate``):

* best controllers: each run's reported best (what the optimizer would hand over),
  post-evaluated over ``--post-trials`` fresh episodes (scenario 3: both robots run
  it); also the fitness the optimizer *believed* it had (``reported``);
* average of the final population: every member of the final population (GA:
  the population; noise-resistant GA: the members; PSO: the personal bests)
  post-evaluated over ``--post-trials`` episodes each, averaged.

One JSON line per (scenario, method) goes to the results file; the plot has the
post-evaluated best and population averages, and the population fitness during
evolution against evaluations.

    python benchmarks/khepera_noise_study.py               # defaults: ~5 min on 2 CPU cores
    python benchmarks/khepera_noise_study.py --seeds 20 --budget 4000 --post-trials 100
"""

from __future__ import annotations

import argparse
import dataclasses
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
METHODS = {
    # Same population (20), bounds and operators for each standard / noise-resistant pair.
    "ga": dict(name="ga", pop_size=20, n_parents=5, encoding="real", crossover="uniform", **BOX),
    "noise_resistant_ga": dict(name="noise_resistant_ga", pop_size=20, n_parents=5, encoding="real",
                               crossover="uniform", **BOX),
    "pso": dict(name="pso", pop_size=20, topology="ring", ring_k=1, **BOX),
    "noise_resistant_pso": dict(name="noise_resistant_pso", pop_size=20, topology="ring", ring_k=1, **BOX),
}
GA_PARAMS = dict(mutation_rate=0.15, sigma=2.0, crossover_rate=0.6)
COLORS = {"ga": "tab:blue", "noise_resistant_ga": "tab:cyan", "pso": "tab:red", "noise_resistant_pso": "tab:orange"}


def scenario_task(scenario: int, base: dict, pre_evolved=None):
    if scenario == 1:
        return make_task("khepera_obstacle_avoidance", n_agents=1, **base)
    if scenario == 2:
        return make_task("khepera_obstacle_avoidance", n_agents=2, n_fixed=1,
                         fixed_controller=tuple(pre_evolved), **base)
    return make_task("khepera_obstacle_avoidance", n_agents=2, heterogeneous=True, **base)


def post_task(task):
    """Scenario 3's controllers are post-evaluated with both robots running them."""
    return dataclasses.replace(task, heterogeneous=False) if task.heterogeneous else task


_POST_CACHE: dict = {}


def make_post_evaluator(task, n_trials: int):
    """jit: (key, thetas f32[c, dim]) -> mean fitness f32[c] over n_trials episodes each.

    Cached per (task, n_trials): the four methods of a scenario share one executable.
    """
    cached = _POST_CACHE.get((task, n_trials))
    if cached is not None:
        return cached

    def one(key, theta):
        keys = jax.random.split(key, n_trials)
        ev = jax.vmap(lambda k: task.evaluate(k, theta[None]))(keys)
        return jnp.mean(ev.fitness)

    def many(key, thetas):
        return jax.vmap(one)(jax.random.split(key, thetas.shape[0]), thetas)

    _POST_CACHE[task, n_trials] = fn = jax.jit(many)
    return fn


def population(strategy, state) -> jnp.ndarray:
    """The final population, decoded: f32[..., pop, dim] (see module docstring)."""
    s = state.strategy_state
    if hasattr(s, "pbest_pos"):
        return s.pbest_pos
    if hasattr(s, "members"):
        return strategy.decode(s.members)
    return strategy.decode(s.population)


def run_method(scenario, method, task, args):
    cfg = dict(METHODS[method])
    name = cfg.pop("name")
    strategy = make_strategy(name, dim=task.dim, **cfg)
    params = strategy.default_params()
    if "ga" in name:
        params = type(params)(**{**params.__dict__, **GA_PARAMS})
    trainer = Trainer(strategy, task, params=params)
    n_gen = trainer.generations_for_budget(args.budget)
    keys = jax.random.split(jax.random.key(1000 * scenario + list(METHODS).index(method)), args.seeds)
    t0 = time.perf_counter()
    states, hist = trainer.replicate(keys, n_gen)
    jax.block_until_ready(states)
    t_train = time.perf_counter() - t0

    best_theta, best_fit = jax.vmap(strategy.best)(states.strategy_state)
    pop = population(strategy, states)  # [seeds, pop, dim]
    ptask = post_task(task)
    t0 = time.perf_counter()
    post_best = np.asarray(make_post_evaluator(ptask, args.post_trials)(jax.random.key(7), best_theta))
    pop_flat = pop.reshape(-1, pop.shape[-1])
    post_pop = np.asarray(make_post_evaluator(ptask, args.post_trials)(jax.random.key(8), pop_flat))
    post_pop = post_pop.reshape(pop.shape[0], pop.shape[1]).mean(axis=1)
    t_post = time.perf_counter() - t0
    row = {
        "benchmark": "khepera_noise_study",
        "scenario": scenario,
        "method": method,
        "budget_evaluations": args.budget,
        "evaluations": int(hist["evaluations"][0, -1]),
        "generations": n_gen,
        "seeds": args.seeds,
        "n_steps": task.n_steps,
        "arena": task.arena,
        "post_trials": args.post_trials,
        "best_post_mean": float(post_best.mean()),
        "best_post_std": float(post_best.std()),
        "best_post_median": float(np.median(post_best)),
        "best_reported_mean": float(np.mean(np.asarray(best_fit))),
        "population_post_mean": float(post_pop.mean()),
        "population_post_std": float(post_pop.std()),
        "train_s": t_train,
        "post_s": t_post,
        "device": str(jax.devices()[0].device_kind),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "jax": jax.__version__,
        "command": " ".join(sys.argv),
    }
    return row, hist, np.asarray(best_theta), post_best


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--budget", type=int, default=2000, help="candidate evaluations per run (20 x 100 iterations)")
    p.add_argument("--seeds", type=int, default=8)
    p.add_argument("--n-steps", type=int, default=200, help="control steps of 0.1 s per evaluation")
    p.add_argument("--arena", default="open", choices=["open", "maze"])
    p.add_argument("--arena-size", type=float, default=0.8)
    p.add_argument("--post-trials", type=int, default=100)
    p.add_argument("--scenarios", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--pre-evolved", default=None, help="JSON file with 22 weights for scenario 2's partner")
    p.add_argument("--out", default=str(ROOT / "results" / "khepera_noise_study.jsonl"))
    p.add_argument("--plot", default=str(ROOT / "results" / "khepera_noise_study.png"))
    args = p.parse_args(argv)
    base = dict(n_steps=args.n_steps, arena=args.arena, arena_size=args.arena_size)

    pre_evolved = None
    if args.pre_evolved:
        pre_evolved = json.loads(Path(args.pre_evolved).read_text())["weights"]
    rows, hists = [], {}
    best_scenario1 = (-np.inf, None)
    t_all = time.perf_counter()
    with open(args.out, "a") as out:
        for scenario in sorted(args.scenarios):
            if scenario == 2 and pre_evolved is None:
                if best_scenario1[1] is None:
                    raise SystemExit("scenario 2 needs scenario 1 in the same run, or --pre-evolved FILE")
                pre_evolved = best_scenario1[1].tolist()
                path = Path(args.out).with_name("khepera_pre_evolved.json")
                path.write_text(json.dumps({"weights": pre_evolved, "post_fitness": best_scenario1[0]}))
                print(f"# scenario 2 partner: best scenario-1 controller, post-evaluated {best_scenario1[0]:.3f}"
                      f" (saved to {path})", flush=True)
            task = scenario_task(scenario, base, pre_evolved)
            for method in METHODS:
                row, hist, thetas, post_best = run_method(scenario, method, task, args)
                rows.append(row)
                hists[scenario, method] = hist
                line = json.dumps(row)
                print(line, flush=True)
                out.write(line + "\n")
                if scenario == 1 and post_best.max() > best_scenario1[0]:
                    best_scenario1 = (float(post_best.max()), thetas[int(np.argmax(post_best))])
    total = time.perf_counter() - t_all

    _plot(args, rows, hists)
    scen = sorted(args.scenarios)
    print(f"\nBest controllers: post-evaluated fitness over {args.post_trials} episodes, mean (std) over "
          f"{args.seeds} seeds; [reported by the optimizer]. Budget {args.budget} evaluations each.")
    print(f"{'method':22}" + "".join(f"{'scenario ' + str(s):>28}" for s in scen))
    for method in METHODS:
        cells = []
        for s in scen:
            r = next(r for r in rows if r["scenario"] == s and r["method"] == method)
            cells.append(f"{r['best_post_mean']:.3f} ({r['best_post_std']:.3f}) [{r['best_reported_mean']:.3f}]")
        print(f"{method:22}" + "".join(f"{c:>28}" for c in cells))
    print(f"\nAverage of the final population: post-evaluated over {args.post_trials} episodes per member, "
          f"mean (std) over seeds.")
    print(f"{'method':22}" + "".join(f"{'scenario ' + str(s):>28}" for s in scen))
    for method in METHODS:
        cells = []
        for s in scen:
            r = next(r for r in rows if r["scenario"] == s and r["method"] == method)
            cells.append(f"{r['population_post_mean']:.3f} ({r['population_post_std']:.3f})")
        print(f"{method:22}" + "".join(f"{c:>28}" for c in cells))
    print(f"\ntotal {total:.0f} s; wrote {args.out} and {args.plot}")


def _plot(args, rows, hists):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scen = sorted(args.scenarios)
    methods = list(METHODS)
    fig, axes = plt.subplots(2, max(len(scen), 2), figsize=(4.6 * max(len(scen), 2), 7.2), dpi=110, squeeze=False)
    ax = axes[0][0]
    width = 0.2
    for j, m in enumerate(methods):
        xs = np.arange(len(scen)) + (j - 1.5) * width
        best = [next(r for r in rows if r["scenario"] == s and r["method"] == m) for s in scen]
        ax.bar(xs, [r["best_post_mean"] for r in best], width, yerr=[r["best_post_std"] for r in best],
               color=COLORS[m], label=m, capsize=2)
    ax.set_xticks(np.arange(len(scen)), [f"scenario {s}" for s in scen])
    ax.set_ylabel("post-evaluated fitness")
    ax.set_title("best controllers")
    ax.legend(fontsize=7)
    ax = axes[0][1]
    for j, m in enumerate(methods):
        xs = np.arange(len(scen)) + (j - 1.5) * width
        pop = [next(r for r in rows if r["scenario"] == s and r["method"] == m) for s in scen]
        ax.bar(xs, [r["population_post_mean"] for r in pop], width, yerr=[r["population_post_std"] for r in pop],
               color=COLORS[m], capsize=2)
    ax.set_xticks(np.arange(len(scen)), [f"scenario {s}" for s in scen])
    ax.set_title("average of the final population")
    for extra in axes[0][2:]:
        extra.axis("off")
    for ax, s in zip(axes[1], scen):
        for m in methods:
            h = hists[s, m]
            curve = h["fitness_mean"]  # [seeds, gens]: this generation's mean noisy fitness
            ax.plot(h["evaluations"][0], curve.mean(0), color=COLORS[m], label=m)
            ax.fill_between(h["evaluations"][0], *np.percentile(curve, [25, 75], axis=0), color=COLORS[m],
                            alpha=0.15, lw=0)
        ax.set_title(f"scenario {s}: population fitness during evolution")
        ax.set_xlabel("candidate evaluations")
        ax.grid(alpha=0.3)
    axes[1][0].set_ylabel("mean fitness of the evaluated rows")
    fig.tight_layout()
    fig.savefig(args.plot)


if __name__ == "__main__":
    main()
