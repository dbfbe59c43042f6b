"""What the lecture's studies (seed 000) share: scenario keys as overrides, the final state
and population of a run directory, post-evaluation rows, and the study tables.

Not a study (it registers nothing). The protocols of Pugh et al. post-evaluate more than
a run's reported best on the task it evolved on, which the run loop's ``[post]`` does:
a heterogeneous team's best cloned on every robot, a distributed-PSO best alone on one
robot, every member of the final population. Those read the run directory
(``best_genome.npy``, the last checkpoint) and score genomes with
:func:`evojax_swarm.tasks.post_evaluate`, on the trials the run loop's ``[post]`` would
use (``key(seed + 1)``), so every genome of a study meets the same episodes.

The tables (``<stem>.jsonl``) keep the row format of the benchmark scripts these studies
replace (one row per condition: means and spreads over seeds), plus the per-seed lists
the claims are measured from, so a study's ``measure`` reads old committed tables and new
runs alike.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Iterable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import experiment
from evojax_swarm.io import checkpoint
from evojax_swarm.strategies.ga import GeneticStrategy
from evojax_swarm.strategies.noise_resistant_ga import NoiseResistantGA
from evojax_swarm.strategies.pso import PSO
from evojax_swarm.tasks import post_evaluate

__all__ = [
    "override",
    "keys_beyond",
    "read_run_config",
    "final_state",
    "final_population",
    "best_genomes",
    "post_key",
    "post_rows",
    "population_rows",
    "write_rows",
    "read_rows",
    "spread",
    "last_generation",
    "per_replication",
]


# -- scenario keys as overrides --------------------------------------------------------
def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(float(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, np.floating):
        return repr(float(value))
    raise TypeError(f"no TOML value for {value!r}")


def override(key: str, value: Any) -> str:
    """``key=value`` as ``--set`` takes it (the value in TOML)."""
    return f"{key}={_toml(value)}"


def keys_beyond(child: dict, base: dict, sections: Sequence[str] = ("task", "post")) -> tuple[str, ...]:
    """Overrides that turn the resolved scenario ``base`` into ``child`` in ``sections``
    (keys ``child`` sets to other values; a key ``child`` lacks is not removed)."""
    out = []
    for section in sections:
        mine, theirs = child.get(section, {}), base.get(section, {})
        for key, value in mine.items():
            if theirs.get(key) != value:
                out.append(override(f"{section}.{key}", value))
    return tuple(out)


# -- a run directory ---------------------------------------------------------------------
def read_run_config(run_dir: Path) -> dict:
    return json.loads((Path(run_dir) / "config.json").read_text())


def final_state(run_dir: Path):
    """The experiment of a run directory and its last checkpointed trainer state."""
    run_dir = Path(run_dir)
    exp = experiment.build(read_run_config(run_dir))
    key = jax.random.key(exp.seed)
    if exp.replications == 1:
        template = exp.trainer.init(key)
    else:
        template = exp.trainer.init_many(jax.random.split(key, exp.replications))
    path = checkpoint.latest(run_dir / "checkpoints")
    if path is None:
        raise FileNotFoundError(f"{run_dir}: no checkpoint")
    state, _ = checkpoint.load(path, template)
    return exp, state


def final_population(strategy, strategy_state) -> np.ndarray:
    """The final population, decoded: f32[(R,) pop, dim].

    GA: the population the next generation would evaluate; noise-resistant GA: its
    members (the survivors); PSO and noise-resistant PSO: the personal bests (what a
    particle remembers: Pugh et al.'s "average of the final population").
    """
    if isinstance(strategy, NoiseResistantGA):
        genomes = strategy_state.members
    elif isinstance(strategy, GeneticStrategy):
        genomes = strategy_state.population
    elif isinstance(strategy, PSO):
        return np.asarray(strategy_state.pbest_pos)
    else:
        raise TypeError(f"no final population defined for strategy {strategy.name!r}")
    return np.asarray(strategy.decode(genomes))


def best_genomes(run_dir: Path) -> np.ndarray:
    """Each replication's reported best: f32[R, dim]."""
    return np.atleast_2d(np.load(Path(run_dir) / "best_genome.npy"))


def post_key(config: dict) -> jax.Array:
    """The trials of the run loop's ``[post]``: ``key(post.seed)``, default ``key(seed + 1)``."""
    return jax.random.key(config.get("post", {}).get("seed", config["seed"] + 1))


def _py(x) -> float:
    return float(np.asarray(x))


def post_rows(task, thetas: np.ndarray, key: jax.Array, episodes: int, **extra) -> list[dict]:
    """Every genome of f32[R, dim] over ``episodes`` fresh episodes: one row per genome in the
    run loop's ``post.jsonl`` format (``post_fitness_mean``, ``post_fitness``, ``post_<component>``)."""
    fitness, components = jax.device_get(post_evaluate(task, jnp.asarray(thetas), key, episodes))
    rows = []
    for r in range(np.shape(thetas)[0]):
        rows.append({"replication": r, **extra, "episodes": episodes,
                     "post_fitness_mean": _py(np.mean(fitness[r])), "post_fitness_std": _py(np.std(fitness[r])),
                     "post_fitness": np.asarray(fitness[r]).tolist(),
                     **{f"post_{k}": _py(np.mean(v[r])) for k, v in components.items()}})  # fmt: skip
    return rows


def population_rows(task, population: np.ndarray, key: jax.Array, episodes: int) -> list[dict]:
    """Every member of f32[R, pop, dim] over ``episodes`` episodes: one row per replication with
    each member's mean fitness and components (``members_fitness``, ``members_<component>``) and
    their average over the members (``population_post_mean``, ``population_<component>``)."""
    n_rep, pop, dim = population.shape
    fitness, components = jax.device_get(post_evaluate(task, jnp.asarray(population.reshape(-1, dim)), key,
                                                       episodes))  # fmt: skip
    member_fit = np.mean(fitness, axis=1).reshape(n_rep, pop)
    member_comp = {k: np.mean(v, axis=1).reshape(n_rep, pop) for k, v in components.items()}
    rows = []
    for r in range(n_rep):
        rows.append({"replication": r, "episodes": episodes, "members": pop,
                     "population_post_mean": _py(member_fit[r].mean()),
                     **{f"population_{k}": _py(v[r].mean()) for k, v in member_comp.items()},
                     "members_fitness": member_fit[r].tolist(),
                     **{f"members_{k}": v[r].tolist() for k, v in member_comp.items()}})  # fmt: skip
    return rows


# -- tables -----------------------------------------------------------------------------
def write_rows(path: Path, rows: Iterable[dict]) -> Path:
    path = Path(path)
    with open(path, "w") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
    return path


def read_rows(path: Path) -> list[dict]:
    path = Path(path)
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def spread(values: Sequence[float]) -> dict[str, float]:
    """mean, std (over seeds, ddof 0 as the old tables) and median."""
    v = np.asarray(values, np.float64)
    return {"mean": float(v.mean()), "std": float(v.std()), "median": float(np.median(v))}


def _metric(value) -> float:
    if value is None:
        return math.nan
    if isinstance(value, str):
        return float(value)  # "inf" / "-inf"
    return float(value)


def last_generation(metrics: list[dict], field: str) -> np.ndarray:
    """``field`` at each replication's last generation in ``metrics.jsonl`` rows: f64[R]."""
    last: dict[int, tuple[int, float]] = {}
    for row in metrics:
        r = int(row.get("replication", 0))
        g = int(row["generation"])
        if r not in last or g >= last[r][0]:
            last[r] = (g, _metric(row.get(field)))
    return np.asarray([last[r][1] for r in sorted(last)], np.float64)


def per_replication(metrics: list[dict], field: str) -> np.ndarray:
    """``field`` over generations for every replication: f64[R, generations]."""
    by: dict[int, list[tuple[int, float]]] = {}
    for row in metrics:
        by.setdefault(int(row.get("replication", 0)), []).append((int(row["generation"]), _metric(row.get(field))))
    return np.asarray([[v for _, v in sorted(by[r])] for r in sorted(by)], np.float64)
