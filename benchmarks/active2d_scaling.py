"""active2d throughput against N and batches of swarms; grid vs dense; vs jax-md.

    python benchmarks/active2d_scaling.py [--sizes 64 128 ... 8192] [--batches 8x512 64x8192]
        [--packing 0.5] [--rng rbg|threefry] [--dense-max N] [--no-jax-md] [--quick]

One JSON line per measurement (timed after ``block_until_ready``, best of
``--repeats``, compile time apart) to stdout and to
``benchmarks/results/active2d_scaling_<device>.jsonl``, a PNG of the scaling beside
it, and a closing table against the goals of issue 3: cost per agent-step flat
within 1.3x from 512 to 8192 agents; >= 3x jax-md's throughput on the same system
and device; >= 1e9 agent-steps/s for 64 swarms x 8192 agents (on an H100).

The system: equal soft discs (Morphobot radius 2.4 cm, harmonic contacts
k = 25 N/m, mobility 1, dt = 0.01 s) at packing fraction ``--packing`` in a square
box of side ``sqrt(N pi R^2 / packing)``, started on a triangular lattice.

* active2d (``impl = active2d-grid`` / ``active2d-dense``): half aligners, half
  fronters, run-and-tumble, rotational noise, box walls: eqs. 1-2 in full;
* jax-md (``impl = jax-md-brownian``): ``jax_md.simulate.brownian`` with
  ``energy.soft_sphere_neighbor_list`` (alpha = 2, sigma = 2R, epsilon = k sigma^2,
  so the same harmonic force), gamma = 1 / mobility, in a periodic box of the same
  side; its neighbour list is updated every step (``nbrs.update``, which rebuilds
  only when a disc has moved half the skin) and checked for overflow afterwards
  (reallocated and rerun, outside jit, as jax-md prescribes). jax-md's system is
  passive (no self-propulsion, alignment or tumbles), so it does less work per
  agent-step than active2d. jax-md is a benchmark-only extra (``pip install
  '.[bench]'``): when it does not import, one JSON line says ``skipped`` and why. On
  the H100 machine (jax 0.11.2) no released flax imports (flax 0.12 needs
  ``jax.experimental.hijax.HiPrimitive``, renamed there; flax 0.11 needs
  ``jax._src.core.mutable_array``, removed); jax-md imports flax only for its
  neural-network potentials, so the benchmark then imports it with inert flax
  stand-ins (``import_jax_md``) and says so in one JSON line.

Peak memory: ``memory_stats()["peak_bytes_in_use"]`` on accelerators (process-wide
peak so far), the process's max RSS on CPU (also cumulative), and XLA's own
``temp_bytes`` of each executable (per measurement).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import resource
import sys
import time
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from evojax_swarm.physics import active2d as a  # noqa: E402
from evojax_swarm.physics.active2d import constants as C  # noqa: E402

R = C.MORPHOBOT_RADIUS
K_REP = 25.0
DT = 0.01
SIZES = [64, 128, 256, 512, 1024, 2048, 4096, 8192]
BATCHES = [(8, 512), (64, 512), (8, 8192), (64, 8192)]


# -- environment ----------------------------------------------------------------------------


def device_info() -> dict:
    d = jax.devices()[0]
    kind = getattr(d, "device_kind", d.platform)
    label = d.platform if d.platform == "cpu" else f"{d.platform}_{kind}"
    label = "".join(c if c.isalnum() else "_" for c in label).strip("_").lower()
    return {"backend": d.platform, "device": kind, "device_label": label, "n_devices": jax.device_count(),
            "jax": jax.__version__, "python": sys.version.split()[0]}  # fmt: skip


def device_memory_bytes() -> float:
    stats = _memory_stats()
    return float(stats.get("bytes_limit", math.inf)) if stats else math.inf


def _memory_stats() -> dict | None:
    try:
        return jax.devices()[0].memory_stats()
    except Exception:  # CPU backends may not implement it
        return None


def peak_memory() -> dict:
    stats = _memory_stats()
    if stats and "peak_bytes_in_use" in stats:
        return {"peak_bytes": int(stats["peak_bytes_in_use"]), "peak_source": "device memory_stats (cumulative)"}
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    return {"peak_bytes": int(rss) * 1024, "peak_source": "process max RSS (cumulative)"}


def temp_bytes(compiled) -> int | None:
    try:
        return int(compiled.memory_analysis().temp_size_in_bytes)
    except Exception:
        return None


def make_key(seed: int, rng: str):
    return jax.random.key(seed, impl=rng)


# -- systems --------------------------------------------------------------------------------


def box_side(n: int, packing: float) -> float:
    return float(np.sqrt(n * np.pi * R**2 / packing))


def lattice(n: int, side: float, packing: float) -> np.ndarray:
    """n non-overlapping discs on a triangular lattice inside the box, as loose as fits."""
    spacing = 2 * R * np.sqrt(0.9069 / packing)
    while spacing >= 2.02 * R:
        pos = a.hex_positions(4 * n + 64, spacing)
        pos = pos[np.all(np.abs(pos) < side / 2 - 1.01 * R, axis=1)]
        if len(pos) >= n:
            return pos[:n]
        spacing *= 0.98
    raise ValueError(f"cannot place {n} discs at packing {packing}")


def active2d_system(n: int, packing: float, neighbours: str, seed: int = 0):
    side = box_side(n, packing)
    walls = a.box_arena(side, side)
    spec = a.make_spec(n, walls, neighbours=neighbours)
    kappa = np.where(np.arange(n) % 2 == 0, C.KAPPA_ALIGNER, C.KAPPA_FRONTER)
    params = a.make_params(a.make_bodies(n, kappa=kappa), walls=walls, dt=DT, k_rep=K_REP, k_wall=K_REP)
    world = a.init_world(jax.random.key(seed), spec, params, lattice(n, side, packing))
    return world, params


# -- timing ---------------------------------------------------------------------------------


def measure(fn, args, repeats: int):
    """Compile (timed), one warm-up call, then the best of ``repeats`` timed calls."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(*args))
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(*args))
        best = min(best, time.perf_counter() - t0)
    return out, compile_s, best, temp_bytes(compiled)


def steps_for(work: float, agents: int, lo: int = 10, hi: int = 4000) -> int:
    return int(np.clip(round(work / agents), lo, hi))


def bench_active2d(n, batch, neighbours, packing, rng, work, repeats):
    world, params = active2d_system(n, packing, neighbours)
    n_steps = steps_for(work, n * batch)

    def run(keys, worlds):
        return jax.vmap(lambda k, w: a.rollout(k, w, params, n_steps)[0])(keys, worlds)

    worlds = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), world)
    keys = jax.random.split(make_key(1, rng), batch)
    final, compile_s, run_s, tmp = measure(run, (keys, worlds), repeats)
    overflow = bool(np.any(final.overflow))
    finite = bool(np.all(np.isfinite(np.asarray(final.position))))
    return {"impl": f"active2d-{neighbours}", "n_steps": n_steps, "compile_s": compile_s, "run_s": run_s,
            "xla_temp_bytes": tmp, "overflow": overflow, "finite": finite}  # fmt: skip


def _flax_placeholder():
    """Stand-ins for ``flax``, ``flax.nnx`` and ``flax.linen`` so that ``jax_md`` imports.

    jax-md's ``energy`` and ``nn`` import flax for their neural-network potentials at module
    level; the soft-disc Brownian system timed here never touches them. No released flax
    imports on jax 0.11.2 (flax 0.12 wants ``jax.experimental.hijax.HiPrimitive``, renamed
    ``HiPrim`` there; flax 0.11 wants ``jax._src.core.mutable_array``, removed). Every
    attribute of the stand-ins is a class that can be subclassed and used as a decorator
    (returning the function) but raises ImportError when instantiated, so any real use of a
    flax model fails loudly instead of silently.
    """

    class Missing:
        def __new__(cls, *args, **kwargs):
            if len(args) == 1 and callable(args[0]) and not kwargs:
                return args[0]  # used as a decorator (@nn.compact, ...)
            raise ImportError("flax is unavailable with this jax; jax-md's neural-network potentials are off")

        def __class_getitem__(cls, item):
            return cls

    mods = {}
    for name in ("flax", "flax.nnx", "flax.linen"):
        m = types.ModuleType(name)
        m.__getattr__ = lambda attr: Missing
        m.__path__ = []
        mods[name] = m
    mods["flax"].nnx, mods["flax"].linen = mods["flax.nnx"], mods["flax.linen"]
    return mods


def import_jax_md():
    """Import jax-md; returns (None | why it is unavailable, note on how it was imported)."""
    try:
        from jax_md import energy, partition, simulate, space  # noqa: F401

        return None, "jax_md imported as is"
    except Exception as e:  # ImportError, or an API jax-md expects and this jax lacks
        first = f"{type(e).__name__}: {e}"
    try:
        import flax.nnx  # noqa: F401

        flax_ok = True
    except Exception:
        flax_ok = False
    if flax_ok:
        return f"jax_md not importable with jax {jax.__version__}: {first}", None
    for k in [k for k in sys.modules if k == "flax" or k.startswith(("flax.", "jax_md"))]:
        del sys.modules[k]
    sys.modules.update(_flax_placeholder())
    try:
        from jax_md import energy, partition, simulate, space  # noqa: F401, F811
    except Exception as e:
        return f"jax_md not importable with jax {jax.__version__}: {first}; then {type(e).__name__}: {e}", None
    return None, f"flax does not import with jax {jax.__version__} ({first}); jax_md imported with flax stand-ins"


def bench_jax_md(n, batch, packing, rng, work, repeats):
    from jax_md import energy, simulate, space

    side = box_side(n, packing)
    displacement, shift = space.periodic(side)
    sigma = 2 * R
    neighbor_fn, energy_fn = energy.soft_sphere_neighbor_list(
        displacement, side, sigma=sigma, epsilon=K_REP * sigma**2, alpha=2.0, dr_threshold=0.5 * R,
        capacity_multiplier=1.5,
    )  # fmt: skip
    init_fn, apply_fn = simulate.brownian(energy_fn, shift, dt=DT, kT=1e-5, gamma=1.0)
    pos = jnp.asarray(np.mod(lattice(n, side, packing), side))
    n_steps = steps_for(work, n * batch)

    keys = jax.random.split(make_key(1, rng), batch)
    extra = 0
    for _ in range(4):  # reallocate outside jit until the list holds every pair
        nbrs = neighbor_fn.allocate(pos, extra_capacity=extra)
        # jax-md keeps cell_size, an array, in the list's static metadata; newer jax
        # compares metadata when it looks up its caches, and an array there raises
        # ("checking equality of metadata fields") as soon as two lists of the same
        # size meet. A Python float is the same number and compares fine.
        if isinstance(getattr(nbrs, "cell_size", None), (jax.Array, np.ndarray)):
            nbrs = dataclasses.replace(nbrs, cell_size=float(np.asarray(nbrs.cell_size).ravel()[0]))
        leaves, treedef = jax.tree.flatten(nbrs)

        def one(key, leaves, treedef=treedef):
            state = init_fn(key, pos)

            def body(carry, _):
                st, lv = carry
                nb = jax.tree.unflatten(treedef, lv).update(st.position)
                return (apply_fn(st, neighbor=nb), jax.tree.leaves(nb)), None

            (state, leaves), _ = jax.lax.scan(body, (state, leaves), None, length=n_steps)
            return state.position, jax.tree.unflatten(treedef, leaves).did_buffer_overflow

        def run(keys, leaves):
            return jax.vmap(one)(keys, leaves)

        batched = [jnp.broadcast_to(x, (batch,) + x.shape) for x in leaves]
        (position, overflow), compile_s, run_s, tmp = measure(run, (keys, batched), repeats)
        if not bool(np.any(overflow)):
            break
        extra = 2 * extra + 8
    return {"impl": "jax-md-brownian", "n_steps": n_steps, "compile_s": compile_s, "run_s": run_s,
            "xla_temp_bytes": tmp, "overflow": bool(np.any(overflow)),
            "finite": bool(np.all(np.isfinite(np.asarray(position)))),
            "neighbour_capacity": int(nbrs.idx.shape[-1])}  # fmt: skip


# -- main -----------------------------------------------------------------------------------


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=int, nargs="+", default=SIZES)
    p.add_argument("--batches", nargs="*", default=[f"{b}x{n}" for b, n in BATCHES], help="BxN swarms")
    p.add_argument("--packing", type=float, default=0.5)
    p.add_argument("--rng", choices=("rbg", "threefry2x32"), default="rbg")
    p.add_argument("--dense-max", type=int, default=None, help="largest N for the dense path (default: by device)")
    p.add_argument("--jax-md-max-batch", type=int, default=64)
    p.add_argument("--no-jax-md", action="store_true")
    p.add_argument("--impls", nargs="+", choices=("grid", "dense", "jax-md"), default=["grid", "dense", "jax-md"],
                   help="which implementations to time (split a long run)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--work", type=float, default=None, help="agent-steps per timed call (default: by device)")
    p.add_argument("--quick", action="store_true", help="a few small sizes (tests)")
    p.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    p.add_argument("--tag", default="", help="suffix of the output file names (to keep split runs apart)")
    p.add_argument("--summarize", metavar="JSONL", help="recompute the goals, table and PNG of a finished run")
    args = p.parse_args(argv)
    if args.summarize:
        lines = [json.loads(x) for x in open(args.summarize) if x.strip()]
        lines = [r for r in lines if "summary" not in r]
        summary = goals(lines)
        with open(args.summarize, "w") as f:
            for r in lines + [{**{k: lines[0][k] for k in ("bench", "backend", "device", "device_label")}, "summary": summary}]:
                f.write(json.dumps(r) + "\n")
        plot(lines, Path(args.summarize).with_suffix(".png"), {"device": lines[0]["device"], "backend": lines[0]["backend"]})
        print(table(lines, summary))
        return 0

    info = device_info()
    cpu = info["backend"] == "cpu"
    work = args.work or (3e6 if cpu else 4e8)
    dense_max = args.dense_max or (2048 if cpu else 8192)
    sizes, batches = args.sizes, [tuple(map(int, b.split("x"))) for b in args.batches]
    if args.quick:
        sizes, batches, work, args.repeats = [64, 256], [(4, 64)], 2e5, 1
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = ("_quick" if args.quick else "") + (f"_{args.tag}" if args.tag else "")
    jsonl = out / f"active2d_scaling_{info['device_label']}{tag}.jsonl"
    lines = []

    def emit(rec):
        rec = {"bench": "active2d_scaling", **info, "packing": args.packing, "rng": args.rng, **rec}
        if "run_s" in rec:
            steps = rec["n_agents"] * rec["batch"] * rec["n_steps"]
            rec["agent_steps_per_s"] = steps / rec["run_s"]
            rec["ns_per_agent_step"] = 1e9 * rec["run_s"] / steps
            rec["us_per_step"] = 1e6 * rec["run_s"] / rec["n_steps"]
            rec.update(peak_memory())
        rec = {k: (round(v, 6) if isinstance(v, float) else v) for k, v in rec.items()}
        lines.append(rec)
        print(json.dumps(rec), flush=True)
        with open(jsonl, "a") as f:
            f.write(json.dumps(rec) + "\n")

    jsonl.write_text("")
    md_error = None if not args.no_jax_md and "jax-md" in args.impls else "disabled (--no-jax-md or --impls)"
    if md_error is None:
        md_error, md_note = import_jax_md()
        if md_note is not None:
            emit({"impl": "jax-md-brownian", "import": md_note})
    if md_error is not None:
        emit({"impl": "jax-md-brownian", "skipped": md_error})
    mem = device_memory_bytes()

    def guarded(label, n, batch, fn):
        try:
            emit({"n_agents": n, "batch": batch, **fn()})
        except Exception as e:  # out of memory, or a failing peer: say so and go on
            emit({"impl": label, "n_agents": n, "batch": batch, "skipped": f"{type(e).__name__}: {str(e)[:300]}"})

    for n in sizes:
        if "grid" in args.impls:
            guarded("active2d-grid", n, 1,
                    lambda: bench_active2d(n, 1, "grid", args.packing, args.rng, work, args.repeats))  # fmt: skip
        if "dense" not in args.impls:
            pass
        elif n <= dense_max and 16 * n * n * 4 < 0.5 * mem:
            dense_work = work * min(1.0, 256 / n)  # all pairs: cost grows as N^2
            guarded("active2d-dense", n, 1,
                    lambda: bench_active2d(n, 1, "dense", args.packing, args.rng, dense_work, args.repeats))  # fmt: skip
        else:
            emit({"impl": "active2d-dense", "n_agents": n, "batch": 1,
                  "skipped": f"all pairs beyond --dense-max {dense_max} or device memory"})  # fmt: skip
        if md_error is None:
            guarded("jax-md-brownian", n, 1, lambda: bench_jax_md(n, 1, args.packing, args.rng, work, args.repeats))
    for batch, n in batches:
        if "grid" in args.impls:
            guarded("active2d-grid", n, batch,
                    lambda: bench_active2d(n, batch, "grid", args.packing, args.rng, work, args.repeats))  # fmt: skip
        if md_error is None and batch <= args.jax_md_max_batch:
            guarded("jax-md-brownian", n, batch,
                    lambda: bench_jax_md(n, batch, args.packing, args.rng, work, args.repeats))  # fmt: skip

    summary = goals(lines)
    emit({"summary": summary})
    png = jsonl.with_suffix(".png")
    plot(lines, png, info)
    print(table(lines, summary))
    print(f"wrote {jsonl} and {png}")
    return 0


def _get(lines, impl, n, batch):
    for r in lines:
        if r.get("impl") == impl and r.get("n_agents") == n and r.get("batch") == batch and "run_s" in r:
            return r
    return None


def goals(lines) -> dict:
    grid1 = {r["n_agents"]: r for r in lines if r.get("impl") == "active2d-grid" and r.get("batch") == 1 and "run_s" in r}
    span = sorted(n for n in grid1 if 512 <= n <= 8192)
    out = {}
    if len(span) >= 2:
        # "flat within 1.3x": the cost per agent-step must not grow by more than 1.3x
        # above its value at the smallest N (it may fall: fixed per-step costs amortize)
        costs = [grid1[n]["ns_per_agent_step"] for n in span]
        out["cost_growth_512_8192"] = max(costs) / costs[0]
        out["cost_max_over_min_512_8192"] = max(costs) / min(costs)
        out["flatness_goal_met"] = out["cost_growth_512_8192"] <= 1.3
    batched = {r["n_agents"]: r for r in lines if r.get("impl") == "active2d-grid" and r.get("batch") == 64 and "run_s" in r}
    if 512 in batched and 8192 in batched:
        out["cost_ratio_64x8192_over_64x512"] = batched[8192]["ns_per_agent_step"] / batched[512]["ns_per_agent_step"]
    speedups = {}
    for r in lines:
        if r.get("impl") == "active2d-grid" and "run_s" in r:
            md = _get(lines, "jax-md-brownian", r["n_agents"], r["batch"])
            if md:
                speedups[f"{r['batch']}x{r['n_agents']}"] = r["agent_steps_per_s"] / md["agent_steps_per_s"]
    if speedups:
        out["speedup_vs_jax_md"] = speedups
        out["speedup_min"] = min(speedups.values())
        out["speedup_goal_met"] = out["speedup_min"] >= 3.0
    big = _get(lines, "active2d-grid", 8192, 64)
    if big:
        out["agent_steps_per_s_64x8192"] = big["agent_steps_per_s"]
        out["throughput_goal_met"] = big["agent_steps_per_s"] >= 1e9
    return out


def table(lines, summary) -> str:
    rows = ["| swarms x N | active2d grid (agent-steps/s) | ns/agent-step | active2d dense | jax-md brownian | grid / jax-md |",
            "|---|---|---|---|---|---|"]  # fmt: skip
    keys = sorted({(r["batch"], r["n_agents"]) for r in lines if "n_agents" in r and "run_s" in r})
    for b, n in keys:
        g, d, m = (_get(lines, i, n, b) for i in ("active2d-grid", "active2d-dense", "jax-md-brownian"))

        def rate(r):
            return f"{r['agent_steps_per_s']:.3g}" if r else "–"

        ratio = f"{g['agent_steps_per_s'] / m['agent_steps_per_s']:.2f}" if g and m else "–"
        rows.append(f"| {b} x {n} | {rate(g)} | {g['ns_per_agent_step']:.1f} | {rate(d)} | {rate(m)} | {ratio} |"
                    if g else f"| {b} x {n} | – | – | {rate(d)} | {rate(m)} | – |")  # fmt: skip
    goal_rows = [
        f"- cost per agent-step over N = 512..8192, one swarm: largest / at 512 = {summary.get('cost_growth_512_8192', float('nan')):.2f} "
        f"(goal <= 1.3), max / min = {summary.get('cost_max_over_min_512_8192', float('nan')):.2f}; "
        f"64 swarms: 8192 / 512 = {summary.get('cost_ratio_64x8192_over_64x512', float('nan')):.2f}",
        f"- active2d grid / jax-md, worst case: {summary.get('speedup_min', float('nan')):.2f}x (goal >= 3)",
        f"- 64 x 8192: {summary.get('agent_steps_per_s_64x8192', float('nan')):.3g} agent-steps/s (goal >= 1e9 on an H100)",
    ]
    return "\n".join(rows + [""] + goal_rows)


def plot(lines, path, info):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 4.8))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    styles = {"active2d-grid": ("tab:blue", "o"), "active2d-dense": ("tab:orange", "s"),
              "jax-md-brownian": ("tab:red", "^")}  # fmt: skip
    for impl, (colour, marker) in styles.items():
        for batch_one, ls in ((True, "-"), (False, "--")):
            rs = sorted((r for r in lines if r.get("impl") == impl and "run_s" in r and (r["batch"] == 1) == batch_one),
                        key=lambda r: (r["batch"], r["n_agents"]))  # fmt: skip
            if not rs:
                continue
            if batch_one:
                x = [r["n_agents"] for r in rs]
                ax1.plot(x, [r["agent_steps_per_s"] for r in rs], ls, color=colour, marker=marker, label=f"{impl}, 1 swarm")
                ax2.plot(x, [r["ns_per_agent_step"] for r in rs], ls, color=colour, marker=marker, label=f"{impl}, 1 swarm")
            else:
                for r in rs:
                    ax1.scatter(r["n_agents"] * r["batch"], r["agent_steps_per_s"], color=colour, marker=marker,
                                facecolors="none", s=60)  # fmt: skip
                    ax1.annotate(f"{r['batch']}x{r['n_agents']}", (r["n_agents"] * r["batch"], r["agent_steps_per_s"]),
                                 fontsize=6, color=colour)  # fmt: skip
    ax1.axhline(1e9, color="grey", lw=0.8, ls=":")
    for ax in (ax1, ax2):
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("agents per call (N, or swarms x N: open markers)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    ax1.set_ylabel("agent-steps / s")
    ax2.set_ylabel("ns per agent-step")
    ax2.axvspan(512, 8192, color="grey", alpha=0.08)
    ax1.set_title(f"active2d vs jax-md on {info['device']} ({info['backend']})")
    ax2.set_title("cost per agent-step (flat within 1.3x on 512..8192: goal)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    raise SystemExit(main())
