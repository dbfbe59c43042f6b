"""Experiment e of Ben Zion et al. (2023): decentralized social learning of phototaxis
(Fig. 7, eq. 6, "Distributed learning of a phototactic strategy").

The paper: robots start with random perceptron weights (0..255), estimate their reward
as the time average of their light sensor (eq. 6) and adopt the policy of a robot within
communication range that reports a higher reward. Experiments (N = 64) and simulations
reach F ~ 0.4 for both designs "after about tau ~ 300 to 400 from their
initialization"; "at later times (tau > 400) ... the fraction of aligners in the light
remained the same, whereas the swarm of fronters continued to crowd the lit region,
reaching F ~ 0.55. This effect is consistent with growing swarm size" (up to eight
times larger).

Modelled: :mod:`evojax_swarm.tasks.social_learning` (eq. 6 over a window of M samples,
messages within 7 cm, synchronous adoption) on the phototaxis arena of experiment c;
swarm sizes scale the arena as in experiment d (density and lit fraction fixed); the
designs share placements and initial policies (paired). Records: F(t) per swarm, the
share of robots carrying a correct policy (go in the dark, stop in the light), and the
adoptions per robot.

Assumed: the paper's time tau is read in units of the persistence time tau_P = 18 s, as
in Fig. 6F's "tau ~ 30 tau_p ~ 10 min": tau = 300-400 is t = 90-120 min, "tau > 400"
is t > 120 min; the claims are measured at N = 64 over those windows
(:data:`LEARNED_WINDOW_S`, :data:`LATE_FROM_S`). Algorithm S1 (Supplementary Materials)
is not available; the reward window M, the sampling period, the reading of adoption
(``inherit_reward``) and the integrator's settings (``arena.toml``) are ours. Robots: the
calibrated run-and-tumble of ``robots.toml`` (tau_P = 18 s with tau_run 2 s, tau_tumble
4 s); a robot whose policy stops it is the same disc with its motors off.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from evojax_swarm.studies import morphobots_common as mc
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, register_study

__all__ = ["SocialParams", "run", "measure", "STUDY"]

DESIGNS = mc.DESIGNS
STEM = "morphobots_social"
#: "after about tau ~ 300 to 400" (tau in units of tau_P = 18 s), s
LEARNED_WINDOW_S = (300 * mc.TAU_P_PAPER, 400 * mc.TAU_P_PAPER)
#: "at later times (tau > 400)", s; the late window runs from here to the end of the run
LATE_FROM_S = 400 * mc.TAU_P_PAPER
#: the late window must hold at least this much of the run, s
LATE_MIN_S = 600.0
#: the swarm size of the experiments the claims are measured at
CLAIM_N = 64


@dataclasses.dataclass(frozen=True)
class SocialParams:
    """``[experiment]`` of ``scenarios/morphobots/social.toml`` (units: m, s)."""

    sizes: tuple[int, ...]
    seeds: int
    arena_diameter: float
    spot_diameter: float
    duration: float
    record_dt: float
    chunk: float
    window: int
    sense_dt: float
    communication_range: float
    communication_capacity: int
    inherit_reward: bool
    sensor_noise: float
    dt: float
    k_rep: float
    capacity: int
    v0: float
    rot_diffusion: float
    tau_run: float
    tau_tumble: float
    pivot_reversal_rate: float
    stopped_mobility: float
    table_minutes: tuple[float, ...] = ()

    def __post_init__(self):
        if not self.sizes or self.seeds < 1:
            raise ValueError("sizes must be non-empty and seeds >= 1")


def run(ctx: StudyContext) -> dict:
    p, seed, _ = mc.read_experiment(ctx, "social", SocialParams)
    if ctx.resume and mc.results_path(ctx.out_dir, STEM) is not None:
        ctx.progress(f"{STEM}: results present, kept")
        return {}
    records, curves = [], {}
    for n in p.sizes:
        swarms, params, keys, (arena, spot) = mc.learning_batch(seed + n, n, DESIGNS, p.seeds, p)
        ctx.progress(f"social learning: N = {n} (D = {arena:.2f} m), {len(DESIGNS)} designs x {p.seeds} seeds, "
                     f"{p.duration} s")  # fmt: skip
        swarms, times, rec, info = mc.run_learning(swarms, params, keys, p.duration, p.record_dt, p.chunk, ctx.progress)
        shaped = {k: v.reshape(len(DESIGNS), p.seeds, -1) for k, v in rec.items()}
        curves[n] = (times, shaped)
        marks = mc.table_marks(p.table_minutes, times, p.record_dt)
        for k, d in enumerate(DESIGNS):
            lit = shaped["lit"][k]
            records.append({
                "experiment": "social", "n_agents": n, "design": d, "seeds": p.seeds,
                "arena_diameter_m": arena,
                **{f"F_{m:g}min": float(lit[:, mc.at_time(times, 60 * m)].mean()) for m in marks},
                "F_final": float(lit[:, -1].mean()), "F_final_sd": float(lit[:, -1].std()),
                "F_last10min": float(lit[:, times >= times[-1] - 600].mean()),
                "correct_initial": float(shaped["correct"][k, :, 0].mean()),
                "correct_final": float(shaped["correct"][k, :, -1].mean()),
                "adoptions_per_robot": float(shaped["adoptions"][k, :, -1].mean()),
                "info": info, "device": mc.device_label(),
                "curve_t_s": times, "curve_F_seeds": lit,  # F(t) of every swarm, paired across designs by seed
            })  # fmt: skip
    table, notes = _table(p, records)
    fig = _figure(p, curves) if ctx.draw else None
    return mc.write_results(ctx.out_dir, STEM, records, table, fig, notes)


def _table(p: SocialParams, records) -> tuple[str, str]:
    mins = [m for m in p.table_minutes if all(f"F_{m:g}min" in r for r in records)]
    rows = [[r["n_agents"], r["design"]] + [r[f"F_{m:g}min"] for m in mins]
            + [f"{r['F_last10min']:.2f}", f"{r['correct_initial']:.2f} → {r['correct_final']:.2f}",
               r["adoptions_per_robot"]] for r in records]  # fmt: skip
    table = mc.markdown_table(
        ["N", "design"] + [f"F({m:g} min)" for m in mins] + ["F, last 10 min", "correct policies", "adoptions/robot"],
        rows,
    )
    notes = (
        f"Reward: eq. 6 over a window of M = {p.window} samples every {p.sense_dt} s; messages within "
        f"{p.communication_range * 100:.0f} cm (centre to centre) right after each sample; "
        f"inherit_reward = {p.inherit_reward}. Arena scaled with N as in experiment d. Run-and-tumble: "
        f"{mc.motion_label(p)}. Means over {p.seeds} swarm(s) per design. The claims and their "
        "verdicts: fidelity.md."
    )
    return table, notes


def _figure(p: SocialParams, curves):
    fig, axes = mc.figure(2)
    styles = ["-", "--", "-.", ":"]
    for j, n in enumerate(p.sizes):
        times, shaped = curves[n]
        for k, d in enumerate(DESIGNS):
            axes[0].plot(times / 60, shaped["lit"][k].mean(0), color=mc.COLOURS[d], ls=styles[j % 4],
                         label=f"{d}s N={n}")  # fmt: skip
            axes[1].plot(times / 60, shaped["correct"][k].mean(0), color=mc.COLOURS[d], ls=styles[j % 4],
                         label=f"{d}s N={n}")  # fmt: skip
    for t in LEARNED_WINDOW_S:
        axes[0].axvline(t / 60, color="grey", lw=0.6, ls=":")
    axes[0].set_xlabel("t (min)")
    axes[0].set_ylabel("F")
    axes[0].set_ylim(0, 1)
    axes[0].set_title("Fig. 7H: social learning, F(t) (dotted: tau = 300, 400 tau_P)")
    axes[0].legend(fontsize=7)
    axes[0].grid(alpha=0.3)
    axes[1].set_xlabel("t (min)")
    axes[1].set_ylabel("share of correct policies")
    axes[1].set_ylim(0, 1)
    axes[1].set_title("go in the dark, stop in the light")
    axes[1].grid(alpha=0.3)
    fig.tight_layout()
    return fig


# -- claims ----------------------------------------------------------------------------------

CLAIMS = (
    Claim("003.fig7g_learned_fronters", "after tau ~ 300-400, swarms of fronters reach F ~ 0.4 (experiments and "
          "simulations)", "Fig. 7G-H", "F of fronters, N = 64, mean over t = 90-120 min (tau = 300-400 tau_P), "
          "per swarm", paper=0.4),
    Claim("003.fig7g_learned_aligners", "after tau ~ 300-400, swarms of aligners reach the same F ~ 0.4",
          "Fig. 7G-H", "F of aligners, N = 64, mean over t = 90-120 min (tau = 300-400 tau_P), per swarm", paper=0.4),
    Claim("003.fig7h_late_fronters", "at later times (tau > 400) fronters keep crowding the lit region, F ~ 0.55",
          "Fig. 7H", "F of fronters, N = 64, mean over t > 120 min (tau > 400 tau_P) to the end, per swarm",
          paper=0.55),
    Claim("003.fig7h_late_aligners", "at later times (tau > 400) the fraction of aligners in the light remains "
          "~0.4", "Fig. 7H", "F of aligners, N = 64, mean over t > 120 min (tau > 400 tau_P) to the end, per swarm",
          paper=0.4),
    Claim("003.fig7h_late_gap", "the difference between learning swarms of fronters and aligners grows with "
          "time: fronters ahead", "Fig. 7H", "F fronters - F aligners, N = 64, mean over t > 120 min, per pair of "
          "swarms (same placements and initial policies)", test="greater", threshold=0.0),
)  # fmt: skip


def _window_means(record: dict, lo: float, hi: float) -> np.ndarray | None:
    t = np.asarray(record["curve_t_s"], float)
    sel = (t >= lo) & (t <= hi)
    if not sel.any():
        return None
    return np.asarray(record["curve_F_seeds"], float)[:, sel].mean(axis=1)


@mc.measured
def measure(out_dir) -> dict[str, Sample]:
    """The claims from ``morphobots_social.jsonl``, at N = 64 (a run without it: its smallest
    swarm, noted), from each swarm's F(t).
    A run that does not reach a claim's window does not measure it (the committed
    40-min runs, written before the curves were kept, reach none)."""
    records = [r for r in mc.read_records(out_dir, STEM) if r.get("experiment") == "social" and "curve_t_s" in r]
    sizes = {r["n_agents"] for r in records}
    if not sizes:
        return {}
    n = CLAIM_N if CLAIM_N in sizes else min(sizes)  # a quick run has only a smaller swarm
    by = {r["design"]: r for r in records if r["n_agents"] == n}
    if set(by) != set(DESIGNS):
        return {}
    out = {}
    size = "" if n == CLAIM_N else f"N = {n}, not {CLAIM_N}"
    end = float(by["fronter"]["curve_t_s"][-1])
    reached = end + 1.0  # record times carry float32 rounding
    if reached >= LEARNED_WINDOW_S[1]:
        for d in DESIGNS:
            out[f"003.fig7g_learned_{d}s"] = Sample(_window_means(by[d], *LEARNED_WINDOW_S), "swarms", size)
    if reached >= LATE_FROM_S + LATE_MIN_S:
        late = {d: _window_means(by[d], LATE_FROM_S + 1e-6, end) for d in DESIGNS}
        note = "; ".join(x for x in (size, f"t = {LATE_FROM_S / 60:.0f}-{end / 60:.0f} min") if x)
        for d in DESIGNS:
            out[f"003.fig7h_late_{d}s"] = Sample(late[d], "swarms", note)
        out["003.fig7h_late_gap"] = Sample(late["fronter"] - late["aligner"], "pairs of swarms", note)
    return out


STUDY = register_study(Study(
    name="morphobots_social",
    seed="003",
    title="Decentralized social learning of phototaxis: F after learning and later, aligners vs fronters (Fig. 7)",
    paper=mc.PAPER,
    claims=CLAIMS,
    scenarios=("morphobots/social",),
    replications="learning swarms per design, paired by placement and initial policies: 2 (quick), 5 (default), "
                 "4 (paper; the paper averages four runs)",
    post_evaluation="none (online learning inside one long rollout; no Strategy)",
    outputs=("morphobots_social.jsonl", "morphobots_social.md", "morphobots_social.png"),
    profiles={
        "quick": Profile("32 robots, 4 min (smoke test: the claims' windows are not reached)"),
        "default": Profile("64 robots, 5 swarms per design, 150 min (tau = 500 tau_P; a CPU in minutes)"),
        "paper": Profile("N = 64, 128, 256, 512, 4 swarms per design, 150 min (a GPU)"),
    },
    run=run,
    measure=measure,
))  # fmt: skip
