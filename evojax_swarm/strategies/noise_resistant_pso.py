"""Noise-resistant particle swarm optimization (Pugh, Zhang & Martinoli 2005).

In a noisy evaluation a personal best is often merely a *lucky* position. Pugh
et al. (seed 000, lines 100-170) let good positions prove themselves: on every
iteration each particle's personal best is evaluated again and the new sample is
folded into an age-weighted running mean (the "average" aggregation)::

    agg_i <- (agg_i * n_i + s_i) / (n_i + 1),   n_i <- n_i + 1

and a freshly evaluated position replaces the personal best only if its single
score beats that aggregate (then ``agg_i = score``, ``n_i = 1``). Re-evaluation
is folded in *before* the comparison, so the new position competes against the
best estimate available. The swarm moves exactly as in :mod:`.pso` (velocity
update, clamp, walls and neighbourhoods come from there).

``ask`` returns ``concat[moved positions, pbest_pos]`` (``2 * pop`` rows: the new
positions first, then the personal bests to re-evaluate), so
``evals_per_generation = 2 * pop`` and the paper's fair test runs this variant for
half as many iterations as :class:`~.pso.PSO`.

First iteration: the personal bests start at a *second*, independent uniform
draw in the box with no evaluation (``n = 0``). Folding the first sample into an
empty record sets ``agg = sample``; the new position then competes against it,
so iteration 0 scores ``2 * pop`` distinct random points and each particle keeps
the better of its two.

Non-finite scores count as ``-inf``: a re-evaluation that fails drags the
aggregate to ``-inf`` (an unreliable controller is the worst kind), and a failed
new position never replaces a personal best.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp

from evojax_swarm import struct
from evojax_swarm.strategies.base import register_strategy, sanitize_fitness
from evojax_swarm.strategies.pso import PSO, PSOParams, position_step, velocity_step

Array = jax.Array

__all__ = ["NoiseResistantPSO", "NoiseResistantPSOState", "fold_reevaluation", "challenge_personal_best"]


@struct.dataclass
class NoiseResistantPSOState:
    positions: Array  # f32[pop, dim], where the particles were last evaluated
    velocities: Array  # f32[pop, dim], the step the next ask takes
    pbest_pos: Array  # f32[pop, dim], re-evaluated by the next ask (second half)
    pbest_fit: Array  # f32[pop], aggregated (mean) score of each personal best
    pbest_count: Array  # i32[pop], samples behind pbest_fit (0 = never scored)
    neighbours: Array  # bool[pop, pop]
    best_theta: Array  # f32[dim], personal best with the highest aggregate now
    best_fitness: Array  # f32[], its aggregate


def fold_reevaluation(agg: Array, count: Array, sample: Array) -> tuple[Array, Array]:
    """Age-weighted running mean: ``(agg * n + s) / (n + 1)``; ``n = 0`` gives ``s``.

    agg, sample: f32[pop] (sanitized: finite or ``-inf``); count: i32[pop].
    Written as ``agg * n + s`` rather than ``agg + (s - agg) / (n + 1)`` because
    the latter is NaN for ``agg = -inf``; the ``n = 0`` branch avoids ``-inf * 0``.
    """
    n = count.astype(agg.dtype)
    mean = (agg * n + sample) / (n + 1.0)
    return jnp.where(count > 0, mean, sample), count + 1


def challenge_personal_best(agg, count, pbest_pos, positions, score):
    """A new position replaces the personal best iff its score beats the aggregate.

    Returns ``(agg, count, pbest_pos, replaced: bool[pop])``; a replaced record
    restarts at ``agg = score``, ``n = 1``.
    """
    replaced = score > agg
    return (
        jnp.where(replaced, score, agg),
        jnp.where(replaced, 1, count),
        jnp.where(replaced[:, None], positions, pbest_pos),
        replaced,
    )


@register_strategy("noise_resistant_pso")
@dataclasses.dataclass(frozen=True)
class NoiseResistantPSO(PSO):
    """PSO with re-evaluated, mean-aggregated personal bests (Pugh et al. 2005).

    Same structure fields and :class:`~.pso.PSOParams` as :class:`~.pso.PSO`.
    """

    Params: ClassVar[type] = PSOParams

    @property
    def evals_per_generation(self) -> int:
        return 2 * self.pop_size

    def init(self, key: Array, params: PSOParams) -> NoiseResistantPSOState:
        k_positions, k_pbest = jax.random.split(key)
        positions = self._uniform_box(k_positions)
        pbest_pos = self._uniform_box(k_pbest)
        return NoiseResistantPSOState(
            positions=positions,
            velocities=jnp.zeros_like(positions),
            pbest_pos=pbest_pos,
            pbest_fit=jnp.full((self.pop_size,), -jnp.inf, jnp.float32),
            pbest_count=jnp.zeros((self.pop_size,), jnp.int32),
            neighbours=self.initial_neighbours(),
            best_theta=pbest_pos[0],
            best_fitness=jnp.array(-jnp.inf, jnp.float32),
        )

    def ask(self, key, state: NoiseResistantPSOState, params):
        """Returns f32[2 pop, dim]: the moved particles, then the personal bests to re-score."""
        del key, params
        moved = position_step(state.positions, state.velocities, self.lo, self.hi)
        return jnp.concatenate([moved, state.pbest_pos]), state

    def tell(self, key, genomes, fitness, state: NoiseResistantPSOState, params, *, neighbours=None, **feedback):
        """genomes: f32[2 pop, dim], fitness: f32[2 pop] in ``ask``'s row order."""
        del feedback
        pop = self.pop_size
        given = neighbours is not None
        if given and neighbours.shape == (2 * pop, 2 * pop):
            # A task's neighbourhoods cover every row asked for; the particles
            # are the first pop rows (where they moved to), the rest re-scores.
            neighbours = neighbours[:pop, :pop]
        neighbours = self._neighbours(state, neighbours)
        fitness = sanitize_fitness(fitness)
        positions, new_score, re_score = genomes[:pop], fitness[:pop], fitness[pop:]

        agg, count = fold_reevaluation(state.pbest_fit, state.pbest_count, re_score)
        agg, count, pbest_pos, replaced = challenge_personal_best(agg, count, state.pbest_pos, positions, new_score)
        # A generation without one finite score is not counted (strategies.base): the records stay.
        informed = jnp.any(jnp.isfinite(fitness))
        agg = jnp.where(informed, agg, state.pbest_fit)
        count = jnp.where(informed, count, state.pbest_count)
        pbest_pos = jnp.where(informed, pbest_pos, state.pbest_pos)
        replaced = replaced & informed

        # The reported best is the most trusted record now, not the luckiest
        # sample ever seen: that is the point of the noise-resistant variant.
        leader = jnp.argmax(agg)
        lbest = self._local_best(pbest_pos, agg, neighbours, given)
        velocities = velocity_step(key, positions, state.velocities, pbest_pos, lbest, params, self.lo, self.hi)
        state = NoiseResistantPSOState(
            positions=positions,
            velocities=velocities,
            pbest_pos=pbest_pos,
            pbest_fit=agg,
            pbest_count=count,
            neighbours=neighbours,
            best_theta=pbest_pos[leader],
            best_fitness=agg[leader],
        )
        finite = jnp.isfinite(new_score)
        metrics = {
            "best_fitness": state.best_fitness,
            "generation_best_fitness": jnp.max(new_score),
            "generation_mean_fitness": jnp.sum(jnp.where(finite, new_score, 0.0)) / jnp.maximum(jnp.sum(finite), 1),
            "pbest_improved_fraction": jnp.mean(replaced.astype(jnp.float32)),
            "pbest_mean_count": jnp.mean(count.astype(jnp.float32)),
            "mean_speed": jnp.mean(jnp.linalg.norm(velocities, axis=-1)),
        }
        return state, metrics
