"""The episode loop and the team mapping, on a toy task with a hand-computable answer."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_swarm import Trainer, experiment, make_strategy
from evojax_swarm.tasks.rollout import EpisodeTask, rollout
from evojax_swarm.tasks.base import TASKS, make_task, post_evaluate, register_task


@dataclasses.dataclass(frozen=True)
class Walkers(EpisodeTask):
    """Robots on a line move by their (linear) policy output each step; fitness = final x."""

    n_agents: int = 3
    n_steps: int = 4

    @property
    def obs_dim(self):
        return 1

    @property
    def act_dim(self):
        return 1

    def reset(self, key):
        return {"x": jnp.zeros(self.n_agents)}

    def observe(self, key, world):
        return jnp.ones((self.n_agents, 1))

    def step(self, key, world, actions):
        return {"x": world["x"] + actions[:, 0]}

    def init_score(self, world):
        return jnp.zeros(())

    def score(self, score, world, new_world, actions):
        return score + 1.0  # counts the steps scored

    def finalize(self, score, world):
        fit = world["x"].mean() if not self.heterogeneous else world["x"]
        fit = jnp.broadcast_to(fit, (self.team_size,))
        return fit, {"steps": jnp.broadcast_to(score, (self.team_size,))}


def _linear(**kw):
    return Walkers(policy=("perceptron", {"activation": "linear"}), **kw)


def test_homogeneous_clones_the_genome():
    task = _linear()
    assert task.dim == 2 and task.team_size == 1
    theta = jnp.array([[0.5, 0.25]])  # w, b: every robot moves 0.75 per step
    fit, comps, traj = jax.jit(lambda k, t: rollout(task, k, t, record_every=2))(jax.random.key(0), theta)
    np.testing.assert_allclose(fit, [4 * 0.75])
    np.testing.assert_allclose(comps["steps"], [4.0])
    np.testing.assert_allclose(traj["x"], [[1.5] * 3, [3.0] * 3])


def test_heterogeneous_gives_each_robot_its_candidate():
    task = _linear(heterogeneous=True)
    assert task.team_size == 3
    thetas = jnp.array([[1.0, 0.0], [0.0, 2.0], [-1.0, 0.0]])
    fit, _, _ = rollout(task, jax.random.key(0), thetas)
    np.testing.assert_allclose(fit, [4.0, 8.0, -4.0])


def test_episode_tasks_train_through_the_trainer():
    task = _linear(heterogeneous=True)
    trainer = Trainer(make_strategy("pso", dim=task.dim, pop_size=6), task, n_trials=2, chunk=3)
    state, hist = trainer.run(trainer.init(jax.random.key(0)), 6)
    assert trainer.compiled_chunks == 1
    assert hist["fitness_best"][-1] > hist["fitness_best"][0]
    assert int(state.episodes) == 6 * 2 * 2


@pytest.fixture
def walkers_task():
    """``Walkers`` registered as a scenario's task for one test, then taken out of ``TASKS``
    (the registry-driven tests, tests/test_tasks.py, test the package's tasks only)."""
    register_task("test_walkers")(Walkers)
    yield "test_walkers"
    del TASKS["test_walkers"]


def test_scenario_builds_a_policy_and_resolves_it(walkers_task):
    raw = {"task": {"name": walkers_task, "n_steps": 3}, "policy": {"name": "perceptron", "activation": "tanh"},
           "strategy": {"name": "openai_es"}}
    exp = experiment.build(raw)
    assert exp.task.policy.activation == "tanh" and exp.strategy.dim == 2
    assert exp.config["policy"] == {"name": "perceptron", "activation": "tanh"}
    assert experiment.build(exp.config).config == exp.config  # the resolved config round-trips
    bad = {**raw, "policy": {"name": "perceptron", "n_inputs": 5}}
    try:
        experiment.build(bad)
    except experiment.ConfigError as e:
        assert "policy.n_inputs" in str(e)
    else:
        raise AssertionError("n_inputs is the task's to set")


def test_post_evaluate_one_or_many_genomes_on_common_trials():
    sphere = make_task("sphere", dim=3, noise_std=1.0)
    thetas = jnp.array([[1.0, 2.0, 0.0], [0.0, 0.0, 1.0]])
    key = jax.random.key(0)
    fit, comps = post_evaluate(sphere, thetas, key, 64)
    assert fit.shape == (2, 64) and comps["true"].shape == (2, 64) and np.all(np.std(np.asarray(fit), axis=1) > 0.5)
    np.testing.assert_allclose(np.asarray(comps["true"]), [[-5.0] * 64, [-1.0] * 64])
    one, _ = post_evaluate(sphere, thetas[1], key, 64)  # a single genome meets the same trials
    assert one.shape == (64,)
    np.testing.assert_allclose(np.asarray(one), np.asarray(fit[1]), rtol=1e-6, atol=1e-6)
    # the noise is common to both genomes: fitness differences are the true ones
    np.testing.assert_allclose(np.asarray(fit[0] - fit[1]), -4.0, rtol=1e-5)  # f32 sums of O(1) terms
    batched, _ = post_evaluate(sphere, thetas, key, 64, batch_size=16)
    np.testing.assert_allclose(np.asarray(batched), np.asarray(fit), rtol=1e-6, atol=1e-6)
    for bad, match in ((dict(thetas=jnp.zeros(4)), "thetas must be"), (dict(n_trials=0), "n_trials"),
                       (dict(batch_size=0), "batch_size")):  # fmt: skip
        kw = dict(thetas=thetas, n_trials=2) | bad
        with pytest.raises(ValueError, match=match):
            post_evaluate(sphere, key=key, **kw)
