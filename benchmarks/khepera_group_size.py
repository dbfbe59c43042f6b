"""Co-learning obstacle avoidance on a multi-robot platform (seed 000, "Varying the
robotic group size", "Communication-based neighborhoods"; Pugh & Martinoli):
distributed PSO, 20 particles, a constant number of candidate evaluations; the
20 candidates of an iteration are spread evenly over N robots that evaluate
different candidates at once in one arena (N = 1: one robot evaluates them one
after another; N = 20: one episode per iteration).

Studies (each a table and a panel of the plot):

* group size N in (1, 2, 5, 10, 20), ring neighbourhood by particle index;
* at N = 20, neighbourhoods from the robots' positions at the end of each
  evaluation: ring (standard), 2-closest (model 1), radius 40 cm (model 2);
* a sweep of the communication radius r (model 2).

Performance of the best controllers after evolution: each run's reported best,
post-evaluated on one robot alone in the same arena over ``--post-trials``
episodes (so that controllers from different group sizes are compared on equal
terms); mean (std) over ``--seeds`` runs.

    python benchmarks/khepera_group_size.py           # defaults: ~6 min on 2 CPU cores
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from khepera_noise_study import make_post_evaluator  # noqa: E402

from evojax_swarm import Trainer, make_strategy, make_task  # noqa: E402

ROOT = Path(__file__).resolve().parent
BOX = dict(lo=-10.0, hi=10.0)


def run(label, n_agents, neighbourhood, args, k_closest=2, radius=0.4):
    base = dict(n_steps=args.n_steps, arena="open", arena_size=args.arena_size)
    task = make_task("khepera_obstacle_avoidance", n_agents=n_agents, heterogeneous=True,
                     neighbourhood="none" if neighbourhood == "ring" else neighbourhood,
                     k_closest=k_closest, comm_radius=radius, **base)
    topology = "ring" if neighbourhood == "ring" else "given"
    strategy = make_strategy("pso", dim=task.dim, pop_size=20, topology=topology, ring_k=1, **BOX)
    trainer = Trainer(strategy, task)
    n_gen = trainer.generations_for_budget(args.budget)
    keys = jax.random.split(jax.random.key(hash(label) % 2**31), args.seeds)
    t0 = time.perf_counter()
    states, hist = trainer.replicate(keys, n_gen)
    jax.block_until_ready(states)
    t_train = time.perf_counter() - t0
    best_theta, best_fit = jax.vmap(strategy.best)(states.strategy_state)
    alone = make_task("khepera_obstacle_avoidance", n_agents=1, **base)
    post = np.asarray(make_post_evaluator(alone, args.post_trials)(jax.random.key(7), best_theta))
    return {
        "benchmark": "khepera_group_size",
        "study": label.split(":")[0],
        "label": label,
        "n_agents": n_agents,
        "neighbourhood": neighbourhood,
        "comm_radius": radius if neighbourhood == "radius" else None,
        "budget_evaluations": args.budget,
        "generations": n_gen,
        "seeds": args.seeds,
        "best_post_mean": float(post.mean()),
        "best_post_std": float(post.std()),
        "best_reported_mean": float(np.mean(np.asarray(best_fit))),
        "train_s": t_train,
        "device": str(jax.devices()[0].device_kind),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "jax": jax.__version__,
        "command": " ".join(sys.argv),
    }, hist


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--budget", type=int, default=2000)
    p.add_argument("--seeds", type=int, default=6)
    p.add_argument("--n-steps", type=int, default=200)
    p.add_argument("--arena-size", type=float, default=1.2)
    p.add_argument("--post-trials", type=int, default=100)
    p.add_argument("--group-sizes", type=int, nargs="+", default=[1, 2, 5, 10, 20])
    p.add_argument("--radii", type=float, nargs="+", default=[0.1, 0.2, 0.4, 0.8])
    p.add_argument("--out", default=str(ROOT / "results" / "khepera_group_size.jsonl"))
    p.add_argument("--plot", default=str(ROOT / "results" / "khepera_group_size.png"))
    args = p.parse_args(argv)

    jobs = [(f"group_size:N={n}", n, "ring", {}) for n in args.group_sizes]
    jobs += [("neighbourhood:ring", 20, "ring", {}), ("neighbourhood:2-closest", 20, "closest", {}),
             ("neighbourhood:radius 0.4 m", 20, "radius", {"radius": 0.4})]
    jobs += [(f"radius:r={r:g} m", 20, "radius", {"radius": r}) for r in args.radii]
    rows, hists, done = [], {}, {}
    t_all = time.perf_counter()
    with open(args.out, "a") as out:
        for label, n, nb, kw in jobs:
            key = (n, nb, kw.get("radius"))
            if key in done:  # the same configuration in two studies: run it once
                row = {**done[key], "study": label.split(":")[0], "label": label}
            else:
                row, hists[key] = run(label, n, nb, args, **kw)
                done[key] = row
            hists[label] = hists[key]
            rows.append(row)
            line = json.dumps(row)
            print(line, flush=True)
            out.write(line + "\n")
    total = time.perf_counter() - t_all

    for study, title in [("group_size", "Group size (distributed PSO, ring)"),
                         ("neighbourhood", "Neighbourhoods at N = 20"),
                         ("radius", "Communication range, model 2 (N = 20)")]:
        print(f"\n{title}: best controllers post-evaluated alone over {args.post_trials} episodes, "
              f"mean (std) over {args.seeds} seeds [reported]")
        for r in rows:
            if r["study"] == study:
                print(f"  {r['label'].split(':')[1]:16} {r['best_post_mean']:.3f} ({r['best_post_std']:.3f})"
                      f" [{r['best_reported_mean']:.3f}]")
    print(f"\ntotal {total:.0f} s; wrote {args.out} and {args.plot}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8), dpi=110)
    for ax, study in zip(axes[:3], ["group_size", "neighbourhood", "radius"]):
        sub = [r for r in rows if r["study"] == study]
        ax.bar(range(len(sub)), [r["best_post_mean"] for r in sub], yerr=[r["best_post_std"] for r in sub],
               color="tab:red", capsize=3)
        ax.set_xticks(range(len(sub)), [r["label"].split(":")[1] for r in sub], fontsize=8)
        ax.set_title(study.replace("_", " "))
    axes[0].set_ylabel("post-evaluated fitness of best")
    ax = axes[3]
    for r in rows:
        if r["study"] == "radius":
            h = hists[r["label"]]
            ax.plot(h["evaluations"][0], h["fitness_mean"].mean(0), label=r["label"].split(":")[1])
    ax.set_title("average swarm performance during evolution")
    ax.set_xlabel("candidate evaluations")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.plot)


if __name__ == "__main__":
    main()
