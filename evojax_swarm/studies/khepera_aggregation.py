"""Aggregation co-learning (seed 000, "Co-learning Aggregation", "MA algorithms for MR
systems", "Sample results - strategy comparison"; Pugh & Martinoli): the effect of the
multi-agent / multi-robot mapping policy.

Modelled (:class:`~evojax_swarm.tasks.khepera_aggregation.KheperaAggregation`): 10
Kheperas with the obstacle-avoidance network plus two inputs, the centre of mass of the
robots within 40 cm; individual fitness (robots in range and closeness to their centre of
mass) or group fitness (its average over the robot and those in its range). One public
population of 20, GA or PSO, mapped onto the robots in two ways:

- homogeneous: one candidate cloned on all 10 robots, one episode per candidate
  (``khepera_aggregation``, ``khepera_aggregation_ga``);
- heterogeneous: each robot carries a different member, one episode evaluates 10
  candidates (``khepera_aggregation_heterogeneous``, ``..._heterogeneous_ga``);

each trained on the individual and on the group fitness (``task.fitness``: one key, an
override). Fair test, the lecture's: the same total evaluation time on the multi-robot
platform, i.e. the same number of episodes (600) for every method, so the heterogeneous
mapping runs 10 times the generations (the lecture's example at 20 robots, 100 against 5
generations, is the ``paper`` profile).

Reading of the lecture's names: "100 generation GA vs. 5 generations HGA with population
size 20" at equal platform time makes HGA / HPSO the homogeneous variants (a homogeneous
generation of 20 candidates takes 20 episodes); the benchmark script this study replaces
called the heterogeneous ones HGA / HPSO. Rows here name the mapping in words.

Post-evaluation (``key(seed + 1)``, the run loop's trials, for every genome), each genome
cloned on all robots (a homogeneous swarm), individual and group fitness reported:

- best controllers: each run's reported best over 50 episodes (the run loop's ``[post]``
  for the homogeneous runs, the study's ``post_cloned.jsonl`` for the heterogeneous ones);
- average of the final population: every member (GA: the population, PSO: the personal
  bests) over 5 episodes (``post_population.jsonl``).

Assumed (the lecture gives neither): a 1.2 m open arena, 200 control steps of 0.1 s, the GA's
5 parents, uniform crossover 0.6, Gaussian mutation rate 0.15 with sigma 2, PSO's ring.

Writes ``khepera_aggregation.jsonl`` (one row per method and fitness, the row format of the
benchmark script this study replaces, plus the per-seed values), ``.md``, ``.png`` and
``khepera_aggregation_best.json`` (the best controller by post-evaluated group fitness).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax
import numpy as np

from evojax_swarm import experiment
from evojax_swarm.io.report import markdown_table
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, register_study
from evojax_swarm.studies.khepera_common import (
    best_genomes,
    final_population,
    final_state,
    last_generation,
    override,
    per_replication,
    population_rows,
    post_key,
    post_rows,
    read_rows,
    spread,
    write_rows,
)
from evojax_swarm.studies.runner import load_study_scenario, run_scenario

STEM = "khepera_aggregation"
#: (algorithm, heterogeneous) -> scenario
SCENARIOS = {
    ("GA", False): "khepera_aggregation_ga",
    ("PSO", False): "khepera_aggregation",
    ("GA", True): "khepera_aggregation_heterogeneous_ga",
    ("PSO", True): "khepera_aggregation_heterogeneous",
}
FITNESSES = ("individual", "group")
#: per profile: (algorithms, fitnesses) run; "paper" runs the default's
CONDITIONS = {"quick": (("PSO",), ("individual",)), "default": (("GA", "PSO"), FITNESSES)}
POPULATION_EPISODES = {"quick": 2, "default": 5}  # every member of the final population (the committed run: 5)
COLORS = {("GA", False): "tab:blue", ("PSO", False): "tab:red", ("GA", True): "tab:cyan", ("PSO", True): "tab:orange"}

_FAIR = ("fair test: same number of different candidate solutions evaluated on the multi-robot platform, i.e. the "
         "same total evaluation time")  # fmt: skip
CLAIMS = (
    Claim(id="000.aggregation_best_parallel",
          statement="At equal platform time, the heterogeneous mapping (each robot a different candidate) learns "
                    "better aggregation controllers than the homogeneous one (one candidate cloned on all)",
          source=f"W6 'Sample results - strategy comparison on best controllers' ({_FAIR}) and take-home 'the "
                 "multi-robot platform can be exploited for testing in parallel multiple candidate solutions'",
          quantity="post-evaluated group fitness (the best cloned on all 10 robots, 50 episodes), heterogeneous "
                   "minus homogeneous mapping, seed i against seed i, every algorithm and training fitness (> 0)",
          test="greater", threshold=0.0),
    Claim(id="000.aggregation_population_homogeneous_lags",
          statement="Population average at equal platform time: the homogeneous mapping, with 1/N of the "
                    "generations, lags ('Open question: enough steps for HPSO/HGA?')",
          source="W6 'Sample results - strategy comparison on population average'",
          quantity="mean post-evaluated group fitness of the final population (each member cloned on all robots, 5 "
                   "episodes), heterogeneous minus homogeneous mapping, seed i against seed i, every algorithm and "
                   "training fitness (> 0)",
          test="greater", threshold=0.0),
    Claim(id="000.aggregation_fitness_aligned",
          statement="Group fitness quite aligned with individual one",
          source="W6 'Fitness functions' (note)",
          quantity="Pearson correlation of the post-evaluated individual and group fitness over the members of a "
                   "final population, every condition and seed (> 0.8: strongly aligned)",
          test="greater", threshold=0.8),
)  # fmt: skip


def _conditions(profile: str):
    return CONDITIONS.get(profile, CONDITIONS["default"])


def _sub(algorithm: str, heterogeneous: bool, fitness: str) -> str:
    return f"{algorithm.lower()}_{'heterogeneous' if heterogeneous else 'homogeneous'}_{fitness}"


def _evaluate(ctx: StudyContext, run_dir: Path, algorithm: str) -> tuple[list[dict], list[dict]]:
    """(best rows, population rows), every genome cloned on all robots."""
    exp, state = final_state(run_dir)
    cfg = exp.config
    task = dataclasses.replace(exp.task, heterogeneous=False)
    cloned, population = run_dir / "post_cloned.jsonl", run_dir / "post_population.jsonl"
    if cfg["post"]["episodes"] > 0:
        best = read_rows(run_dir / "post.jsonl")
    elif ctx.resume and cloned.is_file():
        best = read_rows(cloned)
    else:  # the homogeneous scenario's protocol, on the heterogeneous run's best
        episodes = load_study_scenario(ctx, SCENARIOS[algorithm, False])["post"]["episodes"]
        best = post_rows(task, best_genomes(run_dir), post_key(cfg), episodes, genome="best", team="cloned")
        write_rows(cloned, best)
    if ctx.resume and population.is_file():
        members = read_rows(population)
    else:
        pop = final_population(exp.strategy, state.strategy_state)
        episodes = POPULATION_EPISODES.get(ctx.profile, POPULATION_EPISODES["default"])
        members = population_rows(task, pop.reshape((-1, *pop.shape[-2:])), post_key(cfg), episodes)
        write_rows(population, members)
    return best, members


def _alignment(row: dict) -> float:
    a, b = np.asarray(row["members_individual"]), np.asarray(row["members_group"])
    if a.std() == 0 or b.std() == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def _table_row(ctx: StudyContext, run_dir: Path, algorithm: str, heterogeneous: bool, fitness: str) -> dict:
    best, members = _evaluate(ctx, run_dir, algorithm)
    run = experiment.read_run(run_dir)
    cfg, summary = run["config"], run["summary"]
    values = {"best_individual": [r["post_individual"] for r in best], "best_group": [r["post_group"] for r in best],
              "population_individual": [r["population_individual"] for r in members],
              "population_group": [r["population_group"] for r in members]}  # fmt: skip
    stats = {}
    for name, v in values.items():
        s = spread(v)
        stats[f"{name}_mean"], stats[f"{name}_std"] = s["mean"], s["std"]
    mapping = "heterogeneous" if heterogeneous else "homogeneous"
    return {"benchmark": STEM, "method": f"{algorithm} {mapping}", "algorithm": algorithm, "mapping": mapping,
            "heterogeneous": heterogeneous, "fitness": fitness, "fair": "episodes",
            "n_agents": cfg["task"]["n_agents"], "sense_range": cfg["task"]["sense_range"],
            "generations": summary["generations"], "episodes": summary["episodes"],
            "candidate_evaluations": summary["evaluations"], "seeds": summary["replications"],
            "n_steps": cfg["task"]["n_steps"], "arena_size": cfg["task"]["arena_size"],
            "post_trials": best[0]["episodes"], "pop_trials": members[0]["episodes"], **stats,
            "best_reported_mean": float(np.mean(last_generation(run["metrics"], "best_so_far"))),
            **values, "population_alignment": [_alignment(r) for r in members], "run_dir": run_dir.name}  # fmt: skip


def run(ctx: StudyContext) -> None:
    algorithms, fitnesses = _conditions(ctx.profile)
    rows = []
    for fitness in fitnesses:
        for algorithm in algorithms:
            for heterogeneous in (False, True):
                run_dir = run_scenario(ctx, SCENARIOS[algorithm, heterogeneous],
                                       sub=_sub(algorithm, heterogeneous, fitness),
                                       extra=(override("task.fitness", fitness),))  # fmt: skip
                rows.append(_table_row(ctx, run_dir, algorithm, heterogeneous, fitness))
                write_rows(ctx.out_dir / f"{STEM}.jsonl", rows)
    _write_best(ctx, rows)
    _write_markdown(ctx.out_dir / f"{STEM}.md", rows)
    _plot(ctx.out_dir, rows)


def _write_best(ctx: StudyContext, rows: list[dict]) -> None:
    """The best controller of the study by post-evaluated group fitness (and its picture)."""
    score, row = max(((g, r) for r in rows for g in r["best_group"]), key=lambda x: x[0])
    i = row["best_group"].index(score)
    theta = best_genomes(ctx.out_dir / row["run_dir"])[i]
    (ctx.out_dir / f"{STEM}_best.json").write_text(json.dumps(
        {"from": f"{row['method']}/{row['fitness']} replication {i}", "post_group": score,
         "weights": theta.tolist()}) + "\n")  # fmt: skip
    if ctx.draw and ctx.profile != "quick":
        from evojax_swarm.io.pictures import draw_best

        exp = experiment.build(load_study_scenario(ctx, SCENARIOS["PSO", False]))
        draw_best(exp.task, ctx.out_dir, theta, jax.random.key(exp.seed))


# -- measuring ---------------------------------------------------------------------------
def _algorithm(row: dict) -> str:
    """"GA" / "PSO"; the old table named the heterogeneous ones "HGA" / "HPSO"."""
    return row.get("algorithm") or row["method"].removeprefix("H")


def _mapping_difference(rows: list[dict], field: str) -> Sample | None:
    """heterogeneous minus homogeneous, per algorithm and training fitness."""
    by = {(_algorithm(r), r["heterogeneous"], r["fitness"]): r for r in rows}
    values, seeded = [], True
    for (algorithm, heterogeneous, fitness), het in sorted(by.items()):
        hom = by.get((algorithm, False, fitness))
        if not heterogeneous or hom is None:
            continue
        if field in het and field in hom and len(het[field]) == len(hom[field]):
            values += list(np.asarray(het[field]) - np.asarray(hom[field]))
        else:
            seeded = False
            values.append(het[f"{field}_mean"] - hom[f"{field}_mean"])
    if not values:
        return None
    episodes = sorted({r["episodes"] for r in rows})
    fair = f"{episodes[0]} episodes each" if len(episodes) == 1 else f"UNEQUAL episodes {episodes}"
    if seeded:
        return Sample(values, unit_of_n="seeds x conditions", note=fair)
    seeds = sorted({r["seeds"] for r in rows})
    return Sample(values, unit_of_n="conditions",
                  note=f"from the table's means over {seeds} seeds (per-seed values not kept); {fair}")


def _aligned(rows: list[dict]) -> Sample | None:
    if rows and all("population_alignment" in r for r in rows):
        values = [v for r in rows for v in r["population_alignment"] if v == v]
        return Sample(values, unit_of_n="seeds x conditions") if values else None
    if len(rows) < 2:
        return None
    # the old table: the correlation over its conditions' means (best and population)
    ind = [r[f"{w}_individual_mean"] for r in rows for w in ("best", "population")]
    grp = [r[f"{w}_group_mean"] for r in rows for w in ("best", "population")]
    return Sample([float(np.corrcoef(ind, grp)[0, 1])], unit_of_n="correlation over conditions' means",
                  note=f"over the {len(rows)} conditions' best and population means (members not kept)")


def measure(out_dir: Path) -> dict[str, Sample]:
    rows = read_rows(Path(out_dir) / f"{STEM}.jsonl")
    found = {
        "000.aggregation_best_parallel": _mapping_difference(rows, "best_group"),
        "000.aggregation_population_homogeneous_lags": _mapping_difference(rows, "population_group"),
        "000.aggregation_fitness_aligned": _aligned(rows),
    }
    return {k: v for k, v in found.items() if v is not None}


# -- tables and figures ------------------------------------------------------------------
def _write_markdown(path: Path, rows: list[dict]) -> None:
    head = rows[0]
    cells = [[r["method"], r["fitness"], r["generations"], r["episodes"], r["candidate_evaluations"],
              f"{r['best_individual_mean']:.3f} ({r['best_individual_std']:.3f})",
              f"{r['best_group_mean']:.3f} ({r['best_group_std']:.3f})",
              f"{r['population_individual_mean']:.3f} ({r['population_individual_std']:.3f})",
              f"{r['population_group_mean']:.3f} ({r['population_group_std']:.3f})"] for r in rows]  # fmt: skip
    text = [f"# Aggregation co-learning, N = {head['n_agents']} robots, range {head['sense_range']} m", "",
            f"Fair test: the same number of episodes ({head['episodes']}). Best controllers cloned on all robots, "
            f"post-evaluated over {head['post_trials']} episodes; population: every member over {head['pop_trials']} "
            f"episodes; mean (std) over {head['seeds']} seeds.", "",
            markdown_table(["method", "trained on", "generations", "episodes", "candidates", "best: individual",
                            "best: group", "population: individual", "population: group"], cells), ""]  # fmt: skip
    path.write_text("\n".join(text))


def _plot(out_dir: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fits = [f for f in FITNESSES if any(r["fitness"] == f for r in rows)]
    methods = list(dict.fromkeys((_algorithm(r), r["heterogeneous"]) for r in rows))
    by = {(_algorithm(r), r["heterogeneous"], r["fitness"]): r for r in rows}
    fig, axes = plt.subplots(1, 2 + len(fits), figsize=(4.8 * (2 + len(fits)), 4), dpi=110)
    width = 0.8 / len(methods)
    for ax, what, title in ((axes[0], "best", "best controllers (post-evaluated)"),
                            (axes[1], "population", "average of the final population")):
        for j, m in enumerate(methods):
            xs = np.arange(len(fits)) + (j - (len(methods) - 1) / 2) * width
            sub = [by.get((*m, f)) for f in fits]
            ax.bar(xs, [r[f"{what}_group_mean"] if r else np.nan for r in sub], width,
                   yerr=[r[f"{what}_group_std"] if r else 0 for r in sub], color=COLORS[m],
                   label=f"{m[0]} {'heterogeneous' if m[1] else 'homogeneous'}", capsize=2)  # fmt: skip
        ax.set_xticks(np.arange(len(fits)), [f"trained on {f} fitness" for f in fits])
        ax.set_ylabel("group fitness, all robots running it")
        ax.set_title(title)
    axes[0].legend(fontsize=7)
    for ax, f in zip(axes[2:], fits):
        for m in methods:
            r = by.get((*m, f))
            if r is None:
                continue
            metrics = experiment.read_run(out_dir / r["run_dir"])["metrics"]
            curve = per_replication(metrics, "fitness_mean")
            episodes = per_replication(metrics, "episodes")[0]
            ax.plot(episodes, curve.mean(0), color=COLORS[m], label=r["method"])
            ax.fill_between(episodes, *np.percentile(curve, [25, 75], axis=0), color=COLORS[m], alpha=0.15, lw=0)
        ax.set_title(f"{f} fitness of the evaluated candidates")
        ax.set_xlabel("episodes on the platform (evaluation time)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / f"{STEM}.png")
    plt.close(fig)


STUDY = register_study(Study(
    name="khepera_aggregation",
    seed="000",
    title="Aggregation co-learning: homogeneous vs heterogeneous mapping x individual vs group fitness, GA and PSO, "
          "at equal platform time",
    paper="Swarm Intelligence lecture W6 (seed 000); Pugh & Martinoli",
    claims=CLAIMS,
    scenarios=tuple(SCENARIOS.values()),
    replications="quick 2, default and paper 4 seeds per condition (vmapped)",
    post_evaluation="each run's reported best over 50 fresh episodes and every member of its final population over "
                    "5, cloned on all robots",
    outputs=(f"{STEM}.jsonl", f"{STEM}.md", f"{STEM}.png", f"{STEM}_best.json", f"{STEM}_best.png"),
    profiles={
        "quick": Profile("PSO, both mappings, individual fitness; 40 episodes of 40 steps, 2 seeds"),
        "default": Profile("GA and PSO x both mappings x both fitnesses, 10 robots, 600 episodes of 200 steps, 4 "
                           "seeds (the committed CPU run)"),
        "paper": Profile("the lecture's example: 20 robots, 5 homogeneous against 100 heterogeneous generations "
                         "(100 episodes), otherwise as default"),
    },
    run=run,
    measure=measure,
))  # fmt: skip
