"""PSO and noise-resistant PSO against hand computations, on the jitted path."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_swarm import struct
from evojax_swarm.strategies.noise_resistant_pso import NoiseResistantPSO, fold_reevaluation
from evojax_swarm.strategies.pso import (
    PSO,
    PSOParams,
    acceleration_weights,
    local_best,
    position_step,
    ring_neighbours,
    stop_at_walls,
    velocity_step,
    velocity_update,
)

T, F = True, False


# -- neighbourhoods ------------------------------------------------------------
def test_ring_of_five_one_each_side():
    expected = np.array(
        [
            [T, T, F, F, T],
            [T, T, T, F, F],
            [F, T, T, T, F],
            [F, F, T, T, T],
            [T, F, F, T, T],
        ]
    )
    np.testing.assert_array_equal(jax.jit(ring_neighbours, static_argnums=(0, 1))(5, 1), expected)
    assert bool(jnp.all(ring_neighbours(5, 2)))  # 2k + 1 >= n: everyone


def test_local_best_on_the_ring():
    pbest_pos = jnp.arange(5.0)[:, None] * jnp.ones((1, 2))  # row j identifies particle j
    pbest_fit = jnp.array([3.0, 1.0, 4.0, 1.0, 5.0])
    lbest = jax.jit(local_best)(pbest_pos, pbest_fit, ring_neighbours(5, 1))
    # i=0 hears {4,0,1}: 5,3,1 -> 4; i=1 {0,1,2}: 3,1,4 -> 2; i=2 {1,2,3} -> 2;
    # i=3 {2,3,4}: 4,1,5 -> 4; i=4 {3,4,0}: 1,5,3 -> 4
    np.testing.assert_array_equal(lbest[:, 0], [4, 2, 2, 4, 4])


def test_local_best_ties_and_unscored_neighbourhoods():
    pbest_pos = jnp.arange(4.0)[:, None]
    # 0 and 1 tie -> the lower index leads; particles 2, 3 only hear unscored ones.
    pbest_fit = jnp.array([2.0, 2.0, -jnp.inf, -jnp.inf])
    nb = jnp.array([[T, T, F, F], [T, T, F, F], [F, F, T, T], [F, F, T, T]])
    lbest = jax.jit(local_best)(pbest_pos, pbest_fit, nb)
    np.testing.assert_array_equal(lbest[:, 0], [0, 0, 2, 3])  # unscored: own memory


# -- motion ----------------------------------------------------------------------
def test_velocity_update_by_hand():
    x, v = jnp.array([1.0, -2.0]), jnp.array([0.5, 0.5])
    p, l = jnp.array([2.0, 0.0]), jnp.array([0.0, 1.0])
    r1, r2 = jnp.array([0.5, 0.25]), jnp.array([1.0, 0.0])
    params = PSOParams(inertia=0.6, c_personal=2.0, c_social=2.0, v_max=10.0)
    update = jax.jit(velocity_update)
    # v0 = 0.6*.5 + 2*.5*(2-1) + 2*1*(0-1) = -0.7 ; v1 = 0.3 + 2*.25*(0+2) + 0 = 1.3
    np.testing.assert_allclose(update(x, v, p, l, r1, r2, params), [-0.7, 1.3], rtol=1e-6)
    clamped = update(x, v, p, l, r1, r2, struct.replace(params, v_max=1.0))
    np.testing.assert_allclose(clamped, [-0.7, 1.0], rtol=1e-6)


def test_acceleration_weights_are_uniform_and_fresh_per_key():
    draw = jax.jit(acceleration_weights, static_argnums=1)
    r1, r2 = draw(jax.random.key(0), (200, 500))
    for r in (r1, r2):
        r = np.asarray(r, np.float64)
        assert r.min() >= 0.0 and r.max() < 1.0
        assert abs(r.mean() - 0.5) < 0.005 and abs(r.var() - 1 / 12) < 0.002
        np.testing.assert_allclose(np.histogram(r, bins=10, range=(0, 1))[0] / r.size, 0.1, atol=0.005)
    assert abs(np.corrcoef(np.ravel(r1), np.ravel(r2))[0, 1]) < 0.01
    assert abs(np.corrcoef(np.ravel(r1[:, :-1]), np.ravel(r1[:, 1:]))[0, 1]) < 0.01  # neighbours
    s1, _ = draw(jax.random.key(1), (200, 500))
    assert abs(np.corrcoef(np.ravel(r1), np.ravel(s1))[0, 1]) < 0.01
    assert np.mean(np.asarray(r1) == np.asarray(s1)) < 0.001


def test_walls_clip_the_move_and_stop_the_component_that_hit():
    params = PSOParams(inertia=1.0, c_personal=0.0, c_social=0.0, v_max=10.0)  # pure inertia
    x, v = jnp.array([[9.5, 0.0, -9.0]]), jnp.array([[1.0, -1.0, -3.0]])
    step = jax.jit(velocity_step, static_argnums=(6, 7))
    x1 = position_step(x, v, -10.0, 10.0)
    np.testing.assert_allclose(x1, [[10.0, -1.0, -10.0]])  # clipped to the box
    v1 = step(jax.random.key(1), x1, v, x1, x1, params, -10.0, 10.0)
    np.testing.assert_allclose(v1, [[0.0, -1.0, 0.0]])  # stopped at the walls, free inside
    np.testing.assert_allclose(position_step(x1, v1, -10.0, 10.0), [[10.0, -2.0, -10.0]])
    np.testing.assert_array_equal(stop_at_walls(jnp.array([10.0, 10.0, -10.0]), jnp.array([1.0, -1.0, 1.0]), -10, 10), [0.0, -1.0, 1.0])


def test_global_shortcut_matches_the_all_to_all_mask():
    pso = PSO(dim=3, pop_size=6, topology="global")
    params = pso.default_params()
    state = pso.init(jax.random.key(0), params)
    tell = jax.jit(pso.tell)
    for i in range(3):
        genomes, state = pso.ask(jax.random.key(i), state, params)
        fitness = -jnp.sum(genomes**2, axis=1)
        short, _ = tell(jax.random.key(10 + i), genomes, fitness, state, params)
        masked, _ = tell(jax.random.key(10 + i), genomes, fitness, state, params, neighbours=jnp.ones((6, 6), bool))
        for a, b in zip(jax.tree.leaves(short), jax.tree.leaves(masked)):
            np.testing.assert_array_equal(a, b)
        state = short


def test_one_tell_against_hand_update():
    """Global topology, 3 particles, 2 dims: pbest, lbest and the move through ``tell``."""
    pso = PSO(dim=2, pop_size=3, topology="global")
    params = pso.default_params()
    assert params.v_max == 10.0  # half the default box [-10, 10]
    state = pso.init(jax.random.key(0), params)
    x = np.array([[1.0, 2.0], [-1.0, 0.5], [3.0, -3.0]], np.float32)
    v = np.array([[0.5, -0.5], [0.0, 1.0], [2.0, 2.0]], np.float32)
    old_pbest = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]], np.float32)
    state = struct.replace(
        state,
        positions=jnp.asarray(x),
        velocities=jnp.asarray(v),
        pbest_pos=jnp.asarray(old_pbest),
        pbest_fit=jnp.array([-4.0, -1.0, -0.5]),
    )
    fitness = jnp.array([-3.0, -2.0, jnp.nan])  # 0 improves; 1 is worse; 2 failed
    key = jax.random.key(7)
    new, metrics = jax.jit(pso.tell)(key, jnp.asarray(x), fitness, state, params)

    pbest = np.array([x[0], old_pbest[1], old_pbest[2]])
    np.testing.assert_array_equal(new.pbest_pos, pbest)
    np.testing.assert_array_equal(new.pbest_fit, [-3.0, -1.0, -0.5])
    lbest = np.broadcast_to(old_pbest[2], (3, 2))  # the best memory is particle 2's
    r1, r2 = map(np.asarray, acceleration_weights(key, (3, 2)))  # what tell draws from its key
    vel = np.clip(0.6 * v + 2.0 * r1 * (pbest - x) + 2.0 * r2 * (lbest - x), -10.0, 10.0)
    np.testing.assert_allclose(new.velocities, vel, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(new.positions, x)  # where they were evaluated ...
    moved, _ = jax.jit(pso.ask)(jax.random.key(8), new, params)  # ... and where they go next
    np.testing.assert_allclose(moved, np.clip(x + vel, -10, 10), rtol=1e-5, atol=1e-6)
    # best-ever personal best: particle 2's memory
    np.testing.assert_array_equal(new.best_theta, old_pbest[2])
    assert float(new.best_fitness) == -0.5
    assert float(metrics["pbest_improved_fraction"]) == pytest.approx(1 / 3)


def test_personal_best_needs_strictly_better_and_finite():
    pso = PSO(dim=1, pop_size=4, topology="ring")
    params = pso.default_params()
    state = pso.init(jax.random.key(1), params)
    never_scored = float(state.pbest_pos[2, 0])
    tell = jax.jit(pso.tell)
    g0 = jnp.array([[1.0], [2.0], [3.0], [4.0]])
    state, _ = tell(jax.random.key(2), g0, jnp.array([1.0, jnp.nan, jnp.inf, -jnp.inf]), state, params)
    np.testing.assert_array_equal(state.pbest_fit, [1.0, -jnp.inf, -jnp.inf, -jnp.inf])
    assert float(state.best_fitness) == 1.0 and float(state.best_theta[0]) == 1.0
    g1 = jnp.array([[5.0], [6.0], [7.0], [8.0]])
    state, _ = tell(jax.random.key(3), g1, jnp.array([1.0, 0.5, jnp.nan, 2.0]), state, params)
    # a tie keeps the old memory; NaN never enters; finite beats -inf
    np.testing.assert_array_equal(state.pbest_pos[:, 0], [1.0, 6.0, never_scored, 8.0])
    np.testing.assert_array_equal(state.pbest_fit, [1.0, 0.5, -jnp.inf, 2.0])
    assert float(state.best_fitness) == 2.0 and float(state.best_theta[0]) == 8.0
    assert np.all(np.isfinite(state.positions)) and np.all(np.isfinite(state.velocities))


def test_given_neighbourhood_replaces_the_state_and_adds_self():
    pso = PSO(dim=1, pop_size=3, topology="given")
    params = pso.default_params()
    state = pso.init(jax.random.key(0), params)
    np.testing.assert_array_equal(state.neighbours, np.eye(3, dtype=bool))
    genomes, state = pso.ask(jax.random.key(1), state, params)
    with pytest.raises(ValueError, match="given"):
        pso.tell(jax.random.key(2), genomes, jnp.zeros(3), state, params)
    mask = jnp.array([[F, T, F], [F, F, F], [T, F, F]])
    state, _ = jax.jit(pso.tell)(jax.random.key(2), genomes, jnp.zeros(3), state, params, neighbours=mask)
    np.testing.assert_array_equal(state.neighbours, np.array([[T, T, F], [F, T, F], [T, F, T]]))


def test_structure_is_validated():
    with pytest.raises(ValueError):
        PSO(dim=2, topology="star")
    with pytest.raises(ValueError):
        PSO(dim=2, lo=1.0, hi=1.0)
    with pytest.raises(ValueError):
        PSO(dim=2, ring_k=0)


# -- noise-resistant PSO ----------------------------------------------------------
def test_running_mean_fold():
    agg, n = jax.jit(fold_reevaluation)(
        jnp.array([-jnp.inf, 2.0, 2.0, -jnp.inf]), jnp.array([0, 1, 3, 2]), jnp.array([5.0, 0.0, 4.0, 1.0])
    )
    # empty record -> the sample; (2*1+0)/2; (2*3+4)/4; a dead record stays dead
    np.testing.assert_array_equal(agg, [5.0, 1.0, 2.5, -jnp.inf])
    np.testing.assert_array_equal(n, [1, 2, 4, 3])


def test_noise_resistant_personal_best_over_a_sequence():
    nr = NoiseResistantPSO(dim=1, pop_size=2, topology="global")
    assert nr.evals_per_generation == 4
    params = nr.default_params()
    state = nr.init(jax.random.key(0), params)
    ask, tell = jax.jit(nr.ask), jax.jit(nr.tell)
    nan, inf = jnp.nan, jnp.inf
    # particle 0 rows: (new score, re-evaluation of its personal best);
    # particle 1 always scores -10 (new) / -10 (re), so it never leads.
    sequence = [
        (1.0, 2.0, "keep", 2.0, 1),  # fold: n=0 -> 2;          1 < 2 keeps
        (1.5, 0.0, "new", 1.5, 1),  # fold (2*1+0)/2 = 1;       1.5 > 1 replaces
        (0.0, 3.0, "keep", 2.25, 2),  # fold (1.5+3)/2 = 2.25
        (nan, 1.25, "keep", 5.75 / 3, 3),  # fold (2.25*2+1.25)/3; NaN never replaces
        (inf, nan, "keep", -inf, 4),  # +inf is a failure too; failed re-eval kills the record
        (0.5, 9.0, "new", 0.5, 1),  # anything finite beats -inf
    ]
    pbest0 = np.asarray(state.pbest_pos[0])  # the initial, never-scored memory
    for i, (new_score, re_score, verdict, agg, count) in enumerate(sequence):
        genomes, state = ask(jax.random.key(10 + i), state, params)
        assert genomes.shape == (4, 1)
        np.testing.assert_array_equal(genomes[2:], state.pbest_pos)  # re-evaluation rows
        fitness = jnp.array([new_score, -10.0, re_score, -10.0])
        if verdict == "new":
            pbest0 = np.asarray(genomes[0])
        state, metrics = tell(jax.random.key(20 + i), genomes, fitness, state, params)
        np.testing.assert_allclose(state.pbest_fit[0], agg, rtol=1e-6, err_msg=str(i))
        assert int(state.pbest_count[0]) == count, i
        np.testing.assert_array_equal(state.pbest_pos[0], pbest0)
        leader = 0 if agg > -10.0 else 1
        np.testing.assert_array_equal(nr.best(state)[0], state.pbest_pos[leader])
        assert float(nr.best(state)[1]) == pytest.approx(float(state.pbest_fit[leader]))
        assert not np.any(np.isnan(np.asarray(state.pbest_fit)))


def test_noise_resistant_first_iteration_scores_two_draws():
    nr = NoiseResistantPSO(dim=3, pop_size=4)
    params = nr.default_params()
    state = nr.init(jax.random.key(3), params)
    genomes, _ = nr.ask(jax.random.key(4), state, params)
    assert not np.allclose(genomes[:4], genomes[4:])  # two independent uniform draws
    assert np.all((np.asarray(genomes) >= nr.lo) & (np.asarray(genomes) <= nr.hi))
    np.testing.assert_array_equal(state.pbest_count, 0)
