"""Reproduction of Baldassarre et al. 2006 (seed 001): evolution, post-evaluation, generalization.

Three steps, each writing JSON lines, a markdown table with the paper's numbers
beside ours, and a PNG (``python benchmarks/swarmbot_reproduction.py {evolve,
posteval,generalize,all}``):

``evolve``
    ``scenarios/coordinated_motion.toml`` (the paper's GA: 100 genotypes, the 20 best
    x 5 offspring, 10-bit weights in [-10, 10], 3% bit replacement, 5 trials of 150
    cycles, 100 generations), ``n_replications`` independent runs *together*
    (:meth:`~evojax_swarm.Trainer.run_many`: the replications are one more ``vmap``
    axis of one compiled chunk of generations), saved after every chunk.
``posteval``
    §III-A: "the best neural controller of the last generation of each evolutionary
    run" tested for 100 trials; the paper reports 0.81-0.91 of the theoretical
    maximum. We take each run's best-ever genome (the GA keeps it; its 5-trial
    fitness is as lucky as the paper's last-generation best).
``generalize``
    §IV (Tables I-V, simulation columns, and Table VI): the best of the post-evaluated
    controllers, with the turret's rotational limit and the front inversion, 20
    trials of 25 s (250 cycles) in each condition: line 4, line 6, square 4, star 8,
    line 4 semi-rigid, square 4 + object, and line 4 without the limit (Fig. 10's
    "no limit" bar). Semi-rigid links pivot on the gripping point by at most
    ``SEMIRIGID_PIVOT_DEG`` (10 degrees) either way: the paper gives no angle, only a
    "slightly opened" gripper and a 4% drop from the rigid line in simulation, which
    10 degrees reproduces (``results/swarmbot/semirigid_sweep.jsonl``: 5 degrees reads
    as rigid, the free pivot loses 28%). Per condition: average distance (cm), std, std. error, ratio
    with the theoretical maximum (the distance one s-bot covers at full speed in
    25 s: 184.5 cm), rotational equilibria, trials not coordinated, and the time to
    converge to one direction of motion.

Measures the paper leaves to the eye, defined here:

- *direction of motion* of an s-bot: its chassis' forward axis, reversed while it
  uses its second front (after a front inversion);
- *converged* at time t: from t to the end of the trial every s-bot's direction is
  within ``CONVERGED_DEG`` (15 degrees) of their circular mean; the convergence time
  is the first such t (the paper read it off plots like Fig. 8, for real s-bots);
- *rotational equilibrium*: over the last 10 s the formation turns by more than half
  a turn about its centre while the centre covers less than 20% of the distance
  an s-bot at full speed would (the s-bots "move around the center of mass").
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import time
from pathlib import Path
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import experiment as exp_lib
from evojax_swarm.experiments import common
from evojax_swarm.io import checkpoint
from evojax_swarm.physics.mjx.formations import SEMIRIGID_PIVOT_DEG  # semi-rigid links (180: free pivot)
from evojax_swarm.tasks.rollout import rollout
from evojax_swarm.tasks import post_evaluate

Array = jax.Array

__all__ = [
    "CONDITIONS",
    "PAPER_TABLES",
    "PAPER_POSTEVAL",
    "evolve",
    "generalize",
    "trial_measures",
    "converged_time",
]

CONVERGED_DEG = 15.0
EQUILIBRIUM_WINDOW_S = 10.0

#: generalization conditions (§IV): task fields; every one with the rotational limit
#: and the front inversion, except "line 4, no limit"
CONDITIONS: dict[str, dict] = {
    "line 4": {"formation": "line", "n_agents": 4, "links": "rigid", "rotation_limit": True},
    "line 4, no limit": {"formation": "line", "n_agents": 4, "links": "rigid", "rotation_limit": False},
    "line 6": {"formation": "line", "n_agents": 6, "links": "rigid", "rotation_limit": True},
    "square 4": {"formation": "square", "n_agents": 4, "links": "rigid", "rotation_limit": True},
    "star 8": {"formation": "star", "n_agents": 8, "links": "rigid", "rotation_limit": True},
    "line 4, semi-rigid": {"formation": "line", "n_agents": 4, "links": "semirigid", "rotation_limit": True,
                           "pivot_range": SEMIRIGID_PIVOT_DEG},
    "square 4, + object": {"formation": "object", "n_agents": 4, "links": "rigid", "rotation_limit": True},
}

#: Tables I-V, simulation columns (20 trials of 25 s): avg (cm), std, se, ratio, rotational equilibria
PAPER_TABLES: dict[str, dict] = {
    "line 4": {"table": "I", "avg_cm": 156.96, "std_cm": 28.39, "se_cm": 6.35, "ratio": 0.85, "rot_eq": 0},
    "line 6": {"table": "II", "avg_cm": 141.03, "std_cm": 39.36, "se_cm": 8.80, "ratio": 0.76, "rot_eq": 0},
    "square 4": {"table": "III", "avg_cm": 136.02, "std_cm": 65.44, "se_cm": 14.63, "ratio": 0.74, "rot_eq": 4},
    "star 8": {"table": "III", "avg_cm": 131.05, "std_cm": 64.96, "se_cm": 14.53, "ratio": 0.71, "rot_eq": 4},
    "line 4, semi-rigid": {"table": "IV", "avg_cm": 150.57, "std_cm": 27.87, "se_cm": 6.23, "ratio": 0.81, "rot_eq": 0},
    "square 4, + object": {"table": "V", "avg_cm": 105.34, "std_cm": 80.72, "se_cm": 18.05, "ratio": 0.57, "rot_eq": 8},
}

#: Table VI: convergence time of the *real* s-bots (s), mean / std / se over 20 trials
PAPER_CONVERGENCE: dict[str, tuple[float, float, float]] = {
    "square 4": (5.75, 3.38, 0.76),
    "line 4, semi-rigid": (5.60, 3.17, 0.71),
    "line 4": (6.40, 2.37, 0.53),
    "line 6": (7.57, 3.66, 0.82),
    "star 8": (9.70, 3.28, 0.73),
}

#: post-evaluation over 100 trials, range of the best controllers' means: seed 001 §III-A
#: (30 runs, fraction of the maximum distance) and seed 002 Table 1 (10 runs, F_e)
PAPER_POSTEVAL = {
    "coordinated_motion": (0.81, 0.91, "30 controllers, §III-A"),
    "hole_avoidance": (0.5835, 0.6866, "10 controllers, Table 1"),
}


# -- evolution ---------------------------------------------------------------------
def load(scenario: str = "coordinated_motion", overrides: Sequence[str] = ()) -> exp_lib.Experiment:
    raw = exp_lib.apply_overrides(exp_lib.load_scenario(scenario), list(overrides))
    return exp_lib.build(raw)


def evolve(
    out_dir,
    n_replications: int = 3,
    scenario: str = "coordinated_motion",
    overrides: Sequence[str] = (),
    budget_s: float | None = None,
    progress: Callable[[str], None] = print,
    resume: bool = False,
) -> dict:
    """``n_replications`` evolutions run together; saved after every chunk of generations.

    Writes ``evolution.jsonl`` (one line per replication and generation),
    ``evolution_timing.json``, ``best_genomes.npy`` [n_replications, dim],
    ``state.npz`` (the trainer states) and ``evolution.png``. ``budget_s`` stops after
    the chunk that crosses it (what ran is kept and said); ``resume`` goes on from
    ``state.npz``, so an evolution can span several device sessions.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ex = load(scenario, overrides)
    trainer, n_gen = ex.trainer, ex.config["generations"]
    keys = jax.random.split(jax.random.key(ex.seed), n_replications)
    t0 = time.perf_counter()
    states = jax.block_until_ready(trainer.init_many(keys))
    pieces, chunk_times = [], []
    done = 0
    state_path = out / "state.npz"
    if resume and state_path.exists():
        try:
            states, meta = checkpoint.load(state_path, states)
        except checkpoint.CheckpointError as e:
            raise ValueError(f"resume: {e} (other --replications, scenario or overrides?)") from None
        done = int(meta["generation"])
        pieces = [_read_history(out / "evolution.jsonl", n_replications, done)]
        progress(f"evolve: resuming from generation {done} ({state_path})")
    while done < n_gen:
        n = min(trainer.chunk, n_gen - done)
        t = time.perf_counter()
        states, piece = trainer.run_many(states, n)
        chunk_times.append((n, time.perf_counter() - t))
        pieces.append(piece)
        done += n
        history = {k: np.concatenate([p[k] for p in pieces], axis=1) for k in pieces[0]}
        best = np.asarray(states.strategy_state.best_theta)
        np.save(out / "best_genomes.npy", best)
        _write_history(out / "evolution.jsonl", history)
        checkpoint.save(state_path, states, {"generation": done, "scenario": scenario})
        elapsed = time.perf_counter() - t0
        progress(
            f"evolve: generation {done}/{n_gen}, {n_replications} replications, best so far "
            f"{np.round(history['best_so_far'][:, -1], 3).tolist()[:8]}, {elapsed:.0f} s"
        )
        if budget_s is not None and elapsed > budget_s and done < n_gen:
            progress(f"evolve: wall-clock budget {budget_s} s spent after {done} generations; stopping")
            break
    if not chunk_times:
        progress(f"evolve: all {n_gen} generations were already done ({state_path})")
        return {"timing": None, "best_genomes": str(out / "best_genomes.npy")}
    # The first chunk compiles; the steady cost per generation comes from the others.
    steady = [(n, s) for n, s in chunk_times[1:]] or chunk_times
    per_gen = sum(s for _, s in steady) / sum(n for n, _ in steady)
    compile_s = max(chunk_times[0][1] - chunk_times[0][0] * per_gen, 0.0)
    env_steps = ex.trainer.n_teams * ex.trainer.n_trials * ex.task.n_steps * ex.task.n_substeps
    timing = {
        "device": common.device_label(),
        "n_replications": n_replications,
        "generations": done,
        "generations_planned": n_gen,
        "wall_s": time.perf_counter() - t0,
        "compile_s_estimate": compile_s,
        "xla_cache": jax.config.jax_compilation_cache_dir or None,  # a warm cache shortens the first chunk
        "s_per_generation_all_replications": per_gen,
        "env_steps_per_s": env_steps * n_replications / per_gen,
        "projected_100_generations_s": compile_s + 100 * per_gen,
        "command": f"python benchmarks/swarmbot_reproduction.py evolve --scenario {scenario} --replications {n_replications}",
    }
    (out / "evolution_timing.json").write_text(json.dumps(timing, indent=1) + "\n")
    _plot_evolution(out / "evolution.png", history, n_replications, timing["device"], scenario)
    progress(f"evolve: {json.dumps(timing)}")
    return {"timing": timing, "best_genomes": str(out / "best_genomes.npy")}


def _read_history(path: Path, n_rep: int, n_gen: int) -> dict:
    """The first ``n_gen`` generations of ``evolution.jsonl`` as ``{metric: [n_rep, n_gen]}``."""
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    rows = [r for r in rows if r["generation"] <= n_gen]
    if len(rows) != n_rep * n_gen:
        raise ValueError(f"resume: {path} has {len(rows)} rows up to generation {n_gen}, expected {n_rep * n_gen}")
    rows.sort(key=lambda r: (r["replication"], r["generation"]))
    keys = [k for k in rows[0] if k != "replication"]
    return {k: np.asarray([r[k] for r in rows]).reshape(n_rep, n_gen) for k in keys}


def _write_history(path: Path, history: dict) -> None:
    n_rep, n_gen = history["generation"].shape
    with open(path, "w") as f:
        for r in range(n_rep):
            for g in range(n_gen):
                rec = {"replication": r}
                rec.update({k: float(v[r, g]) if v.dtype.kind == "f" else int(v[r, g]) for k, v in history.items()})
                f.write(json.dumps(rec) + "\n")


FITNESS_LABELS = {"coordinated_motion": "fitness (fraction of D_M)", "hole_avoidance": "fitness, (F_e1 + F_e2) / 2"}


def _plot_evolution(path: Path, history: dict, n_rep: int, device: str, scenario: str = "coordinated_motion") -> None:
    fig, axes = common.figure(1, 6.0, 4.2)
    ax = axes[0]
    gens = history["generation"][0]
    for name, colour in (("fitness_best", "tab:blue"), ("fitness_mean", "tab:orange")):
        v = history[name]
        m = v.mean(axis=0)
        ax.plot(gens, m, color=colour, label=f"{name.split('_')[1]} of the population (mean of {n_rep} runs)")
        ax.fill_between(gens, v.min(axis=0), v.max(axis=0), color=colour, alpha=0.2)
    ax.set_xlabel("generation")
    ax.set_ylabel(FITNESS_LABELS.get(Path(scenario).stem, "fitness"))
    ax.set_ylim(0, 1)
    ax.set_title(f"{scenario}, {history['generation'].shape[1]} generations ({device})", fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


# -- post-evaluation ----------------------------------------------------------------
def posteval(out_dir, n_trials: int = 100, scenario: str = "coordinated_motion", overrides=(), progress=print,
             tag: str = "") -> dict:
    """Post-evaluate ``best_genomes.npy`` of :func:`evolve`; write ``posteval.{jsonl,md,png}``
    (``posteval_<tag>.*`` with a ``tag``, e.g. the genomes rescored under other overrides)."""
    out = Path(out_dir)
    thetas = np.load(out / "best_genomes.npy")
    ex = load(scenario, overrides)
    t = time.perf_counter()
    batch = max(1, 300 // len(thetas)) if jax.default_backend() == "cpu" else None  # ~300 worlds at once on a CPU
    fitness, components = jax.device_get(post_evaluate(ex.task, thetas, jax.random.key(1), n_trials, batch))
    wall = time.perf_counter() - t
    means = fitness.mean(axis=1)
    records = [
        {"replication": i, "mean": float(means[i]), "std": float(fitness[i].std()), "min": float(fitness[i].min()),
         "components": {name: float(c[i].mean()) for name, c in components.items()},
         "n_trials": n_trials, "device": common.device_label(), "overrides": list(overrides)}
        for i in range(len(means))
    ]
    rows = [[r["replication"], r["mean"], r["std"], r["min"], *r["components"].values()] for r in records]
    table = common.markdown_table(["replication", "mean fitness", "std", "worst trial", *components], rows)
    lo, hi, which = PAPER_POSTEVAL.get(Path(scenario).stem, (math.nan, math.nan, "no paper value"))
    notes = (
        f"{scenario}: {len(means)} best controllers, each over {n_trials} trials of {ex.task.n_steps} cycles: means in "
        f"[{means.min():.3f}, {means.max():.3f}] (paper, {which}: [{lo}, {hi}]). "
        f"{wall:.0f} s on {common.device_label()}."
    )
    fig, axes = common.figure(1, 6.0, 4.0)
    ax = axes[0]
    ax.boxplot(list(fitness), showfliers=True)
    ax.axhspan(lo, hi, color="tab:green", alpha=0.15, label=f"paper: range of the means ({which})")
    ax.set_xlabel("replication")
    ax.set_ylabel(f"fitness over {n_trials} trials")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8)
    fig.tight_layout()
    # a tagged post-evaluation (the same genomes rescored, say) writes posteval_<tag>.* and
    # leaves the plain files and best_controller.npy as they are
    stem = f"posteval_{re.sub(r'[^A-Za-z0-9]+', '_', tag)}" if tag else "posteval"
    paths = common.write_results(out, stem, records, table, fig, notes)
    np.save(out / f"{stem}_fitness.npy", fitness)
    best = int(np.argmax(means))
    if not tag:
        np.save(out / "best_controller.npy", thetas[best])
    progress(f"posteval: best controller is replication {best} ({means[best]:.3f})")
    return {"paths": paths, "means": means, "best": best}


# -- generalization -------------------------------------------------------------------
def _yaw(quat: Array) -> Array:
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    return jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _recorder(task):
    sw = task.swarm
    chassis, turret = jnp.asarray(sw.chassis_body), jnp.asarray(sw.turret_body)

    def record(world):
        heading = _yaw(world.data.xquat[chassis]) + jnp.where(world.front < 0, math.pi, 0.0)
        return {"heading": heading, "turret_xy": world.data.xpos[turret, :2], "centre": task._centre(world.data.qpos)}

    return record


def record_trials(task, theta: np.ndarray, n_trials: int, seed: int = 2):
    """Fitness f32[n_trials] and per-cycle records (heading [T, n], turret_xy [T, n, 2], centre [T, 2])."""
    keys = jax.random.split(jax.random.key(seed), n_trials)
    record = _recorder(task)

    @jax.jit
    def run(keys, th):
        def one(k):
            fit, comps, traj = rollout(task, k, th[None], record_every=1, record=record)
            return fit[0], comps, traj

        return jax.vmap(one)(keys)

    fitness, comps, traj = run(keys, jnp.asarray(theta, jnp.float32))
    return np.asarray(fitness), jax.tree.map(np.asarray, comps), jax.tree.map(np.asarray, traj)


def converged_time(heading: np.ndarray, dt: float, tol_deg: float = CONVERGED_DEG) -> float:
    """First time from which every direction stays within ``tol_deg`` of the circular mean (nan if never)."""
    mean = np.angle(np.exp(1j * heading).mean(axis=-1))
    dev = np.abs(np.angle(np.exp(1j * (heading - mean[..., None])))).max(axis=-1)
    ok = dev <= math.radians(tol_deg)
    if not ok[-1]:
        return float("nan")
    bad = np.nonzero(~ok)[0]
    first = 0 if bad.size == 0 else bad[-1] + 1
    return (first + 1) * dt  # record k is the state after k + 1 cycles


def rotational_equilibrium(turret_xy: np.ndarray, centre: np.ndarray, dt: float, full_speed: float) -> bool:
    """Over the last ``EQUILIBRIUM_WINDOW_S`` the formation turns > half a turn, the centre creeps (< 20%)."""
    k = min(max(int(round(EQUILIBRIUM_WINDOW_S / dt)), 2), len(centre))
    rel = turret_xy[-k:] - centre[-k:, None, :]
    radius = np.linalg.norm(rel, axis=-1)
    angle = np.unwrap(np.arctan2(rel[..., 1], rel[..., 0]), axis=0)
    far = radius[0] > 0.02  # an s-bot on the centre has no angle
    if not far.any():
        return False
    turned = np.abs(angle[-1, far] - angle[0, far]).mean()
    moved = np.linalg.norm(centre[-1] - centre[-k])
    return bool(turned > math.pi and moved < 0.2 * full_speed * (k - 1) * dt)


def trial_measures(task, fitness, comps, traj) -> list[dict]:
    dt, full = task.control_dt, task.max_wheel_speed * task.geometry.wheel_radius
    out = []
    for i in range(len(fitness)):
        out.append(
            {
                "distance_cm": float(comps["distance"][i][0] * 100.0),
                "fitness": float(fitness[i]),
                "convergence_s": converged_time(traj["heading"][i], dt),
                "rotational_equilibrium": rotational_equilibrium(traj["turret_xy"][i], traj["centre"][i], dt, full),
                "inversions": float(comps["inversions"][i][0]),
            }
        )
    return out


def generalize(
    out_dir,
    theta: np.ndarray | None = None,
    n_trials: int = 20,
    n_steps: int = 250,
    conditions: Sequence[str] | None = None,
    scenario: str = "coordinated_motion",
    overrides=(),
    progress=print,
) -> dict:
    """§IV tests of one controller (default: ``best_controller.npy`` of :func:`posteval`)."""
    out = Path(out_dir)
    if theta is None:
        theta = np.load(out / "best_controller.npy")
    base = load(scenario, overrides).task
    names = list(conditions or CONDITIONS)
    records, per_trial, examples = [], [], {}
    for name in names:
        if name not in CONDITIONS:
            raise KeyError(f"unknown condition {name!r} (known: {', '.join(CONDITIONS)})")
        task = dataclasses.replace(base, n_steps=n_steps, **CONDITIONS[name])
        t = time.perf_counter()
        fitness, comps, traj = record_trials(task, theta, n_trials)
        wall = time.perf_counter() - t
        trials = trial_measures(task, fitness, comps, traj)
        d = np.array([r["distance_cm"] for r in trials])
        conv = np.array([r["convergence_s"] for r in trials])
        max_cm = task.max_distance * 100.0
        conv_ok = conv[np.isfinite(conv)]
        rec = {
            "condition": name,
            "n_trials": n_trials,
            "seconds": n_steps * task.control_dt,
            "avg_cm": float(d.mean()),
            "std_cm": float(d.std(ddof=1)) if len(d) > 1 else 0.0,
            "se_cm": float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else 0.0,
            "ratio": float(d.mean() / max_cm),
            "max_cm": max_cm,
            "rot_eq": int(sum(r["rotational_equilibrium"] for r in trials)),
            "not_converged": int(np.sum(~np.isfinite(conv))),
            "convergence_s": float(conv_ok.mean()) if conv_ok.size else float("nan"),
            "convergence_std": float(conv_ok.std(ddof=1)) if conv_ok.size > 1 else float("nan"),
            "convergence_se": float(conv_ok.std(ddof=1) / math.sqrt(conv_ok.size)) if conv_ok.size > 1 else float("nan"),
            "inversions_per_trial": float(np.mean([r["inversions"] for r in trials])),
            "wall_s": wall,
            "device": common.device_label(),
        }
        records.append(rec)
        per_trial += [{"condition": name, "trial": i, **r} for i, r in enumerate(trials)]
        examples[name] = (task, traj["turret_xy"][0], traj["centre"][0])
        progress(f"generalize: {name}: {rec['avg_cm']:.1f} cm (ratio {rec['ratio']:.2f}), rot. eq. {rec['rot_eq']}, {wall:.0f} s")
    rows = []
    for r in records:
        p = PAPER_TABLES.get(r["condition"], {})
        pc = PAPER_CONVERGENCE.get(r["condition"], (math.nan,) * 3)
        rows.append([
            r["condition"], p.get("table", "–"),
            r["avg_cm"], p.get("avg_cm", math.nan), r["std_cm"], p.get("std_cm", math.nan),
            r["ratio"], p.get("ratio", math.nan), r["rot_eq"], p.get("rot_eq", "–"), r["not_converged"],
            r["convergence_s"], pc[0],
        ])
    table = common.markdown_table(
        ["condition", "table", "avg cm", "paper", "std cm", "paper", "ratio", "paper", "rot. eq.", "paper",
         "not conv.", "conv. s", "paper (real)"],
        rows,
    )
    notes = (
        f"{n_trials} trials of {n_steps} cycles ({n_steps / 10:.0f} s) per condition; the paper's simulation "
        "columns of Tables I-V; Table VI's convergence times are of the real s-bots (the paper gives none "
        f"for simulation). Converged: every direction of motion within {CONVERGED_DEG:.0f} deg of the mean "
        "until the end; rotational equilibrium: the formation turns > 180 deg about its centre in the last "
        "10 s while the centre covers < 20% of full speed."
    )
    fig = _plot_generalization(records, examples)
    paths = common.write_results(out, "generalization", records, table, fig, notes)
    with open(out / "generalization_trials.jsonl", "w") as f:
        for r in per_trial:
            f.write(json.dumps(common._plain(r)) + "\n")
    return {"paths": paths, "records": records}


def _plot_generalization(records, examples):
    import matplotlib.pyplot as plt

    n = len(records)
    n_cols = min(n + 1, 4)
    n_rows = -(-(n + 1) // n_cols)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(3.4 * n_cols, 3.4 * n_rows), squeeze=False)
    axes = axes.ravel()
    for ax in axes[n + 1 :]:
        ax.set_visible(False)
    ax = axes[0]
    names = [r["condition"] for r in records]
    x = np.arange(n)
    ax.bar(x - 0.2, [r["avg_cm"] for r in records], 0.4, yerr=[r["se_cm"] for r in records], label="ours")
    paper = [PAPER_TABLES.get(nm, {}).get("avg_cm", np.nan) for nm in names]
    paper_se = [PAPER_TABLES.get(nm, {}).get("se_cm", np.nan) for nm in names]
    ax.bar(x + 0.2, paper, 0.4, yerr=paper_se, color="0.6", label="paper (sim.)")
    ax.set_xticks(x, names, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("distance in 25 s (cm)")
    ax.legend(fontsize=7)
    for ax, (name, (task, xy, centre)) in zip(axes[1:], examples.items()):
        r = task.geometry.turret_radius
        for i in range(xy.shape[1]):
            ax.plot(xy[:, i, 0], xy[:, i, 1], lw=0.8)
            ax.add_patch(plt.Circle(xy[-1, i], r, color="0.5", alpha=0.6))
        ax.plot(centre[:, 0], centre[:, 1], "k--", lw=0.6)
        ax.set_aspect("equal")
        ax.set_title(name, fontsize=8)
        ax.tick_params(labelsize=6)
    fig.tight_layout()
    return fig
