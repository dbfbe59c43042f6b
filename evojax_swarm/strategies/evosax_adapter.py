"""Every evosax algorithm through the Strategy contract: ``strategy.name = "evosax:CMA_ES"``.

Source: evosax (Lange 2023, "evosax: JAX-based Evolution Strategies", GECCO
companion), ``evosax.algorithms.algorithms``, its registry of algorithms; tested with
evosax 0.3.2. :func:`resolve` is the ``evosax`` namespace of ``STRATEGIES``: it imports
evosax on first use, never at the import of this package, and builds one Strategy
class per algorithm (``evojax_swarm.strategies.evosax_adapter.<Alg>``, cached).

How evosax's pieces map onto ours:

- **structure** (dataclass fields, static): ``dim`` (evosax's ``solution`` is a
  ``f32[dim]`` vector), ``pop_size`` (``population_size``; with the Stein-variational
  algorithms, ``SV_*``, the total over ``num_populations`` sub-populations), and every
  constructor argument of the algorithm whose default is a number or a bool
  (``use_antithetic_sampling``, ``subspace_dims``, ``num_diff``, ...).
- **tunable numbers** (``Params``, a traced pytree, so a sweep is a ``vmap``): the
  scalar fields of evosax's ``default_params`` whose default does not depend on the
  structure (``std_init``, ``crossover_rate``, ``inertia_coeff``, ...). Fields that
  evosax derives from the population size and dimension (CMA-ES's ``weights``,
  ``mu_eff``, ``c_1`` ...) are not tunable here: they are recomputed for the
  structure and would go stale if swept on their own. Where the constructor takes a
  constant ``std_schedule`` its value is the traced ``std``; where it takes an
  ``optimizer`` of a known kind (:data:`OPTIMIZERS`, evosax's own defaults) its numbers
  are traced too (``learning_rate`` ...). Our own two: ``init_min``/``init_max``, the
  box of the initial population (population-based) or initial mean
  (distribution-based), uniform.
- **sign**: evosax minimizes; it is told ``-fitness``.
- **failures**: our fitness arrives sanitized (non-finite is ``-inf``). evosax is told a
  failure as tied with the generation's worst finite score (0 if none is finite),
  because the algorithms that take raw fitness (identity shaping: ARS, PGPE's
  baseline ...) would turn an infinity into NaN; the best-so-far is ours and a failure
  never becomes it.
- **population-based algorithms** start from an *evaluated* population: ``init``
  samples it; the first ``ask`` returns it as is, and the first ``tell`` builds
  evosax's state from it and its fitness (``algorithm.init(key, population, fitness,
  params)``). Their first generation therefore evaluates the initial population and
  moves nothing; evaluations are counted as for any other generation.
- **reporting**: ``best`` is the best candidate ever evaluated (ours, maximizing);
  ``last_best`` the best of the generation told last; ``center`` evosax's mean for
  distribution-based algorithms (none for ``SV_*``, whose sub-populations each have one).
  The state is ``EvosaxState``: evosax's own state (a flax struct pytree) plus these, so
  it checkpoints and resumes like ours.

Assumed: the initial box ``[-1, 1]`` (evosax prescribes none; ``std_init`` defaults
to 1 there); ``RandomSearch`` samples uniformly from that box (its ``sampling_fn`` has
no default); the ``SV_*`` algorithms default to ``num_populations = 2``.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import inspect
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import optax

from evojax_swarm import struct
from evojax_swarm.strategies.base import Strategy, sanitize_fitness, update_best

Array = jax.Array

__all__ = ["EvosaxStrategy", "EvosaxState", "resolve", "algorithm_names", "OPTIMIZERS", "EXTRA"]

#: the pip extra that brings evosax
EXTRA = "evosax"


def _clipup(learning_rate, max_velocity):
    from evosax.core.optimizer import clipup

    return clipup(learning_rate=learning_rate, max_velocity=max_velocity)


#: evosax 0.3.2's default optimizer of each algorithm that takes one, rebuilt with traced
#: numbers: (factory, its numbers and their defaults). ESMC's (Adam on a decaying step)
#: is not listed and stays evosax's own, untunable here.
OPTIMIZERS: dict[str, tuple[Any, dict[str, float]]] = {
    "ARS": (optax.adam, {"learning_rate": 1e-3}),
    "ASEBO": (optax.adam, {"learning_rate": 1e-3}),
    "DES": (optax.sgd, {"learning_rate": 1.0}),
    "GuidedES": (optax.sgd, {"learning_rate": 1e-3}),
    "NoiseReuseES": (optax.adam, {"learning_rate": 1e-3}),
    "Open_ES": (optax.sgd, {"learning_rate": 1e-3}),
    "PersistentES": (optax.adam, {"learning_rate": 1e-3}),
    "PGPE": (_clipup, {"learning_rate": 0.01, "max_velocity": 0.02}),
    "SimpleES": (optax.sgd, {"learning_rate": 1.0}),
    "SNES": (optax.sgd, {"learning_rate": 1.0}),
    "SV_Open_ES": (optax.sgd, {"learning_rate": 1e-3}),
    "xNES": (optax.sgd, {"learning_rate": 1.0}),
}

_OURS = {"init_min": -1.0, "init_max": 1.0}
# Two structures at which evosax's default params are compared: a field equal at both is
# a tunable number, one that differs is derived from the structure.
_PROBES = ((8, 3), (16, 7))


def _missing_extra(name: str) -> LookupError:
    return LookupError(f"strategy 'evosax:{name}' needs evosax: pip install 'evojax_swarm[{EXTRA}]'")


def _registry() -> dict[str, type]:
    from evosax.algorithms import algorithms

    return algorithms


def algorithm_names() -> list[str]:
    """evosax's algorithm names (imports evosax)."""
    return sorted(_registry())


def resolve(name: str) -> type[Strategy]:
    """The ``evosax`` namespace: the Strategy class for evosax's algorithm ``name``."""
    try:
        algorithms = _registry()
    except ImportError:
        raise _missing_extra(name) from None
    if name not in algorithms:
        raise LookupError(f"unknown evosax algorithm {name!r} (evosax {_version()} has: "
                          f"{', '.join(sorted(algorithms))})")  # fmt: skip
    return _adapter_class(name)


def _version() -> str:
    import evosax

    return getattr(evosax, "__version__", "?")


@struct.dataclass
class EvosaxState:
    algorithm: Any  # evosax's state (it minimizes -fitness)
    best_theta: Array  # f32[dim], best candidate ever evaluated
    best_fitness: Array  # f32[], its fitness (maximized)
    last_theta: Array  # f32[dim], best of the generation told last
    last_fitness: Array  # f32[]
    tells: Array  # i32[], generations told


def _strong(tree: Any) -> Any:
    # evosax's states hold Python scalars (weak-typed after jit); a checkpoint restores them
    # strongly typed, which would be a second compile. Fix the dtypes once.
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=jnp.asarray(x).dtype), tree)


def _minimized(fitness: Array) -> Array:
    """Sanitized maximized fitness -> what evosax minimizes; failures tie with the worst."""
    finite = jnp.isfinite(fitness)
    worst = jnp.min(jnp.where(finite, fitness, jnp.inf))
    worst = jnp.where(jnp.any(finite), worst, 0.0)
    return -jnp.where(finite, fitness, worst)


@dataclasses.dataclass(frozen=True)
class EvosaxStrategy(Strategy):
    """Base of the per-algorithm classes :func:`resolve` builds (see module docstring)."""

    pop_size: int = 20

    algorithm: ClassVar[str] = ""
    population_based: ClassVar[bool] = False
    #: Stein-variational: ``num_populations`` sub-populations of ``pop_size // num_populations``
    sub_populations: ClassVar[bool] = False
    #: structural fields handed to evosax's constructor
    constructor_fields: ClassVar[tuple[str, ...]] = ()
    #: Params fields that are evosax's own params
    evosax_fields: ClassVar[tuple[str, ...]] = ()
    optimizer_fields: ClassVar[tuple[str, ...]] = ()
    traced_std: ClassVar[bool] = False

    def __post_init__(self):
        super().__post_init__()
        if self.sub_populations and self.pop_size % self.num_populations:
            raise ValueError(f"pop_size ({self.pop_size}) must be a multiple of num_populations "
                             f"({self.num_populations})")  # fmt: skip
        try:
            _built(self)
        except AssertionError as e:  # evosax checks its structure with asserts
            raise ValueError(f"evosax {self.algorithm}: {e}") from None

    # -- evosax objects ---------------------------------------------------------
    def _algorithm(self, params: Any):
        """evosax's algorithm object, with this call's traced schedule and optimizer."""
        algo = copy.copy(_built(self)[0])
        if self.traced_std:
            algo.std_schedule = optax.constant_schedule(params.std)
        if self.optimizer_fields:
            factory = OPTIMIZERS[self.algorithm][0]
            algo.optimizer = factory(**{f: getattr(params, f) for f in self.optimizer_fields})
        if self.algorithm == "RandomSearch":  # its sampling_fn has no default: our initial box
            algo.sampling_fn = lambda key: self._sample(key, params, (self.dim,))
        return algo

    def _evosax_params(self, params: Any):
        defaults = _built(self)[1]
        return defaults.replace(**{
            f: jnp.asarray(getattr(params, f), jnp.asarray(getattr(defaults, f)).dtype) for f in self.evosax_fields
        })  # fmt: skip

    def _sample(self, key: Array, params: Any, shape: tuple[int, ...]) -> Array:
        return jax.random.uniform(key, shape, jnp.float32, params.init_min, params.init_max)

    # -- contract -------------------------------------------------------------
    def check_params(self, params: Any) -> None:
        if not np.all(np.asarray(params.init_min) < np.asarray(params.init_max)):
            raise ValueError(f"init_min ({params.init_min}) must be < init_max ({params.init_max})")

    def init(self, key: Array, params: Any) -> EvosaxState:
        k_sample, k_init = jax.random.split(key)
        algo, eparams = self._algorithm(params), self._evosax_params(params)
        if self.population_based:
            population = self._sample(k_sample, params, (self.pop_size, self.dim))
            # A placeholder of the right structure; the first tell builds the real one.
            astate = algo.init(k_init, population, jnp.zeros(self.pop_size, jnp.float32), eparams)
            start = population[0]
        else:
            shape = (self.num_populations, self.dim) if self.sub_populations else (self.dim,)
            mean = self._sample(k_sample, params, shape)
            astate = algo.init(k_init, mean, eparams)
            start = jnp.mean(mean.reshape(-1, self.dim), axis=0)
        minus_inf = jnp.array(-jnp.inf, jnp.float32)
        return _strong(EvosaxState(algorithm=astate, best_theta=start, best_fitness=minus_inf,
                                   last_theta=start, last_fitness=minus_inf, tells=jnp.array(0, jnp.int32)))  # fmt: skip

    def ask(self, key: Array, state: EvosaxState, params: Any) -> tuple[Array, EvosaxState]:
        """Returns f32[pop_size, dim]; the initial population first, for population-based ones."""
        algo, eparams = self._algorithm(params), self._evosax_params(params)

        def evosax_ask(astate):
            genomes, astate = algo.ask(key, astate, eparams)
            return jnp.asarray(genomes, jnp.float32), _strong(astate)

        if self.population_based:
            genomes, astate = jax.lax.cond(
                state.tells == 0, lambda a: (a.population.astype(jnp.float32), a), evosax_ask, state.algorithm
            )
        else:
            genomes, astate = evosax_ask(state.algorithm)
        return genomes, struct.replace(state, algorithm=astate)

    def tell(self, key, genomes, fitness, state: EvosaxState, params: Any, **feedback):
        del feedback
        fitness = sanitize_fitness(fitness)
        algo, eparams = self._algorithm(params), self._evosax_params(params)
        told = _minimized(fitness)

        def evosax_tell(astate):
            return _strong(algo.tell(key, genomes, told, astate, eparams)[0])

        if self.population_based:
            astate = jax.lax.cond(
                state.tells == 0,
                lambda a: _strong(algo.init(key, genomes, told, eparams)),
                evosax_tell,
                state.algorithm,
            )
        else:
            astate = evosax_tell(state.algorithm)
        best_theta, best_fitness = update_best(state.best_theta, state.best_fitness, genomes, fitness)
        i = jnp.argmax(fitness)
        state = EvosaxState(algorithm=astate, best_theta=best_theta, best_fitness=best_fitness,
                            last_theta=genomes[i], last_fitness=fitness[i], tells=state.tells + 1)  # fmt: skip
        finite = jnp.isfinite(fitness)
        metrics = {
            "best_fitness": best_fitness,
            "generation_best_fitness": fitness[i],
            "generation_mean_fitness": jnp.sum(jnp.where(finite, fitness, 0.0)) / jnp.maximum(jnp.sum(finite), 1),
        }
        center = self.center(state)
        if center is not None:
            metrics["center_norm"] = jnp.linalg.norm(center)
        return state, metrics

    def last_best(self, state: EvosaxState) -> tuple[Array, Array]:
        return state.last_theta, state.last_fitness

    def center(self, state: EvosaxState) -> Array | None:
        """evosax's mean, f32[dim], for distribution-based algorithms (not ``SV_*``: their
        sub-populations each have one)."""
        if self.population_based or self.sub_populations:
            return None
        return state.algorithm.mean


@functools.cache
def _built(strategy: EvosaxStrategy):
    """(evosax's algorithm object at this structure, its default params, concrete)."""
    with jax.ensure_compile_time_eval():
        algo = _construct(type(strategy), strategy.pop_size, strategy.dim,
                          {f: getattr(strategy, f) for f in strategy.constructor_fields})  # fmt: skip
        return algo, algo.default_params


def _construct(cls: type[EvosaxStrategy], pop_size: int, dim: int, structure: dict):
    alg = _registry()[cls.algorithm]
    kwargs = dict(structure)
    if cls.sub_populations:
        kwargs["population_size"] = pop_size // kwargs["num_populations"]
    else:
        kwargs["population_size"] = pop_size
    if cls.algorithm == "RandomSearch":  # replaced per call by EvosaxStrategy._algorithm
        kwargs["sampling_fn"] = functools.partial(jax.random.uniform, shape=(dim,))
    return alg(solution=jnp.zeros(dim, jnp.float32), **kwargs)


def _python_value(x: Any):
    x = jnp.asarray(x)
    if x.dtype == jnp.bool_:
        return bool(x)
    if jnp.issubdtype(x.dtype, jnp.integer):
        return int(x)
    return float(x)


@functools.cache
def _adapter_class(name: str) -> type[EvosaxStrategy]:
    from evosax.algorithms.population_based.base import PopulationBasedAlgorithm

    alg = _registry()[name]
    signature = inspect.signature(alg.__init__)
    sub_populations = "num_populations" in signature.parameters
    structure: list[tuple[str, type, Any]] = []
    for pname, p in signature.parameters.items():
        if pname in ("self", "population_size", "solution"):
            continue
        d = p.default
        if pname == "num_populations":
            structure.append((pname, int, 2))
        elif isinstance(d, (bool, int, float)) and not isinstance(d, type):
            structure.append((pname, type(d), d))
    probe_cls = type("_Probe", (), {"algorithm": name, "sub_populations": sub_populations})
    probe_structure = {n: d for n, _, d in structure}

    # Tunable numbers: evosax's scalar defaults that do not change with the structure.
    with jax.ensure_compile_time_eval():
        defaults = [_construct(probe_cls, pop * (2 if sub_populations else 1), dim, probe_structure).default_params
                    for pop, dim in _PROBES]  # fmt: skip
    params: list[tuple[str, type, Any]] = []
    for f in dataclasses.fields(defaults[0]):
        a, b = getattr(defaults[0], f.name), getattr(defaults[1], f.name)
        if not (_leafy(a) and _leafy(b)):
            continue
        va, vb = _python_value(a), _python_value(b)
        if va == vb:
            params.append((f.name, type(va), va))
    evosax_fields = tuple(n for n, _, _ in params)

    traced_std = False
    if "std_schedule" in signature.parameters:
        schedule = signature.parameters["std_schedule"].default
        s0, s1 = float(schedule(0)), float(schedule(10_000))
        if s0 == s1 and "std" not in evosax_fields:
            params.append(("std", float, s0))
            traced_std = True
    optimizer_fields: tuple[str, ...] = ()
    if "optimizer" in signature.parameters and name in OPTIMIZERS:
        numbers = OPTIMIZERS[name][1]
        params += [(k, float, v) for k, v in numbers.items()]
        optimizer_fields = tuple(numbers)
    params += [(k, float, v) for k, v in _OURS.items()]
    names = [n for n, _, _ in params]
    if len(set(names)) != len(names):  # pragma: no cover - an evosax field named like ours
        raise RuntimeError(f"evosax {name}: params fields clash: {names}")

    params_cls = _dataclass_type(f"{name}Params", params, struct.dataclass)
    strategy_cls = dataclasses.make_dataclass(
        _identifier(name),
        [(n, t, dataclasses.field(default=d)) for n, t, d in structure],
        bases=(EvosaxStrategy,),
        frozen=True,
        namespace={
            "name": f"evosax:{name}",
            "algorithm": name,
            "population_based": issubclass(alg, PopulationBasedAlgorithm),
            "sub_populations": sub_populations,
            "constructor_fields": tuple(n for n, _, _ in structure),
            "evosax_fields": evosax_fields,
            "optimizer_fields": optimizer_fields,
            "traced_std": traced_std,
            "Params": params_cls,
            "__doc__": f"evosax's {name} ({alg.__module__}) as a Strategy; see evojax_swarm.strategies.evosax_adapter.",
            "__module__": __name__,
        },
    )
    # ClassVars assigned through the namespace stay class attributes, not fields.
    return strategy_cls


def _leafy(x: Any) -> bool:
    if isinstance(x, (bool, int, float)):
        return True
    return hasattr(x, "dtype") and jnp.shape(x) == () and (
        jnp.issubdtype(x.dtype, jnp.number) or x.dtype == jnp.bool_)  # fmt: skip


def _identifier(name: str) -> str:
    return name if name.isidentifier() else "_" + name


def _dataclass_type(name: str, fields: list[tuple[str, type, Any]], decorator):
    namespace = {"__annotations__": {n: t for n, t, _ in fields}, "__module__": __name__}
    namespace.update({n: d for n, _, d in fields})
    return decorator(type(name, (), namespace))
