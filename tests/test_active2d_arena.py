"""Walls, obstacles, holes, light, passive discs; long crowded runs stay finite and
inside their arenas (Ben Zion et al. 2023: Fig. 5, walls and movable objects;
Fig. 6, the lit spot)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_swarm.physics import active2d as a
from evojax_swarm.physics.active2d import constants as C

R = C.MORPHOBOT_RADIUS
V0 = C.V0_MORPHOBOT
ROLLOUT = jax.jit(a.rollout, static_argnames=("n_steps", "record_every", "record"))
SDF = jax.jit(jax.vmap(a.signed_distance, (None, 0)))


def _single(walls, position, theta, *, kappa=0.0, holes=None, n_steps=400, k_wall=25.0, v0=V0):
    n = len(position)
    spec = a.make_spec(n, ((-1.0, -1.0), (1.0, 1.0)), run_and_tumble=False)
    bodies = a.make_bodies(n, v0=v0, kappa=kappa, rot_diffusion=0.0)
    params = a.make_params(bodies, walls=walls, holes=holes, k_wall=k_wall)
    world = a.init_world(jax.random.key(0), spec, params, position, theta=theta)
    final, frames = ROLLOUT(jax.random.key(1), world, params, n_steps=n_steps, record_every=n_steps // 10)
    return final, frames, params


# One disc against one wall set: 20 s (long enough to settle against a wall, and for an
# aligner to slide along it), every wall set padded to the same number of shapes, so that
# one compiled rollout serves all the single-disc tests.
ONE_DISC_STEPS = 2000
SPECK = (50.0, 50.0)  # where the padding goes: 50 m away, it pushes and swallows nothing


def _padded(shapes, n_circles, n_boxes):
    """``shapes`` plus far-away specks, up to ``n_circles`` circles and ``n_boxes`` boxes."""
    specks = [a.circle(SPECK, 1e-3)] * (n_circles - shapes.n_circles)
    specks += [a.box(SPECK, (1e-3, 1e-3))] * (n_boxes - shapes.n_boxes)
    return a.union(shapes, *specks)


def _one_disc(walls, position, theta, *, kappa=0.0, holes=None):
    """``_single`` for one disc, on the shared compile; returns the padded walls too."""
    walls = _padded(walls, 1, 2)
    holes = _padded(a.no_shapes() if holes is None else holes, 1, 0)
    final, frames, params = _single(walls, np.array([position]), theta, kappa=kappa, holes=holes,
                                    n_steps=ONE_DISC_STEPS)
    return final, frames, walls


# --- signed distances --------------------------------------------------------------


def test_signed_distances_of_basic_shapes():
    pts = jnp.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.9], [2.0, 2.0]])
    np.testing.assert_allclose(SDF(a.circle_arena(1.0), pts), [1.0, 0.5, 0.1, 1 - np.sqrt(8)], atol=1e-6)
    np.testing.assert_allclose(
        SDF(a.circle((0.5, 0.0), 0.2), pts), [0.3, -0.2, np.hypot(0.5, 0.9) - 0.2, np.hypot(1.5, 2) - 0.2], atol=1e-6
    )
    np.testing.assert_allclose(SDF(a.box_arena(2.0, 1.0), pts), [0.5, 0.5, -0.4, -1.5], atol=1e-6)
    # a box rotated by 90 degrees is the same box with its sides swapped
    rotated = a.box((0.0, 0.0), (0.5, 0.1), angle=np.pi / 2)
    np.testing.assert_allclose(SDF(rotated, pts), [-0.1, 0.4, 0.4, np.hypot(1.9, 1.5)], atol=1e-6)
    both = a.union(a.circle((0.5, 0.0), 0.2), rotated)
    np.testing.assert_allclose(SDF(both, pts), [-0.1, -0.2, 0.4, np.hypot(1.5, 2) - 0.2], atol=1e-6)
    assert np.isinf(float(a.signed_distance(a.no_shapes(), jnp.zeros(2))))
    lower, upper = a.bounds(a.union(a.circle_arena(0.75), a.box_arena(2.0, 0.5, centre=(1.0, 0.0))))
    np.testing.assert_allclose(lower + upper, (-0.75, -0.75, 2.0, 0.75))


# --- walls push with the harmonic law ------------------------------------------------


@pytest.mark.parametrize(
    "walls, position, theta, normal",
    [
        (a.circle_arena(0.5), [0.45, 0.0], 0.0, [-1.0, 0.0]),
        (a.box_arena(1.0, 0.6), [0.0, 0.25], np.pi / 2, [0.0, -1.0]),
        (a.union(a.box_arena(1.9, 1.9), a.circle((0.2, 0.0), 0.1)), [0.05, 0.0], 0.0, [-1.0, 0.0]),
        (
            a.union(a.box_arena(1.9, 1.9), a.box((0.0, 0.2), (0.3, 0.05), angle=0.3)),
            [0.0, 0.1],
            np.pi / 2 + 0.3,
            [np.sin(0.3), -np.cos(0.3)],
        ),
    ],
    ids=["circle-arena", "box-arena", "circle-obstacle", "rotated-box-obstacle"],
)
def test_disc_pushing_into_a_wall_settles_at_the_harmonic_overlap(walls, position, theta, normal):
    final, _, walls = _one_disc(walls, position, theta)
    sdf = float(SDF(walls, final.position)[0])
    overlap = R - sdf
    np.testing.assert_allclose(overlap, V0 / 25.0, rtol=1e-3)  # v0 = mu k_wall overlap
    expected = 25.0 * overlap * np.asarray(normal)
    np.testing.assert_allclose(np.asarray(final.contact_force[0]), expected, atol=1e-5)


def test_both_walls_of_a_corner_push():
    final, _, _ = _one_disc(a.box_arena(1.0, 1.0), [0.4, 0.4], np.pi / 4)
    each = V0 * np.cos(np.pi / 4) / 25.0
    np.testing.assert_allclose(np.asarray(final.position[0]), [0.5 - R + each] * 2, rtol=1e-4)


@pytest.mark.parametrize("kappa", [C.KAPPA_ALIGNER, C.KAPPA_FRONTER], ids=["aligner", "fronter"])
def test_aligners_slide_along_a_wall_fronters_dig_in(kappa):
    """Fig. 5A-B: at a wall, an aligner turns towards the wall's normal force until
    it runs parallel to the wall and slides along; a fronter turns against the
    normal force, faces the wall and keeps pushing."""
    # wall at x = 0.95, normal -x
    final, frames, walls = _one_disc(a.box_arena(1.9, 1.9), [0.95 - R, 0.0], np.radians(30), kappa=kappa)
    heading = np.asarray(final.heading[0])
    travelled = float(final.position[0, 1])
    if kappa > 0:
        assert abs(heading[0]) < 0.02 and heading[1] > 0.99  # parallel to the wall
        assert travelled > 0.5 * V0 * 20.0  # slid along it
    else:
        assert heading[0] > 0.99  # faces the wall squarely
        assert travelled < 0.1 * V0 * 20.0
        assert float(SDF(walls, final.position)[0]) < R  # still pushing


# --- holes -----------------------------------------------------------------------------


def test_disc_falls_into_a_hole_and_is_frozen_and_out_of_play():
    hole = a.circle((0.3, 0.0), 0.05)
    position = np.array([[0.0, 0.0], [0.32, 0.0], [-0.5, 0.5]])  # the second one would push the first
    theta = jnp.array([0.0, np.pi, 0.0])
    final, frames, _ = _single(a.circle_arena(0.9), position, theta, holes=hole, n_steps=800)
    fallen = np.asarray(final.fallen)
    assert fallen.tolist() == [True, True, False]
    # frozen where they fell: the centre is inside the hole and stops there
    assert np.all(np.asarray(SDF(hole, final.position))[:2] < 0)
    f = np.asarray(frames.position)
    np.testing.assert_array_equal(f[-1, :2], f[-3, :2])
    assert np.all(np.asarray(final.contact_force[:2]) == 0)


def test_falling_off_a_table():
    table_edge = a.circle_arena(0.3)  # as a hole: everything outside the table
    final, _, _ = _one_disc(a.no_shapes(), [0.0, 0.0], 0.0, holes=table_edge)
    assert bool(final.fallen[0])
    np.testing.assert_allclose(np.linalg.norm(final.position[0]), 0.3, atol=V0 * 0.01 + 1e-6)


# --- passive discs, body force ------------------------------------------------------------


def _pusher_and_passive(kappa, offset, n_steps):
    n = 2
    spec = a.make_spec(n, ((-1.0, -1.0), (1.0, 1.0)), run_and_tumble=False)
    bodies = a.make_bodies(
        n,
        v0=V0,
        kappa=jnp.array([kappa, 0.0]),
        rot_diffusion=0.0,
        active=jnp.array([True, False]),
        mobility=jnp.array([1.0, 0.5]),
    )
    params = a.make_params(bodies)
    world = a.init_world(jax.random.key(0), spec, params, np.array([[0.0, 0.0], [2 * R, offset]]), theta=0.0)
    return ROLLOUT(jax.random.key(1), world, params, n_steps=n_steps, record_every=n_steps // 2)


def test_an_active_disc_pushes_a_passive_one():
    # head-on: v = mu_p F = v0 - mu_a F, so both move at v0 mu_p / (mu_a + mu_p)
    _, frames = _pusher_and_passive(C.KAPPA_FRONTER, 0.0, 1000)
    speed = np.diff(np.asarray(frames.position[:, :, 0]), axis=0)[0] / 5.0
    np.testing.assert_allclose(speed, V0 * 0.5 / 1.5, rtol=1e-3)


@pytest.mark.parametrize("kappa", [C.KAPPA_ALIGNER, C.KAPPA_FRONTER], ids=["aligner", "fronter"])
def test_a_collision_turns_fronters_towards_and_aligners_away(kappa):
    # the passive disc sits slightly to the left (+y) of the active disc's path
    final, _ = _pusher_and_passive(kappa, 0.01, 40)
    theta = float(final.theta[0])
    assert (theta < -1e-3) if kappa > 0 else (theta > 1e-3), theta


def test_body_force_adds_mobility_times_force():
    n = 2
    spec = a.make_spec(n, ((-5.0, -5.0), (5.0, 5.0)), neighbours="none", run_and_tumble=False)
    bodies = a.make_bodies(n, v0=0.0, mobility=jnp.array([1.0, 2.0]), rot_diffusion=0.0)
    params = a.make_params(bodies, body_force=(0.0, -0.1), dt=0.01)
    world = a.init_world(jax.random.key(0), spec, params, np.zeros((n, 2)))
    final, _ = ROLLOUT(jax.random.key(1), world, params, n_steps=100)
    np.testing.assert_allclose(np.asarray(final.position[:, 1]), [-0.1, -0.2], rtol=1e-5)


# --- light -------------------------------------------------------------------------------


def test_light_sensor_and_lit_fraction():
    light = a.Light(
        centre=jnp.array([[0.0, 0.0], [0.5, 0.0]]),
        radius=jnp.array([0.18, 0.1]),
        intensity=jnp.array([1.0, 0.5]),
        background=jnp.asarray(0.05),
    )
    pts = jnp.array([[0.0, 0.0], [0.17, 0.0], [0.19, 0.0], [0.55, 0.0], [-0.5, 0.5]])
    np.testing.assert_allclose(a.light_intensity(light, pts), [1.0, 1.0, 0.05, 0.5, 0.05])
    assert a.in_light(light, pts).tolist() == [True, True, False, True, False]
    np.testing.assert_allclose(a.lit_fraction(light, pts), 3 / 5)
    np.testing.assert_allclose(a.lit_fraction(light, pts, counted=jnp.array([1, 1, 1, 0, 0], bool)), 2 / 3)
    dark = a.no_light(background=0.2)
    np.testing.assert_allclose(a.light_intensity(dark, pts), 0.2)
    # the paper's spot covers sigma = 6 % of the arena
    spot = a.light_spot(radius=C.SPOT_DIAMETER / 2)
    sigma = (C.SPOT_DIAMETER / C.ARENA_DIAMETER) ** 2
    assert abs(sigma - 0.06) < 0.003 and float(spot.radius[0]) == pytest.approx(0.18)


# --- long crowded runs ------------------------------------------------------------------------


def _crowd(walls, n, seed, n_steps, dt=0.01):
    """Half aligners, half fronters on a lattice filling the free space of ``walls``."""
    pos = a.hex_positions(4 * n, 2 * R * 1.02)
    pos = pos[np.asarray(SDF(walls, jnp.asarray(pos))) > R][:n]
    assert len(pos) == n, "arena too small for the lattice"
    spec = a.make_spec(n, walls)
    kappa = np.where(np.arange(n) % 2 == 0, C.KAPPA_ALIGNER, C.KAPPA_FRONTER)
    bodies = a.make_bodies(n, kappa=kappa, rot_diffusion=0.05)
    params = a.make_params(bodies, walls=walls, trans_diffusion=1e-6, dt=dt)
    world = a.init_world(jax.random.key(seed), spec, params, pos)
    key = jax.random.key(seed + 1)
    final, frames = ROLLOUT(key, world, params, n_steps=n_steps, record_every=n_steps // 20)
    return final, frames, params


@pytest.mark.parametrize(
    "walls, n",
    [
        (a.circle_arena(0.70), 512),  # packing fraction 0.6
        (
            a.union(a.box_arena(1.3, 1.0), a.circle((0.3, 0.1), 0.12), a.box((-0.3, -0.1), (0.1, 0.2), angle=0.5)),
            400,
        ),
    ],
    ids=["circle", "rectangle-with-obstacles"],
)
def test_long_crowded_run_stays_finite_and_inside(walls, n):
    final, frames, params = _crowd(walls, n, 0, n_steps=6000)  # 60 s
    assert not bool(final.overflow)
    pos = np.asarray(frames.position)
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(np.asarray(frames.theta)))
    sdf = np.asarray(jax.vmap(lambda p: SDF(walls, p))(frames.position))
    assert sdf.min() > 0.5 * R, sdf.min()  # no centre ever got within half a radius of a wall
    # discs stay soft but distinct: the deepest overlap is a fraction of a radius
    last = jnp.asarray(pos[-1])
    d = np.asarray(jnp.linalg.norm(last[:, None] - last[None], axis=-1)) + np.eye(n)
    assert d.min() > 1.5 * R, d.min()
    # and they moved: a fluid, not a jam
    assert np.median(np.linalg.norm(pos[-1] - pos[0], axis=-1)) > 2 * R


@pytest.mark.slow
@pytest.mark.parametrize("kappa", [C.KAPPA_ALIGNER, C.KAPPA_FRONTER], ids=["aligners", "fronters"])
def test_ten_minute_crowded_run_of_one_kind(kappa):
    """The paper's phototaxis time scale (~10 min) in its 150-cm arena, one design
    only: fronters press outwards on the wall, the hardest case for containment."""
    walls = a.circle_arena(C.ARENA_DIAMETER / 2)
    n = 480  # packing fraction 0.49 (the paper ran 64 robots here: 0.065)
    pos = a.hex_positions(4 * n, 2 * R * 1.02)
    pos = pos[np.asarray(SDF(walls, jnp.asarray(pos))) > R][:n]
    spec = a.make_spec(n, walls)
    params = a.make_params(a.make_bodies(n, kappa=kappa), walls=walls)
    world = a.init_world(jax.random.key(0), spec, params, pos)
    final, frames = ROLLOUT(jax.random.key(1), world, params, n_steps=60_000, record_every=3000)
    assert not bool(final.overflow)
    assert np.all(np.isfinite(np.asarray(frames.position)))
    sdf = np.asarray(jax.vmap(lambda p: SDF(walls, p))(frames.position))
    assert sdf.min() > 0.5 * R, sdf.min()
