"""What every Morphobot experiment shares: its parameter file, the phototaxis runner,
and writing results (JSON lines, a markdown table with the paper's numbers, a PNG).

Parameter files live in ``scenarios/morphobots/<name>.toml`` (data only). Top-level
keys are the default, CPU-sized run; the optional tables ``[quick]`` (seconds, for
tests) and ``[full]`` (the paper's sizes, for a GPU) override some of them;
``[paper]`` holds the numbers the paper reports, printed beside ours.
"""

from __future__ import annotations

import functools
import json
import math
import time
import tomllib
from pathlib import Path
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import struct
from evojax_swarm.config import apply_overrides, scenario_dir
from evojax_swarm.io.report import device_label, markdown_table  # noqa: F401  (used by the experiments)
from evojax_swarm.physics import active2d as a
from evojax_swarm.physics.active2d import constants as C
from evojax_swarm.tasks.morphobots import (
    fast_key,
    perceptron_go,
    phototaxis_system,
    placement_sites,
    random_placement,
    scaled_arena,
    tau_run_for_persistence,
)

Array = jax.Array

__all__ = [
    "PARAMS_DIR",
    "PROFILES",
    "load_params",
    "device_label",
    "markdown_table",
    "write_results",
    "figure",
    "stack_trees",
    "CALIBRATED_WEIGHTS",
    "PhototaxisRun",
    "phototaxis_batch",
    "run_phototaxis",
    "half_time",
    "tau_run_for",
    "persistence_label",
]

PARAMS_DIR = scenario_dir() / "morphobots"
PROFILES = ("default", "quick", "full")
#: the calibrated policy of Fig. 6 as a perceptron: go iff -P + 0.5 > 0, i.e. P < P_th = 0.5
CALIBRATED_WEIGHTS = (-1.0, 0.5)


def load_params(name: str, profile: str = "default", overrides: Sequence[str] = ()) -> dict:
    """The parameter file of experiment ``name`` with ``profile`` applied, then
    ``overrides`` (``key=value``, values in TOML syntax). Returns a plain dict with the
    ``paper`` table kept apart under ``"paper"`` and the profile under ``"profile"``."""
    if profile not in PROFILES:
        raise ValueError(f"profile must be one of {PROFILES}, got {profile!r}")
    path = PARAMS_DIR / f"{name}.toml"
    with open(path, "rb") as f:
        raw = tomllib.load(f)
    paper = raw.pop("paper", {})
    layers = {p: raw.pop(p, {}) for p in ("quick", "full")}
    cfg = dict(raw)
    if profile != "default":
        for key, value in layers[profile].items():
            if key not in cfg:
                raise KeyError(f"{path}: [{profile}] sets {key!r}, which the file does not define")
            cfg[key] = value
    for item in overrides:
        key = item.split("=", 1)[0].strip()
        if key not in cfg:
            raise KeyError(f"--set {key}: unknown key (known: {', '.join(sorted(cfg))})")
        cfg = apply_overrides(cfg, [item])
    cfg["paper"] = paper
    cfg["profile"] = profile
    cfg["name"] = name
    return cfg


def write_results(out_dir, stem: str, records: list[dict], table: str, fig=None, notes: str = "") -> dict:
    """``<stem>.jsonl`` (one line per record), ``<stem>.md`` (the table and notes) and
    ``<stem>.png`` (``fig``) under ``out_dir``; prints the table. Returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"jsonl": out / f"{stem}.jsonl", "table": out / f"{stem}.md"}
    with open(paths["jsonl"], "w") as f:
        for r in records:
            f.write(json.dumps(_plain(r)) + "\n")
    text = table + ("\n\n" + notes.strip() + "\n" if notes else "\n")
    paths["table"].write_text(text)
    if fig is not None:
        paths["png"] = out / f"{stem}.png"
        fig.savefig(paths["png"], dpi=110)
    print(f"\n== {stem} ==\n{text}")
    return {k: str(v) for k, v in paths.items()}


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.generic, np.ndarray, jax.Array)):
        x = np.asarray(x)
        return x.item() if x.ndim == 0 else x.tolist()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def figure(n_cols: int = 2, width: float = 5.5, height: float = 4.5):
    """A bare Agg figure with ``n_cols`` axes side by side: ``(fig, axes)``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * n_cols, height))
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(1, n_cols, i + 1) for i in range(n_cols)]
    return fig, axes


def stack_trees(trees: Sequence[Any]) -> Any:
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


# -- the phototaxis runner (experiments c, d, f) ----------------------------------------


@struct.dataclass
class PhototaxisRun:
    """A batch of B phototaxis swarms of one size: worlds and params with a leading
    swarm axis, each swarm's perceptron weights f32[B, 2], its label (design)."""

    worlds: a.World
    params: a.Params
    weights: Array
    keys: Array
    stopped_mobility: Array
    designs: tuple = struct.field(static=True)


def tau_run_for(persistence_s: float, rot_diffusion: float = 0.01) -> float:
    """Mean run time for a run-and-tumble persistence time; ``<= 0``: the paper's 2 s."""
    if persistence_s <= 0:
        return C.TAU_RUN
    return tau_run_for_persistence(persistence_s, rot_diffusion=rot_diffusion)


def persistence_label(persistence_s: float) -> str:
    return "tau_run 2 s (tau_P 4.3 s)" if persistence_s <= 0 else f"tau_P {persistence_s:g} s"


def phototaxis_batch(
    seed: int,
    n_agents: int,
    designs: Sequence,
    n_seeds: int,
    *,
    weights=CALIBRATED_WEIGHTS,
    stopped_mobility: float = 1.0,
    scale_with_agents: bool = True,
    arena_diameter: float = 1.5,
    spot_diameter: float = 0.36,
    **system,
) -> PhototaxisRun:
    """``len(designs) * n_seeds`` swarms (design-major): random placements, one per
    seed, shared by every design (paired comparison). A design is a name, or
    ``(name, {system overrides})``. ``weights``: one (w, b) for all, or
    f32[len(designs), 2]."""
    if scale_with_agents:
        arena_diameter, spot_diameter = scaled_arena(
            n_agents, arena_diameter=arena_diameter, spot_diameter=spot_diameter
        )
    entries = [(d, {}) if isinstance(d, str) else d for d in designs]
    systems = [
        phototaxis_system(n_agents, d, arena_diameter=arena_diameter, spot_diameter=spot_diameter,
                          **{**system, **extra})
        for d, extra in entries
    ]  # fmt: skip
    spec = systems[0][0]
    sites = placement_sites(n_agents, arena_diameter)
    k_place, k_world, k_run = jax.random.split(jax.random.key(seed), 3)
    place_keys = jax.random.split(k_place, n_seeds)
    world_keys = jax.random.split(k_world, n_seeds)
    init = jax.jit(
        jax.vmap(lambda kp, kw: a.init_world(kw, spec, systems[0][1], random_placement(kp, sites, n_agents)))
    )
    worlds = init(place_keys, world_keys)
    n_designs = len(designs)
    worlds = jax.tree.map(lambda x: jnp.tile(x, (n_designs,) + (1,) * (x.ndim - 1)), worlds)
    params = stack_trees([p for _, p in systems for _ in range(n_seeds)])
    w = np.broadcast_to(np.asarray(weights, np.float32).reshape(-1, 2), (n_designs, 2))
    w = jnp.asarray(np.repeat(w, n_seeds, axis=0))
    keys = jax.random.split(k_run, n_designs * n_seeds)
    stopped = jnp.full(len(entries) * n_seeds, stopped_mobility, jnp.float32)
    return PhototaxisRun(worlds=worlds, params=params, weights=w, keys=keys, stopped_mobility=stopped,
                         designs=tuple(d for d, _ in entries))  # fmt: skip


def stopped_params(params: a.Params, drive: Array, stopped_mobility: Array) -> a.Params:
    """Params whose robots with ``drive == 0`` have ``stopped_mobility`` times their
    mobility: a Kilobot whose vibration motors are off has no stick-slip drive and is
    held by static friction (1.0: the same as a moving robot)."""
    mobility = params.bodies.mobility * jnp.where(drive > 0, 1.0, stopped_mobility)
    return struct.replace(params, bodies=struct.replace(params.bodies, mobility=mobility))


def _phototaxis_one(key, world, params, weights, stopped_mobility, n_records: int, record_every: int):
    def inner(w, k):
        light = a.light_intensity(params.light, w.position)
        drive = perceptron_go(weights, light).astype(jnp.float32)
        return a.step(k, struct.replace(w, drive=drive), stopped_params(params, drive, stopped_mobility)), None

    def outer(w, k):
        w, _ = jax.lax.scan(inner, w, jax.random.split(k, record_every))
        return w, a.lit_fraction(params.light, w.position)

    return jax.lax.scan(outer, world, jax.random.split(fast_key(key), n_records))


@functools.partial(jax.jit, static_argnames=("n_records", "record_every"))
def _advance(keys, worlds, params, weights, stopped_mobility, n_records: int, record_every: int):
    one = functools.partial(_phototaxis_one, n_records=n_records, record_every=record_every)
    return jax.vmap(one)(keys, worlds, params, weights, stopped_mobility)


def run_phototaxis(
    run: PhototaxisRun,
    duration: float,
    record_dt: float,
    *,
    chunk: float = 300.0,
    stop: Callable[[np.ndarray], bool] | None = None,
    max_wall_s: float = math.inf,
    progress: Callable[[str], None] | None = None,
):
    """Advance every swarm of ``run`` for up to ``duration`` s, recording F every
    ``record_dt`` s, in compiled chunks of ``chunk`` s (one executable). Stops early
    when ``stop(F_so_far: [B, T])`` is True or after ``max_wall_s`` of wall time.

    Returns ``(run, times: f32[T], lit: f32[B, T], info)``; info has the wall time,
    compile time, agent-steps/s and the sticky overflow flags, which are checked:
    an overflowing run raises, naming the capacity to rerun with."""
    dt = float(run.params.dt[0])
    record_every = max(1, int(round(record_dt / dt)))
    n_records = max(1, int(round(chunk / (record_every * dt))))
    chunk_s = n_records * record_every * dt
    n_chunks = max(1, math.ceil(duration / chunk_s - 1e-4))
    worlds, lit, t0 = run.worlds, [], time.perf_counter()
    compile_s = None
    for c in range(n_chunks):
        keys = jax.vmap(lambda k: jax.random.fold_in(k, c))(run.keys)
        tc = time.perf_counter()
        worlds, f = _advance(keys, worlds, run.params, run.weights, run.stopped_mobility, n_records, record_every)
        f = np.asarray(jax.block_until_ready(f))
        if compile_s is None:
            compile_s = time.perf_counter() - tc  # first call: compile + one chunk
        lit.append(f)
        so_far = np.concatenate(lit, axis=1)
        if progress is not None:
            progress(f"  t = {(c + 1) * chunk_s:7.0f} s  F = " + " ".join(f"{x:.2f}" for x in so_far[:, -1]))
        if stop is not None and stop(so_far):
            break
        if time.perf_counter() - t0 > max_wall_s:
            break
    wall = time.perf_counter() - t0
    lit = np.concatenate(lit, axis=1)
    times = (np.arange(lit.shape[1]) + 1) * record_every * dt
    overflow = np.asarray(worlds.overflow)
    n_swarms, n_agents = worlds.position.shape[:2]
    if overflow.any():
        spec = worlds.spec
        cap = a.required_capacity(spec.grid, np.asarray(worlds.position[int(np.argmax(overflow))]))
        raise RuntimeError(
            f"contact grid overflow in {int(overflow.sum())} swarm(s): rerun with capacity >= {max(cap, spec.grid.capacity + 2)}"
        )
    info = {
        "wall_s": wall,
        "first_chunk_s": compile_s,
        "simulated_s": float(times[-1]),
        "agent_steps_per_s": n_swarms * n_agents * len(times) * record_every / max(wall, 1e-9),
        "overflow": bool(overflow.any()),
    }
    return struct.replace(run, worlds=worlds), times, lit, info


def half_time(times: np.ndarray, lit: np.ndarray, level: float = 0.5) -> float:
    """First time F reaches ``level`` (linear interpolation between records); NaN if never."""
    above = np.flatnonzero(lit >= level)
    if len(above) == 0:
        return math.nan
    i = above[0]
    if i == 0:
        return float(times[0])
    t0, t1, f0, f1 = times[i - 1], times[i], lit[i - 1], lit[i]
    return float(t0 + (level - f0) * (t1 - t0) / max(f1 - f0, 1e-9))
