"""Study of seed 001: Baldassarre, Trianni, Bonani, Mondada, Dorigo & Nolfi 2006,
"Self-organized coordinated motion in groups of physically connected robots", IEEE TSMC-B.

Three steps, each resumable, into one study run directory:

evolution (§II-C)
    ``scenarios/coordinated_motion.toml`` through the one run loop (``evolution/``): the
    paper's GA (100 genotypes, the 20 best x 5 offspring, 10-bit weights in [-10, 10],
    3% bit replacement, no crossover), 5 trials of 150 cycles of 100 ms, 100
    generations, 4 s-bots in a line without the turret's rotational limit;
    30 replications ("replicated 30 times") run together.
post-evaluation (§III-A)
    "the best neural controller of the last generation of each evolutionary run" tested
    for 100 trials: the scenario's ``[post]`` (episodes = 100, genome = "last": the best
    of the last generation), run by the run loop at the end of the evolution into
    ``evolution/post.jsonl`` (the committed run, made before "last" existed, post-evaluated
    each run's best-ever genome); the trials come from the seed + 1, never seen in
    evolution, the same trials for every genome. ``posteval.{md,png}`` show them beside the paper's range.
generalization (§IV: Tables I-V, simulation columns; Fig. 10's "no limit"; Table VI)
    the best post-evaluated controller (``best_controller.npy``) with the turret's
    rotational limit and the front inversion, 20 trials of 25 s (250 cycles) in each
    condition of ``scenarios/coordinated_motion_generalization.toml``: line 4, line 6,
    square 4, star 8, line 4 semi-rigid, square 4 + object, and line 4 without the limit.
    Writes ``generalization.{jsonl,md,png}`` (one line per condition) and
    ``generalization_trials.jsonl`` (one line per trial). Then the sensitivity of Table
    IV to the pivot range of the semi-rigid links, which the paper does not give:
    ``semirigid_sweep.{jsonl,png}``, the same trials for every range.

Measures the paper leaves to the eye, defined here:

- *distance*: of the s-bots' centre of mass from its start, after 25 s (the paper's
  "performance", cm); the theoretical maximum is one s-bot at full speed, w_M r_w 25 s;
- *direction of motion* of an s-bot: its chassis' forward axis, reversed while it uses
  its second front (after a front inversion);
- *converged* at time t: from t to the end of the trial every s-bot's direction is
  within ``CONVERGED_DEG`` (15 degrees) of their circular mean; the convergence time is
  the first such t (the paper read it off plots like Fig. 8, for real s-bots). A trial
  that never converges is "not converged": Table I's "partial coordination";
- *rotational equilibrium*: over the last ``EQUILIBRIUM_WINDOW_S`` (10 s) the formation
  turns by more than half a turn about its centre while the centre covers less than 20%
  of the distance an s-bot at full speed would (the s-bots "move around the center of
  mass").

Claims and how they are tested: a table's average distance is an interval claim on the
20 trials' mean against the paper's mean +- its printed standard error; counts out of 20
(rotational equilibria, partial coordination) are fractions of trials; Table VI's
convergence times are the *real* s-bots' (the paper gives none for simulation; it says
simulation confirms the trend), tested against our simulated s-bots' as printed, and its
qualitative statement ("a higher number of assembled s-bots take longer to coordinate")
as a ratio > 1. Assumed parameters (the paper gives none): the semi-rigid pivot range
(:data:`evojax_swarm.physics.mjx.formations.SEMIRIGID_PIVOT_DEG`, mapped by the sweep),
and the object's mass and friction (:mod:`evojax_swarm.physics.mjx.formations`). The
pivot range was chosen, before this study, to give Table IV's 4% drop from the rigid
line: that claim is therefore no independent test, and its fidelity row says so.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import experiment as experiment_lib
from evojax_swarm.config import ConfigError
from evojax_swarm.io.report import device_label, markdown_table
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, command_line, register_study
from evojax_swarm.studies.runner import load_study_scenario, run_scenario
from evojax_swarm.studies.swarmbot_common import (
    EVOLUTION,
    canvas,
    conditions_to_run,
    figure,
    read_jsonl,
    read_post,
    write_jsonl,
    write_posteval_table,
)
from evojax_swarm.tasks.rollout import rollout

Array = jax.Array

__all__ = [
    "STUDY",
    "CLAIMS",
    "run",
    "measure",
    "generalize",
    "semirigid_sweep",
    "record_trials",
    "trial_measures",
    "converged_time",
    "rotational_equilibrium",
    "CONVERGED_DEG",
    "EQUILIBRIUM_WINDOW_S",
]

SCENARIO = "coordinated_motion"
GENERALIZATION = "coordinated_motion_generalization"
CONVERGED_DEG = 15.0
EQUILIBRIUM_WINDOW_S = 10.0

# -- the claims (the paper's numbers as printed) -------------------------------------------
_DISTANCE_Q = "distance of the centre of mass after 25 s (cm), best controller, per trial"
_COUNT_Q = "fraction of the 20 trials"
_CONV_Q = "time to converge to one direction of motion (s), simulated s-bots, converged trials"


def _distance(cid: str, table: str, condition: str, avg: float, std: float, se: float, ratio: float) -> Claim:
    return Claim(id=f"001.{cid}", source=f"Table {table}, simulation", quantity=_DISTANCE_Q,
                 statement=f"{condition}: {avg} cm in 25 s (std {std}, s.e. {se}; {ratio} of the theoretical "
                           f"maximum); range: mean +- s.e.",
                 paper=avg, paper_range=(round(avg - se, 2), round(avg + se, 2)))  # fmt: skip


def _count(cid: str, table: str, condition: str, row: str, count: int) -> Claim:
    return Claim(id=f"001.{cid}", source=f"Table {table}, simulation", quantity=f"{_COUNT_Q}: {row.lower()}",
                 statement=f"{condition}: {row} in {count} of 20 trials", paper=count / 20)  # fmt: skip


def _convergence(cid: str, condition: str, mean: float, std: float, se: float) -> Claim:
    return Claim(id=f"001.{cid}", source="Table VI (real s-bots)", quantity=_CONV_Q,
                 statement=f"{condition}, real s-bots: {mean} s to converge (std {std}, s.e. {se}); "
                           f"range: mean +- s.e.",
                 paper=mean, paper_range=(round(mean - se, 2), round(mean + se, 2)))  # fmt: skip


#: (claim, what is measured, generalization condition)
_MEASURED: tuple[tuple[Claim, str, str | None], ...] = (
    (Claim(id="001.posteval", source="§III-A",
           statement="the best controller of each of the 30 runs, tested for 100 trials: performance in [0.81, 0.91] "
                     "of the theoretical maximum",
           quantity="mean fitness over 100 trials (fraction of D_M), per replication's best genome",
           paper_range=(0.81, 0.91)), "posteval", None),  # fmt: skip
    (_distance("tableI_line4", "I", "line 4, rigid links, flat terrain", 156.96, 28.39, 6.35, 0.85), "distance",
     "line 4"),
    (_count("tableI_line4_partial", "I", "line 4, rigid links", "Partial coord.", 0), "not_converged", "line 4"),
    (_count("tableII_line4_roteq", "II", "line 4, rigid links", "Rot. equil.", 0), "rot_eq", "line 4"),
    (_distance("tableII_line6", "II", "line 6, rigid links", 141.03, 39.36, 8.80, 0.76), "distance", "line 6"),
    (_count("tableII_line6_roteq", "II", "line 6, rigid links", "Rot. equil.", 0), "rot_eq", "line 6"),
    (_distance("tableIII_square4", "III", "square 4, rigid links", 136.02, 65.44, 14.63, 0.74), "distance",
     "square 4"),
    (_count("tableIII_square4_roteq", "III", "square 4, rigid links", "Rot. equil.", 4), "rot_eq", "square 4"),
    (_distance("tableIII_star8", "III", "star 8, rigid links", 131.05, 64.96, 14.53, 0.71), "distance", "star 8"),
    (_count("tableIII_star8_roteq", "III", "star 8, rigid links", "Rot. equil.", 4), "rot_eq", "star 8"),
    (_distance("tableIV_semirigid", "IV", "line 4, semi-rigid links", 150.57, 27.87, 6.23, 0.81), "distance",
     "line 4, semi-rigid"),
    (_count("tableIV_semirigid_roteq", "IV", "line 4, semi-rigid links", "Rot. equil.", 0), "rot_eq",
     "line 4, semi-rigid"),
    (_distance("tableV_object", "V", "square 4, + object", 105.34, 80.72, 18.05, 0.57), "distance",
     "square 4, + object"),
    (_count("tableV_object_roteq", "V", "square 4, + object", "Rot. equil.", 8), "rot_eq", "square 4, + object"),
    (Claim(id="001.front_inversion_cost", source="§III-B, Fig. 10",
           statement="with the rotational limit and the front inversion, only a slight decrease from the baseline "
                     "(no limit): 8% of the covered distance (line 4, 20 trials of 25 s)",
           quantity="1 - distance with the limit / distance without it (line 4; per trial, paired by trial key, "
                    "over the no-limit mean)",
           paper=0.08), "inversion_cost", "line 4"),  # fmt: skip
    (Claim(id="001.roteq_evolution_conditions", source="§III-A",
           statement="the rotational equilibrium is never observed in the experimental conditions used to evolve "
                     "the controller (four simulated s-bots in a line)",
           quantity=f"{_COUNT_Q} in rotational equilibrium, line 4 without the limit (the evolution's turret), 25 s",
           paper=0.0), "rot_eq", "line 4, no limit"),  # fmt: skip
    (_convergence("tableVI_square4", "square 4, rigid links", 5.75, 3.38, 0.76), "convergence", "square 4"),
    (_convergence("tableVI_semirigid", "line 4, semi-rigid links", 5.60, 3.17, 0.71), "convergence",
     "line 4, semi-rigid"),
    (_convergence("tableVI_line4", "line 4, rigid links", 6.40, 2.37, 0.53), "convergence", "line 4"),
    (_convergence("tableVI_line6", "line 6, rigid links", 7.57, 3.66, 0.82), "convergence", "line 6"),
    (_convergence("tableVI_star8", "star 8, rigid links", 9.70, 3.28, 0.73), "convergence", "star 8"),
    (Claim(id="001.tableVI_larger_slower_line6", source="§IV-G, Table VI",
           statement="swarm-bots formed by a higher number of assembled s-bots take longer to coordinate "
                     "(line 6 against line 4; 7.57 against 6.40 s for real s-bots, confirmed in simulation)",
           quantity="convergence time, line 6 over line 4 (per line-6 trial, over the line-4 mean)",
           test="greater", threshold=1.0), "slower", "line 6"),  # fmt: skip
    (Claim(id="001.tableVI_larger_slower_star8", source="§IV-G, Table VI",
           statement="swarm-bots formed by a higher number of assembled s-bots take longer to coordinate "
                     "(star 8 against line 4; 9.70 against 6.40 s for real s-bots, confirmed in simulation)",
           quantity="convergence time, star 8 over line 4 (per star-8 trial, over the line-4 mean)",
           test="greater", threshold=1.0), "slower", "star 8"),  # fmt: skip
)
CLAIMS: tuple[Claim, ...] = tuple(c for c, _, _ in _MEASURED)
#: what a reader of a verdict must know
_NOTES = {
    "001.tableIV_semirigid": "pivot range (unstated) chosen to match this table's 4% drop from rigid: not an "
                             "independent test; semirigid_sweep.jsonl maps it",
}


# -- measures of one trial ------------------------------------------------------------------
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
    """Fitness f32[n_trials] and per-cycle records (heading [T, n], turret_xy [T, n, 2], centre [T, 2]).

    Trial i runs with ``jax.random.split(jax.random.key(seed), n_trials)[i]``, in every
    task: conditions that differ only in the turret (the limit) start alike.
    """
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
    """One record per trial: distance (cm), fitness, convergence time (s, nan: never),
    rotational equilibrium, front inversions."""
    dt, full = task.control_dt, task.max_wheel_speed * task.geometry.wheel_radius
    return [{"distance_cm": float(comps["distance"][i][0] * 100.0), "fitness": float(fitness[i]),
             "convergence_s": converged_time(traj["heading"][i], dt),
             "rotational_equilibrium": rotational_equilibrium(traj["turret_xy"][i], traj["centre"][i], dt, full),
             "inversions": float(comps["inversions"][i][0])} for i in range(len(fitness))]  # fmt: skip


def _summary(task, trials: list[dict]) -> dict:
    """What a condition's trials add up to (the columns of the paper's tables)."""
    d = np.array([r["distance_cm"] for r in trials])
    conv = np.array([r["convergence_s"] for r in trials], np.float64)
    ok = conv[np.isfinite(conv)]
    n = len(d)
    return {"n_trials": n, "n_steps": task.n_steps, "seconds": task.n_steps * task.control_dt,
            "avg_cm": float(d.mean()), "std_cm": float(d.std(ddof=1)) if n > 1 else 0.0,
            "se_cm": float(d.std(ddof=1) / math.sqrt(n)) if n > 1 else 0.0,
            "ratio": float(d.mean() / (task.max_distance * 100.0)), "max_cm": task.max_distance * 100.0,
            "rot_eq": int(sum(r["rotational_equilibrium"] for r in trials)),
            "not_converged": int(np.sum(~np.isfinite(conv))),
            "convergence_s": float(ok.mean()) if ok.size else math.nan,
            "convergence_std": float(ok.std(ddof=1)) if ok.size > 1 else math.nan,
            "convergence_se": float(ok.std(ddof=1) / math.sqrt(ok.size)) if ok.size > 1 else math.nan}  # fmt: skip


# -- generalization -------------------------------------------------------------------------
def _paper_row(condition: str, kind: str) -> Claim | None:
    return next((c for c, k, cond in _MEASURED if k == kind and cond == condition), None)


def _condition_task(base_task, name: str, n_steps: int, fields: dict):
    try:
        return dataclasses.replace(base_task, n_steps=n_steps, **fields)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"generalization condition {name!r}: {e}") from None


def _same_run(record: dict, theta: np.ndarray, n_trials: int, n_steps: int) -> bool:
    """A record of this controller with these sizes (what a resumed study keeps)."""
    genome = record.get("genome")
    return (record.get("n_trials") == n_trials and record.get("n_steps") == n_steps and genome is not None
            and np.allclose(genome, theta, rtol=0, atol=1e-6))  # fmt: skip


def _old_records(out_dir: Path, theta: np.ndarray, n_trials: int, n_steps: int) -> tuple[list[dict], list[dict]]:
    """Conditions already done for this controller with these sizes: their records and trials."""
    trials = read_jsonl(out_dir / "generalization_trials.jsonl")
    records = [r for r in read_jsonl(out_dir / "generalization.jsonl") if _same_run(r, theta, n_trials, n_steps)]
    done = {r["condition"] for r in records}
    return records, [t for t in trials if t["condition"] in done]


def generalize(out_dir: Path, base_task, theta: np.ndarray, conditions: dict[str, dict], run: list[str],
               n_trials: int, n_steps: int, seed: int, progress=print, resume: bool = False) -> list[dict]:
    """§IV: ``theta`` in each condition of ``run`` (task fields ``conditions[name]`` over
    ``base_task``), ``n_trials`` trials of ``n_steps`` cycles. Writes
    ``generalization.{jsonl,md,png}``, ``generalization_trials.jsonl`` and
    ``generalization_paths.npz`` (trial 0's paths, for the picture) after every condition;
    with ``resume`` the conditions already there (same sizes) are kept."""
    out_dir = Path(out_dir)
    records, per_trial = _old_records(out_dir, theta, n_trials, n_steps) if resume else ([], [])
    todo, paths = conditions_to_run(out_dir, run, conditions, records, resume, progress)
    paths_file = out_dir / "generalization_paths.npz"
    for name in todo:
        task = _condition_task(base_task, name, n_steps, conditions[name])
        t = time.perf_counter()
        fitness, comps, traj = record_trials(task, theta, n_trials, seed)
        wall = time.perf_counter() - t
        trials = trial_measures(task, fitness, comps, traj)
        rec = {"condition": name, **_summary(task, trials),
               "inversions_per_trial": float(np.mean([r["inversions"] for r in trials])), "wall_s": wall,
               "device": device_label(), "genome": np.asarray(theta, np.float64).tolist()}  # fmt: skip
        records.append(rec)
        per_trial += [{"condition": name, "trial": i, **r} for i, r in enumerate(trials)]
        paths[f"{name}/turret_xy"], paths[f"{name}/centre"] = traj["turret_xy"][0], traj["centre"][0]
        paths[f"{name}/turret_radius"] = np.float32(task.geometry.turret_radius)
        order = {c: i for i, c in enumerate(run)}
        records.sort(key=lambda r: order.get(r["condition"], len(order)))
        write_jsonl(out_dir / "generalization.jsonl", records)
        write_jsonl(out_dir / "generalization_trials.jsonl", per_trial)
        np.savez(paths_file, **paths)
        progress(f"generalization: {name}: {rec['avg_cm']:.1f} cm (ratio {rec['ratio']:.2f}), rot. eq. "
                 f"{rec['rot_eq']}, not converged {rec['not_converged']}, {wall:.0f} s")  # fmt: skip
    _write_generalization_table(out_dir, records, paths, n_trials, n_steps)
    return records


def _write_generalization_table(out_dir: Path, records: list[dict], paths: dict, n_trials: int, n_steps: int):
    rows = []
    for r in records:
        r = {k: math.nan if v is None else v for k, v in r.items()}  # JSON keeps NaN as null
        dist, roteq = _paper_row(r["condition"], "distance"), _paper_row(r["condition"], "rot_eq")
        conv = _paper_row(r["condition"], "convergence")
        rows.append([r["condition"], dist.source.split(",")[0].removeprefix("Table ") if dist else "–",
                     r["avg_cm"], dist.paper if dist else math.nan, r["std_cm"], r["ratio"], r["rot_eq"],
                     round(roteq.paper * 20) if roteq else "–",
                     r["not_converged"], r["convergence_s"], conv.paper if conv else math.nan])  # fmt: skip
    table = markdown_table(["condition", "table", "avg cm", "paper", "std cm", "ratio", "rot. eq.", "paper",
                            "not conv.", "conv. s", "paper (real)"], rows)  # fmt: skip
    notes = (f"{n_trials} trials of {n_steps} cycles per condition; the paper's simulation columns of Tables I-V "
             "(std and s.e. in fidelity.md); Table VI's convergence times are of the real s-bots (the paper gives "
             f"none for simulation). Converged: every direction of motion within {CONVERGED_DEG:.0f} deg of the "
             "mean until the end; rotational equilibrium: the formation turns > 180 deg about its centre in the "
             f"last {EQUILIBRIUM_WINDOW_S:.0f} s while the centre covers < 20% of full speed.")  # fmt: skip
    (out_dir / "generalization.md").write_text(table + "\n\n" + notes + "\n")
    _plot_generalization(out_dir / "generalization.png", records, paths)


def _plot_generalization(path: Path, records: list[dict], paths: dict) -> None:
    from matplotlib.patches import Circle

    n = len(records)
    n_cols = min(n + 1, 4)
    n_rows = -(-(n + 1) // n_cols)
    fig = canvas(3.4 * n_cols, 3.4 * n_rows)
    axes = [fig.add_subplot(n_rows, n_cols, i + 1) for i in range(n + 1)]
    ax = axes[0]
    names = [r["condition"] for r in records]
    x = np.arange(n)
    ax.bar(x - 0.2, [r["avg_cm"] for r in records], 0.4, yerr=[r["se_cm"] for r in records], label="ours")
    paper = [_paper_row(nm, "distance") for nm in names]
    ax.bar(x + 0.2, [c.paper if c else np.nan for c in paper], 0.4, color="0.6", label="paper (sim.)",
           yerr=[(c.paper_range[1] - c.paper) if c else np.nan for c in paper])  # fmt: skip
    ax.set_xticks(x, names, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("distance in 25 s (cm)")
    ax.legend(fontsize=7)
    for ax, name in zip(axes[1:], names):
        if f"{name}/turret_xy" not in paths:
            ax.set_visible(False)
            continue
        xy, centre, radius = paths[f"{name}/turret_xy"], paths[f"{name}/centre"], float(paths[f"{name}/turret_radius"])
        for i in range(xy.shape[1]):
            ax.plot(xy[:, i, 0], xy[:, i, 1], lw=0.8)
            ax.add_patch(Circle(xy[-1, i], radius, color="0.5", alpha=0.6))
        ax.plot(centre[:, 0], centre[:, 1], "k--", lw=0.6)
        ax.set_aspect("equal")
        ax.set_title(f"{name} (trial 1)", fontsize=8)
        ax.tick_params(labelsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


# -- the semi-rigid sweep ------------------------------------------------------------------
def semirigid_sweep(out_dir: Path, base_task, theta: np.ndarray, name: str, condition: dict,
                    pivot_ranges: list[float], n_trials: int, n_steps: int, seed: int, progress=print,
                    resume: bool = False) -> list[dict]:
    """Table IV's condition (``name``: task fields ``condition``) with each pivot range (degrees
    either way; >= 180: a free pivot), the trials of :func:`generalize`: ``semirigid_sweep.{jsonl,png}``."""
    out_dir = Path(out_dir)
    path = out_dir / "semirigid_sweep.jsonl"
    old = {r["pivot_range_deg"]: r for r in read_jsonl(path) if resume and _same_run(r, theta, n_trials, n_steps)}
    records, examples = [], {}
    for pivot in pivot_ranges:
        if pivot in old:
            records.append(old[pivot])
            continue
        task = _condition_task(base_task, f"pivot {pivot:g}", n_steps, {**condition, "pivot_range": float(pivot)})
        t = time.perf_counter()
        fitness, comps, traj = record_trials(task, theta, n_trials, seed)
        wall = time.perf_counter() - t
        trials = trial_measures(task, fitness, comps, traj)
        summary = _summary(task, trials)
        rec = {"condition": name, "pivot_range_deg": float(pivot),
               "model": "free pivot (connect equalities + turret contacts)" if pivot >= 180 else "limited hinge tree",
               **{k: summary[k] for k in ("n_trials", "n_steps", "seconds", "avg_cm", "std_cm", "se_cm", "ratio",
                                          "rot_eq", "not_converged", "convergence_s")},
               "distances_cm": [round(r["distance_cm"], 2) for r in trials], "wall_s": wall,
               "device": device_label(), "command": command_line(),
               "genome": np.asarray(theta, np.float64).tolist()}  # fmt: skip
        records.append(rec)
        examples[pivot] = (traj["turret_xy"][0], traj["centre"][0], task.geometry.turret_radius)
        write_jsonl(path, records)
        progress(f"semi-rigid sweep: pivot {pivot:g} deg: {rec['avg_cm']:.1f} +- {rec['std_cm']:.1f} cm, rot. eq. "
                 f"{rec['rot_eq']}, not conv. {rec['not_converged']}, {wall:.0f} s")  # fmt: skip
    write_jsonl(path, records)
    if records:
        _plot_sweep(out_dir / "semirigid_sweep.png", records, examples, out_dir)
    return records


def object_sweep(out_dir: Path, base_task, theta: np.ndarray, name: str, condition: dict, masses: list[float],
                 frictions: list[float], n_trials: int, n_steps: int, seed: int, progress=print,
                 resume: bool = False) -> list[dict]:
    """Table V's condition (``name``) with each object mass (kg) x friction with the floor,
    the trials of :func:`generalize`: which unstated parameter of the "lightweight object"
    decides the distance and the rotational equilibria. ``object_sweep.{jsonl,png}``."""
    out_dir = Path(out_dir)
    path = out_dir / "object_sweep.jsonl"
    old = {(r["object_mass"], r["object_friction"]): r for r in read_jsonl(path)
           if resume and _same_run(r, theta, n_trials, n_steps)}  # fmt: skip
    records = []
    for mass in masses:
        for mu in frictions:
            if (float(mass), float(mu)) in old:
                records.append(old[(float(mass), float(mu))])
                continue
            fields = {**condition, "object_mass": float(mass), "object_friction": float(mu)}
            task = _condition_task(base_task, f"object {mass:g} kg, friction {mu:g}", n_steps, fields)
            t = time.perf_counter()
            fitness, comps, traj = record_trials(task, theta, n_trials, seed)
            wall = time.perf_counter() - t
            summary = _summary(task, trial_measures(task, fitness, comps, traj))
            rec = {"condition": name, "object_mass": float(mass), "object_friction": float(mu),
                   **{k: summary[k] for k in ("n_trials", "n_steps", "seconds", "avg_cm", "std_cm", "se_cm", "ratio",
                                              "rot_eq", "not_converged", "convergence_s")},
                   "wall_s": wall, "device": device_label(), "command": command_line(),
                   "genome": np.asarray(theta, np.float64).tolist()}  # fmt: skip
            records.append(rec)
            write_jsonl(path, records)
            progress(f"object sweep: {mass:g} kg, friction {mu:g}: {rec['avg_cm']:.1f} +- {rec['std_cm']:.1f} cm, "
                     f"rot. eq. {rec['rot_eq']}, {wall:.0f} s")  # fmt: skip
    if records:
        _plot_object_sweep(out_dir / "object_sweep.png", records)
    return records


def _plot_object_sweep(path: Path, records: list[dict]) -> None:
    dist, roteq = _paper_row("square 4, + object", "distance"), _paper_row("square 4, + object", "rot_eq")
    fig, axes = figure(2, 4.6, 3.8)
    masses = sorted({r["object_mass"] for r in records})
    for mu in sorted({r["object_friction"] for r in records}):
        rows = sorted((r for r in records if r["object_friction"] == mu), key=lambda r: r["object_mass"])
        m = [r["object_mass"] for r in rows]
        axes[0].errorbar(m, [r["avg_cm"] for r in rows], yerr=[r["se_cm"] for r in rows], marker="o", capsize=2,
                         label=f"friction {mu:g}")  # fmt: skip
        axes[1].plot(m, [r["rot_eq"] for r in rows], marker="o", label=f"friction {mu:g}")
    axes[0].axhspan(*dist.spread, color="tab:red", alpha=0.15, label=f"paper {dist.paper:.0f} cm (± s.e.)")
    axes[1].axhline(roteq.paper * records[0]["n_trials"], color="tab:red", ls="--", label="paper")
    for ax, label in zip(axes, ("distance in 25 s (cm)", f"rotational equilibria (of {records[0]['n_trials']})")):
        ax.set_xscale("log")
        ax.set_xticks(masses, [f"{m:g}" for m in masses])
        ax.minorticks_off()
        ax.set_xlabel("object mass (kg)")
        ax.set_ylabel(label)
        ax.legend(fontsize=7)
    axes[0].set_title(f"square 4 + object: Table V vs the object's mass and friction ({records[0]['device']})",
                      fontsize=8)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def _plot_sweep(path: Path, records: list[dict], examples: dict, out_dir: Path) -> None:
    from matplotlib import colormaps
    from matplotlib.patches import Circle

    semi, rigid = _paper_row("line 4, semi-rigid", "distance"), _paper_row("line 4", "distance")
    fig, axes = figure(2, 5.0, 4.0)
    ax = axes[0]
    labels = [("free" if r["pivot_range_deg"] >= 180 else f"{r['pivot_range_deg']:g}") + f"\n{r['rot_eq']} r.e."
              for r in records]  # fmt: skip
    x = np.arange(len(records))
    ax.bar(x, [r["avg_cm"] for r in records], 0.6, yerr=[r["se_cm"] for r in records], label="ours (mean, s.e.)")
    ax.axhline(semi.paper, color="tab:red", ls="--", lw=1, label=f"paper, semi-rigid ({semi.paper:.0f} cm)")
    ax.axhline(rigid.paper, color="0.4", ls=":", lw=1, label=f"paper, rigid ({rigid.paper:.0f} cm)")
    ours_rigid = [r["avg_cm"] for r in read_jsonl(out_dir / "generalization.jsonl") if r["condition"] == "line 4"]
    if ours_rigid:
        ax.axhline(ours_rigid[0], color="tab:blue", ls=":", lw=1, label=f"ours, rigid ({ours_rigid[0]:.0f} cm)")
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylim(0, 215)
    ax.set_xlabel("pivot range (degrees either way); r.e.: rotational equilibria")
    ax.set_ylabel("distance in 25 s (cm)")
    ax.set_title(f"line 4, semi-rigid: {records[0]['n_trials']} trials ({records[0]['device']})", fontsize=9)
    ax.legend(fontsize=7, loc="upper right", ncol=2)
    ax = axes[1]
    colours = colormaps["viridis"](np.linspace(0, 0.9, max(len(examples), 1)))
    for (pivot, (xy, centre, radius)), colour in zip(examples.items(), colours):
        ax.plot(centre[:, 0], centre[:, 1], color=colour, lw=1, label="free" if pivot >= 180 else f"{pivot:g} deg")
        for i in range(xy.shape[1]):
            ax.add_patch(Circle(xy[-1, i], radius, color=colour, alpha=0.35))
    ax.set_aspect("equal")
    ax.set_title("trial 1: path of the centre, final s-bots (ranges simulated in this call)", fontsize=9)
    if examples:
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


# -- the study ------------------------------------------------------------------------------
def best_controller(out_dir: Path) -> tuple[np.ndarray, int]:
    """The post-evaluated genome with the best mean (the paper's "30th run"), and its replication."""
    post = read_post(out_dir)
    if post is None:
        raise ConfigError(f"{out_dir}: no post-evaluation (the generalization needs [post] episodes > 0)")
    best = int(np.argmax(post.means))
    genomes = np.atleast_2d(np.load(Path(out_dir) / EVOLUTION / "post_genome.npy"))
    return genomes[best], best


def _split_overrides(ctx: StudyContext) -> tuple[StudyContext, StudyContext]:
    """The study's ``--set`` overrides for the evolution's scenario, and ``experiment.*`` for the
    generalization's parameter file."""
    mine = tuple(o for o in ctx.overrides if o.strip().startswith("experiment."))
    rest = tuple(o for o in ctx.overrides if o not in mine)
    return dataclasses.replace(ctx, overrides=rest), dataclasses.replace(ctx, overrides=mine, replications=None)


def run(ctx: StudyContext) -> None:
    out = ctx.out_dir
    evolution_ctx, generalization_ctx = _split_overrides(ctx)
    run_scenario(evolution_ctx, SCENARIO, sub=EVOLUTION)
    post = read_post(out)
    if post is not None:
        lo, hi = CLAIMS[0].spread
        write_posteval_table(out, post, (lo, hi), "30 controllers, §III-A", SCENARIO)
    theta, best = best_controller(out)
    np.save(out / "best_controller.npy", theta)
    ctx.progress(f"post-evaluation: the best controller is replication {best} ({post.means[best]:.3f})")
    params = load_study_scenario(generalization_ctx, GENERALIZATION)["experiment"]
    base = experiment_lib.build(load_study_scenario(evolution_ctx, SCENARIO)).task
    sizes = {"n_trials": params["n_trials"], "n_steps": params["n_steps"], "seed": params["trial_seed"]}
    if params["run"]:
        generalize(out, base, theta, params["conditions"], list(params["run"]), progress=ctx.progress,
                   resume=ctx.resume, **sizes)  # fmt: skip
    objects = params.get("object_sweep", {})
    if objects.get("masses") and objects.get("frictions"):
        name = objects["condition"]
        object_sweep(out, base, theta, name, params["conditions"][name], list(objects["masses"]),
                     list(objects["frictions"]), progress=ctx.progress, resume=ctx.resume, **sizes)  # fmt: skip
    sweep = params["semirigid_sweep"]
    if sweep["pivot_ranges"]:
        name = sweep["condition"]
        semirigid_sweep(out, base, theta, name, params["conditions"][name], list(sweep["pivot_ranges"]),
                        progress=ctx.progress, resume=ctx.resume, **sizes)  # fmt: skip


def _trials_by_condition(out_dir: Path) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for r in read_jsonl(Path(out_dir) / "generalization_trials.jsonl"):
        out.setdefault(r["condition"], []).append(r)
    return out


def _convergence_times(trials: list[dict]) -> np.ndarray:
    return np.array([math.nan if r["convergence_s"] is None else r["convergence_s"] for r in trials], np.float64)


def _measure_one(kind: str, trials: list[dict], by_condition: dict[str, list[dict]]) -> Sample | None:
    """One claim's sample from its condition's trials (None: nothing to measure)."""
    n = len(trials)
    conv = _convergence_times(trials)
    converged = conv[np.isfinite(conv)]
    if kind == "distance":
        return Sample([r["distance_cm"] for r in trials], "trials")
    if kind == "rot_eq":
        n_eq = sum(bool(r["rotational_equilibrium"]) for r in trials)
        return Sample([float(r["rotational_equilibrium"]) for r in trials], "trials", note=f"{n_eq} of {n}")
    if kind == "not_converged":
        return Sample((~np.isfinite(conv)).astype(float), "trials", note=f"{n - converged.size} of {n} not converged")
    if kind == "convergence":
        if not converged.size:
            return None
        return Sample(converged, "trials", note=f"{n - converged.size} of {n} never converged, left out")
    if kind == "inversion_cost":
        free = by_condition.get("line 4, no limit")
        if not free or len(free) != n:
            return None
        d_limit = np.array([r["distance_cm"] for r in trials])
        d_free = np.array([r["distance_cm"] for r in free])
        return Sample((d_free - d_limit) / d_free.mean(), "trials",
                      note=f"{d_limit.mean():.1f} cm with the limit, {d_free.mean():.1f} without")  # fmt: skip
    if kind == "slower":
        ref = _convergence_times(by_condition.get("line 4", []))
        if not converged.size or not np.isfinite(ref).any():
            return None
        ref_mean = float(np.mean(ref[np.isfinite(ref)]))
        return Sample(converged / ref_mean, "trials", note=f"line 4: {ref_mean:.2f} s; converged trials only")
    raise ValueError(f"unknown measure {kind!r}")


def measure(out_dir: Path) -> dict[str, Sample]:
    """The claims from ``evolution/post.jsonl`` (or a committed ``posteval.jsonl``) and
    ``generalization_trials.jsonl``; a claim whose files are missing is left out."""
    out_dir = Path(out_dir)
    samples: dict[str, Sample] = {}
    post = read_post(out_dir)
    by_condition = _trials_by_condition(out_dir)
    for claim, kind, condition in _MEASURED:
        if kind == "posteval":
            sample = Sample(post.means, "replications", note=f"{post.n_trials} trials each") if post else None
        else:
            trials = by_condition.get(condition)
            sample = _measure_one(kind, trials, by_condition) if trials else None
        if sample is not None:
            note = "; ".join(x for x in (sample.note, _NOTES.get(claim.id, "")) if x)
            samples[claim.id] = Sample(sample.values, sample.unit_of_n, note=note)
    return samples


STUDY = register_study(Study(
    name="coordinated_motion",
    seed="001",
    title="Self-organized coordinated motion of physically linked s-bots: evolution, post-evaluation, "
          "generalization (Tables I-VI)",
    paper="Baldassarre et al. 2006, IEEE TSMC-B",
    claims=CLAIMS,
    scenarios=(SCENARIO, GENERALIZATION),
    replications="30 evolutions (paper, default: the paper's \"replicated 30 times\"); 2 (quick)",
    post_evaluation="each replication's best of the last generation over 100 fresh trials of 150 cycles ([post] of the "
                    "scenario, trials from seed + 1); the best of them in each generalization condition over 20 "
                    "trials of 250 cycles with the rotational limit",
    outputs=("evolution/ (a run directory of the one run loop)", "posteval.md", "posteval.png",
             "best_controller.npy", "generalization.jsonl", "generalization.md", "generalization.png",
             "generalization_trials.jsonl", "generalization_paths.npz", "semirigid_sweep.jsonl",
             "semirigid_sweep.png"),
    profiles={
        "quick": Profile("CI-sized: 2 replications x 2 generations of 3-cycle trials (one physics step a cycle), "
                         "2 post-evaluation trials, line 4 only (2 trials of 3 cycles), no sweep; its cost is "
                         "the MJX compiles", replications=2),
        "default": Profile("the paper's protocol: 30 replications x 100 generations, 100 post-evaluation trials, "
                           "7 conditions x 20 trials of 25 s, the 8-range pivot sweep (a GPU)", replications=30),
        "paper": Profile("the paper's protocol, as default", replications=30),
    },
    run=run,
    measure=measure,
))  # fmt: skip
