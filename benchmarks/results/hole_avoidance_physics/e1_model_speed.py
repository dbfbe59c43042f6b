"""e1 in its own model (a plane, no arena geoms) against e1 in the arena model with the chain
on the room's floor below the arena (how it ran before): whole hole-avoidance episodes,
vmapped over a batch of random genomes, in one process, timed alternately after
``block_until_ready`` (compile apart), and their fitness over the same genomes and epochs.
One JSON line per measurement.

    python benchmarks/results/hole_avoidance_physics/e1_model_speed.py [BATCH ...] > benchmarks/results/hole_avoidance_physics/e1_model_speed.jsonl
"""
import dataclasses
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm.tasks.hole_avoidance import HoleAvoidance


@dataclasses.dataclass(frozen=True)
class UnderTheArena(HoleAvoidance):
    """The baseline: e1 steps the arena model, the chain ``drop`` below the arena on the room's floor."""

    def reset(self, key):
        world = super().reset(key)
        z = jnp.asarray(self.swarm.root_qpos) + 2
        return dataclasses.replace(world, data=world.data.replace(qpos=world.data.qpos.at[z].add(-self.drop)))

    def _e1_physics(self, data):
        return self._arena_physics(data)


def main(batches):
    device = jax.devices()[0]
    for batch in batches:
        rng = np.random.default_rng(0)
        thetas = jnp.asarray(rng.uniform(-10, 10, (batch, 1, HoleAvoidance().dim)), jnp.float32)
        keys = jax.random.split(jax.random.key(5), batch)
        runs = {}
        # both with the room's floor, which the baseline's e1 runs on (the task's default leaves it out)
        for name, task in (("e1_own_model", HoleAvoidance(room_floor=True)), ("e1_under_the_arena", UnderTheArena(room_floor=True))):
            f = jax.jit(jax.vmap(task.evaluate))
            t0 = time.perf_counter()
            f = f.lower(keys, thetas).compile()
            runs[name] = {"f": f, "compile_s": time.perf_counter() - t0, "times": []}
        for _ in range(3):  # alternately
            for r in runs.values():
                t0 = time.perf_counter()
                out = jax.block_until_ready(r["f"](keys, thetas))
                r["times"].append(time.perf_counter() - t0)
                r["fitness"] = np.asarray(out.fitness).ravel()
        base = min(runs["e1_under_the_arena"]["times"])
        for name, r in runs.items():
            print(json.dumps({
                "bench": "hole_avoidance_e1_model", "variant": name, "batch": batch,
                "episode_steps": HoleAvoidance().n_steps * HoleAvoidance().n_substeps,
                "compile_s": round(r["compile_s"], 2), "run_s": [round(t, 3) for t in r["times"]],
                "best_run_s": round(min(r["times"]), 3), "speedup_vs_under_the_arena": round(base / min(r["times"]), 3),
                "mean_fitness": round(float(np.mean(r["fitness"])), 4),
                "device": f"{device.platform}:{device.device_kind}", "cpus": len(os.sched_getaffinity(0)),
                "command": " ".join(["python"] + sys.argv),
            }), flush=True)


if __name__ == "__main__":
    main([int(b) for b in sys.argv[1:]] or [16, 64])
