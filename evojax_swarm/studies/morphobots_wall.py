"""Experiment a of Ben Zion et al. (2023): a run-and-tumble robot meets a wall of stationary
robots (Fig. 5A-C, "Interaction with a wall").

The paper: "Arranging turned-off robots into three tight rows forms an effective wall
... On average, both designs spend similar time near the wall (~3 tau_p ~ 1 min), but
aligners travel a path along the wall that is twice as long as that of the fronters";
Fig. 5C's caption: "aligners and fronters spend similar time near a wall (3 tau_p ~ 1
min), yet aligners move twice as fast".

Modelled: the wall is a straight row of touching, immovable robots (circle obstacles of
the robots' radius: with stationary robots nothing behind the first row can be reached,
so one row stands for three). Every robot of the batch meets the wall alone (no
robot-robot contacts, so the encounters are independent): it starts ``start_gap`` from
the wall, running, headed towards it within +-``approach_cone``. An encounter starts
when the robot's edge first comes within ``near_gap`` of a wall robot and ends when it
is farther than ``leave_gap``; over it we measure the time spent, the path length (arc
length of the trajectory) and the distance covered along the wall (the "path along the
wall" of the claims). Robot ``i`` starts from the same place and heading in every run,
so the designs' encounters are paired by robot.

Assumed (the paper gives none of them): the encounter thresholds ``near_gap`` (a
quarter diameter) and ``leave_gap`` (a diameter), the start geometry, and the
integrator's contact stiffness and rotational noise (``scenarios/morphobots/robots.toml``).
Two run-and-tumble variants (``persistence_s``): the paper's numbers as printed (runs
of 2 s, tumbles of 4 s at 45 deg/s: a persistence time of 4.3 s in this model) and runs
lengthened to the paper's measured tau_P ~ 18 s, the calibration to a quantity the
paper measures; the claims are measured on the latter.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import struct
from evojax_swarm.physics import active2d as a
from evojax_swarm.physics.active2d import constants as C
from evojax_swarm.studies import morphobots_common as mc
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, register_study
from evojax_swarm.tasks.morphobots import fast_key, kappa_of, persistence_time

__all__ = ["WallParams", "wall_of_robots", "encounters", "run", "measure", "STUDY"]

DESIGNS = ("aligner", "fronter")
R = C.MORPHOBOT_RADIUS
STEM = "morphobots_wall"
#: blocks of paired encounters the ratio claims are measured over
N_BLOCKS = 8


@dataclasses.dataclass(frozen=True)
class WallParams:
    """``[experiment]`` of ``scenarios/morphobots/wall.toml`` (units: m, s, deg)."""

    n_robots: int
    duration: float
    dt: float
    record_dt: float
    wall_length: float
    start_gap: float
    start_spread: float
    approach_cone: float
    near_gap: float
    leave_gap: float
    k_rep: float
    v0: float
    rot_diffusion: float
    persistence_s: tuple[float, ...]

    def __post_init__(self):
        if self.n_robots < 1 or not self.persistence_s:
            raise ValueError("n_robots must be >= 1 and persistence_s must name at least one variant")
        if self.leave_gap <= self.near_gap:
            raise ValueError(f"leave_gap ({self.leave_gap}) must be larger than near_gap ({self.near_gap})")


def variant_label(persistence_s: float) -> str:
    return "paper's tau_run" if persistence_s <= 0 else f"tau_P = {persistence_s:.0f} s"


def wall_of_robots(length: float) -> a.Shapes:
    """Touching stationary robots along y = 0 (their tops at y = R), x in +-length/2."""
    n = int(length / (2 * R)) + 1
    xs = (np.arange(n) - (n - 1) / 2) * 2 * R
    return a.union(*[a.circle((float(x), 0.0), R) for x in xs])


def encounters(position: np.ndarray, gap: np.ndarray, frame_dt: float, near: float, leave: float) -> dict:
    """Per robot (``position: [T, n, 2]``, ``gap: [T, n]`` edge-to-wall distances):
    arrival, time near the wall, path length and along-wall distance of its first
    encounter; NaN where it never arrived, ``censored`` where it never left."""
    t, n = gap.shape
    out = {k: np.full(n, np.nan) for k in ("time", "path", "along")}
    censored = np.zeros(n, bool)
    arrived = np.zeros(n, bool)
    for i in range(n):
        hits = np.flatnonzero(gap[:, i] < near)
        if len(hits) == 0:
            continue
        arrived[i] = True
        start = hits[0]
        away = np.flatnonzero(gap[start:, i] > leave)
        end = start + away[0] if len(away) else t - 1
        censored[i] = len(away) == 0
        seg = position[start : end + 1, i]
        out["time"][i] = (end - start) * frame_dt
        out["path"][i] = np.sum(np.linalg.norm(np.diff(seg, axis=0), axis=-1))
        out["along"][i] = abs(seg[-1, 0] - seg[0, 0])
    out["arrived"], out["censored"] = arrived, censored
    return out


def _record(world):
    return world.position


def run(ctx: StudyContext) -> dict:
    p, seed, _ = mc.read_experiment(ctx, "wall", WallParams)
    if ctx.resume and mc.results_path(ctx.out_dir, STEM) is not None:
        ctx.progress(f"{STEM}: results present, kept")
        return {}
    n, dt = p.n_robots, p.dt
    walls = wall_of_robots(p.wall_length)
    half = p.wall_length / 2 + 1.0
    spec = a.make_spec(n, ((-half, -1.0), (half, 3.0)), neighbours="none")
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-p.start_spread / 2, p.start_spread / 2, n)
    start = np.stack([x0, np.full(n, 2 * R + p.start_gap)], axis=-1)
    cone = math.radians(p.approach_cone)
    theta0 = -math.pi / 2 + rng.uniform(-cone, cone, n)
    record_every = int(round(p.record_dt / dt))
    n_steps = int(round(p.duration / dt / record_every)) * record_every
    run_fn = jax.jit(a.rollout, static_argnames=("n_steps", "record_every", "record"))
    sdf = jax.jit(jax.vmap(jax.vmap(a.signed_distance, (None, 0)), (None, 0)))
    paths_xy, records = {}, []
    variants = {variant_label(v): mc.tau_run_for(v, p.rot_diffusion) for v in p.persistence_s}
    for variant, tau_run in variants.items():
        for d in DESIGNS:
            bodies = a.make_bodies(n, v0=p.v0, kappa=kappa_of(d), rot_diffusion=p.rot_diffusion)
            params = a.make_params(bodies, walls=walls, dt=dt, k_rep=p.k_rep, k_wall=p.k_rep, tau_run=tau_run)
            world = a.init_world(jax.random.key(seed), spec, params, start, theta=theta0)
            # every robot starts a run towards the wall
            run_left = params.tau_run * jax.random.exponential(jax.random.key(seed + 1), (n,))
            world = struct.replace(world, tumbling=jnp.zeros(n, bool), phase_left=run_left)
            ctx.progress(f"wall: {n} {d}s, tau_run = {tau_run:.2f} s, {p.duration} s")
            _, pos = run_fn(fast_key(jax.random.key(seed + 2)), world, params, n_steps=n_steps,
                            record_every=record_every, record=_record)  # fmt: skip
            pos = np.concatenate([start[None], np.asarray(pos)], axis=0)
            gap = np.asarray(sdf(walls, jnp.asarray(pos))) - R
            enc = encounters(pos, gap, record_every * dt, p.near_gap, p.leave_gap)
            paths_xy[variant, d] = pos
            ok = enc["arrived"]
            records.append({
                "experiment": "wall", "variant": variant, "design": d, "tau_run_s": tau_run,
                "persistence_s": persistence_time(tau_run, rot_diffusion=p.rot_diffusion),
                "robots": n, "arrived": int(ok.sum()), "censored": int(enc["censored"].sum()),
                **{f"{k}_mean": float(np.nanmean(enc[k])) for k in ("time", "path", "along")},
                **{f"{k}_sem": float(np.nanstd(enc[k]) / math.sqrt(max(ok.sum(), 1))) for k in ("time", "path", "along")},
                **{f"{k}_median": float(np.nanmedian(enc[k])) for k in ("time", "path", "along")},
                "speed_mean": float(np.nanmean(enc["path"]) / np.nanmean(enc["time"])),
                # per robot (NaN: never arrived), paired across designs by robot
                "time_s": enc["time"], "path_m": enc["path"], "along_m": enc["along"],
                "device": mc.device_label(),
            })  # fmt: skip
    table, notes = _table(p, records)
    fig = _figure(walls, paths_xy, records, list(variants), n) if ctx.draw else None
    return mc.write_results(ctx.out_dir, STEM, records, table, fig, notes)


def _table(p: WallParams, records: list[dict]) -> tuple[str, str]:
    by = {(r["variant"], r["design"]): r for r in records}

    def pm(r, k, scale=1.0):
        return f"{r[k + '_mean'] * scale:.1f} ± {r[k + '_sem'] * scale:.1f}"

    rows = [
        [v, f"{r['persistence_s']:.1f}", d, r["arrived"], r["censored"], pm(r, "time"), pm(r, "path", 100),
         pm(r, "along", 100), f"{r['speed_mean'] * 100:.2f}"]
        for (v, d), r in by.items()
    ]  # fmt: skip
    table = mc.markdown_table(
        ["run-and-tumble", "tau_P (s)", "design", "encounters", "never left", "time near the wall (s)",
         "path (cm)", "along the wall (cm)", "path / time (cm/s)"],
        rows,
    )  # fmt: skip
    notes = (
        f"One row of {int(p.wall_length / (2 * R)) + 1} touching stationary robots; near = edge within "
        f"{p.near_gap * 100:.1f} cm of the wall, leaving = beyond {p.leave_gap * 100:.1f} cm. "
        "tau_P: this model's persistence time (MSD crossover) for the run-and-tumble used; mean ± SEM over the "
        "encounters. The claims and their verdicts: fidelity.md."
    )
    return table, notes


def _figure(walls, paths_xy, records, variants, n):
    from matplotlib.patches import Circle

    by = {(r["variant"], r["design"]): r for r in records}
    fig, axes = mc.figure(2)
    ax = axes[0]
    for c, r_ in zip(np.asarray(walls.circle_centre), np.asarray(walls.circle_radius)):
        if abs(c[0]) < 1.0:
            ax.add_patch(Circle(c, r_, fc="#bbbbbb", ec="k", lw=0.3))
    last = variants[-1]
    for d in DESIGNS:
        pos = paths_xy[last, d]
        for i in range(min(6, n)):
            ax.plot(pos[:, i, 0], pos[:, i, 1], color=mc.COLOURS[d], lw=0.7, alpha=0.8,
                    label=f"{d}s" if i == 0 else None)  # fmt: skip
    ax.set_xlim(-1.0, 1.0)
    ax.set_ylim(-0.1, 0.6)
    ax.set_aspect("equal")
    ax.set_title(f"Fig. 5A-B: at a wall of stationary robots ({last})")
    ax.legend(fontsize=8)
    ax = axes[1]
    labels = [f"{d}\n{v}" for v in variants for d in DESIGNS]
    x = np.arange(len(labels))
    for j, (key, label, scale) in enumerate([("time", "time near wall (s)", 1.0), ("path", "path (cm)", 100.0)]):
        vals = [by[v, d][key + "_mean"] * scale for v in variants for d in DESIGNS]
        errs = [by[v, d][key + "_sem"] * scale for v in variants for d in DESIGNS]
        ax.bar(x + 0.4 * j, vals, 0.38, yerr=errs, label=label, color=["#bbbbbb", "#7fd6de"][j], ec="k")
    ax.set_xticks(x + 0.2, labels, fontsize=7)
    ax.set_title("Fig. 5C: per encounter (mean ± SEM)")
    ax.legend()
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return fig


# -- claims ----------------------------------------------------------------------------------

CLAIMS = (
    Claim("003.fig5c_path_ratio", "aligners travel a path along the wall twice as long as the fronters'",
          "Fig. 5C; 'Interaction with a wall'",
          "distance along the wall per encounter, aligners / fronters (tau_P 18 s)", paper=2.0),
    Claim("003.fig5c_speed_ratio", "near the wall, aligners move twice as fast as fronters", "Fig. 5C caption",
          "path length / time near the wall, aligners / fronters (tau_P 18 s)", paper=2.0),
    Claim("003.fig5c_time_ratio", "both designs spend similar time near the wall", "Fig. 5C; 'Interaction with a wall'",
          "time near the wall per encounter, aligners / fronters (tau_P 18 s)", paper=1.0),
    Claim("003.fig5c_time_aligners", "aligners spend ~3 tau_p ~ 1 min near the wall",
          "Fig. 5C; 'Interaction with a wall'", "time near the wall per encounter, aligners (s; tau_P 18 s)",
          paper=60.0, paper_range=(54.0, 60.0)),
    Claim("003.fig5c_time_fronters", "fronters spend ~3 tau_p ~ 1 min near the wall",
          "Fig. 5C; 'Interaction with a wall'", "time near the wall per encounter, fronters (s; tau_P 18 s)",
          paper=60.0, paper_range=(54.0, 60.0)),
)  # fmt: skip


@mc.measured
def measure(out_dir) -> dict[str, Sample]:
    """The claims from ``morphobots_wall.jsonl``: the variant whose persistence time is the
    paper's tau_P. Ratios over blocks of paired encounters; times over encounters. The
    committed format (means only) gives the ratio of the means, n = 1."""
    records = [r for r in mc.read_records(out_dir, STEM) if r.get("experiment") == "wall"]
    by = {r["design"]: r for r in records if abs(r["persistence_s"] - mc.TAU_P_PAPER) < 0.5}
    if set(by) != set(DESIGNS):
        return {}
    al, fr = by["aligner"], by["fronter"]
    if "along_m" in al:
        blocks = f"blocks of ~{max(1, al['robots'] // N_BLOCKS)} paired encounters"
        path = mc.block_ratios(np.asarray(al["along_m"], float), np.asarray(fr["along_m"], float), N_BLOCKS)
        time_ = mc.block_ratios(np.asarray(al["time_s"], float), np.asarray(fr["time_s"], float), N_BLOCKS)
        arc = mc.block_ratios(np.asarray(al["path_m"], float), np.asarray(fr["path_m"], float), N_BLOCKS)
        speed = arc / time_  # (path / time) of aligners over that of fronters, per block
        t_al = np.asarray(al["time_s"], float)
        t_fr = np.asarray(fr["time_s"], float)
        never = f"{al['censored']} aligner and {fr['censored']} fronter encounters never left (time to the end)"
        return {
            "003.fig5c_path_ratio": Sample(path, blocks),
            "003.fig5c_speed_ratio": Sample(speed, blocks),
            "003.fig5c_time_ratio": Sample(time_, blocks),
            "003.fig5c_time_aligners": Sample(t_al[np.isfinite(t_al)], "encounters", never),
            "003.fig5c_time_fronters": Sample(t_fr[np.isfinite(t_fr)], "encounters", never),
        }
    note = "committed format: means over the encounters only (n = 1)"
    return {
        "003.fig5c_path_ratio": Sample([al["along_mean"] / fr["along_mean"]], "ratio of means", note),
        "003.fig5c_speed_ratio": Sample([al["speed_mean"] / fr["speed_mean"]], "ratio of means", note),
        "003.fig5c_time_ratio": Sample([al["time_mean"] / fr["time_mean"]], "ratio of means", note),
        "003.fig5c_time_aligners": Sample([al["time_mean"]], f"mean of {al['arrived']} encounters", note),
        "003.fig5c_time_fronters": Sample([fr["time_mean"]], f"mean of {fr['arrived']} encounters", note),
    }


STUDY = register_study(Study(
    name="morphobots_wall",
    seed="003",
    title="A run-and-tumble Morphobot at a wall of stationary robots: time near it, path along it (Fig. 5A-C)",
    paper=mc.PAPER,
    claims=CLAIMS,
    scenarios=("morphobots/wall",),
    replications="independent encounters: 16 per design (quick), 200 (default), 2000 (paper); ratios over "
                 f"{N_BLOCKS} blocks of paired encounters",
    post_evaluation="none (no evolution: a fixed run-and-tumble policy simulated)",
    outputs=("morphobots_wall.jsonl", "morphobots_wall.md", "morphobots_wall.png"),
    profiles={
        "quick": Profile("16 encounters per design, 30 s, tau_P 18 s only"),
        "default": Profile("200 encounters per design and run-and-tumble variant, 180 s (a CPU in seconds)"),
        "paper": Profile("2000 encounters per design and variant"),
    },
    run=run,
    measure=measure,
))  # fmt: skip
