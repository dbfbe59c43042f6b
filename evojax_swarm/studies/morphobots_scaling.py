"""Experiment d of Ben Zion et al. (2023): the time for half of the swarm to reach the
light, T_1/2, against the swarm size N (Fig. 6G-H).

The paper: "By simulating up to 8192 phototactic agents that follow Eqs. 1 and 2, we
find that a swarm of aligners (kappa > 0) becomes considerably slower to phototaxis
relative to an equivalent swarm of fronters (kappa < 0). The typical time, T_1/2, to
have half of the swarm in the light grows much faster for aligners than for fronters";
Fig. 6H: T_1/2 "grows rapidly for an increasingly larger swarm of aligners while having
only a small effect on a swarm of fronters of similar size".

Modelled: the calibrated phototaxis of experiment c (run-and-tumble in the dark, stop
in the light) at N = 64 ... 8192. The paper does not say how its arena grew with N;
here the packing fraction (64 discs of 4.8 cm in 150 cm: 6.6 %) and the lit fraction
(5.8 %) stay those of the 64-robot experiment, so ``D = 150 cm sqrt(N / 64)`` and
``b = 36 cm sqrt(N / 64)`` (:func:`~evojax_swarm.tasks.morphobots.scaled_arena`). At
fixed density the diffusion-limited arrival alone makes T_1/2 grow as N (every length
grows as sqrt N, times as its square), so the table also gives ``T_1/2 * 64 / N`` and
the diffusion-limited T_1/2 of the Smoluchowski solution: what grows beyond N is the
steric, morphological slow-down. Each size runs ``2 x seeds`` swarms (placements
shared by both designs: paired) in one vmapped, compiled chunk function, chunk after
chunk until every swarm has F >= 1/2 or the horizon ``base_duration * N / 64`` (or the
wall-clock budget per size) runs out; a swarm that never reaches 1/2 is censored.

Assumed: the arena scaling above, and the settings of experiment c (``arena.toml``);
``stopped_mobility`` and ``kappa_factor`` scale what the paper does not give or gives
per design. The ``sensitivity`` profile maps the aligner / fronter T_1/2 ratio at one
size over those unstated parameters (:func:`sensitivity`), as DESIGN.md's calibration
rule asks of a claim that fails.

A run can be made in pieces (the small sizes on a CPU, the large ones on a GPU): with
``keep = true`` (or ``--resume``) the sizes already in the output ``.jsonl`` that were
run with the same physical parameters are kept, only the others are run, and the table
and figure cover both. Every record carries its mean F(t) curve for that. A size's
state is written after every chunk (``morphobots_scaling_N<n>.partial.npz``); with
``--resume`` a size the wall-clock budget cut short is continued from it (on any
device) instead of being recorded as censored, and the sizes after it wait for the
next piece.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from evojax_swarm.config import ConfigError
from evojax_swarm.studies import morphobots_common as mc
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, command_line, register_study
from evojax_swarm.tasks.morphobots import (
    diffusion_limited_fraction,
    kappa_of,
    run_and_tumble_diffusion,
    scaled_arena,
)

__all__ = ["ScalingParams", "run", "run_sizes", "partial_path", "sensitivity", "measure", "STUDY"]

DESIGNS = mc.DESIGNS
STEM = "morphobots_scaling"
SENSITIVITY_STEM = "morphobots_scaling_sensitivity"
#: what must agree for a size measured in another run to be kept (``keep = true``)
PHYSICS_KEYS = ("dt", "k_rep", "v0", "rot_diffusion", *mc.MOTION_KEYS, "threshold", "arena_diameter",
                "spot_diameter")  # fmt: skip
#: the keys a sweep entry may set (per-swarm leaves of the integrator params, or kappa's factor)
SWEEP_KEYS = ("k_rep", "stopped_mobility", "pivot_reversal_rate", "kappa_factor", "rot_diffusion")


@dataclasses.dataclass(frozen=True)
class ScalingParams:
    """``[experiment]`` of ``scenarios/morphobots/scaling.toml`` (units: m, s; times at N = 64,
    scaled by N / 64)."""

    sizes: tuple[int, ...]
    seeds: int
    many_seeds_up_to: int
    seeds_large: int
    arena_diameter: float
    spot_diameter: float
    threshold: float
    base_duration: float
    record_dt: float
    chunk: float
    max_wall_s_per_size: float
    dt: float
    k_rep: float
    capacity: int
    v0: float
    rot_diffusion: float
    tau_run: float
    tau_tumble: float
    pivot_reversal_rate: float
    stopped_mobility: float
    kappa_factor: float = 1.0
    keep: bool = False
    #: the sensitivity profile's settings: each a table with a ``label`` and experiment keys
    sweep: tuple[dict, ...] = ()

    def __post_init__(self):
        if not self.sizes or self.seeds < 1 or self.seeds_large < 1:
            raise ValueError("sizes must be non-empty and seeds, seeds_large >= 1")

    def physics(self) -> dict:
        """The keys a kept size must agree on; kappa only where it differs from Table 1's."""
        out = {k: getattr(self, k) for k in PHYSICS_KEYS}
        if self.kappa_factor != 1.0:
            out["kappa_factor"] = self.kappa_factor
        return out


def _kept_records(path: Path, p: ScalingParams, run_sizes_: list[int], keep: bool, progress) -> list[dict]:
    """Records of earlier runs in ``path`` with the same physics (and a curve), for the
    sizes not run now."""
    if not keep or not path.exists():
        return []
    kept, skipped = [], set()
    physics = p.physics()
    for line in path.read_text().splitlines():
        r = mc.nan_for_null(json.loads(line))
        if r.get("physics") == physics and "curve_t_s" in r and r["n_agents"] not in run_sizes_:
            kept.append(r)
        elif r["n_agents"] not in run_sizes_:
            skipped.add(r["n_agents"])
    if skipped:
        progress(f"scaling: not keeping N = {sorted(skipped)} from {path} (other parameters or no F(t) curve)")
    if kept:
        progress(f"scaling: keeping N = {sorted({r['n_agents'] for r in kept})} from {path}")
    return kept


def _diffusion(p) -> float:
    return run_and_tumble_diffusion(v0=p.v0, tau_run=p.tau_run, tau_tumble=p.tau_tumble, rot_diffusion=p.rot_diffusion,
                                    reversal_rate=p.pivot_reversal_rate)  # fmt: skip


def _diffusion_half_time(n, p: ScalingParams, d_coef) -> float:
    arena, spot = scaled_arena(n, arena_diameter=p.arena_diameter, spot_diameter=p.spot_diameter)
    t = np.linspace(0, 4 * p.base_duration * n / 64, 4001)
    f = diffusion_limited_fraction(t, d_coef, arena / 2 - 0.024, spot / 2)
    return mc.half_time(t, f)


def _done_sizes(path: Path, p: ScalingParams) -> set[int]:
    """Sizes in ``path`` with both designs, the same physics and a curve."""
    if not path.exists():
        return set()
    have: dict[int, set] = {}
    for line in path.read_text().splitlines():
        r = json.loads(line)
        if r.get("physics") == p.physics() and "curve_t_s" in r:
            have.setdefault(r["n_agents"], set()).add(r["design"])
    return {n for n, d in have.items() if d == set(DESIGNS)}


def run_sizes(p: ScalingParams, seed: int, out_dir: Path, *, resume: bool = False, draw: bool = True,
              progress=print) -> list[dict]:
    """T_1/2 of both designs at every size of ``p.sizes``; writes ``morphobots_scaling.*``
    into ``out_dir`` after every size (a run cut short keeps the sizes it finished)."""
    path = Path(out_dir) / f"{STEM}.jsonl"
    sizes = list(p.sizes)
    if resume:
        done = _done_sizes(path, p)
        if done & set(sizes):
            progress(f"scaling: N = {sorted(done & set(sizes))} already done, kept")
        sizes = [n for n in sizes if n not in done]
    system = {"dt": p.dt, "k_rep": p.k_rep, "capacity": p.capacity, "v0": p.v0, "rot_diffusion": p.rot_diffusion,
              **mc.motion(p)}  # fmt: skip
    d_coef = _diffusion(p)
    records = _kept_records(path, p, sizes, p.keep or resume, progress)
    curves = {r["n_agents"]: _curve_of(records, r["n_agents"]) for r in records}
    for n in sizes:
        n_seeds = p.seeds if n <= p.many_seeds_up_to else p.seeds_large
        batch = mc.phototaxis_batch(
            seed + n, n, DESIGNS, n_seeds, weights=(-1.0, p.threshold), kappa_factor=p.kappa_factor, arena_diameter=p.arena_diameter, spot_diameter=p.spot_diameter, **system,
        )  # fmt: skip
        horizon = p.base_duration * n / 64
        arena, spot = scaled_arena(n, arena_diameter=p.arena_diameter, spot_diameter=p.spot_diameter)
        progress(f"scaling: N = {n} (D = {arena:.2f} m, b = {spot:.2f} m), {2 * n_seeds} swarms, horizon {horizon:.0f} s")
        stop = lambda f: bool(np.all(np.max(f, axis=1) >= 0.5))  # noqa: E731
        partial = partial_path(out_dir, n)
        _, times, lit, info = mc.run_phototaxis(
            batch, horizon, p.record_dt * n / 64, chunk=p.chunk * n / 64, stop=stop,
            max_wall_s=p.max_wall_s_per_size, progress=progress, checkpoint=partial, resume=resume or p.keep,
        )  # fmt: skip
        if not info["complete"] and resume:
            progress(f"scaling: N = {n} cut short by the wall-clock budget at t = {times[-1]:.0f} s; its state is "
                     f"in {partial}: --resume continues it (the sizes after it wait)")  # fmt: skip
            break
        partial.unlink(missing_ok=True)
        lit = lit.reshape(len(DESIGNS), n_seeds, -1)
        curves[n] = (times, lit.mean(axis=1, keepdims=True))
        t_diff = _diffusion_half_time(n, p, d_coef)
        for k, d in enumerate(DESIGNS):
            halves = [mc.half_time(times, lit[k, s]) for s in range(n_seeds)]
            reached = [h for h in halves if not math.isnan(h)]
            records.append({
                "experiment": "scaling", "n_agents": n, "design": d, "arena_diameter_m": arena,
                "spot_diameter_m": spot, "seeds": n_seeds, "t_half_s": halves,
                "t_half_mean_s": float(np.mean(reached)) if len(reached) == n_seeds else math.nan,
                "censored": n_seeds - len(reached), "simulated_s": float(times[-1]),
                "t_half_diffusion_limited_s": t_diff, "F_final": float(lit[k, :, -1].mean()),
                "info": info, "device": mc.device_label(), "machine": mc.machine_label(),
                "command": command_line(), "physics": p.physics(),
                "kappa_per_m": p.kappa_factor * kappa_of(d),
                "curve_t_s": times, "curve_F_mean": lit[k].mean(axis=0),
            })  # fmt: skip
        _report(out_dir, p, sorted(curves), records, curves, system, d_coef, draw)
    if not sizes and records:
        _report(out_dir, p, sorted(curves), records, curves, system, d_coef, draw)
    return records


def partial_path(out_dir, n: int) -> Path:
    """The state of size ``n`` while it runs (removed once the size is done)."""
    return Path(out_dir) / f"{STEM}_N{n}.partial.npz"


def run(ctx: StudyContext) -> dict:
    p, seed, _ = mc.read_experiment(ctx, "scaling", ScalingParams)
    if p.sweep:
        return sensitivity(ctx, p, seed)
    run_sizes(p, seed, ctx.out_dir, resume=ctx.resume, draw=ctx.draw, progress=ctx.progress)
    return {}


def _curve_of(records, n):
    """``(times, lit[design, 1, T])`` of size ``n`` from its records' mean curves."""
    by = {r["design"]: r for r in records if r["n_agents"] == n}
    return np.asarray(by[DESIGNS[0]]["curve_t_s"]), np.stack([np.asarray(by[d]["curve_F_mean"])[None] for d in DESIGNS])


def _report(out_dir, p: ScalingParams, sizes, records, curves, system, d_coef, draw: bool) -> dict:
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
    table = mc.markdown_table(
        ["N", "D (m)", "b (m)", "T½ fronters (s)", "T½ aligners (s)", "fronters T½·64/N", "aligners T½·64/N",
         "aligners / fronters", "diffusion-limited T½ (s)"],
        rows,
    )  # fmt: skip
    table += "\n\n" + mc.markdown_table(
        ["", "ours"], [["T½ against N, aligners", _trend(records, "aligner")],
                       ["T½ against N, fronters", _trend(records, "fronter")]],
    )  # fmt: skip
    notes = (
        "Arena and spot diameters grow as sqrt(N/64) from 150 cm and 36 cm (density 6.6 % and lit fraction 5.8 % "
        "fixed). Censored: the swarm had not reached F = 1/2 by the end of the time simulated. Run-and-tumble: "
        f"{mc.motion_label(p)} (D = {d_coef * 1e4:.1f} cm²/s). T½ ± SD over the placements; the figure's bands: "
        "95 % t-intervals of the mean. The claims and their verdicts: fidelity.md."
    )
    fig = _figure(sizes, records, curves, by) if draw else None
    return mc.write_results(out_dir, STEM, sorted(records, key=lambda r: r["n_agents"]), table, fig, notes)


def _figure(sizes, records, curves, by):
    fig, axes = mc.figure(2)
    styles = ["-", "--", "-.", ":"]
    for j, n in enumerate(sizes):
        times, lit = curves[n]
        shade = 0.3 + 0.7 * j / max(1, len(sizes) - 1)  # larger N: darker
        for k, d in enumerate(DESIGNS):
            axes[0].plot(times * 64 / n / 60, lit[k].mean(0), color=mc.COLOURS[d], ls=styles[j % 4], lw=1,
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
        axes[1].plot([r["n_agents"] for r in rs], [r["t_half_mean_s"] for r in rs], "o-", color=mc.COLOURS[d],
                     label=f"{d}s")  # fmt: skip
        band = [(r["n_agents"], *_t_interval(r["t_half_s"])) for r in rs if not r["censored"] and r["seeds"] > 1]
        if band:
            ns_, lo, hi = zip(*band)
            axes[1].fill_between(ns_, lo, hi, color=mc.COLOURS[d], alpha=0.2, lw=0, label=f"{d}s, 95 % CI")
        cens = [(r["n_agents"], r["simulated_s"]) for r in rs if r["censored"]]
        if cens:
            axes[1].plot(*zip(*cens), "^", color=mc.COLOURS[d], mfc="none", label=f"{d}s: > time simulated")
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
    return fig


def _t_interval(values) -> tuple[float, float]:
    """95 % t-interval of the mean of ``values``."""
    from scipy import stats

    v = np.asarray(values, float)
    half = stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v))
    return float(v.mean() - half), float(v.mean() + half)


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


# -- the sensitivity map (profile "sensitivity") ---------------------------------------------


def sensitivity(ctx: StudyContext, p: ScalingParams, seed: int) -> dict:
    """T_1/2 of both designs at one size for the base parameters and every entry of
    ``p.sweep`` (keys of :data:`SWEEP_KEYS`), every swarm of every setting in one compiled
    call (the placements shared by all): one row per setting in
    ``morphobots_scaling_sensitivity.jsonl``."""
    if len(p.sizes) != 1:
        raise ConfigError(f"experiment.sweep: one size, got sizes = {list(p.sizes)}")
    settings = mc.sweep_settings(p.sweep, SWEEP_KEYS, error=ConfigError)
    n, n_seeds = p.sizes[0], p.seeds
    labels = list(settings)
    system = {"dt": p.dt, "k_rep": p.k_rep, "capacity": p.capacity, "v0": p.v0, "rot_diffusion": p.rot_diffusion,
              **mc.motion(p)}  # fmt: skip
    entries = [(d, settings[lab]) for lab in labels for d in DESIGNS]
    batch = mc.phototaxis_batch(seed + n, n, entries, n_seeds, weights=(-1.0, p.threshold), kappa_factor=p.kappa_factor,
                                arena_diameter=p.arena_diameter, spot_diameter=p.spot_diameter, **system)  # fmt: skip
    ctx.progress(f"sensitivity: N = {n}, {len(labels)} settings x {len(DESIGNS)} designs x {n_seeds} placements, "
                 "one compiled call")  # fmt: skip
    stop = lambda f: bool(np.all(np.max(f, axis=1) >= 0.5))  # noqa: E731
    t0 = time.perf_counter()
    _, times, lit, info = mc.run_phototaxis(batch, p.base_duration * n / 64, p.record_dt * n / 64,
                                            chunk=p.chunk * n / 64, stop=stop, max_wall_s=p.max_wall_s_per_size,
                                            progress=ctx.progress)  # fmt: skip
    wall = time.perf_counter() - t0
    lit = lit.reshape(len(labels), len(DESIGNS), n_seeds, -1)
    t_diff = _diffusion_half_time(n, p, _diffusion(p))
    ctx.out_dir.mkdir(parents=True, exist_ok=True)
    path = Path(ctx.out_dir) / f"{SENSITIVITY_STEM}.jsonl"
    with open(path, "w") as fh:
        for j, label in enumerate(labels):
            halves = {d: [mc.half_time(times, lit[j, k, s]) for s in range(n_seeds)] for k, d in enumerate(DESIGNS)}
            mean = {d: float(np.mean(h)) if np.all(np.isfinite(h)) else math.nan for d, h in halves.items()}
            ratio = mc.paired_ratio(halves["aligner"], halves["fronter"])
            row = {
                "label": label, "n_agents": n, "overrides": settings[label],
                "kappa_factor": settings[label].get("kappa_factor", p.kappa_factor),
                "physics": {**p.physics(), **settings[label]}, "seeds": n_seeds,
                "t_half_fronter_s": halves["fronter"], "t_half_aligner_s": halves["aligner"],
                "t_half_fronter_mean_s": mean["fronter"], "t_half_aligner_mean_s": mean["aligner"],
                "censored_fronter": int(np.sum(np.isnan(halves["fronter"]))),
                "censored_aligner": int(np.sum(np.isnan(halves["aligner"]))),
                "ratio_aligner_over_fronter_per_placement": ratio,
                "F_final_fronter": float(lit[j, 0, :, -1].mean()), "F_final_aligner": float(lit[j, 1, :, -1].mean()),
                "simulated_s": float(times[-1]), "t_half_diffusion_limited_s": t_diff,
                "command": command_line(), "machine": mc.machine_label(), "wall_s": wall, "info": info,
            }  # fmt: skip
            fh.write(json.dumps(mc.plain(row)) + "\n")
    _sensitivity_table(path)
    return {}


def _sensitivity_table(path: Path) -> None:
    rows = []
    for line in path.read_text().splitlines():
        r = mc.nan_for_null(json.loads(line))
        fr, al = np.asarray(r["t_half_fronter_s"], float), np.asarray(r["t_half_aligner_s"], float)
        ratio = np.asarray(r["ratio_aligner_over_fronter_per_placement"], float)
        ok = ratio[np.isfinite(ratio)]
        se = ok.std(ddof=1) / math.sqrt(len(ok)) if len(ok) > 1 else math.nan
        rows.append([r["label"], ", ".join(f"{k}={v:g}" for k, v in r["overrides"].items()) or "—", r["n_agents"],
                     len(fr), _mean_sd(fr), _mean_sd(al), f"{ok.mean():.2f} ± {se:.2f}" if len(ok) else "–",
                     f"{r['censored_fronter']}/{r['censored_aligner']}"])  # fmt: skip
    table = mc.markdown_table(
        ["setting", "overrides", "N", "placements", "T½ fronters (s)", "T½ aligners (s)",
         "aligners / fronters per placement (± SE)", "censored f/a"],
        rows,
    )  # fmt: skip
    path.with_suffix(".md").write_text(
        table + "\n\nSensitivity of experiment d's aligner / fronter T½ at one size (the scaling study's "
        "`sensitivity` profile; all settings in one compiled call, the placements shared).\n"
    )


def _mean_sd(t_half: np.ndarray) -> str:
    done = t_half[np.isfinite(t_half)]
    text = f"{done.mean():.0f} ± {done.std():.0f}" if len(done) else "–"
    return text + (f" ({len(t_half) - len(done)} censored)" if len(done) < len(t_half) else "")


# -- claims ----------------------------------------------------------------------------------

CLAIMS = (
    Claim("003.fig6h_slower_at_scale", "a swarm of aligners becomes considerably slower to phototaxis than an "
          "equivalent swarm of fronters", "Fig. 6G-H", "T½ aligners / T½ fronters at the largest N simulated "
          "(8192 in the paper profile), per placement", test="greater", threshold=1.0),
    Claim("003.fig6h_growth", "T½ grows much faster with N for aligners than for fronters (up to 8192 agents)",
          "Fig. 6G-H", "growth of T½ from the smallest to the largest N, aligners / fronters (per placement at the "
          "largest N over the mean ratio at the smallest)", test="greater", threshold=1.0),
)  # fmt: skip


def _paired_ratios(fr: dict, al: dict) -> tuple[np.ndarray, int]:
    """T½ aligners / fronters per placement; a censored aligner (T½ beyond the time
    simulated) counts as that time (a lower bound), a censored fronter as missing."""
    tf = np.asarray(fr["t_half_s"], float)
    ta = np.asarray(al["t_half_s"], float)
    bound = np.isnan(ta) & np.isfinite(tf)
    ta = np.where(bound, al["simulated_s"], ta)
    return mc.paired_ratio(ta, tf), int(bound.sum())


@mc.measured
def measure(out_dir) -> dict[str, Sample]:
    """The claims from ``morphobots_scaling.jsonl`` (or the committed paper-sized
    ``morphobots_scaling_full.jsonl``): paired ratios at the largest and smallest size."""
    records = [r for r in mc.read_records(out_dir, STEM) if r.get("experiment") == "scaling"]
    by = {(r["n_agents"], r["design"]): r for r in records}
    sizes = sorted(n for n in {r["n_agents"] for r in records} if all((n, d) in by for d in DESIGNS))
    if not sizes:
        return {}
    big, small = sizes[-1], sizes[0]
    at_big, bound_big = _paired_ratios(by[big, "fronter"], by[big, "aligner"])
    note = f"N = {big}" + (f"; {bound_big} censored aligner T½ counted as the time simulated" if bound_big else "")
    out = {"003.fig6h_slower_at_scale": Sample(at_big, "placements", note)}
    at_small, _ = _paired_ratios(by[small, "fronter"], by[small, "aligner"])
    if big > small and np.any(np.isfinite(at_small)):
        base = np.nanmean(at_small)
        out["003.fig6h_growth"] = Sample(at_big / base, "placements at the largest N",
                                         f"N = {small} -> {big}; the mean ratio at N = {small} ({base:.3g}, "
                                         f"{np.isfinite(at_small).sum()} placements) taken as exact")  # fmt: skip
    return out


STUDY = register_study(Study(
    name="morphobots_scaling",
    seed="003",
    title="Time to half the swarm in the light against N, aligners vs fronters, up to 8192 (Fig. 6G-H)",
    paper=mc.PAPER,
    claims=CLAIMS,
    scenarios=("morphobots/scaling",),
    replications="placements shared by both designs: 2 per size (quick), 5 per size (default, paper)",
    post_evaluation="none (no evolution: the calibrated policy simulated)",
    outputs=("morphobots_scaling.jsonl", "morphobots_scaling.md", "morphobots_scaling.png",
             "morphobots_scaling_sensitivity.{jsonl,md} (profile sensitivity)"),
    profiles={
        "quick": Profile("N = 16 and 32 in scaled arenas, 2 placements, at most 15 s of wall time per size"),
        "default": Profile("N = 64, 128, 256, 5 placements per N (a 2-core CPU in minutes)"),
        "paper": Profile("N = 64 ... 8192, 5 placements per N (a GPU)"),
        "sensitivity": Profile("the aligner / fronter T½ at N = 128 over settings of stopped mobility, k_rep, "
                               "gamma and kappa, one compiled call"),
    },
    run=run,
    measure=measure,
))  # fmt: skip
