"""Khepera aggregation co-learning: CoM sensing and fitness on hand configurations,
the homogeneous and heterogeneous mappings, the recorded episode and its picture.

One compiled generation through the trainer, and no recompile on the second, is
tests/test_tasks.py's (every registered task, from its quick scenario)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_swarm import Trainer, make_strategy, make_task
from evojax_swarm.experiment import build, load_scenario
from evojax_swarm.tasks.khepera import KheperaWorld
from evojax_swarm.physics.active2d import diffdrive
from evojax_swarm.tasks.khepera_aggregation import centre_of_mass, group_fitness, individual_fitness

NAME = "khepera_aggregation"
R = 0.4

# robot 0 at the origin facing +y; 1 and 2 in its range, 3 out of everyone's range
POS = jnp.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.2], [0.9, 0.9]], jnp.float32)
THETA = jnp.array([np.pi / 2, 0.0, np.pi, 0.0], jnp.float32)


def test_controller_inputs_and_weights():
    task = make_task(NAME)
    assert task.obs_dim == 12 and task.act_dim == 2 and task.dim == 26  # 2 x (8 IR + 2 CoM + 2 recurrent + 1)


def test_centre_of_mass_in_the_robots_frame():
    com, count, mask = centre_of_mass(POS, THETA, R)
    np.testing.assert_array_equal(np.asarray(count), [2, 2, 2, 0])
    # robot 0: CoM of (0.1, 0) and (0, 0.2) = (0.05, 0.1) in the world; heading +y, so
    # 0.1 ahead and 0.05 to the right (y left = -0.05)
    np.testing.assert_allclose(np.asarray(com[0]), [0.1, -0.05], atol=1e-6)
    # robot 1 (facing +x): robots 0 and 2 at (-0.1, 0), (-0.1, 0.2) relative -> (-0.1, 0.1)
    np.testing.assert_allclose(np.asarray(com[1]), [-0.1, 0.1], atol=1e-6)
    # robot 2 (facing -x): 0 and 1 at (0, -0.2), (0.1, -0.2) -> (0.05, -0.2) world -> (-0.05, 0.2)
    np.testing.assert_allclose(np.asarray(com[2]), [-0.05, 0.2], atol=1e-6)
    np.testing.assert_allclose(np.asarray(com[3]), [0.0, 0.0])  # nobody in range
    # the sensor reads it in units of the range; without noise exactly com / R
    task = make_task(NAME, n_agents=4, com_noise=0.0)
    world = KheperaWorld(pose=diffdrive.Pose(position=POS, theta=THETA, overflow=jnp.asarray(False)),
                         ir=jnp.zeros((4, 8)), motor=jnp.full((4, 2), 0.5))
    obs = np.asarray(task.observe(jax.random.key(0), world))
    assert obs.shape == (4, 12)
    np.testing.assert_allclose(obs[:, 8:10], np.asarray(com) / R, atol=1e-6)
    np.testing.assert_allclose(obs[:, 10:], 0.5)


def test_individual_and_group_fitness_by_hand():
    f = np.asarray(individual_fitness(POS, THETA, R))
    n1 = 2 / 3  # robRP(i) / (N - 1)
    expect = [n1 * (1 - np.hypot(0.05, 0.1) / R), n1 * (1 - np.hypot(0.1, 0.1) / R),
              n1 * (1 - np.hypot(0.05, 0.2) / R), 0.0]
    np.testing.assert_allclose(f, expect, atol=1e-6)
    _, _, mask = centre_of_mass(POS, THETA, R)
    g = np.asarray(group_fitness(jnp.asarray(f), mask))
    # robots 0, 1, 2 all see each other: each averages the three; robot 3 alone
    np.testing.assert_allclose(g, [np.mean(expect[:3])] * 3 + [0.0], atol=1e-6)
    # a tight cluster of all robots is better than the scattered start
    tight = jnp.array([[0.0, 0.0], [0.06, 0.0], [0.0, 0.06], [0.06, 0.06]])
    assert np.all(np.asarray(individual_fitness(tight, THETA, R)) > 0.8)


def test_team_mappings_and_fitness_choice():
    homo = make_task(NAME, n_agents=4, n_steps=10)
    hetero = make_task(NAME, n_agents=4, n_steps=10, heterogeneous=True, fitness="group")
    assert (homo.team_size, hetero.team_size) == (1, 4)
    ev = jax.jit(hetero.evaluate)(jax.random.key(0), jnp.zeros((4, 26)))
    assert ev.fitness.shape == (4,)
    np.testing.assert_allclose(np.asarray(ev.fitness), np.asarray(ev.components["group"]))
    assert np.all((np.asarray(ev.components["individual"]) >= 0) & (np.asarray(ev.components["individual"]) <= 1))
    with pytest.raises(ValueError):
        make_task(NAME, fitness="both")


# Fast coverage: tests/test_tasks.py (the homogeneous mapping through the trainer, no
# recompile), test_team_mappings_and_fitness_choice (the heterogeneous episode, jitted),
# tests/test_trainer.py (teams and their episode count through the trainer).
@pytest.mark.slow
@pytest.mark.parametrize("strategy,hetero", [("ga", False), ("pso", True)])
def test_one_compiled_generation(strategy, hetero):
    task = make_task(NAME, n_agents=4, heterogeneous=hetero, n_steps=10)
    extra = dict(n_parents=2, encoding="real") if strategy == "ga" else {}
    strat = make_strategy(strategy, dim=task.dim, pop_size=8, **extra)
    trainer = Trainer(strat, task, chunk=1)
    state = trainer.init(jax.random.key(0))
    state, hist = trainer.run(state, 1)
    state, _ = trainer.run(state, 1)
    assert trainer.compiled_chunks == 1
    assert int(state.episodes) == 2 * (8 if not hetero else 2)  # heterogeneous: 4 candidates per episode
    assert np.all(np.isfinite(hist["fitness_mean"]))


@pytest.mark.parametrize("scenario", ["khepera_aggregation", "khepera_aggregation_heterogeneous"])
def test_scenario_files_build(scenario):
    raw = load_scenario(scenario)
    raw["task"]["n_steps"] = 5
    exp = build(raw)
    assert exp.task.dim == 26


def test_record_and_draw(tmp_path):
    from evojax_swarm.io.pictures import draw

    task = make_task(NAME, n_agents=4, n_steps=10, heterogeneous=True)
    rec = task.record(jax.random.key(0), jnp.zeros(26))
    assert rec["position"].shape == (11, 4, 2) and rec["heading"].shape == (11, 4)
    assert np.ndim(rec["fitness"]) == 0 and {"individual", "group", "overflow"} <= set(rec)
    # draw, not draw_best: that would record (and compile) the episode again
    # (tests/test_pictures.py tests draw_best's record-then-draw)
    paths = draw(task, rec, tmp_path, np.zeros(26, np.float32))
    assert paths == [tmp_path / f"{NAME}_best.png"] and paths[0].stat().st_size > 1000
