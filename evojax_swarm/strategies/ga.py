"""Generational truncation GA of the swarm-bot papers.

Baldassarre, Trianni, Bonani, Mondada, Dorigo & Nolfi 2006, "Self-organized
coordinated motion in groups of physically connected robots", IEEE TSMC-B,
§II-C: 100 random genotypes, every weight a 10-bit binary code mapped onto
[-10, 10]; the 20 best genotypes each produce 5 offspring; per-bit mutation 3%;
no crossover. Trianni, Nolfi & Dorigo 2006, "Hole avoidance": the same with
``mu = 100``, ``lambda = 20``, 8 bits per gene, per-bit flip probability ``2/L``
and explicitly no elitism.

The algorithm, one generation::

    order    = stable argsort of -fitness           (ties: lower row first)
    parents  = genomes[order[:n_parents]]           (truncation selection)
    offspring[p * k + j] = mutate(crossover(parents[p]))   j < k = mu / lambda

Binary genotypes are ``uint8[pop, dim * bits]`` bit strings, gene ``i`` in bits
``[i * bits, (i + 1) * bits)``, plain binary, most significant bit first: the
integer ``k`` in ``0 .. 2**bits - 1`` decodes to ``lo + (hi - lo) k / (2**bits - 1)``,
so all zeros is ``lo`` and all ones is ``hi``. Real genotypes are ``f32[pop, dim]``
in ``[lo, hi]`` with Gaussian mutation.

Seed 001 words its mutation as "replacing a bit with a new randomly generated
value": half of those replacements leave the bit as it was, so its effective flip
probability is half the rate. ``bit_mutation="resample"`` reproduces that wording;
the default ``"flip"`` is seed 002's.

Elitism (off by default, as in both papers): the first offspring of each of the
``elitism`` best parents is that parent unchanged, so every parent still has
``mu / lambda`` descendants. Crossover (off by default): with probability
``crossover_rate`` an offspring mixes its parent with a different, uniformly
drawn parent (uniform or one-point, over bits for binary genomes).

The operators are module functions and :class:`GeneticStrategy` holds the shared
structure, so that :mod:`noise_resistant_ga` reuses them unchanged.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from evojax_swarm import struct
from evojax_swarm.ranges import Range, Rule
from evojax_swarm.strategies.base import Strategy, register_strategy, sanitize_fitness, update_best

Array = jax.Array

__all__ = [
    "GA",
    "GAParams",
    "GAState",
    "GeneticStrategy",
    "bernoulli_hits",
    "decode_bits",
    "mutate_bits",
    "mutate_real",
    "crossover",
    "truncation_order",
    "fitness_summary",
]

ENCODINGS = ("binary", "real")
CROSSOVERS = ("none", "uniform", "one_point")
BIT_MUTATIONS = ("flip", "resample")
#: f32 has a 24-bit significand: with more bits neighbouring codes decode alike.
MAX_BITS = 24


# -- operators -----------------------------------------------------------------


def decode_bits(bits: Array, n_bits: int, lo: float, hi: float) -> Array:
    """Plain binary, MSB first: ``uint8[..., dim * n_bits] -> f32[..., dim]``.

    Integer ``k`` maps to ``lo + (hi - lo) k / (2**n_bits - 1)``: all zeros is ``lo``,
    all ones is ``hi``, both exactly.
    """
    genes = bits.reshape(*bits.shape[:-1], bits.shape[-1] // n_bits, n_bits).astype(jnp.int32)
    place_values = jnp.left_shift(1, jnp.arange(n_bits - 1, -1, -1, dtype=jnp.int32))
    k = jnp.sum(genes * place_values, axis=-1)
    k_max = 2**n_bits - 1
    step = jnp.float32((hi - lo) / k_max)
    # Count from the nearer end: ``k * step`` rounds, so ``lo + k_max * step`` can miss
    # ``hi`` by an ulp either way, while ``hi - 0 * step`` cannot. (A select on
    # ``k == k_max`` is not enough: XLA's fast-math folds it away.)
    from_lo = jnp.float32(lo) + k.astype(jnp.float32) * step
    from_hi = jnp.float32(hi) - (k_max - k).astype(jnp.float32) * step
    return jnp.where(2 * k <= k_max, from_lo, from_hi)


def bernoulli_hits(key: Array, rate: Array, shape: tuple[int, ...]) -> Array:
    """``jax.random.bernoulli(key, rate, shape)``, without its draw where ``rate >= 1``.

    A uniform draw lies in ``[0, 1)``, so at ``rate >= 1`` every locus is hit whatever
    the key: the skipped draw changes neither the result nor the random stream. It
    saves a Threefry pass of ``prod(shape)`` words when every gene mutates (the Simple
    GA of Such et al. 2017, evosax's ``SimpleGA``). Under ``vmap`` over ``rate`` the
    ``cond`` is a select and both sides are computed.
    """
    return jax.lax.cond(
        rate >= 1,
        lambda: jnp.ones(shape, jnp.bool_),
        lambda: jax.random.bernoulli(key, rate, shape),
    )


def mutate_bits(key: Array, bits: Array, rate: Array, resample: bool = False) -> Array:
    """Each bit of ``uint8[n, L]`` mutated with probability ``rate``.

    ``resample=False`` flips it; ``resample=True`` draws it anew (flips half as often).
    """
    if resample:
        k_where, k_value = jax.random.split(key)
        hit = bernoulli_hits(k_where, rate, bits.shape)
        fresh = jax.random.bernoulli(k_value, 0.5, bits.shape).astype(bits.dtype)
        return jnp.where(hit, fresh, bits)
    hit = bernoulli_hits(key, rate, bits.shape)
    return bits ^ hit.astype(bits.dtype)


def mutate_real(key: Array, genes: Array, rate: Array, sigma: Array, lo: float, hi: float) -> Array:
    """Each gene of ``f32[n, dim]`` perturbed by ``N(0, sigma^2)`` with probability ``rate``, clipped."""
    k_where, k_noise = jax.random.split(key)
    hit = bernoulli_hits(k_where, rate, genes.shape)
    noise = sigma * jax.random.normal(k_noise, genes.shape, genes.dtype)
    return jnp.clip(genes + jnp.where(hit, noise, 0.0), lo, hi)


def crossover(key: Array, genomes: Array, mates: Array, rate: Array, kind: str) -> Array:
    """Recombine each row of ``genomes [n, L]`` with the same row of ``mates`` (prob. ``rate``).

    ``uniform``: each locus from either with probability 1/2. ``one_point``: a cut
    ``c`` uniform in ``1 .. L-1``; loci before it from the genome, the rest from the mate.
    """
    if kind == "none":
        return genomes
    n, length = genomes.shape
    k_do, k_mask = jax.random.split(key)
    do = jax.random.bernoulli(k_do, rate, (n, 1))
    if kind == "uniform":
        from_mate = jax.random.bernoulli(k_mask, 0.5, (n, length))
    elif kind == "one_point":
        cut = jax.random.randint(k_mask, (n, 1), 1, max(length, 2))
        from_mate = jnp.arange(length)[None, :] >= cut
    else:
        raise ValueError(f"crossover must be one of {CROSSOVERS}, got {kind!r}")
    return jnp.where(do & from_mate, mates, genomes)


def truncation_order(fitness: Array) -> Array:
    """Rows from best to worst; ties go to the lower row (stable sort), so selection is deterministic.

    ``fitness`` must be sanitized: ``-inf`` rows come last.
    """
    return jnp.argsort(-fitness, stable=True)


def fitness_summary(fitness: Array) -> dict[str, Array]:
    """Scalars over one generation's sanitized samples; non-finite ones are counted, not averaged."""
    finite = jnp.isfinite(fitness)
    n_finite = jnp.sum(finite)
    mean = jnp.sum(jnp.where(finite, fitness, 0.0)) / jnp.maximum(n_finite, 1)
    return {
        "fitness_max": jnp.max(fitness),
        "fitness_mean": jnp.where(n_finite > 0, mean, -jnp.inf),
        "n_nonfinite": fitness.shape[0] - n_finite,
    }


# -- shared structure -----------------------------------------------------------


@struct.dataclass
class GAParams:
    """Tunable numbers of the GA family.

    ``mutation_rate``: per-locus probability, a bit (binary) or a gene (real).
    Seed 001 uses 0.03; seed 002 uses ``2 / L`` (``L = dim * bits``), set by its scenario.
    ``sigma``: standard deviation of Gaussian mutation (real encoding only), in gene
    units; 1.0 is 5% of the default range [-10, 10].
    ``crossover_rate``: probability that an offspring is a recombinant (only read when
    ``crossover != "none"``; 0.8 is the usual textbook value).

    Leaves are plain numbers, so a sweep is a ``vmap`` over a batched ``GAParams``.
    """

    mutation_rate: float = 0.03
    sigma: float = 1.0
    crossover_rate: float = 0.8


@dataclasses.dataclass(frozen=True)
class GeneticStrategy(Strategy):
    """Structure shared by :class:`GA` and the noise-resistant GA (not registered itself).

    ``pop_size`` is ``mu``; ``n_parents`` is ``lambda`` and must divide ``mu``.
    """

    pop_size: int = 100
    n_parents: int = 20
    encoding: str = "binary"
    bits: int = 10
    lo: float = -10.0
    hi: float = 10.0
    crossover: str = "none"
    bit_mutation: str = "flip"

    Params = GAParams
    ranges = {
        "n_parents": Range(lo=1), "bits": Range(lo=1, hi=MAX_BITS), "lo": Range(), "hi": Range(),
        "mutation_rate": Range(lo=0, hi=1), "sigma": Range(lo=0), "crossover_rate": Range(lo=0, hi=1),
    }  # fmt: skip
    rules = (
        Rule(("lo", "hi"), lambda lo, hi: lo < hi, "lo < hi"),
        Rule(("n_parents", "pop_size"), lambda n, pop: n <= pop, "n_parents <= pop_size"),
        Rule(("pop_size", "n_parents"), lambda pop, n: pop % n == 0, "n_parents divides pop_size"),
    )

    def __post_init__(self):
        super().__post_init__()
        if self.encoding not in ENCODINGS:
            raise ValueError(f"encoding must be one of {ENCODINGS}, got {self.encoding!r}")
        if self.encoding == "binary" and not 1 <= self.bits <= MAX_BITS:
            raise ValueError(f"bits must be in 1..{MAX_BITS}, got {self.bits}")
        if not self.lo < self.hi:
            raise ValueError(f"need lo < hi, got lo={self.lo}, hi={self.hi}")
        if not 1 <= self.n_parents <= self.pop_size:
            raise ValueError(f"n_parents (lambda) must be in 1..pop_size={self.pop_size}, got {self.n_parents}")
        if self.pop_size % self.n_parents:
            raise ValueError(
                f"pop_size (mu={self.pop_size}) must be divisible by n_parents (lambda={self.n_parents}): "
                f"each parent produces mu/lambda offspring"
            )
        if self.crossover not in CROSSOVERS:
            raise ValueError(f"crossover must be one of {CROSSOVERS}, got {self.crossover!r}")
        if self.bit_mutation not in BIT_MUTATIONS:
            raise ValueError(f"bit_mutation must be one of {BIT_MUTATIONS}, got {self.bit_mutation!r}")

    @property
    def offspring_per_parent(self) -> int:
        return self.pop_size // self.n_parents

    @property
    def genome_dim(self) -> int:
        """Length of one genotype: ``dim * bits`` bits, or ``dim`` reals."""
        return self.dim * self.bits if self.encoding == "binary" else self.dim

    def decode(self, genomes: Array) -> Array:
        """``uint8[..., dim * bits]`` or ``f32[..., dim]`` -> ``f32[..., dim]``."""
        if self.encoding == "binary":
            return decode_bits(genomes, self.bits, self.lo, self.hi)
        return jnp.asarray(genomes, jnp.float32)

    def random_genomes(self, key: Array, n: int) -> Array:
        """Uniform initial genotypes: fair random bits, or uniform reals in ``[lo, hi]``."""
        if self.encoding == "binary":
            return jax.random.bernoulli(key, 0.5, (n, self.genome_dim)).astype(jnp.uint8)
        return jax.random.uniform(key, (n, self.dim), jnp.float32, self.lo, self.hi)

    def mutate(self, key: Array, genomes: Array, params: GAParams) -> Array:
        if self.encoding == "binary":
            return mutate_bits(key, genomes, params.mutation_rate, self.bit_mutation == "resample")
        return mutate_real(key, genomes, params.mutation_rate, params.sigma, self.lo, self.hi)

    def breed(self, key: Array, parents: Array, params: GAParams, n_elites: int = 0) -> Array:
        """``parents [n_parents, L]`` (best first) -> ``pop_size`` offspring ``[pop_size, L]``.

        Row ``p * k + j`` descends from parent ``p`` (``k = mu / lambda``); row ``p * k``
        is parent ``p`` unchanged for ``p < n_elites``.
        """
        k = self.offspring_per_parent
        parent_of = jnp.repeat(jnp.arange(self.n_parents), k)  # [pop_size]
        children = parents[parent_of]
        k_mutate = key
        if self.crossover != "none":
            k_mutate, k_mate, k_cross = jax.random.split(key, 3)
            # A mate other than the parent itself (when there is one): crossing with
            # oneself is a wasted recombination.
            shift = jax.random.randint(k_mate, (self.pop_size,), 1, max(self.n_parents, 2))
            mate_of = (parent_of + shift) % self.n_parents
            children = crossover(k_cross, children, parents[mate_of], params.crossover_rate, self.crossover)
        children = self.mutate(k_mutate, children, params)
        if n_elites:
            row = jnp.arange(self.pop_size)
            elite = (row % k == 0) & (parent_of < n_elites)
            children = jnp.where(elite[:, None], parents[parent_of], children)
        return children


# -- the generational GA --------------------------------------------------------


@struct.dataclass
class GAState:
    """``population [pop_size, genome_dim]``: what the next ``ask`` returns.
    ``best_theta f32[dim]`` / ``best_fitness f32``: best sample ever seen (init ``-inf``).
    ``last_theta`` / ``last_fitness``: the best of the generation told last (the
    swarm-bot papers post-evaluate "the best individual of the last generation").
    """

    population: Array
    generation: Array
    best_theta: Array
    best_fitness: Array
    last_theta: Array
    last_fitness: Array


@register_strategy("ga")
@dataclasses.dataclass(frozen=True)
class GA(GeneticStrategy):
    """Generational (mu, lambda) truncation GA; ``elitism`` best parents survive unchanged."""

    elitism: int = 0

    ranges = {"elitism": Range(lo=0)}
    rules = (Rule(("elitism", "n_parents"), lambda e, n: e <= n, "elitism <= n_parents"),)

    def __post_init__(self):
        super().__post_init__()
        if not 0 <= self.elitism <= self.n_parents:
            raise ValueError(f"elitism must be in 0..n_parents={self.n_parents}, got {self.elitism}")

    def init(self, key: Array, params: GAParams) -> GAState:
        return GAState(
            population=self.random_genomes(key, self.pop_size),
            generation=jnp.zeros((), jnp.int32),
            best_theta=jnp.zeros((self.dim,), jnp.float32),
            best_fitness=jnp.full((), -jnp.inf, jnp.float32),
            last_theta=jnp.zeros((self.dim,), jnp.float32),
            last_fitness=jnp.full((), -jnp.inf, jnp.float32),
        )

    def last_best(self, state: GAState) -> tuple[Array, Array]:
        return state.last_theta, state.last_fitness

    def ask(self, key: Array, state: GAState, params: GAParams) -> tuple[Array, GAState]:
        # The population was bred in the previous tell; nothing random is left to do.
        return state.population, state

    def tell(self, key: Array, genomes: Array, fitness: Array, state: GAState, params: GAParams, **feedback):
        """``genomes [pop_size, genome_dim]``, ``fitness f32[pop_size]`` -> (state, metrics)."""
        fitness = sanitize_fitness(fitness)
        best_theta, best_fitness = update_best(state.best_theta, state.best_fitness, self.decode(genomes), fitness)
        order = truncation_order(fitness)
        parents = genomes[order[: self.n_parents]]
        population = self.breed(key, parents, params, self.elitism)
        state = GAState(
            population=population,
            generation=state.generation + 1,
            best_theta=best_theta,
            best_fitness=best_fitness,
            last_theta=self.decode(genomes[order[:1]])[0],
            last_fitness=fitness[order[0]],
        )
        return state, {**fitness_summary(fitness), "best_fitness": best_fitness}
