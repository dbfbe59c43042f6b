"""Khepera physics: IR ray casts against analytic distances, differential-drive
kinematics, and PSO neighbourhoods from robot positions (hand examples)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_swarm.physics.active2d import box, box_arena, circle, circle_arena, diffdrive, no_shapes, raycast, union
from evojax_swarm.tasks.khepera import k_closest_neighbours, radius_neighbours

R = diffdrive.KHEPERA_RADIUS
T, F = True, False
ray_shapes = jax.jit(raycast.ray_shapes)


def _u(deg):
    a = math.radians(deg)
    return jnp.array([math.cos(a), math.sin(a)], jnp.float32)


# -- ray casts -----------------------------------------------------------------
def test_ray_against_arena_wall():
    arena = box_arena(1.0, 1.0)
    assert float(ray_shapes(arena, jnp.array([0.1, 0.0]), _u(0))) == pytest.approx(0.4, abs=1e-6)
    assert float(ray_shapes(arena, jnp.array([0.1, 0.0]), _u(180))) == pytest.approx(0.6, abs=1e-6)
    # diagonal to the corner
    assert float(ray_shapes(arena, jnp.array([0.0, 0.0]), _u(45))) == pytest.approx(0.5 * math.sqrt(2), abs=1e-6)
    # 30 degrees: hits the right wall at x = 0.5 after 0.5 / cos 30
    assert float(ray_shapes(arena, jnp.array([0.0, 0.0]), _u(30))) == pytest.approx(0.5 / math.cos(math.radians(30)), abs=1e-6)


def test_ray_against_circles_and_boxes():
    obstacle = circle((0.3, 0.05), 0.1)
    hit = 0.3 - math.sqrt(0.1**2 - 0.05**2)
    assert float(ray_shapes(obstacle, jnp.zeros(2), _u(0))) == pytest.approx(hit, abs=1e-6)
    assert math.isinf(float(ray_shapes(obstacle, jnp.zeros(2), _u(180))))  # behind
    assert math.isinf(float(ray_shapes(obstacle, jnp.zeros(2), _u(90))))  # beside
    assert float(ray_shapes(obstacle, jnp.array([0.3, 0.0]), _u(0))) == 0.0  # origin inside the solid
    assert float(ray_shapes(circle_arena(0.5), jnp.array([0.2, 0.0]), _u(0))) == pytest.approx(0.3, abs=1e-6)
    # a box rotated by 45 degrees: its corner points at the origin
    diamond = box((0.5, 0.0), (0.1, 0.1), math.pi / 4)
    assert float(ray_shapes(diamond, jnp.zeros(2), _u(0))) == pytest.approx(0.5 - 0.1 * math.sqrt(2), abs=1e-6)
    # the union takes the nearest; empty union sees nothing
    both = union(box_arena(2.0, 2.0), obstacle)
    assert float(ray_shapes(both, jnp.zeros(2), _u(0))) == pytest.approx(hit, abs=1e-6)
    assert math.isinf(float(ray_shapes(no_shapes(), jnp.zeros(2), _u(0))))


def test_ir_sees_another_robot_from_its_surface():
    angles = jnp.asarray(raycast.KHEPERA_IR_ANGLES)
    me, other = jnp.zeros(2), jnp.array([0.1, 0.0])
    centres = jnp.stack([me, other])
    radii = jnp.full((2,), R)
    visible = jnp.array([False, True])
    dist = jax.jit(raycast.ir_distances)(me, jnp.float32(0.0), jnp.float32(R), angles, no_shapes(), centres, radii, visible)
    # sensors 2 and 3 look +-10 degrees off the line of centres
    for k in (2, 3):
        a = float(angles[k])
        o = np.array([R * math.cos(a), R * math.sin(a)])
        u = np.array([math.cos(a), math.sin(a)])
        m = o - np.array([0.1, 0.0])
        b = m @ u
        expected = -b - math.sqrt(b * b - (m @ m - R * R))
        assert float(dist[k]) == pytest.approx(expected, abs=1e-6)
    assert math.isinf(float(dist[0])) and math.isinf(float(dist[6]))  # side and back see nothing
    # straight ahead (a ray at 0 degrees): the gap between the bodies
    d0 = raycast.ir_distances(me, jnp.float32(0.0), jnp.float32(R), jnp.zeros(1), no_shapes(), centres, radii, visible)
    assert float(d0[0]) == pytest.approx(0.1 - 2 * R, abs=1e-6)


def test_ir_readings_range_and_noise():
    d = jnp.array([0.0, 0.025, 0.05, 0.2, jnp.inf])
    np.testing.assert_allclose(raycast.ir_activation(d, 0.05), [1.0, 0.5, 0.0, 0.0, 0.0], atol=1e-6)
    noisy = raycast.ir_readings(jax.random.key(0), jnp.full((20000,), 0.025), 0.05, 0.05)
    assert float(jnp.mean(noisy)) == pytest.approx(0.5, abs=0.003)
    assert float(jnp.std(noisy)) == pytest.approx(0.05, rel=0.05)
    assert float(jnp.min(noisy)) >= 0.0 and float(jnp.max(noisy)) <= 1.0


def test_task_sensors_see_the_wall_analytically():
    from evojax_swarm import make_task

    task = make_task("khepera_obstacle_avoidance", arena="open", arena_size=0.8, ir_noise=0.0)
    # 3 cm from the right wall's surface, facing it
    pose = diffdrive.Pose(position=jnp.array([[0.4 - R - 0.03, 0.0]]), theta=jnp.zeros(1), overflow=jnp.asarray(False))
    ir = np.asarray(jax.jit(task.sense)(jax.random.key(0), pose))[0]
    front_gap = 0.4 - (0.4 - R - 0.03 + R * math.cos(math.radians(10)))
    expected = 1 - front_gap / math.cos(math.radians(10)) / 0.05
    assert ir[2] == pytest.approx(expected, abs=1e-5) and ir[3] == pytest.approx(expected, abs=1e-5)
    assert ir[6] == 0.0 and ir[7] == 0.0  # the back sensors see nothing


# -- differential drive --------------------------------------------------------
def _free_params(**kw):
    return diffdrive.make_params(box_arena(100.0, 100.0), **kw)


def _run(wheels, seconds, params, theta0=0.0):
    pose = diffdrive.Pose(position=jnp.zeros((1, 2)), theta=jnp.full((1,), theta0), overflow=jnp.asarray(False))
    n = round(seconds / (4 * float(params.dt)))
    step = jax.jit(lambda p: diffdrive.step(p, jnp.asarray([wheels], jnp.float32), params, substeps=4))
    positions = []
    for _ in range(n):
        pose = step(pose)
        positions.append(np.asarray(pose.position[0]))
    return pose, np.array(positions)


def test_straight_line():
    pose, _ = _run((0.08, 0.08), 1.0, _free_params(), theta0=math.pi / 6)
    np.testing.assert_allclose(pose.position[0], [0.08 * math.cos(math.pi / 6), 0.08 * math.sin(math.pi / 6)], atol=1e-6)
    assert float(pose.theta[0]) == pytest.approx(math.pi / 6, abs=1e-6)


def test_turn_in_place():
    pose, _ = _run((-0.05, 0.05), 1.0, _free_params())
    np.testing.assert_allclose(pose.position[0], [0.0, 0.0], atol=1e-7)
    omega = 0.1 / diffdrive.KHEPERA_WHEEL_BASE
    expected = math.atan2(math.sin(omega), math.cos(omega))
    assert float(pose.theta[0]) == pytest.approx(expected, abs=1e-5)


def test_arc_radius_and_wheel_limit():
    vl, vr = 0.05, 0.1
    radius = diffdrive.KHEPERA_WHEEL_BASE / 2 * (vr + vl) / (vr - vl)
    _, path = _run((vl, vr), 5.0, _free_params())
    # starting at the origin facing +x and turning left: centre at (0, radius)
    dist = np.linalg.norm(path - np.array([0.0, radius]), axis=1)
    np.testing.assert_allclose(dist, radius, atol=1e-5)
    # commands beyond the limit are clipped: 10 m/s runs at max_wheel_speed
    pose, _ = _run((10.0, 10.0), 1.0, _free_params(max_wheel_speed=0.1))
    assert float(pose.position[0, 0]) == pytest.approx(0.1, abs=1e-6)


def test_wall_and_robot_contacts_stop_a_robot():
    params = diffdrive.make_params(box_arena(0.4, 0.4))
    pose = diffdrive.Pose(position=jnp.array([[0.0, 0.0]]), theta=jnp.zeros(1), overflow=jnp.asarray(False))
    step = jax.jit(lambda p: diffdrive.step(p, jnp.array([[0.1, 0.1]]), params))
    for _ in range(50):  # 5 s: would be 50 cm in free space
        pose = step(pose)
    penetration = float(pose.position[0, 0]) - (0.2 - R)
    # explicit steps: v / (mobility k_wall) after the wheels move, v dt less after the push
    assert penetration == pytest.approx(0.1 / 30.0 - 0.1 * 0.025, rel=1e-3)
    # two robots driving head-on meet halfway and do not pass through each other
    params = diffdrive.make_params(box_arena(2.0, 2.0))
    pose = diffdrive.Pose(position=jnp.array([[-0.2, 0.0], [0.2, 0.0]]), theta=jnp.array([0.0, math.pi]),
                          overflow=jnp.asarray(False))
    step = jax.jit(lambda p: diffdrive.step(p, jnp.full((2, 2), 0.1), params))
    for _ in range(50):
        pose = step(pose)
    gap = float(pose.position[1, 0] - pose.position[0, 0])
    assert abs(gap - 2 * R) < 0.005  # in contact, within a few mm
    assert abs(float(pose.position[0, 0] + pose.position[1, 0])) < 1e-6  # symmetric


# -- neighbourhoods from positions (tasks.khepera, for a PSO's given topology) ---
HAND = jnp.array([[0.0, 0.0], [0.1, 0.0], [0.45, 0.0], [0.52, 0.0], [2.0, 0.0]])


# compiled once for five robots: the hand examples and the line below share them
k_closest = jax.jit(k_closest_neighbours, static_argnums=1)
within_radius = jax.jit(radius_neighbours)


def _sets(mask):
    return [set(np.flatnonzero(row).tolist()) for row in np.asarray(mask)]


def test_two_closest_hand_example():
    assert _sets(k_closest(HAND, 2)) == [{0, 1, 2}, {0, 1, 2}, {1, 2, 3}, {1, 2, 3}, {2, 3, 4}]


def test_radius_40cm_hand_example():
    assert _sets(within_radius(HAND, 0.4)) == [{0, 1}, {0, 1, 2}, {1, 2, 3}, {2, 3}, {4}]


# Five robots on a line: x = 0, 1, 3, 7, 7.5.
LINE = jnp.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [7.0, 0.0], [7.5, 0.0]])


def test_two_closest_robots():
    nb = k_closest(LINE, 2)
    expected = np.array(
        [
            [T, T, T, F, F],  # 0: 1 (d=1), 2 (d=3)
            [T, T, T, F, F],  # 1: 0 (d=1), 2 (d=2)
            [T, T, T, F, F],  # 2: 1 (d=2), 0 (d=3)
            [F, F, T, T, T],  # 3: 4 (d=.5), 2 (d=4)
            [F, F, T, T, T],  # 4: 3 (d=.5), 2 (d=4.5)
        ]
    )
    np.testing.assert_array_equal(nb, expected)
    assert nb.sum(axis=1).tolist() == [3] * 5  # capacity: self + exactly k


def test_robots_within_radius():
    nb = within_radius(LINE, 2.0)
    expected = np.array(
        [
            [T, T, F, F, F],
            [T, T, T, F, F],  # d(1,2) = 2 exactly: in range
            [F, T, T, F, F],
            [F, F, F, T, T],
            [F, F, F, T, T],
        ]
    )
    np.testing.assert_array_equal(nb, expected)
    # Pugh et al.'s 40 cm range, in metres (x = 0, .25, .75, 1.75, 1.875): robot 2 is alone.
    np.testing.assert_array_equal(within_radius(LINE * 0.25, 0.4).sum(axis=1), [2, 2, 1, 2, 2])


def test_task_returns_neighbourhood_of_final_positions():
    from evojax_swarm import make_task

    task = make_task("khepera_obstacle_avoidance", n_agents=5, heterogeneous=True, n_steps=10,
                     arena_size=1.5, neighbourhood="radius", comm_radius=0.4)
    ev = jax.jit(task.evaluate)(jax.random.key(1), jnp.zeros((5, task.dim)))
    nb = np.asarray(ev.aux["neighbours"])
    assert nb.shape == (5, 5) and nb.dtype == bool
    assert np.all(np.diag(nb)) and np.array_equal(nb, nb.T)
