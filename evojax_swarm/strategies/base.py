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

A generation with no finite fitness (every candidate NaN or infinite: a diverged
simulation) carries no information, and every strategy follows one rule for it:
the best-so-far is kept, and what the search has learnt is not moved by it. Per
strategy:

- OpenAI-ES: the centre and Adam's moments stay where they are (equal ``-inf``
  scores would otherwise be ranked by row index and move the centre);
- PSO: no personal or neighbourhood best changes (``-inf`` never beats a score);
  the particles coast on their velocities, which the unchanged bests keep pulling;
- noise-resistant PSO: the same, and the re-evaluation samples of the personal
  bests are not counted (a ``-inf`` sample would wipe every mean);
- GA: the parents are drawn among equals (by row), so the next generation is bred
  from mutated copies of the first rows; the best-so-far is kept;
- noise-resistant GA: the members and their re-evaluation records are kept (the
  generation is not counted) and new offspring are bred from the same parents.

``tests/test_strategies.py`` checks the rule for every registered strategy.

Ranges: a strategy declares the allowed range of every structure field and tunable
number in ``ranges`` (and cross-field rules in ``rules``), :mod:`evojax_swarm.ranges`;
the scenario loader checks them before anything is built, and :meth:`check_params`
checks a ``Params`` against them. A number without a declared range must be finite.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import jax
import jax.numpy as jnp

from evojax_swarm import ranges as ranges_lib, struct
from evojax_swarm.ranges import Range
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
    #: allowed values of structure fields and Params fields (merged along the bases)
    ranges: ClassVar[dict] = {"dim": Range(lo=1), "pop_size": Range(lo=1)}
    #: cross-field rules (:class:`evojax_swarm.ranges.Rule`), on structure and Params fields
    rules: ClassVar[tuple] = ()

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
        """Raise ValueError (one line, naming the field) for tunable numbers outside their
        declared ``ranges`` or breaking a declared rule."""
        values = {f.name: getattr(params, f.name) for f in struct.fields(params)}
        values = {k: v.tolist() if hasattr(v, "tolist") else v for k, v in values.items()}  # stacked: each
        ranges_lib.check("strategy", values, ranges_lib.declared(type(self)))
        structure = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        ranges_lib.check_rules("strategy", {**structure, **values}, ranges_lib.declared_rules(type(self)))

    def center(self, state: Any) -> Array | None:
        """The search distribution's centre, f32[dim], for strategies that have one (else None)."""
        return None

    def forget_best(self, state: Any) -> Any:
        """The state with its best-so-far forgotten (a run that switches fitness mid-way:
        a best scored under the first fitness must not outrank every later one)."""
        return struct.replace(state, best_fitness=jnp.full_like(state.best_fitness, -jnp.inf))

    @property
    def needs_neighbours(self) -> bool:
        """Whether ``tell`` needs the task's ``neighbours`` (the task must provide them)."""
        return False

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
