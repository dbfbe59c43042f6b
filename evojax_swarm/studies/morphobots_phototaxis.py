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
D_eff = 4.22 cm²/s (printed "cm/s"). The hollow is measured at the end of the run with
the spot cut into an inner disc and an outer ring of equal area: the share of the lit
robots in the inner half (0.5 if the spot is filled evenly, 0 for a ring at the
perimeter) and the area fraction covered in each half
(:func:`~evojax_swarm.studies.morphobots_common.half_spot_fractions`).

Robots: the calibrated run-and-tumble of ``robots.toml`` (tau_run 2 s, tau_tumble 4 s,
pivots at 45 deg/s reversing at the calibration's gamma: tau_P = 18 s). A robot
stopped in the light is the same disc with its motors off (mobility x
``stopped_mobility``). Assumed (the paper gives none of them): the integrator's
settings, contact stiffness and rotational noise (``arena.toml``, ``robots.toml``),
the light threshold 0.5 on a 0/1 reading, ``stopped_mobility = 1``. ``sweep`` (the
``sensitivity`` profile) runs more settings of those unstated numbers beside the base
one, every swarm of every setting in the same compiled call; the claims are measured
on the setting labelled ``base``.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from evojax_swarm.physics.active2d import render
from evojax_swarm.studies import morphobots_common as mc
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, command_line, register_study
from evojax_swarm.tasks.morphobots import diffusion_limited_fraction, run_and_tumble_diffusion, scaled_arena

__all__ = ["PhototaxisParams", "run", "measure", "STUDY"]

DESIGNS = mc.DESIGNS
STEM = "morphobots_phototaxis"
#: the paper's fitted diffusion constant of the diffusion-limited curve of Fig. 6F, m^2/s
D_EFF_PAPER = 4.22e-4
#: "at early times (tau ~ 30 tau_p ~ 10 min)": when the designs are compared as equal, s
EARLY_S = 600.0
#: the keys a sweep entry may set (per-swarm leaves of the integrator params, or kappa's factor)
SWEEP_KEYS = ("k_rep", "stopped_mobility", "pivot_reversal_rate", "kappa_factor", "rot_diffusion")
BASE = mc.SWEEP_BASE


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
    tau_run: float
    tau_tumble: float
    pivot_reversal_rate: float
    stopped_mobility: float
    table_minutes: tuple[float, ...]
    scale_with_agents: bool = False
    kappa_factor: float = 1.0
    #: the sensitivity profile's settings: each a table with a ``label`` and keys of SWEEP_KEYS
    sweep: tuple[dict, ...] = ()

    def __post_init__(self):
        if self.seeds < 1:
            raise ValueError("seeds must be >= 1")
        self.settings()  # a bad sweep entry is a ConfigError naming it, before anything runs

    def settings(self) -> dict[str, dict]:
        """label -> overrides: ``base`` (none) first, then the sweep's entries."""
        return mc.sweep_settings(self.sweep, SWEEP_KEYS)


def run(ctx: StudyContext) -> dict:
    p, seed, raw = mc.read_experiment(ctx, "phototaxis", PhototaxisParams)
    if ctx.resume and mc.results_path(ctx.out_dir, STEM) is not None:
        ctx.progress(f"{STEM}: results present, kept")
        return {}
    n, seeds = p.n_agents, p.seeds
    settings = p.settings()
    labels = list(settings)
    arena, spot = (scaled_arena(n, arena_diameter=p.arena_diameter, spot_diameter=p.spot_diameter)
                   if p.scale_with_agents else (p.arena_diameter, p.spot_diameter))  # fmt: skip
    system = {"dt": p.dt, "k_rep": p.k_rep, "capacity": p.capacity, "v0": p.v0, "rot_diffusion": p.rot_diffusion,
              **mc.motion(p)}  # fmt: skip
    entries = [(d, settings[lab]) for lab in labels for d in DESIGNS]
    batch = mc.phototaxis_batch(
        seed, n, entries, seeds, scale_with_agents=False, arena_diameter=arena, spot_diameter=spot,
        weights=(-1.0, p.threshold), kappa_factor=p.kappa_factor, **system,
    )  # fmt: skip
    ctx.progress(f"phototaxis: {len(labels)} setting(s) x {len(DESIGNS)} designs x {seeds} seeds x N = {n}, "
                 f"{p.duration} s, {mc.motion_label(p)}; one compiled call")  # fmt: skip
    batch, times, lit, info = mc.run_phototaxis(batch, p.duration, p.record_dt, chunk=p.chunk, progress=ctx.progress)
    lit = lit.reshape(len(labels), len(DESIGNS), seeds, -1)
    spot_r = spot / 2
    reach = arena / 2 - 0.024  # the centres' free disc
    d_ours = run_and_tumble_diffusion(v0=p.v0, tau_run=p.tau_run, tau_tumble=p.tau_tumble,
                                      rot_diffusion=p.rot_diffusion, reversal_rate=p.pivot_reversal_rate)  # fmt: skip
    smol = diffusion_limited_fraction(times, d_ours, reach, spot_r)
    smol_paper = diffusion_limited_fraction(times, D_EFF_PAPER, reach, spot_r)
    positions = np.asarray(batch.worlds.position).reshape(len(labels), len(DESIGNS), seeds, n, 2)
    halves = [[[mc.half_spot_fractions(positions[j, i, s], spot_r) for s in range(seeds)]
               for i in range(len(DESIGNS))] for j in range(len(labels))]  # fmt: skip

    def half(j, key):
        return {d: [h[key] for h in halves[j][i]] for i, d in enumerate(DESIGNS)}

    rows, records = [], []
    for t_min in mc.table_marks(p.table_minutes, times, p.record_dt):
        i = mc.at_time(times, 60 * t_min)
        m, sd = lit[0, :, :, i].mean(-1), lit[0, :, :, i].std(-1)
        rows.append([t_min, f"{m[0]:.2f} ± {sd[0]:.2f}", f"{m[1]:.2f} ± {sd[1]:.2f}", float(smol[i]),
                     float(smol_paper[i])])  # fmt: skip
        records.append({"experiment": "phototaxis", "setting": BASE, "t_min": t_min,
                        "F": dict(zip(DESIGNS, m.tolist())), "F_sd": dict(zip(DESIGNS, sd.tolist())),
                        "F_seeds": dict(zip(DESIGNS, lit[0, :, :, i].tolist())),
                        "diffusion_limited": float(smol[i]), "diffusion_limited_paper_D": float(smol_paper[i])})  # fmt: skip
    table = mc.markdown_table(["t (min)", "F fronters", "F aligners", f"diffusion-limited (D = {d_ours * 1e4:.1f} cm²/s)",
                               f"diffusion-limited, paper D_eff = {D_EFF_PAPER * 1e4:.2f} cm²/s"], rows)  # fmt: skip
    early_i = mc.at_time(times, EARLY_S) if times[-1] >= EARLY_S - 0.5 * p.record_dt else None
    sens_rows = []
    for j, lab in enumerate(labels):
        inner, cover_in, cover_out = half(j, "inner_share"), half(j, "inner_cover"), half(j, "outer_cover")
        end = lit[j, :, :, -1]
        records.append({
            "experiment": "phototaxis", "setting": lab, "summary": True, "overrides": settings[lab],
            "end_s": float(times[-1]), "F_end_seeds": dict(zip(DESIGNS, end.tolist())),
            "F_early_seeds": dict(zip(DESIGNS, lit[j, :, :, early_i].tolist())) if early_i is not None else {},
            "inner_share_seeds": inner, "inner_cover_seeds": cover_in, "outer_cover_seeds": cover_out,
            "equal_until": _equal_until(times, lit[j]),
            "curve_t_s": times, "curve_F_mean": dict(zip(DESIGNS, lit[j].mean(axis=1).tolist())),
            "info": info, "device": mc.device_label(), "machine": mc.machine_label(), "command": command_line(),
            "motion": mc.motion_label(p), "config": raw,
        })  # fmt: skip
        gap = end[0] - end[1]
        sens_rows.append([lab, ", ".join(f"{k}={v:g}" for k, v in settings[lab].items()) or "—",
                          f"{end[0].mean():.2f} ± {end[0].std():.2f}", f"{end[1].mean():.2f} ± {end[1].std():.2f}",
                          f"{gap.mean():+.3f} ± {gap.std(ddof=1) / np.sqrt(seeds) if seeds > 1 else 0:.3f}",
                          f"{np.mean(inner['fronter']):.2f} / {np.mean(inner['aligner']):.2f}",
                          f"{np.mean(cover_in['aligner']):.2f} / {np.mean(cover_out['aligner']):.2f}",
                          _equal_until(times, lit[j])])  # fmt: skip
    table += "\n\n" + mc.markdown_table(
        ["setting", "overrides", f"F fronters at {times[-1] / 60:.0f} min", "F aligners", "fronters - aligners (± SE)",
         "inner-half share of the lit, fronters / aligners (0.5 = even)", "aligners: inner / outer half covered",
         "designs within 0.05"], sens_rows)  # fmt: skip
    notes = (f"N = {n}, arena {arena * 100:.0f} cm, spot {spot * 100:.0f} cm, {seeds} placements shared by both designs "
             f"and all settings (mean ± SD over them). Robots: {mc.motion_label(p)}, k_rep {p.k_rep:g} N/m, dt {p.dt:g} s. "
             "Hollow: inner disc and outer ring of equal area. The claims and their verdicts: fidelity.md.")  # fmt: skip
    fig = _figure(p, batch, times, lit[0], smol, smol_paper, d_ours, arena, spot) if ctx.draw else None
    return mc.write_results(ctx.out_dir, STEM, records, table, fig, notes)


def _figure(p, batch, times, lit, smol, smol_paper, d_ours, arena, spot):
    fig, axes = mc.figure(3, width=5.0)
    ax = axes[0]
    for k, d in enumerate(DESIGNS):
        m, sd = lit[k].mean(0), lit[k].std(0)
        ax.plot(times / 60, m, "-", color=mc.COLOURS[d], label=f"{d}s ({p.seeds} placements, ± SD)")
        ax.fill_between(times / 60, m - sd, m + sd, color=mc.COLOURS[d], alpha=0.15, lw=0)
    ax.plot(times / 60, smol, "k--", lw=1, label=f"diffusion-limited, this model's D = {d_ours * 1e4:.1f} cm²/s")
    ax.plot(times / 60, smol_paper, "k:", lw=1, label=f"diffusion-limited, paper's D_eff = {D_EFF_PAPER * 1e4:.2f} cm²/s")
    ax.set_xlabel("t (min)")
    ax.set_ylabel("F = N₁ / N (eq. 5)")
    ax.set_ylim(0, 1)
    ax.set_title(f"Fig. 6F: N = {p.n_agents}, D = {arena * 100:.0f} cm, b = {spot * 100:.0f} cm")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6)
    for k, d in enumerate(DESIGNS):
        idx = k * p.seeds  # setting "base", first placement
        one = jax.tree.map(lambda x: x[idx], batch.worlds)
        params = jax.tree.map(lambda x: x[idx], batch.params)
        fig_label = "C" if d == "fronter" else "E"
        render.draw(axes[1 + k], one, params, title=f"Fig. 6{fig_label}: {d}s, t = {times[-1] / 60:.0f} min")
        axes[1 + k].add_patch(_circle(spot / 2 / np.sqrt(2)))
    fig.tight_layout()
    return fig


def _circle(r):
    from matplotlib.patches import Circle

    return Circle((0, 0), r, fill=False, ls=":", lw=0.8, ec="k")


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
          "Fig. 6F", "abs(F fronters - F aligners) at 10 min, per placement ('equal': below 0.05, our tolerance)",
          test="less", threshold=0.05),
    Claim("003.fig6f_fronters_ahead", "at later times, fronters outperform aligners", "Fig. 6F",
          "F fronters - F aligners at the end of the run (60 min in the default profile), per placement",
          test="greater", threshold=0.0),
    Claim("003.fig6e_hollow", "aligners slide along the ring of taxied robots, leaving a hollow in the lit region",
          "Fig. 6D-E", "share of the lit aligners in the inner half (by area) of the spot at the end (0.5: evenly "
          "filled), per placement", test="less", threshold=0.5),
    Claim("003.fig6c_fronters_fill", "fronters push their way in and fill the light spot; aligners leave it hollow",
          "Fig. 6B-E", "share of the lit robots in the inner half (by area) of the spot at the end, fronters - "
          "aligners, per placement", test="greater", threshold=0.0),
)  # fmt: skip


@mc.measured
def measure(out_dir) -> dict[str, Sample]:
    """The claims from ``morphobots_phototaxis.jsonl`` (the ``base`` setting), per placement."""
    records = [r for r in mc.read_records(out_dir, STEM) if r.get("experiment") == "phototaxis"]
    summary = next((r for r in records if r.get("summary") and r.get("setting") == BASE), None)
    if summary is None:
        return {}
    end, inner = summary["F_end_seeds"], summary["inner_share_seeds"]
    out = {
        "003.fig6f_fronters_ahead": Sample(np.subtract(end["fronter"], end["aligner"]), "placements",
                                           f"at {summary['end_s'] / 60:.0f} min"),
        "003.fig6e_hollow": Sample(inner["aligner"], "placements"),
        "003.fig6c_fronters_fill": Sample(np.subtract(inner["fronter"], inner["aligner"]), "placements"),
    }  # fmt: skip
    early = summary.get("F_early_seeds")
    if early:
        out["003.fig6f_early_equal"] = Sample(np.abs(np.subtract(early["fronter"], early["aligner"])), "placements")
    return out


STUDY = register_study(Study(
    name="morphobots_phototaxis",
    seed="003",
    title="Collective phototaxis of 64 aligners vs 64 fronters: F(t), early equality, the hollow (Fig. 6A-F)",
    paper=mc.PAPER,
    claims=CLAIMS,
    scenarios=("morphobots/phototaxis",),
    replications="random placements shared by both designs (and every sweep setting): 2 (quick), 8 (default, "
                 "the paper shows four realizations), 6 per setting (sensitivity)",
    post_evaluation="none (no evolution: the calibrated policy simulated)",
    outputs=("morphobots_phototaxis.jsonl", "morphobots_phototaxis.md", "morphobots_phototaxis.png"),
    profiles={
        "quick": Profile("32 robots in a scaled arena, 60 s, one sweep setting (smoke test: 10 min not reached)"),
        "default": Profile("64 robots, 60 min, 8 placements (a 2-core CPU in a few minutes)"),
        "paper": Profile("64 robots, 60 min, 16 placements"),
        "sensitivity": Profile("64 robots, 60 min, 6 placements x (base + 8 settings of stopped mobility, k_rep, "
                               "gamma, kappa), one compiled call"),
    },
    run=run,
    measure=measure,
))  # fmt: skip
