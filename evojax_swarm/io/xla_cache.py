"""JAX's persistent compilation cache, on by default for the command line and the benchmarks.

A trainer's first chunk of an MJX task compiles for tens of seconds. With the cache, a
later process that compiles the same program loads the executable instead (what it
saves is in ``benchmarks/results/NOTES.md``). JAX keys every entry by the program, the
jax/jaxlib versions, the backend and the compile options, so a stale entry is never used.

Where: ``$EVOJAX_SWARM_CACHE``, else ``$XDG_CACHE_HOME/evojax_swarm/jax``, else
``~/.cache/evojax_swarm/jax``. ``EVOJAX_SWARM_CACHE=0`` (or ``off``) turns it off, and a
``JAX_COMPILATION_CACHE_DIR`` the user set wins. Call :func:`enable` before the first
compilation: JAX decides once per process whether it uses the cache.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

__all__ = ["enable", "default_dir"]

_OFF = ("0", "off", "false", "no", "")


def default_dir() -> Path | None:
    """The cache folder this environment asks for, or ``None`` when it is turned off."""
    env = os.environ.get("EVOJAX_SWARM_CACHE")
    if env is not None:
        return None if env.strip().lower() in _OFF else Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "evojax_swarm" / "jax"


def enable(path: str | os.PathLike | None = None) -> Path | None:
    """Point JAX's persistent compilation cache at ``path`` (default :func:`default_dir`).

    Returns the folder in use, or ``None`` when the cache stays off (turned off, or the
    folder cannot be created). A cache folder already configured is left as it is.
    """
    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    folder = Path(path).expanduser() if path is not None else default_dir()
    if folder is None:
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    return folder
