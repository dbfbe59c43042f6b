"""Every evosax algorithm beside our five strategies on a 10-d Rastrigin, at an equal budget.

Each strategy runs through our Trainer (``strategy.name = "evosax:<Alg>"`` for evosax's,
through :mod:`evojax_swarm.strategies.evosax_adapter`) on ``rastrigin`` (minimum 0 at
the origin) for ``floor(--budget / evaluations per generation)`` generations, ``--seeds``
seeds vmapped in one compiled call (``Trainer.replicate``). The score is the Rastrigin
value of the best candidate evaluated (the task is noise-free, so it is exact); lower is
better.

Settings, the same for every strategy where the strategy has them:

- the initial region is Rastrigin's box ``[-5.12, 5.12]^10``: our GA / PSO ``lo, hi``;
  evosax's ``init_min, init_max`` (initial population or initial mean); our OpenAI-ES's
  centre ``N(0, init_std^2)`` with the box's standard deviation ``5.12 / sqrt(3)``;
- every other number is the strategy's default (evosax's defaults for evosax's, ours
  for ours), untuned; population 20 for evosax's algorithms, our strategies at their
  default structure; DiffusionEvolution's ``num_generations`` (the length of its
  schedule) is set to the run's generations.

One JSON line per (algorithm, seed) on stdout and in ``--out``; then a table (mean, std,
n) and a bar chart beside it (``--png``).

    nice -n 19 python benchmarks/evosax_rastrigin.py [--budget 20000 --seeds 5] [--only NAME ...]
    python benchmarks/evosax_rastrigin.py --table-only      # table and chart of the lines in --out
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.metadata
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from evojax_swarm import Trainer, make_strategy, make_task  # noqa: E402
from evojax_swarm.strategies import evosax_adapter  # noqa: E402
from evojax_swarm.tasks.functions import rastrigin  # noqa: E402

BOX = 5.12
OURS = {
    "ga": {"lo": -BOX, "hi": BOX},
    "noise_resistant_ga": {"lo": -BOX, "hi": BOX},
    "pso": {"lo": -BOX, "hi": BOX},
    "noise_resistant_pso": {"lo": -BOX, "hi": BOX},
    "openai_es": {},
}
OURS_PARAMS = {"openai_es": {"init_std": BOX / math.sqrt(3.0)}}
EVOSAX_POP = 20


def _strategy(name: str, dim: int, budget: int):
    if name in OURS:
        strategy = make_strategy(name, dim=dim, **OURS[name])
        return strategy, dataclasses.replace(strategy.default_params(), **OURS_PARAMS.get(name, {}))
    algorithm = name.split(":", 1)[1]
    structure = {}
    if algorithm == "DiffusionEvolution":
        structure["num_generations"] = budget // EVOSAX_POP
    strategy = make_strategy(name, dim=dim, pop_size=EVOSAX_POP, **structure)
    params = strategy.Params(init_min=-BOX, init_max=BOX)
    return strategy, params


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=int, default=20000, help="candidate evaluations per run")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--dim", type=int, default=10)
    ap.add_argument("--only", nargs="*", help="strategy names (default: our five and every evosax algorithm)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/evosax/rastrigin.jsonl"))
    ap.add_argument("--png", default=str(ROOT / "benchmarks/results/evosax/rastrigin.png"))
    ap.add_argument("--table-only", action="store_true", help="no runs: the table and chart of --out's lines")
    args = ap.parse_args(argv)
    if args.table_only:
        rows = [json.loads(line) for line in Path(args.out).read_text().splitlines() if line.strip()]
        _table(rows)
        _plot(rows, Path(args.png))
        return 0

    names = args.only or [*OURS, *(f"evosax:{a}" for a in evosax_adapter.algorithm_names())]
    task = make_task("rastrigin", dim=args.dim)
    versions = {p: importlib.metadata.version(p) for p in ("jax", "evosax")}
    device = f"{jax.devices()[0].platform}: {platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    with open(out, "a") as f:
        for name in names:
            strategy, params = _strategy(name, args.dim, args.budget)
            trainer = Trainer(strategy, task, params=params)
            generations = trainer.generations_for_budget(args.budget)
            keys = jax.random.split(jax.random.key(0), args.seeds)
            t0 = time.perf_counter()
            states, _ = trainer.replicate(keys, generations)
            jax.block_until_ready(states)
            wall = time.perf_counter() - t0
            thetas = np.asarray(jax.vmap(strategy.best)(states.strategy_state)[0])
            scores = np.asarray(rastrigin(thetas))
            for seed, score in enumerate(scores):
                row = {
                    "benchmark": "evosax_rastrigin", "strategy": name,
                    "source": "evosax" if name.startswith("evosax:") else "evojax_swarm",
                    "seed": seed, "dim": args.dim, "final_rastrigin": float(score),
                    "evaluations": int(np.asarray(states.evaluations)[seed]), "budget": args.budget,
                    "generations": generations, "pop_size": strategy.pop_size,
                    "evals_per_generation": strategy.evals_per_generation,
                    "wall_s_all_seeds_compile_included": round(wall, 2),
                    "device": device, **versions,
                }  # fmt: skip
                line = json.dumps(row)
                print(line, flush=True)
                f.write(line + "\n")
                rows.append(row)
    _table(rows)
    _plot(rows, Path(args.png))
    return 0


def _summary(rows):
    by = {}
    for r in rows:
        by.setdefault(r["strategy"], []).append(r["final_rastrigin"])
    return sorted(((k, float(np.mean(v)), float(np.std(v, ddof=1)) if len(v) > 1 else 0.0, len(v))
                   for k, v in by.items()), key=lambda t: t[1])  # fmt: skip


def _table(rows) -> None:
    print("\n| strategy | final Rastrigin (mean ± std) | n |\n|---|---|---|")
    for name, mean, std, n in _summary(rows):
        print(f"| {name} | {mean:.3g} ± {std:.2g} | {n} |")


def _plot(rows, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    summary = _summary(rows)
    fig, ax = plt.subplots(figsize=(7, 0.28 * len(summary) + 1.5))
    y = np.arange(len(summary))
    colors = ["tab:orange" if not n.startswith("evosax:") else "tab:blue" for n, *_ in summary]
    ax.barh(y, [m for _, m, _, _ in summary], xerr=[s for _, _, s, _ in summary], color=colors, capsize=2)
    ax.set_yticks(y, [n for n, *_ in summary], fontsize=7)
    ax.invert_yaxis()
    ax.set_xscale("symlog", linthresh=1.0)
    seeds = min(n for *_, n in summary)
    ax.set_xlabel(f"Rastrigin of the best candidate (lower is better; mean ± std over {seeds} seeds)")
    ax.set_title(f"{rows[0]['dim']}-d Rastrigin, {rows[0]['budget']} evaluations: evosax (blue) and ours (orange)",
                 fontsize=9)  # fmt: skip
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    raise SystemExit(main())
