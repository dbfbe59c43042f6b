"""Differential-drive discs (Khepera-like robots) on active2d's contacts and walls.

Kinematics of a two-wheeled robot with wheel base ``L`` and wheel ground speeds
``v_l, v_r`` (Siegwart & Nourbakhsh, "Introduction to Autonomous Mobile Robots",
sec. 3.2)::

    v = (v_l + v_r) / 2,     omega = (v_r - v_l) / L

integrated exactly over a substep of length ``dt`` (the robot moves on an arc of
radius ``v / omega``)::

    theta' = theta + omega dt
    x' = x + v (sin theta' - sin theta) / omega,   y' = y - v (cos theta' - cos theta) / omega

(the straight-line limit ``v dt (cos theta, sin theta)`` where ``|omega dt|`` is tiny).

Collisions reuse active2d's overdamped soft contacts: after the wheels move a
robot, it is displaced by ``mobility * F * dt`` with ``F`` the harmonic disc-disc
forces of :mod:`.forces` (dense pairs, or the cell grid with its overflow flag)
plus the wall pushes of :mod:`.walls`. A robot driving into a wall at speed ``v``
therefore rests at a penetration ``v / (mobility k_wall)`` after the wheels'
move of a substep and ``v dt`` less after the push; contacts do not turn
the robot (frictionless sliding along walls). Explicit stepping is stable for
``mobility * k * dt`` below 1 for a pair of robots (``2 k`` is the pair's mode).

Khepera numbers (``KHEPERA_*``, K-Team Khepera I user manual): body diameter
5.5 cm, wheel base 5.3 cm; the wheel speed limit is a parameter (default 10 cm/s,
of the order used in evolution experiments; the motors allow more).

API::

    params = make_params(walls, radius=, wheel_base=, max_wheel_speed=, dt=, ...)
    pose   = Pose(position f32[n, 2], theta f32[n], overflow bool[])
    pose   = step(pose, wheel_speeds f32[n, 2], params, substeps=4, neighbours="dense", grid=None)
    position, theta = drive(position, theta, v_left, v_right, wheel_base, dt)    # one robot
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from evojax_swarm import struct

from .forces import dense_contact_forces, grid_contact_forces
from .grid import CellGrid
from .walls import Shapes, wall_force

Array = jax.Array

__all__ = [
    "KHEPERA_DIAMETER",
    "KHEPERA_RADIUS",
    "KHEPERA_WHEEL_BASE",
    "KHEPERA_MAX_WHEEL_SPEED",
    "KHEPERA_IR_RANGE",
    "DiffDriveParams",
    "Pose",
    "make_params",
    "body_velocity",
    "drive",
    "push_forces",
    "step",
]

KHEPERA_DIAMETER = 0.055
KHEPERA_RADIUS = KHEPERA_DIAMETER / 2
KHEPERA_WHEEL_BASE = 0.053
KHEPERA_MAX_WHEEL_SPEED = 0.10
#: infrared proximity range (reflected light falls to noise level), m
KHEPERA_IR_RANGE = 0.05

_SMALL_TURN = 1e-6


@struct.dataclass
class DiffDriveParams:
    """Physical numbers (a pytree; a sweep is a ``vmap``).

    walls: :class:`~.walls.Shapes` (arena and obstacles); radius, wheel_base,
    max_wheel_speed (m/s, |v_l|, |v_r| clipped to it); mobility (m/(N s));
    k_wall, k_rep (N/m): wall and robot-robot stiffness; dt: substep (s).
    """

    walls: Shapes
    radius: Array
    wheel_base: Array
    max_wheel_speed: Array
    mobility: Array
    k_wall: Array
    k_rep: Array
    dt: Array


@struct.dataclass
class Pose:
    """position f32[n, 2], theta f32[n]; overflow bool[] (sticky: the grid dropped a pair)."""

    position: Array
    theta: Array
    overflow: Array


def make_params(
    walls: Shapes,
    *,
    radius: float = KHEPERA_RADIUS,
    wheel_base: float = KHEPERA_WHEEL_BASE,
    max_wheel_speed: float = KHEPERA_MAX_WHEEL_SPEED,
    mobility: float = 1.0,
    k_wall: float = 30.0,
    k_rep: float = 30.0,
    dt: float = 0.025,
) -> DiffDriveParams:
    """Defaults: a Khepera; ``mobility k dt = 0.75`` (stable, see module docstring),
    resting penetration ``v / (mobility k) = 3.3 mm`` at 10 cm/s (0.8 mm after the push)."""
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return DiffDriveParams(
        walls=walls,
        radius=f(radius),
        wheel_base=f(wheel_base),
        max_wheel_speed=f(max_wheel_speed),
        mobility=f(mobility),
        k_wall=f(k_wall),
        k_rep=f(k_rep),
        dt=f(dt),
    )


def body_velocity(v_left: Array, v_right: Array, wheel_base: Array) -> tuple[Array, Array]:
    """Forward speed ``v`` and turn rate ``omega`` of a differential drive."""
    return 0.5 * (v_left + v_right), (v_right - v_left) / wheel_base


def drive(position: Array, theta: Array, v_left: Array, v_right: Array, wheel_base: Array, dt: Array):
    """Exact arc integration of one robot over ``dt``: ``(position f32[2], theta f32[])``."""
    v, omega = body_velocity(v_left, v_right, wheel_base)
    turn = omega * dt
    new_theta = theta + turn
    straight = jnp.abs(turn) < _SMALL_TURN
    safe_omega = jnp.where(straight, 1.0, omega)
    arc_x = v * (jnp.sin(new_theta) - jnp.sin(theta)) / safe_omega
    arc_y = -v * (jnp.cos(new_theta) - jnp.cos(theta)) / safe_omega
    mid = theta + 0.5 * turn  # second order in the straight limit
    dx = jnp.where(straight, v * dt * jnp.cos(mid), arc_x)
    dy = jnp.where(straight, v * dt * jnp.sin(mid), arc_y)
    return position + jnp.stack([dx, dy]), new_theta


def push_forces(
    position: Array, params: DiffDriveParams, neighbours: str = "dense", grid: CellGrid | None = None
) -> tuple[Array, Array]:
    """Robot-robot plus wall forces ``f32[n, 2]`` and ``overflow: bool[]`` (active2d's laws)."""
    n = position.shape[0]
    radius = jnp.broadcast_to(params.radius, (n,))
    in_play = jnp.ones((n,), bool)
    if neighbours == "grid":
        if grid is None:
            raise ValueError('neighbours="grid" needs a CellGrid')
        pairs, overflow = grid_contact_forces(grid, position, radius, in_play, params.k_rep)
    elif neighbours == "dense":
        pairs, overflow = dense_contact_forces(position, radius, in_play, params.k_rep), jnp.asarray(False)
    elif neighbours == "none":
        pairs, overflow = jnp.zeros_like(position), jnp.asarray(False)
    else:
        raise ValueError(f'neighbours must be "dense", "grid" or "none", got {neighbours!r}')
    walls = jax.vmap(wall_force, (None, 0, 0, None))(params.walls, position, radius, params.k_wall)
    return pairs + walls, overflow


def step(
    pose: Pose,
    wheel_speeds: Array,
    params: DiffDriveParams,
    *,
    substeps: int = 4,
    neighbours: str = "dense",
    grid: CellGrid | None = None,
) -> Pose:
    """Hold ``wheel_speeds f32[n, 2]`` (left, right; clipped to the limit) for
    ``substeps`` substeps of ``params.dt``: wheels, then contact displacement."""
    w = jnp.clip(wheel_speeds, -params.max_wheel_speed, params.max_wheel_speed)
    move = jax.vmap(drive, (0, 0, 0, 0, None, None))

    def sub(carry, _):
        position, theta, overflow = carry
        position, theta = move(position, theta, w[:, 0], w[:, 1], params.wheel_base, params.dt)
        force, over = push_forces(position, params, neighbours, grid)
        position = position + params.dt * params.mobility * force
        return (position, theta, overflow | over), None

    (position, theta, overflow), _ = jax.lax.scan(
        sub, (pose.position, pose.theta, pose.overflow), None, length=substeps
    )
    theta = jnp.arctan2(jnp.sin(theta), jnp.cos(theta))
    return Pose(position=position, theta=theta, overflow=overflow)
