"""Experiment a of Ben Zion et al. (2023): a run-and-tumble robot meets a wall of stationary
robots (Fig. 5A-C, "Interaction with a wall").

The paper: "Arranging turned-off robots into three tight rows forms an effective wall
... On average, both designs spend similar time near the wall (~3 tau_p ~ 1 min), but
aligners travel a path along the wall that is twice as long as that of the fronters";
Fig. 5C's caption: "aligners and fronters spend similar time near a wall (3 tau_p ~ 1
min), yet aligners move twice as fast".

Modelled: the wall is ``rows`` tight rows (touching, offset by a radius: a triangular
packing) of turned-off robots, as in the paper: the same discs as the moving robot,
with the same contacts, their motors off (``drive = 0``), their mobility times
``stopped_mobility``; they are pushed, not fixed. Every encounter is its own world (one
moving robot and its wall), so encounters are independent; they are vmapped over
``seeds x n_robots`` worlds in one compiled call. The robot starts ``start_gap`` from
the wall, running, headed towards it within +-``approach_cone``. An encounter starts
when the robot's edge first comes within ``near_gap`` of a wall robot and ends when it
is farther than ``leave_gap``; over it we measure the time spent, the path length (arc
length of the trajectory) and the distance covered along the wall (the "path along the
wall" of the claims). Robot ``i`` of seed ``s`` starts from the same place and heading
for both designs (paired); the ratio claims are one ratio of means per seed.

Robots: the calibrated run-and-tumble of ``robots.toml`` (tau_run 2 s, tau_tumble 4 s,
pivots at 45 deg/s reversing at the calibration's gamma: tau_P = 18 s). Assumed (the
paper gives none of them): the encounter thresholds ``near_gap`` (a quarter diameter)
and ``leave_gap`` (a diameter), the start geometry, the wall's length, the contact
stiffness, the rotational noise and ``stopped_mobility`` (1: a switched-off robot slides
as easily as a moving one). ``sweep`` (the ``sensitivity`` profile) runs settings of
``stopped_mobility``, ``k_rep`` and gamma beside the base one in the same compiled call
(``stopped_mobility = 0`` is the limit of a fixed wall).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import struct
from evojax_swarm.physics import active2d as a
from evojax_swarm.physics.active2d import constants as C
from evojax_swarm.studies import morphobots_common as mc
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, command_line, register_study
from evojax_swarm.tasks.morphobots import fast_key, kappa_of

__all__ = ["WallParams", "wall_of_robots", "encounters", "run", "measure", "STUDY"]

#: the keys a sweep entry may set (per-world leaves of the integrator params)
SWEEP_KEYS = ("stopped_mobility", "k_rep", "pivot_reversal_rate")
BASE = mc.SWEEP_BASE

DESIGNS = ("aligner", "fronter")
R = C.MORPHOBOT_RADIUS
STEM = "morphobots_wall"


@dataclasses.dataclass(frozen=True)
class WallParams:
    """``[experiment]`` of ``scenarios/morphobots/wall.toml`` (units: m, s, deg)."""

    n_robots: int
    seeds: int
    duration: float
    dt: float
    record_dt: float
    wall_length: float
    rows: int
    start_gap: float
    start_spread: float
    approach_cone: float
    near_gap: float
    leave_gap: float
    k_rep: float
    v0: float
    rot_diffusion: float
    tau_run: float
    tau_tumble: float
    pivot_reversal_rate: float
    stopped_mobility: float
    capacity: int = 4
    #: the sensitivity profile's settings: each a table with a ``label`` and keys of SWEEP_KEYS
    sweep: tuple[dict, ...] = ()

    def __post_init__(self):
        if self.n_robots < 1 or self.seeds < 1 or self.rows < 1:
            raise ValueError("n_robots, seeds and rows must be >= 1")
        if self.leave_gap <= self.near_gap:
            raise ValueError(f"leave_gap ({self.leave_gap}) must be larger than near_gap ({self.near_gap})")

    def settings(self) -> dict[str, dict]:
        """label -> overrides: ``base`` (none) first, then the sweep's entries."""
        return mc.sweep_settings(self.sweep, SWEEP_KEYS)


def wall_of_robots(length: float, rows: int = 3) -> np.ndarray:
    """Centres ``f32[m, 2]`` of ``rows`` tight rows of touching robots along y = 0 (the
    first row's centres on y = 0, the others behind it, offset by a radius), x in
    +-length/2."""
    n = int(length / (2 * R)) + 1
    xs = (np.arange(n) - (n - 1) / 2) * 2 * R
    rows_ = [np.stack([xs + (R if k % 2 else 0.0), np.full(n, -k * math.sqrt(3) * R)], axis=-1) for k in range(rows)]
    return np.concatenate(rows_).astype(np.float32)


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


def _encounter_record(world):
    """The moving robot (disc 0): its position, and its edge's distance to the nearest wall robot."""
    d = jnp.linalg.norm(world.position[1:] - world.position[0], axis=-1) - 2 * R
    return world.position[0], jnp.min(d)


def _one_encounter(key, world, params, n_steps: int, record_every: int):
    final, (pos, gap) = a.rollout(key, world, params, n_steps, record_every=record_every, record=_encounter_record)
    shift = jnp.max(jnp.linalg.norm(final.position[1:] - world.position[1:], axis=-1))
    return pos, gap, shift, final.overflow


@functools.partial(jax.jit, static_argnames=("n_steps", "record_every"))
def _run_encounters(keys, worlds, params, n_steps: int, record_every: int):
    one = functools.partial(_one_encounter, n_steps=n_steps, record_every=record_every)
    return jax.vmap(one)(keys, worlds, params)


def run(ctx: StudyContext) -> dict:
    p, seed, raw = mc.read_experiment(ctx, "wall", WallParams)
    if ctx.resume and mc.results_path(ctx.out_dir, STEM) is not None:
        ctx.progress(f"{STEM}: results present, kept")
        return {}
    settings = p.settings()
    labels = list(settings)
    n_enc, dt = p.seeds * p.n_robots, p.dt
    wall = wall_of_robots(p.wall_length, p.rows)
    n = 1 + len(wall)  # disc 0 moves, the others are the wall
    half = p.wall_length / 2 + 0.5
    spec = a.make_spec(n, ((-half, -0.3), (half, 1.5)), capacity=p.capacity)
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-p.start_spread / 2, p.start_spread / 2, n_enc)
    start = np.stack([x0, np.full(n_enc, 2 * R + p.start_gap)], axis=-1).astype(np.float32)
    cone = math.radians(p.approach_cone)
    theta0 = (-math.pi / 2 + rng.uniform(-cone, cone, n_enc)).astype(np.float32)
    record_every = int(round(p.record_dt / dt))
    n_steps = int(round(p.duration / dt / record_every)) * record_every
    drive = np.zeros(n, np.float32)
    drive[0] = 1.0  # the wall robots' motors are off

    def params_of(design, extra):
        bodies = a.make_bodies(n, v0=p.v0, kappa=kappa_of(design), rot_diffusion=p.rot_diffusion)
        kw = {"k_rep": p.k_rep, **mc.motion(p), **extra}
        return a.make_params(bodies, dt=dt, k_wall=kw["k_rep"], **kw)

    entries = [(lab, d) for lab in labels for d in DESIGNS]
    params = mc.stack_trees([params_of(d, settings[lab]) for lab, d in entries for _ in range(n_enc)])
    k_init, k_phase, k_run = jax.random.split(jax.random.key(seed), 3)

    def init(k, k_ph, xy, th, tau_run):
        pos = jnp.concatenate([xy[None], jnp.asarray(wall)])
        theta = jnp.concatenate([th[None], jnp.full(len(wall), -jnp.pi / 2)])
        world = a.init_world(k, spec, jax.tree.map(lambda x: x[0], params), pos, theta=theta, drive=drive)
        # every moving robot starts a run towards the wall
        tumbling = jnp.zeros(n, bool)
        return struct.replace(world, tumbling=tumbling, phase_left=tau_run * jax.random.exponential(k_ph, (n,)))

    worlds = jax.jit(jax.vmap(init, (0, 0, 0, 0, None)))(
        jax.random.split(k_init, n_enc), jax.random.split(k_phase, n_enc), jnp.asarray(start), jnp.asarray(theta0),
        p.tau_run)  # fmt: skip
    worlds = jax.tree.map(lambda x: jnp.tile(x, (len(entries),) + (1,) * (x.ndim - 1)), worlds)
    keys = jax.vmap(fast_key)(jnp.tile(jax.random.split(k_run, n_enc), len(entries)))
    ctx.progress(f"wall: {len(labels)} setting(s) x {len(DESIGNS)} designs x {p.seeds} seeds x {p.n_robots} "
                 f"encounters, {p.rows} rows of {len(wall) // p.rows} turned-off robots, {p.duration:g} s; "
                 f"{mc.motion_label(p)}; one compiled call")  # fmt: skip
    t0 = time.perf_counter()
    pos, gap, shift, overflow = jax.block_until_ready(_run_encounters(keys, worlds, params, n_steps, record_every))
    wall_s = time.perf_counter() - t0
    if np.any(np.asarray(overflow)):
        raise RuntimeError(f"contact grid overflow in {int(np.sum(overflow))} encounter(s): raise capacity")
    pos = np.asarray(pos)  # [B, T, 2]
    gap = np.asarray(gap)  # [B, T]
    gap0 = np.min(np.linalg.norm(wall[None] - start[:, None], axis=-1), axis=1) - 2 * R
    paths_xy, records = {}, []
    for e, (lab, d) in enumerate(entries):
        sl = slice(e * n_enc, (e + 1) * n_enc)
        p_xy = np.concatenate([start[None], np.transpose(pos[sl], (1, 0, 2))], axis=0)  # [T + 1, n_enc, 2]
        g = np.concatenate([gap0[None], gap[sl].T], axis=0)
        enc = encounters(p_xy, g, record_every * dt, p.near_gap, p.leave_gap)
        paths_xy[lab, d] = p_xy
        ok = enc["arrived"]
        records.append({
            "experiment": "wall", "setting": lab, "overrides": settings[lab], "design": d,
            "persistence_s": mc.persistence_of(p), "robots": n_enc, "seeds": p.seeds,
            "arrived": int(ok.sum()), "censored": int(enc["censored"].sum()),
            **{f"{k}_mean": float(np.nanmean(enc[k])) for k in ("time", "path", "along")},
            **{f"{k}_sem": float(np.nanstd(enc[k]) / math.sqrt(max(ok.sum(), 1))) for k in ("time", "path", "along")},
            **{f"{k}_median": float(np.nanmedian(enc[k])) for k in ("time", "path", "along")},
            "speed_mean": float(np.nanmean(enc["path"]) / np.nanmean(enc["time"])),
            "wall_shift_max_m": float(np.max(np.asarray(shift)[sl])),
            "wall_shift_mean_m": float(np.mean(np.asarray(shift)[sl])),
            # per encounter (NaN: never arrived), seed-major, paired across designs and settings
            "time_s": enc["time"], "path_m": enc["path"], "along_m": enc["along"],
            "device": mc.device_label(), "machine": mc.machine_label(), "command": command_line(),
            "wall_s": wall_s, "motion": mc.motion_label(p), "config": raw,
        })  # fmt: skip
    table, notes = _table(p, records, len(wall))
    fig = _figure(wall, paths_xy, records, labels, n_enc) if ctx.draw else None
    return mc.write_results(ctx.out_dir, STEM, records, table, fig, notes)


def _per_seed(r: dict, key: str) -> np.ndarray:
    """Mean of ``key`` over each seed's encounters (NaN ignored)."""
    v = np.asarray(r[key], float).reshape(r["seeds"], -1)
    return np.array([np.nanmean(x) if np.any(np.isfinite(x)) else np.nan for x in v])


def _table(p: WallParams, records: list[dict], n_wall: int) -> tuple[str, str]:
    def pm(r, k, scale=1.0):
        return f"{r[k + '_mean'] * scale:.1f} ± {r[k + '_sem'] * scale:.1f}"

    rows = [
        [r["setting"], ", ".join(f"{k}={v:g}" for k, v in r["overrides"].items()) or "—", r["design"], r["arrived"],
         r["censored"], pm(r, "time"), pm(r, "path", 100), pm(r, "along", 100), f"{r['speed_mean'] * 100:.2f}",
         f"{100 * r['wall_shift_mean_m']:.1f} / {100 * r['wall_shift_max_m']:.1f}"]
        for r in records
    ]  # fmt: skip
    table = mc.markdown_table(
        ["setting", "overrides", "design", "encounters", "never left", "time near the wall (s)", "path (cm)",
         "along the wall (cm)", "path / time (cm/s)", "wall robot pushed furthest, mean / max (cm)"],
        rows,
    )  # fmt: skip
    by = {(r["setting"], r["design"]): r for r in records}
    ratio_rows = []
    for lab in dict.fromkeys(r["setting"] for r in records):
        al, fr = by[lab, "aligner"], by[lab, "fronter"]
        cells = [lab]
        for k in ("along_m", "time_s"):
            ratio = _per_seed(al, k) / _per_seed(fr, k)
            cells.append(f"{np.nanmean(ratio):.2f} ± {np.nanstd(ratio, ddof=1) / math.sqrt(len(ratio)):.2f}")
        ratio_rows.append(cells)
    table += "\n\n" + mc.markdown_table(["setting", "along the wall, aligners / fronters (± SE over seeds)",
                                         "time near the wall, aligners / fronters"], ratio_rows)  # fmt: skip
    notes = (
        f"The wall: {p.rows} tight rows of {n_wall // p.rows} turned-off robots ({p.wall_length:g} m), pushed as discs "
        f"with their motors off; near = edge within {p.near_gap * 100:.1f} cm of a wall robot, leaving = beyond "
        f"{p.leave_gap * 100:.1f} cm. Robots: {mc.motion_label(p)}, k_rep {p.k_rep:g} N/m, dt {p.dt:g} s. "
        f"{p.seeds} seeds x {p.n_robots} encounters per design and setting; mean ± SEM over the encounters. The "
        "claims and their verdicts: fidelity.md."
    )
    return table, notes


def _figure(wall, paths_xy, records, labels, n):
    from matplotlib.patches import Circle

    by = {(r["setting"], r["design"]): r for r in records}
    fig, axes = mc.figure(2)
    ax = axes[0]
    for c in wall:
        if abs(c[0]) < 1.0:
            ax.add_patch(Circle(c, R, fc="#bbbbbb", ec="k", lw=0.3))
    for d in DESIGNS:
        pos = paths_xy[BASE, d]
        for i in range(min(6, n)):
            ax.plot(pos[:, i, 0], pos[:, i, 1], color=mc.COLOURS[d], lw=0.7, alpha=0.8,
                    label=f"{d}s" if i == 0 else None)  # fmt: skip
    ax.set_xlim(-1.0, 1.0)
    ax.set_ylim(-0.2, 0.6)
    ax.set_aspect("equal")
    ax.set_title("Fig. 5A-B: at a wall of turned-off robots (wall at its start)")
    ax.legend(fontsize=8)
    ax = axes[1]
    tick = [f"{d}\n{lab}" for lab in labels for d in DESIGNS]
    x = np.arange(len(tick))
    for j, (key, label, scale) in enumerate([("time", "time near wall (s)", 1.0), ("path", "path (cm)", 100.0),
                                             ("along", "along the wall (cm)", 100.0)]):  # fmt: skip
        vals = [by[lab, d][key + "_mean"] * scale for lab in labels for d in DESIGNS]
        errs = [by[lab, d][key + "_sem"] * scale for lab in labels for d in DESIGNS]
        ax.bar(x + 0.27 * j, vals, 0.26, yerr=errs, label=label, color=["#bbbbbb", "#7fd6de", "#f2b880"][j], ec="k")
    ax.set_xticks(x + 0.27, tick, fontsize=6, rotation=90)
    ax.set_title("Fig. 5C: per encounter (mean ± SEM)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return fig


# -- claims ----------------------------------------------------------------------------------

CLAIMS = (
    Claim("003.fig5c_path_ratio", "aligners travel a path along the wall twice as long as the fronters'",
          "Fig. 5C; 'Interaction with a wall'",
          "distance along the wall per encounter, aligners / fronters (ratio of the means, per seed)", paper=2.0),
    Claim("003.fig5c_speed_ratio", "near the wall, aligners move twice as fast as fronters", "Fig. 5C caption",
          "path length / time near the wall, aligners / fronters (per seed)", paper=2.0),
    Claim("003.fig5c_time_ratio", "both designs spend similar time near the wall", "Fig. 5C; 'Interaction with a wall'",
          "time near the wall per encounter, aligners / fronters (ratio of the means, per seed)", paper=1.0),
    Claim("003.fig5c_time_aligners", "aligners spend ~3 tau_p ~ 1 min near the wall",
          "Fig. 5C; 'Interaction with a wall'", "time near the wall per encounter, aligners (s; mean per seed)",
          paper=60.0, paper_range=(54.0, 60.0)),
    Claim("003.fig5c_time_fronters", "fronters spend ~3 tau_p ~ 1 min near the wall",
          "Fig. 5C; 'Interaction with a wall'", "time near the wall per encounter, fronters (s; mean per seed)",
          paper=60.0, paper_range=(54.0, 60.0)),
)  # fmt: skip


@mc.measured
def measure(out_dir) -> dict[str, Sample]:
    """The claims from ``morphobots_wall.jsonl`` (the ``base`` setting): per seed, the ratio
    of the means over its encounters (paired by robot), and the mean times."""
    records = [r for r in mc.read_records(out_dir, STEM) if r.get("experiment") == "wall"]
    by = {r["design"]: r for r in records if r.get("setting") == BASE and "seeds" in r}
    if set(by) != set(DESIGNS):
        return {}
    al, fr = by["aligner"], by["fronter"]
    unit = f"seeds of {al['robots'] // al['seeds']} paired encounters"
    t_al, t_fr = _per_seed(al, "time_s"), _per_seed(fr, "time_s")
    speed = (_per_seed(al, "path_m") / t_al) / (_per_seed(fr, "path_m") / t_fr)
    never = f"{al['censored']} aligner and {fr['censored']} fronter encounters never left (time to the end)"
    return {
        "003.fig5c_path_ratio": Sample(_per_seed(al, "along_m") / _per_seed(fr, "along_m"), unit),
        "003.fig5c_speed_ratio": Sample(speed, unit),
        "003.fig5c_time_ratio": Sample(t_al / t_fr, unit),
        "003.fig5c_time_aligners": Sample(t_al, unit, never),
        "003.fig5c_time_fronters": Sample(t_fr, unit, never),
    }


STUDY = register_study(Study(
    name="morphobots_wall",
    seed="003",
    title="A run-and-tumble Morphobot at a wall of stationary robots: time near it, path along it (Fig. 5A-C)",
    paper=mc.PAPER,
    claims=CLAIMS,
    scenarios=("morphobots/wall",),
    replications="seeds of independent encounters per design: 2 x 4 (quick), 10 x 12 (default), 20 x 50 (paper); "
                 "ratios per seed",
    post_evaluation="none (no evolution: a fixed run-and-tumble policy simulated)",
    outputs=("morphobots_wall.jsonl", "morphobots_wall.md", "morphobots_wall.png"),
    profiles={
        "quick": Profile("2 seeds x 4 encounters per design, 20 s, a wall of 2 rows (smoke test)"),
        "default": Profile("10 seeds x 12 encounters per design, 180 s, 3 rows of turned-off robots (a 2-core CPU in minutes)"),
        "paper": Profile("20 seeds x 50 encounters per design"),
        "sensitivity": Profile("10 seeds x 4 encounters x (base + stopped mobility 0.1 and 0, gamma 10), one call"),
    },
    run=run,
    measure=measure,
))  # fmt: skip
