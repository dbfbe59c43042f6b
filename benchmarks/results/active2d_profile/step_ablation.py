"""Where an unbatched active2d step goes on CPU: each part removed in turn (rotational normal, run-and-tumble,
disc-disc forces, walls), compiled apart, timed interleaved (7 rounds, best), one JSON line per variant.

    python benchmarks/results/active2d_profile/step_ablation.py 512 8192 > benchmarks/results/active2d_profile/step_ablation.jsonl
"""
import sys, time, json, contextlib, dataclasses, jax, jax.numpy as jnp
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
import active2d_scaling as S
from evojax_swarm import struct
from evojax_swarm.physics.active2d import dynamics as D, forces as F
T = 200
@contextlib.contextmanager
def patched(obj, name, value):
    old = getattr(obj, name); setattr(obj, name, value)
    try: yield
    finally: setattr(obj, name, old)
def variants(n):
    world, params = S.active2d_system(n, 0.5, "grid", capacity=3, force_chunk=n)
    yield "full", world, params, contextlib.nullcontext()
    yield "no rotational normal", world, params, patched(jax.random, "normal", lambda k, s, *a, **kw: jnp.zeros(s))
    yield "no run-and-tumble", struct.replace(world, spec=dataclasses.replace(world.spec, run_and_tumble=False)), params, contextlib.nullcontext()
    yield "no disc-disc forces", struct.replace(world, spec=dataclasses.replace(world.spec, neighbours="none")), params, contextlib.nullcontext()
    yield "no walls", world, params, patched(D, "wall_force", lambda w, x, r, k: jnp.zeros(2))
cases = []
for n in map(int, sys.argv[1:]):
    for name, w, p, ctx in variants(n):
        with ctx:
            c = jax.jit(lambda k, w, p=p: D.rollout(k, w, p, T)[0].position).lower(jax.random.key(1, impl="rbg"), w).compile()
        args = (jax.random.key(1, impl="rbg"), w)
        jax.block_until_ready(c(*args))
        cases.append((n, name, c, args, []))
for _ in range(7):
    for n, name, c, args, ts in cases:
        t0 = time.perf_counter(); jax.block_until_ready(c(*args)); ts.append(time.perf_counter() - t0)
full = {}
for n, name, c, args, ts in cases:
    us = min(ts) / T * 1e6
    full.setdefault(n, us)
    print(json.dumps({"n": n, "variant": name, "us_per_step": round(us, 1), "saved_us": round(full[n] - us, 1),
                      "saved_fraction": round(1 - us / full[n], 3)}))
