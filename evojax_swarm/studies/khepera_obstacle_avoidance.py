"""Evolving obstacle avoidance (Floreano & Mondada 1996; seed 000, "Learning to avoid
obstacles by shaping a neural network controller using genetic algorithms").

Modelled (:class:`~evojax_swarm.tasks.khepera.KheperaObstacleAvoidance`, scenario
``khepera_obstacle_avoidance``): one Khepera-like robot in a maze with 8 noisy IR
proximity sensors, 6 in front and 2 at the back; the controller is 8 inputs + bias -> 2
sigmoid motor neurons with recurrent connections (22 synaptic weights), evolved by a GA
for 100 generations ("Generation 100"); the fitness, accumulated over the evaluation span
and normalized over the number of control loops::

    Phi = V (1 - sqrt(dv)) (1 - i)

The direction of motion is not in the fitness (``V`` is the absolute mean wheel speed),
so which side leads is the GA's choice: the lecture's point is that it "automatically
discovers" the asymmetry of the sensors and drives front first. Each run's reported best
is post-evaluated by the run loop's ``[post]`` (100 fresh episodes), which also averages
the task's unscored ``forward`` component, the signed mean wheel speed.

Assumed (the lecture gives neither): the maze (two staggered walls and three pillars in a
0.8 m square), 200 control steps of 0.1 s, population 80 with 20 parents, uniform crossover
0.6, Gaussian mutation rate 0.15 with sigma 2 in [-10, 10], 4 seeds.

Writes ``khepera_obstacle_avoidance.jsonl`` (one row: per-seed post-evaluated fitness,
front-first share, fitness rise), ``.md`` and ``.png`` (fitness evolution).
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

from evojax_swarm import experiment
from evojax_swarm.io.report import markdown_table
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, register_study
from evojax_swarm.studies.khepera_common import best_genomes, per_replication, read_rows, spread, write_rows
from evojax_swarm.studies.runner import load_study_scenario, run_scenario

STEM = "khepera_obstacle_avoidance"
SCENARIO = "khepera_obstacle_avoidance"

CLAIMS = (
    Claim(id="000.fm_front_first",
          statement="Direction of motion not encoded in the fitness: the GA discovers the asymmetry of the sensors "
                    "(6 in front, 2 at the back) and the evolved robot moves front first",
          source="W6 'Evolved obstacle avoidance behavior' (Floreano & Mondada 1996, generation 100)",
          quantity="share of the post-evaluated best's wheel travel made front first, (1 + forward / V) / 2 with "
                   "forward the signed and V the absolute mean wheel speed, 100 episodes, per seed (> 0.5)",
          test="greater", threshold=0.5),
    Claim(id="000.fm_fitness_rises",
          statement="Fitness rises over the generations of evolution",
          source="W6 'Evolving obstacle avoidance' (fitness evolution figure)",
          quantity="mean fitness Phi of the population over the last tenth of the generations minus over the first "
                   "tenth, per seed (> 0)",
          test="greater", threshold=0.0),
)  # fmt: skip


def _tenth_means(curve: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k = max(curve.shape[1] // 10, 1)
    return curve[:, :k].mean(axis=1), curve[:, -k:].mean(axis=1)


def run(ctx: StudyContext) -> None:
    run_dir = run_scenario(ctx, SCENARIO, sub=SCENARIO)
    info = experiment.read_run(run_dir)
    post = info["post"]
    forward = np.asarray([r["post_forward"] for r in post])
    speed = np.asarray([r["post_speed"] for r in post])
    first, last = _tenth_means(per_replication(info["metrics"], "fitness_mean"))
    best_post = [r["post_fitness_mean"] for r in post]
    s = spread(best_post)
    row = {"benchmark": STEM, "arena": info["config"]["task"]["arena"], "generations": info["summary"]["generations"],
           "evaluations": info["summary"]["evaluations"], "seeds": info["summary"]["replications"],
           "post_trials": post[0]["episodes"], "best_post_mean": s["mean"], "best_post_std": s["std"],
           "best_post": best_post, "forward": forward.tolist(), "speed": speed.tolist(),
           "front_first": ((1.0 + forward / np.maximum(speed, 1e-9)) / 2.0).tolist(),
           "population_fitness_first": first.tolist(), "population_fitness_last": last.tolist(),
           "fitness_rise": (last - first).tolist(), "run_dir": run_dir.name}  # fmt: skip
    write_rows(ctx.out_dir / f"{STEM}.jsonl", [row])
    (ctx.out_dir / f"{STEM}.md").write_text("\n".join([
        f"# Obstacle avoidance (Floreano & Mondada 1996), {row['arena']}, {row['generations']} generations", "",
        markdown_table(["seed", "post-evaluated Phi", "front-first share", "population Phi, first / last tenth"],
                       [[i, f"{row['best_post'][i]:.3f}", f"{row['front_first'][i]:.3f}",
                         f"{first[i]:.3f} / {last[i]:.3f}"] for i in range(row["seeds"])]), ""]))  # fmt: skip
    _plot(ctx.out_dir, info["metrics"])
    if ctx.draw and ctx.profile != "quick":
        from evojax_swarm.io.pictures import draw_best

        exp = experiment.build(load_study_scenario(ctx, SCENARIO))
        i = int(np.argmax(best_post))
        draw_best(exp.task, ctx.out_dir, best_genomes(run_dir)[i], jax.random.key(exp.seed))


def measure(out_dir: Path) -> dict[str, Sample]:
    rows = read_rows(Path(out_dir) / f"{STEM}.jsonl")
    if not rows:
        return {}
    row = rows[0]
    return {"000.fm_front_first": Sample(row["front_first"], unit_of_n="seeds"),
            "000.fm_fitness_rises": Sample(row["fitness_rise"], unit_of_n="seeds")}


def _plot(out_dir: Path, metrics: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.8), dpi=110)
    gens = per_replication(metrics, "generation")[0]
    for field, label in (("fitness_mean", "population mean"), ("fitness_best", "best of generation")):
        curve = per_replication(metrics, field)
        ax.plot(gens, curve.mean(0), label=label)
        ax.fill_between(gens, curve.min(0), curve.max(0), alpha=0.15, lw=0)
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness Phi (mean, range over seeds)")
    ax.set_title("Fitness evolution")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_dir / f"{STEM}.png")
    plt.close(fig)


STUDY = register_study(Study(
    name="khepera_obstacle_avoidance",
    seed="000",
    title="Floreano & Mondada's evolved obstacle avoidance: a GA shapes a 22-weight recurrent network",
    paper="Swarm Intelligence lecture W6 (seed 000); Floreano & Mondada 1996",
    claims=CLAIMS,
    scenarios=(SCENARIO,),
    replications="quick 2, default 4 seeds (vmapped)",
    post_evaluation="each run's reported best over 100 fresh episodes (the run loop's [post])",
    outputs=(f"{STEM}.jsonl", f"{STEM}.md", f"{STEM}.png", f"{STEM}_best.png"),
    profiles={
        "quick": Profile("3 generations of 16, 40 steps, 2 seeds, 5 post-evaluation episodes"),
        "default": Profile("100 generations of 80, 200 steps, 4 seeds, 100 post-evaluation episodes (the lecture's "
                           "'generation 100')"),
    },
    run=run,
    measure=measure,
))  # fmt: skip
