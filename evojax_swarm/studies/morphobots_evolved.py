"""Experiment f beside Ben Zion et al. (2023): the phototaxis perceptron evolved offline,
with central selection, against the calibrated policy and the decentralized social
learning of Fig. 7.

The paper: "Previous work showed that a swarm can learn a phototactic strategy with a
policy defined by the weights of an artificial neural network as a controller (74-76).
There, the learning was implemented using an evolutionary algorithm ... it is a central
computer performing selection and optimization"; and of its decentralized learning:
"the adaptive swarm performed almost but not quite as well as the precalibrated swarm".

Modelled: the controller of Fig. 7B (one sigmoid unit on the light sensor, binarized:
drive or stop) with one genome cloned on every robot, evolved through the one run loop
(:func:`~evojax_swarm.studies.runner.run_scenario`) by the binary GA
(``scenarios/phototaxis.toml``: the paper's byte weights) and by OpenAI-ES
(``scenarios/phototaxis_openai_es.toml``), fitness = F averaged over an episode (eq. 5).
Each best genome is then run for ``duration`` on fresh placements beside the calibrated
policy of Fig. 6 (stop where P > 0.5) and a social-learning swarm of experiment e
(random byte weights, learned online), all with robots of the trained design.

``--set experiment.KEY=VALUE`` (and ``seed``) set the post-evaluation's parameters
(``scenarios/morphobots/evolved.toml``); every other ``--set`` goes to both training
scenarios (e.g. ``generations=20``), as does ``--replications``.

Assumed: the training budgets of the two scenario files; the social-learning keys of
``scenarios/morphobots/learning.toml`` (shared with experiment e); the run-and-tumble
of the trained task for the calibrated and evolved swarms.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from evojax_swarm.experiment import read_run
from evojax_swarm.studies import morphobots_common as mc
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, register_study
from evojax_swarm.studies.runner import run_scenario
from evojax_swarm.tasks.social_learning import correct_policy

__all__ = ["EvolvedParams", "run", "measure", "STUDY"]

STEM = "morphobots_evolved"
#: controller label -> (training scenario, run directory under the study's)
TRAINING = {"GA": ("phototaxis", "morphobots_evolved_ga"),
            "OpenAI-ES": ("phototaxis_openai_es", "morphobots_evolved_openai-es")}  # fmt: skip
COLOURS = {"calibrated": "k", "GA": "tab:orange", "OpenAI-ES": "tab:purple", "social learning": "tab:green"}


@dataclasses.dataclass(frozen=True)
class EvolvedParams:
    """``[experiment]`` of ``scenarios/morphobots/evolved.toml`` (units: m, s)."""

    n_agents: int
    seeds: int
    duration: float
    record_dt: float
    chunk: float
    table_minutes: tuple[float, ...]
    arena_diameter: float
    spot_diameter: float
    dt: float
    k_rep: float
    capacity: int
    v0: float
    rot_diffusion: float
    tau_run: float
    tau_tumble: float
    pivot_reversal_rate: float
    stopped_mobility: float
    window: int
    sense_dt: float
    communication_range: float
    communication_capacity: int
    inherit_reward: bool
    sensor_noise: float
    training_pictures: bool = True  # draw an episode of each trained controller (a compile each)

    def __post_init__(self):
        if self.seeds < 1:
            raise ValueError("seeds must be >= 1")


def _trained(run_dir) -> dict:
    """What a training run left (:func:`~evojax_swarm.experiment.read_run`): its best
    genome per replication, the best replication's, the task it was trained on."""
    done = read_run(run_dir)
    genomes = np.load(run_dir / "best_genome.npy").astype(np.float32).reshape(-1, 2)  # [R, 2]
    best = np.full(len(genomes), -np.inf)
    for row in done["metrics"]:
        r = int(row.get("replication", 0))
        best[r] = max(best[r], row["fitness_best"])
    task = done["config"]["task"]
    return {"genomes": genomes, "theta": genomes[int(np.argmax(best))], "train_fitness": float(np.max(best)),
            "generations": done["summary"]["generations"], "episodes": done["summary"]["episodes"],
            "episode_s": task["n_steps"] * task["control_dt"], "design": task["design"]}  # fmt: skip


def _split_overrides(ctx: StudyContext) -> tuple[StudyContext, StudyContext]:
    """``--set`` items for the post-evaluation (``experiment.KEY``, ``seed``) and for the two
    training scenarios (everything else)."""
    def ours(item: str) -> bool:
        return item.split("=", 1)[0].strip().split(".")[0] in ("experiment", "seed")

    return (dataclasses.replace(ctx, overrides=tuple(o for o in ctx.overrides if ours(o))),
            dataclasses.replace(ctx, overrides=tuple(o for o in ctx.overrides if not ours(o))))  # fmt: skip


def run(ctx: StudyContext) -> dict:
    post_ctx, train_ctx = _split_overrides(ctx)
    p, seed, _ = mc.read_experiment(post_ctx, "evolved", EvolvedParams)
    if ctx.resume and mc.results_path(ctx.out_dir, STEM) is not None:
        ctx.progress(f"{STEM}: results present, kept")
        return {}
    # the training episodes use the calibrated robots of robots.toml too (the user's --set still wins)
    motion = tuple(f"task.{k}={v!r}" for k, v in mc.motion(p).items())
    train_ctx = dataclasses.replace(train_ctx, draw=ctx.draw and p.training_pictures,
                                    overrides=motion + tuple(train_ctx.overrides))  # fmt: skip
    runs = {}
    for label, (scenario, sub) in TRAINING.items():
        runs[label] = _trained(run_scenario(train_ctx, scenario, sub=sub))
    design = runs["GA"]["design"]
    controllers = {"calibrated": np.asarray(mc.CALIBRATED_WEIGHTS, np.float32)}
    controllers.update({k: v["theta"] for k, v in runs.items()})

    # post-evaluation: every controller on the same fresh placements
    labels = list(controllers)
    n, seeds = p.n_agents, p.seeds
    system = {"dt": p.dt, "k_rep": p.k_rep, "capacity": p.capacity, "v0": p.v0, "rot_diffusion": p.rot_diffusion,
              **mc.motion(p)}  # fmt: skip
    batch = mc.phototaxis_batch(
        seed, n, [design] * len(labels), seeds, weights=np.stack([controllers[k] for k in labels]),
        arena_diameter=p.arena_diameter, spot_diameter=p.spot_diameter, **system,
    )  # fmt: skip
    ctx.progress(f"evolved: post-evaluating {', '.join(labels)} ({seeds} placements, {p.duration} s)")
    _, times, lit, _ = mc.run_phototaxis(batch, p.duration, p.record_dt, chunk=p.chunk)
    lit = lit.reshape(len(labels), seeds, -1)
    curves = {k: (times, lit[i]) for i, k in enumerate(labels)}

    # social learning, same design and size
    swarms, params, keys, _ = mc.learning_batch(seed, n, [design], seeds, p)
    ctx.progress(f"evolved: social learning beside it ({seeds} swarms, {p.duration} s)")
    _, s_times, rec, _ = mc.run_learning(swarms, params, keys, p.duration, p.record_dt, p.chunk)
    curves["social learning"] = (s_times, rec["lit"])

    records, rows = [], []
    marks = mc.table_marks(p.table_minutes, times, p.record_dt)
    for label, (t, f) in curves.items():
        at = {m: float(f[:, mc.at_time(t, 60 * m)].mean()) for m in marks}
        w = controllers.get(label)
        correct = "learned online" if w is None else ("yes" if bool(correct_policy(np.asarray(w))) else "no")
        train = runs.get(label, {}).get("train_fitness", float("nan"))
        rows.append([label, "random → learned" if w is None else f"({w[0]:.2f}, {w[1]:.2f})", correct, train]
                    + [at[m] for m in marks] + [float(f.mean())])  # fmt: skip
        extra = {}
        if label in runs:
            r = runs[label]
            extra = {"episode_s": r["episode_s"], "generations": r["generations"], "episodes": r["episodes"],
                     "replication_weights": r["genomes"].tolist(),
                     "replication_correct": [bool(c) for c in np.asarray(correct_policy(r["genomes"]))]}  # fmt: skip
        records.append({"experiment": "evolved", "controller": label, "design": design,
                        "weights": None if w is None else w.tolist(), "correct": correct,
                        "train_fitness": train, **{f"F_{m:g}min": v for m, v in at.items()},
                        "F_time_average": float(f.mean()), "F_time_average_seeds": f.mean(axis=1),
                        "device": mc.device_label(), **extra})  # fmt: skip
    table = mc.markdown_table(
        ["controller", "(w, b)", "stops in light, drives in dark",
         f"training fitness (F̄ over {runs['GA']['episode_s'] / 60:.3g}-min episodes)"]
        + [f"F({m:g} min)" for m in marks] + [f"F̄ over {p.duration / 60:.0f} min"],
        rows,
    )  # fmt: skip
    notes = (f"{n} {design}s, {seeds} fresh placements per controller (means over them). Training runs: "
             f"{', '.join(sub + '/' for _, sub in TRAINING.values())}. The claims and their verdicts: fidelity.md.")  # fmt: skip
    fig = _figure(curves, n, design) if ctx.draw else None
    return mc.write_results(ctx.out_dir, STEM, records, table, fig, notes)


def _figure(curves, n, design):
    fig, axes = mc.figure(1, width=7.0)
    ax = axes[0]
    for label, (t, f) in curves.items():
        ax.plot(t / 60, f.mean(0), color=COLOURS[label], label=label)
    ax.set_xlabel("t (min)")
    ax.set_ylabel("F")
    ax.set_ylim(0, 1)
    ax.set_title(f"{n} {design}s: evolved offline (one genome on all) vs learned online")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig


# -- claims ----------------------------------------------------------------------------------

CLAIMS = (
    Claim("003.offline_evolution_learns", "an evolutionary algorithm with central selection learns a phototactic "
          "policy (previous work)", "'Distributed learning of a phototactic strategy' (refs. 74-76)",
          "share of the offline-evolved controllers (GA, OpenAI-ES; every replication) that drive in the dark and "
          "stop in the light", test="greater", threshold=0.5),
    Claim("003.fig7_social_below_calibrated", "the adaptive (social-learning) swarm performed almost but not quite "
          "as well as the precalibrated swarm", "'Distributed learning of a phototactic strategy'",
          "F̄ over the run, social learning / calibrated policy (per social swarm, over the calibrated mean)",
          test="less", threshold=1.0),
)  # fmt: skip


@mc.measured
def measure(out_dir) -> dict[str, Sample]:
    """The claims from ``morphobots_evolved.jsonl``. The committed format has F̄ as a mean
    over the placements only (n = 1 for the ratio) and one genome per training run."""
    by = {r["controller"]: r for r in mc.read_records(out_dir, STEM) if r.get("experiment") == "evolved"}
    out = {}
    evolved = [r for k, r in by.items() if k in TRAINING]
    if evolved:
        correct = [c for r in evolved for c in r.get("replication_correct", [r["correct"] == "yes"])]
        out["003.offline_evolution_learns"] = Sample(np.asarray(correct, float), "evolved controllers",
                                                     ", ".join(f"{r['controller']}: {r['correct']}" for r in evolved))  # fmt: skip
    if "social learning" in by and "calibrated" in by:
        soc, cal = by["social learning"], by["calibrated"]
        if "F_time_average_seeds" in soc:
            out["003.fig7_social_below_calibrated"] = Sample(
                np.asarray(soc["F_time_average_seeds"], float) / cal["F_time_average"], "social swarms",
                f"calibrated F̄ {cal['F_time_average']:.3f} (mean of {len(cal['F_time_average_seeds'])} placements) "
                "taken as exact")  # fmt: skip
        else:
            out["003.fig7_social_below_calibrated"] = Sample(
                [soc["F_time_average"] / cal["F_time_average"]], "ratio of means",
                "committed format: means over the placements only")  # fmt: skip
    return out


STUDY = register_study(Study(
    name="morphobots_evolved",
    seed="003",
    title="The phototaxis perceptron evolved offline (GA, OpenAI-ES) beside the calibrated policy and social "
          "learning",
    paper=mc.PAPER,
    claims=CLAIMS,
    scenarios=("phototaxis", "phototaxis_openai_es", "morphobots/evolved"),
    replications="one evolution per strategy (the scenarios' replications); post-evaluation over 1 (quick), "
                 "2 (default), 8 (paper) fresh placements per controller",
    post_evaluation="each strategy's best genome (the best replication's), the calibrated policy and a social-"
                    "learning swarm, 30 min (default) on the same fresh placements",
    outputs=("morphobots_evolved.jsonl", "morphobots_evolved.md", "morphobots_evolved.png",
             "morphobots_evolved_ga/", "morphobots_evolved_openai-es/ (run directories)"),
    profiles={
        "quick": Profile("2 generations of 10-s episodes with 32 robots; 1 min of post-evaluation"),
        "default": Profile("the scenarios' budgets (8 GA, 12 OpenAI-ES generations of 2-min episodes); 30 min of "
                           "post-evaluation on 2 placements (a CPU in about a minute)"),
        "paper": Profile("the same training; 60 min of post-evaluation on 8 placements"),
    },
    run=run,
    measure=measure,
))  # fmt: skip
