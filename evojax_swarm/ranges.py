"""Declared ranges of the numbers a scenario can set, and the one checker of them.

A strategy, a task (or any registered class) declares its ranges as data, beside its
fields; the scenario loader checks every value against them before anything is
built or compiled::

    @dataclasses.dataclass(frozen=True)
    class MyTask(EpisodeTask):
        dt: float = 0.1
        lo: float = 0.0
        hi: float = 1.0
        ranges: ClassVar = {"dt": Range(lo=0, lo_open=True), "lo": Range(), "hi": Range()}
        rules: ClassVar = (Rule(("lo", "hi"), lambda lo, hi: lo < hi, "lo < hi"),)

``ranges`` and ``rules`` are merged along the class's bases (a subclass adds to and
overrides its parents'). A number whose range is not declared must still be finite
(within float32's range) and, if an integer, fit a signed 32-bit integer (what the
compiled code counts in):
so a new strategy or task is checked by declaring, never by writing checks, and one
that declares nothing gets the finite-only default. NaN fails every comparison, so
``Range.contains`` tests membership positively (``lo <= v``), never ``not v < lo``.

Values inside arrays (``target = [10.0, 0.0]``) are checked element by element.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Iterable, Mapping

__all__ = ["Range", "Rule", "RangeError", "INT32_MAX", "declared", "declared_rules", "check", "check_rules"]

INT32_MAX = 2**31 - 1
FLOAT32_MAX = 3.4028234663852886e38  # a finite float must stay finite in f32, where it is used


class RangeError(ValueError):
    """A value outside its declared range: a one-line message naming the key, the value and the range."""


@dataclasses.dataclass(frozen=True)
class Range:
    """An interval of allowed values: ``[lo, hi]``, either end open or absent.

    ``finite=False`` admits ``inf`` at an absent end (``gate_max = inf``: no cap);
    NaN is never admitted. ``integer=True`` asks for a whole number (an ``int`` key
    is an integer by its type already; this is for counts given as floats).
    """

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    finite: bool = True
    integer: bool = False

    def contains(self, v: Any) -> bool:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return True  # not a number: the type check judges it
        if isinstance(v, float) and math.isnan(v):
            return False
        if self.finite and isinstance(v, float) and not abs(v) <= FLOAT32_MAX:
            return False
        if self.integer and not (isinstance(v, int) or (math.isfinite(v) and v == int(v))):
            return False
        if isinstance(v, int) and not ((self.lo is not None or v >= -INT32_MAX - 1)
                                       and (self.hi is not None or v <= INT32_MAX)):
            return False  # an undeclared end of an integer is int32's
        if self.lo is not None and not (v > self.lo if self.lo_open else v >= self.lo):
            return False
        if self.hi is not None and not (v < self.hi if self.hi_open else v <= self.hi):
            return False
        return True

    def describe(self, is_int: bool = False) -> str:
        if is_int:
            lo = self.lo if self.lo is not None else -INT32_MAX - 1
            hi = self.hi if self.hi is not None else INT32_MAX
            lo = math.floor(lo) + 1 if self.lo_open and self.lo is not None else math.ceil(lo)
            hi = math.ceil(hi) - 1 if self.hi_open and self.hi is not None else math.floor(hi)
            return f"an integer in [{lo}, {hi}]"
        kind = "a whole number" if self.integer else ("a finite number" if self.finite else "a number (not NaN)")
        if self.lo is None and self.hi is None:
            return kind
        left = "(" if self.lo_open or self.lo is None else "["
        right = ")" if self.hi_open or self.hi is None else "]"
        lo = "-inf" if self.lo is None else _num(self.lo)
        hi = "inf" if self.hi is None else _num(self.hi)
        return f"{kind} in {left}{lo}, {hi}{right}"


def _num(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


#: the range of a number that declares none: finite, and an int fits int32
DEFAULT = Range()


@dataclasses.dataclass(frozen=True)
class Rule:
    """A rule across fields: ``test(*values of keys)`` must hold; ``text`` says it (``"lo < hi"``)."""

    keys: tuple[str, ...]
    test: Callable[..., bool]
    text: str


def _merged(obj: Any, attr: str) -> list:
    classes = getattr(obj, "__mro__", (obj,))  # a class, or a registered factory function
    out = []
    for cls in reversed(classes):
        own = vars(cls).get(attr) if hasattr(cls, "__dict__") else None
        if own:
            out.append(own)
    return out


def declared(obj: Any) -> dict[str, Range]:
    """The ranges ``obj`` (a class or a factory) declares, merged along its bases."""
    out: dict[str, Range] = {}
    for own in _merged(obj, "ranges"):
        out.update(own)
    return out


def declared_rules(obj: Any) -> tuple[Rule, ...]:
    """The cross-field rules ``obj`` declares, its bases' first."""
    out: list[Rule] = []
    for own in _merged(obj, "rules"):
        out.extend(r for r in own if r not in out)
    return tuple(out)


def _scalars(value: Any) -> Iterable[Any]:
    if isinstance(value, (list, tuple)):
        for v in value:
            yield from _scalars(v)
    elif isinstance(value, dict):
        for v in value.values():
            yield from _scalars(v)
    else:
        yield value


def check(section: str, values: Mapping[str, Any], ranges: Mapping[str, Range]) -> None:
    """Every number in ``values`` (key -> value, arrays element-wise) inside its range.

    Raises :class:`RangeError`: ``'strategy.sigma' = nan: must be a finite number in (0, inf)``.
    """
    for key, value in values.items():
        name = f"{section}.{key}" if section else key
        rng = ranges.get(key, DEFAULT)
        for v in _scalars(value):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                continue
            if not rng.contains(v):
                shown = value if v is value else f"{value!r} (element {v!r})"
                raise RangeError(f"'{name}' = {shown}: must be {rng.describe(isinstance(v, int))}")


def check_rules(section: str, values: Mapping[str, Any], rules: Iterable[Rule]) -> None:
    """The cross-field rules on the full values (given and defaults). Raises :class:`RangeError`."""
    for rule in rules:
        if not all(k in values for k in rule.keys):
            continue
        args = [values[k] for k in rule.keys]
        try:
            ok = bool(rule.test(*args))
        except (TypeError, ValueError, ArithmeticError):
            ok = False
        if not ok:
            given = ", ".join(f"'{section}.{k}' = {values[k]!r}" if section else f"'{k}' = {values[k]!r}"
                              for k in rule.keys)
            raise RangeError(f"{given}: must satisfy {rule.text}")
