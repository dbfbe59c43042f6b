"""The five-ant swarm (seed 004): MJX against C MuJoCo, physics steps per second.

``speed`` (default) prints one JSON line per measurement, on the task's model and
solver options (CG, 4 iterations, 4 line-search steps; :mod:`evojax_swarm.physics.mjx.ants`
gives the measurements behind them; ``--solver newton --iterations 4 --ls-iterations 8``
times the previous default):

- ``engine = "mjx"``: ``jit(scan(vmap(substeps)))`` through :mod:`evojax_swarm.physics.mjx.stepping`
  (the pure-JAX Cholesky on CPU), one control step = 4 physics steps, random
  constant controls per world; compile time apart, timed after ``block_until_ready``
  on a warm executable. ``env_steps_per_s`` counts physics steps of one 5-ant world;
- ``engine = "c_mj_step"``: ``mujoco.mj_step`` on one thread, same model and options;
- ``engine = "c_rollout"``: ``mujoco.rollout`` over all cores at each batch size.

The evolution this benchmark used to run (``reproduce``, ``compare``) is now the studies
``ant_aggregation`` (the paper, seed 004) and ``ant_aggregation_variants`` (ours), on the one
run loop: ``evojax-swarm reproduce ant_aggregation --profile quick``::

    python benchmarks/mjx_ants.py speed --batches 1 16 64
    python benchmarks/mjx_ants.py speed --batches 1 640 4096 --n-control 100   # a GPU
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

CPU_BATCHES = (1, 16, 64, 256)
GPU_BATCHES = (1, 64, 256, 1024, 4096)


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
    return {"engine": "mjx", "batch": batch, "nstep": nstep, "compile_s": round(compile_s, 2), "run_s": round(run_s, 4),
            "env_steps_per_s": round(batch * nstep / run_s, 1),
            "control_steps_per_s": round(batch * n_control / run_s, 1),
            "finite": bool(np.all(np.isfinite(np.asarray(out.qpos))))}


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
            "env_steps_per_s": round(batch * nstep / run_s, 1)}


def speed(args):
    backend = jax.default_backend()
    batches = args.batches or (CPU_BATCHES if backend == "cpu" else GPU_BATCHES)
    n_control = args.n_control or (25 if backend == "cpu" else 250)
    overrides = {k: v for k, v in (("solver", args.solver), ("solver_iterations", args.iterations),
                                   ("ls_iterations", args.ls_iterations)) if v is not None}
    task = AntAggregation(**overrides)
    model = stepping.configure(task.swarm.model, task.solver_options)
    common = {"bench": "mjx_ants", "device": device_name(), "backend": backend, "n_ants": task.n_agents,
              "nv": model.nv, "timestep": model.opt.timestep, "solver": task.solver,
              "iterations": task.solver_iterations, "ls_iterations": task.ls_iterations,
              "jacobian": task.solver_options.resolved_jacobian(), "cholesky": task.solver_options.resolved_cholesky(),
              "jax": jax.__version__, "mujoco": mujoco.__version__}
    emit({**common, "event": "start", "batches": list(batches), "argv": sys.argv[1:],
          "loadavg": [round(x, 2) for x in os.getloadavg()]})
    nthread = os.cpu_count() or 1
    if not args.no_c:
        emit({**common, **bench_c_step(model, task, args.c_nstep)})
    for b in batches:
        emit({**common, **bench_mjx(task, b, n_control)})
        if not args.no_c:
            emit({**common, **bench_c_rollout(model, task, b, args.c_rollout_nstep, nthread)})
    emit({**common, "event": "end", "loadavg": [round(x, 2) for x in os.getloadavg()]})


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command")
    s = sub.add_parser("speed", help="MJX vs C MuJoCo env-steps/s (default)")
    s.add_argument("--batches", type=int, nargs="*", default=None)
    s.add_argument("--n-control", type=int, default=None, help="control steps (x4 physics steps) per timed MJX run")
    s.add_argument("--c-nstep", type=int, default=4000, help="mj_step steps on one thread")
    s.add_argument("--c-rollout-nstep", type=int, default=200, help="steps per world for mujoco.rollout")
    s.add_argument("--no-c", action="store_true")
    s.add_argument("--solver", choices=("newton", "cg"), default=None, help="override the task's solver")
    s.add_argument("--iterations", type=int, default=None, help="override the task's solver iterations")
    s.add_argument("--ls-iterations", type=int, default=None, help="override the task's line-search steps")
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in ("reproduce", "compare"):
        p.error(f"{argv[0]!r} moved to the studies: evojax-swarm reproduce ant_aggregation "
                "(or ant_aggregation_variants) --profile quick|default|paper")
    if not argv or argv[0] not in ("speed", "-h", "--help"):
        argv = ["speed"] + list(argv)
    speed(p.parse_args(argv))


if __name__ == "__main__":
    main()
