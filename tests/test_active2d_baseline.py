"""The grid's fused force pass (one candidate at a time) against its windowed pass."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_swarm.physics import active2d as a
from evojax_swarm.physics.active2d import constants as C
from evojax_swarm.physics.active2d import dynamics, forces

R = C.MORPHOBOT_RADIUS


# capacity 4 (the default) changes only the width of the runs: CI's extended step
@pytest.mark.parametrize("capacity", [3, pytest.param(4, marks=[pytest.mark.slow, pytest.mark.extended])])
def test_fused_pass_matches_windowed(capacity):
    n = 300
    side = float(np.sqrt(n * np.pi * R**2 / 0.6))
    walls = a.box_arena(side, side)
    spec = a.make_spec(n, walls, capacity=capacity)
    rng = np.random.default_rng(0)
    pos = jnp.asarray(rng.uniform(-side / 2 + R, side / 2 - R, (n, 2)), jnp.float32)
    radius = jnp.asarray(rng.uniform(0.8 * R, R, n), jnp.float32)
    in_play = jnp.asarray(rng.uniform(size=n) > 0.1)
    args = (spec.grid, pos, radius, in_play, jnp.float32(25.0))
    f_w, o_w = forces.grid_contact_forces(*args, force_pass="windowed")
    f_f, o_f = jax.jit(lambda *x: forces.grid_contact_forces(spec.grid, *x, force_pass="fused"))(*args[1:])
    assert bool(o_w) == bool(o_f)
    np.testing.assert_allclose(np.asarray(f_f), np.asarray(f_w), rtol=0, atol=2e-6)
    assert float(jnp.max(jnp.abs(f_w))) > 0.1  # the system is crowded: forces act


def test_fused_pass_rollout_under_vmap():
    n = 128
    side = float(np.sqrt(n * np.pi * R**2 / 0.5))
    walls = a.box_arena(side, side)
    spec = a.make_spec(n, walls, capacity=3)
    params = a.make_params(a.make_bodies(n), walls=walls)
    world = a.init_world(jax.random.key(0), spec, params, a.hex_positions(n, 2.4 * R)[:n])
    worlds = jax.tree.map(lambda x: jnp.broadcast_to(x, (2,) + x.shape), world)
    keys = jax.random.split(jax.random.key(1), 2)

    def run(k, w):
        return a.rollout(k, w, params, 50)[0].position

    ref = jax.jit(jax.vmap(run))(keys, worlds)
    before = forces.DEFAULT_FORCE_PASS
    forces.DEFAULT_FORCE_PASS = "fused"
    try:
        got = jax.jit(jax.vmap(lambda k, w: run(k, w)))(keys, worlds)
    finally:
        forces.DEFAULT_FORCE_PASS = before
    assert dynamics.grid_contact_forces is forces.grid_contact_forces
    np.testing.assert_allclose(np.asarray(got), np.asarray(ref), rtol=0, atol=1e-4)
