"""Scenario files: reading, ``extends``, named profiles, ``--set``; the one config dialect.

A scenario is a TOML file of data only. It may build on another::

    extends = "ant_aggregation"          # a scenario name, or a path relative to this file
    description = "..."
    [task]
    fitness = "wide"                     # only the keys that differ from the parent

    [profile.quick]                      # chosen with --profile quick
    generations = 2
    [profile.quick.task]
    n_steps = 10

Merging: tables merge key by key, recursively; scalars and arrays replace; a table that
names another ``name`` (another strategy, task or policy) replaces the parent's whole. A child
inherits its parents' profiles (a child's ``[profile.X]`` merges onto the parent's
``[profile.X]``); the chosen profile is merged onto the resolved scenario last, then
the ``--set`` overrides. The result holds no ``extends`` and no ``profile`` tables:
it is itself a valid scenario, written as ``config.toml`` into every run directory.

Scenario files live in ``scenarios/`` at the top of the repository; the wheel ships
them as ``evojax_swarm.scenarios`` (a package-dir mapping in ``pyproject.toml``), so
they are found through :mod:`importlib.resources` wherever the package is installed.
Names may have folders: ``morphobots/wall``.

Every problem (a file that is not there or not UTF-8 TOML, a cycle in ``extends``, an
unknown parent or profile, a malformed ``--set``) raises :class:`ConfigError` with a
one-line message naming the file and key.
"""

from __future__ import annotations

import copy
import importlib.resources
from pathlib import Path
from typing import Any, Iterable

import tomllib

__all__ = [
    "ConfigError",
    "DEFAULT_SCENARIO",
    "scenario_dir",
    "scenario_names",
    "resolve_path",
    "read_file",
    "load",
    "profiles_of",
    "profile_names",
    "apply_overrides",
    "merge",
]

DEFAULT_SCENARIO = "phototaxis"
MAX_DEPTH = 32  # extends chains and TOML nesting deeper than this are refused


class ConfigError(Exception):
    """A scenario problem, with a one-line message that names the key."""


def scenario_dir() -> Path:
    """The folder of the shipped scenario files (the repository's ``scenarios/``)."""
    shipped = Path(str(importlib.resources.files("evojax_swarm"))) / "scenarios"  # in a wheel
    if shipped.is_dir():
        return shipped
    return Path(__file__).resolve().parent.parent / "scenarios"  # a source tree (or an editable install)


def scenario_names() -> list[str]:
    """Every shipped scenario, as the names ``load`` takes (``morphobots/wall``)."""
    root = scenario_dir()
    return sorted(p.relative_to(root).with_suffix("").as_posix() for p in root.rglob("*.toml"))


def resolve_path(name_or_path: str | None, relative_to: Path | None = None) -> Path:
    """A scenario name (in ``scenarios/``) or a file path -> the file's path."""
    if name_or_path is None:
        name_or_path = DEFAULT_SCENARIO
    if not isinstance(name_or_path, str) or not name_or_path:
        raise ConfigError(f"a scenario is named by a non-empty string, got {name_or_path!r}")
    p = Path(name_or_path)
    if relative_to is not None and not p.is_absolute():
        near = relative_to / p
        if near.suffix != ".toml":
            near = near.with_name(near.name + ".toml")
        if near.is_file():
            return near
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ConfigError(f"scenario file not found: {p}")
        return p
    candidate = scenario_dir() / f"{name_or_path}.toml"
    if not candidate.is_file():
        raise ConfigError(f"no scenario named {name_or_path!r} (known: {', '.join(scenario_names())})")
    return candidate


def read_file(path: Path) -> dict:
    """One TOML file as it stands (no ``extends`` resolved)."""
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not UTF-8 text (byte {e.start})") from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot read: {e.strerror}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    except RecursionError:
        raise ConfigError(f"{path}: nested deeper than Python can parse") from None
    _check_depth(raw, str(path))
    return raw


def _check_depth(tree: Any, where: str, depth: int = 0) -> None:
    if depth > MAX_DEPTH:
        raise ConfigError(f"{where}: tables nested deeper than {MAX_DEPTH}")
    if isinstance(tree, dict):
        for v in tree.values():
            _check_depth(v, where, depth + 1)
    elif isinstance(tree, list):
        for v in tree:
            _check_depth(v, where, depth + 1)


def merge(base: dict, child: dict) -> dict:
    """``child`` over ``base``: tables merge recursively, everything else replaces.

    A table that names another ``name`` than the parent's (``[strategy] name = "openai_es"``
    over a GA) replaces it whole: another strategy, task or policy has other keys.
    """
    out = copy.deepcopy(base)
    for key, value in child.items():
        parent = out.get(key)
        if isinstance(value, dict) and isinstance(parent, dict) and value.get("name", parent.get("name")) == parent.get("name"):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _resolve_chain(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    """The file with its ``extends`` chain merged in (profiles still as tables)."""
    real = path.resolve()
    if real in seen:
        chain = " -> ".join(p.stem for p in (*seen, real))
        raise ConfigError(f"{path}: 'extends' makes a cycle ({chain})")
    if len(seen) >= MAX_DEPTH:
        raise ConfigError(f"{path}: 'extends' chain longer than {MAX_DEPTH}")
    raw = read_file(path)
    parent = raw.pop("extends", None)
    if parent is None:
        return raw
    if not isinstance(parent, str):
        raise ConfigError(f"{path}: 'extends' must be a scenario name or path (a string), got {parent!r}")
    try:
        parent_path = resolve_path(parent, relative_to=path.parent)
    except ConfigError as e:
        raise ConfigError(f"{path}: extends = {parent!r}: {e}") from None
    base = _resolve_chain(parent_path, (*seen, real))
    base.pop("description", None)  # a child describes itself (or says nothing)
    return merge(base, raw)


def profiles_of(raw: dict) -> dict[str, dict]:
    """The named profiles of a resolved chain (``[profile.NAME]`` tables)."""
    profiles = raw.get("profile", {})
    if not isinstance(profiles, dict) or not all(isinstance(v, dict) for v in profiles.values()):
        raise ConfigError("'profile' must hold tables: [profile.NAME]")
    return profiles


def profile_names(name_or_path: str | None) -> list[str]:
    """The profiles a scenario defines (its own and its parents')."""
    return sorted(profiles_of(_resolve_chain(resolve_path(name_or_path))))


def load(name_or_path: str | None, profile: str | None = None, overrides: Iterable[str] = ()) -> dict:
    """Read a scenario, resolve ``extends``, apply ``profile`` and ``--set`` overrides.

    Returns the resolved scenario dict (``name`` = the file's stem unless it says
    otherwise; ``profile`` = the profile applied, if any).
    """
    path = resolve_path(name_or_path)
    raw = _resolve_chain(path)
    # a run's resolved config.toml records the profile it was made with as a name, and holds
    # no [profile.NAME] tables: it is kept as the record
    applied = raw.pop("profile") if isinstance(raw.get("profile"), str) else None
    profiles = profiles_of(raw)
    raw.pop("profile", None)
    if applied is not None:
        raw["profile"] = applied
    raw.setdefault("name", path.stem)
    if profile is not None:
        if profile not in profiles:
            known = ", ".join(sorted(profiles)) or "none"
            raise ConfigError(f"{path}: no profile {profile!r} (known: {known})")
        raw = merge(raw, profiles[profile])
        raw["profile"] = profile
    return apply_overrides(raw, list(overrides))


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word is a string
    except RecursionError:
        raise ConfigError(f"--set value {text[:40]!r}...: nested deeper than Python can parse") from None


def apply_overrides(raw: dict, overrides: list[str]) -> dict:
    """``--set section.key=value`` (any depth; ``key=value`` at top level); values are TOML."""
    raw = copy.deepcopy(raw)
    for item in overrides:
        if not isinstance(item, str) or "=" not in item:
            raise ConfigError(f"--set {item!r}: expected key=value")
        if "\n" in item or "\r" in item:
            raise ConfigError(f"--set {item.splitlines()[0]!r}...: a value spans lines; give one per --set")
        dotted, text = item.split("=", 1)
        parts = [p.strip() for p in dotted.strip().split(".")]
        if not all(parts):
            raise ConfigError(f"--set {dotted!r}: empty key")
        table = raw
        for depth, part in enumerate(parts[:-1]):
            sub = table.setdefault(part, {})
            if not isinstance(sub, dict):
                where = ".".join(parts[: depth + 1])
                raise ConfigError(f"--set {dotted}: '{where}' is a value, not a table")
            table = sub
        table[parts[-1]] = _parse_value(text)
        _check_depth(raw, f"--set {dotted.strip()[:60]}")
    return raw
