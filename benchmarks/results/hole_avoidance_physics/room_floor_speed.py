"""The arena model without the room's floor (``room_floor = False``, the task's default)
against the model with it: whole hole-avoidance episodes, vmapped over a batch of random
genomes, in one process, timed alternately after ``block_until_ready`` (compile apart), and
their fitness over the same genomes and epochs (the same but for float rounding: the floor
is never touched before a fall freezes the world). One JSON line per measurement.

    python benchmarks/results/hole_avoidance_physics/room_floor_speed.py [BATCH ...] > benchmarks/results/hole_avoidance_physics/room_floor_speed.jsonl
"""
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm.tasks.hole_avoidance import HoleAvoidance


def main(batches):
    device = jax.devices()[0]
    for batch in batches:
        rng = np.random.default_rng(0)
        thetas = jnp.asarray(rng.uniform(-10, 10, (batch, 1, HoleAvoidance().dim)), jnp.float32)
        keys = jax.random.split(jax.random.key(5), batch)
        runs = {}
        for name, task in (("no_room_floor", HoleAvoidance()), ("room_floor", HoleAvoidance(room_floor=True))):
            f = jax.jit(jax.vmap(task.evaluate))
            t0 = time.perf_counter()
            f = f.lower(keys, thetas).compile()
            runs[name] = {"f": f, "compile_s": time.perf_counter() - t0, "times": [], "ngeom": task.swarm.model.ngeom}
        for _ in range(3):  # alternately
            for r in runs.values():
                t0 = time.perf_counter()
                out = jax.block_until_ready(r["f"](keys, thetas))
                r["times"].append(time.perf_counter() - t0)
                r["fitness"] = np.asarray(out.fitness).ravel()
        base = min(runs["room_floor"]["times"])
        for name, r in runs.items():
            print(json.dumps({
                "bench": "hole_avoidance_room_floor", "variant": name, "batch": batch, "ngeom": r["ngeom"],
                "episode_steps": HoleAvoidance().n_steps * HoleAvoidance().n_substeps,
                "compile_s": round(r["compile_s"], 2), "run_s": [round(t, 3) for t in r["times"]],
                "best_run_s": round(min(r["times"]), 3), "speedup_vs_room_floor": round(base / min(r["times"]), 3),
                "mean_fitness": round(float(np.mean(r["fitness"])), 4),
                "max_abs_fitness_diff": round(float(np.abs(r["fitness"] - runs["room_floor"]["fitness"]).max()), 5)
                if "fitness" in runs["room_floor"] else None,
                "device": f"{device.platform}:{device.device_kind}", "cpus": len(os.sched_getaffinity(0)),
                "command": " ".join(["python"] + sys.argv),
            }), flush=True)


if __name__ == "__main__":
    main([int(b) for b in sys.argv[1:]] or [16, 64])
