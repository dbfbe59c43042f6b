"""Evolving homing behaviour (Floreano & Mondada 1996; seed 000, "Evolving homing
behavior"): a Khepera with a simulated battery, a charging nest under a light source and
a recurrent hidden layer, evolved for 240 generations, 102 parameters, real-to-real encoding.

The lecture's (seed 000), in its words: the fitness ``Phi = V (1 - i)`` (``V`` the mean
speed of the wheels, ``i`` the activation of the most active proximity sensor),
"accumulated during life span, normalized over maximal number (150) of control loops";
"no explicit expression of battery level/duration in the fitness function (implicit)";
"chromosome length: 102 parameters (real-to-real encoding)"; "generations: 240"; the
set-up (a light tower above a charging area, the robot's sensors); and what it shows:
battery energy and the two wheel activations over a life ("reach the nest -> battery
recharging -> turn on spot -> out of the nest"), the number of control loops per
evaluation span over the generations, the fitness evolution, the evolved trajectory, and
"activation of the fourth neuron in the hidden layer", a function of battery level,
orientation to the light source and distance from it.

Modelled: the task :class:`~evojax_swarm.tasks.khepera_homing.KheperaHoming` (its
docstring lists the physics and each assumed value with its source) and the ``elman``
policy, 12 sensors -> 5 recurrent sigmoid hidden units -> 2 sigmoid motors
(``12*5 + 5*5 + 5 + 5*2 + 2 = 102``), scenario ``khepera_homing``.

Ours (the lecture gives none of them; Floreano & Mondada 1996 as recalled where said):

- the GA: the population of 100 is Floreano & Mondada 1996's as recalled, not verified
  (the slides give no population for homing); truncation to the 20 best, 5 offspring
  each, uniform crossover 0.6, Gaussian mutation (rate 0.15, sigma 2) in [-10, 10], no
  elitism: the operators of ``khepera_obstacle_avoidance``. Each individual lives once
  (one evaluation, as on the real robot), from a random pose with a full battery;
- the champion of a replication: every member of its final population lived
  ``SELECTION_EPISODES`` lives (keys the evolution and the post-evaluation never use),
  the best mean is the champion, and the champion lives the run loop's ``[post]`` lives
  (100, ``key(seed + 1)``), every loop kept. The run loop's own post-evaluated best-so-far
  (chosen on the single life each genome lived in evolution) is reported beside it;
- what is drawn: the champion of the best replication (highest post-evaluated mean), in
  the first of its post-evaluation lives in which it enters the nest (life 0 if none);
- the analysis of the hidden layer: over that champion's post-evaluation lives (every
  loop lived, pooled), for each hidden unit a least-squares fit of its activation on
  battery level, orientation to the light (cos and sin of the angle between heading and
  the direction to the tower) and distance to the tower; the unit the fit explains best
  (largest R^2) is drawn, as the lecture draws "the fourth" (its order is arbitrary).

Claims: (1) the champion recharges at the nest in most of its lives; (2) the control loops
per evaluation span grow over evolution (mean over the last 10 of 240 generations over the
first 10). Writes ``homing.jsonl`` (one row: per-replication values), ``homing.md``,
``homing_fitness.png``, ``homing_loops.png``, and, from the best replication's champion,
``homing_life.png`` (battery and wheel activations over a life), ``homing_trajectory.png``
(the path into and out of the nest) and ``homing_neuron.png`` (the hidden unit's activation
against battery, orientation and distance, and over the arena).
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm.io.report import markdown_table
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, register_study
from evojax_swarm.studies.khepera_common import (
    final_population,
    final_state,
    per_replication,
    post_key,
    read_rows,
    write_rows,
)
from evojax_swarm.studies.runner import run_scenario
from evojax_swarm.tasks import post_evaluate
from evojax_swarm.tasks.khepera_homing import KheperaHoming

STEM = "homing"
SCENARIO = "khepera_homing"
#: lives each member of the final population lives to choose the champion (quick: 2)
SELECTION_EPISODES = 20
#: generations averaged at each end of the control-loop curve (the claim's "first 10" / "last 10")
ENDS = 10

CLAIMS = (
    Claim(id="000.homing_recharges",
          statement="Evolved robots reach the nest before the battery runs out, recharge, turn on the spot and "
                    "leave the nest",
          source="W6 'Evolving homing behavior' (battery energy and wheel activations: battery recharging vs "
                 "motion patterns)",
          quantity="share of the champion's 100 post-evaluation lives in which it enters the nest (and so "
                   "recharges before its battery is empty), per replication (> 0.5)",
          test="greater", threshold=0.5),
    Claim(id="000.homing_longer_life",
          statement="The number of control loops per evaluation span grows during evolution (life is extended "
                    "by recharging, with no battery term in the fitness)",
          source="W6 'Evolving homing behavior' (evolution of # control loops per evaluation span)",
          quantity="population-mean control loops per evaluation span over the last 10 of 240 generations over "
                   "the first 10, per replication (> 1)",
          test="greater", threshold=1.0),
)  # fmt: skip


# -- run -------------------------------------------------------------------------------
def _champions(task: KheperaHoming, population: np.ndarray, key: jax.Array, episodes: int):
    """Every member of f32[R, pop, dim] over ``episodes`` lives; the best mean per replication.

    Returns (champions f32[R, dim], their selection fitness f32[R])."""
    n_rep, pop, dim = population.shape
    fitness, _ = jax.device_get(post_evaluate(task, jnp.asarray(population.reshape(-1, dim)), key, episodes))
    mean = np.asarray(fitness).mean(axis=1).reshape(n_rep, pop)
    best = mean.argmax(axis=1)
    return population[np.arange(n_rep), best], mean[np.arange(n_rep), best]


def _first_last(curve: np.ndarray, k: int = ENDS) -> tuple[np.ndarray, np.ndarray]:
    k = max(min(k, curve.shape[1] // 2), 1)
    return curve[:, :k].mean(axis=1), curve[:, -k:].mean(axis=1)


def run(ctx: StudyContext) -> None:
    run_dir = run_scenario(ctx, SCENARIO, sub=SCENARIO)
    exp, state = final_state(run_dir)
    task, cfg = exp.task, exp.config
    population = final_population(exp.strategy, state.strategy_state).reshape(exp.replications, -1, task.dim)
    n_select = 2 if ctx.profile == "quick" else SELECTION_EPISODES
    episodes = int(cfg["post"]["episodes"])
    # keys of their own: key(seed + 1) is the post-evaluation's, key(seed) the evolution's root
    champions, selection_fitness = _champions(task, population, jax.random.key(cfg["seed"] + 2), n_select)
    # the champions' post-evaluation lives, every loop kept: those of the run loop's [post]
    lives = task.lives(jax.random.split(post_key(cfg), episodes), champions)
    lucky = read_rows(run_dir / "post.jsonl")  # the run loop's best-so-far over the same lives

    metrics = read_rows(run_dir / "metrics.jsonl")
    loops = per_replication(metrics, "mean/steps")
    first, last = _first_last(loops)
    fit_first, fit_last = _first_last(per_replication(metrics, "fitness_mean"))
    i = int(np.argmax(lives["fitness"].mean(axis=1)))  # the best replication's champion is shown
    best = {k: v[i] for k, v in lives.items()}
    shown = int(np.argmax(best["recharges"] >= 1)) if (best["recharges"] >= 1).any() else 0
    analysis = hidden_analysis(task, best)
    row = {"benchmark": STEM, "generations": int(loops.shape[1]), "replications": exp.replications,
           "pop_size": int(population.shape[1]), "n_steps": task.n_steps, "battery_steps": task.battery_steps,
           "selection_episodes": n_select, "post_episodes": episodes,
           "recharge_share": (lives["recharges"] >= 1).mean(axis=1).tolist(),
           "champion_post_fitness": lives["fitness"].mean(axis=1).tolist(),
           "champion_selection_fitness": selection_fitness.tolist(),
           "champion_loops": lives["steps"].mean(axis=1).tolist(),
           "champion_recharges": lives["recharges"].mean(axis=1).tolist(),
           "champion_speed": lives["speed"].mean(axis=1).tolist(),
           "champion_clearance": lives["clearance"].mean(axis=1).tolist(),
           "champion_displacement_ratio": [displacement_ratio(task, {k: v[r] for k, v in lives.items()})
                                           for r in range(exp.replications)],
           "best_so_far_post_fitness": [r["post_fitness_mean"] for r in lucky],
           "best_so_far_post_loops": [r["post_steps"] for r in lucky],
           "best_so_far_post_recharges": [r["post_recharges"] for r in lucky],
           "loops_first": first.tolist(), "loops_last": last.tolist(), "loops_ratio": (last / first).tolist(),
           "fitness_first": fit_first.tolist(), "fitness_last": fit_last.tolist(),
           "shown_replication": i, "shown_life": shown, "analysis_lives": episodes,
           "hidden_r2": analysis["r2"].tolist(), "hidden_unit": analysis["unit"],
           "hidden_coefficients": analysis["coefficients"].tolist(), "hidden_terms": list(analysis["terms"]),
           "run_dir": run_dir.name}  # fmt: skip
    np.save(ctx.out_dir / "champions.npy", champions)
    write_rows(ctx.out_dir / f"{STEM}.jsonl", [row])
    _table(ctx.out_dir, row)
    if ctx.draw:
        _plot_curves(ctx.out_dir, metrics)
        _plot_life(ctx.out_dir, task, {k: v[shown] for k, v in best.items()}, row)
        _plot_trajectory(ctx.out_dir, task, {k: v[shown] for k, v in best.items()}, row)
        _plot_neuron(ctx.out_dir, task, best, analysis)


def measure(out_dir: Path) -> dict[str, Sample]:
    rows = read_rows(Path(out_dir) / f"{STEM}.jsonl")
    if not rows:
        return {}
    row = rows[0]
    return {"000.homing_recharges": Sample(row["recharge_share"], unit_of_n="replications"),
            "000.homing_longer_life": Sample(row["loops_ratio"], unit_of_n="replications")}


# -- analysis ---------------------------------------------------------------------------
def light_geometry(task: KheperaHoming, position: np.ndarray, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distance to the light tower in the plane (m), orientation to it: the angle from the
    heading to the direction of the tower, in (-pi, pi], 0 facing it)."""
    to_light = np.asarray(task.nest_centre, np.float32) - position
    distance = np.linalg.norm(to_light, axis=-1)
    bearing = np.arctan2(to_light[..., 1], to_light[..., 0])
    return distance, np.angle(np.exp(1j * (bearing - heading)))


def hidden_analysis(task: KheperaHoming, lives: dict[str, np.ndarray]) -> dict:
    """Each hidden unit's activation, over every loop lived, fitted by least squares on
    battery level, cos / sin of the orientation to the light and distance to it (with a
    constant): R^2 per unit, the unit of the largest R^2, its coefficients, and the
    pooled samples (activation, battery, orientation, distance, position)."""
    alive = lives["alive"][:, :-1]  # the loop began with charge: the robot acted
    battery = lives["battery"][:, :-1][alive]  # what the network read at that loop
    distance, orientation = light_geometry(task, lives["position"][:, :-1], lives["heading"][:, :-1])
    distance, orientation = distance[alive], orientation[alive]
    hidden = lives["hidden"][alive]  # [samples, n_hidden]
    terms = ("1", "battery", "cos(orientation)", "sin(orientation)", "distance (m)")
    design = np.stack([np.ones_like(battery), battery, np.cos(orientation), np.sin(orientation), distance], axis=1)
    coef, *_ = np.linalg.lstsq(design, hidden, rcond=None)
    resid = hidden - design @ coef
    var = hidden.var(axis=0)
    r2 = np.where(var > 1e-12, 1.0 - resid.var(axis=0) / np.maximum(var, 1e-12), 0.0)
    unit = int(np.argmax(r2))
    return {"r2": r2, "unit": unit, "coefficients": coef[:, unit], "terms": terms, "activation": hidden[:, unit],
            "battery": battery, "orientation": orientation, "distance": distance,
            "position": lives["position"][:, :-1][alive]}  # fmt: skip


def displacement_ratio(task: KheperaHoming, lives: dict[str, np.ndarray]) -> float:
    """Distance the robot's centre travelled over the distance its commanded mean wheel
    speed ``V`` would cover, over the loops lived of ``lives``: near 1 for a robot that
    drives where ``V`` says, near 0 for one that earns ``V`` by going back and forth."""
    alive = lives["alive"][:, :-1]
    step = np.linalg.norm(np.diff(lives["position"], axis=1), axis=-1)
    w = 2.0 * lives["motors"] - 1.0
    commanded = np.abs(w[..., 0] + w[..., 1]) / 2.0 * task.max_wheel_speed * task.control_dt
    return float(step[alive].sum() / max(commanded[alive].sum(), 1e-12))


# -- tables and figures -------------------------------------------------------------------
def _table(out_dir: Path, row: dict) -> None:
    headers = ["replication", "champion: lives recharging", "loops / life", "entries / life", "post Phi",
               "best-so-far post Phi", "loops first / last 10 gen"]  # fmt: skip
    body = [[r, f"{row['recharge_share'][r]:.2f}", f"{row['champion_loops'][r]:.1f}",
             f"{row['champion_recharges'][r]:.2f}", f"{row['champion_post_fitness'][r]:.3f}",
             f"{row['best_so_far_post_fitness'][r]:.3f}", f"{row['loops_first'][r]:.1f} / {row['loops_last'][r]:.1f}"]
            for r in range(row["replications"])]  # fmt: skip
    r2 = ", ".join(f"h{j}: {v:.2f}" for j, v in enumerate(row["hidden_r2"]))
    (out_dir / f"{STEM}.md").write_text("\n".join([
        f"# Homing (Floreano & Mondada 1996): {row['generations']} generations of {row['pop_size']}, "
        f"{row['replications']} replications", "",
        f"Champion: the best of the final population over {row['selection_episodes']} lives; post-evaluated over "
        f"{row['post_episodes']} lives (life at most {row['n_steps']} loops, battery {row['battery_steps']}).", "",
        markdown_table(headers, body), "",
        f"Hidden units of replication {row['shown_replication']}'s champion, R^2 of the fit on battery, orientation "
        f"and distance to the light ({row['analysis_lives']} lives): {r2}; drawn: h{row['hidden_unit']}. "
        f"Distance travelled over the distance V commands, per replication: "
        f"{', '.join(f'{v:.2f}' for v in row['champion_displacement_ratio'])}.", ""]))  # fmt: skip


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _plot_curves(out_dir: Path, metrics: list[dict]) -> None:
    """Fitness and control loops per evaluation span over the generations: each replication's
    population mean (thin), their mean (bold), and the mean best of generation (dashed)."""
    plt = _pyplot()
    gens = per_replication(metrics, "generation")[0]
    for stem, mean_field, best_field, ylabel, title in (
            ("fitness", "fitness_mean", "fitness_best", "fitness Phi", "Fitness evolution"),
            ("loops", "mean/steps", "best/steps", "control loops per evaluation span",
             "Control loops per evaluation span")):  # fmt: skip
        fig, ax = plt.subplots(figsize=(5.8, 4.0), dpi=110)
        curves = per_replication(metrics, mean_field)
        for r, curve in enumerate(curves):
            label = "population mean, each replication" if r == 0 else None
            ax.plot(gens, curve, lw=0.6, alpha=0.5, color="C0", label=label)
        ax.plot(gens, curves.mean(0), lw=2.0, color="C0", label=f"population mean, mean of {len(curves)}")
        ax.plot(gens, per_replication(metrics, best_field).mean(0), lw=0.9, ls="--", color="C1",
                label=f"best of generation, mean of {len(curves)}")  # fmt: skip
        ax.set_xlabel("generation")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out_dir / f"{STEM}_{stem}.png")
        plt.close(fig)


def _life_span(life: dict) -> int:
    return int(life["alive"][:-1].sum())


def _plot_life(out_dir: Path, task: KheperaHoming, life: dict, row: dict) -> None:
    plt = _pyplot()
    t_end = _life_span(life)
    loops = np.arange(t_end)
    fig, axes = plt.subplots(3, 1, figsize=(6.4, 5.6), dpi=110, sharex=True)
    series = (("battery energy", life["battery"][1:t_end + 1]), ("left wheel activation", life["motors"][:t_end, 0]),
              ("right wheel activation", life["motors"][:t_end, 1]))  # fmt: skip
    nest = life["in_nest"][1:t_end + 1]
    for ax, (label, y) in zip(axes, series):
        ax.plot(loops, y, lw=1.0, color="black")
        ax.fill_between(loops, 0, 1, where=nest, color="C1", alpha=0.3, lw=0, step="mid")
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[1].axhline(0.5, color="grey", lw=0.5)
    axes[2].axhline(0.5, color="grey", lw=0.5)
    axes[-1].set_xlabel("control loop (shaded: on the nest)")
    axes[0].set_title(f"Replication {row['shown_replication']}'s champion, post-evaluation life {row['shown_life']}: "
                      f"{t_end} loops, {int(life['recharges'])} recharges, Phi {float(life['fitness']):.3f}",
                      fontsize=8)  # fmt: skip
    fig.tight_layout()
    fig.savefig(out_dir / f"{STEM}_life.png")
    plt.close(fig)


def _arena(ax, task: KheperaHoming) -> None:
    from matplotlib import patches

    w, h = task.arena_width, task.arena_height
    ax.add_patch(patches.Rectangle((-w / 2, -h / 2), w, h, fill=False, lw=1.5, ec="black"))
    cx, cy = task.nest_centre
    ax.add_patch(patches.Wedge((cx, cy), task.nest_radius, 180, 270, fc="0.25", alpha=0.35, lw=0))
    ax.plot([cx], [cy], marker="*", ms=12, color="gold", mec="black", zorder=5)
    ax.set_xlim(-w / 2 - 0.01, w / 2 + 0.01)
    ax.set_ylim(-h / 2 - 0.01, h / 2 + 0.01)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _plot_trajectory(out_dir: Path, task: KheperaHoming, life: dict, row: dict) -> None:
    from matplotlib import collections

    plt = _pyplot()
    t_end = _life_span(life)
    pos = life["position"][: t_end + 1]
    fig, ax = plt.subplots(figsize=(6.0, 5.4), dpi=110)
    _arena(ax, task)
    segments = np.stack([pos[:-1], pos[1:]], axis=1)
    lines = collections.LineCollection(segments, cmap="viridis", lw=1.4)
    lines.set_array(life["battery"][:t_end])
    lines.set_clim(0, 1)
    ax.add_collection(lines)
    fig.colorbar(lines, ax=ax, label="battery level", shrink=0.8)
    nest = life["in_nest"][: t_end + 1].astype(int)
    entries, exits = np.nonzero(np.diff(nest) == 1)[0] + 1, np.nonzero(np.diff(nest) == -1)[0] + 1
    ax.scatter(*pos[0], s=30, c="black", marker="o", label="start", zorder=4)
    ax.scatter(pos[entries, 0], pos[entries, 1], s=30, c="C3", marker="v", label="into the nest", zorder=4)
    ax.scatter(pos[exits, 0], pos[exits, 1], s=30, c="C0", marker="^", label="out of the nest", zorder=4)
    ax.scatter(*pos[-1], s=30, c="black", marker="x", label="end", zorder=4)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title(f"Trajectory ({t_end} loops; nest grey, light tower star)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out_dir / f"{STEM}_trajectory.png")
    plt.close(fig)


def _plot_neuron(out_dir: Path, task: KheperaHoming, lives: dict, analysis: dict) -> None:
    plt = _pyplot()
    a, unit = analysis["activation"], analysis["unit"]
    fig, axes = plt.subplots(2, 2, figsize=(8.4, 7.0), dpi=110)
    for ax, key, label in ((axes[0, 0], "battery", "battery level"),
                           (axes[0, 1], "orientation", "orientation to the light (rad, 0 = facing it)"),
                           (axes[1, 0], "distance", "distance to the light tower (m)")):  # fmt: skip
        ax.scatter(analysis[key], a, s=4, alpha=0.4, c=analysis["battery"], cmap="viridis", vmin=0, vmax=1, lw=0)
        ax.set_xlabel(label)
        ax.set_ylabel(f"activation of hidden unit h{unit}")
        ax.grid(alpha=0.3)
    ax = axes[1, 1]
    _arena(ax, task)
    sc = ax.scatter(analysis["position"][:, 0], analysis["position"][:, 1], c=a, s=6, cmap="magma", vmin=0, vmax=1,
                    lw=0)  # fmt: skip
    fig.colorbar(sc, ax=ax, label=f"h{unit}", shrink=0.8)
    ax.set_title("where it fires (all loops lived)", fontsize=8)
    r2 = analysis["r2"][unit]
    fig.suptitle(f"Hidden unit h{unit} over {len(lives['fitness'])} lives (colour in the scatters: battery); "
                 f"R^2 on battery, orientation, distance = {r2:.2f}", fontsize=9)  # fmt: skip
    fig.tight_layout()
    fig.savefig(out_dir / f"{STEM}_neuron.png")
    plt.close(fig)


STUDY = register_study(Study(
    name="homing",
    seed="000",
    title="Floreano & Mondada's homing: battery, charging nest, 102 parameters, 240 generations",
    paper="Swarm Intelligence lecture W6 (seed 000); Floreano & Mondada 1996",
    claims=CLAIMS,
    scenarios=(SCENARIO,),
    replications="quick 2, default 4, paper 10 (vmapped)",
    post_evaluation=f"each replication's champion (best of the final population over {SELECTION_EPISODES} lives) "
                    "over 100 fresh lives; the run loop's best-so-far beside it",
    outputs=(f"{STEM}.jsonl", f"{STEM}.md", f"{STEM}_fitness.png", f"{STEM}_loops.png", f"{STEM}_life.png",
             f"{STEM}_trajectory.png", f"{STEM}_neuron.png", "champions.npy"),
    profiles={
        "quick": Profile("2 generations of 8, lives of at most 30 loops (battery 10), 2 replications, 2 selection "
                         "and 2 post-evaluation lives", replications=2),
        "default": Profile("240 generations of 100, lives of at most 150 loops (battery 50), 4 replications, "
                           "100 post-evaluation lives", replications=4),
        "paper": Profile("as default with 10 replications", replications=10),
    },
    run=run,
    measure=measure,
))  # fmt: skip
