"""The one state container of the project: frozen dataclasses registered as pytrees.

Fields marked ``static=True`` are treated as pytree metadata (hashed into the jit
cache key); every other field is a leaf. Use :func:`replace` to derive a new state.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import jax

T = TypeVar("T")

__all__ = ["dataclass", "field", "replace", "fields"]


def field(*, static: bool = False, **kwargs: Any) -> Any:
    """A dataclass field; ``static=True`` makes it metadata rather than a leaf."""
    metadata = dict(kwargs.pop("metadata", {}) or {})
    metadata["static"] = static
    return dataclasses.field(metadata=metadata, **kwargs)


def dataclass(cls: type[T]) -> type[T]:
    """Frozen dataclass that is also a pytree (static fields as metadata)."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    data, meta = [], []
    for f in dataclasses.fields(cls):
        (meta if f.metadata.get("static", False) else data).append(f.name)
    return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)


def replace(obj: T, **changes: Any) -> T:
    return dataclasses.replace(obj, **changes)


fields = dataclasses.fields
