"""Ray casts against signed-distance shapes and discs: infrared proximity sensors.

A Khepera's infrared sensors (Mondada, Franzi & Ienne 1993; the robot of Floreano
& Mondada 1996 and of Pugh, Zhang & Martinoli 2005, seed 000) see an obstacle
along a narrow beam out to about 5 cm. Each sensor is modelled as one ray leaving
the body surface at a fixed angle of the robot frame; the reading falls linearly
from 1 (touching) to 0 (at ``max_range`` or beyond) and gets additive Gaussian
noise, clipped to [0, 1]::

    d = distance along the ray to the nearest wall, obstacle or other disc
    a = clip(1 - d / max_range + sigma xi, 0, 1),   xi ~ N(0, 1)

The distances are exact ray-shape intersections (no sphere tracing): circles by
the quadratic, boxes by the slab method in the box frame; a *container* (arena
wall) is hit where the ray leaves its free inside. A ray whose origin is already
in a solid reads distance 0. Shapes are the :class:`~.walls.Shapes` of
:mod:`.walls`; other robots are discs ``(centres f32[m, 2], radii f32[m])``.

Everything is written for one ray (scalars x, y, like :mod:`.walls`) and lifted
with ``vmap``; :func:`ir_readings` is one robot's full sensor ring.

Khepera sensor angles (robot frame, radians, counter-clockwise from the heading;
``KHEPERA_IR_ANGLES``): 90, 45, 10, -10, -45, -90 degrees in front (sensors 0-5,
left to right) and -170, 170 at the back (6, 7).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from .walls import Shapes

Array = jax.Array

__all__ = [
    "KHEPERA_IR_ANGLES",
    "ray_circle",
    "ray_box",
    "ray_shapes",
    "ray_discs",
    "ir_distances",
    "ir_activation",
    "ir_readings",
]

#: Khepera infrared sensor directions (rad, robot frame): 6 in front, 2 at the back
KHEPERA_IR_ANGLES = tuple(math.radians(a) for a in (90.0, 45.0, 10.0, -10.0, -45.0, -90.0, -170.0, 170.0))

_TINY = 1e-9
_HUGE = 1e9


def ray_circle(ox, oy, ux, uy, centre, radius, container) -> Array:
    """Distance along the unit ray ``(o, u)`` to a circle's solid; ``inf`` on a miss.

    Obstacle: the first entry into the disc. Container (the solid is outside): the
    exit from the disc. 0 when the origin lies in the solid.
    """
    mx, my = ox - centre[0], oy - centre[1]
    b = mx * ux + my * uy
    c = mx * mx + my * my - radius * radius
    disc = b * b - c
    root = jnp.sqrt(jnp.maximum(disc, 0.0))
    entry = -b - root
    exit_ = -b + root
    obstacle = jnp.where(c <= 0.0, 0.0, jnp.where((disc >= 0.0) & (entry >= 0.0), entry, jnp.inf))
    inside = jnp.where(c < 0.0, exit_, 0.0)
    return jnp.where(container, inside, obstacle)


def ray_box(ox, oy, ux, uy, centre, half, angle, container) -> Array:
    """Distance along the unit ray ``(o, u)`` to a (rotated) box's solid; ``inf`` on a miss."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    dx, dy = ox - centre[0], oy - centre[1]
    lx, ly = c * dx + s * dy, -s * dx + c * dy  # origin in the box frame
    vx, vy = c * ux + s * uy, -s * ux + c * uy  # direction in the box frame
    # slab method; a direction parallel to a slab gets a tiny component of its sign
    vx = jnp.where(jnp.abs(vx) < _TINY, jnp.where(vx < 0, -_TINY, _TINY), vx)
    vy = jnp.where(jnp.abs(vy) < _TINY, jnp.where(vy < 0, -_TINY, _TINY), vy)
    tx1, tx2 = (-half[0] - lx) / vx, (half[0] - lx) / vx
    ty1, ty2 = (-half[1] - ly) / vy, (half[1] - ly) / vy
    t_near = jnp.maximum(jnp.minimum(tx1, tx2), jnp.minimum(ty1, ty2))
    t_far = jnp.minimum(jnp.maximum(tx1, tx2), jnp.maximum(ty1, ty2))
    inside = (jnp.abs(lx) <= half[0]) & (jnp.abs(ly) <= half[1])
    hit = (t_near <= t_far) & (t_far >= 0.0)
    obstacle = jnp.where(inside, 0.0, jnp.where(hit, jnp.maximum(t_near, 0.0), jnp.inf))
    exit_ = jnp.where(inside, jnp.clip(t_far, 0.0, _HUGE), 0.0)
    return jnp.where(container, exit_, obstacle)


def ray_shapes(shapes: Shapes, origin: Array, direction: Array) -> Array:
    """Distance from ``origin: f32[2]`` along the unit ``direction: f32[2]`` to the
    union's solid; ``inf`` if the ray hits nothing (or the union is empty)."""
    ox, oy, ux, uy = origin[0], origin[1], direction[0], direction[1]
    dc = jax.vmap(ray_circle, (None, None, None, None, 0, 0, 0))(
        ox, oy, ux, uy, shapes.circle_centre, shapes.circle_radius, shapes.circle_container
    )
    db = jax.vmap(ray_box, (None, None, None, None, 0, 0, 0, 0))(
        ox, oy, ux, uy, shapes.box_centre, shapes.box_half, shapes.box_angle, shapes.box_container
    )
    return jnp.min(jnp.concatenate([dc, db]), initial=jnp.inf)


def ray_discs(centres: Array, radii: Array, visible: Array, origin: Array, direction: Array) -> Array:
    """Distance to the first of the discs ``centres: f32[m, 2]``, ``radii: f32[m]``
    that are ``visible: bool[m]`` (e.g. everyone but the sensing robot); ``inf`` on a miss."""
    d = jax.vmap(ray_circle, (None, None, None, None, 0, 0, None))(
        origin[0], origin[1], direction[0], direction[1], centres, radii, False
    )
    return jnp.min(jnp.where(visible, d, jnp.inf), initial=jnp.inf)


def ir_distances(
    position: Array,
    theta: Array,
    radius: Array,
    angles: Array,
    shapes: Shapes,
    centres: Array,
    radii: Array,
    visible: Array,
) -> Array:
    """One robot's sensor distances ``f32[n_sensors]`` from its body surface.

    position f32[2], theta f32[] (heading), radius f32[] (body), angles f32[s]
    (sensor directions in the robot frame); walls/obstacles ``shapes``; other
    bodies ``centres f32[m, 2]``, ``radii f32[m]``, ``visible bool[m]``.
    """

    def one(alpha):
        u = jnp.stack([jnp.cos(theta + alpha), jnp.sin(theta + alpha)])
        origin = position + radius * u
        return jnp.minimum(ray_shapes(shapes, origin, u), ray_discs(centres, radii, visible, origin, u))

    return jax.vmap(one)(jnp.asarray(angles, jnp.float32))


def ir_activation(distance: Array, max_range: Array) -> Array:
    """Noise-free reading: 1 at contact, falling linearly to 0 at ``max_range``."""
    return jnp.clip(1.0 - distance / max_range, 0.0, 1.0)


def ir_readings(key: Array, distance: Array, max_range: Array, noise_std: Array) -> Array:
    """Noisy readings in [0, 1]: :func:`ir_activation` plus ``N(0, noise_std^2)``, clipped."""
    noise = noise_std * jax.random.normal(key, distance.shape, jnp.float32)
    return jnp.clip(ir_activation(distance, max_range) + noise, 0.0, 1.0)
