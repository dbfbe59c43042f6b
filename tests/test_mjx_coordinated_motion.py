"""The coordinated-motion task (Baldassarre et al. 2006): structure, motor commands, front inversion.

One compiled generation through the trainer, and no recompile on the second, is
tests/test_tasks.py's (every registered task, from its quick scenario); the trainer's
episode of several genomes, its fitness bounds (eq. 3) and its recording are
tests/test_replay.py's.
"""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import evojax_swarm.tasks.coordinated_motion  # noqa: F401  (registers the task)
from evojax_swarm.experiment import build, load_scenario
from evojax_swarm.tasks import TASKS, make_task
from evojax_swarm.tasks.coordinated_motion import CoordinatedMotion


def test_registered_with_the_paper_structure():
    task = make_task("coordinated_motion")
    assert isinstance(task, CoordinatedMotion) and "coordinated_motion" in TASKS
    assert (task.obs_dim, task.act_dim, task.dim, task.team_size) == (4, 2, 10, 1)
    assert task.policy.activation == "sigmoid"
    assert task.n_substeps == 10
    # D_M(T) = w_M r_w T dt: one s-bot at full speed for 15 s
    assert math.isclose(task.max_distance, 3.375 * task.geometry.wheel_radius * 15.0, rel_tol=1e-9)
    assert math.isclose(task.geometry.k, task.geometry.wheel_radius / task.geometry.wheel_distance)
    with pytest.raises(ValueError, match="8 s-bots"):
        CoordinatedMotion(formation="star", n_agents=4)
    with pytest.raises(ValueError, match="whole multiple"):
        CoordinatedMotion(control_dt=0.1, physics_dt=0.03)


def test_motor_commands_and_front_inversion():
    task = CoordinatedMotion()
    actions = jnp.array([[1.0, 0.5], [1.0, 0.5], [0.0, 0.0], [0.75, 0.25]])
    front = jnp.array([1.0, -1.0, 1.0, 1.0])
    ctrl = np.asarray(task.motor_commands(actions, front))
    w = 3.375
    np.testing.assert_allclose(ctrl[0], [w, 0.0, task.geometry.k * w], atol=1e-6)
    np.testing.assert_allclose(ctrl[1], [0.0, -w, task.geometry.k * w], atol=1e-6)  # swapped and negated
    np.testing.assert_allclose(ctrl[2], [-w, -w, 0.0], atol=1e-6)
    np.testing.assert_allclose(ctrl[3], [w / 2, -w / 2, task.geometry.k * w], atol=1e-6)


def test_scenario_is_the_papers_ga():
    exp = build(load_scenario("coordinated_motion"))
    s = exp.strategy
    assert (s.pop_size, s.n_parents, s.encoding, s.bits, s.lo, s.hi) == (100, 20, "binary", 10, -10.0, 10.0)
    assert (s.crossover, s.bit_mutation, s.elitism) == ("none", "resample", 0)
    assert math.isclose(float(exp.trainer.params.mutation_rate), 0.03, rel_tol=1e-6)
    assert exp.trainer.n_trials == 5 and exp.config["generations"] == 100
    assert exp.task.n_steps == 150 and exp.task.n_agents == 4 and exp.task.formation == "line"


def test_front_inversion_triggers_once_per_excursion():
    task = CoordinatedMotion(rotation_limit=True)
    front, inversions, armed = jnp.ones(2), jnp.zeros(2, jnp.int32), jnp.ones(2, bool)
    fronts = []
    # s-bot 0 turns to the limit, stays there, comes back, goes to the other limit;
    # s-bot 1 never gets near it.
    for deg in (90, 170, 176, 179, 179, 172, 160, 120, -178):
        angle = jnp.radians(jnp.array([deg, 30.0]))
        front, inversions, armed = task.front_inversion(front, inversions, armed, angle)
        fronts.append(float(front[0]))
    assert fronts == [1, 1, -1, -1, -1, -1, -1, -1, 1]
    assert inversions.tolist() == [2, 0] and float(front[1]) == 1
