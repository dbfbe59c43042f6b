"""The jitted paths: traced once across calls, vmapped over batches of worlds,
deterministic in the key, recording every k steps; the PNG renderer."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_swarm import struct
from evojax_swarm.physics import active2d as a
from evojax_swarm.physics.active2d import constants as C
from evojax_swarm.physics.active2d.render import render

R = C.MORPHOBOT_RADIUS
N = 48
WALLS = a.union(a.circle_arena(0.4), a.box((0.15, 0.0), (0.03, 0.08)))
#: one compiled rollout of N_STEPS per world structure, shared by the tests below
ROLLOUT = jax.jit(a.rollout, static_argnames=("n_steps", "record_every", "record"))
N_STEPS = 100


def _setup(kappa=C.KAPPA_FRONTER, seed=0, neighbours="grid"):
    pos = a.hex_positions(N, 2.2 * R, centre=(-0.1, 0.0))
    spec = a.make_spec(N, WALLS, neighbours=neighbours)
    bodies = a.make_bodies(N, kappa=kappa)
    params = a.make_params(
        bodies,
        walls=WALLS,
        holes=a.circle((0.0, 0.3), 0.04),
        light=a.light_spot((0.0, -0.2), 0.1),
        trans_diffusion=1e-6,
    )
    return a.init_world(jax.random.key(seed), spec, params, pos), params


def test_step_is_traced_once_across_calls():
    traces = []

    def counted(key, world, params):
        traces.append(1)
        return a.step(key, world, params)

    step = jax.jit(counted)
    world, params = _setup()
    for i in range(3):
        world = step(jax.random.key(i), world, params)
    other_world, other_params = _setup(kappa=C.KAPPA_ALIGNER, seed=5)  # new values, same structure
    other_params = struct.replace(other_params, dt=jnp.float32(0.005), k_rep=jnp.float32(40.0))
    step(jax.random.key(9), other_world, other_params)
    assert len(traces) == 1
    assert int(world.steps) == 3


def test_rollout_is_traced_once_across_calls():
    traces = []

    def counted(key, world, params):
        traces.append(1)
        return a.rollout(key, world, params, 20, record_every=5)

    run = jax.jit(counted)
    world, params = _setup()
    world, frames = run(jax.random.key(0), world, params)
    world, frames = run(jax.random.key(1), world, params)
    assert len(traces) == 1
    assert np.asarray(frames.steps).tolist() == [25, 30, 35, 40]
    assert frames.position.shape == (4, N, 2)


def test_same_key_same_world_other_key_other_world():
    world, params = _setup()
    w1, _ = ROLLOUT(jax.random.key(3), world, params, n_steps=N_STEPS)
    w2, _ = ROLLOUT(jax.random.key(3), world, params, n_steps=N_STEPS)
    w3, _ = ROLLOUT(jax.random.key(4), world, params, n_steps=N_STEPS)
    for x, y in zip(jax.tree.leaves(w1), jax.tree.leaves(w2)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert not np.allclose(np.asarray(w1.position), np.asarray(w3.position))


def test_vmap_over_a_batch_of_worlds_and_params_matches_one_by_one():
    setups = [_setup(kappa=k, seed=s) for s, k in enumerate([C.KAPPA_ALIGNER, C.KAPPA_FRONTER, 0.0])]
    worlds = jax.tree.map(lambda *x: jnp.stack(x), *[w for w, _ in setups])
    params = jax.tree.map(lambda *x: jnp.stack(x), *[p for _, p in setups])
    keys = jax.random.split(jax.random.key(7), 3)
    run = jax.jit(jax.vmap(lambda k, w, p: a.rollout(k, w, p, N_STEPS)[0]))
    batched = run(keys, worlds, params)
    assert batched.position.shape == (3, N, 2)
    for i, (w, p) in enumerate(setups):
        single, _ = ROLLOUT(keys[i], w, p, n_steps=N_STEPS)
        np.testing.assert_allclose(np.asarray(batched.position[i]), np.asarray(single.position), atol=1e-5)
        np.testing.assert_allclose(np.asarray(batched.theta[i]), np.asarray(single.theta), atol=1e-4)
        assert bool(batched.overflow[i]) is bool(single.overflow) is False


def test_vmap_shares_one_world_across_a_params_sweep():
    world, params = _setup()
    sweep = jnp.array([C.KAPPA_FRONTER, 0.0, C.KAPPA_ALIGNER])
    def with_kappa(kappa):
        return struct.replace(params, bodies=struct.replace(params.bodies, kappa=jnp.full(N, kappa)))

    many = jax.vmap(with_kappa)(sweep)
    out = jax.jit(jax.vmap(lambda p: a.rollout(jax.random.key(0), world, p, 30)[0], in_axes=0))(many)
    assert out.theta.shape == (3, N)
    # same noise, different kappa: the kappa = 0 world differs from both others
    assert not np.allclose(np.asarray(out.theta[1]), np.asarray(out.theta[0]))
    assert not np.allclose(np.asarray(out.theta[1]), np.asarray(out.theta[2]))


def test_grid_and_dense_steps_agree():
    wg, params = _setup(neighbours="grid")
    wd = struct.replace(wg, spec=a.make_spec(N, WALLS, neighbours="dense"))
    (fg, _), (fd, _) = (ROLLOUT(jax.random.key(1), w, params, n_steps=N_STEPS) for w in (wg, wd))
    np.testing.assert_allclose(np.asarray(fg.position), np.asarray(fd.position), atol=1e-5)


def test_record_every_must_divide_n_steps():
    world, params = _setup()
    with pytest.raises(ValueError, match="multiple"):
        a.rollout(jax.random.key(0), world, params, 10, record_every=3)


def test_render_writes_a_png(tmp_path):
    world, params = _setup()
    params = struct.replace(
        params,
        bodies=struct.replace(
            params.bodies,
            kappa=jnp.where(jnp.arange(N) % 2 == 0, C.KAPPA_ALIGNER, C.KAPPA_FRONTER),
            active=jnp.arange(N) != 0,
        ),
    )
    run = jax.jit(lambda k, w, p: a.rollout(k, w, p, 200, record_every=20))
    world, frames = run(jax.random.key(0), world, params)
    out = render(tmp_path / "snap.png", world, params, trajectory=frames.position, title="test")
    data = (tmp_path / "snap.png").read_bytes()
    assert out == tmp_path / "snap.png" and data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_translational_noise_is_drawn_only_when_the_params_have_one():
    """``trans_diffusion=None`` (the default) draws no translational normals (the step's
    jaxpr has one draw fewer than with a number, even 0) and moves no passive disc; D_t > 0
    moves a passive, isolated disc with the variance 2 D_t t per axis."""
    n, walls = 256, a.box_arena(100.0, 100.0)
    spec = a.make_spec(n, walls, run_and_tumble=False)
    pos = a.hex_positions(n, 6 * R)
    bodies = a.make_bodies(n, active=False)
    key = jax.random.key(0)

    def setup(trans):
        params = a.make_params(bodies, walls=walls, trans_diffusion=trans)
        return a.init_world(jax.random.key(1), spec, params, pos), params

    def n_draws(trans):
        world, params = setup(trans)
        return str(jax.make_jaxpr(a.step)(key, world, params)).count("random_bits")

    world, p_none = setup(None)
    assert p_none.trans_diffusion is None
    assert n_draws(0.0) == n_draws(None) + 1
    np.testing.assert_array_equal(np.asarray(jax.jit(a.step)(key, world, p_none).position), pos)
    d_t = 1e-4
    world, params = setup(d_t)
    end, _ = ROLLOUT(key, world, params, n_steps=N_STEPS)
    var = np.var(np.asarray(end.position - world.position), axis=0)  # per axis, over 256 discs
    expected = 2 * d_t * N_STEPS * 0.01
    assert np.all(np.abs(var / expected - 1) < 0.3), var / expected


def test_force_chunk_changes_only_the_chunking():
    """``Spec.force_chunk`` is the grid force pass's chunk: every disc at once and chunks
    of 16 give the same rollout (to float tolerance); a chunk below 1 is refused."""
    world, params = _setup()
    whole = struct.replace(world, spec=dataclasses.replace(world.spec, force_chunk=N))
    chunked = struct.replace(world, spec=dataclasses.replace(world.spec, force_chunk=16))
    w1, _ = ROLLOUT(jax.random.key(3), whole, params, n_steps=N_STEPS)
    w2, _ = ROLLOUT(jax.random.key(3), chunked, params, n_steps=N_STEPS)
    assert float(jnp.abs(w1.contact_force).max()) > 0  # the discs did touch
    np.testing.assert_allclose(np.asarray(w1.position), np.asarray(w2.position), atol=1e-5)
    with pytest.raises(ValueError, match="force_chunk"):
        a.make_spec(N, WALLS, force_chunk=0)
