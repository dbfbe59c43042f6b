"""Experiment d: time for half of the swarm to reach the light, T_1/2, against N (Fig. 6G-H).

Ben Zion et al. (2023): "By simulating up to 8192 phototactic agents that follow
Eqs. 1 and 2, we find that a swarm of aligners becomes considerably slower to
phototaxis relative to an equivalent swarm of fronters. The typical time, T_1/2,
to have half of the swarm in the light grows much faster for aligners than for
fronters."

How the arena scales: the packing fraction (64 discs of 4.8 cm in 150 cm: 6.6 %)
and the lit fraction (sigma = 5.8 %) stay those of the 64-robot experiment, so
the arena's area grows as N: ``D = 150 cm sqrt(N / 64)``, ``b = 36 cm sqrt(N / 64)``
(:func:`~evojax_swarm.tasks.morphobots.scaled_arena`). At fixed density, the
diffusion-limited arrival alone makes T_1/2 grow as N (every length grows as
sqrt N, times as its square), so the table also gives ``T_1/2 * 64 / N`` and the
diffusion-limited T_1/2 from the Smoluchowski solution: what grows beyond N is
the steric, morphological slow-down.

Each size runs ``len(designs) x seeds`` swarms in one vmapped, compiled chunk
function, chunk after chunk until every swarm has F >= 1/2 or the horizon
``base_duration * N / 64`` (or the wall-clock budget per size) runs out; a swarm
that never reaches 1/2 is reported as censored (T_1/2 > the time simulated).

A study can be run in pieces (the small sizes on a CPU, the large ones on a GPU):
with ``keep = true`` the sizes already in the output ``.jsonl`` that were run with
the same physical parameters are kept, only the sizes asked for are (re)run, and the
table and figure cover both. Every record carries its mean F(t) curve for that.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from evojax_swarm.experiments import common
from evojax_swarm.experiments.phototaxis import COLOURS
from evojax_swarm.tasks.morphobots import (
    diffusion_limited_fraction,
    run_and_tumble_diffusion,
    scaled_arena,
)

__all__ = ["run"]

DESIGNS = ("fronter", "aligner")
#: what must agree for a size measured in another run to be kept (``keep = true``)
PHYSICS_KEYS = ("dt", "k_rep", "v0", "rot_diffusion", "stopped_mobility", "persistence_s", "threshold",
                "arena_diameter", "spot_diameter")  # fmt: skip


def _stem(profile: str) -> str:
    return "morphobots_scaling" + ("" if profile == "default" else f"_{profile}")


def _kept_records(out_dir, profile, cfg, physics, progress) -> list[dict]:
    """Records of earlier runs in ``out_dir`` with the same physics (and a curve)."""
    path = Path(out_dir) / f"{_stem(profile)}.jsonl"
    if not cfg.get("keep") or not path.exists():
        return []
    kept, skipped = [], set()
    for line in path.read_text().splitlines():
        r = _nan_for_null(json.loads(line))
        if r.get("physics") == physics and "curve_t_s" in r and r["n_agents"] not in cfg["sizes"]:
            kept.append(r)
        elif r["n_agents"] not in cfg["sizes"]:
            skipped.add(r["n_agents"])
    if skipped:
        progress(f"scaling: not keeping N = {sorted(skipped)} from {path} (other parameters or no F(t) curve)")
    if kept:
        progress(f"scaling: keeping N = {sorted({r['n_agents'] for r in kept})} from {path}")
    return kept


def _diffusion_half_time(n, cfg, d_coef) -> float:
    arena, spot = scaled_arena(n, arena_diameter=cfg["arena_diameter"], spot_diameter=cfg["spot_diameter"])
    t = np.linspace(0, 4 * cfg["base_duration"] * n / 64, 4001)
    f = diffusion_limited_fraction(t, d_coef, arena / 2 - 0.024, spot / 2)
    return common.half_time(t, f)


def run(out_dir, profile: str = "default", overrides=(), progress=print) -> dict:
    cfg = common.load_params("scaling", profile, overrides)
    system = {k: cfg[k] for k in ("dt", "k_rep", "capacity", "v0", "rot_diffusion")}
    system["tau_run"] = common.tau_run_for(cfg["persistence_s"], cfg["rot_diffusion"])
    d_coef = run_and_tumble_diffusion(v0=cfg["v0"], tau_run=system["tau_run"], rot_diffusion=cfg["rot_diffusion"])
    seeds = cfg["seeds"]
    physics = {k: cfg[k] for k in PHYSICS_KEYS}
    records = _kept_records(out_dir, profile, cfg, physics, progress)
    curves = {r["n_agents"]: _curve_of(records, r["n_agents"]) for r in records}
    paths = None
    for n in cfg["sizes"]:
        n_seeds = seeds if n <= cfg["many_seeds_up_to"] else cfg["seeds_large"]
        batch = common.phototaxis_batch(
            cfg["seed"] + n, n, DESIGNS, n_seeds, weights=(-1.0, cfg["threshold"]),
            stopped_mobility=cfg["stopped_mobility"],
            arena_diameter=cfg["arena_diameter"], spot_diameter=cfg["spot_diameter"], **system,
        )  # fmt: skip
        horizon = cfg["base_duration"] * n / 64
        arena, spot = scaled_arena(n, arena_diameter=cfg["arena_diameter"], spot_diameter=cfg["spot_diameter"])
        progress(f"scaling: N = {n} (D = {arena:.2f} m, b = {spot:.2f} m), {2 * n_seeds} swarms, horizon {horizon:.0f} s")
        stop = lambda f: bool(np.all(np.max(f, axis=1) >= 0.5))  # noqa: E731
        _, times, lit, info = common.run_phototaxis(
            batch, horizon, cfg["record_dt"] * n / 64, chunk=cfg["chunk"] * n / 64, stop=stop,
            max_wall_s=cfg["max_wall_s_per_size"], progress=progress,
        )  # fmt: skip
        lit = lit.reshape(len(DESIGNS), n_seeds, -1)
        curves[n] = (times, lit.mean(axis=1, keepdims=True))
        t_diff = _diffusion_half_time(n, cfg, d_coef)
        for k, d in enumerate(DESIGNS):
            halves = [common.half_time(times, lit[k, s]) for s in range(n_seeds)]
            reached = [h for h in halves if not math.isnan(h)]
            records.append({
                "experiment": "scaling", "n_agents": n, "design": d, "arena_diameter_m": arena,
                "spot_diameter_m": spot, "seeds": n_seeds, "t_half_s": halves,
                "t_half_mean_s": float(np.mean(reached)) if len(reached) == n_seeds else math.nan,
                "censored": n_seeds - len(reached), "simulated_s": float(times[-1]),
                "t_half_diffusion_limited_s": t_diff, "F_final": float(lit[k, :, -1].mean()),
                "info": info, "device": common.device_label(), "physics": physics,
                "curve_t_s": times, "curve_F_mean": lit[k].mean(axis=0),
            })  # fmt: skip

        # Written after every size: a run cut short keeps the sizes it finished.
        paths = _report(out_dir, profile, cfg, sorted(curves), records, curves, system, d_coef)
    return {"paths": paths, "records": records}


def _nan_for_null(x):
    """JSON lines store NaN (censored T_1/2) as null: read it back as NaN."""
    if isinstance(x, dict):
        return {k: _nan_for_null(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_nan_for_null(v) for v in x]
    return math.nan if x is None else x


def _curve_of(records, n):
    """``(times, lit[design, 1, T])`` of size ``n`` from its records' mean curves."""
    by = {r["design"]: r for r in records if r["n_agents"] == n}
    return np.asarray(by[DESIGNS[0]]["curve_t_s"]), np.stack([np.asarray(by[d]["curve_F_mean"])[None] for d in DESIGNS])


def _report(out_dir, profile, cfg, sizes, records, curves, system, d_coef) -> dict:
    """Table, notes and figure of the sizes done so far (rewritten after every size)."""
    rows = []
    by = {(r["n_agents"], r["design"]): r for r in records}
    for n in sizes:
        f, al = by[(n, "fronter")], by[(n, "aligner")]

        def fmt(r):
            if r["censored"]:
                done = [h for h in r["t_half_s"] if not math.isnan(h)]
                return f"> {r['simulated_s']:.0f} ({r['censored']}/{r['seeds']} censored" + (
                    f"; others {np.mean(done):.0f})" if done else ")")
            return f"{r['t_half_mean_s']:.0f} ± {np.std(r['t_half_s']):.0f}"

        ratio = al["t_half_mean_s"] / f["t_half_mean_s"] if not (al["censored"] or f["censored"]) else math.nan
        rows.append([n, f"{f['arena_diameter_m']:.2f}", f"{f['spot_diameter_m']:.2f}", fmt(f), fmt(al),
                     f["t_half_mean_s"] * 64 / n, al["t_half_mean_s"] * 64 / n, ratio,
                     f["t_half_diffusion_limited_s"]])  # fmt: skip
    table = common.markdown_table(
        ["N", "D (m)", "b (m)", "T½ fronters (s)", "T½ aligners (s)", "fronters T½·64/N", "aligners T½·64/N",
         "aligners / fronters", "diffusion-limited T½ (s)"],
        rows,
    )  # fmt: skip
    table += "\n\n" + common.markdown_table(
        ["", "paper (Fig. 6G-H)", "ours"],
        [["T½ against N, aligners", cfg["paper"]["aligners"], _trend(records, "aligner")],
         ["T½ against N, fronters", cfg["paper"]["fronters"], _trend(records, "fronter")]],
    )  # fmt: skip

    fig, axes = common.figure(2)
    styles = ["-", "--", "-.", ":"]
    for j, n in enumerate(sizes):
        times, lit = curves[n]
        shade = 0.3 + 0.7 * j / max(1, len(sizes) - 1)  # larger N: darker
        for k, d in enumerate(DESIGNS):
            axes[0].plot(times * 64 / n / 60, lit[k].mean(0), color=COLOURS[d], ls=styles[j % 4], lw=1,
                         alpha=shade, label=f"{d}s N={n}")  # fmt: skip
    axes[0].axhline(0.5, color="k", lw=0.5)
    axes[0].set_xlabel("t · 64/N (min)")
    axes[0].set_ylabel("F")
    axes[0].set_title("Fig. 6G: F(t), time rescaled by N/64")
    axes[0].legend(fontsize=6, ncol=2)
    axes[0].grid(alpha=0.3)
    records = sorted(records, key=lambda r: r["n_agents"])
    for d in DESIGNS:
        rs = [r for r in records if r["design"] == d]
        ns = [r["n_agents"] for r in rs]
        th = [r["t_half_mean_s"] for r in rs]
        axes[1].plot(ns, th, "o-", color=COLOURS[d], label=f"{d}s")
        cens = [(r["n_agents"], r["simulated_s"]) for r in rs if r["censored"]]
        if cens:
            axes[1].plot(*zip(*cens), "^", color=COLOURS[d], mfc="none", label=f"{d}s: > time simulated")
    ns = np.asarray(sizes)
    axes[1].plot(ns, [by[(n, "fronter")]["t_half_diffusion_limited_s"] for n in ns], "k--", lw=1,
                 label="diffusion-limited (∝ N)")  # fmt: skip
    axes[1].set_xscale("log", base=2)
    axes[1].set_yscale("log")
    axes[1].set_xlabel("N (arena area ∝ N)")
    axes[1].set_ylabel("T½ (s)")
    axes[1].set_title("Fig. 6H: time to half the swarm in the light")
    axes[1].legend(fontsize=7)
    axes[1].grid(alpha=0.3, which="both")
    fig.tight_layout()
    notes = (
        "Arena and spot diameters grow as sqrt(N/64) from 150 cm and 36 cm (density 6.6 % and lit fraction 5.8 % "
        "fixed). Censored: the swarm had not reached F = 1/2 by the end of the time simulated. Run-and-tumble: "
        f"{common.persistence_label(cfg['persistence_s'])} (tau_run = {system['tau_run']:.2f} s, "
        f"D = {d_coef * 1e4:.0f} cm²/s)."
    )
    paths = common.write_results(out_dir, _stem(profile), records, table, fig, notes)
    return paths


def _trend(records, design) -> str:
    rs = sorted((r for r in records if r["design"] == design), key=lambda r: r["n_agents"])
    if len(rs) < 2:
        return "one size only"
    a, b = rs[0], rs[-1]
    if math.isnan(a["t_half_mean_s"]):
        return "censored at the smallest size"
    if math.isnan(b["t_half_mean_s"]):
        return f"{a['n_agents']} -> {b['n_agents']}: {a['t_half_mean_s']:.0f} s -> > {b['simulated_s']:.0f} s (censored)"
    growth = b["t_half_mean_s"] / a["t_half_mean_s"]
    return (f"{a['n_agents']} -> {b['n_agents']}: x{growth:.1f} (N grew x{b['n_agents'] / a['n_agents']:.0f}; "
            f"T½·64/N x{growth * a['n_agents'] / b['n_agents']:.2f})")  # fmt: skip
