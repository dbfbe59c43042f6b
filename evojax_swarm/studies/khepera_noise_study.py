"""Pugh, Zhang & Martinoli's systematic noise study (seed 000, "A systematic study on obstacle
avoidance - 3 different scenarios"): GA, PSO, noise-resistant GA and noise-resistant PSO
learning Khepera obstacle avoidance with Floreano & Mondada's fitness, at the **same number
of candidate evaluations** (the noise-resistant variants at half the generations).

Modelled (:class:`~evojax_swarm.tasks.khepera.KheperaObstacleAvoidance`): Khepera-like
discs with 8 noisy IR sensors in an open square arena with a boundary; the recurrent
perceptron of Floreano & Mondada (22 weights); ``Phi = V (1 - sqrt(dv)) (1 - i)`` per
control step, averaged over the evaluation span. The three scenarios, "more robots more
noise (as perceived from an individual robot)":

1. one robot learning (``khepera_noise_scenario1``);
2. one robot learning beside one running a pre-evolved controller
   (``khepera_noise_scenario2``; the partner is this run's best scenario-1 controller by
   post-evaluation, written to ``khepera_pre_evolved.json``);
3. two robots co-learning, both candidates from one population (``khepera_noise_scenario3``:
   a heterogeneous team of two, individual fitness).

Conditions: a method is a scenario file (``khepera_noise_scenario1`` is the noise-resistant
PSO, ``khepera_noise_scenario1_{pso,ga,nrga}`` the others, each at 2,000 evaluations); a
scenario k > 1 is the method's file plus the task and ``[post]`` keys in which
``khepera_noise_scenario<k>`` differs from scenario 1, passed as overrides (so every method
meets the scenario exactly as its file defines it, and scenario 2's partner can be this
run's own).

Post-evaluation, as on the lecture's "Results" slides, over the scenario's ``[post]
episodes`` fresh episodes (100; the run loop's trials, ``key(seed + 1)``, for every genome):

- best controllers: each run's reported best, by the run loop's ``[post]`` in scenarios 1
  and 2; in scenario 3 by the study, with both robots running it (``post_cloned.jsonl``);
- average of the final population: every member (GA: the population, noise-resistant GA:
  its members, PSO: the personal bests) over the same episodes, averaged
  (``post_population.jsonl``).

Assumed (the lecture gives none of them): arena side 0.8 m, evaluation span 200 control
steps of 0.1 s, population 20, search box [-10, 10], the GA's 5 parents, uniform crossover
0.6, Gaussian mutation rate 0.15 with sigma 2, PSO's ring of one neighbour each side.

Writes ``khepera_noise_study.jsonl`` (one row per scenario and method, the row format of the
benchmark script this study replaces, plus the per-seed values), ``.md`` and ``.png``.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from evojax_swarm import experiment
from evojax_swarm.io.report import markdown_table
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, register_study
from evojax_swarm.studies.khepera_common import (
    best_genomes,
    final_population,
    final_state,
    keys_beyond,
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

STEM = "khepera_noise_study"
SCENARIOS = {1: "khepera_noise_scenario1", 2: "khepera_noise_scenario2", 3: "khepera_noise_scenario3"}
#: method -> its scenario-1 file (2,000 evaluations each)
METHODS = {
    "ga": "khepera_noise_scenario1_ga",
    "noise_resistant_ga": "khepera_noise_scenario1_nrga",
    "pso": "khepera_noise_scenario1_pso",
    "noise_resistant_pso": "khepera_noise_scenario1",
}
PAIRS = (("pso", "noise_resistant_pso"), ("ga", "noise_resistant_ga"))  # (standard, noise-resistant)
#: the (scenario, method) pairs each profile runs, scenario by scenario; "paper" runs the default's
CONDITIONS = {
    "quick": ((1, "pso"), (1, "noise_resistant_pso"), (3, "noise_resistant_pso")),
    "default": tuple((k, m) for k in SCENARIOS for m in METHODS),
}
COLORS = {"ga": "tab:blue", "noise_resistant_ga": "tab:cyan", "pso": "tab:red", "noise_resistant_pso": "tab:orange"}

_FAIR = "fair test: same number of evaluations of candidate solutions (n vs n/2 iterations)"
CLAIMS = (
    Claim(id="000.noise_best_pso",
          statement="Best controllers: noise-resistant PSO ahead of standard PSO in the three scenarios",
          source=f"W6 'Results - Best controllers' ({_FAIR}); take-home on noise-resistant algorithms",
          quantity="post-evaluated fitness Phi (100 fresh episodes) of the noise-resistant PSO's reported best "
                   "minus standard PSO's, seed i against seed i, every scenario (> 0: noise-resistant ahead)",
          test="greater", threshold=0.0),
    Claim(id="000.noise_best_ga",
          statement="Best controllers: noise-resistant GA ahead of the standard GA in the three scenarios",
          source=f"W6 'Results - Best controllers' ({_FAIR}); take-home on noise-resistant algorithms",
          quantity="post-evaluated fitness Phi (100 episodes) of the noise-resistant GA's reported best minus the "
                   "GA's, seed i against seed i, every scenario (> 0: noise-resistant ahead)",
          test="greater", threshold=0.0),
    Claim(id="000.noise_population_pso",
          statement="Average of the final population: noise-resistant PSO ahead of standard PSO",
          source="W6 'Results - Average of final population' (fair test: idem)",
          quantity="mean post-evaluated Phi (100 episodes each) of the final personal bests, noise-resistant PSO "
                   "minus standard PSO, seed i against seed i, every scenario (> 0: noise-resistant ahead)",
          test="greater", threshold=0.0),
    Claim(id="000.noise_population_ga",
          statement="Average of the final population: noise-resistant GA ahead of the standard GA",
          source="W6 'Results - Average of final population' (fair test: idem)",
          quantity="mean post-evaluated Phi (100 episodes each) of the final population (noise-resistant GA: its "
                   "members), noise-resistant minus standard, seed i against seed i, every scenario (> 0: ahead)",
          test="greater", threshold=0.0),
    Claim(id="000.noise_more_robots",
          statement="More robots, more noise (as perceived from an individual robot)",
          source="W6 'A systematic study on obstacle avoidance - 3 different scenarios'",
          quantity="std of the reported best's Phi over its post-evaluation episodes in scenario 2 or 3, over the "
                   "same method's and seed's in scenario 1 (pooled over methods, seeds, scenarios 2 and 3; > 1)",
          test="greater", threshold=1.0),
)  # fmt: skip


def _conditions(profile: str):
    return CONDITIONS.get(profile, CONDITIONS["default"])


def scenario_overrides(ctx: StudyContext, k: int) -> tuple[str, ...]:
    """The task and [post] keys in which scenario k differs from scenario 1 (under the profile)."""
    if k == 1:
        return ()
    return keys_beyond(load_study_scenario(ctx, SCENARIOS[k]), load_study_scenario(ctx, SCENARIOS[1]))


def _pre_evolved(ctx: StudyContext, rows: list[dict]) -> dict:
    """Scenario 2's partner: the best scenario-1 controller of this run by post-evaluation."""
    best = None
    for row in rows:
        if row["scenario"] != 1:
            continue
        i = int(np.argmax(row["best_post"]))
        if best is None or row["best_post"][i] > best["post_fitness"]:
            theta = best_genomes(ctx.out_dir / row["run_dir"])[i]
            best = {"weights": theta.tolist(), "post_fitness": row["best_post"][i],
                    "from": f"{row['run_dir']} replication {i}"}  # fmt: skip
    if best is None:
        raise ValueError("scenario 2 needs scenario 1 in the same run (its best controller is the partner)")
    (ctx.out_dir / "khepera_pre_evolved.json").write_text(json.dumps(best) + "\n")
    ctx.progress(f"scenario 2 partner: {best['from']}, post-evaluated {best['post_fitness']:.3f}")
    return best


def _post(ctx: StudyContext, run_dir: Path, method: str) -> tuple[list[dict], list[dict]]:
    """(best rows, population rows) of a run: the run loop's post.jsonl where it has one."""
    cloned, population = run_dir / "post_cloned.jsonl", run_dir / "post_population.jsonl"
    exp, state = final_state(run_dir)
    cfg = exp.config
    episodes = load_study_scenario(ctx, METHODS[method])["post"]["episodes"]  # scenario 1's protocol
    task = dataclasses.replace(exp.task, heterogeneous=False) if exp.task.heterogeneous else exp.task
    if cfg["post"]["episodes"] > 0:
        best = read_rows(run_dir / "post.jsonl")
    elif ctx.resume and cloned.is_file():
        best = read_rows(cloned)
    else:  # scenario 3: both robots run the pair's reported best
        best = post_rows(task, best_genomes(run_dir), post_key(cfg), episodes, genome="best", team="cloned")
        write_rows(cloned, best)
    if ctx.resume and population.is_file():
        members = read_rows(population)
    else:
        pop = final_population(exp.strategy, state.strategy_state)
        members = population_rows(task, pop.reshape((-1, *pop.shape[-2:])), post_key(cfg), episodes)
        write_rows(population, members)
    return best, members


def _table_row(ctx: StudyContext, run_dir: Path, k: int, method: str) -> dict:
    best, members = _post(ctx, run_dir, method)
    run = experiment.read_run(run_dir)
    cfg, summary = run["config"], run["summary"]
    best_post = [r["post_fitness_mean"] for r in best]
    population = [r["population_post_mean"] for r in members]
    reported = last_generation(run["metrics"], "best_so_far")
    b, p = spread(best_post), spread(population)
    return {"benchmark": STEM, "scenario": k, "method": method, "budget_evaluations": summary["evaluations"],
            "evaluations": summary["evaluations"], "generations": summary["generations"],
            "seeds": summary["replications"], "n_steps": cfg["task"]["n_steps"], "arena": cfg["task"]["arena"],
            "post_trials": best[0]["episodes"], "best_post_mean": b["mean"], "best_post_std": b["std"],
            "best_post_median": b["median"], "best_reported_mean": float(np.mean(reported)),
            "population_post_mean": p["mean"], "population_post_std": p["std"],
            "best_post": best_post, "best_post_episode_std": [r["post_fitness_std"] for r in best],
            "best_reported": reported.tolist(), "population_post": population, "run_dir": run_dir.name}  # fmt: skip


def run(ctx: StudyContext) -> None:
    rows: list[dict] = []
    extra: dict[int, tuple[str, ...]] = {}
    for k, method in _conditions(ctx.profile):
        if k not in extra:
            extra[k] = scenario_overrides(ctx, k)
            if k == 2:
                extra[k] += (override("task.fixed_controller", _pre_evolved(ctx, rows)["weights"]),)
        run_dir = run_scenario(ctx, METHODS[method], sub=f"scenario{k}_{method}", extra=extra[k])
        rows.append(_table_row(ctx, run_dir, k, method))
        write_rows(ctx.out_dir / f"{STEM}.jsonl", rows)
    _write_markdown(ctx.out_dir / f"{STEM}.md", rows)
    _plot(ctx.out_dir, rows)


# -- measuring ---------------------------------------------------------------------------
def _difference(rows: list[dict], field: str, pair: tuple[str, str]) -> Sample | None:
    """noise-resistant minus standard, per scenario: seed by seed where the rows keep seeds."""
    by = {(r["scenario"], r["method"]): r for r in rows}
    standard, resistant = pair
    values, seeded = [], True
    for k in sorted({r["scenario"] for r in rows}):
        a, b = by.get((k, resistant)), by.get((k, standard))
        if a is None or b is None:
            continue
        if field in a and field in b and len(a[field]) == len(b[field]):
            values += list(np.asarray(a[field]) - np.asarray(b[field]))
        else:
            seeded = False
            values.append(a[f"{field}_mean"] - b[f"{field}_mean"])
    if not values:
        return None
    if seeded:
        return Sample(values, unit_of_n="seeds x scenarios")
    seeds = sorted({r["seeds"] for r in rows})
    return Sample(values, unit_of_n="scenarios",
                  note=f"from the table's means over {seeds} seeds (per-seed values not kept)")


def _noise_ratio(rows: list[dict]) -> Sample | None:
    by = {(r["scenario"], r["method"]): r for r in rows}
    values = []
    for (k, method), row in by.items():
        first = by.get((1, method))
        if k == 1 or first is None or "best_post_episode_std" not in row or "best_post_episode_std" not in first:
            continue
        values += list(np.asarray(row["best_post_episode_std"]) / np.asarray(first["best_post_episode_std"]))
    return Sample(values, unit_of_n="seeds x methods x scenarios 2-3") if values else None


def measure(out_dir: Path) -> dict[str, Sample]:
    rows = read_rows(Path(out_dir) / f"{STEM}.jsonl")
    found = {
        "000.noise_best_pso": _difference(rows, "best_post", PAIRS[0]),
        "000.noise_best_ga": _difference(rows, "best_post", PAIRS[1]),
        "000.noise_population_pso": _difference(rows, "population_post", PAIRS[0]),
        "000.noise_population_ga": _difference(rows, "population_post", PAIRS[1]),
        "000.noise_more_robots": _noise_ratio(rows),
    }
    return {k: v for k, v in found.items() if v is not None}


# -- tables and figures ------------------------------------------------------------------
def _write_markdown(path: Path, rows: list[dict]) -> None:
    scenarios = sorted({r["scenario"] for r in rows})
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    by = {(r["scenario"], r["method"]): r for r in rows}
    head = rows[0]

    def table(cell):
        return markdown_table(["method", *[f"scenario {k}" for k in scenarios]],
                              [[m, *[cell(by[k, m]) if (k, m) in by else "–" for k in scenarios]] for m in methods])

    text = [f"# Pugh et al.'s noise study: {head['evaluations']} candidate evaluations per run, "
            f"{head['seeds']} seeds", "",
            f"Best controllers: post-evaluated Phi over {head['post_trials']} episodes, mean (std) over seeds; "
            "[reported by the optimizer].", "",
            table(lambda r: f"{r['best_post_mean']:.3f} ({r['best_post_std']:.3f}) [{r['best_reported_mean']:.3f}]"),
            "", f"Average of the final population: every member over {head['post_trials']} episodes, mean (std) over "
            "seeds.", "",
            table(lambda r: f"{r['population_post_mean']:.3f} ({r['population_post_std']:.3f})"), ""]  # fmt: skip
    path.write_text("\n".join(text))


def _plot(out_dir: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = sorted({r["scenario"] for r in rows})
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    by = {(r["scenario"], r["method"]): r for r in rows}
    cols = max(len(scenarios), 2)
    fig, axes = plt.subplots(2, cols, figsize=(4.6 * cols, 7.2), dpi=110, squeeze=False)
    width = 0.8 / len(methods)
    for ax, what, title in ((axes[0][0], "best_post", "best controllers"),
                            (axes[0][1], "population_post", "average of the final population")):
        for j, m in enumerate(methods):
            xs = np.arange(len(scenarios)) + (j - (len(methods) - 1) / 2) * width
            sub = [by.get((k, m)) for k in scenarios]
            ax.bar(xs, [r[f"{what}_mean"] if r else np.nan for r in sub], width,
                   yerr=[r[f"{what}_std"] if r else 0 for r in sub], color=COLORS[m], label=m, capsize=2)
        ax.set_xticks(np.arange(len(scenarios)), [f"scenario {k}" for k in scenarios])
        ax.set_ylabel("post-evaluated fitness")
        ax.set_title(title)
    axes[0][0].legend(fontsize=7)
    for extra in axes[0][2:]:
        extra.axis("off")
    for ax, k in zip(axes[1], scenarios):
        for m in methods:
            if (k, m) not in by:
                continue
            metrics = experiment.read_run(out_dir / by[k, m]["run_dir"])["metrics"]
            curve = per_replication(metrics, "fitness_mean")  # this generation's mean noisy fitness
            evals = per_replication(metrics, "evaluations")[0]
            ax.plot(evals, curve.mean(0), color=COLORS[m], label=m)
            ax.fill_between(evals, *np.percentile(curve, [25, 75], axis=0), color=COLORS[m], alpha=0.15, lw=0)
        ax.set_title(f"scenario {k}: population fitness during evolution")
        ax.set_xlabel("candidate evaluations")
        ax.grid(alpha=0.3)
    for extra in axes[1][len(scenarios):]:
        extra.axis("off")
    axes[1][0].set_ylabel("mean fitness of the evaluated rows")
    fig.tight_layout()
    fig.savefig(out_dir / f"{STEM}.png")
    plt.close(fig)


STUDY = register_study(Study(
    name="khepera_noise_study",
    seed="000",
    title="Pugh et al.'s noise study: GA, PSO and their noise-resistant variants learning obstacle avoidance "
          "in 3 scenarios of rising noise, at equal evaluations",
    paper="Swarm Intelligence lecture W6 (seed 000); Pugh, Zhang & Martinoli 2005",
    claims=CLAIMS,
    scenarios=(*SCENARIOS.values(), *(s for s in METHODS.values() if s not in SCENARIOS.values())),
    replications="quick 2, default 8 seeds per scenario and method (vmapped)",
    post_evaluation="each run's reported best and every member of its final population over 100 fresh episodes "
                    "(scenario 3: both robots running it)",
    outputs=(f"{STEM}.jsonl", f"{STEM}.md", f"{STEM}.png", "khepera_pre_evolved.json"),
    profiles={
        "quick": Profile("scenario 1 with PSO and noise-resistant PSO, scenario 3 with noise-resistant PSO; 120 "
                         "evaluations of 40 steps, 2 seeds, 5 post-evaluation episodes"),
        "default": Profile("3 scenarios x 4 methods, 2,000 evaluations of 200 steps, 8 seeds, 100 post-evaluation "
                           "episodes (the committed CPU run)"),
    },
    run=run,
    measure=measure,
))  # fmt: skip
