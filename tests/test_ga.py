"""Hand-computed checks of the truncation GA and the noise-resistant GA, on the jitted path.

Hand values are numpy; every strategy call goes through ``jax.jit`` with the
(static, hashable) strategy closed over, compiled once per strategy structure.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_swarm import struct
from evojax_swarm.strategies import make_strategy
from evojax_swarm.strategies.ga import GA, GAParams, decode_bits
from evojax_swarm.strategies.noise_resistant_ga import NoiseResistantGA


#: how many times each strategy's generation was traced (the no-recompile check)
TRACES: dict = {}


@functools.cache
def compiled(strategy):
    """``init(seed, params)`` and ``generation(seed, state, params, fitness)``, jitted once per strategy."""

    @jax.jit
    def init(seed, params):
        return strategy.init(jax.random.key(seed), params)

    @jax.jit
    def generation(seed, state, params, fitness):
        TRACES[strategy] = TRACES.get(strategy, 0) + 1
        k_ask, k_tell = jax.random.split(jax.random.key(seed))
        genomes, state = strategy.ask(k_ask, state, params)
        state, metrics = strategy.tell(k_tell, genomes, fitness, state, params)
        return genomes, state, metrics, strategy.best(state)

    return init, generation


def init(strategy, params, seed=0, **replace):
    state = compiled(strategy)[0](seed, params)
    return struct.replace(state, **replace) if replace else state


def one_generation(strategy, state, params, fitness, seed=0):
    """-> numpy ``genomes`` as asked, the new state, metrics and ``best(state)``."""
    fitness = np.asarray(fitness, np.float32)
    genomes, state, metrics, best = compiled(strategy)[1](seed, state, params, fitness)
    return np.asarray(genomes), state, metrics, best


def distinct_bits(n, length):
    """``uint8[n, length]``: row ``i`` is ``i + 1`` in binary (all rows distinct and non-zero)."""
    rows = np.arange(1, n + 1)[:, None] >> np.arange(length - 1, -1, -1)[None, :]
    return (rows & 1).astype(np.uint8)


def hand_decode(bits, n_bits, lo, hi):
    """Plain binary, MSB first, in float64: k -> lo + (hi - lo) k / (2**n_bits - 1)."""
    bits = np.asarray(bits).reshape(*np.shape(bits)[:-1], -1, n_bits)
    k = bits @ (2 ** np.arange(n_bits - 1, -1, -1))
    return lo + (hi - lo) * k / (2**n_bits - 1)


# The GAs most tests share, each compiled once: mu = 6, lambda = 2; BINARY has seed
# 002's genome of 18 genes of 8 bits (L = 144), REAL enough genes for statistics.
BINARY = GA(dim=18, pop_size=6, n_parents=2, bits=8)
REAL = GA(dim=2000, pop_size=6, n_parents=2, encoding="real")


# -- GA ------------------------------------------------------------------------


@pytest.mark.parametrize("encoding", ["binary", "real"])
def test_truncation_gives_each_of_lambda_parents_mu_over_lambda_copies(encoding):
    ga = BINARY if encoding == "binary" else REAL
    params = GAParams(mutation_rate=0.0)
    if encoding == "binary":
        population = distinct_bits(6, ga.genome_dim)
    else:
        population = np.linspace(-9.0, 9.0, 6 * 2000, dtype=np.float32).reshape(6, 2000)
    state = init(ga, params, population=population)
    # Row 1 is best; rows 3 and 5 tie for second and the lower row wins the tie.
    fitness = [1.0, 5.0, 3.0, 4.0, 0.0, 4.0]
    _, state, metrics, (theta, best_fitness) = one_generation(ga, state, params, fitness)
    expected = population[[1, 1, 1, 3, 3, 3]]
    np.testing.assert_array_equal(state.population, expected)
    assert state.population.dtype == population.dtype
    assert int(state.generation) == 1
    assert float(best_fitness) == 5.0
    hand_theta = hand_decode(population[1], 8, -10.0, 10.0) if encoding == "binary" else population[1]
    np.testing.assert_allclose(theta, hand_theta, rtol=1e-6)
    assert float(metrics["fitness_max"]) == 5.0
    assert float(metrics["fitness_mean"]) == pytest.approx(17.0 / 6.0)


def test_mu_must_be_divisible_by_lambda():
    with pytest.raises(ValueError, match="divisible"):
        GA(dim=3, pop_size=10, n_parents=3)
    with pytest.raises(ValueError, match="elitism"):
        GA(dim=3, pop_size=10, n_parents=2, elitism=3)
    with pytest.raises(ValueError, match="encoding"):
        GA(dim=3, encoding="gray")
    default = make_strategy("ga", dim=3)  # the seeds' settings: mu = 100, lambda = 20, 10 bits
    assert (default.pop_size, default.n_parents, default.offspring_per_parent) == (100, 20, 5)
    assert default.genome_dim == 30 and default.elitism == 0 and default.crossover == "none"


@pytest.mark.parametrize(
    "rate, bit_mutation, expected",
    [(0.03, "flip", 0.03), (2 / 144, "flip", 2 / 144), (0.03, "resample", 0.015)],
)
def test_measured_bit_flip_rate_matches_setting(rate, bit_mutation, expected):
    # Equal fitness: the stable order keeps rows 0, 1 as parents, so child r descends
    # from row r // 3. Forty generations give 40 * 6 * 144 = 34560 bits.
    ga = struct.replace(BINARY, bit_mutation=bit_mutation)
    params = GAParams(mutation_rate=rate)
    state = init(ga, params)
    flips = n_bits = 0
    for seed in range(40):
        genomes, state, _, _ = one_generation(ga, state, params, np.zeros(6), seed=seed)
        children = np.asarray(state.population)
        flips += int(np.sum(genomes[np.arange(6) // 3] != children))
        n_bits += children.size
    sd = math.sqrt(n_bits * expected * (1 - expected))
    assert abs(flips - n_bits * expected) < 4 * sd, (flips, n_bits * expected, sd)
    assert set(np.unique(children)) <= {0, 1}


def test_real_mutation_rate_sigma_and_bounds():
    params = GAParams(mutation_rate=0.2, sigma=0.5)
    # Genes at 0 are 20 sigma from the bounds, so clipping does not bias sigma; genes
    # at 9.9 show that mutants never leave [lo, hi] = [-10, 10].
    population = np.zeros((6, 2000), np.float32)
    population[:, :100] = 9.9
    genomes, state, _, _ = one_generation(REAL, init(REAL, params, population=population), params, np.zeros(6))
    children = np.asarray(state.population)
    moved = children != genomes[np.arange(6) // 3]
    sd = math.sqrt(moved.size * 0.2 * 0.8)
    assert abs(moved.sum() - moved.size * 0.2) < 4 * sd
    steps = (children - genomes[np.arange(6) // 3])[:, 100:][moved[:, 100:]]
    assert np.std(steps) == pytest.approx(0.5, rel=0.06)  # ~2300 steps: 4 standard errors
    assert children.max() <= 10.0 and children.min() >= -10.0
    assert np.any(children[:, :100] == 10.0)  # some did hit the bound


def test_binary_decode_hand_values():
    # bits=4 on [-10, 10]: k -> -10 + 20 k / 15, most significant bit first.
    bits = np.asarray(
        [
            [0, 0, 0, 0, 1, 1, 1, 1],  # k = 0, 15
            [1, 0, 0, 0, 0, 0, 0, 1],  # k = 8, 1
            [0, 1, 1, 0, 1, 0, 1, 0],  # k = 6, 10
        ],
        np.uint8,
    )
    thetas = np.asarray(jax.jit(GA(dim=2, pop_size=3, n_parents=1, bits=4).decode)(bits))
    expected = -10.0 + 20.0 * np.asarray([[0, 15], [8, 1], [6, 10]]) / 15.0
    np.testing.assert_allclose(thetas, expected, rtol=1e-6, atol=1e-6)
    assert thetas.dtype == np.float32 and thetas.shape == (3, 2)
    assert thetas[0, 0] == -10.0 and thetas[0, 1] == 10.0  # both ends exact
    # Seed 001's 10-bit code: genes 0000000000 -> -10, 1000000000 -> -10 + 20 * 512/1023,
    # 1111111111 -> exactly 10.
    ten = np.zeros((1, 30), np.uint8)
    ten[0, 10] = 1
    ten[0, 20:] = 1
    thetas = np.asarray(jax.jit(lambda b: decode_bits(b, 10, -10.0, 10.0))(ten))
    np.testing.assert_allclose(thetas, [[-10.0, -10.0 + 20.0 * 512 / 1023, 10.0]], rtol=1e-6)
    assert thetas[0, 0] == -10.0 and thetas[0, 2] == 10.0


def test_elitism_keeps_best_unchanged():
    # lambda = 3 parents, 2 offspring each; the 2 best keep one unmutated copy, the third does not.
    ga = GA(dim=2, pop_size=6, n_parents=3, bits=4, elitism=2)
    params = GAParams(mutation_rate=1.0)  # every bit of a mutant flips: mutants are visible
    state = init(ga, params, population=distinct_bits(6, 8))
    fitness = [0.0, 1.0, 9.0, 2.0, 7.0, 3.0]  # parents, best first: rows 2, 4, 5
    genomes, state, _, _ = one_generation(ga, state, params, fitness)
    p = genomes[[2, 4, 5]]
    expected = np.stack([p[0], 1 - p[0], p[1], 1 - p[1], 1 - p[2], 1 - p[2]])
    np.testing.assert_array_equal(state.population, expected)


def test_non_finite_fitness_never_becomes_best():
    params = GAParams(mutation_rate=0.0)
    state = init(BINARY, params, population=distinct_bits(6, 144))
    fitness = [np.nan, np.inf, -np.inf, 1.0, 2.0, np.nan]
    genomes, state, metrics, (theta, best_fitness) = one_generation(BINARY, state, params, fitness)
    assert float(best_fitness) == 2.0
    np.testing.assert_allclose(theta, hand_decode(genomes[4], 8, -10.0, 10.0), rtol=1e-6)
    # The parents are the two finite rows, never +inf (sanitized to -inf) nor NaN.
    np.testing.assert_array_equal(state.population, genomes[[4, 4, 4, 3, 3, 3]])
    assert int(metrics["n_nonfinite"]) == 4  # NaN, +inf, -inf, NaN
    assert float(metrics["fitness_mean"]) == 1.5
    # A generation of nothing but failures keeps the best and a valid population.
    _, state, metrics, (_, best_fitness) = one_generation(BINARY, state, params, np.full(6, np.nan), seed=1)
    assert float(best_fitness) == 2.0
    assert set(np.unique(state.population)) <= {0, 1}
    assert not any(np.isnan(float(v)) for v in metrics.values())
    # From scratch, an all-NaN first generation leaves the best at -inf.
    _, _, _, (_, best_fitness) = one_generation(BINARY, init(BINARY, params, seed=5), params, np.full(6, np.nan))
    assert float(best_fitness) == -np.inf


@pytest.mark.parametrize("kind", ["one_point", "uniform"])
def test_crossover_mixes_two_parents(kind):
    ga = GA(dim=10, pop_size=200, n_parents=2, bits=4, crossover=kind)
    params = GAParams(mutation_rate=0.0, crossover_rate=1.0)
    population = np.zeros((200, 40), np.uint8)
    population[1] = 1
    fitness = np.zeros(200)
    fitness[:2] = [2.0, 1.0]  # parents: all zeros (offspring rows 0-99), all ones (100-199)
    _, state, _, _ = one_generation(ga, init(ga, params, population=population), params, fitness)
    children = np.asarray(state.population)
    if kind == "one_point":
        # Each child is parent[:c] + mate[c:], 1 <= c <= 39: one switch, starting from its parent's bit.
        assert np.all(np.sum(children[:, 1:] != children[:, :-1], axis=1) == 1)
        np.testing.assert_array_equal(children[:100, 0], 0)
        np.testing.assert_array_equal(children[100:, 0], 1)
    else:
        assert abs(children.mean() - 0.5) < 4 * math.sqrt(0.25 / children.size)


# -- noise-resistant GA ----------------------------------------------------------

NR_TINY = NoiseResistantGA(dim=2, pop_size=4, n_parents=2, bits=4)


def test_noise_resistant_ask_returns_offspring_then_members():
    assert NR_TINY.evals_per_generation == 8
    params = NR_TINY.default_params()
    state = init(NR_TINY, params)
    genomes, state, _, _ = one_generation(NR_TINY, state, params, np.arange(8.0))
    assert genomes.shape == (8, 8) and genomes.dtype == np.uint8
    genomes, new_state, _, _ = one_generation(NR_TINY, state, params, np.arange(8.0), seed=1)
    np.testing.assert_array_equal(genomes[:4], state.offspring)
    np.testing.assert_array_equal(genomes[4:], state.members)


@pytest.mark.parametrize("aggregate", ["mean", "min"])
def test_noise_resistant_aggregate_is_hand_mean_or_min_of_samples(aggregate):
    nr = struct.replace(NR_TINY, aggregate=aggregate)
    params = GAParams(mutation_rate=0.5)
    # Generation 1: offspring row 0 scores 10 and becomes the best member. Then it is
    # re-sampled at 6, 11, 4 while every other member samples 0 and every offspring -100.
    samples = [10.0, 6.0, 11.0, 4.0]
    first = np.zeros(8)
    first[0] = samples[0]
    genomes, state, _, _ = one_generation(nr, init(nr, params), params, first)
    survivor = genomes[0]
    for generation, sample in enumerate(samples[1:], start=1):
        fitness = np.asarray([-100.0] * 4 + [sample, 0.0, 0.0, 0.0])
        genomes, state, metrics, (theta, fit) = one_generation(nr, state, params, fitness, seed=generation)
        np.testing.assert_array_equal(genomes[4], survivor)  # re-evaluated as a member
        seen = samples[: generation + 1]
        hand = sum(seen) / len(seen) if aggregate == "mean" else min(seen)
        np.testing.assert_array_equal(state.members[0], survivor)
        assert int(state.evaluations[0]) == len(seen)
        assert float(state.fitness_sum[0]) == sum(seen)
        assert float(state.fitness_min[0]) == min(seen)
        assert float(fit) == pytest.approx(hand)
        assert float(metrics["best_fitness"]) == pytest.approx(hand)
        np.testing.assert_allclose(theta, hand_decode(survivor, 4, -10.0, 10.0), rtol=1e-6)
    assert float(fit) == pytest.approx(31.0 / 4.0 if aggregate == "mean" else 4.0)


def test_noise_resistant_non_finite_sample_kills_member():
    params = GAParams(mutation_rate=0.0)
    _, state, _, _ = one_generation(NR_TINY, init(NR_TINY, params), params, np.arange(8.0))
    best_genome = np.asarray(state.members[0])  # the member that sampled 7
    # The best member's re-evaluation fails (NaN); a lucky +inf offspring is worthless too.
    fitness = np.asarray([np.inf, 0.0, 0.0, 0.0, np.nan, 1.0, 1.0, 1.0])
    _, state, _, (_, fit) = one_generation(NR_TINY, state, params, fitness, seed=1)
    assert np.isfinite(float(fit))
    twice = np.asarray(state.evaluations) == 2
    assert not any(np.array_equal(m, best_genome) for m in np.asarray(state.members)[twice])
    assert np.all(np.isfinite(state.fitness_sum)) and np.all(np.isfinite(state.fitness_min))


# -- compiled once ----------------------------------------------------------------


def test_generation_compiles_once_per_structure():
    # Other tests ran these structures with several params, states and seeds, and so
    # does this loop (enough on its own when run alone): each traced ask/tell once.
    for seed in range(3):
        params = GAParams(mutation_rate=0.01 * seed, sigma=1.0 + seed)
        for strategy in (BINARY, REAL, NR_TINY):
            fitness = np.zeros(strategy.evals_per_generation)
            one_generation(strategy, init(strategy, params, seed=seed), params, fitness, seed=seed)
    assert TRACES[BINARY] == TRACES[REAL] == TRACES[NR_TINY] == 1


def test_bernoulli_hits_is_jax_bernoulli_and_skips_nothing_it_should_not():
    """Same mask as ``jax.random.bernoulli`` at every rate, jitted and vmapped over the rate;
    at rate 1 the skipped draw is all-true anyway (a uniform draw lies in [0, 1))."""
    from evojax_swarm.strategies.ga import bernoulli_hits

    key = jax.random.key(3)
    shape = (64, 33)
    rates = jnp.array([0.0, 0.03, 0.5, 1.0], jnp.float32)
    ours = jax.jit(jax.vmap(lambda r: bernoulli_hits(key, r, shape)))(rates)
    ref = jax.vmap(lambda r: jax.random.bernoulli(key, r, shape))(rates)
    np.testing.assert_array_equal(np.asarray(ours), np.asarray(ref))
    for r in rates:
        one = jax.jit(bernoulli_hits, static_argnums=2)(key, r, shape)
        np.testing.assert_array_equal(np.asarray(one), np.asarray(jax.random.bernoulli(key, r, shape)))
    assert bool(jnp.all(ours[-1])) and not bool(jnp.any(ours[0]))
