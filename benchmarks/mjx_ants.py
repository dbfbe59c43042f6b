"""The five-ant swarm (seed 004): MJX against C MuJoCo, physics steps per second.

Every command prints one JSON line per measurement (``--out FILE`` appends them there too).
The world is the task's, changed by ``--config`` presets (:data:`CONFIGS`: ``before`` =
the torso's floor contact kept, as up to issue 23; ``after`` = the task's default, without
it; ``after_pairs4`` = also 4 ant-ant slots per geom-type group instead of 8) and the
``--solver/--iterations/--ls-iterations/--jacobian`` overrides.

``structure`` (CPU, no stepping) counts what MJX builds for each config: contact slots
(``ncon``, d.contact's size), constraint rows (``nefc``), the candidate geom pairs of each
collision group (MJX's ``collision_driver``) and the pairs inside one ant (0: no
self-collision is built).

``check`` runs a fixed genome (default: the committed H100 run's best) for a few episodes
under each config and prints F and its components per config, and, for each config, the
most ant-ant contacts active at once in a group (so that ``max_ant_pairs`` is seen to hold
them): the fitness must agree within the episodes' spread.

``speed`` (default) prints, on the task's model and solver options (CG, 4 iterations, 4
line-search steps; :mod:`evojax_swarm.physics.mjx.ants` gives the measurements behind
them; ``--solver newton --iterations 4 --ls-iterations 8`` times the previous default):

- ``engine = "mjx"``: ``jit(scan(vmap(substeps)))`` through :mod:`evojax_swarm.physics.mjx.stepping`
  (the pure-JAX Cholesky on CPU), one control step = 4 physics steps, random
  constant controls per world; compile time apart, timed after ``block_until_ready``
  on a warm executable. ``env_steps_per_s`` counts physics steps of one 5-ant world;
- ``engine = "c_mj_step"``: ``mujoco.mj_step`` on one thread, same model and options;
- ``engine = "c_rollout"``: ``mujoco.rollout`` over all cores at each batch size, in the
  same run as MJX, on the same model (the config's);
- ``impl = "warp"`` (``--impl warp``): MJX's Warp implementation (needs ``warp-lang``; runs on
  the GPU or, through Warp's CPU kernels, on the CPU; a line with ``skipped`` says why it did not run).

Each rate line carries ``h_per_replication``: the wall hours of the paper's budget (5e7
control steps of 4 physics steps per replication, Table 3) per replication at that
aggregate rate (R replications batched together take R times it), and
``replications_in_batch`` (batch / 40 episodes of a generation: batch 1200 = 30
replications of one generation). Physics only: the policy, the sensors and the ES add to it.

The evolution this benchmark used to run (``reproduce``, ``compare``) is now the studies
``ant_aggregation`` (the paper, seed 004) and ``ant_aggregation_variants`` (ours), on the one
run loop: ``evojax-swarm reproduce ant_aggregation --profile quick``::

    python benchmarks/mjx_ants.py structure
    python benchmarks/mjx_ants.py check --episodes 4
    python benchmarks/mjx_ants.py speed --batches 1 16 64
    python benchmarks/mjx_ants.py speed --config before after after_pairs4 --batches 640 1280 2560 5120 \
        --n-control 100 --out benchmarks/results/mjx_ants_speed_gpu_h100_issue23.jsonl   # a GPU
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from evojax_swarm.physics.mjx import stepping
from evojax_swarm.tasks.ant_aggregation import AntAggregation
from evojax_swarm.tasks.rollout import rollout

CPU_BATCHES = (1, 16, 64, 256)
GPU_BATCHES = (1, 64, 256, 1024, 4096)
#: the paper's budget per replication (Table 3), in control steps
PAPER_EVAL_STEPS = 5e7
EPISODES_PER_GENERATION = 40  # 20 symmetric pairs
#: world presets: task overrides
CONFIGS = {
    "before": {"torso_floor": True, "max_ant_pairs": 8},
    "after": {"torso_floor": False, "max_ant_pairs": 8},
    "after_pairs4": {"torso_floor": False, "max_ant_pairs": 4},
}
#: the genome ``check`` runs by default (the H100 run of the paper's scenario, before issue 23)
GENOME = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "mjx_ants_gpu_h100", "paper",
                      "best_genome_paper.npy")


def emit(record: dict, out=None) -> None:
    line = json.dumps(record)
    print(line, flush=True)
    if out is not None:
        out.write(line + "\n")
        out.flush()


def device_name() -> str:
    d = jax.devices()[0]
    if d.platform == "cpu":
        return f"cpu ({platform.processor() or platform.machine()}, {stepping.cpu_threads()} threads)"
    return f"{d.platform} ({d.device_kind})"


# -- speed ------------------------------------------------------------------------
def initial_states(task: AntAggregation, batch: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    sw = task.swarm
    qpos = np.tile(sw.qpos_init, (batch, 1))
    qpos[:, sw.hinge_qpos.reshape(-1)] += rng.uniform(-0.1, 0.1, (batch, sw.hinge_qpos.size))
    ctrl = rng.uniform(-1, 1, (batch, sw.model.nu))
    return qpos, ctrl


def bench_mjx(task: AntAggregation, batch: int, n_control: int):
    mx, options = task.mjx_model, task.solver_options
    qpos, ctrl = initial_states(task, batch)
    d0 = mjx.make_data(mx)
    data = jax.vmap(lambda q, c: d0.replace(qpos=q, ctrl=c))(jnp.asarray(qpos, jnp.float32), jnp.asarray(ctrl, jnp.float32))

    def run(d):
        step = jax.vmap(lambda d: stepping.substeps(mx, d, task.n_substeps, options))
        return jax.lax.scan(lambda d, _: (step(d), None), d, None, length=n_control)[0]

    t0 = time.perf_counter()
    compiled = jax.jit(run).lower(data).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(data))  # warm-up
    t0 = time.perf_counter()
    out = compiled(data)
    jax.block_until_ready(out)
    run_s = time.perf_counter() - t0
    nstep = n_control * task.n_substeps
    return {"engine": "mjx", "impl": "jax", "batch": batch, "nstep": nstep, "compile_s": round(compile_s, 2),
            "run_s": round(run_s, 4), **rates(batch * nstep / run_s, task.n_substeps, batch),
            "finite": bool(np.all(np.isfinite(np.asarray(out.qpos))))}


def rates(env_steps_per_s: float, n_substeps: int, batch: int) -> dict:
    """The rate fields of a line: physics and control steps per second, the paper's budget in hours."""
    control = env_steps_per_s / n_substeps
    return {"env_steps_per_s": round(env_steps_per_s, 1), "control_steps_per_s": round(control, 1),
            "h_per_replication": round(PAPER_EVAL_STEPS / control / 3600.0, 3),
            "replications_in_batch": round(batch / EPISODES_PER_GENERATION, 3)}


def bench_mjx_warp(task: AntAggregation, batch: int, n_control: int):
    """MJX's Warp implementation (``impl="warp"``), when it can run here; else a ``skipped`` line."""
    from mujoco.mjx.warp import WARP_INSTALLED

    if not WARP_INSTALLED:
        return {"engine": "mjx", "impl": "warp", "batch": batch, "skipped": "warp-lang is not installed"}
    try:
        mx, data = warp_model_data(task, batch)

        def run(d):
            step = jax.vmap(lambda d: mjx.step(mx, d))
            return jax.lax.scan(lambda d, _: (step(d), None), d, None, length=n_control * task.n_substeps)[0]

        t0 = time.perf_counter()
        compiled = jax.jit(run).lower(data).compile()
        compile_s = time.perf_counter() - t0
        jax.block_until_ready(compiled(data))
        t0 = time.perf_counter()
        out = compiled(data)
        jax.block_until_ready(out)
        run_s = time.perf_counter() - t0
    except Exception as e:  # noqa: BLE001  (an untried path: report why, keep the run going)
        return {"engine": "mjx", "impl": "warp", "batch": batch, "skipped": f"{type(e).__name__}: {e}"[:300]}
    nstep = n_control * task.n_substeps
    return {"engine": "mjx", "impl": "warp", "batch": batch, "nstep": nstep, "compile_s": round(compile_s, 2),
            "run_s": round(run_s, 4), **rates(batch * nstep / run_s, task.n_substeps, batch),
            "finite": bool(np.all(np.isfinite(np.asarray(out.qpos))))}


def warp_model_data(task: AntAggregation, batch: int):
    """The task's model and a batch of initial states under MJX's Warp implementation."""
    import warp

    warp.config.quiet = True  # no line per loaded kernel module
    m = stepping.configure(task.swarm.model, task.solver_options)
    mx = mjx.put_model(m, impl="warp")
    # CG's 4 iterations stop short of Warp's tolerance on most steps, as they do in the JAX
    # implementation (which does not say so): silence the per-step warning
    mx = mx.replace(opt=mx.opt.replace(_impl=mx.opt._impl.replace(warn_overflow=0)))
    qpos, ctrl = initial_states(task, batch)
    d0 = mjx.make_data(m, impl="warp", naconmax=batch * (m.nconmax if m.nconmax > 0 else 64), njmax=256)
    data = jax.vmap(lambda q, c: d0.replace(qpos=q, ctrl=c))(jnp.asarray(qpos, jnp.float32),
                                                             jnp.asarray(ctrl, jnp.float32))
    return mx, data


def agree(args, out):
    """MJX's JAX and Warp implementations against C MuJoCo (float64), from the same states and controls.

    After each of ``--horizons`` physics steps: the largest and the median |qpos - qpos_C| over
    the worlds, and the mean torso height of each engine (a statistic that survives the chaos
    that parts single trajectories after a few hundred steps).
    """
    from mujoco.mjx.warp import WARP_INSTALLED

    for config in args.config:
        task = make_task(args, config)
        model = stepping.configure(task.swarm.model, task.solver_options)
        qpos, ctrl = initial_states(task, args.batch)
        torso_z = np.asarray(task.swarm.root_qpos) + 2
        horizons = sorted(args.horizons)
        ref = np.zeros((len(horizons), args.batch, model.nq))
        for b in range(args.batch):
            d = mujoco.MjData(model)
            d.qpos[:], d.ctrl[:] = qpos[b], ctrl[b]
            done = 0
            for i, h in enumerate(horizons):
                mujoco.mj_step(model, d, nstep=h - done)
                done = h
                ref[i, b] = d.qpos
        engines = {}
        mx, options = task.mjx_model, task.solver_options
        d0 = mjx.make_data(mx)
        data = jax.vmap(lambda q, c: d0.replace(qpos=q, ctrl=c))(jnp.asarray(qpos, jnp.float32),
                                                                 jnp.asarray(ctrl, jnp.float32))
        engines["jax"] = (lambda d, n: jax.vmap(lambda d: stepping.substeps(mx, d, n, options, "every"))(d), data)
        if WARP_INSTALLED:
            wmx, wdata = warp_model_data(task, args.batch)
            engines["warp"] = (lambda d, n, wmx=wmx: jax.vmap(
                lambda d: jax.lax.scan(lambda d, _: (mjx.step(wmx, d), None), d, None, length=n)[0])(d), wdata)
        for impl, (step, d) in engines.items():
            step, done = jax.jit(step, static_argnums=1), 0
            for i, h in enumerate(horizons):
                d = step(d, h - done)
                done = h
                q = np.asarray(d.qpos, np.float64)
                err = np.abs(q - ref[i]).max(axis=1)
                emit({**common_fields(task, config), "check": "agree", "impl": impl, "physics_steps": h,
                      "batch": args.batch, "max_abs_dqpos": float(err.max()), "median_abs_dqpos": float(np.median(err)),
                      "finite": bool(np.all(np.isfinite(q))),
                      **{f"torso_z_{w}": [round(float(z.mean()), 4), round(float(z.mean(axis=1).std(ddof=1)
                                                                            / np.sqrt(len(z))), 4)]
                         for w, z in (("mean_se", q[:, torso_z]), ("mean_se_c", ref[i][:, torso_z]))}}, out)


def plot_agree(args, out):
    """The lines of ``agree`` runs in ``jsonl`` as a picture: median |qpos - qpos_C| over the worlds against
    physics steps, and the mean torso height's difference from C MuJoCo's; one colour per solver setting, JAX
    solid and Warp dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(line) for line in open(args.jsonl) if '"check": "agree"' in line]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 4.8))
    settings = sorted({(r["solver"], r["iterations"], r["ls_iterations"]) for r in rows})
    colors = plt.get_cmap("tab10").colors
    for color, key in zip(colors, settings):
        for impl, style, shift in (("jax", "-", 0.97), ("warp", "--", 1.03)):
            sel = sorted((r for r in rows if (r["solver"], r["iterations"], r["ls_iterations"]) == key
                          and r["impl"] == impl and np.isfinite(r["median_abs_dqpos"])), key=lambda r: r["physics_steps"])
            if not sel:
                continue
            label = f"{impl}, {key[0]} {key[1]} / {key[2]}"
            ax.plot([r["physics_steps"] for r in sel], [r["median_abs_dqpos"] for r in sel], style, marker="o", ms=3,
                    color=color, label=label)
            bx.errorbar([r["physics_steps"] * shift for r in sel],
                        [r["torso_z_mean_se"][0] - r["torso_z_mean_se_c"][0] for r in sel],
                        yerr=[r["torso_z_mean_se"][1] for r in sel], fmt=style, marker="o", ms=3, color=color,
                        capsize=2, label=label)
    ax.set(xscale="log", yscale="log", xlabel="physics steps from the same states and controls",
           ylabel="median over worlds of max |qpos - qpos_C|", title="trajectories: MJX against C MuJoCo")
    bx.axhline(0, color="k", lw=0.8)
    bx.set(xscale="log", ylim=(-0.15, 0.15), xlabel="physics steps",
           ylabel="mean torso height - C MuJoCo's (m), bars: s.e. over worlds",
           title="a statistic: the mean torso height")
    ax.legend(fontsize=7, ncol=2)
    fig.suptitle(f"Five ants, {rows[0]['batch']} worlds, random constant controls, each solver setting in "
                 f"both engines ({rows[0]['device']})", fontsize=10)
    fig.tight_layout()
    fig.savefig(args.png, dpi=120)
    print(f"wrote {args.png}")


def bench_c_step(model, task, nstep):
    qpos, ctrl = initial_states(task, 1)
    d = mujoco.MjData(model)
    d.qpos[:], d.ctrl[:] = qpos[0], ctrl[0]
    for _ in range(20):
        mujoco.mj_step(model, d)
    t0 = time.perf_counter()
    for _ in range(nstep):
        mujoco.mj_step(model, d)
    run_s = time.perf_counter() - t0
    return {"engine": "c_mj_step", "batch": 1, "nstep": nstep, "threads": 1, "run_s": round(run_s, 4),
            "env_steps_per_s": round(nstep / run_s, 1), "finite": bool(np.all(np.isfinite(d.qpos)))}


def bench_c_rollout(model, task, batch, nstep, nthread):
    from mujoco import rollout as mj_rollout

    qpos, ctrl = initial_states(task, batch)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    d = mujoco.MjData(model)
    state = np.zeros((batch, mujoco.mj_stateSize(model, spec)))
    for b in range(batch):
        d.qpos[:] = qpos[b]
        mujoco.mj_getState(model, d, state[b], spec)
    control = np.repeat(ctrl[:, None, :], nstep, axis=1)
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    with mj_rollout.Rollout(nthread=nthread) as runner:
        runner.rollout(model, datas, state, control[:, :2], nstep=2)  # warm-up
        t0 = time.perf_counter()
        runner.rollout(model, datas, state, control, nstep=nstep)
        run_s = time.perf_counter() - t0
    return {"engine": "c_rollout", "batch": batch, "nstep": nstep, "threads": nthread, "run_s": round(run_s, 4),
            **rates(batch * nstep / run_s, task.n_substeps, batch)}


def make_task(args, config: str, **extra) -> AntAggregation:
    overrides = {k: v for k, v in (("solver", args.solver), ("solver_iterations", args.iterations),
                                   ("ls_iterations", args.ls_iterations), ("jacobian", args.jacobian)) if v is not None}
    return AntAggregation(**{**CONFIGS[config], **overrides, **extra})


def world_size(task: AntAggregation) -> dict:
    """What MJX builds for one world of ``task``: contact slots, constraint rows, candidate pairs."""
    from mujoco.mjx._src import collision_driver

    model = task.swarm.model
    d = mjx.make_data(task.mjx_model)
    groups = collision_driver._geom_groups(model)  # the grouping MJX's collision() runs, one function per group
    body_ant = np.full(model.nbody, -1)
    for i, bodies in enumerate(task.swarm.ant_bodies):
        body_ant[bodies] = i
    ant_of = body_ant[model.geom_bodyid]  # per geom: its ant, -1 for the floor
    own = [(g1, g2) for pairs in groups.values() for g1, g2, _ in pairs if ant_of[g1] >= 0 and ant_of[g1] == ant_of[g2]]
    names = {int(t): mujoco.mjtGeom(t).name[7:].lower() for k in groups for t in k.types}
    return {"ncon": int(d._impl.contact.dist.shape[0]), "nefc": int(d._impl.efc_J.shape[0]), "nv": int(model.nv),
            "candidate_pairs": {f"{names[int(k.types[0])]}-{names[int(k.types[1])]}/condim{int(k.condim)}": len(v)
                                for k, v in groups.items()},
            "self_collision_pairs": len(own)}


def common_fields(task: AntAggregation, config: str) -> dict:
    model = stepping.configure(task.swarm.model, task.solver_options)
    return {"bench": "mjx_ants", "device": device_name(), "backend": jax.default_backend(), "config": config,
            "torso_floor": task.torso_floor, "max_ant_pairs": task.max_ant_pairs, "n_ants": task.n_agents,
            "nv": model.nv, "timestep": model.opt.timestep, "solver": task.solver,
            "iterations": task.solver_iterations, "ls_iterations": task.ls_iterations,
            "jacobian": task.solver_options.resolved_jacobian(), "cholesky": task.solver_options.resolved_cholesky(),
            "jax": jax.__version__, "mujoco": mujoco.__version__, "argv": sys.argv[1:]}


def structure(args, out):
    for config in args.config:
        task = make_task(args, config)
        emit({**common_fields(task, config), "measure": "structure", **world_size(task)}, out)


def check(args, out):
    """A fixed genome under each config: F and its components, mean and std over the episodes."""
    theta = np.load(args.genome).reshape(1, -1).astype(np.float32)
    keys = jax.random.split(jax.random.key(args.seed), args.episodes)
    for config in args.config:
        # the genome's own conditions (the run before issue 23): eq. 2's displacement, the standing pose
        task = make_task(args, config, n_steps=args.n_steps, progress=args.progress, start_pose=args.start_pose,
                         ant_model=args.ant_model)
        n_pair = task.swarm.model.npair

        def active(world, n_pair=n_pair, task=task):
            # ant-ant slots come first (condim 1 sorts before the floor's 3): touching ones per group
            dist = world.data._impl.contact.dist[: 3 * task.max_ant_pairs] if n_pair else jnp.zeros((0,))
            return jnp.sum((dist < 0).reshape(3, -1), axis=1) if n_pair else jnp.zeros(3, jnp.int32)

        run = jax.jit(jax.vmap(lambda k: rollout(task, k, jnp.asarray(theta), record_every=args.record_every,
                                                 record=active)))
        t0 = time.perf_counter()
        fit, comp, touching = run(keys)
        jax.block_until_ready(fit)
        wall = time.perf_counter() - t0
        comp = {k: np.asarray(v)[:, 0] for k, v in comp.items()}
        emit({**common_fields(task, config), "measure": "check", "genome": os.path.relpath(args.genome),
              "seed": args.seed, "episodes": args.episodes, "n_steps": task.n_steps, "progress": task.progress,
              "start_pose": task.start_pose, "ant_model": task.ant_model, "wall_s": round(wall, 1), **world_size(task),
              "F": [round(float(x), 3) for x in np.asarray(fit)[:, 0]],
              **{f"{k}_mean": round(float(np.mean(v)), 4) for k, v in comp.items()},
              **{f"{k}_std": round(float(np.std(v)), 4) for k, v in comp.items() if k in ("F", "P", "steps")},
              "max_touching_ant_ant_per_group": np.asarray(touching).max(axis=(0, 1)).tolist()}, out)


def speed(args, out):
    backend = jax.default_backend()
    batches = args.batches or (CPU_BATCHES if backend == "cpu" else GPU_BATCHES)
    n_control = args.n_control or (25 if backend == "cpu" else 250)
    nthread = os.cpu_count() or 1
    for config in args.config:
        task = make_task(args, config)
        model = stepping.configure(task.swarm.model, task.solver_options)
        common = {**common_fields(task, config), **{k: v for k, v in world_size(task).items() if k != "candidate_pairs"}}
        emit({**common, "event": "start", "batches": list(batches), "loadavg": [round(x, 2) for x in os.getloadavg()]},
             out)
        if not args.no_c:
            emit({**common, **bench_c_step(model, task, args.c_nstep)}, out)
        for b in batches:
            if "jax" in args.impl:
                emit({**common, **bench_mjx(task, b, n_control)}, out)
            if "warp" in args.impl:
                emit({**common, **bench_mjx_warp(task, b, n_control)}, out)
            if not args.no_c:
                emit({**common, **bench_c_rollout(model, task, b, args.c_rollout_nstep, nthread)}, out)
        emit({**common, "event": "end", "loadavg": [round(x, 2) for x in os.getloadavg()]}, out)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command")
    s = sub.add_parser("speed", help="MJX vs C MuJoCo env-steps/s (default)")
    st = sub.add_parser("structure", help="contact slots, constraint rows and candidate pairs per config (CPU)")
    c = sub.add_parser("check", help="a fixed genome's fitness under each config")
    a = sub.add_parser("agree", help="MJX's JAX and Warp implementations against C MuJoCo, same states")
    a.add_argument("--batch", type=int, default=8)
    a.add_argument("--horizons", type=int, nargs="+", default=[1, 4, 40, 400], help="physics steps")
    pa = sub.add_parser("plot-agree", help="the agree lines of a JSON-lines file as a PNG")
    pa.add_argument("jsonl")
    pa.add_argument("--png", required=True)
    for q in (s, st, c, a):
        q.add_argument("--config", nargs="+", choices=tuple(CONFIGS), default=list(CONFIGS))
        q.add_argument("--solver", choices=("newton", "cg"), default=None, help="override the task's solver")
        q.add_argument("--iterations", type=int, default=None, help="override the task's solver iterations")
        q.add_argument("--ls-iterations", type=int, default=None, help="override the task's line-search steps")
        q.add_argument("--jacobian", choices=("auto", "dense", "sparse"), default=None)
        q.add_argument("--out", default=None, help="also append the JSON lines to this file")
    c.add_argument("--genome", default=GENOME)
    c.add_argument("--episodes", type=int, default=4)
    c.add_argument("--n-steps", type=int, default=1000)
    c.add_argument("--record-every", type=int, default=10, help="steps between the touching-contact counts")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--progress", default="displacement", help="P's reading (the default genome's: displacement)")
    c.add_argument("--start-pose", default="rest", help="the start pose (the default genome's: rest)")
    c.add_argument("--ant-model", default="v1", help="the ant (the default genome's: v1; the paper scenario's: antbullet)")
    s.add_argument("--impl", nargs="+", choices=("jax", "warp"), default=["jax"], help="MJX implementations to time")
    s.add_argument("--batches", type=int, nargs="*", default=None)
    s.add_argument("--n-control", type=int, default=None, help="control steps (x4 physics steps) per timed MJX run")
    s.add_argument("--c-nstep", type=int, default=4000, help="mj_step steps on one thread")
    s.add_argument("--c-rollout-nstep", type=int, default=200, help="steps per world for mujoco.rollout")
    s.add_argument("--no-c", action="store_true")
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in ("reproduce", "compare"):
        p.error(f"{argv[0]!r} moved to the studies: evojax-swarm reproduce ant_aggregation "
                "(or ant_aggregation_variants) --profile quick|default|paper")
    if not argv or argv[0] not in ("speed", "structure", "check", "agree", "plot-agree", "-h", "--help"):
        argv = ["speed"] + list(argv)
    args = p.parse_args(argv)
    out = open(args.out, "a") if getattr(args, "out", None) else None
    try:
        {"speed": speed, "structure": structure, "check": check, "agree": agree,
         "plot-agree": plot_agree}[args.command](args, out)
    finally:
        if out is not None:
            out.close()


if __name__ == "__main__":
    main()
