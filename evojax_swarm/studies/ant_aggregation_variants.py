"""Beyond seed 004 (Pagliuca, Vitanza et al.): our fitness and sensor variants of the five
ants, side by side, and the one conjecture of the paper they test (§6).

Every variant is a scenario file of the one format (``scenarios/ant_aggregation_*.toml``,
each extending the paper's ``ant_aggregation.toml``) run through the one run loop into
``<variant>/`` of the study's directory, post-evaluated by its ``[post]`` (each
replication's best sample over 3 episodes), with the first post-evaluation episode of its
best post-evaluated replication recorded (``tracks_<variant>.npz``). The variants and why
each was tried (the reasoning and the runs: ``benchmarks/results/ANTS_HISTORY.md`` and the
README's ant sections) -- the names are those of the committed runs:

- ``paper``: eq. 6, the baseline (``ant_aggregation``);
- ``cohesion``: locomotion gated by eq. 5's kernel widened to 50 cm (``_variant``);
- ``formation``, ``formation_cap``, ``formation_net``: locomotion (and, for ``_net``, the
  joint-limit penalty) gated by the change of the distance error since the start;
- ``staged``: eq. 6 for 80 generations, then ``formation_cap`` from the same ES state;
- ``rendezvous``: a shared waypoint 10 m ahead, progress towards it, the widened kernel
  added; ``rendezvous_eq6``, its control under eq. 6; ``staged_rendezvous``:
  ``formation_net`` for 80 generations, then ``rendezvous``;
- ``mates``: a range-and-bearing sensor of the mates' centroid (the "communication
  mechanisms among the agents" of the paper's §6) with the widened kernel added to eq. 6;
  ``wide``, its blind control.

Profiles choose the variants: ``quick`` runs ``mates`` and ``wide`` (the pair the claim
needs) at the scenarios' quick size, with neither post-evaluation nor drawn episodes (each
an MJX compile per variant; the paper study's quick profile runs both through the same
code); ``default`` and ``paper`` run all eleven (``default``: one replication each, stopped
after 4800 s of wall clock; the committed CPU runs, ``benchmarks/results/mjx_ants_cpu/<variant>/``,
were stopped by budgets of 3500 to 7000 s).

The claim: §6's "introducing communication mechanisms among the agents could potentially
enhance the emergence of aggregation behavior", measured as how much farther apart blind
ants end their episodes than ants with the mate sensor: the population's mean ``spread``
over the last 10 generations of each evolution (every candidate's episode, so it needs no
post-evaluation). The other variants test no statement of the paper; they are the
comparison table and figures (``compare.md``, ``compare_components.png``,
``compare_tracks.png``). ``measure`` reads the run directories and, through the converter of
:mod:`.ant_aggregation_common`, the committed runs of ``benchmarks/mjx_ants.py reproduce``
(``<variant>/generations_<variant>.jsonl`` ...).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np

from evojax_swarm import experiment
from evojax_swarm.io.pictures import plot_tracks
from evojax_swarm.io.report import markdown_table
from evojax_swarm.studies.ant_aggregation_common import (
    COMPONENTS,
    GROUP,
    AntRun,
    by_replication,
    figure,
    plot_generations,
    read_run,
    record_tracks,
    write_tracks,
)
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, register_study
from evojax_swarm.studies.runner import load_study_scenario, run_scenario
from evojax_swarm.tasks.ant_aggregation import mean_pair_distance

__all__ = ["STUDY", "CLAIMS", "VARIANTS", "PROFILE_VARIANTS", "run", "measure", "read", "write_compare"]

#: variant (the committed runs' name) -> its scenario
VARIANTS: dict[str, str] = {
    "paper": "ant_aggregation", "cohesion": "ant_aggregation_variant", "formation": "ant_aggregation_formation",
    "formation_cap": "ant_aggregation_formation_cap", "formation_net": "ant_aggregation_formation_net",
    "staged": "ant_aggregation_staged", "rendezvous": "ant_aggregation_rendezvous",
    "rendezvous_eq6": "ant_aggregation_rendezvous_eq6", "staged_rendezvous": "ant_aggregation_staged_rendezvous",
    "mates": "ant_aggregation_mates", "wide": "ant_aggregation_wide",
}  # fmt: skip
#: which variants a profile runs
PROFILE_VARIANTS: dict[str, tuple[str, ...]] = {"quick": ("mates", "wide"), "default": tuple(VARIANTS),
                                                "paper": tuple(VARIANTS)}  # fmt: skip
#: the study's own overrides per profile (on top of each scenario's profile); quick: no
#: post-evaluation (one more MJX compile per variant; the claim reads the evolution)
PROFILE_EXTRA: dict[str, tuple[str, ...]] = {"default": ("budget_s=4800",), "quick": ("post.episodes=0",)}
#: profiles that record no episodes (tracks_<variant>.npz): each is one more MJX compile per variant
NO_TRACKS = ("quick",)
#: the claim's spread: the population's mean over this many last generations
LAST_GENERATIONS = 10

CLAIMS: tuple[Claim, ...] = (
    Claim(id="004.s6_communication", source="§6",
          statement="introducing communication mechanisms among the agents could potentially enhance the emergence "
                    "of aggregation behavior (a conjecture; tested with a mate sensor of ours)",
          quantity=f"the population's mean spread at the end of its episodes (mean distance between two ants) over "
                   f"the last {LAST_GENERATIONS} generations, without the mate sensor ('wide') over with it "
                   f"('mates'), per replication (paired by index)",
          test="greater", threshold=1.0),
)  # fmt: skip


def run(ctx: StudyContext) -> None:
    quiet = dataclasses.replace(ctx, draw=False)  # the drawn episode is the post-evaluation's, below
    extra = PROFILE_EXTRA.get(ctx.profile, ())
    variants = PROFILE_VARIANTS[ctx.profile]
    for variant in variants:
        scenario = VARIANTS[variant]
        run_dir = run_scenario(quiet, scenario, sub=variant, extra=extra)
        ant = read(ctx.out_dir, variant)
        if ant is None:
            continue
        plot_generations(ant.metrics, ctx.out_dir / f"components_{variant}.png", f"{variant} fitness")
        if not ant.post or ctx.profile in NO_TRACKS:
            continue
        f = ant.post_values("post_fitness_mean")
        best = int(np.argmax(f))
        genome = np.atleast_2d(np.load(run_dir / "post_genome.npy"))[best]
        task = experiment.build(load_study_scenario(ctx, scenario, extra)).task
        head = ant.post[0]
        write_tracks(ctx.out_dir / f"tracks_{variant}.npz",
                     record_tracks(task, genome, [best], head["seed"], head["episodes"]))
        ctx.progress(f"{variant}: post-evaluated F {np.mean(f):.4g}, the best replication {best} drawn")
    write_compare(ctx.out_dir, ctx.out_dir / "compare", variants)


def read(out_dir: Path, variant: str) -> AntRun | None:
    """One variant's evolution: ``<variant>/`` of a study directory (or of the committed runs)."""
    out_dir = Path(out_dir)
    return read_run(out_dir / variant, out_dir / variant, variant, VARIANTS[variant],
                    tracks=out_dir / f"tracks_{variant}.npz")  # fmt: skip


def last_spread(ant: AntRun, last: int = LAST_GENERATIONS) -> np.ndarray:
    """f64[R]: each replication's population mean ``spread`` over its ``last`` generations."""
    gens, table = by_replication(ant.metrics, "mean/spread")
    with warnings.catch_warnings():  # a run from before spread was logged: all NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(table[:, -last:], axis=1)


def measure(out_dir: Path) -> dict[str, Sample]:
    """The claim from ``mates/metrics.jsonl`` and ``wide/metrics.jsonl`` (or the committed
    ``mates/generations_mates.jsonl`` and ``wide/generations_wide.jsonl``)."""
    mates, wide = read(out_dir, "mates"), read(out_dir, "wide")
    if mates is None or wide is None:
        return {}
    with_sensor, blind = last_spread(mates), last_spread(wide)
    n = min(with_sensor.size, blind.size)
    gens = f"generations {mates.last_rows()[0]['generation']} (mates) and {wide.last_rows()[0]['generation']} (wide)"
    return {"004.s6_communication": Sample(blind[:n] / with_sensor[:n], "replications",
                                           note=f"spread {np.nanmean(blind):.3g} m blind, {np.nanmean(with_sensor):.3g} m "
                                                f"with the sensor, up to {gens}")}  # fmt: skip


# -- the comparison ------------------------------------------------------------------------
def _mean(values: np.ndarray) -> float:
    """The mean of the finite values, NaN (quietly) if there are none."""
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else math.nan


def _spread(ant: AntRun) -> tuple[float, float]:
    """Mean pair distance at the first and the last live frame of the variant's drawn episode."""
    if ant.tracks is None:
        return math.nan, math.nan
    xy = ant.tracks.episode(0)[0]
    return float(mean_pair_distance(xy[0])), float(mean_pair_distance(xy[-1]))


def write_compare(out_dir: Path, prefix: Path, variants=tuple(VARIANTS)) -> list[str]:
    """The variants found in ``out_dir`` side by side, from the files alone:
    ``<prefix>_components.png`` (best-of-generation components against evaluation steps),
    ``<prefix>_tracks.png`` (each variant's drawn episode) and ``<prefix>.md`` (post-evaluation
    means, and the swarm's spread at the start and end of the drawn episode). Returns the
    variants drawn."""
    found = {v: ant for v in variants if (ant := read(out_dir, v)) is not None}
    prefix = Path(prefix)
    if not found:
        return []
    fig, axes = figure(len(COMPONENTS), 3.4, 3.2)
    from matplotlib import colormaps

    colors = colormaps["tab20"].colors  # more variants than the default cycle's 10 colours
    rows, runs = [], {}
    for i, (v, ant) in enumerate(found.items()):
        color = colors[i % len(colors)]
        gens, steps = by_replication(ant.metrics, "eval_steps")
        stages = [r["stage"] for r in ant.metrics if "stage" in r]  # a staged run: where its own fitness starts
        own = min((r["generation"] for r in ant.metrics if r.get("stage") == max(stages)), default=None) if stages else None
        for ax, c in zip(axes, COMPONENTS):
            if own is not None and own > gens[0]:  # dotted: where the staged run's own fitness starts
                ax.axvline(np.nanmean(steps[:, gens.index(own)]), color=color, lw=0.8, ls=":")
            best = by_replication(ant.metrics, f"best/{c}")[1]
            if np.isnan(best).all():  # a component this variant's run did not log
                continue
            with warnings.catch_warnings():  # all-NaN columns: a staged run's first stage has no G
                warnings.simplefilter("ignore", RuntimeWarning)
                ax.plot(np.nanmean(steps, 0), np.nanmean(best, 0), color=color, label=f"{v} ({len(steps)} repl.)")
            ax.set_title(f"{c} (best of generation)", fontsize=9)
            ax.set_xlabel("evaluation steps")
            ax.grid(alpha=0.3)
        if ant.tracks is not None:
            runs[f"{v}: replication {int(ant.tracks.replication[0])}"] = ant.tracks.episode(0)
        post = [_mean(ant.post_values(f"post_{c}")) for c in COMPONENTS + ("steps",) + GROUP]
        rows.append([v, len(steps), gens[-1], float(np.nanmean(steps[:, -1])), *post, *_spread(ant)])
    axes[0].legend(fontsize=7)
    fig.suptitle("fitness components of each variant (mean over replications)", fontsize=9)
    fig.tight_layout()
    fig.savefig(f"{prefix}_components.png")
    if runs:
        plot_tracks(runs, f"{prefix}_tracks.png")
    header = ["variant", "replications", "generations", "evaluation steps", *(f"post {c}" for c in COMPONENTS),
              "post steps", "post travel (m)", "post spread (m)", "post on_course", "spread at start (m)",
              "spread at end (m)"]
    table = markdown_table(header, rows)
    Path(f"{prefix}.md").write_text(
        f"Post-evaluation means over replications ({out_dir}); per-ant sums over an episode. Post travel: how far "
        f"the swarm's centre got; post spread: the mean distance between two ants where the episode ended; post "
        f"on_course: the cosine between an ant's course and the target's bearing (–: a run from before they were "
        f"logged, or none post-evaluated). Spread at start / end: the same in the drawn episode "
        f"(tracks_<variant>.npz), at its first and last live frame (the 2 m start cross: 2.73 m; eq. 5's target: "
        f"1.5 m).\n\n{table}\n")  # fmt: skip
    return list(found)


STUDY = register_study(Study(
    name="ant_aggregation_variants",
    seed="004",
    title="Five ants beyond the paper: fitness variants (cohesion, formation*, staged*, rendezvous*) and a mate "
          "sensor against its blind control, side by side",
    paper="Pagliuca, Vitanza et al. (§6's conjecture; the variants are ours)",
    claims=CLAIMS,
    scenarios=tuple(VARIANTS.values()),
    replications="each scenario's own (1) for default and quick; paper: each scenario's paper profile (30)",
    post_evaluation="each replication's best sample over 3 fresh episodes (each scenario's [post], key(seed + 1)); "
                    "the best post-evaluated replication's first episode recorded; neither in quick",
    outputs=("<variant>/ (a run directory of the one run loop per variant)", "tracks_<variant>.npz",
             "components_<variant>.png", "compare.md", "compare_components.png", "compare_tracks.png"),
    profiles={
        "quick": Profile("CI-sized: mates and wide, 1 replication x 2 generations of one pair on 5-step episodes, "
                         "no post-evaluation, no drawn episodes; its cost is two MJX compiles"),
        "default": Profile("a CPU: all eleven variants, 1 replication each, each stopped after 4800 s of wall "
                           "clock (the committed runs in mjx_ants_cpu/: 3500 to 7000 s); --resume goes on"),
        "paper": Profile("all eleven at Table 3's protocol: 30 replications, 5e7 evaluation steps each (a GPU)"),
    },
    run=run,
    measure=measure,
))  # fmt: skip
