"""Experiment a: a run-and-tumble robot meets a wall of stationary robots (Fig. 5A-C).

Ben Zion et al. (2023), "Interaction with a wall": "Arranging turned-off robots
into three tight rows forms an effective wall ... On average, both designs spend
similar time near the wall (~3 tau_p ~ 1 min), but aligners travel a path along
the wall that is twice as long as that of the fronters."

Here the wall is a straight row of touching, immovable robots (circle obstacles
of the robots' radius: with stationary robots nothing behind the first row can
be reached, so one row stands for three). Every robot of the batch meets the wall
alone (no robot-robot contacts, so the encounters are independent): it starts
``start_gap`` from the wall, running, headed towards it within +-``approach_cone``.
An encounter starts when the robot's edge first comes within ``near_gap`` of a
wall robot and ends when it is farther than ``leave_gap``; over it we measure
the time spent, the path length (arc length of the trajectory) and the distance
covered along the wall.

Two run-and-tumble variants: the paper's numbers as printed (tau_run = 2 s,
tau_tumble = 4 s, 45 deg/s), whose persistence time in this model is 4.3 s, and
runs lengthened (tau_run = 9 s) so that the persistence time is the paper's
measured tau_P ~ 18 s. What sets the contrast is how long a run lasts against
the time an exoskeleton needs to turn the robot at a wall, ``2 / (|kappa| v0)``
= 6.4 s at most rate: 2-s runs end before either design has turned much.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import struct
from evojax_swarm.experiments import common
from evojax_swarm.experiments.phototaxis import COLOURS
from evojax_swarm.physics import active2d as a
from evojax_swarm.physics.active2d import constants as C
from evojax_swarm.tasks.morphobots import fast_key, kappa_of, persistence_time, tau_run_for_persistence

__all__ = ["run", "wall_of_robots", "encounters"]

DESIGNS = ("aligner", "fronter")
R = C.MORPHOBOT_RADIUS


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


def run(out_dir, profile: str = "default", overrides=(), progress=print) -> dict:
    cfg = common.load_params("wall", profile, overrides)
    n, dt = cfg["n_robots"], cfg["dt"]
    walls = wall_of_robots(cfg["wall_length"])
    half = cfg["wall_length"] / 2 + 1.0
    spec = a.make_spec(n, ((-half, -1.0), (half, 3.0)), neighbours="none")
    rng = np.random.default_rng(cfg["seed"])
    x0 = rng.uniform(-cfg["start_spread"] / 2, cfg["start_spread"] / 2, n)
    start = np.stack([x0, np.full(n, 2 * R + cfg["start_gap"])], axis=-1)
    cone = math.radians(cfg["approach_cone"])
    theta0 = -math.pi / 2 + rng.uniform(-cone, cone, n)
    record_every = int(round(cfg["record_dt"] / dt))
    n_steps = int(round(cfg["duration"] / dt / record_every)) * record_every
    run_fn = jax.jit(a.rollout, static_argnames=("n_steps", "record_every", "record"))
    sdf = jax.jit(jax.vmap(jax.vmap(a.signed_distance, (None, 0)), (None, 0)))
    results, paths_xy, records = {}, {}, []
    variants = {"paper's tau_run": C.TAU_RUN,
                f"tau_P = {cfg['paper']['tau_p_s']:.0f} s": tau_run_for_persistence(cfg["paper"]["tau_p_s"])}  # fmt: skip
    for variant, tau_run in variants.items():
        for d in DESIGNS:
            bodies = a.make_bodies(n, v0=cfg["v0"], kappa=kappa_of(d), rot_diffusion=cfg["rot_diffusion"])
            params = a.make_params(bodies, walls=walls, dt=dt, k_rep=cfg["k_rep"], k_wall=cfg["k_rep"],
                                   tau_run=tau_run)  # fmt: skip
            world = a.init_world(jax.random.key(cfg["seed"]), spec, params, start, theta=theta0)
            # every robot starts a run towards the wall
            run_left = params.tau_run * jax.random.exponential(jax.random.key(cfg["seed"] + 1), (n,))
            world = struct.replace(world, tumbling=jnp.zeros(n, bool), phase_left=run_left)
            progress(f"wall: {n} {d}s, tau_run = {tau_run:.2f} s, {cfg['duration']} s")
            _, pos = run_fn(fast_key(jax.random.key(cfg["seed"] + 2)), world, params, n_steps=n_steps,
                            record_every=record_every, record=_record)  # fmt: skip
            pos = np.concatenate([start[None], np.asarray(pos)], axis=0)
            gap = np.asarray(sdf(walls, jnp.asarray(pos))) - R
            enc = encounters(pos, gap, record_every * dt, cfg["near_gap"], cfg["leave_gap"])
            results[variant, d], paths_xy[variant, d] = enc, pos
            ok = enc["arrived"]
            records.append({
                "experiment": "wall", "variant": variant, "design": d, "tau_run_s": tau_run,
                "persistence_s": persistence_time(tau_run, rot_diffusion=cfg["rot_diffusion"]),
                "robots": n, "arrived": int(ok.sum()), "censored": int(enc["censored"].sum()),
                **{f"{k}_mean": float(np.nanmean(enc[k])) for k in ("time", "path", "along")},
                **{f"{k}_sem": float(np.nanstd(enc[k]) / math.sqrt(max(ok.sum(), 1))) for k in ("time", "path", "along")},
                **{f"{k}_median": float(np.nanmedian(enc[k])) for k in ("time", "path", "along")},
                "speed_mean": float(np.nanmean(enc["path"]) / np.nanmean(enc["time"])),
                "device": common.device_label(),
            })  # fmt: skip

    by = {(r["variant"], r["design"]): r for r in records}
    p = cfg["paper"]

    def pm(r, k, scale=1.0):
        return f"{r[k + '_mean'] * scale:.1f} ± {r[k + '_sem'] * scale:.1f}"

    rows = [
        [v, f"{r['persistence_s']:.1f}", d, r["arrived"], r["censored"], pm(r, "time"), pm(r, "path", 100),
         pm(r, "along", 100), f"{r['speed_mean'] * 100:.2f}"]
        for (v, d), r in by.items()
    ]  # fmt: skip
    table = common.markdown_table(
        ["run-and-tumble", "tau_P (s)", "design", "encounters", "never left", "time near the wall (s)",
         "path (cm)", "along the wall (cm)", "path / time (cm/s)"],
        rows,
    )  # fmt: skip
    summary = []
    for v in variants:
        al, fr = by[v, "aligner"], by[v, "fronter"]
        summary += [
            [f"path, aligners / fronters ({v})", f"~{p['path_ratio']}",
             f"{al['path_mean'] / fr['path_mean']:.2f} (arc length), "
             f"{al['along_mean'] / fr['along_mean']:.2f} (along-wall distance)"],
            [f"time near the wall ({v})", f"similar for both, ~{p['time_near_wall_s']} s (3 tau_p)",
             f"aligners {al['time_mean']:.1f} s, fronters {fr['time_mean']:.1f} s"],
            [f"speed near the wall, aligners / fronters ({v})", f"~{p['speed_ratio']}",
             f"{al['speed_mean'] / fr['speed_mean']:.2f}"],
        ]  # fmt: skip
    table += "\n\n" + common.markdown_table(["", "paper (Fig. 5C)", "ours"], summary)
    notes = (
        f"One row of {int(cfg['wall_length'] / (2 * R)) + 1} touching stationary robots; near = edge within "
        f"{cfg['near_gap'] * 100:.1f} cm of the wall, leaving = beyond {cfg['leave_gap'] * 100:.1f} cm. "
        "tau_P: this model's persistence time (MSD crossover) for the run-and-tumble used."
    )

    fig, axes = common.figure(2)
    ax = axes[0]
    for c, r_ in zip(np.asarray(walls.circle_centre), np.asarray(walls.circle_radius)):
        if abs(c[0]) < 1.0:
            ax.add_patch(__import__("matplotlib.patches", fromlist=["Circle"]).Circle(c, r_, fc="#bbbbbb", ec="k", lw=0.3))
    last = list(variants)[-1]
    for d in DESIGNS:
        pos = paths_xy[last, d]
        for i in range(min(6, n)):
            ax.plot(pos[:, i, 0], pos[:, i, 1], color=COLOURS[d], lw=0.7, alpha=0.8,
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
    stem = "morphobots_wall" + ("" if profile == "default" else f"_{profile}")
    return {"paths": common.write_results(out_dir, stem, records, table, fig, notes), "records": records}
