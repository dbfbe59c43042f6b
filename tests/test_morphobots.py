"""Morphobot phototaxis task and social learning (Ben Zion et al. 2023, Figs. 6-7); the
experiments are studies (tests/test_morphobots_studies.py)."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_swarm import experiment, struct
from evojax_swarm.physics import active2d as a
from evojax_swarm.tasks import TASKS
from evojax_swarm.tasks import social_learning as sl
from evojax_swarm.tasks.morphobots import (
    Phototaxis,
    byte_weights,
    diffusion_limited_fraction,
    perceptron_go,
    persistence_time,
    phototaxis_system,
    placement_sites,
    random_placement,
    run_and_tumble_diffusion,
    scaled_arena,
    tau_run_for_persistence,
)

R = a.constants.MORPHOBOT_RADIUS


# -- the phototaxis task -----------------------------------------------------------------


def _small_task(**kw):
    return Phototaxis(**{"n_agents": 16, "n_steps": 20, "scale_with_agents": True, **kw})


def test_phototaxis_is_registered_with_the_papers_perceptron():
    assert TASKS["phototaxis"] is Phototaxis
    task = Phototaxis()
    assert (task.obs_dim, task.act_dim, task.dim, task.team_size) == (1, 1, 2, 1)
    assert task.arena == (1.5, 0.36)
    assert scaled_arena(256) == pytest.approx((3.0, 0.72))


def test_phototaxis_fitness_rewards_stopping_in_the_light():
    task = _small_task(n_steps=150)
    run = jax.jit(jax.vmap(task.evaluate, (None, 0)))
    thetas = jnp.array([[[-2.0, 1.0]], [[2.0, 1.0]]])  # stop in the light / never stop
    ev = run(jax.random.key(3), thetas)
    assert float(ev.fitness[0, 0]) > float(ev.fitness[1, 0])
    np.testing.assert_allclose(ev.fitness, ev.components["lit_fraction"])
    lit = np.asarray(ev.components["lit_fraction"])
    assert np.all((lit >= 0) & (lit <= 1)) and np.all(np.asarray(ev.components["overflow"]) == 0)
    # one compiled generation through the trainer, and none on the next: tests/test_tasks.py


def test_a_sweep_over_traced_physics_is_one_compile():
    task = _small_task(n_steps=30)
    base = task.physics()
    sweep = jax.tree.map(lambda *x: jnp.stack(x), base,
                         struct.replace(base, k_rep=jnp.float32(6.25), stopped_mobility=jnp.float32(0.1)),
                         struct.replace(base, pivot_reversal_rate=jnp.float32(5.65), kappa=-base.kappa))  # fmt: skip
    run = jax.jit(jax.vmap(task.evaluate_with, (None, None, 0)))
    thetas = jnp.array([[-2.0, 1.0]])
    first = run(jax.random.key(1), thetas, sweep)
    assert first.fitness.shape == (3, 1) and np.all(np.isfinite(first.fitness))
    run(jax.random.key(1), thetas, jax.tree.map(lambda x: x * 1.1, sweep))  # other values: no recompile
    assert run._cache_size() == 1
    # the task's own evaluate is the sweep's first entry
    one = jax.jit(task.evaluate)(jax.random.key(1), thetas)
    np.testing.assert_allclose(one.fitness[0], first.fitness[0, 0], rtol=1e-5)


def test_default_scenario_builds_and_renders(tmp_path):
    raw = experiment.apply_overrides(
        experiment.load_scenario("phototaxis"),
        ["generations=1", "chunk=1", "task.n_steps=10", "task.n_agents=16", "task.scale_with_agents=true",
         "strategy.pop_size=2", "strategy.n_parents=1", "strategy.elitism=0"],
    )  # fmt: skip
    ex = experiment.build(raw)
    assert ex.task.design == "fronter" and ex.strategy.bits == 8
    summary = experiment.run(ex, tmp_path)
    assert summary["pictures"] and all(p.endswith(".png") for p in summary["pictures"])
    assert (tmp_path / "phototaxis_best.png").stat().st_size > 10_000


def test_openai_es_scenario_builds():
    ex = experiment.build(experiment.load_scenario("phototaxis_openai_es"))
    assert ex.strategy.pop_size == 16 and ex.task.dim == 2


# -- policies, placement, the diffusion-limited prediction ------------------------------------


def test_random_byte_policies_stop_in_the_dark_half_the_time_and_are_correct_one_in_eight():
    k = np.arange(256)
    w = byte_weights(np.stack(np.meshgrid(k, k, indexing="ij"), -1).reshape(-1, 2))
    stop_dark = ~perceptron_go(w, jnp.zeros(len(w)))
    correct = sl.correct_policy(w)
    assert abs(float(stop_dark.mean()) - 0.5) < 0.01
    assert abs(float(correct.mean()) - 1 / 8) < 0.01
    assert byte_weights(0) == -1.0 and byte_weights(255) == 1.0


def test_random_placement_has_no_overlaps_and_stays_inside():
    n, d = 64, 1.5
    pos = np.asarray(jax.jit(lambda k: random_placement(k, placement_sites(n, d), n))(jax.random.key(0)))
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + np.eye(n)
    assert dist.min() >= 2 * R
    assert np.linalg.norm(pos, axis=1).max() < d / 2 - R


def test_diffusion_limited_fraction_starts_at_sigma_and_fills_up():
    d = run_and_tumble_diffusion()
    assert d * 1e4 == pytest.approx(9.0, rel=0.01)  # the closed form of tests/test_active2d_run_tumble.py
    t = np.array([0.0, 60.0, 600.0, 1e5])
    f = diffusion_limited_fraction(t, d, 0.726, 0.18)
    assert f[0] == pytest.approx((0.18 / 0.726) ** 2, rel=1e-3)
    assert np.all(np.diff(f) > 0) and f[-1] > 0.999
    assert persistence_time(tau_run_for_persistence(18.0)) == pytest.approx(18.0)


# -- social learning ------------------------------------------------------------------------


def _swarm(communication, inherit=False):
    spec, params = phototaxis_system(4, "fronter", neighbours="grid")
    pos = np.array([[0.0, 0.0], [0.05, 0.0], [0.25, 0.0], [0.25, 0.069]], np.float32)
    world = a.init_world(jax.random.key(0), spec, params, pos)
    lspec = sl.make_learning_spec(spec, communication=communication)
    weights = jnp.array([[0.1, 0.1], [0.2, 0.2], [0.3, 0.3], [0.4, 0.4]])
    swarm = sl.init_swarm(jax.random.key(1), world, lspec, weights, sl.LearningRule.make(inherit_reward=inherit))
    return struct.replace(swarm, reward=jnp.array([0.2, 0.8, 0.9, 0.1]), samples=jnp.array([5.0, 6.0, 7.0, 8.0]))


@pytest.mark.parametrize("communication", ["grid", "dense"])
def test_a_robot_adopts_a_better_neighbours_policy_within_range_only(communication):
    """Robot 0 hears robot 1 (5 cm, reward 0.8 > 0.2) but not robot 2 (25 cm, 0.9);
    robot 3 hears robot 2 at 6.9 cm; robots 1 and 2 hear nobody better."""
    out = jax.jit(sl.social_update)(_swarm(communication))
    np.testing.assert_allclose(out.weights, [[0.2, 0.2], [0.2, 0.2], [0.3, 0.3], [0.3, 0.3]])
    np.testing.assert_array_equal(out.adoptions, [1, 0, 0, 1])
    np.testing.assert_allclose(out.reward, [0.0, 0.8, 0.9, 0.0])  # adopters restart eq. 6
    np.testing.assert_allclose(out.samples, [0.0, 6.0, 7.0, 0.0])
    assert not bool(out.comm_overflow)


def test_an_adopter_can_inherit_the_senders_reward():
    out = jax.jit(sl.social_update)(_swarm("grid", inherit=True))
    np.testing.assert_allclose(out.reward, [0.8, 0.8, 0.9, 0.9])
    np.testing.assert_allclose(out.samples, [6.0, 6.0, 7.0, 7.0])


def test_equal_rewards_and_distance_beyond_range_change_nothing():
    swarm = _swarm("grid")
    swarm = struct.replace(swarm, reward=jnp.full(4, 0.5))
    out = jax.jit(sl.social_update)(swarm)
    np.testing.assert_allclose(out.weights, swarm.weights)
    far = struct.replace(_swarm("grid"), world=struct.replace(swarm.world, position=swarm.world.position * 10))
    np.testing.assert_allclose(jax.jit(sl.social_update)(far).weights, swarm.weights)


def test_reward_is_the_mean_of_the_light_samples_then_a_running_mean():
    """Eq. 6: rho = (1/M) sum P_k over the first M samples, then a running mean of horizon M."""
    swarm = _swarm("dense")
    swarm = struct.replace(swarm, reward=jnp.zeros(4), samples=jnp.zeros(4), rule=sl.LearningRule.make(window=4))
    readings = [1.0, 0.0, 1.0, 1.0, 0.0]
    for p in readings:
        swarm = sl.measure(swarm, jnp.full(4, p))
    expected = np.mean(readings[:4]) + (0.0 - np.mean(readings[:4])) / 4
    np.testing.assert_allclose(swarm.reward, expected, rtol=1e-6)


def test_learning_period_runs_vmapped_and_jitted():
    spec, params = phototaxis_system(16, "aligner", arena_diameter=0.75, spot_diameter=0.18)
    lspec = sl.make_learning_spec(spec, sense_every=5)
    sites = placement_sites(16, 0.75)

    def init(key):
        world = a.init_world(key, spec, params, random_placement(key, sites, 16))
        return sl.init_swarm(key, world, lspec)

    swarms = jax.vmap(init)(jax.random.split(jax.random.key(0), 2))
    step = jax.jit(jax.vmap(sl.learning_period, (0, 0, None)))
    keys = jax.random.split(jax.random.key(1), 2)
    for _ in range(3):
        swarms = step(keys, swarms, params)
    assert swarms.weights.shape == (2, 16, 2)
    assert np.all((np.asarray(swarms.reward) >= 0) & (np.asarray(swarms.reward) <= 1))
    assert np.all(np.asarray(swarms.samples) == 3)
    assert step._cache_size() == 1


def test_swarms_with_different_rules_are_one_batch_and_each_runs_as_alone():
    """The rule is traced: a vmapped batch of (default, inherit, M = 4 with a noisy sensor)
    swarms is one executable and gives each swarm what it gives alone."""
    spec, params = phototaxis_system(16, "fronter", arena_diameter=0.75, spot_diameter=0.18)
    lspec = sl.make_learning_spec(spec, sense_every=5, noisy_sensor=True)
    world = a.init_world(jax.random.key(0), spec, params, random_placement(jax.random.key(0), placement_sites(16, 0.75), 16))
    rules = [sl.LearningRule.make(), sl.LearningRule.make(inherit_reward=True), sl.LearningRule.make(4, sensor_noise=0.3)]
    alone = [sl.init_swarm(jax.random.key(1), world, lspec, rule=r) for r in rules]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *alone)
    keys = jax.random.split(jax.random.key(2), 20)
    run = jax.jit(lambda s: jax.lax.scan(lambda s, k: (sl.learning_period(k, s, params), None), s, keys)[0])
    out = jax.jit(jax.vmap(run))(batch)
    for i, one in enumerate(alone):
        np.testing.assert_allclose(out.reward[i], run(one).reward, rtol=1e-5, atol=1e-6)
    assert float(jnp.max(out.samples[2])) == 4.0 and float(jnp.max(out.samples[0])) == 20.0  # M bounds the count
    with pytest.raises(ValueError, match="noisy_sensor"):
        sl.init_swarm(jax.random.key(1), world, sl.make_learning_spec(spec), rule=sl.LearningRule.make(sensor_noise=0.1))


# -- the active2d scaling benchmark ---------------------------------------------------------


def test_scaling_benchmark_goals_from_measurements():
    import importlib.util
    import pathlib
    import sys

    path = pathlib.Path(__file__).resolve().parent.parent / "benchmarks" / "active2d_scaling.py"
    spec = importlib.util.spec_from_file_location("active2d_scaling", path)
    bench = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = bench  # its dataclasses look their module up there
    try:
        spec.loader.exec_module(bench)
    finally:
        del sys.modules[spec.name]

    def rec(impl, n, b, rate):
        return {"impl": impl, "n_agents": n, "batch": b, "run_s": 1.0, "agent_steps_per_s": rate,
                "ns_per_agent_step": 1e9 / rate}  # fmt: skip

    lines = [rec("active2d-grid", 512, 1, 1e8), rec("active2d-grid", 8192, 1, 0.8e8),
             rec("jax-md-brownian", 512, 1, 2e7), rec("active2d-grid", 8192, 64, 1.2e9)]  # fmt: skip
    g = bench.goals(lines)
    assert g["cost_growth_512_8192"] == pytest.approx(1.25) and g["flatness_goal_met"]
    assert g["speedup_vs_jax_md"] == {"1x512": pytest.approx(5.0)} and g["speedup_goal_met"]
    # issue 26's goal at 64 x 8192 is 3e9 agent-steps/s (issue 3's was 1e9)
    assert not g["throughput_goal_met"]
    assert bench.goals(lines[:-1] + [rec("active2d-grid", 8192, 64, 3.2e9)])["throughput_goal_met"]


@pytest.mark.slow
def test_scaling_benchmark_runs_quick(tmp_path):
    import subprocess
    import sys

    subprocess.run([sys.executable, "benchmarks/active2d_scaling.py", "--quick", "--out", str(tmp_path)], check=True)
    lines = [json.loads(line) for line in open(next(tmp_path.glob("*.jsonl")))]
    assert any(r.get("impl") == "active2d-grid" and "agent_steps_per_s" in r for r in lines)
