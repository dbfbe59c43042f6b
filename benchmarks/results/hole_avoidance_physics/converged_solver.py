"""The fast solver path (Newton, 1 iteration, 4 line-search steps) against a converged solver
(Newton, 100 iterations, 50 line-search steps) on the hole-avoidance task with real holes:
the same genomes, the same epochs, fitness and components per epoch.

    python benchmarks/results/hole_avoidance_physics/converged_solver.py > benchmarks/results/hole_avoidance_physics/converged_solver.jsonl
"""
import json, time
import jax
import numpy as np
from evojax_swarm import experiment
from evojax_swarm.config import load
from evojax_swarm.tasks import post_evaluate

genomes = np.atleast_2d(np.load("benchmarks/results/hole_avoidance_h100/best_genomes.npy"))[:4]
out = {}
for name, extra in (("fast", []), ("converged", ["task.solver_iterations=100", "task.ls_iterations=50"])):
    task = experiment.build(load("hole_avoidance", overrides=extra)).task
    t = time.perf_counter()
    fit, comps = jax.device_get(post_evaluate(task, genomes, jax.random.key(5), 4))
    out[name] = (np.asarray(fit), {k: np.asarray(v) for k, v in comps.items()})
    print(json.dumps({"solver": name, "iterations": task.solver_iterations, "ls_iterations": task.ls_iterations,
                      "fitness": np.round(out[name][0], 4).tolist(),
                      **{k: np.round(v.reshape(v.shape[0], -1), 4).tolist() for k, v in out[name][1].items()},
                      "wall_s": round(time.perf_counter() - t, 1), "device": "cpu (2 cores, shared)"}), flush=True)
d = np.abs(out["fast"][0] - out["converged"][0])
print(json.dumps({"max_abs_fitness_difference": float(d.max()), "mean_abs_fitness_difference": float(d.mean()),
                  "same_survival": bool(np.array_equal(out["fast"][1]["survival"], out["converged"][1]["survival"])),
                  "n_epochs": int(d.size)}), flush=True)
