"""Throughput of the grid path: agent-steps per second, compile time apart.

Slow (run with ``-m slow -s``); prints one JSON line per measurement. A crowded
square arena (packing fraction 0.5 or 0.1), half aligners and half fronters,
run-and-tumble on, defaults otherwise (dt = 0.01 s, capacity 4).
"""

import json
import time

import jax
import numpy as np
import pytest

from evojax_swarm.physics import active2d as a
from evojax_swarm.physics.active2d import constants as C

R = C.MORPHOBOT_RADIUS


def _world(n, packing, seed=0):
    side = float(np.sqrt(n * np.pi * R**2 / packing))
    walls = a.box_arena(side, side)
    spacing = 0.95 * 2 * R * np.sqrt(0.9069 / packing)  # a bit denser than a lattice of that packing
    pos = a.hex_positions(3 * n, spacing)
    inside = np.all(np.abs(pos) < side / 2 - 1.01 * R, axis=1)
    pos = pos[inside][:n]
    assert len(pos) == n
    spec = a.make_spec(n, walls)
    kappa = np.where(np.arange(n) % 2 == 0, C.KAPPA_ALIGNER, C.KAPPA_FRONTER)
    params = a.make_params(a.make_bodies(n, kappa=kappa), walls=walls)
    return a.init_world(jax.random.key(seed), spec, params, pos), params


def _measure(run, args, agent_steps, repeats=3):
    t0 = time.perf_counter()
    compiled = run.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(*args))  # warm-up
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(*args))
        best = min(best, time.perf_counter() - t0)
    return out, compile_s, best, agent_steps / best


@pytest.mark.slow
@pytest.mark.parametrize("packing", [0.5, 0.1])
@pytest.mark.parametrize("n", [512, 2048, 8192])
def test_grid_throughput(n, packing):
    world, params = _world(n, packing)
    n_steps = max(100, 1_000_000 // n // 100 * 100)
    run = jax.jit(lambda k, w, p: a.rollout(k, w, p, n_steps)[0])
    final, compile_s, run_s, rate = _measure(run, (jax.random.key(1), world, params), n * n_steps)
    assert not bool(final.overflow)
    print(
        json.dumps(
            dict(
                bench="active2d_grid_step",
                backend=jax.default_backend(),
                device=str(jax.devices()[0].device_kind),
                n_agents=n,
                packing=packing,
                n_steps=n_steps,
                compile_s=round(compile_s, 3),
                run_s=round(run_s, 4),
                us_per_step=round(1e6 * run_s / n_steps, 1),
                agent_steps_per_s=round(rate),
            )
        )
    )


@pytest.mark.slow
@pytest.mark.parametrize("batch, n", [(16, 512), (64, 512)])
def test_batched_worlds_throughput(batch, n):
    world, params = _world(n, 0.5)
    worlds = jax.tree.map(lambda x: np.broadcast_to(x, (batch,) + x.shape), world)
    keys = jax.random.split(jax.random.key(2), batch)
    n_steps = 200
    run = jax.jit(jax.vmap(lambda k, w: a.rollout(k, w, params, n_steps)[0]))
    final, compile_s, run_s, rate = _measure(run, (keys, worlds), batch * n * n_steps)
    assert not bool(final.overflow.any())
    print(
        json.dumps(
            dict(
                bench="active2d_grid_step_vmapped",
                backend=jax.default_backend(),
                device=str(jax.devices()[0].device_kind),
                batch=batch,
                n_agents=n,
                n_steps=n_steps,
                compile_s=round(compile_s, 3),
                run_s=round(run_s, 4),
                agent_steps_per_s=round(rate),
            )
        )
    )
