"""The lecture's fair test (seed 000; Pugh et al. 2005): standard vs noise-resistant
GA and PSO on the generalized Rosenbrock function with additive Gaussian noise, at
the **same number of candidate evaluations**.

The noise-resistant variants re-evaluate their survivors / personal bests every
generation, so they ask for twice the rows per generation and run half as many
generations. Each method's *reported* best (what it would hand to the user) is
scored on the noise-free function; mean, spread and median over seeds are printed
as a table, one JSON line per (method, noise level) goes to the results file, and
a plot of the noise-free value of the reported best against evaluations is written.

    python benchmarks/noisy_rosenbrock.py                # defaults below, ~1-2 min on 2 CPU cores
    python benchmarks/noisy_rosenbrock.py --seeds 30 --budget 40000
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
import numpy as np

from evojax_swarm import Trainer, make_strategy, make_task

ROOT = Path(__file__).resolve().parent
METHODS = {
    # Same population, bounds and operators for each standard / noise-resistant pair.
    "ga": dict(name="ga", pop_size=20, n_parents=4, encoding="real", lo=-5.0, hi=5.0),
    "noise_resistant_ga": dict(name="noise_resistant_ga", pop_size=20, n_parents=4, encoding="real", lo=-5.0, hi=5.0),
    "pso": dict(name="pso", pop_size=20, lo=-5.0, hi=5.0),
    "noise_resistant_pso": dict(name="noise_resistant_pso", pop_size=20, lo=-5.0, hi=5.0),
}
GA_PARAMS = dict(sigma=0.2)


def run_method(method: str, dim: int, noise: float, budget: int, seeds: int):
    cfg = dict(METHODS[method])
    name = cfg.pop("name")
    strategy = make_strategy(name, dim=dim, **cfg)
    params = strategy.default_params()
    if "ga" in name:
        params = type(params)(**{**params.__dict__, **GA_PARAMS})
    task = make_task("rosenbrock", dim=dim, noise_std=noise)
    trainer = Trainer(strategy, task, params=params)
    n_gen = trainer.generations_for_budget(budget)
    keys = jax.random.split(jax.random.key(0), seeds)
    t0 = time.perf_counter()
    states, hist = trainer.replicate(keys, n_gen)  # first call: compile + run
    jax.block_until_ready(states)
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    states, hist = trainer.replicate(keys, n_gen)
    jax.block_until_ready(states)
    t_run = time.perf_counter() - t0
    true_best = -hist["best_so_far_true"][:, -1]  # Rosenbrock value of the reported best
    # the final population's average noise-free value (the lecture's second table)
    pop_true = -hist["mean/true"][:, -1]
    return {
        "benchmark": "noisy_rosenbrock",
        "method": method,
        "dim": dim,
        "noise_std": noise,
        "budget_evaluations": budget,
        "evaluations": int(hist["evaluations"][0, -1]),
        "generations": n_gen,
        "seeds": seeds,
        "true_best_mean": float(np.mean(true_best)),
        "true_best_std": float(np.std(true_best)),
        "true_best_median": float(np.median(true_best)),
        "final_population_true_mean": float(np.mean(pop_true)),
        "reported_best_fitness_mean": float(np.mean(-hist["best_so_far"][:, -1])),
        "compile_s": max(t_first - t_run, 0.0),
        "run_s": t_run,
        "device": str(jax.devices()[0].device_kind),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "jax": jax.__version__,
        "command": " ".join(sys.argv),
    }, hist


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dim", type=int, default=10)
    p.add_argument("--noise", type=float, nargs="+", default=[0.0, 1.0, 10.0])
    p.add_argument("--budget", type=int, default=20000, help="candidate evaluations per run")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--out", default=str(ROOT / "results" / "noisy_rosenbrock.jsonl"))
    p.add_argument("--plot", default=str(ROOT / "results" / "noisy_rosenbrock.png"))
    args = p.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = []
    fig, axes = plt.subplots(1, len(args.noise), figsize=(4.5 * len(args.noise), 3.8), dpi=110, squeeze=False)
    colors = {"ga": "tab:blue", "noise_resistant_ga": "tab:cyan", "pso": "tab:red", "noise_resistant_pso": "tab:orange"}
    with open(args.out, "a") as out:
        for ax, noise in zip(axes[0], args.noise):
            for method in METHODS:
                row, hist = run_method(method, args.dim, noise, args.budget, args.seeds)
                rows.append(row)
                line = json.dumps(row)
                print(line, flush=True)
                out.write(line + "\n")
                curve = -hist["best_so_far_true"]  # [seeds, gens]
                evals = hist["evaluations"][0]
                med = np.median(curve, axis=0)
                lo, hi = np.percentile(curve, [25, 75], axis=0)
                ax.plot(evals, med, color=colors[method], label=method)
                ax.fill_between(evals, lo, hi, color=colors[method], alpha=0.15, lw=0)
            ax.set_yscale("log")
            ax.set_xlabel("candidate evaluations")
            ax.set_title(f"{args.dim}-d Rosenbrock, noise std {noise:g}")
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel("noise-free f of reported best (median, IQR)")
        axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.plot)

    print()
    print(f"{'noise':>6} {'method':22} {'gens':>5} {'evals':>7} {'true f of best: mean':>21} {'std':>10} "
          f"{'median':>10} {'final pop mean':>15}")
    for r in rows:
        print(f"{r['noise_std']:6g} {r['method']:22} {r['generations']:5d} {r['evaluations']:7d} "
              f"{r['true_best_mean']:21.4g} {r['true_best_std']:10.3g} {r['true_best_median']:10.4g} "
              f"{r['final_population_true_mean']:15.4g}")
    print(f"\nwrote {args.out} and {args.plot}")


if __name__ == "__main__":
    main()
