"""A run's controllers on its post-evaluation's own 100 epochs, scored under both readings of the exploration term:
the default count (25 zones of 60 cm) and the footnote-4 reading (``task.zones_full=6``: the 6 zones a 3 m walk
from the centre reaches along the corridors are worth F_x = 1; `../README.md`, "Full marks for the reachable
zones"). The run's own reading must give back its ``evolution/post.jsonl`` (checked). The same rescoring the
committed rule-model controllers had (`../hole_avoidance_h100/posteval_zones_full_6.*`: 0.403-0.511).

    python benchmarks/results/hole_avoidance_physics/rescore.py benchmarks/results/hole_avoidance_physics/cpu_pilot
    python benchmarks/results/hole_avoidance_physics/rescore.py benchmarks/results/hole_avoidance_physics/cpu_zones6

(~6 min each on this 2-core CPU). Genomes: the last generation's best (``evolution/post_genome.npy``, the paper's
choice) and the best ever (``evolution/best_genome.npy``). Writes ``FOLDER/rescore.jsonl`` (one line per genome
and reading).
"""
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

from evojax_swarm import experiment
from evojax_swarm.tasks import post_evaluate

READINGS = (("default (25 zones)", "task.zones_full=0"), ("zones_full=6", "task.zones_full=6"))


def main(folder: Path) -> None:
    run = folder / "evolution"
    post = json.loads((run / "post.jsonl").read_text().splitlines()[0])
    base = experiment.load_scenario(str(run / "config.toml"))
    own = experiment.build(base).task.zones_full
    rows = []
    for reading, setting in READINGS:
        exp = experiment.build(experiment.apply_overrides(base, [setting]))
        for name in ("post_genome", "best_genome"):
            theta = np.load(run / f"{name}.npy")
            t = time.perf_counter()
            fitness, comps = jax.device_get(post_evaluate(exp.task, theta[None], jax.random.key(post["seed"]),
                                                          post["episodes"]))
            row = {"genome": name, "reading": reading, "evolved_under": f"zones_full={own}", "episodes": post["episodes"],
                   "seed": post["seed"], "mean": float(np.mean(fitness)), "std": float(np.std(fitness)),
                   **{k: float(np.mean(v)) for k, v in comps.items()}, "wall_s": time.perf_counter() - t}
            rows.append(row)
            print(json.dumps(row))
            if name == "post_genome" and exp.task.zones_full == own:  # the study's own post-evaluation, again
                np.testing.assert_allclose(fitness[0], post["post_fitness"], rtol=1e-5, atol=1e-6)
    (folder / "rescore.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


if __name__ == "__main__":
    main(Path(sys.argv[1]).resolve())
