"""Hole avoidance: a swarm-bot explores an arena with holes without falling (MJX).

Trianni, Nolfi & Dorigo 2006, "Hole avoidance: experiments in coordinated motion on
rough terrain" (seed 002), §2, on the s-bot of Baldassarre et al. 2006 (IEEE TSMC-B,
§II; :mod:`evojax_swarm.tasks.coordinated_motion`, whose physics, traction sensor
and motor mapping this task reuses unchanged).

What the paper fixes, and where it is here
-------------------------------------------
- 4 s-bots rigidly linked in a line (``formation="line"``, ``links="rigid"``: one
  rigid body, :mod:`evojax_swarm.physics.mjx.formations`).
- A perceptron per s-bot, the same genome cloned on all four: 8 inputs (4 ground
  sensors, then the 4 traction inputs l, r, f, b of eq. 2 of TSMC-B) + bias -> 2
  sigmoid outputs, 18 weights; outputs scaled onto [-w_M, w_M]; turret-chassis motor
  at k (w_l - w_r) (:meth:`CoordinatedMotion.motor_commands`).
- Max wheel speed "10 rad/s, which corresponds to a maximum speed of the s-bot of
  0.15 m/s". What the task geometry depends on is the linear speed (arena and zones
  against the distance covered), and our s-bot's wheel radius is the TSMC-B one
  (r_w = 2.19 cm, not the 1.5 cm of this paper's model), so ``max_wheel_speed``
  defaults to 0.15 m/s / r_w = 6.85 rad/s.
- The turret motor: the paper says "half of the difference" of the wheel speeds;
  TSMC-B says k = r_w / d_w, the ratio at which the turret stays still in the world
  while the chassis turns in place. We keep TSMC-B's k = r_w / d_w (0.243 for our
  s-bot), the kinematically matched value, as :mod:`.coordinated_motion` does; the
  paper's 1/2 is its own model's constant, whose d_w it does not give.
- Arena: a square of 3 m with 4 evenly distributed square holes of 60 cm.
  The holes are centred at (±``hole_offset``, ±``hole_offset``) with
  ``hole_offset = 0.6`` m: the arena is then the 5 x 5 grid of the paper's 60 cm
  exploration zones with the holes on zones (1, 1), (1, 3), (3, 1), (3, 3), so every
  corridor (between two holes, and between a hole and the border) is exactly one
  zone wide — "evenly distributed" in the one layout where the gaps are all equal
  (centres at ±0.75 m, the quadrant centres, leave 45 cm to the border and 90 cm
  between holes). ``hole_offset = 0.75`` gives that layout. Outside the arena is a
  drop too (the border is open: Fig. 3a's "square arena without holes, but with
  open borders" is the same arena with ``hole_size = 0``).
- The holes are real (``hole_model = "physics"``, the default): the arena is a floor
  of 9 static boxes (:mod:`evojax_swarm.physics.mjx.terrain`) with nothing over a hole
  or beyond the open border (below it, ``drop`` = 30 cm down, the room's floor with
  ``room_floor = true``; by default it is left out, see *The drop* below). An
  s-bot that drives over an edge loses a wheel's or a caster's support and is held by
  the rigid links ("rigid connections serve as support for those s-bots that are
  suspended over the gap"), or the chain tips and falls, by the contact physics alone;
  a hanging s-bot still steers through its turret-chassis motor (the chassis turns
  under the turret even when no wheel touches the floor, as the paper says the motor is
  there for). ``hole_model = "rule"`` is the earlier geometric model (a flat plane, holes
  as a test on positions), kept for comparison.
- Ground sensors: "4 ground sensors, which are infrared proximity sensors evenly
  distributed around the chassis of the s-bot and pointed toward the ground"
  (also TSMC-B Fig. 1: "four proximity sensors oriented toward the ground" on the
  chassis). They rotate with the chassis; placement is ``ground_sensor_angles``
  (degrees in the chassis frame, x front, y left; default 45, 135, 225, 315 =
  front-left, back-left, back-right, front-right: a forward-moving s-bot that
  meets an edge at an angle learns on which side it is) on a circle of
  ``ground_sensor_radius`` = 6 cm around the chassis centre, just outside the
  wheels (±4.5 cm) and the turret (5.8 cm), so an edge is seen before a wheel
  reaches it (Fig. 1b draws them as "lines exiting from the s-bot"). Each is a ray
  (``mjx.ray``) cast from the plane of the wheel axles down the chassis' z axis onto
  the terrain: it reads 1 where a floor is within ``ground_sensor_range`` = 5 cm along
  the ray (the arena is 2.2 cm below the axles) and 0 over a hole or beyond the
  border (the room's floor is 30 cm down), plus uniform noise in ±``ground_noise``
  (clipped to [0, 1]): an IR sensor pointed at the floor sees a step in reflected
  light at an edge. A tilted chassis tilts its rays.
- Fitness, per epoch: F_e = (F_e1 + F_e2) / 2 with two sub-epochs run back to back
  in one episode of ``n_steps = e1_steps + e2_steps = 150 + 200`` cycles of 100 ms:
  e1 (cycles 0-149): flat ground without holes or border, chassis randomly
  oriented, F_e1 = ||c(T_e1) - c(0)|| / D_M(T_e1) (the coordinated-motion fitness,
  capped at 1), c the centroid of the s-bots; then the world is re-initialised
  (step 150 starts from a fresh ``mjx.Data``): e2 (cycles 150-349): at the arena
  centre, chain randomly oriented, every chassis the same random orientation;
  F_e2 = F_s F_x, F_s = 1 if no fall during e2 else 0, F_x = (zones visited by the
  swarm-bot centroid) / 25. The trainer averages F_e over M = 5 epochs
  ([trainer] n_trials = 5).

Where the paper is silent (our assumptions)
-------------------------------------------
- *What a fall is.* The paper's swarm-bot is not lost when one s-bot's centre passes
  an edge: rigid links hold s-bots "suspended over the gap", an s-bot changes direction
  "even when partially suspended", and of Fig. 3d it notes that no s-bot was
  "completely pushed out of the arena". With real holes a hanging s-bot stays level,
  held by its links, and the chain tips once its centroid is past an edge. So
  (``fall_rule = "height"``) the swarm-bot has fallen once any chassis is more than
  ``fall_depth`` = 3 cm below its rest height: a chain that tips drops its leading
  s-bot by that within a control step or two, a hanging s-bot held level never does
  (tests/test_terrain.py drives a chain over the border: level with two s-bots wholly
  beyond it, fallen when its centroid is 0-5 cm past it). Once fallen, the world is
  frozen (the physics state of the fall is kept for the remaining steps: a masked
  fixed-length scan) and scoring stops. With ``hole_model = "rule"`` the geometric
  rules apply: ``"body"`` (an s-bot wholly beyond an edge, its chassis centre farther
  than the turret radius from any floor, or the centroid over a hole), ``"sbot"``
  (any chassis centre over a hole), ``"centroid"``; how they compare in evolution is
  in ``benchmarks/results/NOTES.md``.
- *Zones visited by whom.* The paper: "the arena is virtually divided in 25 square
  zones of 60 cm side. The genotype is rewarded proportionally to the percentage
  of visited zones" (details in its ref. [11], not available). By default
  (``zone_rule="centroid"``) we count the zone of the swarm-bot centroid at every
  control step of e2, the start zone included, and divide by 25;
  ``zone_rule="sbot"`` counts the zone of every s-bot's chassis centre (a chain
  0.52 m long sweeps a band up to two zones wide). The 4 hole zones cannot be
  visited without a fall, and at 0.15 m/s for 20 s a swarm-bot covers 3 m, so
  F_x of any walk is far below 1 (a straight one from the centre: 6 zones, 0.24,
  by the centroid; the best possible, a path along the hole edges through the corners
  of 4 zones, 12 zones, 0.48: :func:`evojax_swarm.studies.hole_avoidance.exploration_bound`).
- *F_e1 capped at 1.* The centroid of a chain whose wheels turn at most w_M cannot move
  faster than w_M r_w, so the cap binds only on numerical slips; kept so that F_e1 is
  the paper's fraction of D_M whatever the physics does.
  Table 1's 0.58-0.69 with F_e1 near 0.85 needs F_x of 0.3-0.5, 8-12 zones: the
  paper's count or normalisation must have differed, so Table 1 cannot be compared
  one-to-one. Its footnote 4 says the theoretical maximum is missed only through
  e1's coordination phase, i.e. F_x = 1 was attainable: ``zones_full = n`` makes n
  zones full marks (F_x = min(1, visited / n); 6 is what a 3 m path from the centre
  along the corridors reaches by the centroid). The component ``zones`` is the raw
  count, whatever the normalisation.
- *e1 arena.* "a flat environment": an unbounded plane, and the ground sensors read 1.
  With ``hole_model = "physics"`` e1 runs in a second model of the same swarm-bot with
  the plane at ``z = 0`` and no arena geoms (:attr:`HoleAvoidance.e1_mjx_model`, the
  coordinated-motion world), and e2 in the arena's: the arena's sphere-box pairs are 4
  of every 5 contact slots of a step, and on a plane they never touch. The state moves
  between the two ``mjx.Data`` through :func:`~evojax_swarm.physics.mjx.stepping.carry_state`;
  which model a control step runs is a ``lax.cond`` on the step index, which is the same
  for every world of a batch and so stays a conditional under ``vmap``. The motion is
  the same as on the room's floor below the arena, where e1 ran before
  (tests/test_mjx_hole_avoidance.py, to 2e-4 m over 12 control steps); what it saves is
  measured in ``benchmarks/results/hole_avoidance_physics/e1_model_speed.*``.
  (Before, the first observation of e1 read 0 on every ground sensor: the rays were cast
  from a reset ``mjx.Data`` whose body poses were not yet computed. Now e1 reads 1.)
- *The drop, the sensor range and the fall depth* (30 cm, 5 cm, 3 cm) are ours; the paper
  gives none. Any drop deeper than the sensor range and an s-bot's height reads the same.
  The room's floor itself is not modelled by default (``room_floor = false``): with
  ``fall_rule = "height"`` the world freezes once a chassis is 3 cm down, and from rest
  a free fall needs 0.25 s to fall 30 cm but reaches 3 cm in 0.08 s, so the fall is
  detected at least a control step before the floor could be touched (checked in
  tests/test_terrain.py: at the detected fall the lowest chassis is ~25 cm above it);
  the plane's 16 sphere-plane contact slots, of 80, would cost every e2 step for
  nothing (timing in ``benchmarks/results/hole_avoidance_physics/``). ``room_floor =
  true`` puts it back (other fall rules need it).
- *Ground sensor noise* (5%, uniform) mirrors the traction sensor's; the paper
  gives none. Traction saturation and noise are the coordinated-motion ones.
- *Epochs.* M = 5 epochs per genotype, stated by the paper; post-evaluation over
  100 epochs with :func:`evojax_swarm.tasks.post_evaluate` (Table 1), which runs
  genomes over many epochs in one compiled call and returns per-epoch fitness and
  components.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
from mujoco import mjx

import mujoco
import numpy as np

from evojax_swarm import struct
from evojax_swarm.physics.mjx import formations as formations_lib
from evojax_swarm.physics.mjx import sensors, stepping, terrain
from evojax_swarm.tasks.base import register_task
from evojax_swarm.ranges import Range
from evojax_swarm.tasks.coordinated_motion import CoordinatedMotion, _mjx_model

Array = jax.Array

__all__ = ["HoleAvoidance", "HoleWorld", "on_ground", "floor_distance", "zone_of"]

HOLE_MODELS = ("physics", "rule")
FALL_RULES = ("height", "body", "sbot", "centroid")
ZONE_RULES = ("centroid", "sbot")


@struct.dataclass
class HoleWorld:
    data: mjx.Data
    front: Array  # f32[n_agents]: +1 on the first front, -1 after a front inversion
    start: Array  # f32[2]: centroid of the s-bots at the start of e1
    inversions: Array  # i32[n_agents]
    armed: Array  # bool[n_agents]
    t: Array  # i32[]: control steps done (e2 from t = e1_steps on)
    alive: Array  # bool[]: no fall so far
    e1_distance: Array  # f32[]: ||c(T_e1) - c(0)||, set at the end of e1
    qpos_e2: Array  # f32[nq]: the initial pose of e2, drawn at reset


def on_ground(point: Array, arena_half: float, hole_offset: float, hole_half: float) -> Array:
    """bool[]: the floor exists below ``point`` f32[2] (inside the arena, outside every hole).

    The four holes are centred at (±hole_offset, ±hole_offset), so folding the point
    into the first quadrant (|x|, |y|) leaves one hole to test.
    """
    a = jnp.abs(point)
    inside = jnp.all(a <= arena_half)
    in_hole = jnp.all(jnp.abs(a - hole_offset) < hole_half)
    return inside & ~in_hole


def floor_distance(point: Array, arena_half: float, hole_offset: float, hole_half: float) -> Array:
    """f32[]: distance from ``point`` f32[2] to the nearest floor (0 on the floor).

    Inside a hole, the distance to its nearest edge; outside the arena, the distance
    to the arena square. The corridors are wider than any body, so the nearest floor
    is never across a hole.
    """
    a = jnp.abs(point)
    outside = jnp.linalg.norm(jnp.maximum(a - arena_half, 0.0))
    into_hole = jnp.maximum(hole_half - jnp.max(jnp.abs(a - hole_offset)), 0.0)
    return jnp.where(outside > 0, outside, into_hole)


def zone_of(point: Array, arena_half: float, zone_size: float, n_side: int) -> tuple[Array, Array]:
    """(i32[] zone index row-major over the n_side x n_side grid, bool[] inside the arena)."""
    ij = jnp.floor((point + arena_half) / zone_size).astype(jnp.int32)
    inside = jnp.all(jnp.abs(point) <= arena_half)
    ij = jnp.clip(ij, 0, n_side - 1)
    return ij[1] * n_side + ij[0], inside


def _quat_mul(a: Array, b: Array) -> Array:
    """Hamilton product of quaternions (w, x, y, z)."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return jnp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


@register_task("hole_avoidance")
@dataclasses.dataclass(frozen=True)
class HoleAvoidance(CoordinatedMotion):
    """Swarm-bot hole avoidance; one genome cloned on every s-bot (``team_size == 1``).

    Inherits the s-bot, formation, traction and motor fields of
    :class:`CoordinatedMotion`; ``n_steps`` is ``e1_steps + e2_steps`` (not settable).
    """

    n_steps: int = dataclasses.field(default=350, init=False)
    e1_steps: int = 150  # T_e1, cycles of coordinated motion on flat ground
    e2_steps: int = 200  # T_e2, cycles in the arena with holes
    max_wheel_speed: float = 6.85  # rad/s: 0.15 m/s (the paper's top speed) / r_w 2.19 cm
    arena_size: float = 3.0  # m, side of the square arena
    hole_size: float = 0.6  # m, side of each square hole (0: no holes)
    hole_offset: float = 0.6  # m: holes centred at (±offset, ±offset)
    zone_size: float = 0.6  # m, side of an exploration zone (3 m / 0.6 m = 5 x 5 = 25 zones)
    ground_sensor_radius: float = 0.06  # m from the chassis centre
    ground_sensor_angles: tuple[float, ...] = (45.0, 135.0, 225.0, 315.0)  # degrees, chassis frame
    ground_noise: float = 0.05  # uniform, fraction of full scale
    hole_model: str = "physics"  # "physics": an arena of boxes over a drop; "rule": a flat plane, holes as geometry
    drop: float = 0.3  # m: depth of the room's floor below the arena (physics, room_floor), where a falling s-bot would land
    room_floor: bool = False  # physics: model the room's floor (never reached before a fall freezes the world)
    ground_sensor_range: float = 0.05  # m along the ray: the IR sensor sees a floor this close (physics)
    fall_depth: float = 0.03  # m: fallen once a chassis is this far below its rest height (fall_rule "height")
    fall_rule: str = "height"
    walls: bool = False  # §4, Fig. 3b: walls around the arena (physics only)
    obstacles: tuple[tuple[float, float, float], ...] = ()  # §4, Fig. 3c: cylinders (x, y, radius), m
    zone_rule: str = "centroid"  # who visits a zone: the swarm-bot's centroid, or any s-bot ("sbot")
    zones_full: int = 0  # zones worth F_x = 1 (F_x = min(1, visited / zones_full)); 0: all of them (25)
    # e2's chain orientation: 0, any angle (the paper's evolution); k > 0, one of k angles 360°/k apart from the
    # +x axis (§4's chain of 8, too long to turn freely between the holes, starts along a corridor: the paper does
    # not say where it starts)
    e2_chain_angles: int = 0

    ranges = {
        "e1_steps": Range(lo=1, hi=10**6),
        "e2_steps": Range(lo=0, hi=10**6),
        "arena_size": Range(lo=0, lo_open=True),
        "hole_size": Range(lo=0, lo_open=True),
        "hole_offset": Range(),
        "zone_size": Range(lo=0, lo_open=True),
        "ground_sensor_radius": Range(lo=0),
        "ground_noise": Range(lo=0),
        "drop": Range(lo=0, lo_open=True),
        "ground_sensor_range": Range(lo=0, lo_open=True),
        "fall_depth": Range(lo=0, lo_open=True),
        "zones_full": Range(lo=0),
    }

    def __post_init__(self):
        if self.e1_steps < 1 or self.e2_steps < 1:
            raise ValueError(f"e1_steps and e2_steps must be >= 1, got {self.e1_steps} and {self.e2_steps}")
        object.__setattr__(self, "n_steps", self.e1_steps + self.e2_steps)
        object.__setattr__(self, "ground_sensor_angles", tuple(float(a) for a in self.ground_sensor_angles))
        object.__setattr__(self, "obstacles", tuple(tuple(float(v) for v in o) for o in self.obstacles))
        if any(len(o) != 3 or o[2] <= 0 for o in self.obstacles):
            raise ValueError("obstacles must be (x, y, radius) triples with radius > 0")
        if not self.ground_sensor_angles:
            raise ValueError("ground_sensor_angles must name at least one sensor")
        if self.ground_sensor_radius < 0 or self.ground_noise < 0:
            raise ValueError("ground_sensor_radius and ground_noise must be >= 0")
        if self.zone_rule not in ZONE_RULES:
            raise ValueError(f"zone_rule must be one of {ZONE_RULES}, got {self.zone_rule!r}")
        if self.zones_full < 0:
            raise ValueError(f"zones_full must be >= 0 (0: every zone of the arena), got {self.zones_full}")
        if self.fall_rule not in FALL_RULES:
            raise ValueError(f"fall_rule must be one of {FALL_RULES}, got {self.fall_rule!r}")
        if self.hole_model not in HOLE_MODELS:
            raise ValueError(f"hole_model must be one of {HOLE_MODELS}, got {self.hole_model!r}")
        if self.fall_rule == "height" and self.hole_model != "physics":
            raise ValueError('fall_rule "height" needs hole_model = "physics" (with "rule" nothing falls)')
        if self.ground_sensor_range <= 0 or self.fall_depth <= 0:
            raise ValueError("ground_sensor_range and fall_depth must be > 0")
        if (self.walls or self.obstacles) and self.hole_model != "physics":
            raise ValueError('walls and obstacles need hole_model = "physics"')
        if self.hole_model == "physics" and not self.room_floor and self.fall_rule != "height":
            raise ValueError(f'fall_rule {self.fall_rule!r} on physics holes needs room_floor = true (only "height" '
                             "is sure to freeze the world before a falling s-bot could reach the room's floor)")
        if self.hole_model == "physics" and self.room_floor and self.drop <= 0.15:
            raise ValueError(f"drop must be > 0.15 m (deeper than an s-bot is tall, beyond the ground sensors), got {self.drop}")
        if self.arena_size <= 0 or self.zone_size <= 0:
            raise ValueError("arena_size and zone_size must be > 0")
        ratio = self.arena_size / self.zone_size
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(f"arena_size {self.arena_size} must be a whole multiple of zone_size {self.zone_size}")
        half = self.hole_size / 2
        if self.hole_size < 0 or (half > 0 and not half <= self.hole_offset <= self.arena_size / 2 - half):
            raise ValueError(
                f"holes of size {self.hole_size} at ±{self.hole_offset} must lie inside the arena "
                f"(side {self.arena_size}) without overlapping each other"
            )
        super().__post_init__()
        # The e2 start (arena centre, any chain orientation or one of e2_chain_angles) must be on the floor.
        if self.e2_chain_angles < 0:
            raise ValueError(f"e2_chain_angles must be >= 0, got {self.e2_chain_angles}")
        positions = np.asarray(self.swarm.formation.positions, np.float64)
        if self.e2_chain_angles == 0:
            reach = float(np.max(np.hypot(positions[:, 0], positions[:, 1])))
            clear = min(self.arena_size / 2, math.sqrt(2) * (self.hole_offset - half) if half > 0 else math.inf)
            if reach >= clear:
                raise ValueError(f"the swarm-bot (radius {reach:.3f} m) does not fit between the holes at the arena "
                                 "centre in every orientation (e2_chain_angles = 4 starts it along a corridor)")
        else:
            for k in range(self.e2_chain_angles):
                a = 2 * math.pi * k / self.e2_chain_angles
                p = positions @ np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
                if not np.all(self._start_clearance(p) > self.geometry.turret_radius):
                    raise ValueError(f"the swarm-bot turned by {math.degrees(a):.0f} deg at the arena centre is "
                                     "not wholly on the floor")

    # -- structure ------------------------------------------------------------------
    @property
    def obs_dim(self) -> int:
        return len(self.ground_sensor_angles) + 4

    @property
    def terrain(self) -> terrain.Terrain | None:
        """The arena as geometry (``hole_model = "physics"``), else ``None`` (a flat plane)."""
        if self.hole_model != "physics":
            return None
        return terrain.hole_arena(self.arena_size, self.hole_size, self.hole_offset, self.drop, self.geometry.friction,
                                  self.walls, self.obstacles, room_floor=self.room_floor)  # fmt: skip

    @property
    def swarm(self) -> formations_lib.SwarmModel:
        flat = super().swarm
        if self.hole_model != "physics":
            return flat
        return formations_lib.build(
            flat.formation, flat.geometry, flat.links, self.physics_dt, pivot_range=flat.pivot_range,
            terrain=self.terrain,
        )

    @property
    def e1_mjx_model(self) -> mjx.Model:
        """The model e1 runs in (``hole_model = "physics"``): the same swarm-bot on a plane
        at ``z = 0`` and nothing else (the coordinated-motion world), so that the arena's
        sphere-box contact pairs, 4 of every 5 contact slots, cost nothing in e1."""
        return _mjx_model(super().swarm, self.solver_options, jax.default_backend())

    @functools.cached_property
    def rest_chassis_z(self) -> float:
        """Height of the chassis origins (the wheel axles) at rest on the arena, m."""
        sw = self.swarm
        data = mujoco.MjData(sw.model)
        data.qpos[:] = sw.qpos_rest
        mujoco.mj_kinematics(sw.model, data)
        return float(np.mean(data.xpos[sw.chassis_body, 2]))

    @property
    def n_zones(self) -> int:
        return int(round(self.arena_size / self.zone_size)) ** 2

    @property
    def max_distance(self) -> float:
        """D_M(T_e1) = w_M r_w T_e1 control_dt, in metres."""
        return self.max_wheel_speed * self.geometry.wheel_radius * self.e1_steps * self.control_dt

    @property
    def holes(self) -> tuple[tuple[float, float, float, float], ...]:
        """The holes as rectangles (x_min, y_min, x_max, y_max), m, for pictures."""
        h, o = self.hole_size / 2, self.hole_offset
        if h == 0:
            return ()
        return tuple((sx * o - h, sy * o - h, sx * o + h, sy * o + h) for sx in (-1, 1) for sy in (-1, 1))

    def _on_ground(self, point: Array) -> Array:
        return on_ground(point, self.arena_size / 2, self.hole_offset, self.hole_size / 2)

    # -- sensors and falls (geometry only) ---------------------------------------------
    def sbot_frames(self, data: mjx.Data) -> tuple[Array, Array]:
        """(f32[n, 2] chassis centres, f32[n] chassis headings) in the world (floor plane).

        The chassis origin is the wheel axle's midpoint, on the vertical of the turret.
        ``mjx.step`` leaves the body poses of the start of its last physics step (10 ms old).
        """
        chassis = jnp.asarray(self.swarm.chassis_body)
        xy = data.xpos[chassis, :2]
        heading = jnp.arctan2(data.xmat[chassis, 1, 0], data.xmat[chassis, 0, 0])
        return xy, heading

    def ground_sensor_points(self, data: mjx.Data, front: Array) -> Array:
        """f32[n, n_sensors, 2]: where on the floor each ground sensor looks (world frame)."""
        xy, heading = self.sbot_frames(data)
        heading = heading + jnp.where(front < 0, math.pi, 0.0)  # second front: frame turned by 180°
        angles = heading[:, None] + jnp.radians(jnp.asarray(self.ground_sensor_angles))[None, :]
        offsets = self.ground_sensor_radius * jnp.stack([jnp.cos(angles), jnp.sin(angles)], axis=-1)
        return xy[:, None, :] + offsets

    def ground_rays(self, data: mjx.Data, front: Array) -> Array:
        """f32[n, n_sensors]: distance along each ground sensor's ray to the terrain (``inf``
        beyond ``ground_sensor_range``). The rays start on the circle of
        ``ground_sensor_radius`` in the plane of the wheel axles and point down the chassis' z."""
        chassis = jnp.asarray(self.swarm.chassis_body)
        angles = jnp.radians(jnp.asarray(self.ground_sensor_angles))[None, :] + jnp.where(front < 0, math.pi, 0.0)[:, None]
        local = self.ground_sensor_radius * jnp.stack([jnp.cos(angles), jnp.sin(angles), jnp.zeros_like(angles)], -1)
        mat = data.xmat[chassis]  # f32[n, 3, 3]
        points = data.xpos[chassis][:, None, :] + jnp.einsum("nij,nkj->nki", mat, local)
        frames = jnp.broadcast_to(mat[:, None], points.shape[:2] + (3, 3))
        return terrain.ray_down(self.mjx_model, data, points, frames, self.ground_sensor_range)

    def ground_readings(self, key: Array, world: HoleWorld) -> Array:
        """f32[n, n_sensors] in [0, 1]: 1 over the floor, 0 over a hole, plus noise.

        ``hole_model = "physics"``: a floor within ``ground_sensor_range`` along the sensor's
        ray (the room's floor ``drop`` below the arena is out of range). ``"rule"``: the
        geometric floor test. In e1 (flat ground) every sensor reads 1, for both.
        """
        if self.hole_model == "physics":
            ground = jnp.isfinite(self.ground_rays(world.data, world.front))
        else:
            points = self.ground_sensor_points(world.data, world.front)
            ground = jax.vmap(jax.vmap(self._on_ground))(points)
        ground = jnp.where(world.t >= self.e1_steps, ground, True)  # e1: flat ground everywhere
        noise = jax.random.uniform(key, ground.shape, minval=-self.ground_noise, maxval=self.ground_noise)
        return jnp.clip(ground.astype(jnp.float32) + noise, 0.0, 1.0)

    def fallen(self, data: mjx.Data) -> Array:
        """bool[]: the swarm-bot has lost its floor (see ``fall_rule``; only meaningful in e2)."""
        if self.fall_rule == "height":
            z = data.xpos[jnp.asarray(self.swarm.chassis_body), 2]
            return jnp.any(z < self.rest_chassis_z - self.fall_depth)
        xy, _ = self.sbot_frames(data)
        if self.fall_rule == "sbot":
            return ~jnp.all(jax.vmap(self._on_ground)(xy))
        centroid_off = ~self._on_ground(self._centre(data.qpos))
        if self.fall_rule == "centroid":
            return centroid_off
        # "body": an s-bot wholly beyond the edge (its turret disc over no floor), or the
        # swarm-bot's centroid over a hole (the rigid chain tips).
        arena = self.arena_size / 2, self.hole_offset, self.hole_size / 2
        gone = jax.vmap(lambda p: floor_distance(p, *arena))(xy) > self.geometry.turret_radius
        return jnp.any(gone) | centroid_off

    def _start_clearance(self, points: np.ndarray) -> np.ndarray:
        """f64[n]: distance from each point f64[n, 2] to the nearest hole or the arena's border."""
        border = self.arena_size / 2 - np.max(np.abs(points), axis=1)
        if self.hole_size <= 0:
            return border
        a, h = np.abs(points), self.hole_size / 2  # the holes are symmetric: fold into the first quadrant
        hole = np.linalg.norm(np.maximum(np.abs(a - self.hole_offset) - h, 0.0), axis=1)
        return np.minimum(border, hole)

    # -- the world ----------------------------------------------------------------
    def e2_pose(self, key: Array) -> Array:
        """f32[nq]: the rest pose turned by a random angle about the arena centre (any, or one of
        ``e2_chain_angles``), every chassis with the same random world heading."""
        sw = self.swarm
        k_chain, k_heading = jax.random.split(key)
        if self.e2_chain_angles:
            chain = (2 * math.pi / self.e2_chain_angles) * jax.random.randint(k_chain, (), 0, self.e2_chain_angles)
        else:
            chain = jax.random.uniform(k_chain, (), minval=-math.pi, maxval=math.pi)
        heading = jax.random.uniform(k_heading, (), minval=-math.pi, maxval=math.pi)
        qpos = jnp.asarray(sw.qpos_rest, jnp.float32)
        c, s = jnp.cos(chain), jnp.sin(chain)
        turn = jnp.stack([jnp.cos(chain / 2), 0.0, 0.0, jnp.sin(chain / 2)])
        for adr in sw.root_qpos.tolist():  # the free joints (one for a rigid swarm-bot)
            x, y = qpos[adr], qpos[adr + 1]
            qpos = qpos.at[adr : adr + 2].set(jnp.stack([c * x - s * y, s * x + c * y]))
            qpos = qpos.at[adr + 3 : adr + 7].set(_quat_mul(turn, qpos[adr + 3 : adr + 7]))
        # chassis heading = turret heading - hinge angle (hinge axis -z)
        return qpos.at[jnp.asarray(sw.turret_qpos)].set(chain - heading)

    def pose_data(self, qpos: Array) -> mjx.Data:
        """A fresh ``mjx.Data`` at ``qpos`` at rest, with its body poses computed."""
        return mjx.kinematics(self.mjx_model, mjx.make_data(self.mjx_model).replace(qpos=qpos))

    def reset(self, key: Array) -> HoleWorld:
        k_e1, k_e2 = jax.random.split(key)
        w = super().reset(k_e1)  # e1: the coordinated-motion start (random chassis, chain along x)
        return HoleWorld(
            data=w.data,
            front=w.front,
            start=w.start,
            inversions=w.inversions,
            armed=w.armed,
            t=jnp.zeros((), jnp.int32),
            alive=jnp.ones((), bool),
            e1_distance=jnp.zeros(()),
            qpos_e2=self.e2_pose(k_e2),
        )

    def observe(self, key: Array, world: HoleWorld) -> Array:
        k_ground, k_traction = jax.random.split(key)
        traction = sensors.swarm_traction(world.data, self.swarm)
        keys = jax.random.split(k_traction, self.n_agents)
        encode = functools.partial(sensors.encode_traction, max_force=self.traction_max, noise=self.traction_noise)
        traction = jax.vmap(encode)(keys, traction, front=world.front)
        return jnp.concatenate([self.ground_readings(k_ground, world), traction], axis=1)

    def step(self, key: Array, world: HoleWorld, actions: Array) -> HoleWorld:
        del key  # deterministic physics; the sensor noise is drawn in observe
        ctrl = self.motor_commands(actions, world.front).reshape(-1)
        data = world.data.replace(ctrl=ctrl)
        if self.hole_model == "physics":
            # ``t`` is the same for every world of a batch (it never depends on a key),
            # so under ``vmap`` this stays a conditional: each control step runs one model.
            data = jax.lax.cond(world.t < self.e1_steps, self._e1_physics, self._arena_physics, data)
        else:
            data = self._arena_physics(data)
        front, inversions, armed = world.front, world.inversions, world.armed
        if self.rotation_limit:
            angle = data.qpos[jnp.asarray(self.swarm.turret_qpos)]
            front, inversions, armed = self.front_inversion(front, inversions, armed, angle)
        return self.advance(world, data, front, inversions, armed)

    def _arena_physics(self, data: mjx.Data) -> mjx.Data:
        """One control step of physics in the task's model (the arena, or the plane of ``"rule"``)."""
        return stepping.substeps(self.mjx_model, data, self.n_substeps, self.solver_options)

    def _e1_physics(self, data: mjx.Data) -> mjx.Data:
        """One control step of e1 in :attr:`e1_mjx_model`; ``data`` (and the result) are the arena's."""
        flat = self.e1_mjx_model
        moved = stepping.substeps(flat, stepping.carry_state(data, mjx.make_data(flat)), self.n_substeps,
                                  self.solver_options)  # fmt: skip
        return stepping.carry_state(moved, data)

    def advance(self, world: HoleWorld, data: mjx.Data, front: Array, inversions: Array, armed: Array) -> HoleWorld:
        """The bookkeeping after the physics of one control step: falls, freezing, the e1 -> e2 switch."""
        t = world.t + 1
        fell = (world.t >= self.e1_steps) & self.fallen(data)
        # After a fall the world stays as it fell (masked steps of a fixed-length scan).
        keep = lambda new, old: jax.tree.map(lambda a, b: jnp.where(world.alive, a, b), new, old)  # noqa: E731
        data, front, inversions, armed = keep((data, front, inversions, armed),
                                              (world.data, world.front, world.inversions, world.armed))
        # End of e1: record its distance, start e2 from a fresh world.
        switch = t == self.e1_steps
        e1_distance = jnp.where(switch, jnp.linalg.norm(self._centre(data.qpos) - world.start), world.e1_distance)
        fresh = self.pose_data(world.qpos_e2)
        data = jax.tree.map(lambda a, b: jnp.where(switch, a, b), fresh, data)
        front = jnp.where(switch, 1.0, front)
        armed = armed | switch
        return HoleWorld(
            data=data,
            front=front,
            start=world.start,
            inversions=inversions,
            armed=armed,
            t=t,
            alive=world.alive & ~fell,
            e1_distance=e1_distance,
            qpos_e2=world.qpos_e2,
        )

    # -- fitness ------------------------------------------------------------------
    def init_score(self, world: HoleWorld):
        return {"visited": jnp.zeros(self.n_zones, bool)}

    def score(self, score, world: HoleWorld, new_world: HoleWorld, actions):
        n_side = int(round(self.arena_size / self.zone_size))
        if self.zone_rule == "centroid":
            points = self._centre(new_world.data.qpos)[None]
        else:
            points, _ = self.sbot_frames(new_world.data)
        zones, inside = jax.vmap(lambda p: zone_of(p, self.arena_size / 2, self.zone_size, n_side))(points)
        counts = (new_world.t >= self.e1_steps) & new_world.alive & inside
        hits = jnp.zeros(self.n_zones, jnp.int32).at[zones].max(counts.astype(jnp.int32)) > 0
        return {"visited": score["visited"] | hits}

    def finalize(self, score, world: HoleWorld):
        f_e1 = jnp.minimum(world.e1_distance / self.max_distance, 1.0)
        survival = world.alive.astype(jnp.float32)
        zones = jnp.sum(score["visited"]).astype(jnp.float32)
        exploration = jnp.minimum(zones / (self.zones_full or self.n_zones), 1.0)
        f_e2 = survival * exploration
        fitness = (f_e1 + f_e2) / 2
        components = {
            "distance": world.e1_distance[None],
            "f_e1": f_e1[None],
            "survival": survival[None],
            "exploration": exploration[None],
            "zones": zones[None],
            "f_e2": f_e2[None],
        }
        return fitness[None], components
