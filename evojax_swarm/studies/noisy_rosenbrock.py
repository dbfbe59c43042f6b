"""The lecture's fair test of noise-resistant GA and PSO (seed 000; Pugh, Zhang & Martinoli
2005): the generalized Rosenbrock function with additive Gaussian noise.

Modelled: the 10-d generalized Rosenbrock ``f`` (minimum 0 at (1, ..., 1)), maximized as
``-f + N(0, sigma^2)`` (:mod:`evojax_swarm.tasks.functions`), optimized by GA, PSO and
their noise-resistant variants (:mod:`~evojax_swarm.strategies.noise_resistant_ga`,
:mod:`~evojax_swarm.strategies.noise_resistant_pso`: survivors / personal bests are
re-evaluated every generation and judged on the mean of all their samples). The fair
test is the lecture's: the **same number of candidate evaluations** for every method, so
the noise-resistant variants, which ask for twice the rows per generation, run half the
generations (scenarios ``noisy_rosenbrock`` and ``noisy_rosenbrock_{pso,ga,nrga}``:
20,000 evaluations each). The noise level is one key, ``task.noise_std``, swept by an
override (0, 1, 10, 100). Each run's *reported* best (what the optimizer would hand over)
is scored on the noise-free function: the run loop logs it as ``best_so_far_true``.

Assumed (the lecture shows the set-up only as a figure): dimension 10, population 20,
search box [-5, 5]^10, the GA's truncation selection of 4 parents with Gaussian mutation
0.2 and no crossover, PSO's inertia 0.6 and coefficients 2 / 2 (Pugh et al. 2005), a ring
of one neighbour each side and ``v_max = (hi - lo) / 2``.

Writes ``noisy_rosenbrock.jsonl`` (one row per method and noise level, the row format of
the benchmark script this study replaces, plus the per-seed values), ``.md`` and ``.png``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from evojax_swarm import experiment
from evojax_swarm.io.report import markdown_table
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, register_study
from evojax_swarm.studies.khepera_common import (
    last_generation,
    override,
    per_replication,
    read_rows,
    spread,
    write_rows,
)
from evojax_swarm.studies.runner import run_scenario

STEM = "noisy_rosenbrock"
#: method -> its scenario (all at 20,000 evaluations: standard 1000 generations, noise-resistant 500)
METHODS = {
    "ga": "noisy_rosenbrock_ga",
    "noise_resistant_ga": "noisy_rosenbrock_nrga",
    "pso": "noisy_rosenbrock_pso",
    "noise_resistant_pso": "noisy_rosenbrock",
}
PAIRS = {"ga": "noise_resistant_ga", "pso": "noise_resistant_pso"}  # standard -> noise-resistant
NOISE = {"quick": (0.0, 10.0), "default": (0.0, 1.0, 10.0, 100.0)}
COLORS = {"ga": "tab:blue", "noise_resistant_ga": "tab:cyan", "pso": "tab:red", "noise_resistant_pso": "tab:orange"}

_FAIR = "W6 'Example: Gaussian additive noise on generalized Rosenbrock' (figure; fair test: n vs n/2 iterations)"
CLAIMS = (
    Claim(id="000.rosenbrock_nr_pso",
          statement="Under noise, noise-resistant PSO (re-evaluated, aggregated personal bests) ends nearer the "
                    "optimum than standard PSO at the same number of candidate evaluations",
          source=f"{_FAIR}; take-home 'noise-resistant algorithms ... with a simple aggregation criterion'",
          quantity="log10 f(PSO's reported best) - log10 f(noise-resistant PSO's), f the noise-free 10-d "
                   "Rosenbrock value, seed i against seed i, every noise level sigma > 0 (> 0: noise-resistant ahead)",
          test="greater", threshold=0.0),
    Claim(id="000.rosenbrock_nr_ga",
          statement="Under noise, the noise-resistant GA (re-evaluated, aggregated survivors) ends nearer the "
                    "optimum than the standard GA at the same number of candidate evaluations",
          source=f"{_FAIR}; take-home 'noise-resistant algorithms ... with a simple aggregation criterion'",
          quantity="log10 f(GA's reported best) - log10 f(noise-resistant GA's), seed i against seed i, every "
                   "noise level sigma > 0 (> 0: noise-resistant ahead)",
          test="greater", threshold=0.0),
    Claim(id="000.rosenbrock_noise_hurts",
          statement="Noise causes decreased convergence speed and residual error",
          source="W6 'Noisy and expensive optimization'",
          quantity="log10 f(reported best) at the largest sigma run - at sigma = 0, every method, seed i against "
                   "seed i (> 0: a residual error from the noise)",
          test="greater", threshold=0.0),
)  # fmt: skip


def _sub(method: str, noise: float) -> str:
    return f"{method}_noise{noise:g}"


def _table_row(run_dir: Path, method: str, noise: float) -> dict:
    """The benchmark script's row for one run directory, plus the per-seed values."""
    run = experiment.read_run(run_dir)
    cfg, summary = run["config"], run["summary"]
    true_best = -last_generation(run["metrics"], "best_so_far_true")  # f of the reported best
    population = -last_generation(run["metrics"], "mean/true")  # the final population's mean f
    reported = -last_generation(run["metrics"], "best_so_far")
    s = spread(true_best)
    return {"benchmark": STEM, "method": method, "dim": cfg["task"]["dim"], "noise_std": noise,
            "budget_evaluations": summary["evaluations"], "evaluations": summary["evaluations"],
            "generations": summary["generations"], "seeds": summary["replications"],
            "true_best_mean": s["mean"], "true_best_std": s["std"], "true_best_median": s["median"],
            "final_population_true_mean": float(np.mean(population)),
            "reported_best_fitness_mean": float(np.mean(reported)),
            "true_best": true_best.tolist(), "final_population_true": population.tolist(),
            "reported_best_fitness": reported.tolist(), "run_dir": run_dir.name}  # fmt: skip


def run(ctx: StudyContext) -> None:
    rows = []
    for noise in NOISE.get(ctx.profile, NOISE["default"]):
        for method, scenario in METHODS.items():
            run_dir = run_scenario(ctx, scenario, sub=_sub(method, noise), extra=(override("task.noise_std", noise),))
            rows.append(_table_row(run_dir, method, noise))
    write_rows(ctx.out_dir / f"{STEM}.jsonl", rows)
    _write_markdown(ctx.out_dir / f"{STEM}.md", rows)
    _plot(ctx.out_dir, rows)


# -- measuring -------------------------------------------------------------------------
def _log10(x) -> np.ndarray:
    return np.log10(np.maximum(np.asarray(x, np.float64), 1e-12))


def _per_seed(row: dict) -> np.ndarray | None:
    return np.asarray(row["true_best"]) if "true_best" in row else None


def _difference(a: dict, b: dict) -> tuple[np.ndarray, bool]:
    """log10 f(a) - log10 f(b): seed by seed where the rows keep seeds, else of the seed means."""
    fa, fb = _per_seed(a), _per_seed(b)
    if fa is not None and fb is not None and fa.size == fb.size:
        return _log10(fa) - _log10(fb), True
    return _log10([a["true_best_mean"]]) - _log10([b["true_best_mean"]]), False


def _sample(parts: list[tuple[np.ndarray, bool]], rows: list[dict], what: str) -> Sample | None:
    if not parts:
        return None
    values = np.concatenate([p for p, _ in parts])
    evals = sorted({r["evaluations"] for r in rows})
    fair = f"{evals[0]} evaluations each" if len(evals) == 1 else f"UNEQUAL evaluations {evals}"
    if all(seeded for _, seeded in parts):
        return Sample(values, unit_of_n=f"seeds x {what}", note=fair)
    seeds = sorted({r["seeds"] for r in rows})
    return Sample(values, unit_of_n=what,
                  note=f"from the table's means over {seeds} seeds (per-seed values not kept); {fair}")  # fmt: skip


def measure(out_dir: Path) -> dict[str, Sample]:
    rows = read_rows(Path(out_dir) / f"{STEM}.jsonl")
    by = {(r["method"], float(r["noise_std"])): r for r in rows}
    noises = sorted({n for _, n in by})
    samples = {}
    for claim_id, (standard, resistant) in (("000.rosenbrock_nr_pso", ("pso", "noise_resistant_pso")),
                                            ("000.rosenbrock_nr_ga", ("ga", "noise_resistant_ga"))):
        parts = [_difference(by[standard, n], by[resistant, n]) for n in noises
                 if n > 0 and (standard, n) in by and (resistant, n) in by]  # fmt: skip
        used = [by[m, n] for n in noises if n > 0 for m in (standard, resistant) if (m, n) in by]
        sample = _sample(parts, used, "noise levels")
        if sample is not None:
            samples[claim_id] = sample
    if len(noises) >= 2 and noises[0] == 0.0:
        top = noises[-1]
        parts = [_difference(by[m, top], by[m, 0.0]) for m in METHODS if (m, top) in by and (m, 0.0) in by]
        used = [by[m, n] for m in METHODS for n in (0.0, top) if (m, n) in by]
        sample = _sample(parts, used, "methods")
        if sample is not None:
            samples["000.rosenbrock_noise_hurts"] = Sample(sample.values, sample.unit_of_n,
                                                           f"sigma {top:g} against 0; {sample.note}")
    return samples


# -- tables and figures ------------------------------------------------------------------
def _write_markdown(path: Path, rows: list[dict]) -> None:
    noises = sorted({r["noise_std"] for r in rows})
    by = {(r["method"], r["noise_std"]): r for r in rows}
    cells = []
    for n in noises:
        line = [f"{n:g}"]
        for m in METHODS:
            r = by.get((m, n))
            line.append("–" if r is None else
                        f"{r['true_best_mean']:.3g} ± {r['true_best_std']:.2g} ({r['true_best_median']:.3g})")
        cells.append(line)
    head = rows[0] if rows else {}
    text = [f"# Noisy Rosenbrock, the lecture's fair test ({head.get('dim', '?')}-d)", "",
            "Noise-free Rosenbrock value of each method's reported best (lower is better): mean ± std over "
            f"{head.get('seeds', '?')} seeds (median); {head.get('evaluations', '?')} candidate evaluations each.", "",
            markdown_table(["noise std", *METHODS], cells), ""]  # fmt: skip
    path.write_text("\n".join(text))


def _plot(out_dir: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    noises = sorted({r["noise_std"] for r in rows})
    fig, axes = plt.subplots(1, len(noises), figsize=(4.5 * len(noises), 3.8), dpi=110, squeeze=False)
    for ax, noise in zip(axes[0], noises):
        for r in rows:
            if r["noise_std"] != noise:
                continue
            metrics = experiment.read_run(out_dir / r["run_dir"])["metrics"]
            curve = -per_replication(metrics, "best_so_far_true")  # [seeds, generations]
            evals = per_replication(metrics, "evaluations")[0]
            ax.plot(evals, np.median(curve, axis=0), color=COLORS[r["method"]], label=r["method"])
            ax.fill_between(evals, *np.percentile(curve, [25, 75], axis=0), color=COLORS[r["method"]], alpha=0.15,
                            lw=0)  # fmt: skip
        ax.set_yscale("log")
        ax.set_xlabel("candidate evaluations")
        ax.set_title(f"noise std {noise:g}")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("noise-free f of reported best (median, IQR)")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / f"{STEM}.png")
    plt.close(fig)


STUDY = register_study(Study(
    name="noisy_rosenbrock",
    seed="000",
    title="Standard vs noise-resistant GA and PSO on the noisy generalized Rosenbrock, at equal evaluations",
    paper="Swarm Intelligence lecture W6 (seed 000); Pugh, Zhang & Martinoli 2005",
    claims=CLAIMS,
    scenarios=tuple(METHODS.values()),
    replications="quick 4, default 20 seeds per method and noise level (vmapped)",
    post_evaluation="none: each run's reported best is scored on the noise-free function (best_so_far_true)",
    outputs=(f"{STEM}.jsonl", f"{STEM}.md", f"{STEM}.png"),
    profiles={
        "quick": Profile("noise 0 and 10, 2,000 evaluations per run, 4 seeds", replications=4),
        "default": Profile("noise 0, 1, 10, 100, 20,000 evaluations per run, 20 seeds (the committed CPU run)",
                           replications=20),
    },
    run=run,
    measure=measure,
))  # fmt: skip
