"""Noise-resistant GA: survivors are re-evaluated and judged on all their samples.

Pugh, Zhang & Martinoli 2005, "Particle swarm optimization for unsupervised robotic
learning" (noise-resistant GA and PSO), as summarized in seed 000 (lecture W6,
"Noise-Resistant GA and PSO"): good candidates survive over generations; every
generation each survivor is evaluated again and its fitness is the aggregate
(``mean``, or the pessimistic ``min``) of *all* its noisy evaluations, so a lucky
sample is diluted and "lucky" candidates are eliminated quickly while robust
ones accumulate evidence. Fair test at equal budget: ``ask`` returns ``2 mu`` rows,
so this strategy runs half as many generations as :class:`~.ga.GA`.

One generation (``mu = pop_size``, ``lambda = n_parents``)::

    ask:   rows [offspring (mu) ; members (mu)]               -> 2 mu evaluations
    tell:  members fold their new sample into (sum, count, min)
           offspring get their first sample
           members <- the mu best of members + offspring by aggregated fitness
           offspring <- mu/lambda mutants of each of the lambda best members

Variation (encoding, mutation, optional crossover) is exactly :class:`~.ga.GA`'s,
imported from :mod:`.ga`. There is no ``elitism`` option: members survive as long
as their aggregate earns it. :meth:`best` is the member with the highest
aggregated fitness, never the best noisy sample.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from evojax_swarm import struct
from evojax_swarm.strategies.base import register_strategy, sanitize_fitness
from evojax_swarm.strategies.ga import GAParams, GeneticStrategy, fitness_summary, truncation_order

Array = jax.Array

__all__ = ["NoiseResistantGA", "NoiseResistantGAState", "aggregate_fitness"]

AGGREGATES = ("mean", "min")


def aggregate_fitness(fitness_sum: Array, fitness_min: Array, evaluations: Array, how: str) -> Array:
    """Aggregate over all evaluations: ``f32[n]``; never-evaluated rows are ``-inf``."""
    if how == "mean":
        value = fitness_sum / jnp.maximum(evaluations, 1).astype(jnp.float32)
    elif how == "min":
        value = fitness_min
    else:
        raise ValueError(f"aggregate must be one of {AGGREGATES}, got {how!r}")
    return jnp.where(evaluations > 0, value, -jnp.inf)


@struct.dataclass
class NoiseResistantGAState:
    """``members [mu, genome_dim]``: the survivors, best first after each ``tell``;
    ``fitness_sum f32[mu]``, ``fitness_min f32[mu]`` (``+inf`` before any sample),
    ``evaluations i32[mu]``: running statistics of every member's samples;
    ``offspring [mu, genome_dim]``: awaiting their first evaluation.

    Samples are sanitized before they are folded in, so a single non-finite one
    makes a member's sum and min ``-inf`` for good.
    """

    members: Array
    fitness_sum: Array
    fitness_min: Array
    evaluations: Array
    offspring: Array
    generation: Array


@register_strategy("noise_resistant_ga")
@dataclasses.dataclass(frozen=True)
class NoiseResistantGA(GeneticStrategy):
    """(mu + mu) GA whose members are re-evaluated every generation (Pugh et al. 2005)."""

    aggregate: str = "mean"

    def __post_init__(self):
        super().__post_init__()
        if self.aggregate not in AGGREGATES:
            raise ValueError(f"aggregate must be one of {AGGREGATES}, got {self.aggregate!r}")

    @property
    def evals_per_generation(self) -> int:
        return 2 * self.pop_size

    def init(self, key: Array, params: GAParams) -> NoiseResistantGAState:
        k_members, k_offspring = jax.random.split(key)
        mu = self.pop_size
        return NoiseResistantGAState(
            members=self.random_genomes(k_members, mu),
            fitness_sum=jnp.zeros((mu,), jnp.float32),
            fitness_min=jnp.full((mu,), jnp.inf, jnp.float32),
            evaluations=jnp.zeros((mu,), jnp.int32),
            offspring=self.random_genomes(k_offspring, mu),
            generation=jnp.zeros((), jnp.int32),
        )

    def ask(self, key: Array, state: NoiseResistantGAState, params: GAParams):
        """-> ``genomes [2 mu, genome_dim]``: offspring rows ``[:mu]``, members ``[mu:]``."""
        return jnp.concatenate([state.offspring, state.members], axis=0), state

    def tell(
        self, key: Array, genomes: Array, fitness: Array, state: NoiseResistantGAState, params: GAParams, **feedback
    ):
        """``genomes [2 mu, genome_dim]`` as ``ask`` returned them, ``fitness f32[2 mu]``."""
        mu = self.pop_size
        fitness = sanitize_fitness(fitness)
        offspring_fitness, member_fitness = fitness[:mu], fitness[mu:]

        # Pool = members (with the new sample folded in) then offspring: members first,
        # so that at equal aggregate the candidate backed by more evaluations stays.
        pool = jnp.concatenate([genomes[mu:], genomes[:mu]], axis=0)
        pool_sum = jnp.concatenate([state.fitness_sum + member_fitness, offspring_fitness])
        pool_min = jnp.concatenate([jnp.minimum(state.fitness_min, member_fitness), offspring_fitness])
        pool_evaluations = jnp.concatenate([state.evaluations + 1, jnp.ones((mu,), jnp.int32)])
        pool_aggregate = aggregate_fitness(pool_sum, pool_min, pool_evaluations, self.aggregate)

        survivors = truncation_order(pool_aggregate)[:mu]
        # A generation without one finite score is not counted (strategies.base): the members
        # and their records stay (sorted best first already), and new offspring are bred.
        informed = jnp.any(jnp.isfinite(fitness))
        members = jnp.where(informed, pool[survivors], state.members)
        fitness_sum = jnp.where(informed, pool_sum[survivors], state.fitness_sum)
        fitness_min = jnp.where(informed, pool_min[survivors], state.fitness_min)
        evaluations = jnp.where(informed, pool_evaluations[survivors], state.evaluations)
        # Survivors are sorted best first: the lambda best members are the first rows.
        offspring = self.breed(key, members[: self.n_parents], params)

        state = NoiseResistantGAState(
            members=members,
            fitness_sum=fitness_sum,
            fitness_min=fitness_min,
            evaluations=evaluations,
            offspring=offspring,
            generation=state.generation + 1,
        )
        metrics = {
            **fitness_summary(fitness),
            "best_fitness": jnp.where(informed, pool_aggregate[survivors[0]], self.member_fitness(state)[0]),
            "best_evaluations": state.evaluations[0],
            "mean_evaluations": jnp.mean(state.evaluations.astype(jnp.float32)),
        }
        return state, metrics

    def member_fitness(self, state: NoiseResistantGAState) -> Array:
        """Aggregated fitness of every member: ``f32[mu]``."""
        return aggregate_fitness(state.fitness_sum, state.fitness_min, state.evaluations, self.aggregate)

    def forget_best(self, state: NoiseResistantGAState) -> NoiseResistantGAState:
        """Nothing to forget: the best is the member with the highest aggregate, recomputed each time."""
        return state

    def best(self, state: NoiseResistantGAState) -> tuple[Array, Array]:
        """The member with the highest aggregated fitness: (theta ``f32[dim]``, its aggregate)."""
        aggregate = self.member_fitness(state)
        i = jnp.argmax(aggregate)
        return self.decode(state.members[i]), aggregate[i]
