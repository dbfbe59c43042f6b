"""Co-learning obstacle avoidance on a multi-robot platform (seed 000, "Co-learning obstacle
avoidance": "Varying the robotic group size", "Communication-based neighborhoods",
"Varying communication range"; Pugh & Martinoli).

Modelled: distributed PSO (20 particles, Pugh et al.'s coefficients) tuning Floreano &
Mondada's 22-weight controller with their fitness
(:class:`~evojax_swarm.tasks.khepera.KheperaObstacleAvoidance`). "Constant number of
candidate solutions; equi-distribution on the robotic platform": every run evaluates 2,000
candidates (100 iterations of 20), and the 20 candidates of an iteration are spread evenly
over N robots in one arena that evaluate different candidates at once (a heterogeneous
team of N: N = 1 evaluates them one after another, N = 20 in one episode). Three parts:

- group size N in (1, 2, 5, 10, 20) with the standard ring neighbourhood by particle index
  (``khepera_group_size``, ``task.n_agents`` swept: one key, an override);
- at N = 20, neighbourhoods from the robots' positions at the end of each evaluation: ring
  (standard), 2-closest (model 1, ``khepera_group_size_closest``), every robot within 40 cm
  (model 2, ``khepera_group_size_radius``);
- model 2's communication range r swept (``task.comm_radius``, an override).

Performance of the best controllers after evolution: each run's reported best,
post-evaluated on one robot alone in the same arena (so that controllers from different
group sizes compare on equal terms) over fresh episodes (the run loop's trials,
``key(seed + 1)``; ``post_alone.jsonl``). The number of neighbours each robot had at the
last iteration is read from the run's last checkpoint (the PSO's neighbourhood matrix).

Assumed (the lecture gives only "same world as Pugh et al. 2005"): an open square arena of
1.2 m with a boundary for up to 20 robots, evaluation span 200 control steps of 0.1 s,
search box [-10, 10], 4 seeds (the committed CPU run).

Writes ``khepera_group_size.jsonl`` (one row per part and condition, the row format of the
benchmark script this study replaces, plus the per-seed values), ``.md`` and ``.png``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from evojax_swarm import experiment
from evojax_swarm.io.report import markdown_table
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, register_study
from evojax_swarm.studies.khepera_common import (
    best_genomes,
    final_state,
    last_generation,
    override,
    per_replication,
    post_key,
    post_rows,
    read_rows,
    spread,
    write_rows,
)
from evojax_swarm.studies.runner import run_scenario

STEM = "khepera_group_size"
RING, CLOSEST, RADIUS = "khepera_group_size", "khepera_group_size_closest", "khepera_group_size_radius"
#: per profile: group sizes, neighbourhood models at N = 20, radii of model 2 (m); "paper" runs the default's
SIZES = {
    "quick": dict(group_sizes=(1, 20), neighbourhoods=("ring", "radius"), radii=()),
    "default": dict(group_sizes=(1, 2, 5, 10, 20), neighbourhoods=("ring", "closest", "radius"), radii=(0.2, 0.4, 0.8)),
}
ALONE_EPISODES = {"quick": 5, "default": 50}  # post-evaluation alone (the committed run: 50)
_MODEL = {"ring": (RING, "ring"), "closest": (CLOSEST, "2-closest"), "radius": (RADIUS, "radius 0.4 m")}

CLAIMS = (
    Claim(id="000.group_size_parallel",
          statement="The multi-robot platform can test candidate solutions in parallel: spreading a constant "
                    "number of candidates over N robots keeps the performance of the best controllers",
          source="W6 'Varying the robotic group size - results' (performance of best controllers after evolution, "
                 "N = 1, 2, 5, 10, 20) and take-home 'the multi-robot platform can be exploited for testing in "
                 "parallel multiple candidate solutions'",
          quantity="post-evaluated Phi (alone, 50 episodes) of each run's best at N = 2 ... 20 over the mean at "
                   "N = 1, every seed and N (> 0.9: within 10 % of one robot's at 1/N of the platform time)",
          test="greater", threshold=0.9),
    Claim(id="000.neighbourhood_realistic",
          statement="Communication-based neighbourhoods (2-closest: model 1; radius 40 cm: model 2) keep the "
                    "performance of the standard ring at N = 20",
          source="W6 'Communication-based neighborhoods - results' (performance of best controllers after "
                 "evolution)",
          quantity="post-evaluated Phi (alone, 50 episodes) of each run's best with model 1 or 2 over the mean "
                   "with the ring, every seed (> 0.9: within 10 %)",
          test="greater", threshold=0.9),
    Claim(id="000.range_neighbours",
          statement="The communication range in model 2 determines the expected number of neighbours at each "
                    "iteration",
          source="W6 'Varying communication range'",
          quantity="neighbourhood size (self included, mean over robots) at the last iteration, largest r run over "
                   "smallest r, seed i against seed i (> 1)",
          test="greater", threshold=1.0),
)  # fmt: skip


def _jobs(profile: str) -> list[tuple[str, str, str, tuple[str, ...], dict]]:
    """(part, label, scenario, overrides, row fields) for every row of the table."""
    sizes = SIZES.get(profile, SIZES["default"])
    jobs = []
    for n in sizes["group_sizes"]:
        jobs.append(("group_size", f"N={n}", RING, (override("task.n_agents", n),),
                     dict(n_agents=n, neighbourhood="ring", comm_radius=None)))
    for model in sizes["neighbourhoods"]:
        scenario, label = _MODEL[model]
        extra = (override("task.n_agents", 20),) if model == "ring" else ()
        jobs.append(("neighbourhood", label, scenario, extra,
                     dict(n_agents=20, neighbourhood=model, comm_radius=0.4 if model == "radius" else None)))
    for r in sizes["radii"]:
        extra = () if r == 0.4 else (override("task.comm_radius", r),)
        jobs.append(("radius", f"r={r:g} m", RADIUS, extra, dict(n_agents=20, neighbourhood="radius", comm_radius=r)))
    return jobs


def _sub(scenario: str, extra: tuple[str, ...]) -> str:
    """One run directory per distinct run (the ring at N = 20 and r = 0.4 m serve two parts)."""
    n = {"khepera_group_size": "ring", CLOSEST: "closest", RADIUS: "radius"}[scenario]
    for item in extra:
        key, value = item.split("=", 1)
        if key == "task.n_agents" and value != "20":
            return f"{n}_n{value}"
        if key == "task.comm_radius":
            return f"{n}_r{value}"
    return f"{n}_n20" if scenario == RING else f"{n}_r0.4" if scenario == RADIUS else n


def _evaluate(ctx: StudyContext, run_dir: Path) -> tuple[list[dict], np.ndarray]:
    """Each replication's best alone on one robot (post_alone.jsonl) and its neighbourhood size."""
    exp, state = final_state(run_dir)
    alone = run_dir / "post_alone.jsonl"
    if ctx.resume and alone.is_file():
        rows = read_rows(alone)
    else:
        task = dataclasses.replace(exp.task, n_agents=1, heterogeneous=False, neighbourhood="none")
        episodes = ALONE_EPISODES.get(ctx.profile, ALONE_EPISODES["default"])
        rows = post_rows(task, best_genomes(run_dir), post_key(exp.config), episodes, genome="best", team="alone")
        write_rows(alone, rows)
    neighbours = np.asarray(state.strategy_state.neighbours).reshape(-1, exp.strategy.pop_size, exp.strategy.pop_size)
    return rows, neighbours.sum(axis=-1).mean(axis=-1)


def run(ctx: StudyContext) -> None:
    rows, done = [], {}
    for part, label, scenario, extra, fields in _jobs(ctx.profile):
        sub = _sub(scenario, extra)
        if sub not in done:
            run_dir = run_scenario(ctx, scenario, sub=sub, extra=extra)
            done[sub] = (run_dir, *_evaluate(ctx, run_dir))
        run_dir, alone, neighbours = done[sub]
        run = experiment.read_run(run_dir)
        best_post = [r["post_fitness_mean"] for r in alone]
        reported = last_generation(run["metrics"], "best_so_far")
        s = spread(best_post)
        rows.append({"benchmark": STEM, "study": part, "label": f"{part}:{label}", **fields,
                     "budget_evaluations": run["summary"]["evaluations"], "generations": run["summary"]["generations"],
                     "seeds": run["summary"]["replications"], "post_trials": alone[0]["episodes"],
                     "best_post_mean": s["mean"], "best_post_std": s["std"],
                     "best_reported_mean": float(np.mean(reported)), "best_post": best_post,
                     "best_reported": reported.tolist(), "neighbourhood_size": neighbours.tolist(),
                     "run_dir": run_dir.name})  # fmt: skip
        write_rows(ctx.out_dir / f"{STEM}.jsonl", rows)
    _write_markdown(ctx.out_dir / f"{STEM}.md", rows)
    _plot(ctx.out_dir, rows)


# -- measuring ---------------------------------------------------------------------------
def _ratio_to(rows: list[dict], part: str, reference: str) -> Sample | None:
    """Every other condition of ``part`` over its reference's mean, seed by seed where kept."""
    mine = [r for r in rows if r["study"] == part]
    ref = next((r for r in mine if r["label"] == f"{part}:{reference}"), None)
    others = [r for r in mine if r is not ref]
    if ref is None or not others:
        return None
    base = ref["best_post_mean"]
    if all("best_post" in r for r in others):
        values = [v / base for r in others for v in r["best_post"]]
        return Sample(values, unit_of_n=f"seeds x {len(others)} conditions", note=f"against {reference}")
    values = [r["best_post_mean"] / base for r in others]
    seeds = sorted({r["seeds"] for r in mine})
    return Sample(values, unit_of_n="conditions",
                  note=f"against {reference}; from the table's means over {seeds} seeds (per-seed values not kept)")


def _range_ratio(rows: list[dict]) -> Sample | None:
    mine = sorted((r for r in rows if r["study"] == "radius" and "neighbourhood_size" in r),
                  key=lambda r: r["comm_radius"])  # fmt: skip
    if len(mine) < 2:
        return None
    lo, hi = mine[0], mine[-1]
    values = np.asarray(hi["neighbourhood_size"]) / np.asarray(lo["neighbourhood_size"])
    return Sample(values, unit_of_n="seeds", note=f"r = {hi['comm_radius']:g} m against {lo['comm_radius']:g} m")


def measure(out_dir: Path) -> dict[str, Sample]:
    rows = read_rows(Path(out_dir) / f"{STEM}.jsonl")
    found = {
        "000.group_size_parallel": _ratio_to(rows, "group_size", "N=1"),
        "000.neighbourhood_realistic": _ratio_to(rows, "neighbourhood", "ring"),
        "000.range_neighbours": _range_ratio(rows),
    }
    return {k: v for k, v in found.items() if v is not None}


# -- tables and figures ------------------------------------------------------------------
_TITLES = {"group_size": "Group size (distributed PSO, ring)", "neighbourhood": "Neighbourhoods at N = 20",
           "radius": "Communication range, model 2 (N = 20)"}


def _write_markdown(path: Path, rows: list[dict]) -> None:
    head = rows[0]
    text = [f"# Distributed PSO on N Kheperas: {head['budget_evaluations']} candidate evaluations per run, "
            f"{head['seeds']} seeds", "",
            f"Best controllers post-evaluated alone over {head['post_trials']} episodes, mean (std) over seeds; "
            "[reported by the optimizer]; neighbourhood size at the last iteration (self included).", ""]
    for part, title in _TITLES.items():
        mine = [r for r in rows if r["study"] == part]
        if mine:
            text += [f"## {title}", "", markdown_table(
                ["condition", "best, alone", "reported", "neighbourhood size"],
                [[r["label"].split(":", 1)[1], f"{r['best_post_mean']:.3f} ({r['best_post_std']:.3f})",
                  f"{r['best_reported_mean']:.3f}", f"{np.mean(r['neighbourhood_size']):.2f}"] for r in mine]), ""]
    path.write_text("\n".join(text))


def _plot(out_dir: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8), dpi=110)
    for ax, part in zip(axes[:3], _TITLES):
        mine = [r for r in rows if r["study"] == part]
        ax.bar(range(len(mine)), [r["best_post_mean"] for r in mine], yerr=[r["best_post_std"] for r in mine],
               color="tab:red", capsize=3)
        ax.set_xticks(range(len(mine)), [r["label"].split(":", 1)[1] for r in mine], fontsize=8)
        ax.set_title(part.replace("_", " "))
    axes[0].set_ylabel("post-evaluated fitness of best, alone")
    ax = axes[3]
    for r in rows:
        if r["study"] == "radius" or (r["study"] == "neighbourhood" and not any(x["study"] == "radius" for x in rows)):
            metrics = experiment.read_run(out_dir / r["run_dir"])["metrics"]
            ax.plot(per_replication(metrics, "evaluations")[0], per_replication(metrics, "fitness_mean").mean(0),
                    label=r["label"].split(":", 1)[1])
    ax.set_title("average swarm performance during evolution")
    ax.set_xlabel("candidate evaluations")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / f"{STEM}.png")
    plt.close(fig)


STUDY = register_study(Study(
    name="khepera_group_size",
    seed="000",
    title="Distributed PSO on N Kheperas: group size, communication neighbourhoods and range, at a constant "
          "number of candidate evaluations",
    paper="Swarm Intelligence lecture W6 (seed 000); Pugh & Martinoli",
    claims=CLAIMS,
    scenarios=(RING, CLOSEST, RADIUS),
    replications="quick 2, default 4 seeds per condition (vmapped)",
    post_evaluation="each run's reported best alone on one robot, over 50 fresh episodes",
    outputs=(f"{STEM}.jsonl", f"{STEM}.md", f"{STEM}.png"),
    profiles={
        "quick": Profile("N = 1 and 20 (ring), radius 40 cm at N = 20; 80 evaluations of 40 steps, 2 seeds, 5 "
                         "post-evaluation episodes"),
        "default": Profile("N = 1, 2, 5, 10, 20; ring, 2-closest, radius 40 cm; r = 0.2, 0.4, 0.8 m; 2,000 "
                           "evaluations of 200 steps, 4 seeds, 50 post-evaluation episodes (the committed CPU run)"),
    },
    run=run,
    measure=measure,
))  # fmt: skip
