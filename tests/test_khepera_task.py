"""Khepera obstacle avoidance task: 22 weights, Phi in [0, 1], the three team
mappings of Pugh et al.'s scenarios, and neighbourhoods through the trainer.

One compiled generation through the trainer, and no recompile on the second, is
tests/test_tasks.py's (every registered task, from its quick scenario)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_swarm import Trainer, make_strategy, make_task
from evojax_swarm.experiment import build, load_scenario

NAME = "khepera_obstacle_avoidance"


def _straight_controller(task):
    """Both motors saturated forward whatever the inputs: full speed, straight."""
    theta = np.zeros(task.dim, np.float32)
    theta[-2:] = 10.0  # the two biases (perceptron layout: W then b)
    return jnp.asarray(theta)


def test_controller_has_22_weights():
    task = make_task(NAME)
    assert task.dim == 22 and task.obs_dim == 10 and task.act_dim == 2


@pytest.mark.parametrize("arena", ["open", "maze"])
def test_phi_bounds_and_straight_runner(arena):
    task = make_task(NAME, arena=arena, n_steps=60)
    ev = jax.jit(jax.vmap(task.evaluate, (0, None)))(jax.random.split(jax.random.key(0), 8),
                                                      _straight_controller(task)[None])
    phi = np.asarray(ev.fitness)
    assert np.all((phi >= 0) & (phi <= 1))
    # full speed straight: V = 1 and 1 - sqrt(dv) = 1, so Phi = 1 - i on average
    np.testing.assert_allclose(np.asarray(ev.components["speed"]), 1.0, atol=1e-3)
    np.testing.assert_allclose(phi, np.asarray(ev.components["clearance"]), atol=1e-3)
    # the robot is stopped by a wall within 6 s somewhere: it then sees it
    assert float(np.min(ev.components["clearance"])) < 1.0
    assert np.all(np.asarray(ev.components["overflow"]) == 0)


def test_team_mappings_of_the_three_scenarios():
    s1 = make_task(NAME, n_agents=1, n_steps=10)
    partner = tuple(float(x) for x in _straight_controller(s1))
    s2 = make_task(NAME, n_agents=2, n_fixed=1, fixed_controller=partner, n_steps=10)
    s3 = make_task(NAME, n_agents=2, heterogeneous=True, n_steps=10)
    assert (s1.team_size, s2.team_size, s3.team_size) == (1, 1, 2)
    rp = np.asarray(s2.robot_params(jnp.zeros((1, 22))))
    assert rp.shape == (2, 22) and np.all(rp[0] == 0) and np.allclose(rp[1], partner)
    ev = jax.jit(s3.evaluate)(jax.random.key(0), jnp.zeros((2, 22)))
    assert ev.fitness.shape == (2,)
    with pytest.raises(ValueError):
        make_task(NAME, n_agents=2, n_fixed=1, fixed_controller=(1.0, 2.0))


# Fast coverage: tests/test_tasks.py (a heterogeneous team through the trainer, no
# recompile), tests/test_strategies.py (every strategy through the trainer),
# test_phi_bounds_and_straight_runner (no overflow).
@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["ga", "noise_resistant_pso"])
def test_one_compiled_generation_and_no_recompile(strategy):
    task = make_task(NAME, n_agents=2, heterogeneous=True, n_steps=20)
    extra = dict(n_parents=2, encoding="real") if "ga" in strategy else {}
    strat = make_strategy(strategy, dim=task.dim, pop_size=4, **extra)
    trainer = Trainer(strat, task, chunk=2)
    state = trainer.init(jax.random.key(0))
    state, hist = trainer.run(state, 2)
    state, hist2 = trainer.run(state, 2)
    assert trainer.compiled_chunks == 1
    assert int(state.evaluations) == 4 * strat.evals_per_generation
    assert np.all(np.isfinite(hist["fitness_mean"])) and np.all(hist2["mean/overflow"] == 0)


def test_distributed_pso_gets_neighbours_from_positions():
    task = make_task(NAME, n_agents=4, heterogeneous=True, n_steps=10, arena_size=1.2,
                     neighbourhood="closest", k_closest=2)
    strat = make_strategy("pso", dim=task.dim, pop_size=8, topology="given")
    trainer = Trainer(strat, task)
    state = trainer.init(jax.random.key(0))
    state, _ = trainer.generation(state)
    nb = np.asarray(state.strategy_state.neighbours)
    assert nb.shape == (8, 8)
    assert np.all(nb.sum(1) == 3)  # self + 2 closest, within its own arena (team of 4)
    assert not nb[:4, 4:].any() and not nb[4:, :4].any()


@pytest.mark.parametrize("scenario", ["khepera_obstacle_avoidance", "khepera_noise_scenario1",
                                      "khepera_noise_scenario3", "khepera_group_size"])
def test_scenario_files_build(scenario):
    raw = load_scenario(scenario)
    raw["task"]["n_steps"] = 5
    exp = build(raw)
    assert exp.task.dim == 22
