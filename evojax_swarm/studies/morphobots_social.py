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

``sweep`` (the ``sensitivity`` profile): settings of what the paper leaves open, the
learning rule's (M, the reading of adoption, the light sensor's noise) and the robots'
(how a stopped robot slides, the contact stiffness, kappa), every one beside the base
setting in one compiled call (the rule and the integrator's numbers are per-swarm
leaves); the claims are measured on the base setting, the others are a map.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from evojax_swarm.studies import morphobots_common as mc
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, register_study
from evojax_swarm.tasks.social_learning import LearningRule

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
#: the keys a sweep entry may set: the learning rule's and per-swarm numbers of the integrator
SWEEP_KEYS = mc.RULE_KEYS + ("k_rep", "stopped_mobility", "pivot_reversal_rate", "kappa_factor", "rot_diffusion")
BASE = mc.SWEEP_BASE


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
    #: the sensitivity profile's settings: each a table with a ``label`` and keys of SWEEP_KEYS
    sweep: tuple[dict, ...] = ()

    def __post_init__(self):
        if not self.sizes or self.seeds < 1:
            raise ValueError("sizes must be non-empty and seeds >= 1")
        for overrides in self.settings().values():  # a bad sweep entry is a ConfigError naming it, before a run
            LearningRule.make(**{k: overrides.get(k, getattr(self, k)) for k in mc.RULE_KEYS})

    def settings(self) -> dict[str, dict]:
        """label -> overrides: ``base`` (none) first, then the sweep's entries."""
        return mc.sweep_settings(self.sweep, SWEEP_KEYS)


def run(ctx: StudyContext) -> dict:
    p, seed, _ = mc.read_experiment(ctx, "social", SocialParams)
    if ctx.resume and mc.results_path(ctx.out_dir, STEM) is not None:
        ctx.progress(f"{STEM}: results present, kept")
        return {}
    settings = p.settings()
    labels = list(settings)
    entries = [(d, settings[lab]) for lab in labels for d in DESIGNS]
    records, curves = [], {}
    for n in p.sizes:
        swarms, params, keys, (arena, spot) = mc.learning_batch(seed + n, n, entries, p.seeds, p)
        ctx.progress(f"social learning: N = {n} (D = {arena:.2f} m), {len(labels)} setting(s) x {len(DESIGNS)} "
                     f"designs x {p.seeds} seeds, {p.duration} s; one compiled call")  # fmt: skip
        swarms, times, rec, info = mc.run_learning(swarms, params, keys, p.duration, p.record_dt, p.chunk, ctx.progress)
        shaped = {k: v.reshape(len(labels), len(DESIGNS), p.seeds, -1) for k, v in rec.items()}
        curves[n] = (times, {k: v[0] for k, v in shaped.items()})
        marks = mc.table_marks(p.table_minutes, times, p.record_dt)
        for j, lab in enumerate(labels):
            for k, d in enumerate(DESIGNS):
                lit = shaped["lit"][j, k]
                records.append({
                    "experiment": "social", "setting": lab, "overrides": settings[lab], "n_agents": n, "design": d,
                    "seeds": p.seeds, "arena_diameter_m": arena,
                    **{f"F_{m:g}min": float(lit[:, mc.at_time(times, 60 * m)].mean()) for m in marks},
                    "F_final": float(lit[:, -1].mean()), "F_final_sd": float(lit[:, -1].std()),
                    "F_last10min": float(lit[:, times >= times[-1] - 600].mean()),
                    "correct_initial": float(shaped["correct"][j, k, :, 0].mean()),
                    "correct_final": float(shaped["correct"][j, k, :, -1].mean()),
                    "stop_in_dark_initial": float(shaped["stop_in_dark"][j, k, :, 0].mean()),
                    "stop_in_dark_final": float(shaped["stop_in_dark"][j, k, :, -1].mean()),
                    "adoptions_per_robot": float(shaped["adoptions"][j, k, :, -1].mean()),
                    "info": info, "device": mc.device_label(),
                    "curve_t_s": times, "curve_F_seeds": lit,  # F(t) of every swarm, paired across designs by seed
                })  # fmt: skip
    table, notes = _table(p, records)
    if len(labels) > 1:
        table += "\n\n" + _sweep_table(p, records)
    fig = _figure(p, curves, records if len(labels) > 1 else None) if ctx.draw else None
    return mc.write_results(ctx.out_dir, STEM, records, table, fig, notes)


def _base(records) -> list[dict]:
    """The records of the base setting (runs written before sweeps have no ``setting``)."""
    return [r for r in records if r.get("setting", BASE) == BASE]


def _table(p: SocialParams, records) -> tuple[str, str]:
    records = _base(records)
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


def _sweep_table(p: SocialParams, records) -> str:
    """Per setting, at the claims' size: F over the claims' windows (the paper: 0.4 learned,
    then fronters 0.55 and aligners 0.4), the late gap, and the policies at the end."""
    n = CLAIM_N if any(r["n_agents"] == CLAIM_N for r in records) else min(r["n_agents"] for r in records)
    rows = []
    for lab in dict.fromkeys(r["setting"] for r in records):
        by = {r["design"]: r for r in records if r["setting"] == lab and r["n_agents"] == n}
        win = {d: _claim_windows(by[d]) for d in DESIGNS}
        learned = [win[d][0] for d in DESIGNS]
        late = [win[d][1] for d in DESIGNS]
        gap = late[0] - late[1] if late[0] is not None and late[1] is not None else None
        rows.append([lab, ", ".join(f"{k}={v}" for k, v in by["fronter"]["overrides"].items()) or "—",
                     *(_mean_sd(x) for x in learned), *(_mean_sd(x) for x in late),
                     _mean_sd(gap, se=True, signed=True),
                     " / ".join(f"{by[d]['correct_final']:.2f}" for d in DESIGNS),
                     " / ".join(f"{by[d].get('stop_in_dark_final', float('nan')):.2f}" for d in DESIGNS),
                     " / ".join(f"{by[d]['adoptions_per_robot']:.1f}" for d in DESIGNS)])  # fmt: skip
    lo, hi = (t / 60 for t in LEARNED_WINDOW_S)
    return mc.markdown_table(
        ["setting", "overrides", f"F fronters, {lo:.0f}-{hi:.0f} min (paper 0.4)", "F aligners (0.4)",
         f"F fronters, > {LATE_FROM_S / 60:.0f} min (0.55)", "F aligners (0.4)", "late gap (± SE; > 0)",
         "correct policies at the end, f / a", "stop in the dark, f / a", "adoptions per robot, f / a"],
        rows)  # fmt: skip


def _claim_windows(record: dict) -> tuple:
    """Per swarm: mean F over the learned window and over the late one (None if not reached)."""
    end = float(record["curve_t_s"][-1]) + 1.0
    learned = _window_means(record, *LEARNED_WINDOW_S) if end >= LEARNED_WINDOW_S[1] else None
    late = _window_means(record, LATE_FROM_S + 1e-6, end) if end >= LATE_FROM_S + LATE_MIN_S else None
    return learned, late


def _mean_sd(x, se: bool = False, signed: bool = False) -> str:
    if x is None:
        return "not reached"
    x = np.asarray(x, float)
    spread = x.std(ddof=1) / np.sqrt(len(x)) if se and len(x) > 1 else x.std()
    return f"{x.mean():{'+' if signed else ''}.2f} ± {spread:.2f}"


def _figure(p: SocialParams, curves, sweep_records=None):
    fig, axes = mc.figure(3 if sweep_records else 2)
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
    if sweep_records:
        _sweep_panel(axes[2], sweep_records)
    fig.tight_layout()
    return fig


def _sweep_panel(ax, records):
    """F over the late window per setting and design (each swarm a dot, the mean a bar),
    beside the paper's 0.55 (fronters) and 0.4 (aligners)."""
    n = CLAIM_N if any(r["n_agents"] == CLAIM_N for r in records) else min(r["n_agents"] for r in records)
    labels = list(dict.fromkeys(r["setting"] for r in records))
    for j, lab in enumerate(labels):
        for k, d in enumerate(DESIGNS):
            r = next(r for r in records if r["setting"] == lab and r["design"] == d and r["n_agents"] == n)
            learned, late = _claim_windows(r)
            vals = late if late is not None else learned
            if vals is None:
                continue
            x = j + (k - 0.5) * 0.3
            ax.bar(x, np.mean(vals), 0.28, color=mc.COLOURS[d], alpha=0.35, label=f"{d}s" if j == 0 else None)
            ax.plot(np.full(len(vals), x), vals, ".", color=mc.COLOURS[d], ms=4)
    ax.axhline(0.55, color=mc.COLOURS["fronter"], ls="--", lw=0.8, label="paper: fronters 0.55")
    ax.axhline(0.4, color=mc.COLOURS["aligner"], ls="--", lw=0.8, label="paper: aligners 0.4")
    ax.set_xticks(range(len(labels)), labels, rotation=45, ha="right", fontsize=7)
    ax.set_ylabel(f"F, t > {LATE_FROM_S / 60:.0f} min")
    ax.set_ylim(0, 1)
    ax.set_title(f"sensitivity: N = {n}, per swarm")
    ax.legend(fontsize=6)
    ax.grid(alpha=0.3, axis="y")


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
    records = _base([r for r in mc.read_records(out_dir, STEM) if r.get("experiment") == "social" and "curve_t_s" in r])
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
        "sensitivity": Profile("N = 64, 150 min, the base setting and the sweep's, 4 swarms per design each, in "
                               "one compiled call (a CPU in about half an hour)"),
    },
    run=run,
    measure=measure,
))  # fmt: skip
