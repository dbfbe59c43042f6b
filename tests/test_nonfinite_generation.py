"""Registry-driven: a generation with no finite fitness moves nothing a strategy has learnt.

The rule, per strategy, is written in :mod:`evojax_swarm.strategies.base`: the
best-so-far is kept, and a search distribution's centre (OpenAI-ES, with Adam's
moments) stays where it is; the noise-resistant variants do not count the samples. Every registered strategy is checked by being registered.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_swarm import STRATEGIES, make_strategy


@pytest.mark.parametrize("name", sorted(STRATEGIES))
@pytest.mark.parametrize("poison", [jnp.nan, jnp.inf, -jnp.inf])
def test_a_generation_without_finite_fitness_keeps_best_and_centre(name, poison):
    strategy = make_strategy(name, dim=4)
    params = strategy.default_params()

    @jax.jit
    def generation(key, state, fitness_of):
        k_ask, k_tell = jax.random.split(key)
        genomes, state = strategy.ask(k_ask, state, params)
        thetas = strategy.decode(genomes)
        fitness = jnp.where(fitness_of, -jnp.sum(thetas**2, axis=1), poison)
        return strategy.tell(k_tell, genomes, fitness, state, params)[0]

    state = strategy.init(jax.random.key(0), params)
    state = generation(jax.random.key(1), state, True)  # one informed generation first
    before_best = jax.device_get(strategy.best(state))
    before_centre = strategy.center(state)
    after = generation(jax.random.key(2), state, False)
    after_best = jax.device_get(strategy.best(after))
    np.testing.assert_array_equal(after_best[1], before_best[1])
    np.testing.assert_array_equal(after_best[0], before_best[0])
    assert np.isfinite(after_best[1])
    if before_centre is not None:
        np.testing.assert_array_equal(np.asarray(strategy.center(after)), np.asarray(before_centre))
    for leaf in jax.tree.leaves(after):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert not np.any(np.isnan(np.asarray(leaf))), "NaN in the strategy state"
