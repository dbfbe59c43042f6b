"""Atomic checkpoints of any pytree (the trainer state) as ``.npz``.

A checkpoint is written to a temporary file in the same directory, flushed and
fsynced, then renamed over the final name: a process killed at any moment leaves
either the previous checkpoints or a complete new one, never a torn file. Typed
PRNG keys are stored as their raw key data and re-wrapped on load.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import jax
import numpy as np

__all__ = ["save", "load", "list_checkpoints", "latest", "CheckpointError"]

_NAME = re.compile(r"^gen_(\d+)\.npz$")


class CheckpointError(Exception):
    pass


def _is_key(x: Any) -> bool:
    return isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def save(path: str | os.PathLike, tree: Any, meta: dict | None = None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    leaves, treedef = jax.tree.flatten(tree)
    arrays, kinds = {}, []
    for i, leaf in enumerate(leaves):
        if _is_key(leaf):
            arrays[f"leaf_{i}"] = np.asarray(jax.random.key_data(leaf))
            kinds.append(["key", str(jax.random.key_impl(leaf))])
        else:
            arrays[f"leaf_{i}"] = np.asarray(leaf)
            kinds.append(["array", None])
    header = {"treedef": str(treedef), "kinds": kinds, "meta": meta or {}}
    arrays["__header__"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)
    return path


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _header(data, path) -> dict:
    """The JSON header of an open checkpoint, checked for its fields' types."""
    header = json.loads(bytes(data["__header__"]).decode("utf-8"))
    if (not isinstance(header, dict) or not isinstance(header.get("treedef"), str)
            or not isinstance(header.get("kinds"), list) or not isinstance(header.get("meta", {}), dict)):
        raise CheckpointError(f"checkpoint {path}: malformed header")
    for kind in header["kinds"]:
        if not (isinstance(kind, list) and len(kind) == 2 and kind[0] in ("key", "array")
                and (kind[1] is None or isinstance(kind[1], str))):
            raise CheckpointError(f"checkpoint {path}: malformed header (leaf kind {kind!r})")
    return header


def read_meta(path: str | os.PathLike) -> dict:
    try:
        with np.load(path, allow_pickle=False) as data:
            return _header(data, path).get("meta", {})
    except CheckpointError:
        raise
    except Exception as e:  # a torn or foreign file
        raise CheckpointError(f"unreadable checkpoint {path}: {_reason(e)}") from None


def _reason(e: Exception) -> str:
    return str(e).splitlines()[0] if str(e) else type(e).__name__


def _name(path_entries) -> str:
    return jax.tree_util.keystr(path_entries).lstrip(".") or "the state"


def load(path: str | os.PathLike, template: Any) -> tuple[Any, dict]:
    """Load a checkpoint into the structure of ``template`` (e.g. ``trainer.init(key)``,
    or its ``jax.eval_shape``): tree structure, every leaf's shape and dtype and every
    key's implementation are checked; :class:`CheckpointError` (one line, naming the
    leaf) when anything differs. Nothing is written."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    t_leaves, t_def = jax.tree_util.tree_flatten_with_path(template)
    try:
        with np.load(path, allow_pickle=False) as data:
            header = _header(data, path)
            stored = [np.asarray(data[f"leaf_{i}"]) for i in range(len(header["kinds"]))]
    except CheckpointError:
        raise
    except Exception as e:  # a torn or foreign file
        raise CheckpointError(f"unreadable checkpoint {path}: {_reason(e)}") from None
    if header["treedef"] != str(t_def) or len(stored) != len(t_leaves):
        raise CheckpointError(f"checkpoint {path} does not match this scenario's state structure")
    leaves = []
    for (kind, impl), arr, (where, ref) in zip(header["kinds"], stored, t_leaves):
        name = _name(where)
        shape, dtype = tuple(np.shape(ref)), ref.dtype
        if jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key):
            if kind != "key":
                raise CheckpointError(f"checkpoint {path}: {name} must be a PRNG key, holds a plain array")
            try:
                key = jax.random.wrap_key_data(arr, impl=impl)
            except Exception as e:  # wrong key-data shape or dtype, an unknown implementation
                raise CheckpointError(f"checkpoint {path}: {name}: not key data of {impl!r} "
                                      f"({arr.shape}/{arr.dtype}): {_reason(e)}") from None  # fmt: skip
            if key.dtype != dtype:
                raise CheckpointError(f"checkpoint {path}: {name}: key implementation {impl!r} ({key.dtype}) "
                                      f"!= expected {dtype}")  # fmt: skip
            if key.shape != shape:
                raise CheckpointError(f"checkpoint {path}: {name}: key shape {key.shape} != expected {shape}")
            leaves.append(key)
        else:
            if kind != "array":
                raise CheckpointError(f"checkpoint {path}: {name} must be a plain array, holds a PRNG key")
            if arr.shape != shape or arr.dtype != np.dtype(dtype):
                raise CheckpointError(
                    f"checkpoint {path}: {name}: shape/dtype {arr.shape}/{arr.dtype} "
                    f"!= expected {shape}/{np.dtype(dtype)}"
                )
            leaves.append(jax.numpy.asarray(arr))
    return jax.tree.unflatten(t_def, leaves), header.get("meta", {})


def checkpoint_path(directory: str | os.PathLike, generation: int) -> Path:
    return Path(directory) / f"gen_{generation:06d}.npz"


def list_checkpoints(directory: str | os.PathLike) -> list[tuple[int, Path]]:
    directory = Path(directory)
    if not directory.is_dir():
        return []
    found = []
    for p in directory.iterdir():
        m = _NAME.match(p.name)
        if m:
            found.append((int(m.group(1)), p))
    return sorted(found)


def latest(directory: str | os.PathLike) -> Path | None:
    cps = list_checkpoints(directory)
    return cps[-1][1] if cps else None
