"""Experiment c of Ben Zion et al. (2023): collective phototaxis of 64 aligners vs 64
fronters (Fig. 6A-F, "Collective phototaxis in the presence of steric interactions").

The paper: N = 64 robots in a 150-cm arena with a flat lit spot of 36 cm (sigma = 6 %),
the calibrated policy (run-and-tumble in the dark, stop in the light), F(t) = N_1 / N
(eq. 5). "At early times (tau ~ 30 tau_p ~ 10 min), both designs show equal
performance, quantitatively consistent with a diffusion-limited reaction ... At later
times, fronters outperform aligners"; fronters "progressively push the perimeter
inward, constantly filling the bulk of the lit region", while aligners "keep
reorienting away from the robots at the perimeter, leaving a hollow in the lit region"
(Fig. 6B-E).

Modelled: eqs. 1-2 on active2d (soft discs, circular wall, a light spot of intensity 1
on a dark background), one random placement per seed shared by both designs (paired),
F recorded every ``record_dt``; the diffusion-limited (Smoluchowski) prediction beside
it, with this model's run-and-tumble diffusion constant and with the paper's fitted
D_eff = 4.22 cm²/s (printed "cm/s"). The hollow is measured as the share of the robots
in the light that sit within half the spot's radius (a quarter of its area: 0.25 if the
spot were filled evenly, 0 for a ring at the perimeter), at the end of the run.

Assumed (the paper gives none of them): the integrator's settings and rotational noise
(``scenarios/morphobots/arena.toml``), the light threshold 0.5 on a 0/1 reading, and
what a robot stopped in the light does when pushed (``stopped_mobility``, 1: as mobile
as a moving robot). Two run-and-tumble variants (``persistence_s``): the paper's
printed 2-s runs (a persistence time of 4.3 s in this model) and runs lengthened to
its measured tau_P ~ 18 s; the claims are measured on the latter.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from evojax_swarm.physics.active2d import render
from evojax_swarm.studies import morphobots_common as mc
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, register_study
from evojax_swarm.tasks.morphobots import diffusion_limited_fraction, run_and_tumble_diffusion, scaled_arena

__all__ = ["PhototaxisParams", "run", "measure", "STUDY"]

DESIGNS = mc.DESIGNS
STEM = "morphobots_phototaxis"
#: the paper's fitted diffusion constant of the diffusion-limited curve of Fig. 6F, m^2/s
D_EFF_PAPER = 4.22e-4
#: "at early times (tau ~ 30 tau_p ~ 10 min)": when the designs are compared as equal, s
EARLY_S = 600.0


@dataclasses.dataclass(frozen=True)
class PhototaxisParams:
    """``[experiment]`` of ``scenarios/morphobots/phototaxis.toml`` (units: m, s)."""

    n_agents: int
    arena_diameter: float
    spot_diameter: float
    threshold: float
    duration: float
    record_dt: float
    chunk: float
    seeds: int
    dt: float
    k_rep: float
    capacity: int
    v0: float
    rot_diffusion: float
    stopped_mobility: float
    persistence_s: tuple[float, ...]
    table_minutes: tuple[float, ...]
    scale_with_agents: bool = False
    kappa_factor: float = 1.0

    def __post_init__(self):
        if self.seeds < 1 or not self.persistence_s:
            raise ValueError("seeds must be >= 1 and persistence_s must name at least one variant")


def run(ctx: StudyContext) -> dict:
    p, seed, raw = mc.read_experiment(ctx, "phototaxis", PhototaxisParams)
    if ctx.resume and mc.results_path(ctx.out_dir, STEM) is not None:
        ctx.progress(f"{STEM}: results present, kept")
        return {}
    n, seeds = p.n_agents, p.seeds
    variants = list(p.persistence_s)
    arena, spot = (scaled_arena(n, arena_diameter=p.arena_diameter, spot_diameter=p.spot_diameter)
                   if p.scale_with_agents else (p.arena_diameter, p.spot_diameter))  # fmt: skip
    system = {"dt": p.dt, "k_rep": p.k_rep, "capacity": p.capacity, "v0": p.v0, "rot_diffusion": p.rot_diffusion}
    entries = [(d, {"tau_run": mc.tau_run_for(v, p.rot_diffusion)}) for v in variants for d in DESIGNS]
    batch = mc.phototaxis_batch(
        seed, n, entries, seeds, scale_with_agents=False, arena_diameter=arena, spot_diameter=spot,
        weights=(-1.0, p.threshold), stopped_mobility=p.stopped_mobility, kappa_factor=p.kappa_factor, **system,
    )  # fmt: skip
    ctx.progress(f"phototaxis: {len(variants)} run-and-tumbles x {len(DESIGNS)} designs x {seeds} seeds x N = {n}, "
                 f"{p.duration} s")  # fmt: skip
    batch, times, lit, info = mc.run_phototaxis(batch, p.duration, p.record_dt, chunk=p.chunk, progress=ctx.progress)
    lit = lit.reshape(len(variants), len(DESIGNS), seeds, -1)
    spot_r = spot / 2
    reach = arena / 2 - 0.024  # the centres' free disc
    d_ours = [run_and_tumble_diffusion(v0=p.v0, tau_run=mc.tau_run_for(v, p.rot_diffusion),
                                       rot_diffusion=p.rot_diffusion) for v in variants]  # fmt: skip
    smol = [diffusion_limited_fraction(times, d, reach, spot_r) for d in d_ours]
    smol_paper = diffusion_limited_fraction(times, D_EFF_PAPER, reach, spot_r)
    positions = np.asarray(batch.worlds.position).reshape(len(variants), len(DESIGNS), seeds, n, 2)
    inner = np.array([[[mc.inner_share(positions[j, i, s], spot_r) for s in range(seeds)]
                       for i in range(len(DESIGNS))] for j in range(len(variants))])  # fmt: skip
    labels = [mc.persistence_label(v) for v in variants]

    rows, records = [], []
    for t_min in mc.table_marks(p.table_minutes, times, p.record_dt):
        i = mc.at_time(times, 60 * t_min)
        row = [t_min]
        rec = {"experiment": "phototaxis", "t_min": t_min, "diffusion_limited_paper_D": float(smol_paper[i])}
        for j, lab in enumerate(labels):
            m, sd = lit[j, :, :, i].mean(-1), lit[j, :, :, i].std(-1)
            row += [f"{m[0]:.2f} ± {sd[0]:.2f}", f"{m[1]:.2f} ± {sd[1]:.2f}", float(smol[j][i])]
            rec[lab] = {"F": dict(zip(DESIGNS, m.tolist())), "F_sd": dict(zip(DESIGNS, sd.tolist())),
                        "F_seeds": dict(zip(DESIGNS, lit[j, :, :, i].tolist())),
                        "diffusion_limited": float(smol[j][i])}  # fmt: skip
        rows.append(row + [float(smol_paper[i])])
        records.append(rec)
    headers = ["t (min)"]
    for j, lab in enumerate(labels):
        headers += [f"F fronters, {lab}", f"F aligners, {lab}", f"diffusion-limited (D = {d_ours[j] * 1e4:.0f} cm²/s)"]
    headers += [f"diffusion-limited, paper D_eff = {D_EFF_PAPER * 1e4:.2f} cm²/s"]
    table = mc.markdown_table(headers, rows)
    summary_rows = []
    for j, lab in enumerate(labels):
        summary_rows += [
            [f"designs within 0.05 ({lab})", _equal_until(times, lit[j])],
            [f"F at the end, fronters vs aligners ({lab})", f"{lit[j, 0, :, -1].mean():.2f} vs {lit[j, 1, :, -1].mean():.2f}"],
            [f"lit robots in the inner half radius, 0.25 = even ({lab})",
             f"fronters {inner[j, 0].mean():.2f}, aligners {inner[j, 1].mean():.2f}"],
        ]  # fmt: skip
    summary_rows.append(["most robots in the light at once", f"F = {lit.max():.2f}"])
    table += "\n\n" + mc.markdown_table(["", "ours"], summary_rows)
    records.append({
        "experiment": "phototaxis", "summary": {r[0]: r[1] for r in summary_rows},
        "inner_share": dict(zip(labels, inner.mean(axis=-1).tolist())),
        "inner_share_seeds": {lab: dict(zip(DESIGNS, inner[j].tolist())) for j, lab in enumerate(labels)},
        "end_s": float(times[-1]),
        "F_end_seeds": {lab: dict(zip(DESIGNS, lit[j, :, :, -1].tolist())) for j, lab in enumerate(labels)},
        "F_early_seeds": {lab: dict(zip(DESIGNS, lit[j, :, :, mc.at_time(times, EARLY_S)].tolist()))
                          for j, lab in enumerate(labels)} if times[-1] >= EARLY_S - 0.5 * p.record_dt else {},
        "info": info, "device": mc.device_label(), "config": raw,
    })  # fmt: skip
    notes = (f"N = {n}, arena {arena * 100:.0f} cm, spot {spot * 100:.0f} cm, {seeds} placements shared by both designs "
             "(mean ± SD over them). The claims and their verdicts: fidelity.md.")  # fmt: skip
    fig = _figure(p, batch, times, lit, smol_paper, labels, arena, spot) if ctx.draw else None
    return mc.write_results(ctx.out_dir, STEM, records, table, fig, notes)


def _figure(p, batch, times, lit, smol_paper, labels, arena, spot):
    fig, axes = mc.figure(3, width=5.0)
    ax = axes[0]
    for j, lab in enumerate(labels):
        ls = "-" if j == len(labels) - 1 else "--"
        for k, d in enumerate(DESIGNS):
            m, sd = lit[j, k].mean(0), lit[j, k].std(0)
            ax.plot(times / 60, m, ls, color=mc.COLOURS[d], label=f"{d}s, {lab}")
            ax.fill_between(times / 60, m - sd, m + sd, color=mc.COLOURS[d], alpha=0.15, lw=0)
    ax.plot(times / 60, smol_paper, "k:", lw=1, label=f"diffusion-limited, paper's D_eff = {D_EFF_PAPER * 1e4:.2f} cm²/s")
    ax.set_xlabel("t (min)")
    ax.set_ylabel("F = N₁ / N (eq. 5)")
    ax.set_ylim(0, 1)
    ax.set_title(f"Fig. 6F: N = {p.n_agents}, D = {arena * 100:.0f} cm, b = {spot * 100:.0f} cm")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6)
    j = len(labels) - 1
    for k, d in enumerate(DESIGNS):
        idx = (j * len(DESIGNS) + k) * p.seeds
        one = jax.tree.map(lambda x: x[idx], batch.worlds)
        params = jax.tree.map(lambda x: x[idx], batch.params)
        fig_label = "C" if d == "fronter" else "E"
        render.draw(axes[1 + k], one, params, title=f"Fig. 6{fig_label}: {d}s, {labels[j]}, t = {times[-1] / 60:.0f} min")
    fig.tight_layout()
    return fig


def _equal_until(times, lit, tol: float = 0.05) -> str:
    """Last time (min) up to which the two designs' mean F differ by at most ``tol``."""
    gap = np.abs(lit[0].mean(0) - lit[1].mean(0))
    apart = np.flatnonzero(gap > tol)
    if len(apart) == 0:
        return f"over the whole {times[-1] / 60:.0f} min"
    return f"until {times[apart[0]] / 60:.1f} min"


# -- claims ----------------------------------------------------------------------------------

CLAIMS = (
    Claim("003.fig6f_early_equal", "at early times (~30 tau_p ~ 10 min) both designs show equal performance",
          "Fig. 6F", "abs(F fronters - F aligners) at 10 min, per placement (tau_P 18 s; 'equal': below 0.05, "
          "our tolerance)", test="less", threshold=0.05),
    Claim("003.fig6f_fronters_ahead", "at later times, fronters outperform aligners", "Fig. 6F",
          "F fronters - F aligners at the end of the run (40 min in the default profile), per placement "
          "(tau_P 18 s)", test="greater", threshold=0.0),
    Claim("003.fig6e_hollow", "aligners slide along the ring of taxied robots, leaving a hollow in the lit region",
          "Fig. 6D-E", "share of the aligners in the light within half the spot radius at the end (0.25: evenly "
          "filled; tau_P 18 s)", test="less", threshold=0.25),
    Claim("003.fig6c_fronters_fill", "fronters push their way in and fill the light spot; aligners leave it hollow",
          "Fig. 6B-E", "share of the lit robots within half the spot radius at the end, fronters - aligners, per "
          "placement (tau_P 18 s)", test="greater", threshold=0.0),
)  # fmt: skip


@mc.measured
def measure(out_dir) -> dict[str, Sample]:
    """The claims from ``morphobots_phototaxis.jsonl`` (the tau_P = 18 s variant), per
    placement. The committed format holds means over the placements only (n = 1); there
    "the end" is the last table row (30 min of a 40-min run)."""
    records = [r for r in mc.read_records(out_dir, STEM) if r.get("experiment") == "phototaxis"]
    label = mc.persistence_label(mc.TAU_P_PAPER)
    rows = [r for r in records if "t_min" in r and label in r]
    summary = next((r for r in records if "summary" in r), None)
    if not rows or summary is None:
        return {}
    out = {}
    if "F_end_seeds" in summary:
        end = summary["F_end_seeds"][label]
        inner = summary["inner_share_seeds"][label]
        out["003.fig6f_fronters_ahead"] = Sample(np.subtract(end["fronter"], end["aligner"]), "placements",
                                                 f"at {summary['end_s'] / 60:.0f} min")  # fmt: skip
        out["003.fig6e_hollow"] = Sample(inner["aligner"], "placements")
        out["003.fig6c_fronters_fill"] = Sample(np.subtract(inner["fronter"], inner["aligner"]), "placements")
        early = summary.get("F_early_seeds", {}).get(label)
        if early is not None:
            out["003.fig6f_early_equal"] = Sample(np.abs(np.subtract(early["fronter"], early["aligner"])), "placements")
        return out
    note = "committed format: means over the placements only (n = 1)"
    ten = [r for r in rows if abs(r["t_min"] - EARLY_S / 60) < 1e-6]
    if ten:
        f = ten[0][label]["F"]
        out["003.fig6f_early_equal"] = Sample([abs(f["fronter"] - f["aligner"])], "mean of placements", note)
    last = max(rows, key=lambda r: r["t_min"])
    f = last[label]["F"]
    out["003.fig6f_fronters_ahead"] = Sample([f["fronter"] - f["aligner"]], "mean of placements",
                                             f"{note}; at {last['t_min']:g} min, the last table row")  # fmt: skip
    fronter, aligner = summary["inner_share"][label]  # [fronters, aligners], means over the placements
    out["003.fig6e_hollow"] = Sample([aligner], "mean of placements", note)
    out["003.fig6c_fronters_fill"] = Sample([fronter - aligner], "mean of placements", note)
    return out


STUDY = register_study(Study(
    name="morphobots_phototaxis",
    seed="003",
    title="Collective phototaxis of 64 aligners vs 64 fronters: F(t), early equality, the hollow (Fig. 6A-F)",
    paper=mc.PAPER,
    claims=CLAIMS,
    scenarios=("morphobots/phototaxis",),
    replications="random placements shared by both designs: 2 (quick), 4 (default, as the paper's four "
                 "realizations), 8 (paper)",
    post_evaluation="none (no evolution: the calibrated policy simulated)",
    outputs=("morphobots_phototaxis.jsonl", "morphobots_phototaxis.md", "morphobots_phototaxis.png"),
    profiles={
        "quick": Profile("32 robots in a scaled arena, 60 s, tau_P 18 s only (smoke test: 10 min not reached)"),
        "default": Profile("64 robots, 40 min, 4 placements, both run-and-tumble variants (a CPU in about a minute)"),
        "paper": Profile("64 robots, 60 min, 8 placements"),
    },
    run=run,
    measure=measure,
))  # fmt: skip
