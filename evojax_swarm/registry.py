"""Name registries with namespaces: ``STRATEGIES``, ``TASKS`` and ``POLICIES`` are ``Registry``.

A registry is a dict from a name to a class or factory, filled by ``register_*``
decorators at import. A *namespace* resolves a whole family of names on demand:
``"evosax:CMA_ES"`` asks the ``evosax`` namespace for ``"CMA_ES"`` and caches the answer
as an ordinary entry. Namespaces keep an optional library (evosax, brax) out of the
import of the package, and keep a family of dozens of names out of the listing and of
the registry-driven tests of our own entries: iterating a registry yields only what is
registered or already resolved.

A resolver raises :class:`LookupError` with a one-line message (unknown name, missing
extra); ``registry.lookup(name)`` passes that message on, ``name in registry`` is False.
"""

from __future__ import annotations

from typing import Any, Callable

__all__ = ["Registry"]


class Registry(dict):
    """A dict of registered names plus namespaces (``prefix:name``) resolved on demand."""

    def __init__(self, kind: str):
        super().__init__()
        self.kind = kind
        self.namespaces: dict[str, Callable[[str], Any]] = {}

    def register_namespace(self, prefix: str, resolver: Callable[[str], Any]) -> None:
        """``resolver(name)`` returns the entry for ``f"{prefix}:{name}"`` or raises LookupError."""
        if prefix in self.namespaces:
            raise ValueError(f"{self.kind} namespace {prefix!r} registered twice")
        self.namespaces[prefix] = resolver

    def lookup(self, name: Any) -> Any:
        """The entry for ``name``; LookupError with a one-line message when there is none."""
        if not isinstance(name, str):
            raise LookupError(f"a {self.kind} name must be a string, got {type(name).__name__}")
        if dict.__contains__(self, name):
            return dict.__getitem__(self, name)
        prefix, sep, rest = name.partition(":")
        if sep and prefix in self.namespaces:
            entry = self.namespaces[prefix](rest)  # raises LookupError with its own message
            dict.__setitem__(self, name, entry)
            return entry
        known = ", ".join(sorted(self) + [f"{p}:<name>" for p in sorted(self.namespaces)])
        raise LookupError(f"unknown {self.kind} {name!r} (known: {known})")

    def __missing__(self, name: Any) -> Any:
        try:
            return self.lookup(name)
        except LookupError as e:
            raise KeyError(str(e)) from None

    def __contains__(self, name: object) -> bool:
        try:
            self.lookup(name)
        except LookupError:
            return False
        return True

    def get(self, name: Any, default: Any = None) -> Any:
        try:
            return self.lookup(name)
        except LookupError:
            return default
