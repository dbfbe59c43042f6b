"""Experiment c: collective phototaxis of 64 aligners vs 64 fronters (Fig. 6A-F).

Ben Zion et al. (2023), "Collective phototaxis in the presence of steric
interactions": N = 64 robots in a 150-cm arena with a flat lit spot of 36 cm
(sigma = 6 %), the calibrated policy (run-and-tumble in the dark, stop in the
light), F(t) = N_1 / N (eq. 5) for both designs, against the diffusion-limited
(Smoluchowski) prediction. The paper: both designs equal at early times (about
10 min, when the first layer of robots lines the spot's perimeter), fronters
ahead later; aligners leave a hollow in the spot, fronters fill it.

Ours also measures the hollow: the share of the robots in the light that sit in
the inner half of the spot's radius (a quarter of its area: 0.25 if the spot
were filled evenly, 0 for a ring at the perimeter).
"""

from __future__ import annotations

import jax
import numpy as np

from evojax_swarm.experiments import common
from evojax_swarm.physics.active2d import render
from evojax_swarm.tasks.morphobots import diffusion_limited_fraction, run_and_tumble_diffusion

__all__ = ["run", "inner_share"]

DESIGNS = ("fronter", "aligner")
COLOURS = {"fronter": render.FRONTER, "aligner": render.ALIGNER}


def inner_share(position: np.ndarray, spot_radius: float) -> float:
    """Share of the lit robots (centre in the spot) within half the spot radius."""
    r = np.linalg.norm(position, axis=-1)
    lit = r <= spot_radius
    return float(np.sum(r <= spot_radius / 2) / max(np.sum(lit), 1))


def run(out_dir, profile: str = "default", overrides=(), progress=print) -> dict:
    cfg = common.load_params("phototaxis", profile, overrides)
    n, seeds = cfg["n_agents"], cfg["seeds"]
    variants = list(cfg["persistence_s"])
    system = {k: cfg[k] for k in ("dt", "k_rep", "capacity", "v0", "rot_diffusion")}
    entries = [(d, {"tau_run": common.tau_run_for(v, cfg["rot_diffusion"])}) for v in variants for d in DESIGNS]
    batch = common.phototaxis_batch(
        cfg["seed"], n, entries, seeds, scale_with_agents=False,
        arena_diameter=cfg["arena_diameter"], spot_diameter=cfg["spot_diameter"],
        weights=(-1.0, cfg["threshold"]), stopped_mobility=cfg["stopped_mobility"], **system,
    )  # fmt: skip
    progress(f"phototaxis: {len(variants)} run-and-tumbles x {len(DESIGNS)} designs x {seeds} seeds x N = {n}, "
             f"{cfg['duration']} s")  # fmt: skip
    batch, times, lit, info = common.run_phototaxis(
        batch, cfg["duration"], cfg["record_dt"], chunk=cfg["chunk"], progress=progress
    )
    lit = lit.reshape(len(variants), len(DESIGNS), seeds, -1)
    arena_r, spot_r = cfg["arena_diameter"] / 2, cfg["spot_diameter"] / 2
    reach = arena_r - 0.024  # the centres' free disc
    d_paper = cfg["paper"]["diffusion_cm2_per_s"] * 1e-4
    d_ours = [run_and_tumble_diffusion(v0=cfg["v0"], tau_run=common.tau_run_for(v, cfg["rot_diffusion"]),
                                       rot_diffusion=cfg["rot_diffusion"]) for v in variants]  # fmt: skip
    smol = [diffusion_limited_fraction(times, d, reach, spot_r) for d in d_ours]
    smol_paper = diffusion_limited_fraction(times, d_paper, reach, spot_r)
    positions = np.asarray(batch.worlds.position).reshape(len(variants), len(DESIGNS), seeds, n, 2)
    hollow = [[float(np.mean([inner_share(positions[j, i, s], spot_r) for s in range(seeds)]))
               for i in range(len(DESIGNS))] for j in range(len(variants))]  # fmt: skip
    labels = [common.persistence_label(v) for v in variants]

    marks = [t for t in cfg["table_minutes"] if t * 60 <= times[-1] + 1e-6]
    rows, records = [], []
    for t_min in marks:
        i = int(np.argmin(np.abs(times - 60 * t_min)))
        row = [t_min]
        rec = {"experiment": "phototaxis", "t_min": t_min, "diffusion_limited_paper_D": float(smol_paper[i])}
        for j, lab in enumerate(labels):
            m, sd = lit[j, :, :, i].mean(-1), lit[j, :, :, i].std(-1)
            row += [f"{m[0]:.2f} ± {sd[0]:.2f}", f"{m[1]:.2f} ± {sd[1]:.2f}", float(smol[j][i])]
            rec[lab] = {"F": dict(zip(DESIGNS, m.tolist())), "F_sd": dict(zip(DESIGNS, sd.tolist())),
                        "diffusion_limited": float(smol[j][i])}  # fmt: skip
        rows.append(row + [float(smol_paper[i])])
        records.append(rec)
    headers = ["t (min)"]
    for j, lab in enumerate(labels):
        headers += [f"F fronters, {lab}", f"F aligners, {lab}", f"diffusion-limited (D = {d_ours[j] * 1e4:.0f} cm²/s)"]
    headers += [f"diffusion-limited, paper D_eff = {d_paper * 1e4:.2f} cm²/s"]
    table = common.markdown_table(headers, rows)
    paper = cfg["paper"]
    summary_rows = []
    for j, lab in enumerate(labels):
        summary_rows += [
            [f"designs equal at early times ({lab})", f"until ~{paper['equal_until_min']} min",
             _equal_until(times, lit[j])],
            [f"F at the end, fronters vs aligners ({lab})", "fronters ahead (Fig. 6F)",
             f"{lit[j, 0, :, -1].mean():.2f} vs {lit[j, 1, :, -1].mean():.2f}"],
            [f"lit robots in the inner half radius, 0.25 = even ({lab})", "fronters fill, aligners leave a hollow",
             f"fronters {hollow[j][0]:.2f}, aligners {hollow[j][1]:.2f}"],
        ]  # fmt: skip
    summary_rows.append(["most the spot holds", f"~{paper['max_fraction']:.0%} (about 50 robots)",
                         f"max F seen {lit.max():.2f}"])  # fmt: skip
    table += "\n\n" + common.markdown_table(["", "paper", "ours"], summary_rows)
    records.append({"experiment": "phototaxis", "summary": {r[0]: r[2] for r in summary_rows},
                    "inner_share": dict(zip(labels, hollow)), "info": info, "device": common.device_label(),
                    "config": {k: v for k, v in cfg.items() if k != "paper"}})  # fmt: skip

    fig, axes = common.figure(3, width=5.0)
    ax = axes[0]
    for j, lab in enumerate(labels):
        ls = "-" if j == len(labels) - 1 else "--"
        for k, d in enumerate(DESIGNS):
            m, sd = lit[j, k].mean(0), lit[j, k].std(0)
            ax.plot(times / 60, m, ls, color=COLOURS[d], label=f"{d}s, {lab}")
            ax.fill_between(times / 60, m - sd, m + sd, color=COLOURS[d], alpha=0.15, lw=0)
    ax.plot(times / 60, smol_paper, "k:", lw=1, label=f"diffusion-limited, paper's D_eff = {d_paper * 1e4:.2f} cm²/s")
    ax.set_xlabel("t (min)")
    ax.set_ylabel("F = N₁ / N (eq. 5)")
    ax.set_ylim(0, 1)
    ax.set_title(f"Fig. 6F: N = {n}, D = {cfg['arena_diameter'] * 100:.0f} cm, b = {cfg['spot_diameter'] * 100:.0f} cm")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6)
    j = len(variants) - 1
    for k, d in enumerate(DESIGNS):
        idx = (j * len(DESIGNS) + k) * seeds
        one = jax.tree.map(lambda x: x[idx], batch.worlds)
        params = jax.tree.map(lambda x: x[idx], batch.params)
        fig_label = "C" if d == "fronter" else "E"
        render.draw(axes[1 + k], one, params, title=f"Fig. 6{fig_label}: {d}s, {labels[j]}, t = {times[-1] / 60:.0f} min")
    fig.tight_layout()
    paths = common.write_results(out_dir, _stem(profile), records, table, fig)
    return {"paths": paths, "times": times, "lit": lit, "info": info}


def _equal_until(times, lit, tol: float = 0.05) -> str:
    """Last time (min) up to which the two designs' mean F differ by at most ``tol``."""
    gap = np.abs(lit[0].mean(0) - lit[1].mean(0))
    apart = np.flatnonzero(gap > tol)
    if len(apart) == 0:
        return f"equal (within {tol}) over the whole {times[-1] / 60:.0f} min"
    return f"within {tol} until {times[apart[0]] / 60:.1f} min"


def _stem(profile: str) -> str:
    return "morphobots_phototaxis" + ("" if profile == "default" else f"_{profile}")
