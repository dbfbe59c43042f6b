"""The committed best controllers of the rule-model evolution (benchmarks/results/hole_avoidance_h100),
post-evaluated in the rule model and in the physics model, same epochs."""
import json, sys, time, numpy as np, jax
from evojax_swarm import experiment
from evojax_swarm.config import load
from evojax_swarm.tasks import post_evaluate
genomes = np.atleast_2d(np.load("benchmarks/results/hole_avoidance_h100/best_genomes.npy"))
episodes = int(sys.argv[1])
for model, extra in (("rule", ["task.hole_model=rule", "task.fall_rule=body"]), ("physics", [])):
    task = experiment.build(load("hole_avoidance", overrides=extra)).task
    t = time.perf_counter()
    fit, comps = jax.device_get(post_evaluate(task, genomes, jax.random.key(11), episodes))
    row = {"hole_model": model, "episodes": episodes, "n_genomes": len(genomes), "fitness_mean": float(np.mean(fit)),
           "fitness_per_genome": np.round(np.mean(fit, axis=1), 4).tolist(),
           **{k: float(np.mean(v)) for k, v in comps.items()}, "wall_s": round(time.perf_counter() - t, 1),
           "device": "cpu (2 cores)", "command": "python benchmarks/results/hole_avoidance_physics/rule_controllers_in_physics.py " + sys.argv[1]}
    print(json.dumps(row), flush=True)
