"""Walls, obstacles and holes as signed-distance shapes.

A :class:`Shapes` is a fixed set of circles and (rotated) boxes, each either an
*obstacle* (the solid is the inside of the shape) or a *container* (the solid is
the outside: an arena wall). Shapes compose by :func:`union`, which only
concatenates the arrays, so a scenario is e.g. ``union(circle_arena(0.75),
box((0.2, 0), (0.05, 0.3)))``.

Convention: ``signed_distance(shapes, p)`` is the distance from ``p`` to the solid,
positive in free space, negative inside the solid, and the normal points from the
solid into free space.

Walls push a disc of radius ``a`` whose centre is closer than ``a`` to the solid
with the same harmonic law as disc-disc contacts (Ben Zion et al. 2023 simulate
"active soft discs", Materials and Methods)::

    F = k_wall * (a - sdf) * normal      where sdf < a

Each shape pushes on its own and the pushes add up (a disc in the corner of two
overlapping boxes feels both); a container box is four half-planes, so a disc in
a corner of a rectangular arena feels both walls. Holes use the same shapes but
never push: a disc whose *centre* enters a hole's solid has fallen in
(:func:`in_solid`); the integrator freezes fallen discs and flags them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import struct

Array = jax.Array

__all__ = [
    "Shapes",
    "no_shapes",
    "circle",
    "box",
    "circle_arena",
    "box_arena",
    "union",
    "signed_distance",
    "in_solid",
    "wall_force",
    "bounds",
]

_TINY = 1e-12


@struct.dataclass
class Shapes:
    """A union of circles and boxes.

    circle_centre: f32[nc, 2]; circle_radius: f32[nc];
    circle_container: bool[nc] (True: the solid is outside the circle).
    box_centre: f32[nb, 2]; box_half: f32[nb, 2] (half widths in the box frame);
    box_angle: f32[nb] (rad, box frame -> world); box_container: bool[nb].
    """

    circle_centre: Array
    circle_radius: Array
    circle_container: Array
    box_centre: Array
    box_half: Array
    box_angle: Array
    box_container: Array

    @property
    def n_circles(self) -> int:
        return self.circle_radius.shape[-1]

    @property
    def n_boxes(self) -> int:
        return self.box_angle.shape[-1]


def _shapes(circles=(), boxes=()) -> Shapes:
    c = list(circles)
    b = list(boxes)
    return Shapes(
        circle_centre=jnp.asarray(np.array([x[0] for x in c], np.float32).reshape(-1, 2)),
        circle_radius=jnp.asarray(np.array([x[1] for x in c], np.float32).reshape(-1)),
        circle_container=jnp.asarray(np.array([x[2] for x in c], bool).reshape(-1)),
        box_centre=jnp.asarray(np.array([x[0] for x in b], np.float32).reshape(-1, 2)),
        box_half=jnp.asarray(np.array([x[1] for x in b], np.float32).reshape(-1, 2)),
        box_angle=jnp.asarray(np.array([x[2] for x in b], np.float32).reshape(-1)),
        box_container=jnp.asarray(np.array([x[3] for x in b], bool).reshape(-1)),
    )


def no_shapes() -> Shapes:
    """The empty union (no walls, or no holes)."""
    return _shapes()


def circle(centre, radius: float) -> Shapes:
    """A solid disc: a round obstacle, or a round hole when used in ``holes``."""
    return _shapes(circles=[(tuple(centre), float(radius), False)])


def box(centre, half_size, angle: float = 0.0) -> Shapes:
    """A solid rectangle of half widths ``half_size``, rotated by ``angle`` (rad)."""
    return _shapes(boxes=[(tuple(centre), tuple(half_size), float(angle), False)])


def circle_arena(radius: float, centre=(0.0, 0.0)) -> Shapes:
    """A circular arena: the free space is the disc, the wall is everything outside."""
    return _shapes(circles=[(tuple(centre), float(radius), True)])


def box_arena(width: float, height: float, centre=(0.0, 0.0), angle: float = 0.0) -> Shapes:
    """A rectangular arena of the given full width and height."""
    return _shapes(boxes=[(tuple(centre), (width / 2, height / 2), float(angle), True)])


def union(*parts: Shapes) -> Shapes:
    """Concatenate shape sets (outside ``jit``; every part must be unbatched)."""
    if not parts:
        return no_shapes()
    return jax.tree.map(lambda *xs: jnp.concatenate(xs, axis=0), *parts)


# --- one point against one shape ------------------------------------------------
# Written componentwise (x, y scalars, no length-2 arrays): XLA's CPU code for
# tiny minor axes is slow, and this runs for every disc and shape at every step.


def _circle_sdf(px, py, centre, radius, container):
    """Signed distance and unit normal (into free space) of one circle."""
    rx, ry = px - centre[0], py - centre[1]
    dist = jnp.sqrt(rx * rx + ry * ry)
    safe = jnp.maximum(dist, _TINY)
    # a point exactly at the centre has no direction; any unit vector will do
    ux = jnp.where(dist > _TINY, rx / safe, 1.0)
    uy = jnp.where(dist > _TINY, ry / safe, 0.0)
    sign = jnp.where(container, -1.0, 1.0)
    return sign * (dist - radius), sign * ux, sign * uy


def _to_box(px, py, centre, angle):
    c, s = jnp.cos(angle), jnp.sin(angle)
    dx, dy = px - centre[0], py - centre[1]
    return c * dx + s * dy, -s * dx + c * dy, c, s


def _box_obstacle(lx, ly, half):
    """Signed distance and outward normal of a solid axis-aligned box (box frame)."""
    qx, qy = jnp.abs(lx) - half[0], jnp.abs(ly) - half[1]
    ox, oy = jnp.maximum(qx, 0.0), jnp.maximum(qy, 0.0)
    d_out = jnp.sqrt(ox * ox + oy * oy)
    d_in = jnp.minimum(jnp.maximum(qx, qy), 0.0)
    sx, sy = jnp.where(lx >= 0, 1.0, -1.0), jnp.where(ly >= 0, 1.0, -1.0)
    safe = jnp.maximum(d_out, _TINY)
    x_face = qx >= qy  # inside: the nearest face
    nx = jnp.where(d_out > 0, sx * ox / safe, jnp.where(x_face, sx, 0.0))
    ny = jnp.where(d_out > 0, sy * oy / safe, jnp.where(x_face, 0.0, sy))
    return d_out + d_in, nx, ny


def _box_sides(lx, ly, half):
    """Distances to the right, left, top and bottom walls of a container box."""
    return half[0] - lx, half[0] + lx, half[1] - ly, half[1] + ly


def _box_sdf(px, py, centre, half, angle, container):
    lx, ly, c, s = _to_box(px, py, centre, angle)
    d_obs, nx_obs, ny_obs = _box_obstacle(lx, ly, half)
    right, left, top, bottom = _box_sides(lx, ly, half)
    d_x, nx_con = jnp.minimum(right, left), jnp.where(right <= left, -1.0, 1.0)
    d_y, ny_con = jnp.minimum(top, bottom), jnp.where(top <= bottom, -1.0, 1.0)
    x_wall = d_x <= d_y
    d_con = jnp.minimum(d_x, d_y)
    nx = jnp.where(container, jnp.where(x_wall, nx_con, 0.0), nx_obs)
    ny = jnp.where(container, jnp.where(x_wall, 0.0, ny_con), ny_obs)
    return jnp.where(container, d_con, d_obs), c * nx - s * ny, s * nx + c * ny


def _circle_push(px, py, radius, k, centre, r, container):
    sdf, nx, ny = _circle_sdf(px, py, centre, r, container)
    mag = k * jnp.maximum(radius - sdf, 0.0)
    return mag * nx, mag * ny


def _box_push(px, py, radius, k, centre, half, angle, container):
    lx, ly, c, s = _to_box(px, py, centre, angle)
    d_obs, nx_obs, ny_obs = _box_obstacle(lx, ly, half)
    obstacle = jnp.maximum(radius - d_obs, 0.0)
    # a container is four half-planes: a disc in a corner feels both walls
    right, left, top, bottom = _box_sides(lx, ly, half)
    pen = lambda d: jnp.maximum(radius - d, 0.0)  # noqa: E731
    fx = jnp.where(container, pen(left) - pen(right), obstacle * nx_obs)
    fy = jnp.where(container, pen(bottom) - pen(top), obstacle * ny_obs)
    return k * (c * fx - s * fy), k * (s * fx + c * fy)


# --- public, one point ---------------------------------------------------------------


def _all_sdf(shapes: Shapes, point: Array) -> Array:
    px, py = point[0], point[1]
    dc, _, _ = jax.vmap(_circle_sdf, (None, None, 0, 0, 0))(
        px, py, shapes.circle_centre, shapes.circle_radius, shapes.circle_container
    )
    db, _, _ = jax.vmap(_box_sdf, (None, None, 0, 0, 0, 0))(
        px, py, shapes.box_centre, shapes.box_half, shapes.box_angle, shapes.box_container
    )
    return jnp.concatenate([dc, db])


def signed_distance(shapes: Shapes, point: Array) -> Array:
    """Distance from ``point: f32[2]`` to the union's solid; ``+inf`` when empty.

    Batch over points with ``jax.vmap(signed_distance, (None, 0))``.
    """
    return jnp.min(_all_sdf(shapes, point), initial=jnp.inf)


def in_solid(shapes: Shapes, point: Array) -> Array:
    """``point: f32[2]`` lies inside any shape's solid (a fallen disc, for holes)."""
    return jnp.any(_all_sdf(shapes, point) < 0.0)


def wall_force(shapes: Shapes, point: Array, radius: Array, k_wall: Array) -> Array:
    """Harmonic push ``f32[2]`` of every shape on a disc at ``point`` of ``radius``."""
    px, py = point[0], point[1]
    cx, cy = jax.vmap(_circle_push, (None, None, None, None, 0, 0, 0))(
        px, py, radius, k_wall, shapes.circle_centre, shapes.circle_radius, shapes.circle_container
    )
    bx, by = jax.vmap(_box_push, (None, None, None, None, 0, 0, 0, 0))(
        px, py, radius, k_wall, shapes.box_centre, shapes.box_half, shapes.box_angle, shapes.box_container
    )
    return jnp.stack([jnp.sum(cx) + jnp.sum(bx), jnp.sum(cy) + jnp.sum(by)])


def bounds(shapes: Shapes, margin: float = 0.0) -> tuple[tuple[float, float], tuple[float, float]]:
    """Bounding box ``(lower, upper)`` of the containers (outside ``jit``).

    This is the region the cell grid must cover: nothing gets out of a container.
    """
    lo, hi = [], []
    cc = np.asarray(shapes.circle_container)
    for c, r in zip(np.asarray(shapes.circle_centre)[cc], np.asarray(shapes.circle_radius)[cc]):
        lo.append(c - r)
        hi.append(c + r)
    bc = np.asarray(shapes.box_container)
    for c, h, a in zip(
        np.asarray(shapes.box_centre)[bc], np.asarray(shapes.box_half)[bc], np.asarray(shapes.box_angle)[bc]
    ):
        ca, sa = abs(np.cos(a)), abs(np.sin(a))
        ext = np.array([ca * h[0] + sa * h[1], sa * h[0] + ca * h[1]])
        lo.append(c - ext)
        hi.append(c + ext)
    if not lo:
        raise ValueError("bounds() needs at least one container (circle_arena or box_arena)")
    lower = np.min(np.stack(lo), axis=0) - margin
    upper = np.max(np.stack(hi), axis=0) + margin
    return (float(lower[0]), float(lower[1])), (float(upper[0]), float(upper[1]))
