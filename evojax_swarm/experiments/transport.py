"""Experiment b: collective transport of a movable disc (Fig. 5D-E).

Ben Zion et al. (2023): "simulating agents with kappa < 0 near a passive particle
shows that the agents collectively move the passive object (Fig. 5D). This has
been confirmed experimentally using a group of fronters that work together to
push a circular object (Fig. 5E)." Aligners slide off the object instead.

Here: ``n_robots`` run-and-tumble robots of one design around a passive disc of
``object_radius`` and mobility ``object_mobility`` (a heavier disc drags more on
the floor) at the centre of a circular arena; the same placements for both
designs. Measured over ``duration``: the object's path length and net
displacement, and the mean number of robots touching it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm.experiments import common
from evojax_swarm.experiments.phototaxis import COLOURS
from evojax_swarm.physics import active2d as a
from evojax_swarm.physics.active2d import constants as C
from evojax_swarm.tasks.morphobots import fast_key, kappa_of, persistence_time, tau_run_for_persistence

__all__ = ["run"]

DESIGNS = ("fronter", "aligner")
R = C.MORPHOBOT_RADIUS


def _placements(rng, n, arena_radius, object_radius, count):
    """``count`` random non-overlapping placements of n robots outside the object."""
    spacing = 2.4 * R
    sites = a.hex_positions(int(4 * (arena_radius / spacing) ** 2) + 50, spacing)
    r = np.linalg.norm(sites, axis=1)
    sites = sites[(r < arena_radius - 1.2 * R) & (r > object_radius + 1.5 * R)]
    return np.stack([sites[rng.choice(len(sites), n, replace=False)] for _ in range(count)])


def _frame(world):
    return world.position[-1], world.contact_force[-1]


def run(out_dir, profile: str = "default", overrides=(), progress=print) -> dict:
    cfg = common.load_params("transport", profile, overrides)
    n, seeds, dt = cfg["n_robots"], cfg["seeds"], cfg["dt"]
    arena_r, obj_r = cfg["arena_diameter"] / 2, cfg["object_radius"]
    walls = a.circle_arena(arena_r)
    total = n + 1  # the object is the last disc
    spec = a.make_spec(total, walls, max_radius=obj_r, neighbours="dense", run_and_tumble=cfg["run_and_tumble"])
    rng = np.random.default_rng(cfg["seed"])
    robots = _placements(rng, n, arena_r, obj_r, seeds)
    start = np.concatenate([robots, np.zeros((seeds, 1, 2), np.float32)], axis=1)
    record_every = int(round(cfg["record_dt"] / dt))
    n_steps = int(round(cfg["duration"] / dt / record_every)) * record_every
    tau_run = tau_run_for_persistence(cfg["tau_p_s"]) if cfg["tau_p_s"] > 0 else C.TAU_RUN

    def record(world):
        pos = world.position
        gap = jnp.linalg.norm(pos[:-1] - pos[-1], axis=-1) - (R + obj_r)
        return pos[-1], jnp.sum(gap < cfg["contact_gap"])

    def one(key, position, params):
        world = a.init_world(key, spec, params, position)
        k = fast_key(jax.random.fold_in(key, 1))
        final, frames = a.rollout(k, world, params, n_steps, record_every=record_every, record=record)
        return final.overflow, frames

    run_fn = jax.jit(jax.vmap(one, (0, 0, None)))
    out, records = {}, []
    for d in DESIGNS:
        kappa = jnp.concatenate([jnp.full(n, kappa_of(d)), jnp.zeros(1)])
        bodies = a.make_bodies(
            total,
            radius=jnp.concatenate([jnp.full(n, R), jnp.full(1, obj_r)]),
            v0=cfg["v0"], kappa=kappa,
            mobility=jnp.concatenate([jnp.ones(n), jnp.full(1, cfg["object_mobility"])]),
            rot_diffusion=jnp.concatenate([jnp.full(n, cfg["rot_diffusion"]), jnp.zeros(1)]),
            active=jnp.concatenate([jnp.ones(n, bool), jnp.zeros(1, bool)]),
        )  # fmt: skip
        params = a.make_params(bodies, walls=walls, dt=dt, k_rep=cfg["k_rep"], k_wall=cfg["k_rep"], tau_run=tau_run)
        progress(f"transport: {seeds} x ({n} {d}s + a {2 * obj_r * 100:.0f}-cm disc), {cfg['duration']} s")
        keys = jax.random.split(jax.random.key(cfg["seed"]), seeds)
        overflow, (obj, touching) = run_fn(keys, jnp.asarray(start), params)
        assert not np.any(overflow)  # dense path: never overflows
        obj = np.concatenate([np.zeros((seeds, 1, 2)), np.asarray(obj)], axis=1)  # [seeds, T + 1, 2]
        path = np.sum(np.linalg.norm(np.diff(obj, axis=1), axis=-1), axis=1)
        net = np.linalg.norm(obj[:, -1], axis=-1)
        touching = np.asarray(touching, float)
        out[d] = obj
        records.append({
            "experiment": "transport", "design": d, "seeds": seeds, "robots": n,
            "object_path_cm": 100 * path, "object_net_cm": 100 * net,
            "object_path_mean_cm": float(100 * path.mean()), "object_net_mean_cm": float(100 * net.mean()),
            "object_speed_cm_per_min": float(100 * path.mean() / (cfg["duration"] / 60)),
            "robots_touching_mean": float(touching.mean()),
            "persistence_s": persistence_time(tau_run, rot_diffusion=cfg["rot_diffusion"]),
            "device": common.device_label(),
        })  # fmt: skip
    by = {r["design"]: r for r in records}
    rows = [[d, f"{r['object_path_mean_cm']:.1f} ± {np.std(r['object_path_cm']) / np.sqrt(seeds):.1f}",
             f"{r['object_net_mean_cm']:.1f} ± {np.std(r['object_net_cm']) / np.sqrt(seeds):.1f}",
             r["object_speed_cm_per_min"], r["robots_touching_mean"]] for d, r in by.items()]  # fmt: skip
    table = common.markdown_table(
        ["design", "object path (cm)", "object net displacement (cm)", "object speed (cm/min)", "robots touching it"],
        rows,
    )
    f, al = by["fronter"], by["aligner"]
    table += "\n\n" + common.markdown_table(
        ["", "paper (Fig. 5D-E)", "ours"],
        [["fronters push the disc", cfg["paper"]["fronters"],
          f"path {f['object_path_mean_cm']:.0f} cm, {f['robots_touching_mean']:.1f} robots on it"],
         ["aligners do not", cfg["paper"]["aligners"],
          f"path {al['object_path_mean_cm']:.0f} cm, {al['robots_touching_mean']:.1f} robots on it"],
         ["fronters / aligners, object path", "(qualitative)",
          f"x{f['object_path_mean_cm'] / max(al['object_path_mean_cm'], 1e-9):.1f}"]],
    )  # fmt: skip
    notes = (
        f"{n} robots, a disc of {2 * obj_r * 100:.1f} cm with mobility {cfg['object_mobility']} x a robot's, arena "
        f"{cfg['arena_diameter'] * 100:.0f} cm, {cfg['duration']:.0f} s, {seeds} placements shared by both designs; "
        + (f"run-and-tumble with tau_run = {tau_run:.2f} s (persistence {persistence_time(tau_run):.1f} s). "
           if cfg["run_and_tumble"] else f"no tumbles: persistent runs with D_r = {cfg['rot_diffusion']} rad²/s. ")
        +
        f"Touching: edge-to-edge gap below {cfg['contact_gap'] * 1000:.0f} mm."
    )
    fig, axes = common.figure(2)
    for d in DESIGNS:
        for s in range(min(seeds, 4)):
            axes[0].plot(out[d][s, :, 0] * 100, out[d][s, :, 1] * 100, color=COLOURS[d], lw=1,
                         label=f"{d}s" if s == 0 else None)  # fmt: skip
        t = np.arange(out[d].shape[1]) * record_every * dt / 60
        axes[1].plot(t, 100 * np.linalg.norm(out[d], axis=-1).mean(0), color=COLOURS[d], label=f"{d}s")
    axes[0].add_patch(__import__("matplotlib.patches", fromlist=["Circle"]).Circle((0, 0), arena_r * 100, fill=False))
    axes[0].set_aspect("equal")
    axes[0].set_title("Fig. 5D: paths of the movable disc (cm)")
    axes[0].legend()
    axes[1].set_xlabel("t (min)")
    axes[1].set_ylabel("disc displacement from its start (cm)")
    axes[1].set_title(f"mean over {seeds} placements")
    axes[1].legend()
    axes[1].grid(alpha=0.3)
    fig.tight_layout()
    stem = "morphobots_transport" + ("" if profile == "default" else f"_{profile}")
    return {"paths": common.write_results(out_dir, stem, records, table, fig, notes), "records": records}
