"""The pilot's controllers on the post-evaluation's own 100 epochs, rescored under the footnote-4 reading of the
exploration term (``task.zones_full=6``: the 6 zones a 3 m walk from the centre reaches along the corridors are
worth F_x = 1; `../../README.md`, "Full marks for the reachable zones"), beside the default count (25 zones),
which must give back ``evolution/post.jsonl``. The same rescoring the committed rule-model controllers had
(`../../hole_avoidance_h100/posteval_zones_full_6.*`: 0.403-0.511). A sensitivity reading, not a Table 1 row:
the controllers were evolved under the default count.

    python benchmarks/results/hole_avoidance_physics/cpu_pilot/rescore.py

Genomes: the last generation's best (``evolution/post_genome.npy``, the paper's choice) and the best ever
(``evolution/best_genome.npy``). Writes ``rescore.jsonl`` (one line per genome and reading).
"""
import json
import time
from pathlib import Path

import jax
import numpy as np

from evojax_swarm import experiment
from evojax_swarm.tasks import post_evaluate

HERE = Path(__file__).resolve().parent
RUN = HERE / "evolution"
post = json.loads((RUN / "post.jsonl").read_text().splitlines()[0])
rows = []
for reading, sets in (("default (25 zones)", []), ("zones_full=6", ["task.zones_full=6"])):
    exp = experiment.build(experiment.apply_overrides(experiment.load_scenario(str(RUN / "config.toml")), sets))
    for name in ("post_genome", "best_genome"):
        theta = np.load(RUN / f"{name}.npy")
        t = time.perf_counter()
        fitness, comps = jax.device_get(post_evaluate(exp.task, theta[None], jax.random.key(post["seed"]),
                                                      post["episodes"]))
        row = {"genome": name, "reading": reading, "episodes": post["episodes"], "seed": post["seed"],
               "mean": float(np.mean(fitness)), "std": float(np.std(fitness)),
               **{k: float(np.mean(v)) for k, v in comps.items()}, "wall_s": time.perf_counter() - t}
        rows.append(row)
        print(json.dumps(row))
        if name == "post_genome" and not sets:  # the study's own post-evaluation, again
            np.testing.assert_allclose(fitness[0], post["post_fitness"], rtol=1e-5, atol=1e-6)
(HERE / "rescore.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
