"""OpenAI-ES against hand computations, on the jitted path."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from evojax_swarm import struct
from evojax_swarm.strategies.openai_es import OpenAIES, antithetic_gradient, centered_ranks


def test_centered_ranks_by_hand():
    ranks = jax.jit(centered_ranks)(jnp.array([0.3, -1.0, 2.0, 2.0, 5.0]))
    # order: -1 (1), 0.3 (0), 2 (2), 2 (3: tie, higher index ranks higher), 5 (4)
    np.testing.assert_allclose(ranks, [-0.25, -0.5, 0.0, 0.25, 0.5])
    worst = centered_ranks(jnp.array([1.0, -jnp.inf, 0.0, -jnp.inf]))
    np.testing.assert_allclose(worst, [0.5, -0.5, 1 / 6, -1 / 6], rtol=1e-6)


# lambda = 3 pairs in 2 dimensions.
EPS = np.array([[1.0, 2.0], [0.0, -1.0], [3.0, 1.0]], np.float32)
FITNESS = np.array([0.1, 0.5, -0.2, 0.4, 0.3, 0.0], np.float32)  # plus rows, then minus rows
# ranks of FITNESS: [2, 5, 0, 4, 3, 1] -> u = r/5 - 1/2 = [-.1, .5, -.5, .3, .1, -.3]
# u+ - u- = [-.4, .4, -.2];  g = (-.4 [1, 2] + .4 [0, -1] - .2 [3, 1]) / 3 = [-1, -1.4] / 3
GRADIENT = np.array([-1.0, -1.4]) / 3


def test_antithetic_gradient_by_hand():
    g = jax.jit(antithetic_gradient)(centered_ranks(jnp.asarray(FITNESS)), jnp.asarray(EPS))
    np.testing.assert_allclose(g, GRADIENT, rtol=1e-6)


def _numpy_adam(grads, lr, b1=0.9, b2=0.999, eps=1e-8):
    """Ascent steps theta += lr * m_hat / (sqrt(v_hat) + eps), from theta = 0."""
    m = v = 0.0
    steps = []
    for t, g in enumerate(grads, start=1):
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g * g
        steps.append(lr * (m / (1 - b1**t)) / (np.sqrt(v / (1 - b2**t)) + eps))
    return np.cumsum(steps, axis=0)


@pytest.mark.parametrize("weight_decay", [0.0, 0.5])
def test_tell_takes_one_adam_step_per_generation(weight_decay):
    es = OpenAIES(dim=2, n_pairs=3)
    params = struct.replace(es.default_params(), learning_rate=0.1, weight_decay=weight_decay)
    state = es.init(jax.random.key(0), params)
    center0 = np.asarray(state.center)
    tell = jax.jit(es.tell)

    def one_generation(state):
        state = struct.replace(state, eps=jnp.asarray(EPS))  # as if ask had drawn EPS
        step = params.sigma * EPS
        genomes = np.concatenate([state.center + step, state.center - step])
        gradient = GRADIENT - weight_decay * np.asarray(state.center)
        return tell(jax.random.key(1), jnp.asarray(genomes), jnp.asarray(FITNESS), state, params), gradient

    (state1, _), g1 = one_generation(state)
    (state2, metrics), g2 = one_generation(state1)
    expected = center0 + _numpy_adam([g1, g2], lr=0.1)
    np.testing.assert_allclose(state1.center, expected[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(state2.center, expected[1], rtol=1e-5, atol=1e-6)
    assert int(state2.step) == 2
    np.testing.assert_allclose(metrics["gradient_norm"], np.linalg.norm(g2), rtol=1e-5)

    # ... and it is optax's Adam (descent on -g) step for step
    adam = optax.adam(0.1)
    theta, opt = jnp.asarray(center0), adam.init(jnp.asarray(center0))
    for _ in range(2):
        g = GRADIENT - weight_decay * np.asarray(theta)
        updates, opt = adam.update(-jnp.asarray(g, jnp.float32), opt)
        theta = optax.apply_updates(theta, updates)
    # (f32 bias corrections 1 - b2**t differ in the last bits between the two paths)
    np.testing.assert_allclose(state2.center, theta, rtol=1e-4, atol=1e-5)


def test_antithetic_rows_are_symmetric_around_the_center():
    es = OpenAIES(dim=5, n_pairs=4)
    params = es.default_params()
    state = es.init(jax.random.key(0), params)
    genomes, state = jax.jit(es.ask)(jax.random.key(1), state, params)
    assert genomes.shape == (8, 5) == (es.pop_size, es.dim)
    np.testing.assert_allclose(genomes[:4] + genomes[4:], 2 * np.broadcast_to(state.center, (4, 5)), atol=1e-6)
    np.testing.assert_allclose((genomes[:4] - state.center) / params.sigma, state.eps, rtol=1e-4, atol=1e-4)


def test_default_init_is_small_and_off_the_origin():
    es = OpenAIES(dim=1000)
    state = es.init(jax.random.key(0), es.default_params())
    assert es.pop_size == 40 and es.n_pairs == 20
    assert float(jnp.std(state.center)) == pytest.approx(0.1, rel=0.1)


def test_nonfinite_scores_rank_last_and_never_become_best():
    es = OpenAIES(dim=2, n_pairs=2)
    params = es.default_params()
    state = es.init(jax.random.key(0), params)
    genomes, state = es.ask(jax.random.key(1), state, params)
    state, _ = jax.jit(es.tell)(jax.random.key(2), genomes, jnp.array([jnp.nan, -1.0, jnp.inf, -2.0]), state, params)
    np.testing.assert_array_equal(state.best_theta, genomes[1])
    assert float(state.best_fitness) == -1.0
    assert np.all(np.isfinite(np.asarray(state.center)))


def test_learning_rate_sweep_is_a_vmap():
    es = OpenAIES(dim=2, n_pairs=3)
    params = es.default_params()
    state = struct.replace(es.init(jax.random.key(0), params), eps=jnp.asarray(EPS))
    sweep = struct.replace(params, learning_rate=jnp.array([0.0, 0.1, 0.2]))
    genomes = jnp.zeros((6, 2))  # not used by the update
    axes = jax.tree.map(lambda _: None, params)  # broadcast every number ...
    axes = struct.replace(axes, learning_rate=0)  # ... but sweep the step size
    tell = jax.vmap(es.tell, in_axes=(None, None, None, None, axes))
    new, _ = jax.jit(tell)(jax.random.key(1), genomes, jnp.asarray(FITNESS), state, sweep)
    moved = np.asarray(new.center - state.center)
    np.testing.assert_allclose(moved[0], 0.0)
    np.testing.assert_allclose(moved[2], 2 * moved[1], rtol=1e-5)
    np.testing.assert_allclose(moved[1], 0.1 * np.sign(GRADIENT), rtol=1e-4)  # Adam's first step


def test_population_structure():
    assert OpenAIES(dim=2, pop_size=6).n_pairs == 3
    assert OpenAIES(dim=2, n_pairs=3).pop_size == 6
    assert OpenAIES(dim=2, n_pairs=3) == OpenAIES(dim=2, pop_size=6)
    assert hash(OpenAIES(dim=2, n_pairs=3)) == hash(OpenAIES(dim=2, pop_size=6))
    with pytest.raises(ValueError, match="even"):
        OpenAIES(dim=2, pop_size=7)
    with pytest.raises(ValueError, match="2 \\* n_pairs"):
        OpenAIES(dim=2, pop_size=8, n_pairs=3)
