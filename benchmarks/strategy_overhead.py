"""Optimizer overhead: one ask + tell per generation, ours against evosax.

For OpenAI-ES (vs ``evosax.algorithms.Open_ES`` with Adam) and PSO (vs
``evosax.algorithms.PSO``, a global-best swarm) at population 256 and dimension
1000. Each side's generation is one jitted function of ``(key, state)`` that asks,
scores the candidates with the sphere function *inside* the function (so nothing
is constant-folded away; evosax minimizes ``sum x^2``, we maximize its negative)
and tells. Measured per side:

- ``loop``: the jitted generation called from Python, ``--generations`` times;
- ``scan``: ``--scan`` generations under one ``lax.scan`` (no dispatch per step).

Compile time is reported apart; timing starts after a warm-up and stops after
``block_until_ready``; the median of ``--repeats`` runs is reported. Sides are
timed alternately so that machine noise hits both. One JSON line per
measurement on stdout (and appended to ``--out``), then a table of ratios
(ours / evosax; below 1 means we are faster).

    python benchmarks/strategy_overhead.py [--pop 256 --dim 1000 --out FILE]

Results append to ``benchmarks/results/strategy_overhead_<platform>.jsonl``
(``..._cpu.jsonl`` on a CPU) unless ``--out`` says otherwise.

evosax is a benchmark-only extra (``pip install evojax_swarm[bench]``).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

try:
    import evosax  # noqa: F401
    import optax  # noqa: E402
    from evosax.algorithms import PSO as EvosaxPSO  # noqa: E402
    from evosax.algorithms import Open_ES as EvosaxOpenES  # noqa: E402
    from evosax.algorithms import SimpleGA as EvosaxSimpleGA  # noqa: E402
except ImportError as err:  # pragma: no cover - depends on the environment
    sys.exit(f"strategy_overhead: evosax is needed for this benchmark ({err}); pip install 'evojax_swarm[bench]'")

from evojax_swarm.strategies.openai_es import OpenAIES  # noqa: E402
from evojax_swarm import struct  # noqa: E402
from evojax_swarm.strategies.ga import GA  # noqa: E402
from evojax_swarm.strategies.noise_resistant_ga import NoiseResistantGA  # noqa: E402
from evojax_swarm.strategies.noise_resistant_pso import NoiseResistantPSO  # noqa: E402
from evojax_swarm.strategies.pso import PSO  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"


def _version(package: str) -> str:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def sphere(x):
    return jnp.sum(x * x, axis=-1)


# -- one generation per side ----------------------------------------------------
def ours(strategy, **params_overrides):
    params = struct.replace(strategy.default_params(), **params_overrides)

    def init(key):
        return strategy.init(key, params)

    def generation(key, state):
        k_ask, k_tell = jax.random.split(key)
        genomes, state = strategy.ask(k_ask, state, params)
        fitness = -sphere(strategy.decode(genomes))
        state, _ = strategy.tell(k_tell, genomes, fitness, state, params)
        return state

    return init, generation


def evosax_side(algorithm, kind, dim, lo=-10.0, hi=10.0):
    params = algorithm.default_params

    def init(key):
        if kind == "distribution":
            k_mean, k_init = jax.random.split(key)
            mean = 0.1 * jax.random.normal(k_mean, (dim,))
            return algorithm.init(k_init, mean, params)
        k_pop, k_init = jax.random.split(key)
        population = jax.random.uniform(k_pop, (algorithm.population_size, dim), minval=lo, maxval=hi)
        return algorithm.init(k_init, population, sphere(population), params)

    def generation(key, state):
        k_ask, k_tell = jax.random.split(key)
        population, state = algorithm.ask(k_ask, state, params)
        state, _ = algorithm.tell(k_tell, population, sphere(population), state, params)
        return state

    return init, generation


def contenders(pop, dim):
    """(strategy label, impl, init, generation, evosax label it is compared with)."""
    open_es = EvosaxOpenES(
        population_size=pop,
        solution=jnp.zeros(dim),
        optimizer=optax.adam(0.01),  # the same optimizer as ours
        std_schedule=optax.constant_schedule(0.02),
    )
    pso = EvosaxPSO(population_size=pop, solution=jnp.zeros(dim))
    simple_ga = EvosaxSimpleGA(population_size=pop, solution=jnp.zeros(dim))
    # Noise-resistant variants evaluate 2 * pop_size candidates per generation
    # (pop_size new + pop_size re-evaluations), so pop_size = pop // 2 scores
    # the same number of candidates as the evosax side.
    # evosax's SimpleGA (Such et al. 2017) keeps the best half and adds N(0, 1) noise to
    # every gene: our GA with n_parents = pop / 2, sigma 1 and mutation_rate 1 is the same
    # algorithm. "ga_rate0.03" is the swarm-bot papers' sparse mutation (3% of the genes),
    # which evosax has no operator for: its per-gene mask is a second Threefry pass.
    ga_kw = dict(encoding="real", n_parents=pop // 2)
    like_evosax = dict(mutation_rate=1.0, sigma=1.0)
    return [
        ("openai_es", "evosax", *evosax_side(open_es, "distribution", dim), "openai_es"),
        ("openai_es", "evojax_swarm", *ours(OpenAIES(dim=dim, pop_size=pop)), "openai_es"),
        ("pso", "evosax", *evosax_side(pso, "population", dim), "pso"),
        ("pso", "evojax_swarm", *ours(PSO(dim=dim, pop_size=pop, topology="global")), "pso"),
        ("pso_ring", "evojax_swarm", *ours(PSO(dim=dim, pop_size=pop, topology="ring")), "pso"),
        ("nr_pso", "evojax_swarm", *ours(NoiseResistantPSO(dim=dim, pop_size=pop // 2, topology="global")), "pso"),
        ("ga", "evosax", *evosax_side(simple_ga, "population", dim), "ga"),
        ("ga", "evojax_swarm", *ours(GA(dim=dim, pop_size=pop, **ga_kw), **like_evosax), "ga"),
        ("ga_rate0.03", "evojax_swarm", *ours(GA(dim=dim, pop_size=pop, **ga_kw)), "ga"),
        ("nr_ga", "evojax_swarm",
         *ours(NoiseResistantGA(dim=dim, pop_size=pop // 2, encoding="real", n_parents=pop // 4), **like_evosax), "ga"),
    ]


# -- timing ------------------------------------------------------------------------
def compile_both(init, generation, key, n_scan):
    state = jax.jit(init)(key)
    jax.block_until_ready(state)
    step = jax.jit(generation)
    t0 = time.perf_counter()
    step = step.lower(key, state).compile()
    compile_loop = time.perf_counter() - t0

    def scanned(key, state):
        def body(state, k):
            return generation(k, state), None

        return jax.lax.scan(body, state, jax.random.split(key, n_scan))[0]

    t0 = time.perf_counter()
    scan = jax.jit(scanned).lower(key, state).compile()
    compile_scan = time.perf_counter() - t0
    return state, step, scan, compile_loop, compile_scan


def time_loop(step, state, keys):
    state = jax.block_until_ready(step(keys[0], state))  # warm-up
    t0 = time.perf_counter()
    for k in keys:
        state = step(k, state)
    jax.block_until_ready(state)
    return (time.perf_counter() - t0) / len(keys), state


def time_scan(scan, state, key, n_scan):
    state = jax.block_until_ready(scan(key, state))  # warm-up
    t0 = time.perf_counter()
    state = jax.block_until_ready(scan(key, state))
    return (time.perf_counter() - t0) / n_scan, state


# -- stream-changing options (never the default; measured only) -------------------
def apply_options(options):
    """Monkeypatch variants that change the random stream, to measure what they would gain.

    ``ga_hash_hits``: the GA's per-gene mutation mask from one Threefry pair and a
    lowbias32 hash per gene (as PSO's r1, r2) instead of a second Threefry draw of
    ``pop * dim`` words. ``pso_particle_r``: r1, r2 drawn once per particle (shared
    over the dimensions), as evosax's PSO does, instead of hashed per dimension.
    Outputs differ from the library's; these are not used by the library.
    """
    import math

    from evojax_swarm.strategies import ga as ga_mod
    from evojax_swarm.strategies import pso as pso_mod

    if "ga_hash_hits" in options:
        def mutate_real(key, genes, rate, sigma, lo, hi):
            k_where, k_noise = jax.random.split(key)
            stride, offset = jax.random.bits(k_where, (2,), jnp.uint32)
            index = jax.lax.iota(jnp.uint32, math.prod(genes.shape)).reshape(genes.shape)
            word = pso_mod._lowbias32(index * (stride | jnp.uint32(1)) + offset)
            hit = (word >> 8).astype(jnp.float32) * jnp.float32(2.0**-24) < rate
            noise = sigma * jax.random.normal(k_noise, genes.shape, genes.dtype)
            return jnp.clip(genes + jnp.where(hit, noise, 0.0), lo, hi)

        ga_mod.mutate_real = mutate_real
    if "pso_particle_r" in options:
        def acceleration_weights(key, shape):
            r = jax.random.uniform(key, (2,) + tuple(shape[:-1]) + (1,), jnp.float32)
            return r[0], r[1]

        pso_mod.acceleration_weights = acceleration_weights


def only_versus(only):
    table = {"openai_es": "openai_es", "pso": "pso", "pso_ring": "pso", "nr_pso": "pso", "ga": "ga", "ga_rate0.03": "ga", "nr_ga": "ga"}
    return {table[x] for x in only}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pop", type=int, default=256)
    parser.add_argument("--dim", type=int, default=1000)
    parser.add_argument("--generations", type=int, default=200, help="timed calls of the jitted generation")
    parser.add_argument("--scan", type=int, default=100, help="generations per scanned call")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--modes", default="loop,scan", help="comma-separated subset of loop,scan")
    parser.add_argument("--only", default="", help="comma-separated strategy labels to keep (evosax counterparts kept)")
    parser.add_argument("--condition", default=None,
                        help="label of the machine condition (default: 'pinned:<cpus>' when the affinity mask is "
                             "narrower than the machine, else 'quiet:<cpus>')")
    parser.add_argument("--out", type=Path, default=None,
                        help="JSON lines are appended here (default: benchmarks/results/strategy_overhead_<platform>.jsonl)")
    parser.add_argument("--option", default="", help="comma-separated stream-changing variants to measure "
                        "instead of the library's code (ga_hash_hits, pso_particle_r); see apply_options")
    args = parser.parse_args(argv)
    options = sorted(filter(None, args.option.split(",")))
    apply_options(options)

    device = jax.devices()[0]
    if args.out is None:
        args.out = RESULTS / f"strategy_overhead_{device.platform}.jsonl"
    cpus = sorted(os.sched_getaffinity(0))
    condition = args.condition or (f"pinned:{len(cpus)}" if len(cpus) < os.cpu_count() else f"quiet:{len(cpus)}")
    modes = [m for m in args.modes.split(",") if m]
    common = {
        "benchmark": "strategy_overhead",
        "machine": os.uname().nodename,
        "cpus_allowed": cpus,
        "condition": condition,
        "loadavg_start": [round(x, 2) for x in os.getloadavg()],
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "options": options,
        "pop": args.pop,
        "dim": args.dim,
        "device": f"{device.platform}:{device.device_kind}",
        "jax_version": jax.__version__,
        "evosax_version": _version("evosax"),
        "command": " ".join([os.path.basename(sys.executable)] + sys.argv),
    }
    key = jax.random.key(0)
    entries = []
    only = set(filter(None, args.only.split(",")))
    for label, impl, init, generation, versus in contenders(args.pop, args.dim):
        if only and impl != "evosax" and label not in only:
            continue
        if only and impl == "evosax" and not any(v == label for v in only_versus(only)):
            continue
        state, step, scan, c_loop, c_scan = compile_both(init, generation, key, args.scan)
        entries.append(dict(label=label, impl=impl, versus=versus, state=state, step=step, scan=scan,
                            compile={"loop": c_loop, "scan": c_scan}, times={"loop": [], "scan": []}))

    # A list of separate keys, so that the timed loop does not index an array.
    keys = list(jax.random.split(jax.random.key(1), args.generations))
    for _ in range(args.repeats):  # interleaved: every side once per round
        for e in entries:
            if "loop" in modes:
                dt, e["state"] = time_loop(e["step"], e["state"], keys)
                e["times"]["loop"].append(dt)
            if "scan" in modes:
                dt, e["state"] = time_scan(e["scan"], e["state"], jax.random.key(2), args.scan)
                e["times"]["scan"].append(dt)

    loadavg_end = [round(x, 2) for x in os.getloadavg()]
    per_gen = {(e["label"], e["impl"], mode): statistics.median(e["times"][mode]) for e in entries for mode in modes}
    best = {(e["label"], e["impl"], mode): min(e["times"][mode]) for e in entries for mode in modes}
    lines = []
    for e in entries:
        for mode in modes:
            us = per_gen[(e["label"], e["impl"], mode)] * 1e6
            ref = per_gen[(e["versus"], "evosax", mode)] * 1e6
            us_best = best[(e["label"], e["impl"], mode)] * 1e6
            ref_best = best[(e["versus"], "evosax", mode)] * 1e6
            lines.append({
                **common,
                "loadavg_end": loadavg_end,
                "per_gen_us_best": round(us_best, 2),
                "ratio_vs_evosax_best": round(us_best / ref_best, 3),
                "impl": e["impl"],
                "strategy": e["label"],
                "compared_with": f"evosax:{e['versus']}",
                "mode": mode,
                "compile_s": round(e["compile"][mode], 4),
                "per_gen_us": round(us, 2),
                "per_gen_us_runs": [round(t * 1e6, 2) for t in e["times"][mode]],
                "ratio_vs_evosax": round(us / ref, 3),
            })
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "a") as f:
        for line in lines:
            text = json.dumps(line)
            print(text)
            f.write(text + "\n")

    print(f"\ncondition {condition}, load {common['loadavg_start']} -> {loadavg_end}; median (best)")
    print(f"{'strategy':<12}{'mode':<6}{'evosax us':>12}{'ours us':>12}{'ratio':>8}{'best ratio':>11}{'compile ours/evosax s':>24}")
    by_key = {(ln["strategy"], ln["impl"], ln["mode"]): ln for ln in lines}
    for ln in lines:
        if ln["impl"] != "evojax_swarm":
            continue
        ref = by_key[(ln["compared_with"].split(":")[1], "evosax", ln["mode"])]
        print(f"{ln['strategy']:<12}{ln['mode']:<6}{ref['per_gen_us']:>12.1f}{ln['per_gen_us']:>12.1f}"
              f"{ln['ratio_vs_evosax']:>8.2f}{ln['ratio_vs_evosax_best']:>11.2f}{ln['compile_s']:>12.3f}/{ref['compile_s']:.3f}")


if __name__ == "__main__":
    main()
