"""The lecture's noise claim mapped over noise level and budget (seed 000, W6 "Noise-resistant
GA and PSO", "Results - Best controllers", "Example: Gaussian additive noise on generalized
Rosenbrock"; Pugh, Zhang & Martinoli 2005): where, if anywhere, do the noise-resistant
variants beat the standard ones at an **equal number of candidate evaluations**?

The lecture's fair test: n generations of the standard algorithm against n/2 of the
noise-resistant one (which evaluates twice the rows per generation: the new candidates and
the re-evaluated survivors / personal bests). The lecture shows one noise level and one
budget; this study sweeps both.

Khepera obstacle avoidance (the task, robot, fitness ``Phi = V (1 - sqrt(dv)) (1 - i)`` and
method settings of :mod:`.khepera_noise_study`, scenario 1: one robot in the open arena):

- noise: the IR reading noise ``task.ir_noise`` and the multiplicative wheel slip
  ``task.wheel_noise`` scaled together by 1, 4, 8 and 16 from the scenario's values (ours:
  the lecture gives no numbers; the uniform random start pose of every evaluation is the
  third noise source and is not scaled);
- budget: 2,000, 4,000 and 8,000 evaluations, read from one 8,000-evaluation run per
  method and noise level at its checkpoints (PSO's coefficients and the GA's rates are
  constant, so the state after b evaluations of a long run *is* a run of budget b);
- at every budget, each seed's reported best (standard PSO / GA: the best noisy sample;
  noise-resistant: the best aggregate) is post-evaluated over ``[post] episodes`` fresh
  episodes (100, the lecture's "Results" slides), and every member of the final
  population (PSO: the personal bests) over fewer (20: ours, for CPU time), all on the
  run loop's post trials (``key(seed + 1)``) at the run's own noise level.

Noisy Rosenbrock (the scenarios of :mod:`.noisy_rosenbrock`, 10-d, 20,000 evaluations):
noise ``sigma`` 0, 1, 10, 100, 1000; budgets 2,000, 4,000, 8,000, 20,000 read from the
per-generation ``best_so_far_true`` (the noise-free f of the reported best) of one run.

Test per cell (ours): the two-sided permutation test of the difference of the means over
seeds (unpaired, 20,000 label permutations, numpy; no scipy dependency), noise-resistant
minus standard (Khepera: post-evaluated Phi; Rosenbrock: log10 f of the standard minus
that of the noise-resistant, so > 0 is "noise-resistant ahead" in both). A cell is a *win*
(noise-resistant ahead), *lose* or *tie* at p < 0.05, and again with Holm's correction
over the cells of one task, pair and measure. Pairs: PSO against noise-resistant PSO
(aggregate: mean, the only one it has), the GA against the noise-resistant GA with each
aggregation (mean and minimum).

Writes ``khepera_noise_map_runs.jsonl`` (per method, noise and budget: the per-seed
values), ``khepera_noise_map.jsonl`` (per cell: means, spreads, difference, p-values,
outcome, device and command), ``.md`` and ``.png`` (the map).
"""

from __future__ import annotations

import math
import os
import platform
import sys
from pathlib import Path

import jax
import numpy as np

from evojax_swarm import experiment
from evojax_swarm.io import checkpoint
from evojax_swarm.io.report import device_label, markdown_table
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, command_line, register_study
from evojax_swarm.studies.khepera_common import (
    final_population,
    override,
    per_replication,
    population_rows,
    post_key,
    post_rows,
    read_rows,
    read_run_config,
    write_rows,
)
from evojax_swarm.studies.runner import load_study_scenario, run_scenario

STEM = "khepera_noise_map"
ALPHA = 0.05
PERMUTATIONS = 20_000

#: Khepera method -> (scenario, extra overrides)
KHEPERA = {
    "pso": ("khepera_noise_map_pso", ()),
    "noise_resistant_pso": ("khepera_noise_map", ()),
    "ga": ("khepera_noise_map_ga", ()),
    "noise_resistant_ga": ("khepera_noise_map_nrga", ()),
    "noise_resistant_ga_min": ("khepera_noise_map_nrga", (override("strategy.aggregate", "min"),)),
}
#: Rosenbrock method -> scenario (the noisy_rosenbrock study's files)
ROSENBROCK = {
    "pso": "noisy_rosenbrock_pso",
    "noise_resistant_pso": "noisy_rosenbrock",
    "ga": "noisy_rosenbrock_ga",
    "noise_resistant_ga": "noisy_rosenbrock_nrga",
}
#: pair name -> (standard, noise-resistant)
PAIRS = {
    "pso": ("pso", "noise_resistant_pso"),
    "ga": ("ga", "noise_resistant_ga"),
    "ga_min": ("ga", "noise_resistant_ga_min"),
}
#: what each profile runs
PLAN = {
    "quick": {"khepera_pairs": ("pso",), "scales": (16.0,), "budgets": (80, 160), "population_episodes": 3,
              "rosenbrock_pairs": ("pso",), "sigmas": (10.0,), "rosenbrock_budgets": (400, 1000, 2000)},
    "default": {"khepera_pairs": ("pso", "ga", "ga_min"), "scales": (1.0, 4.0, 8.0, 16.0),
                "budgets": (2000, 4000, 8000), "population_episodes": 20, "rosenbrock_pairs": ("pso", "ga"),
                "sigmas": (0.0, 1.0, 10.0, 100.0, 1000.0), "rosenbrock_budgets": (2000, 4000, 8000, 20000)},
}  # fmt: skip
NOISE_KEYS = ("ir_noise", "wheel_noise")

_FAIR = "fair test: same number of evaluations of candidate solutions (n vs n/2 iterations)"


def _claim_khepera(pair: str, scale: float, what: str = "best") -> Claim:
    standard, resistant = PAIRS[pair]
    label = {"pso": "PSO", "ga": "GA", "ga_min": "GA (aggregate: minimum)"}[pair]
    if what == "best":
        return Claim(
            id=f"000.noise_map_{pair}_x{scale:g}",
            statement=f"Best controllers: noise-resistant {label} ahead of standard "
                      f"{label.split(' ')[0]} under noise {scale:g}x the scenario's (IR noise and wheel slip)",
            source=f"W6 'Results - Best controllers' ({_FAIR}); take-home on noise-resistant algorithms",
            quantity=f"post-evaluated Phi (100 fresh episodes) of {resistant}'s reported best minus {standard}'s, "
                     "seed i against seed i, averaged over the budgets 2,000 / 4,000 / 8,000 evaluations "
                     "(> 0: noise-resistant ahead)",
            test="greater", threshold=0.0)  # fmt: skip
    return Claim(
        id=f"000.noise_map_population_{pair}_x{scale:g}",
        statement=f"Average of the final population: noise-resistant {label} ahead under noise {scale:g}x",
        source="W6 'Results - Average of final population' (fair test: idem)",
        quantity=f"mean post-evaluated Phi (20 episodes each) of the final population (PSO: personal bests), "
                 f"{resistant} minus {standard}, seed i against seed i, averaged over the budgets (> 0: ahead)",
        test="greater", threshold=0.0)  # fmt: skip


def _claim_rosenbrock(pair: str) -> Claim:
    label = pair.upper()
    return Claim(
        id=f"000.noise_map_rosenbrock_{pair}",
        statement=f"Under noise, noise-resistant {label} nearer the Rosenbrock optimum than standard {label} at "
                  "the same number of evaluations, over the map of noise and budget",
        source="W6 'Example: Gaussian additive noise on generalized Rosenbrock' (figure; fair test: n vs n/2)",
        quantity=f"log10 f(standard {label}'s reported best) - log10 f(noise-resistant's), f noise-free, seed i "
                 "against seed i, averaged over sigma 1, 10, 100, 1000 and budgets 2,000 / 4,000 / 8,000 / 20,000 "
                 "(> 0: noise-resistant ahead)",
        test="greater", threshold=0.0)  # fmt: skip


CLAIMS = (
    *(_claim_khepera("pso", s) for s in (1.0, 4.0, 8.0, 16.0)),
    _claim_khepera("pso", 16.0, "population"),
    _claim_khepera("ga", 16.0),
    _claim_khepera("ga_min", 16.0),
    _claim_rosenbrock("pso"),
    _claim_rosenbrock("ga"),
)


def _plan(profile: str) -> dict:
    return PLAN.get(profile, PLAN["default"])


def _khepera_methods(plan: dict) -> list[str]:
    out = []
    for pair in plan["khepera_pairs"]:
        for m in PAIRS[pair]:
            if m not in out:
                out.append(m)
    return out


def _rosenbrock_methods(plan: dict) -> list[str]:
    return [m for pair in plan["rosenbrock_pairs"] for m in PAIRS[pair]]


# -- running -------------------------------------------------------------------------------
def _noise_overrides(ctx: StudyContext, scenario: str, scale: float) -> tuple[str, ...]:
    task = experiment.build(load_study_scenario(ctx, scenario)).task
    return tuple(override(f"task.{k}", float(getattr(task, k)) * scale) for k in NOISE_KEYS)


def _state_at(exp, run_dir: Path, generation: int):
    key = jax.random.key(exp.seed)
    template = exp.trainer.init_many(jax.random.split(key, exp.replications))
    path = checkpoint.checkpoint_path(run_dir / "checkpoints", generation)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no checkpoint at generation {generation} (checkpoint_every?)")
    state, _ = checkpoint.load(path, template)
    return state


def _khepera_rows(ctx: StudyContext, run_dir: Path, method: str, scale: float, plan: dict) -> list[dict]:
    """One row per budget: each seed's reported best and final population, post-evaluated."""
    cfg = read_run_config(run_dir)
    exp = experiment.build(cfg)
    if exp.replications < 2:
        raise ValueError(f"{run_dir}: the map needs replications >= 2")
    episodes = load_study_scenario(ctx, "khepera_noise_scenario1")["post"]["episodes"]  # the lecture's 100
    rows = []
    for budget in plan["budgets"]:
        per_gen = exp.strategy.evals_per_generation
        if budget % per_gen:
            raise ValueError(f"budget {budget} is not a whole number of {method}'s generations ({per_gen} rows)")
        state = _state_at(exp, run_dir, budget // per_gen)
        theta, reported = jax.vmap(exp.strategy.best)(state.strategy_state)
        best = post_rows(exp.task, np.asarray(theta), post_key(cfg), episodes)
        pop = final_population(exp.strategy, state.strategy_state)
        members = population_rows(exp.task, pop, post_key(cfg), plan["population_episodes"])
        rows.append({"task": "khepera", "method": method, "scale": scale,
                     **{k: cfg["task"].get(k) for k in NOISE_KEYS}, "budget": budget,
                     "generation": budget // per_gen, "seeds": exp.replications, "post_episodes": episodes,
                     "population_episodes": plan["population_episodes"],
                     "best_post": [r["post_fitness_mean"] for r in best],
                     "best_episode_std": [r["post_fitness_std"] for r in best],
                     "best_reported": np.asarray(reported, np.float64).tolist(),
                     "population_post": [r["population_post_mean"] for r in members],
                     "run_dir": run_dir.name})  # fmt: skip
        ctx.progress(f"{run_dir.name} at {budget} evaluations: post-evaluated best "
                     f"{np.mean(rows[-1]['best_post']):.3f}, population {np.mean(rows[-1]['population_post']):.3f}")
    return rows


def _rosenbrock_rows(run_dir: Path, method: str, sigma: float, budgets) -> list[dict]:
    run = experiment.read_run(run_dir)
    evals = per_replication(run["metrics"], "evaluations")[0]
    true_best = -per_replication(run["metrics"], "best_so_far_true")  # f of the reported best
    rows = []
    for budget in budgets:
        (hit,) = np.nonzero(evals == budget)
        if hit.size != 1:
            raise ValueError(f"{run_dir}: no generation ends at {budget} evaluations")
        rows.append({"task": "rosenbrock", "method": method, "sigma": sigma, "budget": budget,
                     "seeds": int(true_best.shape[0]), "true_best": true_best[:, hit[0]].tolist(),
                     "run_dir": run_dir.name})  # fmt: skip
    return rows


def run(ctx: StudyContext) -> None:
    plan = _plan(ctx.profile)
    runs_path = ctx.out_dir / f"{STEM}_runs.jsonl"
    done = {(r["task"], r["method"], r.get("scale", r.get("sigma")), r["budget"]): r
            for r in read_rows(runs_path)} if ctx.resume else {}  # fmt: skip
    rows: list[dict] = []

    def keep(new: list[dict]) -> None:
        rows.extend(new)
        write_rows(runs_path, rows)
        write_rows(ctx.out_dir / f"{STEM}.jsonl", cells(rows))

    for sigma in plan["sigmas"]:  # seconds: first, so a cut run still has the whole Rosenbrock map
        for method in _rosenbrock_methods(plan):
            cached = [done.get(("rosenbrock", method, sigma, b)) for b in plan["rosenbrock_budgets"]]
            if all(cached):  # the table keeps what the map needs: a committed run dir holds no metrics
                keep(cached)
                continue
            sub = f"rosenbrock_{method}_sigma{sigma:g}"
            run_dir = run_scenario(ctx, ROSENBROCK[method], sub=sub, extra=(override("task.noise_std", sigma),))
            keep(_rosenbrock_rows(run_dir, method, sigma, plan["rosenbrock_budgets"]))
    for scale in sorted(plan["scales"], reverse=True):  # the strongest noise first: the likeliest win
        for method in _khepera_methods(plan):
            scenario, extra = KHEPERA[method]
            cached = [done.get(("khepera", method, scale, b)) for b in plan["budgets"]]
            if all(cached):
                keep(cached)
                continue
            sub = f"khepera_{method}_x{scale:g}"
            run_dir = run_scenario(ctx, scenario, sub=sub, extra=extra + _noise_overrides(ctx, scenario, scale))
            keep(_khepera_rows(ctx, run_dir, method, scale, plan))
    table = cells(rows)
    _write_markdown(ctx.out_dir / f"{STEM}.md", table)
    _plot(ctx.out_dir / f"{STEM}.png", table)


# -- the test and the cells --------------------------------------------------------------------
def permutation_p(a, b, n: int = PERMUTATIONS, seed: int = 0) -> float:
    """Two-sided permutation test of mean(a) - mean(b) (labels shuffled; with the +1 correction)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    pooled = np.concatenate([a, b])
    observed = abs(a.mean() - b.mean())
    rng = np.random.default_rng(seed)
    perm = np.argsort(rng.random((n, pooled.size)), axis=1)
    shuffled = pooled[perm]
    diffs = np.abs(shuffled[:, : a.size].mean(1) - shuffled[:, a.size:].mean(1))
    return float((1 + np.sum(diffs >= observed - 1e-12 * max(1.0, observed))) / (n + 1))


def holm(p: list[float]) -> list[float]:
    """Holm's step-down adjusted p-values."""
    order = np.argsort(p)
    adjusted = np.empty(len(p))
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(p) - rank) * p[i]))
        adjusted[i] = running
    return adjusted.tolist()


def _outcome(difference: float, p: float) -> str:
    if not math.isfinite(p) or p >= ALPHA:
        return "tie"
    return "win" if difference > 0 else "lose"


def _log10(x) -> np.ndarray:
    return np.log10(np.maximum(np.asarray(x, np.float64), 1e-12))


def _cell_values(row: dict, measure: str) -> np.ndarray:
    """The per-seed values of one side of a cell, oriented so that higher is better."""
    if row["task"] == "rosenbrock":
        return -_log10(row["true_best"])
    return np.asarray(row[measure], np.float64)


MEASURES = {"khepera": ("best_post", "population_post"), "rosenbrock": ("true_best",)}


def cells(rows: list[dict]) -> list[dict]:
    """One row per (task, pair, measure, noise, budget) where both methods ran: the test."""
    by = {(r["task"], r["method"], r.get("scale", r.get("sigma")), r["budget"]): r for r in rows}
    out = []
    for task, measures in MEASURES.items():
        noises = sorted({k[2] for k in by if k[0] == task})
        budgets = sorted({k[3] for k in by if k[0] == task})
        for pair, (standard, resistant) in PAIRS.items():
            for measure in measures:
                group = []
                for noise in noises:
                    for budget in budgets:
                        a, b = by.get((task, resistant, noise, budget)), by.get((task, standard, noise, budget))
                        if a is None or b is None:
                            continue
                        va, vb = _cell_values(a, measure), _cell_values(b, measure)
                        p = permutation_p(va, vb)
                        diff = float(va.mean() - vb.mean())
                        cell = {"task": task, "pair": pair, "standard": standard, "resistant": resistant,
                                "measure": measure, "noise": noise, "budget": budget,
                                "n_standard": int(vb.size), "n_resistant": int(va.size),
                                "standard_mean": float(vb.mean()), "standard_std": float(vb.std(ddof=1)),
                                "resistant_mean": float(va.mean()), "resistant_std": float(va.std(ddof=1)),
                                "difference": diff, "p_value": p, "outcome": _outcome(diff, p),
                                "standard_values": vb.tolist(), "resistant_values": va.tolist()}  # fmt: skip
                        if task == "khepera":
                            cell.update({k: a.get(k) for k in NOISE_KEYS})
                            cell["episode_std"] = float(np.mean(a["best_episode_std"] + b["best_episode_std"]))
                        else:
                            cell["orientation"] = "values are -log10 f (higher is better)"
                        group.append(cell)
                for cell, adjusted in zip(group, holm([c["p_value"] for c in group])):
                    cell["p_holm"] = adjusted
                    cell["outcome_holm"] = _outcome(cell["difference"], adjusted)
                out += group
    info = {"device": device_label(), "machine": f"{platform.machine()}, {os.cpu_count()} cores",
            "command": command_line(), "python": sys.version.split()[0],
            "jax": jax.__version__, "test": f"two-sided permutation test of the means, {PERMUTATIONS} "
            f"permutations, alpha {ALPHA}"}  # fmt: skip
    return [{**c, **info} for c in out]


# -- measuring -----------------------------------------------------------------------------
def _per_seed_over_budgets(rows: list[dict], task: str, pair: str, measure: str, noises) -> Sample | None:
    standard, resistant = PAIRS[pair]
    by = {(r["method"], r.get("scale", r.get("sigma")), r["budget"]): r for r in rows if r["task"] == task}
    diffs = []
    for noise in noises:
        for budget in sorted({k[2] for k in by}):
            a, b = by.get((resistant, noise, budget)), by.get((standard, noise, budget))
            if a is None or b is None:
                continue
            va, vb = _cell_values(a, measure), _cell_values(b, measure)
            if va.size == vb.size:
                diffs.append(va - vb)
    if not diffs:
        return None
    budgets = sorted({k[2] for k in by})
    return Sample(np.mean(diffs, axis=0), unit_of_n="seeds",
                  note=f"mean over {len(diffs)} cells (noise {', '.join(f'{n:g}' for n in noises)}; budgets "
                       f"{', '.join(str(b) for b in budgets)}); the map's per-cell tests in {STEM}.md")  # fmt: skip


def measure(out_dir: Path) -> dict[str, Sample]:
    rows = read_rows(Path(out_dir) / f"{STEM}_runs.jsonl")
    found = {}
    for claim in CLAIMS:
        name = claim.id.split(".", 1)[1][len("noise_map_"):]
        if name.startswith("rosenbrock_"):
            pair = name[len("rosenbrock_"):]
            sigmas = sorted({r["sigma"] for r in rows if r["task"] == "rosenbrock" and r["sigma"] > 0})
            sample = _per_seed_over_budgets(rows, "rosenbrock", pair, "true_best", sigmas) if sigmas else None
        else:
            what = "population_post" if name.startswith("population_") else "best_post"
            pair, scale = name.removeprefix("population_").rsplit("_x", 1)
            sample = _per_seed_over_budgets(rows, "khepera", pair, what, [float(scale)])
        if sample is not None:
            found[claim.id] = sample
    return found


# -- tables and figures ----------------------------------------------------------------------
_MEASURE_LABEL = {"best_post": "best controller, post-evaluated Phi", "population_post": "final population, mean Phi",
                  "true_best": "-log10 f of the reported best"}  # fmt: skip


def _noise_label(c: dict) -> str:
    if c["task"] == "khepera":
        return f"{c['noise']:g}x (IR {c['ir_noise']:g}, slip {c['wheel_noise']:g})"
    return f"sigma {c['noise']:g}"


def _write_markdown(path: Path, table: list[dict]) -> None:
    text = ["# The noise map: noise-resistant against standard at equal evaluations", "",
            f"Per cell: mean ± std over seeds of each method, the difference noise-resistant minus standard "
            f"(> 0: noise-resistant ahead), the two-sided permutation p-value ({PERMUTATIONS} permutations), "
            f"Holm-adjusted over the cells of one block, and the outcome at p < {ALPHA} (raw / Holm).", ""]
    if table:
        text.append(f"Device: {table[0]['device']} ({table[0].get('machine', '?')}); command: "
                    f"`{table[0]['command']}`.")
        text.append("")
    blocks: dict[tuple, list[dict]] = {}
    for c in table:
        blocks.setdefault((c["task"], c["pair"], c["measure"]), []).append(c)
    for (task, pair, measure), group in blocks.items():
        standard, resistant = PAIRS[pair]
        text += [f"## {task}: {resistant} vs {standard} — {_MEASURE_LABEL[measure]}", ""]
        head = ["noise", "budget", "n", standard, resistant, "difference", "p", "p (Holm)", "outcome"]
        if task == "khepera":
            head.insert(3, "episode std")
        body = []
        for c in group:
            line = [_noise_label(c), c["budget"], f"{c['n_standard']}/{c['n_resistant']}",
                    f"{c['standard_mean']:.4g} ± {c['standard_std']:.2g}",
                    f"{c['resistant_mean']:.4g} ± {c['resistant_std']:.2g}", f"{c['difference']:+.3g}",
                    f"{c['p_value']:.3g}", f"{c['p_holm']:.3g}", f"{c['outcome']} / {c['outcome_holm']}"]  # fmt: skip
            if task == "khepera":
                line.insert(3, f"{c['episode_std']:.3g}")
            body.append(line)
        text += [markdown_table(head, body), ""]
        counts = {o: sum(c["outcome"] == o for c in group) for o in ("win", "tie", "lose")}
        text += [f"{counts['win']} win, {counts['tie']} tie, {counts['lose']} lose (raw p < {ALPHA}).", ""]
    path.write_text("\n".join(text))


def _plot(path: Path, table: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    blocks: dict[tuple, list[dict]] = {}
    for c in table:
        blocks.setdefault((c["task"], c["pair"], c["measure"]), []).append(c)
    if not blocks:
        return
    colors = {"win": "#4daf4a", "tie": "#dddddd", "lose": "#e41a1c"}
    cols = min(len(blocks), 4)
    rows = -(-len(blocks) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.6 * rows + 0.4), dpi=110, squeeze=False)
    for ax in axes.flat[len(blocks):]:
        ax.axis("off")
    for ax, ((task, pair, measure), group) in zip(axes.flat, blocks.items()):
        noises = sorted({c["noise"] for c in group})
        budgets = sorted({c["budget"] for c in group})
        by = {(c["noise"], c["budget"]): c for c in group}
        for i, noise in enumerate(noises):
            for j, budget in enumerate(budgets):
                c = by.get((noise, budget))
                if c is None:
                    continue
                ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, color=colors[c["outcome"]], ec="white"))
                star = "*" if c["outcome_holm"] != "tie" else ""
                ax.text(j, i, f"{c['outcome']}{star}\n{c['difference']:+.2g}\np={c['p_value']:.2g}", ha="center",
                        va="center", fontsize=7)  # fmt: skip
        ax.set_xlim(-0.5, len(budgets) - 0.5)
        ax.set_ylim(-0.5, len(noises) - 0.5)
        ax.set_xticks(range(len(budgets)), [str(b) for b in budgets])
        ax.set_yticks(range(len(noises)), [f"{n:g}x" if task == "khepera" else f"σ={n:g}" for n in noises])
        ax.set_xlabel("candidate evaluations")
        ax.set_ylabel("IR noise and wheel slip scale" if task == "khepera" else "additive noise")
        n = group[0]["n_standard"]
        ax.set_title(f"{task}: {PAIRS[pair][1]}\nvs {PAIRS[pair][0]}, {measure} (n={n})", fontsize=8)
    fig.suptitle(f"win / tie / lose of the noise-resistant variant (permutation p < {ALPHA}; * also after Holm); "
                 "difference: resistant − standard", fontsize=8)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


STUDY = register_study(Study(
    name="khepera_noise_map",
    seed="000",
    title="The noise claim mapped: noise-resistant vs standard PSO (and GA) over noise level and budget, "
          "Khepera obstacle avoidance and noisy Rosenbrock, at equal evaluations",
    paper="Swarm Intelligence lecture W6 (seed 000); Pugh, Zhang & Martinoli 2005",
    claims=CLAIMS,
    scenarios=("khepera_noise_map", "khepera_noise_map_pso", "khepera_noise_map_ga", "khepera_noise_map_nrga",
               *ROSENBROCK.values()),
    replications="quick 3, default 20 seeds per method, noise level and budget (vmapped)",
    post_evaluation="Khepera: at each budget each seed's reported best over 100 fresh episodes and every member of "
                    "its final population over 20; Rosenbrock: the noise-free f of the reported best",
    outputs=(f"{STEM}.jsonl", f"{STEM}_runs.jsonl", f"{STEM}.md", f"{STEM}.png"),
    profiles={
        "quick": Profile("Khepera 16x noise, PSO pair, budgets 80 / 160 of 40-step episodes; Rosenbrock sigma 10, PSO "
                         "pair, budgets 400 / 1,000 / 2,000; 3 seeds", replications=3),
        "default": Profile("Khepera noise 1x / 4x / 8x / 16x, budgets 2,000 / 4,000 / 8,000, PSO and GA pairs (the "
                           "noise-resistant GA with mean and with minimum aggregation); Rosenbrock sigma 0 / 1 / 10 / "
                           "100 / 1,000, PSO and GA pairs, budgets 2,000-20,000; 20 seeds (the committed CPU run)",
                           replications=20),
    },
    run=run,
    measure=measure,
))  # fmt: skip
