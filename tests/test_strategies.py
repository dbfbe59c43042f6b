"""Registry-driven: every registered strategy gets these tests by being registered.

Each strategy compiles two trainers for the module, shared by the tests below: sphere at
the default structure (the budget test, the no-recompile test, the params sweep) and a
task that poisons a third of the fitness values (the chunking and non-finite tests).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_swarm import STRATEGIES, Trainer, make_strategy, make_task
from evojax_swarm.tasks.base import Evaluation, Evaluator
from evojax_swarm.tasks.functions import sphere

STRATEGY_NAMES = sorted(STRATEGIES)

# A fixed budget of candidate evaluations, the same for every strategy.
BUDGET = 4000


@pytest.fixture(scope="module", params=STRATEGY_NAMES)
def sphere_run(request):
    """The budget run on sphere: (name, trainer, final state, history), compiled once."""
    strategy = make_strategy(request.param, dim=10)
    trainer = Trainer(strategy, make_task("sphere", dim=10), chunk=10)
    n = trainer.generations_for_budget(BUDGET)
    state, hist = trainer.run(trainer.init(jax.random.key(0)), n)
    return request.param, trainer, state, hist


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


@pytest.fixture(scope="module", params=STRATEGY_NAMES)
def poisoned(request):
    """A trainer on the poisoned task, two trials per candidate (the trial keys matter)."""
    return Trainer(make_strategy(request.param, dim=5), _Poisoned(), chunk=4, n_trials=2)


def test_every_strategy_improves_sphere_tenfold(sphere_run):
    name, trainer, state, hist = sphere_run
    assert int(state.evaluations) <= BUDGET
    initial = -float(hist["best/true"][0])  # sphere value of the first generation's best
    theta, _ = trainer.best(state)
    final = float(sphere(jnp.asarray(theta)))
    assert initial > 0
    assert final <= initial / 10, (name, initial, final)


def test_generation_traced_once_across_chunks(sphere_run):
    _, trainer, state, hist = sphere_run
    n = len(hist["generation"])
    assert n >= 2 * trainer.chunk  # the budget run went through several full chunks
    state, more = trainer.run(state, 3)  # a shorter last chunk reuses the executable
    assert trainer.trace_count == 1
    assert trainer.compiled_chunks == 1
    assert list(hist["generation"]) == list(range(1, n + 1))
    assert list(more["generation"]) == [n + 1, n + 2, n + 3]
    assert int(state.evaluations) == (n + 3) * trainer.strategy.evals_per_generation


def test_params_are_traced_not_baked(sphere_run):
    """A sweep over tunable numbers is a vmap: params are arguments, not constants."""
    _, trainer, _, _ = sphere_run
    state = trainer.init(jax.random.key(0))
    leaves, treedef = jax.tree.flatten(trainer.params)
    stacked = jax.tree.unflatten(treedef, [jnp.stack([jnp.asarray(x)] * 2) for x in leaves])
    out = jax.jit(jax.vmap(lambda p: trainer._generation(state, p)[1]["fitness_mean"]))(stacked)
    assert out.shape == (2,)
    np.testing.assert_allclose(out[0], out[1])


def test_chunking_does_not_change_results(poisoned):
    """12 generations as chunks of 4, 4, 4 and as 4, 1 | 4, 3 (two calls): bit for bit."""
    trainer = poisoned
    sa, ha = trainer.run(trainer.init(jax.random.key(3)), 12)
    sb, hb1 = trainer.run(trainer.init(jax.random.key(3)), 5)
    sb, hb2 = trainer.run(sb, 7)
    assert trainer.compiled_chunks == 1
    for k in ha:
        np.testing.assert_array_equal(ha[k], np.concatenate([hb1[k], hb2[k]]), err_msg=k)
    for x, y in zip(jax.tree.leaves(sa), jax.tree.leaves(sb)):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_nonfinite_fitness_never_becomes_best(poisoned):
    trainer = poisoned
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
