"""Experiment e: decentralized social learning of phototaxis (Fig. 7, eq. 6).

Ben Zion et al. (2023), "Distributed learning of a phototactic strategy": robots
start with random perceptron weights (0..255), estimate their reward as the time
average of their light sensor (eq. 6) and adopt the policy of a robot within
7 cm that reports a higher reward (:mod:`evojax_swarm.tasks.social_learning`).
The paper: experiments (N = 64) and simulations reach F ~ 0.4 after tau ~ 300-400
for both designs, eight times the random placement's sigma = 0.06; later the
fronters keep crowding the spot (F ~ 0.55) while aligners stay (F ~ 0.4); the
same with swarms up to eight times larger.

Swarm sizes scale the arena as in experiment d (density and lit fraction fixed).
Records: F(t), the share of robots carrying a correct policy (go in the dark,
stop in the light), and the adoptions per robot.
"""

from __future__ import annotations

import functools
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import struct
from evojax_swarm.experiments import common
from evojax_swarm.experiments.phototaxis import COLOURS
from evojax_swarm.physics import active2d as a
from evojax_swarm.tasks import social_learning as sl
from evojax_swarm.tasks.morphobots import (
    fast_key,
    phototaxis_system,
    placement_sites,
    random_placement,
    scaled_arena,
)

__all__ = ["run", "learning_batch", "run_learning"]

DESIGNS = ("fronter", "aligner")


def learning_batch(seed, n, designs, n_seeds, cfg):
    """``len(designs) * n_seeds`` learning swarms (design-major; the same placements
    and initial policies for every design), their params and keys."""
    arena, spot = scaled_arena(n, arena_diameter=cfg["arena_diameter"], spot_diameter=cfg["spot_diameter"])
    system = {k: cfg[k] for k in ("dt", "k_rep", "capacity", "v0", "rot_diffusion")}
    system["tau_run"] = common.tau_run_for(cfg["persistence_s"], cfg["rot_diffusion"])
    systems = [phototaxis_system(n, d, arena_diameter=arena, spot_diameter=spot, **system) for d in designs]
    spec = systems[0][0]
    lspec = sl.make_learning_spec(
        spec,
        window=cfg["window"],
        sense_every=int(round(cfg["sense_dt"] / cfg["dt"])),
        communication_range=cfg["communication_range"],
        capacity=cfg["communication_capacity"],
        communication="dense" if n <= 192 else "grid",
        inherit_reward=cfg["inherit_reward"],
        sensor_noise=cfg["sensor_noise"],
    )
    sites = placement_sites(n, arena)

    def init(key):
        k_place, k_world, k_policy = jax.random.split(key, 3)
        world = a.init_world(k_world, spec, systems[0][1], random_placement(k_place, sites, n))
        return sl.init_swarm(k_policy, world, lspec)

    k_init, k_run = jax.random.split(jax.random.key(seed))
    swarms = jax.jit(jax.vmap(init))(jax.random.split(k_init, n_seeds))
    swarms = jax.tree.map(lambda x: jnp.tile(x, (len(designs),) + (1,) * (x.ndim - 1)), swarms)
    params = common.stack_trees([p for _, p in systems for _ in range(n_seeds)])
    return swarms, params, jax.random.split(k_run, len(designs) * n_seeds), (arena, spot)


def _record(swarm: sl.LearningSwarm, params) -> dict:
    return {
        "lit": a.lit_fraction(params.light, swarm.world.position),
        "correct": jnp.mean(sl.correct_policy(swarm.weights).astype(jnp.float32)),
        "reward": jnp.mean(swarm.reward),
        "adoptions": jnp.mean(swarm.adoptions.astype(jnp.float32)),
    }


def _one(key, swarm, params, n_records: int, periods_per_record: int):
    def inner(s, k):
        return sl.learning_period(k, s, params), None

    def outer(s, k):
        s, _ = jax.lax.scan(inner, s, jax.random.split(k, periods_per_record))
        return s, _record(s, params)

    return jax.lax.scan(outer, swarm, jax.random.split(fast_key(key), n_records))


@functools.partial(jax.jit, static_argnames=("n_records", "periods_per_record"))
def _advance(keys, swarms, params, n_records: int, periods_per_record: int):
    one = functools.partial(_one, n_records=n_records, periods_per_record=periods_per_record)
    return jax.vmap(one)(keys, swarms, params)


def run_learning(swarms, params, keys, duration, record_dt, chunk, progress=None):
    """Chunked compiled learning runs; returns (swarms, times, records {name: [B, T]}, info)."""
    spec = swarms.spec
    period = spec.sense_every * float(params.dt[0])
    per_record = max(1, int(round(record_dt / period)))
    n_records = max(1, int(round(chunk / (per_record * period))))
    chunk_s = n_records * per_record * period
    n_chunks = max(1, math.ceil(duration / chunk_s - 1e-4))
    out, t0 = [], time.perf_counter()
    for c in range(n_chunks):
        ks = jax.vmap(lambda k: jax.random.fold_in(k, c))(keys)
        swarms, rec = _advance(ks, swarms, params, n_records, per_record)
        rec = jax.device_get(rec)
        out.append(rec)
        if progress is not None:
            progress(f"  t = {(c + 1) * chunk_s:7.0f} s  F = " + " ".join(f"{x:.2f}" for x in rec["lit"][:, -1])
                     + "  correct = " + " ".join(f"{x:.2f}" for x in rec["correct"][:, -1]))  # fmt: skip
    wall = time.perf_counter() - t0
    records = {k: np.concatenate([o[k] for o in out], axis=1) for k in out[0]}
    times = (np.arange(records["lit"].shape[1]) + 1) * per_record * period
    n_swarms, n_agents = swarms.world.position.shape[:2]
    overflow = np.asarray(swarms.world.overflow) | np.asarray(swarms.comm_overflow)
    if overflow.any():
        raise RuntimeError(
            f"grid overflow in {int(overflow.sum())} learning swarm(s): raise capacity or communication_capacity"
        )
    info = {"wall_s": wall, "simulated_s": float(times[-1]),
            "agent_steps_per_s": n_swarms * n_agents * times[-1] / float(params.dt[0]) / wall}  # fmt: skip
    return swarms, times, records, info


def run(out_dir, profile: str = "default", overrides=(), progress=print) -> dict:
    cfg = common.load_params("social", profile, overrides)
    records, curves = [], {}
    for n in cfg["sizes"]:
        seeds = cfg["seeds"]
        swarms, params, keys, (arena, spot) = learning_batch(cfg["seed"] + n, n, DESIGNS, seeds, cfg)
        progress(f"social learning: N = {n} (D = {arena:.2f} m), {len(DESIGNS)} designs x {seeds} seeds, "
                 f"{cfg['duration']} s")  # fmt: skip
        swarms, times, rec, info = run_learning(
            swarms, params, keys, cfg["duration"], cfg["record_dt"], cfg["chunk"], progress
        )
        shaped = {k: v.reshape(len(DESIGNS), seeds, -1) for k, v in rec.items()}
        curves[n] = (times, shaped)
        for k, d in enumerate(DESIGNS):
            lit = shaped["lit"][k]
            marks = {f"F_{m}min": float(lit[:, int(np.argmin(np.abs(times - 60 * m)))].mean())
                     for m in cfg["table_minutes"] if 60 * m <= times[-1] + 1e-6}  # fmt: skip
            records.append({
                "experiment": "social", "n_agents": n, "design": d, "seeds": seeds,
                "arena_diameter_m": arena, **marks,
                "F_final": float(lit[:, -1].mean()), "F_final_sd": float(lit[:, -1].std()),
                "F_last10min": float(lit[:, times >= times[-1] - 600].mean()),
                "correct_initial": float(shaped["correct"][k, :, 0].mean()),
                "correct_final": float(shaped["correct"][k, :, -1].mean()),
                "adoptions_per_robot": float(shaped["adoptions"][k, :, -1].mean()),
                "info": info, "device": common.device_label(),
            })  # fmt: skip

    mins = [m for m in cfg["table_minutes"] if all(f"F_{m}min" in r for r in records)]
    rows = [[r["n_agents"], r["design"]] + [r[f"F_{m}min"] for m in mins]
            + [f"{r['F_last10min']:.2f}", f"{r['correct_initial']:.2f} → {r['correct_final']:.2f}",
               r["adoptions_per_robot"]] for r in records]  # fmt: skip
    table = common.markdown_table(
        ["N", "design"] + [f"F({m} min)" for m in mins] + ["F, last 10 min", "correct policies", "adoptions/robot"],
        rows,
    )
    p = cfg["paper"]
    by = {(r["n_agents"], r["design"]): r for r in records}
    n0 = cfg["sizes"][0]
    table += "\n\n" + common.markdown_table(
        ["", "paper (Fig. 7G-H)", "ours"],
        [
            ["F after learning, N = 64 (tau ~ 300-400)", f"~{p['F_learned']} both designs",
             f"fronters {by[(n0, 'fronter')]['F_last10min']:.2f}, aligners {by[(n0, 'aligner')]['F_last10min']:.2f}"],
            ["later, fronters vs aligners", f"~{p['F_fronters_late']} vs ~{p['F_aligners_late']}",
             " / ".join(f"N={n}: {by[(n, 'fronter')]['F_final']:.2f} vs {by[(n, 'aligner')]['F_final']:.2f}"
                        for n in cfg["sizes"])],
            ["gain over random placement (sigma = 0.06)", f"x{p['gain_over_random']}",
             f"x{by[(n0, 'fronter')]['F_last10min'] / 0.058:.1f} (fronters), "
             f"x{by[(n0, 'aligner')]['F_last10min'] / 0.058:.1f} (aligners)"],
        ],
    )  # fmt: skip

    fig, axes = common.figure(2)
    styles = ["-", "--", "-.", ":"]
    for j, n in enumerate(cfg["sizes"]):
        times, shaped = curves[n]
        for k, d in enumerate(DESIGNS):
            axes[0].plot(times / 60, shaped["lit"][k].mean(0), color=COLOURS[d], ls=styles[j % 4],
                         label=f"{d}s N={n}")  # fmt: skip
            axes[1].plot(times / 60, shaped["correct"][k].mean(0), color=COLOURS[d], ls=styles[j % 4],
                         label=f"{d}s N={n}")  # fmt: skip
    axes[0].axhline(p["F_learned"], color="grey", lw=0.8, ls=":", label="paper: ~0.4")
    axes[0].set_xlabel("t (min)")
    axes[0].set_ylabel("F")
    axes[0].set_ylim(0, 1)
    axes[0].set_title("Fig. 7H: social learning, F(t)")
    axes[0].legend(fontsize=7)
    axes[0].grid(alpha=0.3)
    axes[1].set_xlabel("t (min)")
    axes[1].set_ylabel("share of correct policies")
    axes[1].set_ylim(0, 1)
    axes[1].set_title("go in the dark, stop in the light")
    axes[1].grid(alpha=0.3)
    fig.tight_layout()
    notes = (
        f"Reward: eq. 6 over a window of M = {cfg['window']} samples every {cfg['sense_dt']} s; messages within "
        f"{cfg['communication_range'] * 100:.0f} cm (centre to centre) right after each sample; "
        f"inherit_reward = {cfg['inherit_reward']}. Arena scaled with N as in experiment d. Run-and-tumble: "
        f"{common.persistence_label(cfg['persistence_s'])}."
    )
    stem = "morphobots_social" + ("" if profile == "default" else f"_{profile}")
    paths = common.write_results(out_dir, stem, records, table, fig, notes)
    return {"paths": paths, "records": records, "curves": curves}
