"""active2d throughput against N and batches of swarms; grid vs dense; vs jax-md.

    python benchmarks/active2d_scaling.py [--sizes 64 128 ... 8192] [--batches 8x512 64x8192]
        [--packing 0.5] [--rng rbg|threefry] [--dense-max N] [--no-jax-md] [--quick]

One JSON line per measurement (timed after ``block_until_ready``, best of
``--repeats``, compile time apart) to stdout and to
``benchmarks/results/active2d_scaling_<device>.jsonl``, a PNG of the scaling beside
it, and a closing table against the goals of issue 3: cost per agent-step flat
within 1.3x from 512 to 8192 agents; >= 3x jax-md's throughput on the same system
and device; >= 3e9 agent-steps/s for 64 swarms x 8192 agents on an H100 (issue 26; 1e9 in issue 3).

The system: equal soft discs (Morphobot radius 2.4 cm, harmonic contacts
k = 25 N/m, mobility 1, dt = 0.01 s) at packing fraction ``--packing`` in a square
box of side ``sqrt(N pi R^2 / packing)``, started on a triangular lattice.

* active2d (``impl = active2d-grid`` / ``active2d-dense``): half aligners, half
  fronters, run-and-tumble, rotational noise, box walls: eqs. 1-2 in full;
* jax-md (``impl = jax-md-brownian``): ``jax_md.simulate.brownian`` with
  ``energy.soft_sphere_neighbor_list`` (alpha = 2, sigma = 2R, epsilon = k sigma^2,
  so the same harmonic force), gamma = 1 / mobility, kT = 1e-5, in a periodic box of
  the same side; its neighbour list is updated every step (``nbrs.update``, which
  rebuilds only when a disc has moved half the skin) and checked for overflow
  afterwards (reallocated and rerun, outside jit, as jax-md prescribes). Settings
  (``--jax-md-settings``): jax-md's own defaults for this potential in both formats
  (OrderedSparse and Dense, capacity_multiplier 1.25, dr_threshold 0.2 sigma, cell
  list on) and the earlier benchmark's Dense list (skin R/2, x1.5). The baseline is
  fair: one swarm runs unbatched (under ``vmap`` the update's ``lax.cond`` becomes a
  select and the list is rebuilt every step; that ``vmap`` run is kept as a
  reference); a batch runs under ``vmap``, as a ``lax.map`` over the swarms (the cond
  stays a cond), and as one system (the swarms' boxes side by side, 2 sigma apart, in
  one larger periodic box); every ratio is against the fastest of all of them
  (``mode`` and ``jax_md_setting`` in each line). jax-md's system is passive (no
  self-propulsion, alignment or tumbles), so it does less work per agent-step than
  active2d. jax-md is a benchmark-only extra (``pip install '.[bench]'``, or only its
  wheel on ``PYTHONPATH``): imports that only its neural-network code needs (flax,
  e3nn_jax, jraph, ...) get inert stand-ins when they fail (``import_jax_md``), and one
  JSON line says so; when it still does not import, one line says ``skipped`` and why.
* active2d's grid starts at ``--capacity`` (grown by one and rebuilt on overflow, as
  jax-md reallocates) and is timed with each of ``--force-passes`` (``windowed``, the
  default pass, or ``fused``: ``forces.DEFAULT_FORCE_PASS``); one swarm runs unbatched.
  ``xla_bytes_per_agent_step`` is XLA's ``bytes accessed`` of one jitted step per agent
  (on CPU the windowed pass's ``lax.map`` body is counted once: an undercount above 512
  discs).

Every (N, batch) compiles all its implementations first, then times them interleaved
(a warm-up call each, then ``--repeats`` rounds of one call each; best kept, all in
``run_s_all``), with the 1-minute load average in ``loadavg_1m``.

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


def active2d_system(n: int, packing: float, neighbours: str, seed: int = 0, capacity: int = 4, force_chunk=None):
    side = box_side(n, packing)
    walls = a.box_arena(side, side)
    spec = a.make_spec(n, walls, neighbours=neighbours, capacity=capacity, force_chunk=force_chunk)
    kappa = np.where(np.arange(n) % 2 == 0, C.KAPPA_ALIGNER, C.KAPPA_FRONTER)
    params = a.make_params(a.make_bodies(n, kappa=kappa), walls=walls, dt=DT, k_rep=K_REP, k_wall=K_REP)
    world = a.init_world(jax.random.key(seed), spec, params, lattice(n, side, packing))
    return world, params


# -- timing ---------------------------------------------------------------------------------


def xla_bytes(compiled) -> dict:
    """XLA's own per-executable sizes: temporaries, and arguments + outputs."""
    try:
        m = compiled.memory_analysis()
        return {"xla_temp_bytes": int(m.temp_size_in_bytes),
                "xla_io_bytes": int(m.argument_size_in_bytes + m.output_size_in_bytes)}  # fmt: skip
    except Exception:
        return {"xla_temp_bytes": None, "xla_io_bytes": None}


@dataclasses.dataclass
class Case:
    """One compiled implementation of one (N, batch) system, ready to time."""

    impl: str
    mode: str  # how a batch is run: unbatched, vmap, scan (lax.map over the swarms), one-system
    n_steps: int
    compiled: object
    args: tuple
    check: object  # output -> dict (overflow, finite, ...)
    compile_s: float
    extra: dict
    best: float = math.inf
    times: list = dataclasses.field(default_factory=list)
    out: object = None


def compile_case(impl, mode, fn, args, n_steps, check, extra=None) -> Case:
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    return Case(impl, mode, n_steps, compiled, args, check, compile_s, {**(extra or {}), **xla_bytes(compiled)})


def time_interleaved(cases: list[Case], repeats: int) -> None:
    """One warm-up call of each case, then ``repeats`` rounds, each timing every case once
    (so a load change hits all of them alike); the best of each case is kept."""
    for c in cases:
        c.out = jax.block_until_ready(c.compiled(*c.args))
    for _ in range(repeats):
        for c in cases:
            t0 = time.perf_counter()
            c.out = jax.block_until_ready(c.compiled(*c.args))
            dt = time.perf_counter() - t0
            c.times.append(dt)
            c.best = min(c.best, dt)


def _force_chunk(arg: str, n: int):
    """``--force-chunks`` value -> the spec's ``force_chunk``: None, n, or a number (at most n)."""
    if arg == "default":
        return None
    if arg == "all":
        return n
    return min(int(arg), n)


def steps_for(work: float, agents: int, lo: int = 10, hi: int = 4000) -> int:
    return int(np.clip(round(work / agents), lo, hi))


def active2d_case(n, batch, neighbours, packing, rng, work, capacity=4, force_pass="windowed",
                  force_chunk=None) -> Case:
    """active2d's rollout of one (N, batch). With ``capacity`` below the default 4, the
    grid starts at that capacity and, like jax-md's neighbour list, is rebuilt one larger
    (outside jit) until the timed rollout does not overflow. ``force_pass``: the grid's
    ``forces.DEFAULT_FORCE_PASS`` while this case is traced; ``force_chunk``: the spec's
    ``force_chunk`` (None: the library's default)."""
    from evojax_swarm.physics.active2d import forces

    before = forces.DEFAULT_FORCE_PASS
    forces.DEFAULT_FORCE_PASS = force_pass
    try:
        for cap in range(capacity, 65):
            case = _active2d_case(n, batch, neighbours, packing, rng, work, cap, force_chunk)
            case.extra["force_pass"] = force_pass
            case.extra["force_chunk"] = "default" if force_chunk is None else force_chunk
            if neighbours != "grid" or not case.check(jax.block_until_ready(case.compiled(*case.args)))["overflow"]:
                return case
        return case
    finally:
        forces.DEFAULT_FORCE_PASS = before


def _active2d_case(n, batch, neighbours, packing, rng, work, capacity, force_chunk=None) -> Case:
    world, params = active2d_system(n, packing, neighbours, capacity=capacity, force_chunk=force_chunk)
    n_steps = steps_for(work, n * batch)

    def check(final):
        return {"overflow": bool(np.any(final.overflow)), "finite": bool(np.all(np.isfinite(np.asarray(final.position)))),
                "grid_capacity": capacity}  # fmt: skip

    if batch == 1:  # one swarm: no vmap at all (as jax-md's unbatched baseline)
        def run1(key, w):
            return a.rollout(key, w, params, n_steps)[0]

        case = compile_case(f"active2d-{neighbours}", "unbatched", run1, (make_key(1, rng), world), n_steps, check)
        step_args, step_fn = (make_key(2, rng), world), lambda k, w: a.step(k, w, params)
    else:
        def run(keys, worlds):
            return jax.vmap(lambda k, w: a.rollout(k, w, params, n_steps)[0])(keys, worlds)

        worlds = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), world)
        keys = jax.random.split(make_key(1, rng), batch)
        case = compile_case(f"active2d-{neighbours}", "vmap", run, (keys, worlds), n_steps, check)
        step_args, step_fn = (keys, worlds), jax.vmap(lambda k, w: a.step(k, w, params))
    case.extra["xla_bytes_per_agent_step"] = step_bytes(step_fn, step_args, n * batch)
    return case


def step_bytes(fn, args, agents):
    """XLA's estimate of the bytes one step reads and writes (``cost_analysis()["bytes
    accessed"]`` of one jitted step: every fusion's operands and outputs, i.e. the memory
    traffic if nothing stays in cache between kernels), per agent."""
    try:
        cost = jax.jit(fn).lower(*args).compile().cost_analysis()
        cost = cost[0] if isinstance(cost, (list, tuple)) else cost
        return round(float(cost["bytes accessed"]) / agents, 1)
    except Exception:
        return None


def _flax_placeholder(names=("flax", "flax.nnx", "flax.linen")):
    """Stand-ins for ``flax`` (and for the other neural-network-only imports of jax-md:
    ``e3nn_jax``, ``jraph``, ...) so that ``jax_md`` imports.

    jax-md's ``energy``, ``partition`` and ``nn`` import them for their neural-network
    potentials and graph conversions at module level; the soft-disc Brownian system timed
    here never touches them. No released flax imports on jax 0.11.2 (flax 0.12 wants
    ``jax.experimental.hijax.HiPrimitive``, renamed ``HiPrim`` there; flax 0.11 wants
    ``jax._src.core.mutable_array``, removed), and the GPU machine carries only the jax-md
    wheel. Every attribute of the stand-ins is a class that can be subclassed and used as
    a decorator (returning the function) but raises ImportError when instantiated, so any
    real use of them fails loudly instead of silently.
    """

    class Missing:
        def __new__(cls, *args, **kwargs):
            if len(args) == 1 and callable(args[0]) and not kwargs:
                return args[0]  # used as a decorator (@nn.compact, ...)
            raise ImportError("a stand-in module (flax, e3nn_jax, ...): jax-md's neural-network potentials are off")

        def __class_getitem__(cls, item):
            return cls

    mods = {}
    for name in names:
        m = types.ModuleType(name)
        m.__getattr__ = lambda attr: Missing
        m.__path__ = []
        mods[name] = m
    for name, m in mods.items():  # submodules as attributes of their parents
        parent, _, leaf = name.rpartition(".")
        if parent in mods:
            setattr(mods[parent], leaf, m)
    return mods


class _StandInFinder:
    """Makes every submodule of a stand-in package (``e3nn_jax.legacy``, ...) a stand-in too."""

    def __init__(self, tops):
        self.tops = tops  # the live list of stand-in packages

    def find_spec(self, name, path=None, target=None):
        import importlib.machinery

        if name.split(".")[0] in self.tops and name not in sys.modules:
            return importlib.machinery.ModuleSpec(name, self, is_package=True)
        return None

    def create_module(self, spec):
        return _flax_placeholder((spec.name,))[spec.name]

    def exec_module(self, module):
        module.__path__ = []


# imported by jax-md only for its neural-network potentials and graph conversions
_NN_ONLY = ("flax", "e3nn_jax", "jraph", "mace_jax", "ml_collections", "einops", "frozendict", "pymatgen")


def import_jax_md():
    """Import jax-md; returns (None | why it is unavailable, note on how it was imported).

    When an import that only jax-md's neural-network code needs fails (flax on newer jax;
    e3nn_jax, jraph, ... where only the jax-md wheel was installed with ``--no-deps``),
    those modules get inert stand-ins (:func:`_flax_placeholder`) and the note says which.
    """
    try:
        from jax_md import energy, partition, simulate, space  # noqa: F401

        return None, "jax_md imported as is"
    except Exception as e:  # ImportError, or an API jax-md expects and this jax lacks
        first = f"{type(e).__name__}: {e}"
    stubbed = []
    for _ in range(len(_NN_ONLY) + 1):
        for k in [k for k in sys.modules if k.startswith("jax_md")]:
            del sys.modules[k]
        try:
            from jax_md import energy, partition, simulate, space  # noqa: F401, F811

            return None, f"jax_md imported with stand-ins for {', '.join(stubbed)} (first failure: {first})"
        except ModuleNotFoundError as e:
            top = (e.name or "").split(".")[0]
            err = e
        except Exception as e:  # e.g. flax present but broken on this jax
            err, top = e, next((m for m in _NN_ONLY if m not in stubbed and m in str(e)), "flax")
        if top not in _NN_ONLY or top in stubbed:
            return f"jax_md not importable with jax {jax.__version__}: {first}; then {type(err).__name__}: {err}", None
        stubbed.append(top)
        for k in [k for k in sys.modules if k == top or k.startswith(top + ".")]:
            del sys.modules[k]
        names = (top,) + (("flax.nnx", "flax.linen") if top == "flax" else ())
        sys.modules.update(_flax_placeholder(names))
        if not any(isinstance(f, _StandInFinder) for f in sys.meta_path):
            sys.meta_path.insert(0, _StandInFinder(stubbed))
    return f"jax_md not importable with jax {jax.__version__}: {first}", None


# jax-md's own defaults for this potential (energy.soft_sphere_neighbor_list and
# partition.neighbor_list): OrderedSparse format, capacity_multiplier 1.25, cell list on,
# dr_threshold 0.2 for unit sigma (scaled here by sigma = 2R).
JAX_MD_FORMATS = ("OrderedSparse", "Dense")
JAX_MD_CAPACITY_MULTIPLIER = 1.25
JAX_MD_DR_THRESHOLD = 0.2  # in units of sigma
# the defaults in both formats, and the earlier benchmark's Dense list (skin R/2, x1.5)
JAX_MD_SETTINGS = ("OrderedSparse", "Dense", "Dense:0.25:1.5")


def parse_jax_md_setting(setting: str):
    """``FORMAT[:DR_THRESHOLD:CAPACITY_MULTIPLIER]`` (dr_threshold in units of sigma);
    omitted numbers are jax-md's defaults."""
    parts = setting.split(":")
    if parts[0] not in JAX_MD_FORMATS or len(parts) not in (1, 3):
        raise ValueError(f"jax-md setting {setting!r}: want FORMAT[:DR:CAP], FORMAT one of {JAX_MD_FORMATS}")
    if len(parts) == 1:
        return parts[0], JAX_MD_DR_THRESHOLD, JAX_MD_CAPACITY_MULTIPLIER
    return parts[0], float(parts[1]), float(parts[2])


def _tiling(batch: int, side: float, sigma: float):
    """Offsets of ``batch`` boxes of side ``side`` laid out on a grid with gaps wider than
    the neighbour list's cutoff plus skin, and the side lengths of the enclosing box."""
    cols = math.ceil(math.sqrt(batch))
    rows = math.ceil(batch / cols)
    pitch = side + 2.0 * sigma * 2.0  # gaps of 2 sigma: more than cutoff + any skin used here
    offsets = np.array([[(i % cols) * pitch, (i // cols) * pitch] for i in range(batch)])
    return offsets, np.array([cols * pitch, rows * pitch])


def jax_md_cases(n, batch, packing, rng, work, setting, modes) -> list[Case]:
    """jax-md's soft-sphere Brownian system, one Case per batching ``mode``:

    * ``unbatched`` (batch 1): one jitted ``lax.scan`` of (``nbrs.update``, ``apply``);
      the update's ``lax.cond`` stays a cond, so the list is rebuilt only when a disc
      has moved half the skin;
    * ``vmap``: the same function under ``vmap`` over swarms (the cond becomes a select:
      the rebuild runs every step);
    * ``scan``: ``lax.map`` over the swarms of the unbatched function (cond kept);
    * ``one-system``: the swarms as one system of ``batch * n`` discs, their periodic
      boxes laid side by side with gaps wider than cutoff + skin in one larger periodic
      box (no disc of one swarm can see another's; each swarm's own box is no longer
      periodic, which only matters for a disc that drifts to its edge).
    """
    from jax_md import energy, partition, simulate, space

    fmt_name, dr_threshold, cap_mult = parse_jax_md_setting(setting)
    fmt = getattr(partition, fmt_name)
    side = box_side(n, packing)
    sigma = 2 * R
    n_steps = steps_for(work, n * batch)
    keys = jax.random.split(make_key(1, rng), batch)
    lat = lattice(n, side, packing)
    cases = []

    def build(box, pos):
        displacement, shift = space.periodic(box)
        neighbor_fn, energy_fn = energy.soft_sphere_neighbor_list(
            displacement, box, sigma=sigma, epsilon=K_REP * sigma**2, alpha=2.0,
            dr_threshold=dr_threshold * sigma, capacity_multiplier=cap_mult, format=fmt,
        )  # fmt: skip
        init_fn, apply_fn = simulate.brownian(energy_fn, shift, dt=DT, kT=1e-5, gamma=1.0)
        return neighbor_fn, init_fn, apply_fn

    def allocate(neighbor_fn, pos, extra):
        nbrs = neighbor_fn.allocate(pos, extra_capacity=extra)
        # jax-md keeps cell_size, an array, in the list's static metadata; newer jax
        # compares metadata when it looks up its caches, and an array there raises
        # ("checking equality of metadata fields") as soon as two lists of the same
        # size meet. A Python float is the same number and compares fine.
        if isinstance(getattr(nbrs, "cell_size", None), (jax.Array, np.ndarray)):
            nbrs = dataclasses.replace(nbrs, cell_size=float(np.asarray(nbrs.cell_size).ravel()[0]))
        return nbrs

    def rollout_fn(init_fn, apply_fn, pos, treedef, steps):
        def one(key, leaves):
            state = init_fn(key, pos)

            def body(carry, _):
                st, lv = carry
                nb = jax.tree.unflatten(treedef, lv).update(st.position)
                return (apply_fn(st, neighbor=nb), jax.tree.leaves(nb)), None

            (state, leaves), _ = jax.lax.scan(body, (state, leaves), None, length=steps)
            nb = jax.tree.unflatten(treedef, leaves)
            return state.position, nb.did_buffer_overflow, nb.idx

        return one

    def check(out):
        position, overflow, _ = out
        return {"overflow": bool(np.any(overflow)), "finite": bool(np.all(np.isfinite(np.asarray(position))))}

    def with_realloc(make, label, mode, pos_alloc, neighbor_fn):
        # reallocate outside jit until the list holds every pair (as jax-md prescribes)
        extra = 0
        for _ in range(4):
            nbrs = allocate(neighbor_fn, pos_alloc, extra)
            fn, args = make(nbrs)
            case = compile_case(label, mode, fn, args, n_steps, check,
                                {"jax_md_setting": setting, "neighbour_format": fmt_name, "neighbour_capacity": int(nbrs.idx.shape[-1]),
                                 "capacity_multiplier": cap_mult, "dr_threshold": dr_threshold * sigma})  # fmt: skip
            out = jax.block_until_ready(case.compiled(*case.args))
            if not check(out)["overflow"]:
                return case
            extra = 2 * extra + 8
        return case

    pos = jnp.asarray(np.mod(lat, side))
    label = "jax-md-brownian"
    neighbor_fn, init_fn, apply_fn = build(side, pos)
    for mode in modes:
        if mode == "unbatched" and batch == 1:
            def make(nbrs):
                leaves, treedef = jax.tree.flatten(nbrs)
                one = rollout_fn(init_fn, apply_fn, pos, treedef, n_steps)
                return (lambda key, lv: one(key, lv)), (keys[0], leaves)
        elif mode == "vmap":
            def make(nbrs):
                leaves, treedef = jax.tree.flatten(nbrs)
                one = rollout_fn(init_fn, apply_fn, pos, treedef, n_steps)
                return jax.vmap(one), (keys, [jnp.broadcast_to(x, (batch,) + x.shape) for x in leaves])
        elif mode == "scan" and batch > 1:
            def make(nbrs):
                leaves, treedef = jax.tree.flatten(nbrs)
                one = rollout_fn(init_fn, apply_fn, pos, treedef, n_steps)
                run = lambda ks, lv: jax.lax.map(lambda a_: one(*a_), (ks, lv))  # noqa: E731
                return run, (keys, [jnp.broadcast_to(x, (batch,) + x.shape) for x in leaves])
        elif mode == "one-system" and batch > 1:
            offsets, big = _tiling(batch, side, sigma)
            big_pos = jnp.asarray((lat[None] + side / 2 + offsets[:, None, :] + 2.0 * sigma).reshape(-1, 2))
            nfn, ifn, afn = build(jnp.asarray(big), big_pos)

            def make(nbrs, nfn=nfn, ifn=ifn, afn=afn, big_pos=big_pos):
                leaves, treedef = jax.tree.flatten(nbrs)
                one = rollout_fn(ifn, afn, big_pos, treedef, n_steps)
                return (lambda key, lv: one(key, lv)), (keys[0], leaves)

            cases.append(with_realloc(make, label, mode, big_pos, nfn))
            continue
        else:
            continue
        cases.append(with_realloc(make, label, mode, pos, neighbor_fn))
    return cases


# -- main -----------------------------------------------------------------------------------


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=int, nargs="+", default=SIZES)
    p.add_argument("--batches", nargs="*", default=[f"{b}x{n}" for b, n in BATCHES], help="BxN swarms")
    p.add_argument("--packing", type=float, default=0.5)
    p.add_argument("--rng", choices=("rbg", "threefry2x32"), default="rbg")
    p.add_argument("--dense-max", type=int, default=None, help="largest N for the dense path (default: by device)")
    p.add_argument("--jax-md-max-batch", type=int, default=64)
    p.add_argument("--jax-md-modes", nargs="+", choices=("unbatched", "vmap", "scan", "one-system"),
                   default=["unbatched", "vmap", "scan", "one-system"],
                   help="how jax-md runs: unbatched (batch 1), vmap, scan over swarms, one system (batches)")
    p.add_argument("--jax-md-vmap-max-batch", type=int, default=64,
                   help="largest batch jax-md is also run under vmap (its list rebuilds every step there)")
    p.add_argument("--force-passes", nargs="+", choices=("windowed", "fused"), default=None,
                   help="active2d grid force passes to time (default: windowed on CPU, both elsewhere)")
    p.add_argument("--force-chunks", nargs="+", default=["default"],
                   help="active2d spec force_chunk values to time: default (the library's), all (every "
                        "disc of a swarm at once) or a number of discs")
    p.add_argument("--capacity", type=int, default=4,
                   help="active2d grid capacity to start from (grown by one on overflow, as jax-md reallocates)")
    p.add_argument("--jax-md-settings", nargs="+", default=list(JAX_MD_SETTINGS),
                   help="jax-md neighbour lists to try, FORMAT[:DR_THRESHOLD/sigma:CAPACITY_MULTIPLIER]; "
                        "the fastest is the baseline")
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

    for c in args.force_chunks:
        if c not in ("default", "all") and not (c.isdigit() and int(c) >= 1):
            p.error(f"--force-chunks: expected default, all or a positive number, got {c!r}")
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

    def config(n, batch):
        """Compile every implementation of one (N, batch), time them interleaved, emit."""
        cases = []

        def attempt(label, fn):
            try:
                got = fn()
                cases.extend(got if isinstance(got, list) else [got])
            except Exception as e:  # out of memory, or a failing peer: say so and go on
                emit({"impl": label, "n_agents": n, "batch": batch, "skipped": f"{type(e).__name__}: {str(e)[:300]}"})

        if "grid" in args.impls:
            for fp in args.force_passes or (["windowed"] if cpu else ["windowed", "fused"]):
                for chunk in dict.fromkeys(_force_chunk(c, n) for c in args.force_chunks):
                    attempt("active2d-grid", lambda: active2d_case(n, batch, "grid", args.packing, args.rng, work,
                                                                   args.capacity, fp, chunk))  # fmt: skip
        if "dense" in args.impls and batch == 1:
            if n <= dense_max and 16 * n * n * 4 < 0.5 * mem:
                dense_work = work * min(1.0, 256 / n)  # all pairs: cost grows as N^2
                attempt("active2d-dense", lambda: active2d_case(n, 1, "dense", args.packing, args.rng, dense_work))
            else:
                emit({"impl": "active2d-dense", "n_agents": n, "batch": 1,
                      "skipped": f"all pairs beyond --dense-max {dense_max} or device memory"})  # fmt: skip
        if md_error is None and batch <= args.jax_md_max_batch:
            modes = [m for m in args.jax_md_modes if (m in ("unbatched", "vmap")) == (batch == 1) or m == "vmap"]
            if batch > args.jax_md_vmap_max_batch:  # rebuilds every step: never the fastest for large batches
                modes = [m for m in modes if m != "vmap"]
            for setting in args.jax_md_settings:
                attempt("jax-md-brownian", lambda: jax_md_cases(n, batch, args.packing, args.rng, work, setting, modes))
        try:
            time_interleaved(cases, args.repeats)
        except Exception as e:
            emit({"impl": "all", "n_agents": n, "batch": batch, "skipped": f"{type(e).__name__}: {str(e)[:300]}"})
            return
        load = _loadavg()
        for c in cases:
            emit({"impl": c.impl, "mode": c.mode, "n_agents": n, "batch": batch, "n_steps": c.n_steps,
                  "compile_s": c.compile_s, "run_s": c.best, "run_s_all": [round(t, 4) for t in c.times],
                  **c.extra, **c.check(c.out), "loadavg_1m": load})  # fmt: skip
            c.out = None

    for n in sizes:
        config(n, 1)
    for batch, n in batches:
        config(n, batch)

    summary = goals(lines)
    emit({"summary": summary})
    png = jsonl.with_suffix(".png")
    plot(lines, png, info)
    print(table(lines, summary))
    print(f"wrote {jsonl} and {png}")
    return 0


def _loadavg() -> float | None:
    try:
        return float(open("/proc/loadavg").read().split()[0])
    except Exception:
        return None


def _get(lines, impl, n, batch, mode=None):
    """The fastest measurement of ``impl`` at (n, batch) (over its modes and formats, or of
    one ``mode``): for jax-md, the fair baseline is the fastest way it can run the batch."""
    rs = [r for r in lines if r.get("impl") == impl and r.get("n_agents") == n and r.get("batch") == batch
          and "run_s" in r and not r.get("overflow") and (mode is None or r.get("mode") == mode)]  # fmt: skip
    return max(rs, key=lambda r: r["agent_steps_per_s"]) if rs else None


def goals(lines) -> dict:
    sizes = {r["n_agents"] for r in lines if r.get("impl") == "active2d-grid" and r.get("batch") == 1 and "run_s" in r}
    grid1 = {n: _get(lines, "active2d-grid", n, 1) for n in sizes}
    grid1 = {n: r for n, r in grid1.items() if r}
    span = sorted(n for n in grid1 if 512 <= n <= 8192)
    out = {}
    if len(span) >= 2:
        # "flat within 1.3x": the cost per agent-step must not grow by more than 1.3x
        # above its value at the smallest N (it may fall: fixed per-step costs amortize)
        costs = [grid1[n]["ns_per_agent_step"] for n in span]
        out["cost_growth_512_8192"] = max(costs) / costs[0]
        out["cost_max_over_min_512_8192"] = max(costs) / min(costs)
        out["flatness_goal_met"] = out["cost_growth_512_8192"] <= 1.3
    batched = {n: _get(lines, "active2d-grid", n, 64) for n in (512, 8192)}
    if batched[512] and batched[8192]:
        out["cost_ratio_64x8192_over_64x512"] = batched[8192]["ns_per_agent_step"] / batched[512]["ns_per_agent_step"]
    speedups = {}
    for b, n in sorted({(r["batch"], r["n_agents"]) for r in lines if r.get("impl") == "active2d-grid" and "run_s" in r}):
        grid, md = _get(lines, "active2d-grid", n, b), _get(lines, "jax-md-brownian", n, b)
        if grid and md:  # the fastest of each (force passes and chunks; modes and formats)
            speedups[f"{b}x{n}"] = grid["agent_steps_per_s"] / md["agent_steps_per_s"]
    if speedups:
        out["speedup_vs_jax_md"] = speedups
        out["speedup_min"] = min(speedups.values())
        out["speedup_goal_met"] = out["speedup_min"] >= 3.0
    big = _get(lines, "active2d-grid", 8192, 64)
    if big:
        out["agent_steps_per_s_64x8192"] = big["agent_steps_per_s"]
        out["throughput_goal_met"] = big["agent_steps_per_s"] >= 3e9  # issue 26 (issue 3: 1e9)
    return out


def table(lines, summary) -> str:
    rows = ["| swarms x N | active2d grid (agent-steps/s) | ns/agent-step | active2d dense | jax-md unbatched "
            "| jax-md vmap | jax-md scan | jax-md one system | jax-md best (mode, format) | grid / best jax-md "
            "| compile s (grid / jax-md best) | XLA temp MB (grid / jax-md best) | load |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    keys = sorted({(r["batch"], r["n_agents"]) for r in lines if "n_agents" in r and "run_s" in r})

    def rate(r):
        return f"{r['agent_steps_per_s']:.3g}" if r else "–"

    for b, n in keys:
        g, d, m = (_get(lines, i, n, b) for i in ("active2d-grid", "active2d-dense", "jax-md-brownian"))
        per_mode = [rate(_get(lines, "jax-md-brownian", n, b, mode)) for mode in ("unbatched", "vmap", "scan", "one-system")]
        ratio = f"{g['agent_steps_per_s'] / m['agent_steps_per_s']:.2f}" if g and m else "–"
        best = f"{rate(m)} ({m['mode']}, {m.get('jax_md_setting')})" if m else "–"
        comp = f"{g['compile_s']:.1f} / {m['compile_s']:.1f}" if g and m else "–"
        mb = (f"{(g.get('xla_temp_bytes') or 0) / 1e6:.1f} / {(m.get('xla_temp_bytes') or 0) / 1e6:.1f}"
              if g and m else "–")  # fmt: skip
        load = f"{g.get('loadavg_1m')}" if g else "–"
        rows.append(f"| {b} x {n} | {rate(g)} | {g['ns_per_agent_step'] if g else float('nan'):.1f} | {rate(d)} | "
                    + " | ".join(per_mode) + f" | {best} | {ratio} | {comp} | {mb} | {load} |")  # fmt: skip
    goal_rows = [
        f"- cost per agent-step over N = 512..8192, one swarm: largest / at 512 = {summary.get('cost_growth_512_8192', float('nan')):.2f} "
        f"(goal <= 1.3), max / min = {summary.get('cost_max_over_min_512_8192', float('nan')):.2f}; "
        f"64 swarms: 8192 / 512 = {summary.get('cost_ratio_64x8192_over_64x512', float('nan')):.2f}",
        f"- active2d grid / fastest jax-md (unbatched for one swarm; best of vmap, scan, one system for a batch), "
        f"worst case: {summary.get('speedup_min', float('nan')):.2f}x (goal >= 3)",
        f"- 64 x 8192: {summary.get('agent_steps_per_s_64x8192', float('nan')):.3g} agent-steps/s (goal >= 3e9 on an H100, issue 26)",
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
            keys = {(r["n_agents"], r["batch"]) for r in lines if r.get("impl") == impl and "run_s" in r
                    and (r["batch"] == 1) == batch_one}  # fmt: skip
            rs = sorted(filter(None, (_get(lines, impl, n, b) for n, b in keys)), key=lambda r: (r["batch"], r["n_agents"]))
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
