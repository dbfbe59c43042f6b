"""Terrain for swarm-bots in MJX: an arena floor with real holes and open borders.

Trianni, Nolfi & Dorigo 2006, "Hole avoidance: experiments in coordinated motion on
rough terrain" (seed 002), §2 and §4: "a square arena (side 3 m) that contains 4
evenly distributed square holes (side 60 cm)"; for the generalization tests (§4) the
same arena "without holes, but with open borders" is ``hole_size = 0``.

The floor is geometry, not a rule on positions: the arena is a set of static boxes
whose tops are the plane ``z = 0``, with nothing where a hole is or beyond an open
border. An s-bot that drives over an edge loses the support of a wheel or a caster,
hangs from the rigid links of its neighbours, tilts the chain, or falls, by the
contact physics alone. Below the arena, ``drop`` metres down, is a plane: the floor
of the room (optional: a task whose world freezes at a fall never reaches it). (The
hole-avoidance task runs its first sub-epoch, coordinated motion "in a flat
environment", in a model without this terrain: on a plane, the arena's contact pairs
would cost a step without ever touching.)

How the floor is cut into boxes
-------------------------------
Every edge of the arena and of the holes draws a grid line; the cells of the grid
that are not in a hole are floor; cells are merged along each row and then rows of
equal pieces are merged, so the paper's arena (holes of 60 cm centred at ±60 cm) is
9 boxes: 3 strips the width of the arena and 6 tiles between the holes. Every
wheel and caster can touch every box, so MJX carries one sphere-box contact slot
per (sphere, box) pair: the fewer boxes, the cheaper a physics step.

MJX's broad phase (``max_geom_pairs``, :func:`max_geom_pairs`) then keeps, of every
group of sphere-box pairs, only as many as can touch at once: the count is a bound
computed from the geometry, so no pair that can touch is ever dropped.

The ground sensors of the s-bot are rays (:func:`mujoco.mjx.ray`) cast straight
down in the chassis frame from points around the chassis; they see only the
terrain's geoms (geom group :data:`TERRAIN_GROUP`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

__all__ = ["Terrain", "hole_arena", "floor_rectangles", "TERRAIN_GROUP", "ray_down", "max_geom_pairs"]

#: geom group of every terrain geom (rays of the ground sensors see only this group)
TERRAIN_GROUP = 1

Rect = tuple[float, float, float, float]  # x_min, y_min, x_max, y_max


def _holes(arena_size: float, hole_size: float, hole_offset: float) -> tuple[Rect, ...]:
    h, o = hole_size / 2, hole_offset
    if h <= 0:
        return ()
    return tuple((sx * o - h, sy * o - h, sx * o + h, sy * o + h) for sy in (-1, 1) for sx in (-1, 1))


def floor_rectangles(arena_size: float, holes: tuple[Rect, ...]) -> tuple[Rect, ...]:
    """The floor of a square arena of side ``arena_size`` minus ``holes``, as few rectangles.

    Grid lines through every edge; floor cells merged along each row band, then bands
    of identical pieces merged. Rectangles do not overlap and cover the floor exactly.
    """
    a = arena_size / 2
    xs = sorted({round(v, 9) for v in (-a, a, *(v for r in holes for v in (r[0], r[2])))})
    ys = sorted({round(v, 9) for v in (-a, a, *(v for r in holes for v in (r[1], r[3])))})

    def is_floor(x, y):
        return not any(r[0] < x < r[2] and r[1] < y < r[3] for r in holes)

    bands = []  # (y0, y1, pieces)
    for y0, y1 in zip(ys, ys[1:]):
        pieces, start = [], None
        for x0, x1 in zip(xs, xs[1:]):
            floor = is_floor((x0 + x1) / 2, (y0 + y1) / 2)
            if floor and start is None:
                start = x0
            if not floor and start is not None:
                pieces.append((start, x0))
                start = None
        if start is not None:
            pieces.append((start, xs[-1]))
        if bands and bands[-1][2] == pieces:
            bands[-1] = (bands[-1][0], y1, pieces)
        else:
            bands.append((y0, y1, pieces))
    return tuple((x0, y0, x1, y1) for y0, y1, pieces in bands for x0, x1 in pieces)


@dataclasses.dataclass(frozen=True)
class Terrain:
    """Static geometry under and around a swarm-bot (hashable: it keys the model cache).

    ``floor``: rectangles of the arena floor (top at ``z = 0``, ``thickness`` thick);
    ``drop``: depth of the room's floor below the arena (a plane); ``room_floor =
    False`` leaves that plane out (an s-bot over a hole then falls for ever: for a task
    whose world freezes at a fall, long before the plane could be reached, it is 16 of
    the 80 contact slots of every step, never touched). Empty ``floor`` means no arena:
    the plane at ``z = 0`` is the only floor (``room_floor`` is then ignored).
    ``walls``: around the arena's border; ``cylinders``: obstacles standing on the
    floor. Both touch the s-bots' turrets only (collision bit 2): MJX has no
    cylinder-box collision, so a wall is a horizontal capsule at turret height along
    each side (capsule-cylinder is supported), ``obstacle_height`` tall at most.
    """

    floor: tuple[Rect, ...] = ()
    drop: float = 0.3
    room_floor: bool = True
    thickness: float = 0.05
    friction: float = 0.6
    walls: bool = False  # §4, Fig. 3b: "walls surrounding the arena"
    cylinders: tuple[tuple[float, float, float], ...] = ()  # §4, Fig. 3c: (x, y, radius) obstacles
    obstacle_height: float = 0.1

    @property
    def has_obstacles(self) -> bool:
        """Walls or cylinders: the turrets must collide (collision bit 2)."""
        return self.walls or bool(self.cylinders)

    def __post_init__(self):
        if self.floor and self.room_floor and self.drop <= self.thickness + 0.1:
            raise ValueError(f"drop {self.drop} m must clear the arena's thickness and an s-bot below it")

    @property
    def floor_z(self) -> float:
        """Height of the plane, the room's floor (0 without an arena)."""
        return -self.drop if self.floor else 0.0

    def asset_xml(self) -> str:
        """MJCF materials of the terrain (for ``<asset>``). The geoms use materials, not
        ``rgba``: ``mjx.ray`` indexes the material table, which must not be empty."""
        return (
            '    <material name="room" rgba="0.55 0.55 0.5 1"/>\n'
            '    <material name="arena" rgba="0.85 0.85 0.8 1"/>\n'
            '    <material name="wall" rgba="0.5 0.4 0.3 1"/>\n'
        )

    def worldbody_xml(self) -> str:
        """MJCF geoms of the terrain (for ``<worldbody>``); collision bit 1 (the ground)."""
        f = f'friction="{self.friction:.6g} 0.005 0.0001" condim="3" contype="1" conaffinity="0" group="{TERRAIN_GROUP}"'
        out = []
        if self.room_floor or not self.floor:
            out.append(f'    <geom name="floor" type="plane" pos="0 0 {self.floor_z:.6g}" size="0 0 0.05" {f} material="room"/>\n')
        t = self.thickness / 2
        for i, (x0, y0, x1, y1) in enumerate(self.floor):
            out.append(
                f'    <geom name="arena{i}" type="box" pos="{(x0 + x1) / 2:.6g} {(y0 + y1) / 2:.6g} {-t:.6g}" '
                f'size="{(x1 - x0) / 2:.6g} {(y1 - y0) / 2:.6g} {t:.6g}" {f} material="arena"/>\n'
            )
        w = f'friction="{self.friction:.6g} 0.005 0.0001" condim="3" contype="2" conaffinity="2" group="{TERRAIN_GROUP}"'
        if self.walls and self.floor:
            x0, y0 = min(r[0] for r in self.floor), min(r[1] for r in self.floor)
            x1, y1 = max(r[2] for r in self.floor), max(r[3] for r in self.floor)
            r = self.obstacle_height / 2
            for i, (ax, ay, bx, by) in enumerate(
                ((x0 - r, y0 - r, x1 + r, y0 - r), (x0 - r, y1 + r, x1 + r, y1 + r),
                 (x0 - r, y0 - r, x0 - r, y1 + r), (x1 + r, y0 - r, x1 + r, y1 + r))
            ):  # fmt: skip
                out.append(
                    f'    <geom name="wall{i}" type="capsule" fromto="{ax:.6g} {ay:.6g} {r:.6g} {bx:.6g} {by:.6g} {r:.6g}" '
                    f'size="{r:.6g}" {w} material="wall"/>\n'
                )
        h = self.obstacle_height / 2
        for i, (x, y, radius) in enumerate(self.cylinders):
            out.append(
                f'    <geom name="obstacle{i}" type="cylinder" pos="{x:.6g} {y:.6g} {h:.6g}" size="{radius:.6g} {h:.6g}" '
                f'{w} material="wall"/>\n'
            )
        return "".join(out)


def hole_arena(
    arena_size: float = 3.0,
    hole_size: float = 0.6,
    hole_offset: float = 0.6,
    drop: float = 0.3,
    friction: float = 0.6,
    walls: bool = False,
    cylinders: tuple[tuple[float, float, float], ...] = (),
    room_floor: bool = True,
) -> Terrain:
    """The hole-avoidance arena: a square of ``arena_size`` with 4 square holes of
    ``hole_size`` centred at (±hole_offset, ±hole_offset); open borders unless ``walls``;
    ``cylinders`` (x, y, radius) stand on it; ``room_floor``: the plane ``drop`` below."""
    if arena_size <= 0 or hole_size < 0:
        raise ValueError("arena_size must be > 0 and hole_size >= 0")
    holes = _holes(arena_size, hole_size, hole_offset)
    return Terrain(floor=floor_rectangles(arena_size, holes), drop=drop, friction=friction, walls=walls,
                   cylinders=tuple(tuple(float(v) for v in c) for c in cylinders), room_floor=room_floor)


def ray_down(m: mjx.Model, d: mjx.Data, points: jax.Array, frames: jax.Array, max_range: float) -> jax.Array:
    """f32[...]: distance along the chassis' -z from each point to the terrain, ``inf`` beyond ``max_range``.

    ``points`` f32[..., 3] in the world; ``frames`` f32[..., 3, 3] the rotation of the
    body each point belongs to (its -z axis is the ray). Only terrain geoms are seen.
    """
    group = tuple(int(i == TERRAIN_GROUP) for i in range(6))
    down = -frames[..., :, 2]
    flat_p, flat_v = points.reshape(-1, 3), down.reshape(-1, 3)
    dist, _ = jax.vmap(lambda p, v: mjx.ray(m, d, p, v, geomgroup=group))(flat_p, flat_v)
    dist = jnp.where((dist >= 0) & (dist <= max_range), dist, jnp.inf)
    return dist.reshape(points.shape[:-1])


def max_geom_pairs(model, terrain: Terrain, margin: float = 0.3, resolution: float = 0.01) -> int | None:
    """The smallest ``max_geom_pairs`` that never drops a pair that can touch, or ``None``.

    MJX's broad phase keeps, in each group of geom pairs, the ``max_geom_pairs`` pairs
    with the smallest ``|c1 - c2| - (rbound1 + rbound2)`` (centres and bounding
    radii). A sphere can only touch a box whose bounding sphere it overlaps, so if no
    group holds more overlapping pairs than the bound, none that touch is dropped.
    The bound: (spheres of the group) x (the most arena boxes whose bounding spheres
    one point can overlap, over the arena and ``margin`` beyond its edges, in the plane
    of the boxes' centres where the distances are smallest). Every group without an
    arena box is kept whole (the bound is at least its size). ``None``: nothing to prune.
    """
    from mujoco.mjx._src import collision_driver  # the groups MJX itself forms (private: no public API)

    boxes = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"arena{i}") for i in range(len(terrain.floor))]
    if not boxes:
        return None
    groups = collision_driver._geom_groups(model)
    arena = set(boxes)
    need = 0
    for pairs in groups.values():
        with_box = [(g1, g2) for g1, g2, _ in pairs if g1 in arena or g2 in arena]
        if not with_box:
            need = max(need, len(pairs))
            continue
        others = {g2 if g1 in arena else g1 for g1, g2 in with_box}
        radius = max(float(model.geom_rbound[g]) for g in others)
        need = max(need, len(others) * _most_overlaps(model, boxes, radius, terrain, margin, resolution))
    return need if need < max(len(p) for p in groups.values()) else None


def _most_overlaps(model, boxes, radius, terrain, margin, resolution) -> int:
    centres = np.asarray(model.geom_pos[boxes])  # static geoms: world frame
    rbound = np.asarray(model.geom_rbound[boxes])
    lo = min(r[0] for r in terrain.floor) - margin, min(r[1] for r in terrain.floor) - margin
    hi = max(r[2] for r in terrain.floor) + margin, max(r[3] for r in terrain.floor) + margin
    xs = np.arange(lo[0], hi[0] + resolution, resolution)
    ys = np.arange(lo[1], hi[1] + resolution, resolution)
    most = 0
    for y in ys:  # row by row: points f64[len(xs), 3] in the plane of the box centres
        pts = np.stack([xs, np.full_like(xs, y), np.full_like(xs, centres[0, 2])], axis=1)
        d = np.linalg.norm(pts[:, None, :] - centres[None], axis=-1)
        most = max(most, int(np.max(np.sum(d < rbound[None] + radius + resolution, axis=1))))
    return most
