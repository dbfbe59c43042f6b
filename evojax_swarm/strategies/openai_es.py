"""OpenAI evolution strategy (Salimans et al. 2017) as in Pagliuca et al., Algorithm 1.

A Gaussian search distribution ``N(theta, sigma^2 I)`` whose center follows a
rank-based estimate of the fitness gradient (seed 004, lines 75-95 and Table 3):

- antithetic ("symmetric") samples: ``lambda = n_pairs`` noise vectors
  ``eps_i ~ N(0, I)``, each evaluated at ``theta + sigma eps_i`` and
  ``theta - sigma eps_i``. ``ask`` lays them out as rows ``[0, lambda)`` = plus
  and ``[lambda, 2 lambda)`` = minus, so rows ``i`` and ``i + lambda`` are
  symmetric around the center;
- centered ranks ``u in [-0.5, 0.5]`` over all ``2 lambda`` scores
  (:func:`centered_ranks`);
- line 9, ``g = (1/lambda) sum_i u_i eps_i``, read with ``u_i = u_i^+ - u_i^-``
  (the rank of the plus sample minus that of the minus sample), which is what
  the antithetic estimator of Salimans et al. and evorobotpy compute; the
  ``1/sigma`` factor is left out, as there: Adam is invariant to it;
- line 10 with Adam (``optax.scale_by_adam``) as the optimizer, as *ascent*:
  ``theta <- theta + learning_rate * adam(g - weight_decay * theta)``. Weight
  decay (default 0) pulls the center towards zero as in evorobotpy.

Defaults: ``sigma = 0.02`` and ``n_pairs = 20`` are Table 3's; the step size 0.01
and Adam's (0.9, 0.999, 1e-8) are evorobotpy's. The center starts at
``N(0, init_std^2)`` with ``init_std = 0.1``, the scale of a small network
initialisation (the papers start from the controller's own initial weights, not
from zero). A center that starts at exactly zero would also make the sphere
smoke test meaningless: zero is its optimum.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import optax

from evojax_swarm import struct
from evojax_swarm.ranges import Range
from evojax_swarm.strategies.base import Strategy, register_strategy, sanitize_fitness, update_best

Array = jax.Array

__all__ = ["OpenAIES", "OpenAIESParams", "OpenAIESState", "centered_ranks", "antithetic_gradient"]


def centered_ranks(x: Array) -> Array:
    """Ranks of ``x: f32[n]`` mapped linearly onto [-0.5, 0.5] (lowest -> -0.5).

    Ties are broken by index (a stable sort): of two equal scores the one with
    the lower index gets the lower rank. ``n >= 2``. ``x`` must hold no NaN
    (a sort puts NaN last, i.e. best); ``tell`` sanitizes first, so failures
    rank lowest as ``-inf``.
    """
    n = x.shape[0]
    ranks = jnp.zeros(n, jnp.int32).at[jnp.argsort(x, stable=True)].set(jnp.arange(n, dtype=jnp.int32))
    return ranks.astype(jnp.float32) / (n - 1) - 0.5


def antithetic_gradient(utilities: Array, eps: Array) -> Array:
    """Algorithm 1 line 9: ``g = (1/lambda) sum_i (u_i^+ - u_i^-) eps_i``.

    utilities: f32[2 lambda] (plus rows first, then minus rows); eps: f32[lambda, dim].
    Returns f32[dim].
    """
    n_pairs = eps.shape[0]
    u = utilities[:n_pairs] - utilities[n_pairs:]
    return (u @ eps) / n_pairs


@struct.dataclass
class OpenAIESParams:
    sigma: float = 0.02  # Table 3
    learning_rate: float = 0.01  # evorobotpy's Adam step size
    weight_decay: float = 0.0
    init_std: float = 0.1  # initial center ~ N(0, init_std^2)
    adam_b1: float = 0.9
    adam_b2: float = 0.999
    adam_eps: float = 1e-8


@struct.dataclass
class OpenAIESState:
    center: Array  # f32[dim], theta_t
    eps: Array  # f32[n_pairs, dim], the noise of the latest ask
    opt_state: Any  # optax.ScaleByAdamState
    best_theta: Array  # f32[dim], best sample ever evaluated
    best_fitness: Array  # f32[]
    step: Array  # i32[], completed tells


def _adam(params: OpenAIESParams) -> optax.GradientTransformation:
    # Built per call so that its numbers are traced Params leaves (a sweep is a vmap).
    return optax.scale_by_adam(b1=params.adam_b1, b2=params.adam_b2, eps=params.adam_eps)


@register_strategy("openai_es")
@dataclasses.dataclass(frozen=True)
class OpenAIES(Strategy):
    """OpenAI-ES with antithetic sampling, centered ranks and Adam.

    Structure: ``dim``; population as ``n_pairs`` (lambda, default 20) or
    ``pop_size`` (= 2 n_pairs); give either or both (they must agree). Both are
    filled in at construction, so ``dataclasses.replace`` must change both.
    """

    pop_size: int | None = None
    n_pairs: int | None = None

    Params: ClassVar[type] = OpenAIESParams
    ranges = {
        "pop_size": Range(lo=2), "n_pairs": Range(lo=1),
        "sigma": Range(lo=0, lo_open=True), "learning_rate": Range(lo=0), "weight_decay": Range(lo=0),
        "init_std": Range(lo=0), "adam_b1": Range(lo=0, hi=1, hi_open=True), "adam_b2": Range(lo=0, hi=1, hi_open=True),
        "adam_eps": Range(lo=0, lo_open=True),
    }  # fmt: skip

    def __post_init__(self):
        pop, pairs = self.pop_size, self.n_pairs
        if pop is None and pairs is None:
            pairs = 20
        if pairs is None:
            if pop % 2:
                raise ValueError(f"openai_es samples in antithetic pairs: pop_size must be even, got {pop}")
            pairs = pop // 2
        if pop is None:
            pop = 2 * pairs
        if pop != 2 * pairs:
            raise ValueError(f"pop_size ({pop}) must equal 2 * n_pairs ({pairs})")
        if pairs < 1:
            raise ValueError(f"n_pairs must be >= 1, got {pairs}")
        # Normalise both fields so equal strategies hash equal (one jit cache entry).
        object.__setattr__(self, "pop_size", pop)
        object.__setattr__(self, "n_pairs", pairs)
        super().__post_init__()

    def init(self, key: Array, params: OpenAIESParams) -> OpenAIESState:
        center = params.init_std * jax.random.normal(key, (self.dim,), jnp.float32)
        return OpenAIESState(
            center=center,
            eps=jnp.zeros((self.n_pairs, self.dim), jnp.float32),
            opt_state=_adam(params).init(center),
            best_theta=center,
            best_fitness=jnp.array(-jnp.inf, jnp.float32),
            step=jnp.array(0, jnp.int32),
        )

    def ask(self, key: Array, state: OpenAIESState, params: OpenAIESParams):
        """Returns f32[2 n_pairs, dim]: ``center + sigma eps`` then ``center - sigma eps``."""
        eps = jax.random.normal(key, (self.n_pairs, self.dim), jnp.float32)
        step = params.sigma * eps
        genomes = jnp.concatenate([state.center + step, state.center - step])
        return genomes, struct.replace(state, eps=eps)

    def tell(self, key, genomes, fitness, state: OpenAIESState, params: OpenAIESParams, **feedback):
        """genomes, fitness: the rows of the preceding ``ask`` in its order.

        The gradient uses the ``eps`` stored by ``ask`` (exact, rather than
        recovering it as ``(genome - center) / sigma``). ``key`` is unused.
        """
        del key, feedback
        fitness = sanitize_fitness(fitness)
        best_theta, best_fitness = update_best(state.best_theta, state.best_fitness, genomes, fitness)
        gradient = antithetic_gradient(centered_ranks(fitness), state.eps)
        # Ascent on fitness; weight decay is an L2 pull towards zero.
        gradient = gradient - params.weight_decay * state.center
        direction, opt_state = _adam(params).update(gradient, state.opt_state)
        center = state.center + params.learning_rate * direction
        # No finite fitness, no information: equal -inf scores would be ranked by row index.
        informed = jnp.any(jnp.isfinite(fitness))
        center = jnp.where(informed, center, state.center)
        opt_state = jax.tree.map(lambda new, old: jnp.where(informed, new, old), opt_state, state.opt_state)
        state = OpenAIESState(
            center=center,
            eps=state.eps,
            opt_state=opt_state,
            best_theta=best_theta,
            best_fitness=best_fitness,
            step=state.step + 1,
        )
        finite = jnp.isfinite(fitness)
        metrics = {
            "best_fitness": best_fitness,
            "generation_best_fitness": jnp.max(fitness),
            "generation_mean_fitness": jnp.sum(jnp.where(finite, fitness, 0.0)) / jnp.maximum(jnp.sum(finite), 1),
            "gradient_norm": jnp.linalg.norm(gradient),
            "center_norm": jnp.linalg.norm(center),
        }
        return state, metrics

    def center(self, state: OpenAIESState) -> Array:
        """The distribution's center theta_t, f32[dim] (often better than any sample)."""
        return state.center
