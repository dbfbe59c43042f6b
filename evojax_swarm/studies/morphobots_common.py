"""What the Morphobot studies (Ben Zion et al. 2023, Figs. 5-7) share: their parameter
files, the phototaxis and social-learning runners, and their result files.

Parameter files are ``scenarios/morphobots/<name>.toml`` in the one scenario format
(:mod:`evojax_swarm.config`): a top-level ``seed``, an ``[experiment]`` table of the
experiment's parameters, ``[profile.quick.experiment]`` / ``[profile.paper.experiment]``
for the CI-sized and the paper-sized runs, ``extends`` for the keys files share
(``robots.toml``: the robot model; ``arena.toml``: the phototaxis arena;
``learning.toml``: the social learning of Fig. 7).
:func:`read_experiment` reads one under the study's profile and checks its keys against
the experiment's parameter dataclass (an unknown or missing key is a ConfigError that
names it).

Every experiment writes ``morphobots_<name>.jsonl`` (one JSON line per record),
``morphobots_<name>.md`` (our table) and ``morphobots_<name>.png`` into the study's run
directory; its ``measure`` reads the ``.jsonl`` back (:func:`read_records`), so the
committed results of the earlier ``benchmarks/morphobots.py`` (same names and formats;
paper-sized runs as ``morphobots_<name>_full.jsonl``) are measured again.

Run-and-tumble (``robots.toml``): the paper's tau_run = 2 s and tau_tumble = 4 s, pivots
at 45 deg/s reversing at the rate gamma that the calibration study fits to the paper's
tau_P = 18 s (:func:`motion`, :func:`motion_label`). A robot with its motors off (stopped
in the light, or one of a wall of turned-off robots) is the same disc with the same
contacts, its mobility times ``stopped_mobility`` (1 by default: the paper does not say
what a Kilobot with its vibration motors off does when pushed).

The phototaxis runner (experiments c, d, f): ``len(designs) x seeds`` swarms in one
vmapped, compiled chunk function; a robot's drive follows the perceptron of Fig. 7B
on its light reading (the calibrated policy of Fig. 6 is the perceptron (-1, P_th)).
Every number of :class:`~evojax_swarm.physics.active2d.Params` is a per-swarm leaf of
the batch, so a sweep over unstated parameters (stiffness, stopped mobility, gamma,
kappa) is more swarms in the same compiled call (:func:`phototaxis_batch` with
per-entry overrides).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import time
import typing
from pathlib import Path
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import struct
from evojax_swarm.config import ConfigError
from evojax_swarm.io import checkpoint as ckpt
from evojax_swarm.io.report import device_label, markdown_table
from evojax_swarm.physics import active2d as a
from evojax_swarm.physics.active2d import constants as C
from evojax_swarm.physics.active2d import render
from evojax_swarm.studies.base import StudyContext
from evojax_swarm.studies.runner import load_study_scenario
from evojax_swarm.tasks import social_learning as sl
from evojax_swarm.tasks.morphobots import (
    fast_key,
    kappa_of,
    perceptron_go,
    phototaxis_system,
    placement_sites,
    random_placement,
    scaled_arena,
    persistence_time,
)

Array = jax.Array

__all__ = [
    "PAPER",
    "DESIGNS",
    "COLOURS",
    "CALIBRATED_WEIGHTS",
    "TAU_P_PAPER",
    "read_experiment",
    "experiment_params",
    "device_label",
    "machine_label",
    "markdown_table",
    "write_results",
    "read_records",
    "figure",
    "stack_trees",
    "MOTION_KEYS",
    "motion",
    "motion_label",
    "PhototaxisRun",
    "phototaxis_batch",
    "run_phototaxis",
    "half_time",
    "inner_share",
    "learning_batch",
    "run_learning",
    "measured",
    "paired_ratio",
    "block_ratios",
]

PAPER = "Ben Zion, Fersula, Bredeche & Dauchot 2023, Sci. Robot. 8, eabo6140"
DESIGNS = ("fronter", "aligner")
COLOURS = {"fronter": render.FRONTER, "aligner": render.ALIGNER}
#: the calibrated policy of Fig. 6 as a perceptron: go iff -P + 0.5 > 0, i.e. P < P_th = 0.5
CALIBRATED_WEIGHTS = (-1.0, 0.5)
#: the persistence time the paper measures for its run-and-tumble robots ("tau_P ~ 18 s"), s
TAU_P_PAPER = C.TAU_PERSISTENCE_PAPER
#: top-level keys of a study parameter file besides [experiment]
TOP_LEVEL = ("name", "description", "seed", "profile", "experiment")


# -- parameter files -----------------------------------------------------------------------


def _type_ok(value: Any, hint: Any) -> bool:
    origin = typing.get_origin(hint)
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if hint is dict or origin is dict:
        return isinstance(value, dict)
    if origin is tuple:
        args = typing.get_args(hint)
        return isinstance(value, (list, tuple)) and all(_type_ok(v, args[0]) for v in value)
    return True


def _type_name(hint: Any) -> str:
    if typing.get_origin(hint) is tuple:
        return f"an array of {_type_name(typing.get_args(hint)[0])}"
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", dict: "a table"}.get(
        hint, str(hint)
    )


def _coerce(value: Any, hint: Any) -> Any:
    if hint is float:
        return float(value)
    if typing.get_origin(hint) is tuple:
        inner = typing.get_args(hint)[0]
        return tuple(_coerce(v, inner) for v in value)
    return value


def experiment_params(table: dict, params_cls: type, where: str):
    """``table`` (an [experiment] table) as a ``params_cls`` dataclass: every key known,
    every field without a default given, every value of its field's type."""
    fields = {f.name: f for f in dataclasses.fields(params_cls)}
    hints = typing.get_type_hints(params_cls)
    for key in table:
        if key not in fields:
            raise ConfigError(f"{where}: unknown key 'experiment.{key}' (known: {', '.join(sorted(fields))})")
    values = {}
    for name, f in fields.items():
        if name not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{where}: 'experiment.{name}' is missing")
            continue
        if not _type_ok(table[name], hints[name]):
            raise ConfigError(f"{where}: 'experiment.{name}' must be {_type_name(hints[name])}, got {table[name]!r}")
        values[name] = _coerce(table[name], hints[name])
    try:
        return params_cls(**values)
    except ValueError as e:
        raise ConfigError(f"{where}: {e}") from None


#: the label of a sensitivity sweep's unchanged setting
SWEEP_BASE = "base"


def sweep_settings(sweep: Sequence[dict], known: Sequence[str], error: type[Exception] = ValueError) -> dict[str, dict]:
    """A sensitivity profile's ``[[experiment.sweep]]`` tables as label -> overrides:
    :data:`SWEEP_BASE` (none) first, then each entry (a unique string ``label`` and keys of
    ``known``)."""
    out: dict[str, dict] = {SWEEP_BASE: {}}
    for entry in sweep:
        label = entry.get("label")
        keys = {k: v for k, v in entry.items() if k != "label"}
        if not isinstance(label, str) or label in out:
            raise error(f"experiment.sweep: every entry needs a unique string 'label' other than {SWEEP_BASE!r}, "
                        f"got {label!r}")
        unknown = set(keys) - set(known)
        if unknown:
            raise error(f"experiment.sweep[{label!r}]: unknown keys {sorted(unknown)} (known: {', '.join(known)})")
        out[label] = keys
    return out


def read_experiment(ctx: StudyContext, name: str, params_cls: type) -> tuple[Any, int, dict]:
    """``scenarios/morphobots/<name>.toml`` under the study's profile (and the user's
    ``--set experiment.KEY=VALUE``): ``(params, seed, resolved scenario)``."""
    # replications are a training run's (vmapped evolutions); these experiments count seeds instead
    raw = load_study_scenario(dataclasses.replace(ctx, replications=None), f"morphobots/{name}")
    where = f"scenario morphobots/{name}"
    for key in raw:
        if key not in TOP_LEVEL:
            raise ConfigError(f"{where}: unknown key '{key}' (known: {', '.join(TOP_LEVEL)})")
    table = raw.get("experiment")
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: needs an [experiment] table")
    seed = raw.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise ConfigError(f"{where}: 'seed' must be an integer, got {seed!r}")
    return experiment_params(table, params_cls, where), seed, raw


# -- result files ------------------------------------------------------------------------


def machine_label() -> str:
    """Host, processor and the cores this process may use, with the JAX device."""
    import os
    import platform

    return (f"{platform.node()} {platform.processor() or platform.machine()}, "
            f"{len(os.sched_getaffinity(0))} core(s), {device_label()}")  # fmt: skip


def plain(x):
    """JSON-ready: arrays as lists, NaN as null."""
    if isinstance(x, dict):
        return {k: plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, (np.generic, np.ndarray, jax.Array)):
        x = np.asarray(x)
        return plain(x.item()) if x.ndim == 0 else plain(x.tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def nan_for_null(x):
    """JSON lines store NaN (a censored or missing value) as null: read it back as NaN."""
    if isinstance(x, dict):
        return {k: nan_for_null(v) for k, v in x.items()}
    if isinstance(x, list):
        return [nan_for_null(v) for v in x]
    return math.nan if x is None else x


def write_results(out_dir, stem: str, records: list[dict], table: str, fig=None, notes: str = "") -> dict:
    """``<stem>.jsonl`` (one line per record), ``<stem>.md`` (the table and notes) and
    ``<stem>.png`` (``fig``) under ``out_dir``. Returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"jsonl": out / f"{stem}.jsonl", "table": out / f"{stem}.md"}
    with open(paths["jsonl"], "w") as f:
        for r in records:
            f.write(json.dumps(plain(r)) + "\n")
    paths["table"].write_text(table + ("\n\n" + notes.strip() + "\n" if notes else "\n"))
    if fig is not None:
        paths["png"] = out / f"{stem}.png"
        fig.savefig(paths["png"], dpi=110)
    return {k: str(v) for k, v in paths.items()}


def results_path(out_dir, stem: str) -> Path | None:
    """The ``.jsonl`` an experiment wrote into ``out_dir``: ``<stem>.jsonl``, or the one
    profile-suffixed file the earlier driver wrote (``<stem>_full.jsonl``, ``_quick``)."""
    out = Path(out_dir)
    for name in (f"{stem}.jsonl", f"{stem}_full.jsonl", f"{stem}_quick.jsonl"):
        if (out / name).is_file():
            return out / name
    return None


def read_records(out_dir, stem: str) -> list[dict]:
    """The records of ``<stem>.jsonl`` (see :func:`results_path`); [] if there is none."""
    path = results_path(out_dir, stem)
    if path is None:
        return []
    return [nan_for_null(json.loads(line)) for line in path.read_text().splitlines() if line.strip()]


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


# -- samples --------------------------------------------------------------------------------


def measured(measure: Callable[[Path], dict]) -> Callable[[Path], dict]:
    """A study's ``measure`` that leaves out the samples without a finite value (a claim with
    none was not measured: every swarm censored, say)."""

    @functools.wraps(measure)
    def finite(out_dir) -> dict:
        return {k: s for k, s in measure(Path(out_dir)).items() if np.any(np.isfinite(s.values))}

    return finite


def paired_ratio(numerator: Sequence[float], denominator: Sequence[float]) -> np.ndarray:
    """Element-wise ratio of two paired samples (NaN where the denominator is not > 0)."""
    num, den = np.asarray(numerator, float), np.asarray(denominator, float)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


def block_ratios(numerator: np.ndarray, denominator: np.ndarray, n_blocks: int) -> np.ndarray:
    """Ratios of the block means of two paired per-item samples (NaN items ignored):
    the items are cut into ``n_blocks`` contiguous blocks (a ratio of means has no
    per-item value; its spread comes from the blocks)."""
    num, den = np.asarray(numerator, float), np.asarray(denominator, float)
    blocks = np.array_split(np.arange(len(num)), max(1, min(n_blocks, len(num))))
    out = []
    for b in blocks:
        n, d = num[b], den[b]
        if np.any(np.isfinite(n)) and np.any(np.isfinite(d)) and np.nanmean(d) > 0:
            out.append(np.nanmean(n) / np.nanmean(d))
        else:
            out.append(np.nan)
    return np.asarray(out)


# -- run-and-tumble ---------------------------------------------------------------------------

#: the run-and-tumble and motors-off numbers every study's parameters carry (robots.toml)
MOTION_KEYS = ("tau_run", "tau_tumble", "pivot_reversal_rate", "stopped_mobility")


def motion(p) -> dict:
    """The :data:`MOTION_KEYS` of a study's parameters, as :func:`phototaxis_system` keywords."""
    return {k: getattr(p, k) for k in MOTION_KEYS}


def persistence_of(p) -> float:
    """The model's tau_P (s) for a study's run-and-tumble numbers."""
    return persistence_time(p.tau_run, p.tau_tumble, rot_diffusion=p.rot_diffusion, reversal_rate=p.pivot_reversal_rate)


def motion_label(p) -> str:
    return (f"tau_run {p.tau_run:g} s, tau_tumble {p.tau_tumble:g} s, pivot reversal {p.pivot_reversal_rate:g}/s "
            f"(tau_P {persistence_of(p):.1f} s); stopped mobility x{p.stopped_mobility:g}")  # fmt: skip


# -- the phototaxis runner (experiments c, d, f) ----------------------------------------


@struct.dataclass
class PhototaxisRun:
    """A batch of B phototaxis swarms of one size: worlds and params with a leading
    swarm axis, each swarm's perceptron weights f32[B, 2], its label (design)."""

    worlds: a.World
    params: a.Params
    weights: Array
    keys: Array
    designs: tuple = struct.field(static=True)


def phototaxis_batch(
    seed: int,
    n_agents: int,
    designs: Sequence,
    n_seeds: int,
    *,
    weights=CALIBRATED_WEIGHTS,
    kappa_factor: float = 1.0,
    scale_with_agents: bool = True,
    arena_diameter: float = C.ARENA_DIAMETER,
    spot_diameter: float = C.SPOT_DIAMETER,
    **system,
) -> PhototaxisRun:
    """``len(designs) * n_seeds`` swarms (design-major): random placements, one per
    seed, shared by every design (paired comparison). A design is a name, or
    ``(name, {system overrides})`` (any keyword of :func:`phototaxis_system`, plus
    ``kappa_factor``); its kappa is Table 1's times ``kappa_factor``.
    ``weights``: one (w, b) for all, or f32[len(designs), 2]."""
    if scale_with_agents:
        arena_diameter, spot_diameter = scaled_arena(
            n_agents, arena_diameter=arena_diameter, spot_diameter=spot_diameter
        )
    entries = [(d, {}) if isinstance(d, str) else d for d in designs]
    systems = []
    for d, extra in entries:
        extra = dict(extra)
        factor = extra.pop("kappa_factor", kappa_factor)
        systems.append(phototaxis_system(n_agents, factor * kappa_of(d), arena_diameter=arena_diameter,
                                         spot_diameter=spot_diameter, **{**system, **extra}))  # fmt: skip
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
    return PhototaxisRun(worlds=worlds, params=params, weights=w, keys=keys, designs=tuple(d for d, _ in entries))


def _phototaxis_one(key, world, params, weights, n_records: int, record_every: int):
    def inner(w, k):
        light = a.light_intensity(params.light, w.position)
        drive = perceptron_go(weights, light).astype(jnp.float32)  # 0: motors off (Params.stopped_mobility)
        return a.step(k, struct.replace(w, drive=drive), params), None

    def outer(w, k):
        w, _ = jax.lax.scan(inner, w, jax.random.split(k, record_every))
        return w, a.lit_fraction(params.light, w.position)

    return jax.lax.scan(outer, world, jax.random.split(fast_key(key), n_records))


@functools.partial(jax.jit, static_argnames=("n_records", "record_every"))
def _advance(keys, worlds, params, weights, n_records: int, record_every: int):
    one = functools.partial(_phototaxis_one, n_records=n_records, record_every=record_every)
    return jax.vmap(one)(keys, worlds, params, weights)


def _run_fingerprint(run: PhototaxisRun, record_every: int) -> str:
    """What a checkpoint of :func:`run_phototaxis` must share with the run resuming it:
    the swarms' parameters, weights and keys (exact on every device), the state's shapes
    and the recording interval. The chunk length may differ (chunk ``c`` draws from
    ``fold_in(key, c)`` whatever its length)."""
    h = hashlib.sha256(str(record_every).encode())
    leaves = [*jax.tree.leaves((run.params, run.weights)), jax.random.key_data(run.keys)]
    for leaf in leaves:
        x = np.asarray(leaf)
        h.update(f"{x.dtype}{x.shape}".encode())
        h.update(np.ascontiguousarray(x).tobytes())
    for leaf in jax.tree.leaves(run.worlds):
        h.update(f"{np.dtype(leaf.dtype)}{tuple(leaf.shape)}".encode())
    return h.hexdigest()[:16]


def run_phototaxis(
    run: PhototaxisRun,
    duration: float,
    record_dt: float,
    *,
    chunk: float = 300.0,
    stop: Callable[[np.ndarray], bool] | None = None,
    max_wall_s: float = math.inf,
    progress: Callable[[str], None] | None = None,
    checkpoint: str | Path | None = None,
    resume: bool = False,
):
    """Advance every swarm of ``run`` for up to ``duration`` s, recording F every
    ``record_dt`` s, in compiled chunks of ``chunk`` s (one executable). Stops early
    when ``stop(F_so_far: [B, T])`` is True or after ``max_wall_s`` of wall time.

    ``checkpoint``: a file the state is written to (atomically) after every chunk; with
    ``resume`` a checkpoint of the same run (:func:`_run_fingerprint`) is continued from
    where it stopped, on any device, exactly as an uninterrupted run on that device.

    Returns ``(run, times: f32[T], lit: f32[B, T], info)``; info has the wall time (over
    every piece), compile time, agent-steps/s, the sticky overflow flags, which are
    checked (an overflowing run raises, naming the capacity to rerun with), and
    ``complete``: False when the wall-clock budget cut the run short of ``duration``
    before ``stop`` held."""
    dt = float(run.params.dt[0])
    record_every = max(1, int(round(record_dt / dt)))
    n_records = max(1, int(round(chunk / (record_every * dt))))
    chunk_s = n_records * record_every * dt
    total_records = max(1, math.ceil(duration / (record_every * dt) - 1e-4))
    worlds, lit, c, wall_before = run.worlds, np.zeros((run.weights.shape[0], 0), np.float32), 0, 0.0
    fingerprint = _run_fingerprint(run, record_every) if checkpoint is not None else None
    if checkpoint is not None and resume and Path(checkpoint).is_file():
        if ckpt.read_meta(checkpoint).get("fingerprint") != fingerprint:
            raise ckpt.CheckpointError(f"checkpoint {checkpoint} is of another run (other parameters, keys or "
                                       "recording interval); remove it to start over")  # fmt: skip
        worlds, meta = ckpt.load(checkpoint, run.worlds)
        lit = np.asarray(meta["lit"], np.float32)
        c, wall_before = int(meta["chunks_done"]), float(meta["wall_s"])
        if progress is not None:
            progress(f"  resumed from {checkpoint} at t = {lit.shape[1] * record_every * dt:.0f} s")
    stopped = lambda: stop is not None and lit.shape[1] > 0 and stop(lit)  # noqa: E731
    t0, compile_s = time.perf_counter(), None
    while lit.shape[1] < total_records and not stopped():
        if compile_s is not None and time.perf_counter() - t0 > max_wall_s:  # one chunk at least
            break
        keys = jax.vmap(lambda k: jax.random.fold_in(k, c))(run.keys)
        tc = time.perf_counter()
        n = min(n_records, total_records - lit.shape[1])
        worlds, f = _advance(keys, worlds, run.params, run.weights, n, record_every)
        f = np.asarray(jax.block_until_ready(f))
        if compile_s is None:
            compile_s = time.perf_counter() - tc  # first call: compile + one chunk
        lit, c = np.concatenate([lit, f], axis=1), c + 1
        if checkpoint is not None:
            ckpt.save(checkpoint, worlds, {"fingerprint": fingerprint, "chunks_done": c, "lit": lit.tolist(),
                                          "wall_s": wall_before + time.perf_counter() - t0})  # fmt: skip
        if progress is not None:
            t_done = lit.shape[1] * record_every * dt
            progress(f"  t = {t_done:7.0f} s  F = " + " ".join(f"{x:.2f}" for x in lit[:, -1]))
    wall = wall_before + time.perf_counter() - t0
    times = (np.arange(lit.shape[1]) + 1) * record_every * dt
    overflow = np.asarray(worlds.overflow)
    n_swarms, n_agents = worlds.position.shape[:2]
    if overflow.any():
        spec = worlds.spec
        cap = a.required_capacity(spec.grid, np.asarray(worlds.position[int(np.argmax(overflow))]))
        raise RuntimeError(
            f"contact grid overflow in {int(overflow.sum())} swarm(s): rerun with capacity >= "
            f"{max(cap, spec.grid.capacity + 2)}"
        )
    info = {
        "wall_s": wall,
        "first_chunk_s": compile_s,
        "simulated_s": float(times[-1]),
        "agent_steps_per_s": n_swarms * n_agents * len(times) * record_every / max(wall, 1e-9),
        "overflow": bool(overflow.any()),
        "complete": lit.shape[1] >= total_records or bool(stopped()),
        "chunk_s": chunk_s,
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


def inner_share(position: np.ndarray, spot_radius: float) -> float:
    """Share of the lit robots (centre in the spot) within half the spot radius: a
    quarter of the spot's area, so 0.25 if the spot is filled evenly, 0 for a ring at
    its perimeter (the hollow of Fig. 6E)."""
    r = np.linalg.norm(position, axis=-1)
    lit = r <= spot_radius
    return float(np.sum(r <= spot_radius / 2) / max(np.sum(lit), 1))


def half_spot_fractions(position: np.ndarray, spot_radius: float, radius: float = C.MORPHOBOT_RADIUS) -> dict:
    """The hollow of Fig. 6E as lit fractions: the spot cut into an inner disc and an outer
    ring of equal area (at ``spot_radius / sqrt 2``); per half, the share of the lit robots
    whose centre is in it (``inner_share`` + ``outer_share`` = 1; 0.5 each if the spot is
    filled evenly, inner 0 for a ring at the perimeter) and the area fraction the robots'
    discs (centres in it) would cover (``inner_cover``, ``outer_cover``)."""
    r = np.linalg.norm(position, axis=-1)
    cut = spot_radius / math.sqrt(2)
    inner, outer = np.sum(r <= cut), np.sum((r > cut) & (r <= spot_radius))
    lit = max(inner + outer, 1)
    half_area = 0.5 * math.pi * spot_radius**2
    disc = math.pi * radius**2
    return {"inner_share": float(inner / lit), "outer_share": float(outer / lit),
            "inner_cover": float(inner * disc / half_area), "outer_cover": float(outer * disc / half_area)}  # fmt: skip


# -- the social-learning runner (experiments e, f) ------------------------------------------


#: the keys of a learning swarm's :class:`~evojax_swarm.tasks.social_learning.LearningRule`
RULE_KEYS = ("window", "inherit_reward", "sensor_noise")


def learning_batch(seed: int, n: int, designs: Sequence, n_seeds: int, p) -> tuple:
    """``len(designs) * n_seeds`` learning swarms (design-major; the same placements
    and initial policies for every design), their params and keys, and (arena, spot).
    ``p``: the social experiment's parameters (``SocialParams``). A design is a name, or
    ``(name, {overrides})``: keywords of :func:`phototaxis_system` (the integrator's
    per-swarm numbers), ``kappa_factor`` (x Table 1's kappa) and :data:`RULE_KEYS` (the
    learning rule), so that a sensitivity sweep is more swarms in one compiled call."""
    arena, spot = scaled_arena(n, arena_diameter=p.arena_diameter, spot_diameter=p.spot_diameter)
    system = {"dt": p.dt, "k_rep": p.k_rep, "capacity": p.capacity, "v0": p.v0, "rot_diffusion": p.rot_diffusion,
              **motion(p)}  # fmt: skip
    entries = [(d, {}) if isinstance(d, str) else (d[0], dict(d[1])) for d in designs]
    rules, systems = [], []
    for d, extra in entries:
        rule = {k: extra.pop(k, getattr(p, k)) for k in RULE_KEYS}
        rules.append(sl.LearningRule.make(**rule))
        factor = extra.pop("kappa_factor", 1.0)
        systems.append(phototaxis_system(n, factor * kappa_of(d), arena_diameter=arena, spot_diameter=spot,
                                         **{**system, **extra}))  # fmt: skip
    spec = systems[0][0]
    lspec = sl.make_learning_spec(
        spec,
        sense_every=int(round(p.sense_dt / p.dt)),
        communication_range=p.communication_range,
        capacity=p.communication_capacity,
        communication="dense" if n <= 192 else "grid",
        noisy_sensor=any(float(r.sensor_noise) > 0 for r in rules),
    )
    sites = placement_sites(n, arena)

    def init(key):
        k_place, k_world, k_policy = jax.random.split(key, 3)
        world = a.init_world(k_world, spec, systems[0][1], random_placement(k_place, sites, n))
        return sl.init_swarm(k_policy, world, lspec)

    k_init, k_run = jax.random.split(jax.random.key(seed))
    swarms = jax.jit(jax.vmap(init))(jax.random.split(k_init, n_seeds))
    swarms = jax.tree.map(lambda x: jnp.tile(x, (len(entries),) + (1,) * (x.ndim - 1)), swarms)
    swarms = struct.replace(swarms, rule=stack_trees([r for r in rules for _ in range(n_seeds)]))
    params = stack_trees([p_ for _, p_ in systems for _ in range(n_seeds)])
    return swarms, params, jax.random.split(k_run, len(entries) * n_seeds), (arena, spot)


def _learning_record(swarm: sl.LearningSwarm, params) -> dict:
    drives_in_dark = perceptron_go(swarm.weights, jnp.zeros(swarm.weights.shape[:-1]))
    return {
        "lit": a.lit_fraction(params.light, swarm.world.position),
        "correct": jnp.mean(sl.correct_policy(swarm.weights).astype(jnp.float32)),
        # policies that stop in the dark ("stand in the dark": they move only when pushed)
        "stop_in_dark": jnp.mean((~drives_in_dark).astype(jnp.float32)),
        "reward": jnp.mean(swarm.reward),
        "adoptions": jnp.mean(swarm.adoptions.astype(jnp.float32)),
    }


def _learning_one(key, swarm, params, n_records: int, periods_per_record: int):
    def inner(s, k):
        return sl.learning_period(k, s, params), None

    def outer(s, k):
        s, _ = jax.lax.scan(inner, s, jax.random.split(k, periods_per_record))
        return s, _learning_record(s, params)

    return jax.lax.scan(outer, swarm, jax.random.split(fast_key(key), n_records))


@functools.partial(jax.jit, static_argnames=("n_records", "periods_per_record"))
def _advance_learning(keys, swarms, params, n_records: int, periods_per_record: int):
    one = functools.partial(_learning_one, n_records=n_records, periods_per_record=periods_per_record)
    return jax.vmap(one)(keys, swarms, params)


def run_learning(swarms, params, keys, duration, record_dt, chunk, progress=None):
    """Chunked compiled learning runs; returns (swarms, times, records {name: [B, T]}, info)."""
    spec = swarms.spec
    period = spec.sense_every * float(params.dt[0])
    per_record = max(1, int(round(record_dt / period)))
    n_records = max(1, int(round(chunk / (per_record * period))))
    chunk_s = n_records * per_record * period
    n_chunks = max(1, math.ceil(duration / chunk_s - 1e-4))
    out, t0 = [], time.perf_counter()
    for c in range(n_chunks):
        ks = jax.vmap(lambda k: jax.random.fold_in(k, c))(keys)
        swarms, rec = _advance_learning(ks, swarms, params, n_records, per_record)
        rec = jax.device_get(rec)
        out.append(rec)
        if progress is not None:
            progress(f"  t = {(c + 1) * chunk_s:7.0f} s  F = " + " ".join(f"{x:.2f}" for x in rec["lit"][:, -1])
                     + "  correct = " + " ".join(f"{x:.2f}" for x in rec["correct"][:, -1]))  # fmt: skip
    wall = time.perf_counter() - t0
    records = {k: np.concatenate([o[k] for o in out], axis=1) for k in out[0]}
    times = (np.arange(records["lit"].shape[1]) + 1) * per_record * period
    n_swarms, n_agents = swarms.world.position.shape[:2]
    overflow = np.asarray(swarms.world.overflow) | np.asarray(swarms.comm_overflow)
    if overflow.any():
        raise RuntimeError(
            f"grid overflow in {int(overflow.sum())} learning swarm(s): raise capacity or communication_capacity"
        )
    info = {"wall_s": wall, "simulated_s": float(times[-1]),
            "agent_steps_per_s": n_swarms * n_agents * times[-1] / float(params.dt[0]) / wall}  # fmt: skip
    return swarms, times, records, info


def table_marks(minutes: Sequence[float], times: np.ndarray, record_dt: float) -> list[float]:
    """The table times (min) a run of record times ``times`` (s) reached (within half a record)."""
    end = float(times[-1]) + 0.5 * record_dt
    return [m for m in minutes if 60 * m <= end]


def at_time(times: np.ndarray, t_s: float) -> int:
    """Index of the record nearest ``t_s``."""
    return int(np.argmin(np.abs(np.asarray(times) - t_s)))
