"""Scenario file -> validated config -> task, policy, strategy, trainer; the run directory.

A scenario is a TOML file of data only::

    seed = 0
    generations = 200
    chunk = 10               # generations per compiled call (progress/checkpoint grain)
    checkpoint_every = 50    # generations; a multiple of chunk

    [task]                   # name + the task's own fields
    name = "rosenbrock"
    dim = 10
    noise_std = 1.0

    [policy]                 # robot tasks only: name + the policy's fields
    name = "perceptron"

    [strategy]               # name + structure fields + tunable params (any order)
    name = "noise_resistant_pso"
    pop_size = 20
    inertia = 0.6

    [trainer]
    n_trials = 1
    aggregate = "mean"

Every key is checked: an unknown key, a wrong type, an impossible value or a
missing file raises :class:`ConfigError` with a one-line message naming the key.
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import json
import time
import tomllib
import typing
from pathlib import Path
from typing import Any, Callable

import jax
import numpy as np

from evojax_swarm import struct
from evojax_swarm.io import checkpoint, metrics as metrics_io, plots
from evojax_swarm.policies import POLICIES, Policy
from evojax_swarm.strategies import STRATEGIES
from evojax_swarm.tasks import TASKS
from evojax_swarm.trainer import Trainer

__all__ = [
    "ConfigError",
    "SCENARIO_DIR",
    "DEFAULT_SCENARIO",
    "load_scenario",
    "apply_overrides",
    "Experiment",
    "build",
    "run",
]

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"
DEFAULT_SCENARIO = "phototaxis"

TOP_LEVEL = {
    "name": str,
    "description": str,
    "seed": int,
    "generations": int,
    "chunk": int,
    "checkpoint_every": int,
}
SECTIONS = ("task", "policy", "strategy", "trainer")
TRAINER_KEYS = {"n_trials": int, "aggregate": str, "common_trials": bool}


class ConfigError(Exception):
    """A scenario problem, with a one-line message that names the key."""


# -- reading ---------------------------------------------------------------------
def resolve_scenario_path(name_or_path: str | None) -> Path:
    if name_or_path is None:
        name_or_path = DEFAULT_SCENARIO
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists() or "/" in str(name_or_path):
        if not p.is_file():
            raise ConfigError(f"scenario file not found: {p}")
        return p
    candidate = SCENARIO_DIR / f"{name_or_path}.toml"
    if not candidate.is_file():
        known = ", ".join(sorted(q.stem for q in SCENARIO_DIR.glob("*.toml")))
        raise ConfigError(f"no scenario named {name_or_path!r} (known: {known})")
    return candidate


def load_scenario(name_or_path: str | None) -> dict:
    path = resolve_scenario_path(name_or_path)
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    raw.setdefault("name", path.stem)
    return raw


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word is a string


def apply_overrides(raw: dict, overrides: list[str]) -> dict:
    """``--set section.key=value`` (or ``key=value`` at top level); values are TOML."""
    raw = copy.deepcopy(raw)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected key=value")
        dotted, text = item.split("=", 1)
        parts = dotted.strip().split(".")
        if len(parts) == 1:
            raw[parts[0]] = _parse_value(text)
        elif len(parts) == 2:
            section, key = parts
            if section not in SECTIONS:
                raise ConfigError(f"--set {dotted}: unknown section {section!r} (known: {', '.join(SECTIONS)})")
            raw.setdefault(section, {})[key] = _parse_value(text)
        else:
            raise ConfigError(f"--set {dotted}: keys are 'key' or 'section.key'")
    return raw


# -- checking --------------------------------------------------------------------
def _type_ok(value: Any, hint: Any) -> bool:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        return any(_type_ok(value, h) for h in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if origin in (tuple, list):
        return isinstance(value, (list, tuple))
    return True  # unknown annotation: let the constructor judge


def _coerce(value: Any, hint: Any) -> Any:
    if hint is float and isinstance(value, int):
        return float(value)
    if typing.get_origin(hint) is tuple and isinstance(value, list):
        return tuple(value)
    return value


def _type_name(hint: Any) -> str:
    return getattr(hint, "__name__", str(hint))


def _accepted(target: Callable, exclude: tuple[str, ...] = ()) -> dict[str, Any]:
    """Keyword arguments a dataclass or factory accepts, with their type hints."""
    if dataclasses.is_dataclass(target):
        hints = typing.get_type_hints(target)
        return {f.name: hints.get(f.name, Any) for f in dataclasses.fields(target)
                if f.init and f.name not in exclude}
    sig = inspect.signature(target)
    hints = typing.get_type_hints(target)
    return {n: hints.get(n, Any) for n, p in sig.parameters.items()
            if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD) and n not in exclude}


def _check_keys(section: str, values: dict, accepted: dict[str, Any]) -> dict:
    out = {}
    for key, value in values.items():
        if key not in accepted:
            raise ConfigError(
                f"unknown key '{section}.{key}' (known: {', '.join(sorted(accepted)) or 'none'})"
            )
        hint = accepted[key]
        if not _type_ok(value, hint):
            raise ConfigError(
                f"'{section}.{key}' must be {_type_name(hint)}, got {type(value).__name__} {value!r}"
            )
        out[key] = _coerce(value, hint)
    return out


def _construct(section: str, target: Callable, kwargs: dict) -> Any:
    try:
        return target(**kwargs)
    except (ValueError, TypeError) as e:
        raise ConfigError(f"[{section}] {e}") from None


# -- building --------------------------------------------------------------------
@dataclasses.dataclass
class Experiment:
    config: dict  # the resolved scenario
    task: Any
    policy: Any
    strategy: Any
    trainer: Trainer

    @property
    def seed(self) -> int:
        return self.config["seed"]


def _named_section(raw: dict, section: str, registry: dict, required: bool) -> tuple[str | None, dict]:
    values = raw.get(section)
    if values is None:
        if required:
            raise ConfigError(f"missing section [{section}]")
        return None, {}
    if not isinstance(values, dict):
        raise ConfigError(f"'{section}' must be a table [{section}]")
    values = dict(values)
    name = values.pop("name", None)
    if name is None:
        raise ConfigError(f"missing key '{section}.name' (known: {', '.join(sorted(registry))})")
    if name not in registry:
        raise ConfigError(f"unknown {section} '{section}.name = {name!r}' (known: {', '.join(sorted(registry))})")
    return name, values


def build(raw: dict, devices=None) -> Experiment:
    """Validate a raw scenario dict and build everything it names."""
    for key in raw:
        if key not in TOP_LEVEL and key not in SECTIONS:
            known = sorted(list(TOP_LEVEL) + [f"[{s}]" for s in SECTIONS])
            raise ConfigError(f"unknown key '{key}' (known: {', '.join(known)})")
    top = _check_keys("scenario", {k: raw[k] for k in raw if k in TOP_LEVEL}, TOP_LEVEL)
    cfg = {"seed": 0, "generations": 100, "chunk": 10, "checkpoint_every": 0, **top}
    cfg.setdefault("name", "scenario")
    for key in ("generations", "chunk"):
        if cfg[key] < 1:
            raise ConfigError(f"'{key}' must be >= 1, got {cfg[key]}")
    if cfg["checkpoint_every"] < 0:
        raise ConfigError(f"'checkpoint_every' must be >= 0, got {cfg['checkpoint_every']}")
    if cfg["checkpoint_every"] == 0:
        cfg["checkpoint_every"] = cfg["chunk"]
    if cfg["checkpoint_every"] % cfg["chunk"]:
        raise ConfigError(
            f"'checkpoint_every' ({cfg['checkpoint_every']}) must be a multiple of 'chunk' ({cfg['chunk']})"
        )

    # policy (optional: function tasks search the parameters directly)
    policy = None
    policy_name, policy_vals = _named_section(raw, "policy", POLICIES, required=False)
    task_name, task_vals = _named_section(raw, "task", TASKS, required=True)
    task_factory = TASKS[task_name]
    task_accepts = _accepted(task_factory)
    if policy_name is not None:
        if "policy" not in task_accepts:
            raise ConfigError(f"task {task_name!r} takes no [policy] (it searches its parameters directly)")
        # a task may fix the policy's input/output sizes itself
        fixed = tuple(getattr(task_factory, "policy_fixes", ()))
        pvals = _check_keys("policy", policy_vals, _accepted(POLICIES[policy_name], exclude=fixed))
        policy = (policy_name, pvals)
    task_vals = _check_keys("task", task_vals, {k: v for k, v in task_accepts.items() if k != "policy"})
    if policy is not None:
        task_vals["policy"] = policy
    task = _construct("task", task_factory, task_vals)

    strat_name, strat_vals = _named_section(raw, "strategy", STRATEGIES, required=True)
    cls = STRATEGIES[strat_name]
    structure = _accepted(cls, exclude=("dim",))
    params = _accepted(cls.Params)
    overlap = set(structure) & set(params)
    if overlap:  # a programming error in a strategy, not a user error
        raise RuntimeError(f"strategy {strat_name}: fields both structure and params: {overlap}")
    if "dim" in strat_vals:
        raise ConfigError("'strategy.dim' is set by the task (its genome length); remove it")
    vals = _check_keys("strategy", strat_vals, {**structure, **params})
    strategy = _construct("strategy", cls, {"dim": task.dim, **{k: v for k, v in vals.items() if k in structure}})
    sparams = _construct("strategy", cls.Params, {k: v for k, v in vals.items() if k in params})
    check = getattr(strategy, "check_params", None)
    if check is not None:
        try:
            check(sparams)
        except ValueError as e:
            raise ConfigError(f"[strategy] {e}") from None

    tvals = raw.get("trainer", {})
    if not isinstance(tvals, dict):
        raise ConfigError("'trainer' must be a table [trainer]")
    tvals = _check_keys("trainer", tvals, TRAINER_KEYS)
    try:
        trainer = Trainer(strategy, task, params=sparams, chunk=cfg["chunk"], devices=devices, **tvals)
    except ValueError as e:
        raise ConfigError(f"[trainer] {e}") from None

    resolved = dict(cfg)
    resolved["task"] = {"name": task_name, **_public_fields(task, exclude=("policy",))}
    task_policy = getattr(task, "policy", None)
    if isinstance(task_policy, Policy):
        pname = next(n for n, c in POLICIES.items() if type(task_policy) is c)
        fixed = tuple(getattr(task_factory, "policy_fixes", ()))
        resolved["policy"] = {"name": pname, **_public_fields(task_policy, exclude=fixed)}
    resolved["strategy"] = {"name": strat_name, **_public_fields(strategy, exclude=("dim",)),
                            **_public_fields(sparams)}
    resolved["trainer"] = {"n_trials": trainer.n_trials, "aggregate": trainer.aggregate,
                           "common_trials": trainer.common_trials}
    return Experiment(resolved, task, task_policy, strategy, trainer)


def _public_fields(obj: Any, exclude: tuple[str, ...] = ()) -> dict:
    out = {}
    for f in dataclasses.fields(obj):
        if f.name in exclude or not f.init:
            continue
        v = getattr(obj, f.name)
        if isinstance(v, (np.ndarray, jax.Array)):
            v = np.asarray(v).tolist()
        if isinstance(v, tuple):
            v = list(v)
        if isinstance(v, (int, float, str, bool, list)) or v is None:
            out[f.name] = v
    return out


# -- the run directory -----------------------------------------------------------
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if v is None:
        return '"none"'
    return repr(v)


def to_toml(cfg: dict) -> str:
    lines = [f"{k} = {_toml_value(v)}" for k, v in cfg.items() if not isinstance(v, dict)]
    for k, v in cfg.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items() if vv is not None]
    return "\n".join(lines) + "\n"


def run(
    exp: Experiment,
    out_dir: Path,
    *,
    resume_from: Path | None = None,
    progress: Callable[[dict], None] | None = None,
) -> dict:
    """Run (or resume) an experiment into ``out_dir``; returns a summary dict."""
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt_dir = out_dir / "checkpoints"
    log = metrics_io.MetricsLog(out_dir / "metrics.jsonl")
    trainer = exp.trainer
    cfg = exp.config
    state = trainer.init(jax.random.key(cfg["seed"]))

    if resume_from is not None:
        try:
            state, meta = checkpoint.load(resume_from, state)
        except checkpoint.CheckpointError as e:
            raise ConfigError(str(e)) from None
        log.truncate(int(meta["generation"]))
    else:
        if log.path.exists():
            log.path.unlink()
        (out_dir / "config.toml").write_text(to_toml(cfg))
        (out_dir / "config.json").write_text(json.dumps(cfg, indent=2) + "\n")

    done = int(state.generation)
    remaining = cfg["generations"] - done
    timing = open(out_dir / "timing.jsonl", "a")
    t_last = [time.perf_counter()]

    def on_chunk(st, piece):
        log.append(piece)
        gen = int(st.generation)
        now = time.perf_counter()
        n = len(piece["generation"])
        evals = int(piece["evaluations"][-1] - (piece["evaluations"][0] - trainer.strategy.evals_per_generation))
        rec = {"generation": gen, "seconds": now - t_last[0], "evals_per_s": evals / max(now - t_last[0], 1e-9),
               "generations": n}
        t_last[0] = now
        timing.write(json.dumps(rec) + "\n")
        timing.flush()
        if gen % cfg["checkpoint_every"] == 0 or gen == cfg["generations"]:
            checkpoint.save(checkpoint.checkpoint_path(ckpt_dir, gen), st,
                            meta={"generation": gen, "scenario": cfg["name"]})
        if progress is not None:
            progress({**{k: v[-1] for k, v in piece.items()}, "evals_per_s": rec["evals_per_s"], "n": n})

    try:
        if remaining > 0:
            state, _ = trainer.run(state, remaining, callback=on_chunk)
    finally:
        timing.close()

    theta, best_fitness = trainer.best(state)
    np.save(out_dir / "best_genome.npy", theta)
    rows = metrics_io.read_metrics(log.path)
    summary = {
        "scenario": cfg["name"],
        "generations": int(state.generation),
        "evaluations": int(state.evaluations),
        "episodes": int(state.episodes),
        "best_fitness": best_fitness,
    }
    true_fitness = getattr(exp.task, "true_fitness", None)
    if true_fitness is not None:
        summary["best_true_fitness"] = float(true_fitness(jax.numpy.asarray(theta)[None])[0])
    (out_dir / "best.json").write_text(json.dumps({**summary, "theta": theta.tolist()}, indent=2) + "\n")
    if rows:
        plots.fitness_curve(rows, out_dir / "fitness.png", title=cfg["name"])
    # Tasks that can draw themselves show the best controller at work.
    render = getattr(exp.task, "render_best", None)
    if render is not None:
        summary["pictures"] = [str(p) for p in render(out_dir, jax.numpy.asarray(theta), jax.random.key(cfg["seed"]))]
    return summary
