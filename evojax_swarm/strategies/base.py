"""The Strategy contract shared by every optimizer (see DESIGN.md, "Contracts").

A strategy is a frozen, hashable dataclass holding only *structure* (population
size, genome length, encoding, topology ...): it is static under ``jit``. Tunable
numbers live in a ``Params`` pytree passed on every call, so a hyper-parameter
sweep is a ``vmap``. What evolves lives in the ``State`` pytree.

Every strategy maximizes and implements::

    params = strategy.default_params()
    state = strategy.init(key, params)
    genomes, state = strategy.ask(key, state, params)        # [pop_size, genome_dim]
    thetas = strategy.decode(genomes)                         # f32[pop_size, dim]
    state, metrics = strategy.tell(key, genomes, fitness, state, params)
    theta, fitness = strategy.best(state)

Noise-resistant variants put re-evaluations in the rows that ``ask`` returns; the
caller does not know. Non-finite fitness is mapped to ``-inf`` by every ``tell``
(:func:`sanitize_fitness`) and so never becomes a best.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import jax
import jax.numpy as jnp

from evojax_swarm import struct
from evojax_swarm.registry import Registry

Array = jax.Array

__all__ = [
    "Strategy",
    "sanitize_fitness",
    "update_best",
    "STRATEGIES",
    "register_strategy",
    "make_strategy",
]


def sanitize_fitness(fitness: Array) -> Array:
    """Non-finite fitness (NaN, +-inf) is the worst possible: ``-inf``."""
    fitness = jnp.asarray(fitness, jnp.float32)
    return jnp.where(jnp.isfinite(fitness), fitness, -jnp.inf)


def update_best(best_theta: Array, best_fitness: Array, thetas: Array, fitness: Array):
    """Best-so-far tracking; ``fitness`` must already be sanitized (``-inf`` loses)."""
    i = jnp.argmax(fitness)
    better = fitness[i] > best_fitness
    return (
        jnp.where(better, thetas[i], best_theta),
        jnp.where(better, fitness[i], best_fitness),
    )


@dataclasses.dataclass(frozen=True)
class Strategy:
    """Base class: structure only. Subclasses are frozen dataclasses too.

    ``dim`` is the length of the decoded parameter vector handed to the task.
    """

    dim: int
    pop_size: int

    name: ClassVar[str] = "strategy"
    Params: ClassVar[type] = None  # a struct.dataclass of tunable numbers
    #: the strategy accepts ``neighbours: bool[pop, pop]`` in ``tell``
    uses_neighbours: ClassVar[bool] = False

    def __post_init__(self):
        if self.dim < 1:
            raise ValueError(f"dim must be >= 1, got {self.dim}")
        if self.pop_size < 1:
            raise ValueError(f"pop_size must be >= 1, got {self.pop_size}")

    # -- contract -------------------------------------------------------------
    def default_params(self) -> Any:
        return self.Params()

    def init(self, key: Array, params: Any) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError("abstract")

    def ask(self, key: Array, state: Any, params: Any) -> tuple[Array, Any]:  # pragma: no cover
        raise NotImplementedError("abstract")

    def tell(self, key: Array, genomes: Array, fitness: Array, state: Any, params: Any, **feedback):  # pragma: no cover
        raise NotImplementedError("abstract")

    def decode(self, genomes: Array) -> Array:
        """Genomes as ``ask`` returns them -> f32[pop_size, dim]. Identity for real coding."""
        return genomes

    def best(self, state: Any) -> tuple[Array, Array]:
        """The strategy's reported best: (theta f32[dim], its fitness estimate)."""
        return state.best_theta, state.best_fitness

    def last_best(self, state: Any) -> tuple[Array, Array] | None:
        """The best of the generation told last, (theta f32[dim], its fitness), for
        strategies that keep it (else None)."""
        return None

    def check_params(self, params: Any) -> None:
        """Raise ValueError (one line, naming the field) for impossible tunable numbers."""

    def center(self, state: Any) -> Array | None:
        """The search distribution's centre, f32[dim], for strategies that have one (else None)."""
        return None

    def forget_best(self, state: Any) -> Any:
        """The state with its best-so-far forgotten (a run that switches fitness mid-way:
        a best scored under the first fitness must not outrank every later one)."""
        return struct.replace(state, best_fitness=jnp.full_like(state.best_fitness, -jnp.inf))

    @property
    def evals_per_generation(self) -> int:
        """Candidate evaluations one ``ask`` asks for (rows it returns)."""
        return self.pop_size


#: our strategies by name, plus namespaces such as ``evosax:<algorithm>`` (resolved on demand)
STRATEGIES: Registry = Registry("strategy")


def register_strategy(name: str):
    def deco(cls):
        if name in STRATEGIES:
            raise ValueError(f"strategy {name!r} registered twice")
        cls.name = name
        STRATEGIES[name] = cls
        return cls

    return deco


def make_strategy(name: str, **structure: Any) -> Strategy:
    try:
        cls = STRATEGIES.lookup(name)
    except LookupError as e:
        raise KeyError(str(e)) from None
    return cls(**structure)


def params_fields(cls: type[Strategy]) -> dict[str, Any]:
    """Names and defaults of a strategy's tunable numbers."""
    return {f.name: f.default for f in struct.fields(cls.Params)}
