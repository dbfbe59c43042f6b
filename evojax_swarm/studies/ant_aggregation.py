"""Study of seed 004: Pagliuca, Vitanza et al., "Enhancing Aggregation in Locomotor
Multi-Agent Systems: a Theoretical Framework" (§3-5, Tables 2-3, Figs. 2-5).

evolution (§3-4, Table 3)
    ``scenarios/ant_aggregation.toml`` through the one run loop (``evolution/``): five
    AntBullet ants in a 2 m cross started from AntBullet's reset (hinges at U(-0.1, 0.1)
    rad, torso at 0.75 m), one 28 -> 50 tanh -> 8 MLP cloned on all five (Table 2's
    inputs), OpenAI-ES (Algorithm 1: lambda = 20 symmetric pairs, sigma = 0.02, Adam),
    fitness eq. 6 (``fitness = "eq6"``, P read as AntBullet's progress towards the target,
    ``progress = "target"``; the runs before issue 23 read it as eq. 2's displacement in any
    direction), one episode of up to 1000 steps per candidate, ended when an ant falls (a
    masked fixed-length scan: nothing after the fall is scored). The paper's protocol is the
    ``paper`` profile: 30 replications, each stopped by its budget of 5e7 evaluation steps
    (``budget_eval_steps``, counted from the episodes' ``steps``).
post-evaluation (§4: "the generalization capability of the swarm is computed over 3
post-evaluation episodes")
    the scenario's ``[post]``: each replication's best sample of the evolution
    (``genome = "best"``) over 3 fresh episodes (``key(seed + 1)``) into
    ``evolution/post.jsonl``; and, on the same episodes, each replication's ES centre
    (``post_center/post.jsonl``, a post-only run of the one run loop). The paper does not
    say which genome its numbers are, nor name its code; evorobotpy's OpenAI-ES (Nolfi and
    Pagliuca, ``bin/salimans.py``) tests, every generation, the better of the centre and
    the best sample on the post-evaluation episodes and keeps the best so tested, a
    selection over generations that neither of ours makes.
Fig. 5
    the first post-evaluation episode of the replications with F > AvgF + StdF (the
    paper's choice; the best one if none is), recorded (``tracks.npz``, ``tracks.png``;
    not in the ``quick`` profile, where it would be one more MJX compile).

Claims (§5, Figs. 2, 3, 5): the post-evaluated fitness (1769.389, std 419.417 over 30
replications) and the share of replications over the average; what makes it up (mostly P,
D of no account, S almost none, J about -0.25 per step); that locomotion evolves; and
Fig. 5's "the agents generally move towards the target" and "the pressure to aggregate does
not emerge", measured on every post-evaluation episode (the task's unscored ``on_course``
and ``spread``), not only on the drawn ones. The thresholds of the qualitative claims are
ours and stated in each claim's quantity. ``measure`` reads the run directories and, through
the converter of :mod:`.ant_aggregation_common`, the runs committed before the one run loop
(``benchmarks/results/mjx_ants_gpu_h100/paper/``: ``post_paper.jsonl`` ...; they predate
``on_course`` and ``spread``, so Fig. 5's claims are read from their drawn episode).

What the paper leaves unstated and the task or scenario assumes (the cross's 2 m spacing:
eq. 5's D is numerically zero on it, and on any cross only the centre ant can score D, within
~5 cm of 1.5 m, ``benchmarks/results/ant_aggregation_d_range/``; the fall height, P in metres
per second, the solver) is listed in
:mod:`evojax_swarm.tasks.ant_aggregation` and ``scenarios/ant_aggregation.toml``.
The fitness and sensor variants of our own are the study :mod:`.ant_aggregation_variants`.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from evojax_swarm import experiment
from evojax_swarm.io.pictures import plot_tracks
from evojax_swarm.io.report import markdown_table
from evojax_swarm.studies.ant_aggregation_common import (
    AntRun,
    figure,
    heading_to_target,
    plot_generations,
    post_evaluate_center,
    read_run,
    record_tracks,
    spread_ratio,
    start_spread,
    write_tracks,
)
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, register_study
from evojax_swarm.studies.runner import load_study_scenario, run_scenario

__all__ = ["STUDY", "CLAIMS", "run", "measure", "read", "fig5_replications", "PROFILE_EXTRA"]

SCENARIO = "ant_aggregation"
EVOLUTION = "evolution"  # the evolution's run directory inside the study's
POST_CENTER = "post_center"  # the ES centres' post-evaluation (a post-only run directory)
TRACKS = "tracks.npz"
VARIANT = "paper"  # the old benchmark's name of this scenario (its committed files: post_paper.jsonl ...)

#: §5: "The average fitness (AvgF) obtained in 30 replications of the experiment is 1769.389,
#: with a standard deviation (StdF) of 419.417. The best replication achieved a fitness score
#: of 2551.119, while the worst replication obtained a fitness value of 862.517."
AVG_F, STD_F, N_REPLICATIONS, BEST_F, WORST_F = 1769.389, 419.417, 30, 2551.119, 862.517
BUDGET_EVAL_STEPS = 5e7  # Table 3
_SE = STD_F / math.sqrt(N_REPLICATIONS)
_COMPONENTS_Q = "post-evaluated components (per-ant sums over an episode, mean over its 3 episodes), per replication"

CLAIMS: tuple[Claim, ...] = (
    Claim(id="004.posteval_fitness", source="§5, Fig. 2",
          statement=f"30 replications of 5e7 evaluation steps: average fitness {AVG_F} (std {STD_F}; best "
                    f"{BEST_F}, worst {WORST_F}); range: mean +- std / sqrt(30)",
          quantity="post-evaluated F (eq. 6) of each replication's genome, mean over 3 episodes",
          paper=AVG_F, paper_range=(round(AVG_F - _SE, 2), round(AVG_F + _SE, 2))),
    Claim(id="004.fig2_over_average", source="§5, Fig. 2",
          statement="16 out of 30 replications (i.e., 53.33%) got a fitness value over average",
          quantity="fraction of the replications whose post-evaluated F exceeds the mean over the replications "
                   "(a 0/1 value per replication)",
          paper=round(16 / 30, 4)),
    Claim(id="004.fig3_P_dominates", source="§5, Fig. 3",
          statement="the score is mostly due to the first one (P): progressing toward a target is easier",
          quantity=f"P / (|P| + |D| + |S| + |J|), {_COMPONENTS_Q}; 'mostly': above one half (ours)",
          test="greater", threshold=0.5),
    Claim(id="004.fig3_D_zero", source="§5, Figs. 3 and 5",
          statement="D does not play any role in this context: the overall mutual distance between the group's "
                    "members is not sufficient to get a score from the D component (aggregation does not evolve)",
          quantity=f"D (eq. 5), {_COMPONENTS_Q}; threshold (ours): less than one step at eq. 5's maximum in the "
                   "whole episode",
          test="less", threshold=1.0),
    Claim(id="004.fig3_S_small", source="§5, Fig. 3",
          statement="the S component has almost no impact on F (the ES synthesizes solutions not applying strong "
                    "values to the motors)",
          quantity=f"|S| / (|P| + |D| + |S| + |J|), {_COMPONENTS_Q}; 'almost no impact': below 1% (ours)",
          test="less", threshold=0.01),
    Claim(id="004.fig3_J_per_step", source="§5, Fig. 3",
          statement="the J component provides a punishment of around 0.25 per step during the evaluation episode",
          quantity="post-evaluated J over the episode's steps (per ant and step), per replication",
          paper=-0.25),
    Claim(id="004.locomotion_evolves", source="§5, §6",
          statement="the agents successfully tackle the evolutionary problem (they manage to locomote towards a "
                    "target destination): a successful locomotion behavior evolves",
          quantity="post-evaluated speed P / steps (m/s) over the first generation's mean P / steps (the random "
                   "controllers evolution starts from), per replication; threshold (ours): twice as fast",
          test="greater", threshold=2.0),
    Claim(id="004.fig5_toward_target", source="§5, Fig. 5",
          statement="the agents generally move towards the target regardless of the behavior of their mates",
          quantity="cosine between each ant's displacement over a post-evaluation episode and the target's bearing "
                   "from its start, mean over the ants and episodes (the task's on_course), per replication; "
                   "threshold (ours): within 60 degrees",
          test="greater", threshold=0.5),
    Claim(id="004.fig5_no_aggregation", source="§5, Fig. 5",
          statement="the robots usually move by maintaining the initial cross formation; the pressure to aggregate "
                    "does not emerge throughout the episode",
          quantity="mean distance between two ants at the end of a post-evaluation episode over that on the start "
                   "cross (2.73 m), mean over the episodes, per replication; threshold (ours): shrinks by less "
                   "than 10%",
          test="greater", threshold=0.9),
)  # fmt: skip

#: the study's own overrides per profile (on top of the scenario's profile). "default" is the
#: committed CPU protocol: one replication stopped by a wall-clock budget of 4800 s (resumable)
PROFILE_EXTRA: dict[str, tuple[str, ...]] = {"default": ("budget_s=4800",)}

#: at most this many replications drawn in Fig. 5 (the paper draws 4)
FIG5_MAX = 6
#: profiles that record no episodes for Fig. 5 (one more MJX compile; the claims read the post-evaluation)
NO_TRACKS = ("quick",)


def _extra(ctx: StudyContext) -> tuple[str, ...]:
    return PROFILE_EXTRA.get(ctx.profile, ())


def fig5_replications(post_f: np.ndarray, at_most: int = FIG5_MAX) -> np.ndarray:
    """Fig. 5's replications: post-evaluated F > AvgF + StdF (std over the replications), best
    first; the best one alone if none is."""
    post_f = np.asarray(post_f, np.float64)
    std = float(np.std(post_f, ddof=1)) if post_f.size > 1 else 0.0
    chosen = np.flatnonzero(post_f > post_f.mean() + std)
    if chosen.size == 0:
        chosen = np.array([int(np.argmax(post_f))])
    return chosen[np.argsort(-post_f[chosen])][:at_most]


def run(ctx: StudyContext) -> None:
    out, extra = ctx.out_dir, _extra(ctx)
    # the run loop's own picture is the best sample on the evolution's seed; Fig. 5 is drawn below
    run_dir = run_scenario(dataclasses.replace(ctx, draw=False), SCENARIO, sub=EVOLUTION, extra=extra)
    post_evaluate_center(ctx, SCENARIO, run_dir, out / POST_CENTER, extra)
    ant = read(out)
    if ant is None or not ant.post:
        return
    f = ant.post_values("post_fitness_mean")
    head = ant.post[0]
    chosen = fig5_replications(f)
    if ctx.profile not in NO_TRACKS:
        genomes = np.atleast_2d(np.load(run_dir / "post_genome.npy"))[chosen]
        task = experiment.build(load_study_scenario(ctx, SCENARIO, extra)).task
        tracks = record_tracks(task, genomes, chosen, head["seed"], head["episodes"])
        write_tracks(out / TRACKS, tracks)
        ant = dataclasses.replace(ant, tracks=tracks)
    write_outputs(out, ant)
    ctx.progress(f"post-evaluation ({head['genome']} genome, {head['episodes']} episodes): F {np.mean(f):.4g} "
                 f"over {f.size} replications (paper {AVG_F} +- {STD_F}); Fig. 5: replications {chosen.tolist()}")


def read(out_dir: Path) -> AntRun | None:
    """The study's evolution, from its run directories or a committed old-format directory."""
    out_dir = Path(out_dir)
    return read_run(out_dir / EVOLUTION, out_dir, VARIANT, SCENARIO, tracks=out_dir / TRACKS,
                    center_dir=out_dir / POST_CENTER)  # fmt: skip


def _shares(ant: AntRun) -> dict[str, np.ndarray]:
    comp = {c: ant.post_values(f"post_{c}") for c in ("P", "D", "S", "J")}
    total = sum(np.abs(v) for v in comp.values())
    return {c: v / np.where(total > 0, total, np.nan) for c, v in comp.items()}


def measure(out_dir: Path) -> dict[str, Sample]:
    """The claims from ``evolution/{metrics,post}.jsonl``, ``post_center/post.jsonl`` and
    ``tracks.npz`` (or a committed run's ``generations_paper.jsonl``, ``post_paper.jsonl``
    and ``tracks_paper.npz``)."""
    ant = read(out_dir)
    if ant is None or not ant.post:
        return {}
    samples: dict[str, Sample] = {}
    f = ant.post_values("post_fitness_mean")
    head = ant.post[0]
    last = ant.last_rows()
    steps = np.asarray([r.get("eval_steps", math.nan) for r in last], np.float64)
    budget = (f"after {int(head['generation'])} generations, {np.mean(steps):.3g} evaluation steps per replication "
              f"({np.mean(steps) / BUDGET_EVAL_STEPS:.1%} of the paper's 5e7)")  # fmt: skip
    center = ""
    if ant.post_center:
        fc = ant.post_values("post_fitness_mean", ant.post_center)
        center = f"; the ES centres on the same episodes: {np.mean(fc):.4g} +- {np.std(fc, ddof=1) if fc.size > 1 else 0:.2g}"
    samples["004.posteval_fitness"] = Sample(
        f, "replications", note=f"{head['genome']} genome, {head['episodes']} episodes, {budget}{center}")
    if f.size > 1:  # of one replication the question has no answer
        samples["004.fig2_over_average"] = Sample((f > f.mean()).astype(float), "replications")
    shares = _shares(ant)
    samples["004.fig3_P_dominates"] = Sample(shares["P"], "replications")
    samples["004.fig3_D_zero"] = Sample(ant.post_values("post_D"), "replications",
                                        note=f"largest {np.nanmax(ant.post_values('post_D')):.2g}")
    samples["004.fig3_S_small"] = Sample(np.abs(shares["S"]), "replications")
    post_steps = ant.post_values("post_steps")
    samples["004.fig3_J_per_step"] = Sample(ant.post_values("post_J") / post_steps, "replications",
                                            note=f"episodes of {np.mean(post_steps):.0f} steps on average")
    first = ant.first_rows()
    if len(first) == len(ant.post):
        start = np.asarray([r["mean/P"] / r["mean/steps"] for r in first], np.float64)
        speed = ant.post_values("post_P") / post_steps
        samples["004.locomotion_evolves"] = Sample(speed / start, "replications",
                                                   note=f"{np.mean(speed):.3g} m/s against {np.mean(start):.3g} m/s")
    on_course, spread = ant.post_values("post_on_course"), ant.post_values("post_spread")
    progress = ant.config["task"].get("progress", "displacement")
    reads = f"P rewards {'progress towards the target' if progress == 'target' else 'displacement in any direction'}"
    if np.isfinite(on_course).all() and np.isfinite(spread).all():
        samples["004.fig5_toward_target"] = Sample(on_course, "replications", note=reads)
        samples["004.fig5_no_aggregation"] = Sample(spread / start_spread(ant.config["task"]), "replications",
                                                    note=f"spread at the end {np.mean(spread):.3g} m")
    elif ant.tracks is not None:  # a run from before on_course and spread were logged: its drawn episode
        episodes = [ant.tracks.episode(i)[0] for i in range(len(ant.tracks.replication))]
        drawn = f"the drawn episode of replications {ant.tracks.replication.tolist()} (tracks; not logged then)"
        samples["004.fig5_toward_target"] = Sample(
            [heading_to_target(xy, ant.tracks.target) for xy in episodes], "drawn episodes", note=f"{drawn}; {reads}")
        samples["004.fig5_no_aggregation"] = Sample([spread_ratio(xy) for xy in episodes], "drawn episodes",
                                                    note=f"{drawn}, {np.mean([len(x) for x in episodes]):.0f} frames")
    return samples


# -- the study's tables and figures ------------------------------------------------------------
def write_outputs(out_dir: Path, ant: AntRun) -> None:
    """``posteval.md`` (one row per replication), ``posteval.png`` (Figs. 2 and 3),
    ``components.png`` (the components over the evolution), ``tracks.png`` (Fig. 5)."""
    out_dir = Path(out_dir)
    f = ant.post_values("post_fitness_mean")
    fc = ant.post_values("post_fitness_mean", ant.post_center) if ant.post_center else np.full_like(f, np.nan)
    steps = ant.post_values("post_steps")
    cols = ("P", "D", "S", "J", "steps", "fallen", "travel", "spread", "on_course")
    rows = [[int(r["replication"]), float(f[i]), float(fc[i]), *(float(ant.post_values(f"post_{c}")[i]) for c in cols),
             float(ant.post_values("post_J")[i] / steps[i]), float(r["fitness_during_evolution"])]
            for i, r in enumerate(ant.post)]  # fmt: skip
    head = ant.post[0]
    table = markdown_table(["replication", f"F ({head['genome']})", "F (ES centre)", *cols, "J per step",
                            "F in evolution"], rows)  # fmt: skip
    std = float(np.std(f, ddof=1)) if f.size > 1 else 0.0
    (out_dir / "posteval.md").write_text(
        f"{table}\n\nPost-evaluation over {head['episodes']} episodes (seed {head['seed']}), generation "
        f"{head['generation']}: F {f.mean():.4g} +- {std:.3g} over {f.size} replications (best {f.max():.4g}, worst "
        f"{f.min():.4g}); the paper (30 replications, 5e7 evaluation steps): {AVG_F} +- {STD_F} (best {BEST_F}, "
        f"worst {WORST_F}). Components are per-ant sums over an episode; travel: how far the swarm's centre got; "
        f"spread: the mean distance between two ants where the episode ended (2.73 m on the start cross); "
        f"on_course: the cosine between an ant's course and the target's bearing, mean over the ants. "
        f"Read from {ant.source}.\n")  # fmt: skip
    fig, (ax2, ax3) = figure(2, 6.0, 4.0)
    reps = np.arange(1, f.size + 1)
    ax2.bar(reps, f, color="tab:blue", alpha=0.7, label=f"ours ({head['genome']} genome)")
    ax2.axhline(f.mean(), color="tab:blue", lw=1.2, label=f"ours: average {f.mean():.0f}")
    ax2.axhspan(AVG_F - STD_F, AVG_F + STD_F, color="tab:green", alpha=0.12, label="paper: AvgF +- StdF")
    ax2.axhline(AVG_F, color="tab:green", lw=1.2)
    ax2.set_xlabel("replication")
    ax2.set_ylabel(f"post-evaluated F ({head['episodes']} episodes)")
    ax2.set_title("Fig. 2: fitness per replication", fontsize=9)
    ax2.legend(fontsize=7)
    names = ("P", "D", "S", "J", "F")
    ax3.boxplot([ant.post_values(f"post_{c}") for c in names], showfliers=True)
    ax3.set_xticks(range(1, len(names) + 1), names)
    ax3.axhline(0.0, color="grey", lw=0.6)
    ax3.set_title(f"Fig. 3: components over {f.size} replications", fontsize=9)
    for ax in (ax2, ax3):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_dir / "posteval.png")
    plot_generations(ant.metrics, out_dir / "components.png", "eq. 6")
    if ant.tracks is not None:
        post_f = {int(r["replication"]): float(v) for r, v in zip(ant.post, f)}
        runs = {f"replication {int(r)}: F {post_f.get(int(r), math.nan):.0f}": ant.tracks.episode(i)
                for i, r in enumerate(ant.tracks.replication)}  # fmt: skip
        plot_tracks(runs, out_dir / "tracks.png")


STUDY = register_study(Study(
    name="ant_aggregation",
    seed="004",
    title="Five AntBullet robots evolved to aggregate while they locomote: post-evaluated fitness and its "
          "components (Figs. 2, 3), trajectories (Fig. 5)",
    paper="Pagliuca, Vitanza et al.",
    claims=CLAIMS,
    scenarios=(SCENARIO,),
    replications="30 (paper: Table 3, each stopped at 5e7 evaluation steps); 1 (default: the committed CPU run, "
                 "4800 s of wall clock; quick)",
    post_evaluation="each replication's best sample over 3 fresh episodes (the scenario's [post], key(seed + 1)), "
                    "and its ES centre over the same episodes (post_center/)",
    outputs=("evolution/ (a run directory of the one run loop)", "post_center/ (the ES centres' post-evaluation)",
             "posteval.md", "posteval.png (Figs. 2, 3)", "components.png", "tracks.npz", "tracks.png (Fig. 5)"),
    profiles={
        "quick": Profile("CI-sized: 1 replication x 2 generations of one pair on 5-step episodes (one physics step "
                         "a control step), 1 post-evaluation episode, no Fig. 5 recording; its cost is two MJX "
                         "compiles (a generation, the post-evaluation)"),
        "default": Profile("a CPU: 1 replication, eq. 6, stopped after 4800 s of wall clock (the protocol of the "
                           "committed run, mjx_ants_cpu/paper/); --resume goes on"),
        "paper": Profile("Table 3: 30 replications, each stopped at 5e7 evaluation steps (a GPU)",
                         replications=N_REPLICATIONS),
    },
    run=run,
    measure=measure,
))  # fmt: skip
