"""Registry-driven: every registered strategy gets these tests by being registered."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_swarm import Trainer, make_strategy, make_task
from evojax_swarm.tasks.base import Evaluation, Evaluator
from evojax_swarm.tasks.functions import sphere

# A fixed budget of candidate evaluations, the same for every strategy.
BUDGET = 4000


def test_every_strategy_improves_sphere_tenfold(strategy_name):
    strategy = make_strategy(strategy_name, dim=10)
    task = make_task("sphere", dim=10)
    trainer = Trainer(strategy, task, chunk=10)
    n = trainer.generations_for_budget(BUDGET)
    state, hist = trainer.run(trainer.init(jax.random.key(0)), n)
    assert int(state.evaluations) <= BUDGET
    initial = -float(hist["best/true"][0])  # sphere value of the first generation's best
    theta, _ = trainer.best(state)
    final = float(sphere(jnp.asarray(theta)))
    assert initial > 0
    assert final <= initial / 10, (strategy_name, initial, final)


def test_generation_traced_once_across_chunks(strategy_name):
    strategy = make_strategy(strategy_name, dim=4)
    trainer = Trainer(strategy, make_task("sphere", dim=4), chunk=4)
    state = trainer.init(jax.random.key(1))
    state, h1 = trainer.run(state, 8)  # two full chunks
    state, h2 = trainer.run(state, 3)  # a shorter last chunk reuses the executable
    assert trainer.trace_count == 1
    assert trainer.compiled_chunks == 1
    assert list(h1["generation"]) == list(range(1, 9))
    assert list(h2["generation"]) == [9, 10, 11]
    per_gen = strategy.evals_per_generation
    assert int(state.evaluations) == 11 * per_gen


def test_chunking_does_not_change_results(strategy_name):
    strategy = make_strategy(strategy_name, dim=3)
    task = make_task("rastrigin", dim=3, noise_std=0.5)
    a = Trainer(strategy, task, chunk=6, n_trials=2)
    b = Trainer(strategy, task, chunk=4, n_trials=2)
    sa, ha = a.run(a.init(jax.random.key(3)), 12)
    sb, hb = b.run(b.init(jax.random.key(3)), 12)
    for k in ha:
        np.testing.assert_array_equal(ha[k], hb[k], err_msg=k)
    for x, y in zip(jax.tree.leaves(sa), jax.tree.leaves(sb)):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


class _Poisoned(Evaluator):
    """Sphere, but NaN / +inf for a third of the candidates (a diverging simulation)."""

    @property
    def dim(self):
        return 5

    def evaluate(self, key, thetas):
        f = -sphere(thetas)
        u = jax.random.uniform(key, f.shape)
        f = jnp.where(u < 0.2, jnp.nan, jnp.where(u < 0.33, jnp.inf, f))
        return Evaluation(fitness=f, components={})


def test_nonfinite_fitness_never_becomes_best(strategy_name):
    strategy = make_strategy(strategy_name, dim=5)
    trainer = Trainer(strategy, _Poisoned(), chunk=5)
    state, hist = trainer.run(trainer.init(jax.random.key(2)), 10)
    assert hist["n_nonfinite"].sum() > 0
    assert np.all(np.isfinite(hist["best_so_far"]))
    theta, best = trainer.best(state)
    assert np.isfinite(best) and np.all(np.isfinite(theta))
    # the reported best is a real evaluation of its genome: no NaN/inf leaked into it
    assert best <= 0.0
    for leaf in jax.tree.leaves(state.strategy_state):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert not np.any(np.isnan(np.asarray(leaf))), "NaN in the strategy state"


def test_params_are_traced_not_baked(strategy_name):
    """A sweep over tunable numbers is a vmap: params are arguments, not constants."""
    strategy = make_strategy(strategy_name, dim=3)
    trainer = Trainer(strategy, make_task("sphere", dim=3), chunk=2)
    state = trainer.init(jax.random.key(0))
    leaves, treedef = jax.tree.flatten(trainer.params)
    stacked = jax.tree.unflatten(treedef, [jnp.stack([jnp.asarray(x)] * 2) for x in leaves])
    out = jax.vmap(lambda p: trainer._generation(state, p)[1]["fitness_mean"])(stacked)
    assert out.shape == (2,)
    np.testing.assert_allclose(out[0], out[1])
