"""Experiment b of Ben Zion et al. (2023): collective transport of a movable disc (Fig. 5D-E).

The paper: "During a collision, an agent with kappa > 0 (aligner) turns toward the
normal force and away from the obstacle, whereas an agent with kappa < 0 (fronter)
turns against the normal force and into the obstacle, thus pushing it. In addition,
simulating agents with kappa < 0 near a passive particle shows that the agents
collectively move the passive object (Fig. 5D). This has been confirmed experimentally
using a group of fronters that work together to push a circular object (Fig. 5E)."

Modelled: ``n_robots`` run-and-tumble robots of one design around a passive disc of
``object_radius`` and mobility ``object_mobility`` (a heavier disc drags more on the
floor) at the centre of a circular arena; the same placements and noise keys for both
designs, so the designs are paired by placement. Measured over ``duration``: the
object's path length and net displacement, and the mean number of robots touching it
(edge-to-edge gap below ``contact_gap``).

Assumed (the paper gives none of them): the disc's size and mobility, the number of
robots and the arena, the contact threshold, and the integrator's settings
(``scenarios/morphobots/robots.toml``). Robots: the calibrated run-and-tumble of
``robots.toml`` (tau_run 2 s, tau_tumble 4 s, pivots reversing at the calibration's
gamma: tau_P = 18 s).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm.physics import active2d as a
from evojax_swarm.physics.active2d import constants as C
from evojax_swarm.studies import morphobots_common as mc
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, command_line, register_study
from evojax_swarm.tasks.morphobots import fast_key, kappa_of

__all__ = ["TransportParams", "run", "measure", "STUDY"]

DESIGNS = ("fronter", "aligner")
R = C.MORPHOBOT_RADIUS
STEM = "morphobots_transport"


@dataclasses.dataclass(frozen=True)
class TransportParams:
    """``[experiment]`` of ``scenarios/morphobots/transport.toml`` (units: m, s)."""

    n_robots: int
    arena_diameter: float
    object_radius: float
    object_mobility: float
    duration: float
    seeds: int
    dt: float
    record_dt: float
    contact_gap: float
    run_and_tumble: bool
    k_rep: float
    v0: float
    rot_diffusion: float
    tau_run: float
    tau_tumble: float
    pivot_reversal_rate: float
    stopped_mobility: float

    def __post_init__(self):
        if self.n_robots < 1 or self.seeds < 1:
            raise ValueError("n_robots and seeds must be >= 1")


def _placements(rng, n, arena_radius, object_radius, count):
    """``count`` random non-overlapping placements of n robots outside the object."""
    spacing = 2.4 * R
    sites = a.hex_positions(int(4 * (arena_radius / spacing) ** 2) + 50, spacing)
    r = np.linalg.norm(sites, axis=1)
    sites = sites[(r < arena_radius - 1.2 * R) & (r > object_radius + 1.5 * R)]
    if len(sites) < n:
        raise ValueError(f"{n} robots do not fit around the disc ({len(sites)} sites)")
    return np.stack([sites[rng.choice(len(sites), n, replace=False)] for _ in range(count)])


def run(ctx: StudyContext) -> dict:
    p, seed, _ = mc.read_experiment(ctx, "transport", TransportParams)
    if ctx.resume and mc.results_path(ctx.out_dir, STEM) is not None:
        ctx.progress(f"{STEM}: results present, kept")
        return {}
    n, seeds, dt = p.n_robots, p.seeds, p.dt
    arena_r, obj_r = p.arena_diameter / 2, p.object_radius
    walls = a.circle_arena(arena_r)
    total = n + 1  # the object is the last disc
    spec = a.make_spec(total, walls, max_radius=obj_r, neighbours="dense", run_and_tumble=p.run_and_tumble)
    rng = np.random.default_rng(seed)
    robots = _placements(rng, n, arena_r, obj_r, seeds)
    start = np.concatenate([robots, np.zeros((seeds, 1, 2), np.float32)], axis=1)
    record_every = int(round(p.record_dt / dt))
    n_steps = int(round(p.duration / dt / record_every)) * record_every

    def record(world):
        pos = world.position
        gap = jnp.linalg.norm(pos[:-1] - pos[-1], axis=-1) - (R + obj_r)
        return pos[-1], jnp.sum(gap < p.contact_gap)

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
            v0=p.v0, kappa=kappa,
            mobility=jnp.concatenate([jnp.ones(n), jnp.full(1, p.object_mobility)]),
            rot_diffusion=jnp.concatenate([jnp.full(n, p.rot_diffusion), jnp.zeros(1)]),
            active=jnp.concatenate([jnp.ones(n, bool), jnp.zeros(1, bool)]),
        )  # fmt: skip
        params = a.make_params(bodies, walls=walls, dt=dt, k_rep=p.k_rep, k_wall=p.k_rep, **mc.motion(p))
        ctx.progress(f"transport: {seeds} x ({n} {d}s + a {2 * obj_r * 100:.0f}-cm disc), {p.duration} s")
        keys = jax.random.split(jax.random.key(seed), seeds)
        overflow, (obj, touching) = run_fn(keys, jnp.asarray(start), params)
        if np.any(overflow):  # the dense path never drops a pair; a flag here is a bug
            raise RuntimeError("transport: contact overflow on the dense path")
        obj = np.concatenate([np.zeros((seeds, 1, 2)), np.asarray(obj)], axis=1)  # [seeds, T + 1, 2]
        path = np.sum(np.linalg.norm(np.diff(obj, axis=1), axis=-1), axis=1)
        net = np.linalg.norm(obj[:, -1], axis=-1)
        touching = np.asarray(touching, float)
        out[d] = obj
        records.append({
            "experiment": "transport", "design": d, "seeds": seeds, "robots": n,
            "object_path_cm": 100 * path, "object_net_cm": 100 * net,
            "object_path_mean_cm": float(100 * path.mean()), "object_net_mean_cm": float(100 * net.mean()),
            "object_speed_cm_per_min": float(100 * path.mean() / (p.duration / 60)),
            "robots_touching_mean": float(touching.mean()),
            "robots_touching": touching.mean(axis=1),  # per placement
            "persistence_s": mc.persistence_of(p), "motion": mc.motion_label(p),
            "device": mc.device_label(), "machine": mc.machine_label(), "command": command_line(),
        })  # fmt: skip
    table, notes = _table(p, records)
    fig = _figure(out, seeds, record_every * dt, arena_r) if ctx.draw else None
    return mc.write_results(ctx.out_dir, STEM, records, table, fig, notes)


def _table(p: TransportParams, records) -> tuple[str, str]:
    by = {r["design"]: r for r in records}
    rows = [[d, f"{r['object_path_mean_cm']:.1f} ± {np.std(r['object_path_cm']) / np.sqrt(p.seeds):.1f}",
             f"{r['object_net_mean_cm']:.1f} ± {np.std(r['object_net_cm']) / np.sqrt(p.seeds):.1f}",
             r["object_speed_cm_per_min"], r["robots_touching_mean"]] for d, r in by.items()]  # fmt: skip
    table = mc.markdown_table(
        ["design", "object path (cm)", "object net displacement (cm)", "object speed (cm/min)", "robots touching it"],
        rows,
    )
    motion = (f"run-and-tumble: {mc.motion_label(p)}. "
              if p.run_and_tumble else f"no tumbles: persistent runs with D_r = {p.rot_diffusion} rad²/s. ")  # fmt: skip
    notes = (
        f"{p.n_robots} robots, a disc of {2 * p.object_radius * 100:.1f} cm with mobility {p.object_mobility} x a "
        f"robot's, arena {p.arena_diameter * 100:.0f} cm, {p.duration:.0f} s, {p.seeds} placements shared by both "
        f"designs; {motion}Touching: edge-to-edge gap below {p.contact_gap * 1000:.0f} mm. Mean ± SEM over the "
        "placements. The claims and their verdicts: fidelity.md."
    )
    return table, notes


def _figure(out, seeds, frame_dt, arena_r):
    from matplotlib.patches import Circle

    fig, axes = mc.figure(2)
    for d in DESIGNS:
        for s in range(min(seeds, 4)):
            axes[0].plot(out[d][s, :, 0] * 100, out[d][s, :, 1] * 100, color=mc.COLOURS[d], lw=1,
                         label=f"{d}s" if s == 0 else None)  # fmt: skip
        t = np.arange(out[d].shape[1]) * frame_dt / 60
        axes[1].plot(t, 100 * np.linalg.norm(out[d], axis=-1).mean(0), color=mc.COLOURS[d], label=f"{d}s")
    axes[0].add_patch(Circle((0, 0), arena_r * 100, fill=False))
    axes[0].set_aspect("equal")
    axes[0].set_title("Fig. 5D: paths of the movable disc (cm)")
    axes[0].legend()
    axes[1].set_xlabel("t (min)")
    axes[1].set_ylabel("disc displacement from its start (cm)")
    axes[1].set_title(f"mean over {seeds} placements")
    axes[1].legend()
    axes[1].grid(alpha=0.3)
    fig.tight_layout()
    return fig


# -- claims ----------------------------------------------------------------------------------

CLAIMS = (
    Claim("003.fig5d_transport", "fronters (kappa < 0) collectively move a passive object; aligners do not",
          "Fig. 5D-E", "net displacement of the disc over the run, fronters / aligners (per placement)",
          test="greater", threshold=1.0),
    Claim("003.fig5d_object_path", "fronters push the object, aligners turn away from it", "Fig. 5D-E",
          "path length of the disc over the run, fronters / aligners (per placement)", test="greater", threshold=1.0),
    Claim("003.fig5d_contact", "fronters turn into the obstacle, aligners slide off it", "Fig. 5D; 'Interaction with a wall'",
          "mean number of robots touching the disc, fronters / aligners (per placement)", test="greater", threshold=1.0),
)  # fmt: skip


@mc.measured
def measure(out_dir) -> dict[str, Sample]:
    """The claims from ``morphobots_transport.jsonl``: ratios per placement (the designs
    share placements and noise keys). The committed format has the contact count as a
    mean over placements only (n = 1)."""
    by = {r["design"]: r for r in mc.read_records(out_dir, STEM) if r.get("experiment") == "transport"}
    if set(by) != set(DESIGNS):
        return {}
    fr, al = by["fronter"], by["aligner"]
    unit = "placements"
    out = {
        "003.fig5d_transport": Sample(mc.paired_ratio(fr["object_net_cm"], al["object_net_cm"]), unit),
        "003.fig5d_object_path": Sample(mc.paired_ratio(fr["object_path_cm"], al["object_path_cm"]), unit),
    }
    if "robots_touching" in fr:
        out["003.fig5d_contact"] = Sample(mc.paired_ratio(fr["robots_touching"], al["robots_touching"]), unit)
    else:
        out["003.fig5d_contact"] = Sample([fr["robots_touching_mean"] / al["robots_touching_mean"]],
                                          "ratio of means", "committed format: means over the placements only")  # fmt: skip
    return out


STUDY = register_study(Study(
    name="morphobots_transport",
    seed="003",
    title="Run-and-tumble fronters push a movable disc, aligners slide off it (Fig. 5D-E)",
    paper=mc.PAPER,
    claims=CLAIMS,
    scenarios=("morphobots/transport",),
    replications="placements shared by both designs: 2 (quick), 8 (default), 32 (paper)",
    post_evaluation="none (no evolution: a fixed run-and-tumble policy simulated)",
    outputs=("morphobots_transport.jsonl", "morphobots_transport.md", "morphobots_transport.png"),
    profiles={
        "quick": Profile("2 placements of 32 robots, 20 s"),
        "default": Profile("8 placements of 64 robots around a 14-cm disc, 300 s (a CPU in seconds)"),
        "paper": Profile("32 placements, 600 s"),
    },
    run=run,
    measure=measure,
))  # fmt: skip
