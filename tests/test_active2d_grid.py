"""The cell grid finds exactly the pairs and forces of the all-pairs path, and
reports, never hides, what it cannot hold."""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import struct
from evojax_swarm.physics import active2d as a

R = 0.024
K_REP = 25.0


def _random_discs(seed, n, packing, polydisperse=True):
    """Uniformly random centres (overlaps allowed) in a square of the given
    packing fraction, plus a few discs outside the grid region and out of play."""
    rng = np.random.default_rng(seed)
    radius = R * (rng.uniform(0.7, 1.0, n) if polydisperse else np.ones(n))
    side = np.sqrt(np.sum(np.pi * radius**2) / packing)
    return _scattered(rng, radius, side)


def _scattered(rng, radius, side):
    n = len(radius)
    pos = rng.uniform(0, side, (n, 2))
    pos[:3] = [[-0.5 * R, 0.3 * side], [side + 0.2 * R, side + 0.1 * R], [0.5 * side, -3 * R]]
    in_play = rng.uniform(size=n) > 0.05
    return (jnp.asarray(pos, jnp.float32), jnp.asarray(radius, jnp.float32), jnp.asarray(in_play), side)


def _grid(side, capacity):
    return a.CellGrid.covering((0.0, 0.0), (side, side), 2 * R, capacity)


@functools.partial(jax.jit, static_argnums=0)
def _grid_paths(grid, pos, rad, in_play):
    """Every grid path under one compile (one per grid):
    (candidates, touching, overflow), (forces, overflow), the cell list."""
    return (a.grid_contacts(grid, pos, rad, in_play), a.grid_contact_forces(grid, pos, rad, in_play, K_REP),
            a.build_cells(grid, pos, in_play))


def test_grid_and_dense_find_the_same_pairs_and_forces():
    # 700 discs in one square at packing fractions 0.1 to 0.8, two seeds each. The square
    # and the grid are those of packing 0.8; lower packings shrink the discs (not the
    # square), so every case has the same grid, and one compile serves all eight.
    n, densest = 700, 0.8
    side = np.sqrt(n * np.pi * 0.73 * R**2 / densest)  # <r^2> = 0.73 R^2 for r ~ U(0.7 R, R)
    cases = []
    for packing in (0.1, 0.4, 0.6, densest):
        for seed in (0, 1):
            rng = np.random.default_rng(seed)
            radius = R * rng.uniform(0.7, 1.0, n) * np.sqrt(packing / densest)
            cases.append((packing, seed, _scattered(rng, radius, side)[:3]))
    compiled = _grid_paths._cache_size()
    probe = _grid(side, 1)
    grid = _grid(side, max(a.required_capacity(probe, pos, in_play) for _, _, (pos, _, in_play) in cases))
    for packing, seed, (pos, rad, in_play) in cases:
        case = f"packing {packing}, seed {seed}"
        packed = float(np.sum(np.pi * np.asarray(rad) ** 2) / side**2)
        assert abs(packed / packing - 1) < 0.02, case
        (cand, touching, overflow), (f_grid, f_overflow), _ = _grid_paths(grid, pos, rad, in_play)
        assert not bool(overflow), case
        dense = np.asarray(a.dense_contacts(pos, rad, in_play))
        cand, touching = np.asarray(cand), np.asarray(touching)
        grid_pairs = {(i, int(j)) for i in range(len(pos)) for j in cand[i][touching[i]]}
        dense_pairs = set(zip(*np.nonzero(dense)))
        assert grid_pairs == {(int(i), int(j)) for i, j in dense_pairs}, case
        assert len(grid_pairs) > 0, case

        f_dense = a.dense_contact_forces(pos, rad, in_play, K_REP)
        assert not bool(f_overflow), case
        np.testing.assert_allclose(np.asarray(f_grid), np.asarray(f_dense), atol=2e-5 * K_REP * R, rtol=1e-5,
                                   err_msg=case)
        # Newton's third law: contact forces sum to zero
        assert np.abs(np.asarray(f_grid).sum(0)).max() < 1e-3 * K_REP * R, case
    assert _grid_paths._cache_size() == compiled + 1


def test_chunked_and_unchunked_grid_agree():
    pos, rad, in_play, side = _random_discs(3, 600, 0.5)
    grid = _grid(side, 12)
    forces = jax.jit(a.grid_contact_forces, static_argnums=0, static_argnames="batch_size")
    f_all, _ = forces(grid, pos, rad, in_play, K_REP, batch_size=600)
    f_chunks, _ = forces(grid, pos, rad, in_play, K_REP, batch_size=128)
    np.testing.assert_allclose(np.asarray(f_all), np.asarray(f_chunks), atol=1e-6)


def test_pair_force_is_harmonic():
    f = a.pair_force(jnp.array([0.04, 0.0]), jnp.array([0.0, 0.0]), R, R, K_REP)
    np.testing.assert_allclose(np.asarray(f), [K_REP * (2 * R - 0.04), 0.0], rtol=1e-6)
    assert np.all(np.asarray(a.pair_force(jnp.array([0.05, 0.0]), jnp.zeros(2), R, R, K_REP)) == 0)


def test_overflow_is_flagged_when_capacity_is_too_small():
    pos, rad, in_play, side = _random_discs(4, 500, 0.8)
    needed = a.required_capacity(_grid(side, 1), pos, in_play)
    assert needed > 2
    for capacity, expect in [(needed - 1, True), (needed, False)]:
        (_, _, contacts_overflow), (_, overflow), cells = _grid_paths(_grid(side, capacity), pos, rad, in_play)
        assert bool(overflow) is expect
        assert bool(contacts_overflow) is expect
        assert bool(cells.overflow) is expect


def test_discs_larger_than_a_cell_are_flagged():
    pos, rad, in_play, side = _random_discs(5, 100, 0.1, polydisperse=False)
    grid = a.CellGrid.covering((0.0, 0.0), (side, side), 1.5 * R, 16)  # cell < 2R
    (_, _, contacts_overflow), (_, overflow), cells = _grid_paths(grid, pos, rad, in_play)
    assert bool(overflow) and bool(contacts_overflow)
    assert not bool(cells.overflow)  # no cell is over capacity: the flag is the cutoff's


def test_overflow_is_sticky_in_the_world():
    n = 64
    pos = a.hex_positions(n, 1.6 * R)  # compressed: several centres per cell
    spec = a.make_spec(n, ((-1.0, -1.0), (1.0, 1.0)), capacity=1, run_and_tumble=False)
    params = a.make_params(a.make_bodies(n, v0=0.0, rot_diffusion=0.0))
    world = a.init_world(jax.random.key(0), spec, params, pos)
    assert not bool(world.overflow)
    step = jax.jit(a.step)
    world = step(jax.random.key(1), world, params)
    assert bool(world.overflow)
    # spread the discs out: the grid is fine again, but the run stays marked invalid
    world = struct.replace(world, position=jnp.asarray(a.hex_positions(n, 4 * R)))
    assert not bool(a.build_cells(spec.grid, world.position, ~world.fallen).overflow)
    world = step(jax.random.key(2), world, params)
    assert bool(world.overflow)


def test_nan_disc_does_not_poison_its_neighbours():
    pos, rad, in_play, side = _random_discs(6, 200, 0.5)
    in_play = jnp.ones_like(in_play)
    grid = _grid(side, 16)
    _, (f_ok, _), _ = _grid_paths(grid, pos, rad, in_play)
    _, (f_nan, _), _ = _grid_paths(grid, pos.at[10].set(jnp.nan), rad, in_play)
    others = np.arange(len(pos)) != 10
    assert np.all(np.isfinite(np.asarray(f_nan)[others]))


def test_pair_at_the_contact_distance_feels_no_kick():
    # A pair found after 200 steps of the benchmark, at the contact distance 2R to
    # the last ulp. The former law used its touching test twice; XLA's CPU code
    # evaluated the two copies differently (FMA) and gave this pair 0.71 N.
    from evojax_swarm.physics.active2d.forces import _pair_xy

    sep = np.array([3170183170, 1025095648], np.uint32).view(np.float32)
    fx, fy = jax.jit(jax.vmap(_pair_xy, (0, 0, 0, None)))(
        jnp.full(8, sep[0]), jnp.full(8, sep[1]), jnp.full(8, 2 * R, jnp.float32), K_REP
    )
    assert np.abs(np.asarray(fx)).max() < 1e-6 and np.abs(np.asarray(fy)).max() < 1e-6
