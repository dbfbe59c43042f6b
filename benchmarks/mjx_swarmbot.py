"""MJX against C MuJoCo on the swarm-bot (a line of 4 linked s-bots), side by side.

Prints one JSON line per measurement:

- ``engine = "mjx"``: ``jit(scan(vmap(mjx.step)))`` at each batch size, on the fast
  path of :mod:`evojax_swarm.physics.mjx` (compile time reported apart; timed after
  ``block_until_ready`` on a warm executable);
- ``engine = "mjx_stock"`` (``--stock``): the same loop with MuJoCo's default solver
  options (100 iterations, 50 line-search steps), to show what the fast path buys;
- ``engine = "c_mj_step"``: ``mujoco.mj_step`` on one thread, same model and options;
- ``engine = "c_rollout"``: ``mujoco.rollout`` over all cores at each batch size;
- ``--terrain hole_arena``: the same on the hole-avoidance arena (9 floor boxes over a
  drop, :mod:`evojax_swarm.physics.mjx.terrain`) instead of the plane, with MJX's broad
  phase pruning the sphere-box pairs (``max_geom_pairs``); ``--no-prune`` without it;
- ``engine = "generation"``: one full coordinated-motion generation through
  :class:`evojax_swarm.Trainer` (``scenarios/coordinated_motion.toml``: 100 genomes x
  5 trials x 150 control steps x 10 physics steps = 750k env-steps).

Device auto-detected: CPU by default, the GPU where one is present. Usage::

    python benchmarks/mjx_swarmbot.py                      # default batch list of the backend
    python benchmarks/mjx_swarmbot.py --batches 1 256 1024 --nstep 200 --stock
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx, rollout as mj_rollout

from evojax_swarm.physics import mjx as sbots

CPU_BATCHES = (1, 16, 64, 256, 1024)
GPU_BATCHES = (1, 16, 64, 256, 512, 1024, 2048, 4096, 8192)


def emit(record: dict) -> None:
    print(json.dumps(record), flush=True)


def device_name() -> str:
    d = jax.devices()[0]
    if d.platform == "cpu":
        return f"cpu ({platform.processor() or platform.machine()}, {sbots.stepping.cpu_threads()} threads)"
    return f"{d.platform} ({d.device_kind})"


def initial_states(model: mujoco.MjModel, swarm, batch: int, seed: int = 0):
    """Random chassis orientations (turrets unchanged) on the settled pose, random wheel commands."""
    rng = np.random.default_rng(seed)
    n = swarm.n_robots
    qpos = np.tile(swarm.qpos_rest, (batch, 1))
    yaw = rng.uniform(-np.pi, np.pi, (batch, n))
    qpos[:, swarm.turret_qpos] = -yaw  # chassis heading yaw under turrets of heading 0
    w = rng.uniform(-3.375, 3.375, (batch, n, 2))
    turret = swarm.geometry.k * (w[..., 0] - w[..., 1])
    ctrl = np.concatenate([w, turret[..., None]], axis=-1).reshape(batch, -1)
    return qpos, ctrl


def bench_mjx(model, swarm, batch, nstep, engine, options):
    mx = mjx.put_model(model)
    qpos, ctrl = initial_states(model, swarm, batch)
    d0 = mjx.make_data(mx)
    data = jax.vmap(lambda q, c: d0.replace(qpos=q, ctrl=c))(jnp.asarray(qpos, jnp.float32), jnp.asarray(ctrl, jnp.float32))

    def run(d):
        step = jax.vmap(lambda d: sbots.substeps(mx, d, 1, options))
        return jax.lax.scan(lambda d, _: (step(d), None), d, None, length=nstep)[0]

    t0 = time.perf_counter()
    compiled = jax.jit(run).lower(data).compile()
    compile_s = time.perf_counter() - t0
    out = compiled(data)
    jax.block_until_ready(out)  # warm-up
    t0 = time.perf_counter()
    out = compiled(data)
    jax.block_until_ready(out)
    run_s = time.perf_counter() - t0
    finite = bool(np.all(np.isfinite(np.asarray(out.qpos))))
    return {"engine": engine, "batch": batch, "nstep": nstep, "compile_s": round(compile_s, 3), "run_s": round(run_s, 4),
            "env_steps_per_s": round(batch * nstep / run_s, 1), "ms_per_step": round(run_s / nstep * 1e3, 4), "finite": finite}


def bench_c_step(model, swarm, nstep):
    qpos, ctrl = initial_states(model, swarm, 1)
    d = mujoco.MjData(model)
    d.qpos[:] = qpos[0]
    d.ctrl[:] = ctrl[0]
    for _ in range(20):
        mujoco.mj_step(model, d)
    t0 = time.perf_counter()
    for _ in range(nstep):
        mujoco.mj_step(model, d)
    run_s = time.perf_counter() - t0
    return {"engine": "c_mj_step", "batch": 1, "nstep": nstep, "threads": 1, "run_s": round(run_s, 4),
            "env_steps_per_s": round(nstep / run_s, 1)}


def bench_c_rollout(model, swarm, batch, nstep, nthread):
    qpos, ctrl = initial_states(model, swarm, batch)
    nstate = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    d = mujoco.MjData(model)
    state = np.zeros((batch, nstate))
    for b in range(batch):
        d.qpos[:] = qpos[b]
        mujoco.mj_getState(model, d, state[b], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    control = np.repeat(ctrl[:, None, :], nstep, axis=1)
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    with mj_rollout.Rollout(nthread=nthread) as runner:
        runner.rollout(model, datas, state, control[:, :2], nstep=2)  # warm-up (thread pool)
        t0 = time.perf_counter()
        runner.rollout(model, datas, state, control, nstep=nstep)
        run_s = time.perf_counter() - t0
    return {"engine": "c_rollout", "batch": batch, "nstep": nstep, "threads": nthread, "run_s": round(run_s, 4),
            "env_steps_per_s": round(batch * nstep / run_s, 1)}


def bench_generation(scenario: Path, overrides: list[str]):
    from evojax_swarm import experiment
    import evojax_swarm.tasks  # noqa: F401  (registers the tasks)

    raw = experiment.apply_overrides(experiment.load_scenario(scenario), ["chunk=1"] + overrides)
    exp = experiment.build(raw)
    trainer = exp.trainer
    state = trainer.init(jax.random.key(0))
    t0 = time.perf_counter()
    state, _ = trainer.run(state, 1)
    jax.block_until_ready(state)
    first_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    state, hist = trainer.run(state, 1)
    jax.block_until_ready(state)
    run_s = time.perf_counter() - t0
    task = exp.task
    env_steps = trainer.n_teams * trainer.n_trials * task.n_steps * task.n_substeps
    return {"engine": "generation", "scenario": scenario.stem, "overrides": overrides, "pop": trainer.n_teams,
            "n_trials": trainer.n_trials, "compile_s": round(first_s - run_s, 2), "run_s": round(run_s, 3),
            "env_steps": env_steps, "env_steps_per_s": round(env_steps / run_s, 1),
            "fitness_best": float(hist["fitness_best"][-1]), "compiled_chunks": trainer.compiled_chunks}


def bench_replications(scenario: Path, overrides: list[str], n_replications: int):
    """``Trainer.replicate``: n independent evolutions vmapped together, one generation each."""
    from evojax_swarm import experiment
    import evojax_swarm.tasks.coordinated_motion  # noqa: F401

    exp = experiment.build(experiment.apply_overrides(experiment.load_scenario(scenario), overrides))
    trainer = exp.trainer
    keys = jax.random.split(jax.random.key(1), n_replications)
    t0 = time.perf_counter()
    states, _ = trainer.replicate(keys, 1)
    jax.block_until_ready(states)
    first_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    states, _ = trainer.replicate(keys, 1)
    jax.block_until_ready(states)
    run_s = time.perf_counter() - t0
    task = exp.task
    env_steps = n_replications * trainer.n_teams * trainer.n_trials * task.n_steps * task.n_substeps
    return {"engine": "replications", "replications": n_replications, "generations": 1, "pop": trainer.n_teams,
            "n_trials": trainer.n_trials, "compile_s": round(first_s - run_s, 2), "run_s": round(run_s, 3),
            "env_steps_per_s": round(env_steps / run_s, 1)}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batches", type=int, nargs="*", default=None)
    p.add_argument("--nstep", type=int, default=None, help="physics steps per timed MJX run")
    p.add_argument("--c-nstep", type=int, default=3000, help="mj_step steps (one thread)")
    p.add_argument("--c-rollout-nstep", type=int, default=200, help="steps per world for mujoco.rollout")
    p.add_argument("--reference", action="store_true",
                   help="also run mujoco.mjx._src.test_util.benchmark on the same model (one batch)")
    p.add_argument("--formation", default="line", choices=sorted(sbots.FORMATIONS))
    p.add_argument("--n", type=int, default=4)
    p.add_argument("--links", default="rigid", choices=["rigid", "weld", "semirigid"])
    p.add_argument("--jacobian", default="auto", choices=["auto", "dense", "sparse"])
    p.add_argument("--cholesky", default="auto", choices=["auto", "jax", "lapack"])
    p.add_argument("--stock", action="store_true", help="also time MuJoCo's default solver options (one batch)")
    p.add_argument("--stock-nstep", type=int, default=50)
    p.add_argument("--no-c", action="store_true")
    p.add_argument("--no-generation", action="store_true")
    p.add_argument("--generation-set", nargs="*", default=[], help="--set overrides for the generation run")
    p.add_argument("--replications", type=int, default=0, help="also time one generation of n vmapped evolutions")
    p.add_argument("--terrain", default="plane", choices=["plane", "hole_arena"])
    p.add_argument("--no-prune", action="store_true", help="hole_arena: every sphere-box pair (no max_geom_pairs)")
    p.add_argument("--scenario", default="coordinated_motion", help="scenario of the generation run")
    args = p.parse_args(argv)

    backend = jax.default_backend()
    batches = args.batches or (CPU_BATCHES if backend == "cpu" else GPU_BATCHES)
    nstep = args.nstep or (200 if backend == "cpu" else 1000)
    terrain = None
    if args.terrain == "hole_arena":
        from evojax_swarm.physics.mjx import terrain as terrain_lib

        terrain = terrain_lib.hole_arena()
    swarm = sbots.build(sbots.make_formation(args.formation, args.n), links=args.links, terrain=terrain)
    if args.no_prune and terrain is not None:
        xml = swarm.xml.split("  <custom>")[0] + "</mujoco>\n" if "<custom>" in swarm.xml else swarm.xml
        swarm = dataclasses.replace(swarm, xml=xml, model=mujoco.MjModel.from_xml_string(xml))
    options = sbots.SolverOptions(jacobian=args.jacobian, cholesky=args.cholesky)
    model = sbots.configure(swarm.model, options)
    if options.resolved_cholesky() == "lapack":
        sbots.check_no_concurrent_cholesky(model)
    common = {"bench": "mjx_swarmbot", "device": device_name(), "backend": backend, "model": swarm.model.names.split(b"\0")[0].decode(),
              "nv": model.nv, "jacobian": options.resolved_jacobian(), "cholesky": options.resolved_cholesky(),
              "solver": options.solver,
              "iterations": options.iterations, "ls_iterations": options.ls_iterations,
              "jax": jax.__version__, "mujoco": mujoco.__version__, "terrain": args.terrain,
              "max_geom_pairs": not args.no_prune and "max_geom_pairs" in swarm.xml,
              "xla_flags": os.environ.get("XLA_FLAGS", ""),
              "ncon_slots": int(mjx.make_data(mjx.put_model(model))._impl.contact.dist.shape[0])}
    emit({**common, "event": "start", "batches": list(batches), "argv": sys.argv[1:],
          "loadavg": [round(x, 2) for x in os.getloadavg()]})

    nthread = os.cpu_count() or 1
    if not args.no_c:
        emit({**common, **bench_c_step(model, swarm, args.c_nstep)})
    for b in batches:
        emit({**common, **bench_mjx(model, swarm, b, nstep, "mjx", options)})
        if not args.no_c:
            emit({**common, **bench_c_rollout(model, swarm, b, args.c_rollout_nstep, nthread)})
    if args.stock:
        stock_options = dataclasses.replace(options, iterations=100, ls_iterations=50)
        stock = sbots.configure(swarm.model, stock_options)
        b = 256 if backend == "cpu" else 512
        emit({**common, "iterations": 100, "ls_iterations": 50,
              **bench_mjx(stock, swarm, b, args.stock_nstep, "mjx_stock", stock_options)})
    if args.reference:
        from mujoco.mjx._src import test_util

        b = 256 if backend == "cpu" else 512
        jit_s, run_s, steps = test_util.benchmark(copy.deepcopy(swarm.model), nstep=nstep, batch_size=b)
        emit({**common, "engine": "mjx_test_util_benchmark", "batch": b, "nstep": nstep, "compile_s": round(jit_s, 3),
              "run_s": round(run_s, 4), "env_steps_per_s": round(steps / run_s, 1), "ms_per_step": round(run_s / nstep * 1e3, 4),
              "note": "pmap(scan(vmap(step))), Newton, 1 iteration, 4 ls; jacobian as the model's (auto); timed on first run"})
    if not args.no_generation:
        scenario = Path(__file__).resolve().parent.parent / "scenarios" / f"{args.scenario}.toml"
        emit({**common, **bench_generation(scenario, args.generation_set)})
        if args.replications:
            emit({**common, **bench_replications(scenario, args.generation_set, args.replications)})
    emit({**common, "event": "end", "loadavg": [round(x, 2) for x in os.getloadavg()]})


if __name__ == "__main__":
    main()
