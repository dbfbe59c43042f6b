"""Sweeps in one compiled call: a grid of a strategy's tunable numbers x seeds, vmapped.

    evojax-swarm sweep noisy_rosenbrock_pso --grid strategy.inertia=0.4,0.6,0.8 --seeds 10

A strategy's tunable numbers are a traced params pytree (DESIGN.md, "three kinds of
configuration"), so every cell of the grid runs in the same executable: the cells'
params are stacked, repeated once per seed, and the trainer's compiled chunk is
``vmap``-ped over (state, params) together; C cells x S seeds are C*S evolutions in
one compile. Each cell is the scenario with ``--set`` of its values and
``replications = S`` (seed keys ``split(key(seed), S)``, the same in every cell: common
random numbers across cells), and gets a run directory in the format of
:func:`evojax_swarm.experiment.run` (``config.toml``, ``metrics.jsonl``, the final
checkpoint, ``best_genome.npy``, ``best.json``, ``summary.json``, ``fitness.png``, and
``post.jsonl`` with ``[post]``), so ``evojax-swarm run --resume CELL_DIR`` goes on with
a cell alone. The sweep directory adds ``sweep.jsonl`` / ``sweep.md`` (one row per
cell: its best fitness over the seeds) and ``sweep.png``.

Only the strategy's params may vary: a structural key (a population size, a name, a
task field, ``seed``...) changes the compiled function and is a one-line
:class:`~evojax_swarm.config.ConfigError` naming it. A sweep runs every generation:
scenarios with ``[[stages]]`` or budgets are refused, and no task pictures are drawn.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import time
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import experiment
from evojax_swarm.config import ConfigError, apply_overrides
from evojax_swarm.io import checkpoint, metrics as metrics_io, plots
from evojax_swarm.io.report import markdown_table
from evojax_swarm.io.sinks import close_sinks
from evojax_swarm.trainer import TrainState

__all__ = ["Sweep", "parse_grid", "prepare", "run_sweep"]


def parse_grid(items: list[str]) -> dict[str, list[str]]:
    """``["strategy.inertia=0.4,0.6"]`` -> ``{"strategy.inertia": ["0.4", "0.6"]}`` (TOML texts)."""
    grid: dict[str, list[str]] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--grid {item!r}: expected key=value,value,...")
        key, text = (s.strip() for s in item.split("=", 1))
        values = [v.strip() for v in text.split(",")]
        if not key or not all(values):
            raise ConfigError(f"--grid {item!r}: an empty key or value")
        if key in grid:
            raise ConfigError(f"--grid {key}: given twice")
        grid[key] = values
    if not grid:
        raise ConfigError("sweep: give at least one --grid key=value,value,...")
    return grid


@dataclasses.dataclass
class Sweep:
    """The cells of a sweep, built and checked: one :class:`~evojax_swarm.experiment.Experiment` each."""

    grid: dict[str, list[str]]
    seeds: int
    cells: list[dict[str, str]]  # key -> value text, one dict per cell
    experiments: list[Any]  # experiment.Experiment per cell (replications = seeds)

    @property
    def name(self) -> str:
        return self.experiments[0].config["name"]


def _tunable(exp) -> list[str]:
    return sorted(experiment._accepted(type(exp.strategy).Params))


def prepare(raw: dict, grid: dict[str, list[str]], seeds: int) -> Sweep:
    """Every cell of ``grid`` over ``raw`` (a resolved scenario), checked; ConfigError names a bad key."""
    if seeds < 1:
        raise ConfigError(f"--seeds must be >= 1, got {seeds}")
    if raw.get("stages"):
        raise ConfigError("sweep: the scenario has [[stages]]; a sweep runs one stage")
    for key in ("budget_s", "budget_eval_steps"):
        if raw.get(key):
            raise ConfigError(f"sweep: '{key}' is set; a sweep runs every generation (--set {key}=0)")
    base = experiment.build(apply_overrides(raw, [f"replications={seeds}"]))
    tunable = _tunable(base)
    for key in grid:
        section, _, field = key.partition(".")
        if section != "strategy" or field not in tunable:
            raise ConfigError(
                f"--grid {key}: not a tunable number of the strategy (it fixes the compiled structure: "
                f"one compile per value); sweepable: {', '.join('strategy.' + t for t in tunable)}"
            )
    cells = [dict(zip(grid, values)) for values in itertools.product(*grid.values())]
    exps = []
    for cell in cells:
        sets = [f"{k}={v}" for k, v in cell.items()] + [f"replications={seeds}"]
        exp = experiment.build(apply_overrides(raw, sets))
        if exp.strategy != base.strategy:  # pragma: no cover - a params field never changes structure
            raise ConfigError(f"--grid {', '.join(cell)}: changes the strategy's structure")
        exps.append(exp)
    return Sweep(grid, seeds, cells, exps)


def _cell_dir_name(i: int, cell: dict[str, str]) -> str:
    label = ",".join(f"{k.partition('.')[2]}={v}" for k, v in cell.items())
    safe = "".join(ch if ch.isalnum() or ch in "=.,-_" else "_" for ch in label)
    return f"cell{i:03d}-{safe}"


def _seed_keys(seed: int, seeds: int) -> jax.Array:
    """The keys ``experiment.run`` starts R replications from (one plain key for R = 1)."""
    key = jax.random.key(seed)
    return key[None] if seeds == 1 else jax.random.split(key, seeds)


def _stack(trees: list) -> Any:
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def run_sweep(
    sweep: Sweep,
    out_dir: str | Path,
    *,
    progress: Callable[[int, int], None] | None = None,
    sinks_for: Callable[[Path], list] | None = None,
) -> dict:
    """Run every cell x seed together (one compiled chunk); write the cells' run directories
    and the sweep's table and plot into ``out_dir``. Returns the sweep record (``sweep.json``).

    ``sinks_for(cell_dir)`` gives each cell its tracking sinks (:mod:`evojax_swarm.io.sinks`).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    first = sweep.experiments[0]
    cfg0, trainer, strategy = first.config, first.trainer, first.strategy
    n_cells, n_seeds = len(sweep.cells), sweep.seeds
    params = jax.tree.map(lambda x: jnp.repeat(x, n_seeds, axis=0),
                          _stack([e.trainer.params for e in sweep.experiments]))  # [C*S, ...]
    keys = jnp.concatenate([_seed_keys(cfg0["seed"], n_seeds)] * n_cells)

    def init_one(key, p):  # Trainer.init under given params: the same key split
        k_init, k_run = jax.random.split(key)
        zero = jnp.zeros((), jnp.int32)
        return TrainState(key=k_run, strategy_state=strategy.init(k_init, p), generation=zero,
                          evaluations=zero, episodes=zero)  # fmt: skip

    chunk_fn = jax.jit(jax.vmap(trainer._chunk, in_axes=(0, 0, None)))
    state = jax.jit(jax.vmap(init_one))(keys, params)

    cell_dirs = [out_dir / _cell_dir_name(i, cell) for i, cell in enumerate(sweep.cells)]
    logs, sinks = [], []
    for exp, cell_dir in zip(sweep.experiments, cell_dirs):
        cell_dir.mkdir(parents=True, exist_ok=True)
        (cell_dir / "config.toml").write_text(experiment.to_toml(exp.config))
        (cell_dir / "config.json").write_text(json.dumps(exp.config, indent=2) + "\n")
        log = metrics_io.MetricsLog(cell_dir / "metrics.jsonl")
        if log.path.exists():
            log.path.unlink()
        logs.append(log)
        sinks.append(sinks_for(cell_dir) if sinks_for is not None else [])
    eval_steps = np.zeros((n_cells, n_seeds))

    def cell_slice(tree, c):
        sl = slice(c * n_seeds, (c + 1) * n_seeds)
        return jax.tree.map(lambda x: x[sl] if n_seeds > 1 else x[sl][0], tree)

    t_start = time.perf_counter()
    total, done = cfg0["generations"], 0
    try:
        with open(out_dir / "timing.jsonl", "w") as timing:
            while done < total:
                n = min(cfg0["chunk"], total - done)
                t0 = time.perf_counter()
                state, metrics = chunk_fn(state, params, jnp.int32(n))
                metrics = {k: np.asarray(v)[:, :n] for k, v in jax.device_get(metrics).items()}
                seconds = time.perf_counter() - t0
                for c, exp in enumerate(sweep.experiments):
                    piece = cell_slice(metrics, c)
                    steps = experiment._eval_steps(exp, piece)
                    cumulative = eval_steps[c].reshape((n_seeds, 1) if n_seeds > 1 else (1,))[..., -1:] + np.cumsum(
                        steps, axis=-1)  # fmt: skip
                    piece["eval_steps"] = cumulative
                    eval_steps[c] = np.asarray(cumulative[..., -1], np.float64).reshape(n_seeds)
                    rows = experiment._rows(piece, n_seeds)
                    logs[c].append(rows)
                    for sink in sinks[c]:
                        sink.append(rows)
                done += n
                evals = n * strategy.evals_per_generation * n_cells * n_seeds
                timing.write(json.dumps({"generation": done, "seconds": seconds, "generations": n,
                                         "evals_per_s": evals / max(seconds, 1e-9)}) + "\n")  # fmt: skip
                if progress is not None:
                    progress(n, done)
    finally:
        for cell_sinks in sinks:
            close_sinks(cell_sinks)
    wall = time.perf_counter() - t_start

    table = []
    for c, (exp, cell_dir, cell) in enumerate(zip(sweep.experiments, cell_dirs, sweep.cells)):
        st = cell_slice(state, c)
        checkpoint.save(checkpoint.checkpoint_path(cell_dir / "checkpoints", done), st,
                        meta={"generation": done, "scenario": exp.config["name"],
                              "eval_steps": eval_steps[c].tolist()})  # fmt: skip
        theta, best_fitness = experiment._best_genomes(exp, st)
        np.save(cell_dir / "best_genome.npy", theta)
        best_fitness = np.atleast_1d(best_fitness)
        summary = {
            "scenario": exp.config["name"],
            "replications": n_seeds,
            "generations": done,
            "generations_planned": total,
            "complete": True,
            "stopped_by": None,
            "evaluations": int(np.max(np.asarray(st.evaluations))),
            "episodes": int(np.max(np.asarray(st.episodes))),
            "eval_steps": float(eval_steps[c].mean()),
            "best_fitness": float(np.max(best_fitness)),
        }
        (cell_dir / "best.json").write_text(json.dumps({**summary, "theta": theta.tolist()}, indent=2) + "\n")
        if exp.config["post"]["episodes"] > 0:
            summary["post_fitness_mean"] = experiment._post_evaluate(exp, st, cell_dir, best_fitness, done)
        (cell_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        rows = metrics_io.read_metrics(logs[c].path)
        plots.fitness_curve(rows, cell_dir / "fitness.png", title=f"{exp.config['name']} {cell_dir.name}")
        last = [r for r in rows if r["generation"] == done]
        table.append({
            "cell": c, "dir": cell_dir.name, **cell, "seeds": n_seeds,
            "best_fitness_mean": float(np.mean(best_fitness)), "best_fitness_std": float(np.std(best_fitness)),
            "best_fitness_min": float(np.min(best_fitness)), "best_fitness_max": float(np.max(best_fitness)),
            "last_mean_fitness": float(np.mean([_num(r["fitness_mean"]) for r in last])),
            "best_fitness_per_seed": best_fitness.tolist(),
            **({"post_fitness_mean": summary["post_fitness_mean"]} if "post_fitness_mean" in summary else {}),
        })  # fmt: skip

    with open(out_dir / "sweep.jsonl", "w") as f:
        for row in table:
            f.write(json.dumps(row) + "\n")
    keys_ = list(sweep.grid)
    headers = ["cell", *keys_, "best fitness (mean ± std over seeds)", "min", "max", "last generation's mean"]
    md = markdown_table(headers, [[r["cell"], *(r[k] for k in keys_),
                                   f"{r['best_fitness_mean']:.4g} ± {r['best_fitness_std']:.2g}",
                                   r["best_fitness_min"], r["best_fitness_max"], r["last_mean_fitness"]]
                                  for r in table])  # fmt: skip
    note = (f"{sweep.name}: {n_cells} cells x {n_seeds} seeds, {done} generations, "
            f"one compiled chunk ({chunk_fn._cache_size()} executable), {wall:.1f} s.")  # fmt: skip
    (out_dir / "sweep.md").write_text(md + "\n\n" + note + "\n")
    _plot(table, keys_, out_dir / "sweep.png", title=f"{sweep.name}: best fitness over {n_seeds} seeds")
    record = {"scenario": sweep.name, "grid": sweep.grid, "seeds": n_seeds, "cells": len(table),
              "generations": done, "wall_s": wall, "compiles": chunk_fn._cache_size(),
              "cell_dirs": [d.name for d in cell_dirs]}  # fmt: skip
    (out_dir / "sweep.json").write_text(json.dumps(record, indent=2) + "\n")
    return record


def _num(v) -> float:
    return float("nan") if v is None else float(v)


def _plot(table: list[dict], keys: list[str], path: Path, title: str) -> None:
    """Best fitness (mean ± std over seeds, every seed as a dot) against the cell."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    try:
        x = [float(r[keys[0]]) for r in table] if len(keys) == 1 else None
    except ValueError:
        x = None
    if x is None:
        x = list(range(len(table)))
        ax.set_xticks(x, [",".join(str(r[k]) for k in keys) for r in table], rotation=30, fontsize=7)
        ax.set_xlabel(", ".join(keys))
    else:
        ax.set_xlabel(keys[0])
    mean = [r["best_fitness_mean"] for r in table]
    std = [r["best_fitness_std"] for r in table]
    ax.errorbar(x, mean, yerr=std, fmt="o-", capsize=3, color="tab:blue", label="mean ± std")
    for xi, r in zip(x, table):
        ax.plot([xi] * len(r["best_fitness_per_seed"]), r["best_fitness_per_seed"], ".", color="k", alpha=0.3, ms=3)
    ax.set_ylabel("best fitness")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
