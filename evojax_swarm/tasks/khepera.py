"""Khepera obstacle avoidance (Floreano & Mondada 1996; Pugh, Zhang & Martinoli 2005).

The lecture's experiments (seed 000, "Learning to avoid obstacles", "A systematic
study on obstacle avoidance", "Co-learning obstacle avoidance") on active2d:

- robot: a differential-drive disc of 5.5 cm diameter (:mod:`~evojax_swarm.physics.active2d.diffdrive`),
  wheel speeds limited to ``max_wheel_speed``, multiplicative wheel noise
  (slip) ``wheel_noise``; 8 infrared proximity sensors (6 front, 2 back, Khepera
  angles) by ray casts against walls, obstacles and the other robots
  (:mod:`~evojax_swarm.physics.active2d.raycast`), range ``ir_range`` = 5 cm,
  additive Gaussian noise ``ir_noise`` on readings in [0, 1];
- controller: 8 IR inputs + bias -> 2 sigmoid motor neurons with recurrent
  connections, 22 weights. The recurrent layer is written as state: the world keeps
  each robot's previous motor outputs and ``observe`` appends them to the 8
  readings, so the policy is the stock ``perceptron`` with 10 inputs + bias ->
  2 sigmoid outputs = 2 x (8 + 2 + 1) = 22 weights (self and lateral recurrent
  weights of both neurons included). Outputs ``o`` in [0, 1] map to wheel speeds
  ``(2 o - 1) max_wheel_speed``;
- fitness (Floreano & Mondada 1996), per control step and robot::

      Phi = V (1 - sqrt(dv)) (1 - i)

  with ``V = |v_l + v_r| / (2 v_max)`` the mean wheel speed (its absolute value:
  straight back-and-forth motion scores, which the lecture notes evolution
  finds), ``dv = |v_l - v_r| / (2 v_max)``, both from the motor commands, and
  ``i`` the highest of the 8 readings the robot acted on; accumulated over the
  evaluation span and divided by the number of control steps, so ``0 <= Phi <= 1``.
  Logged beside it, not scored: ``forward = (v_l + v_r) / (2 v_max)``, the signed
  mean wheel speed (> 0: the front, with 6 of the 8 sensors, leads).

Team mapping (Pugh et al.'s scenarios):

- scenario 1, one robot learning: ``n_agents = 1``;
- scenario 2, one learning + one running a pre-evolved controller:
  ``n_agents = 2, n_fixed = 1, fixed_controller = (22 weights)``;
- scenario 3, two robots co-learning, both candidates from one population:
  ``n_agents = 2, heterogeneous = true`` (each robot its own population member,
  individual fitness);
- group size / distributed PSO: ``n_agents = N, heterogeneous = true``; with
  ``neighbourhood = "closest"`` or ``"radius"`` the task returns
  ``aux["neighbours"]: bool[N, N]`` from the robots' positions at the end of the
  evaluation (:func:`k_closest_neighbours` / :func:`radius_neighbours`), which the
  trainer feeds to a PSO with ``topology = "given"`` (:mod:`~evojax_swarm.strategies.pso`).

Fixed robots come last in the robot order; fitness is reported for the learning
robots only (homogeneous teams: their mean).

Arenas (``arena``): ``"open"``, a square of side ``arena_size`` with a boundary
wall; ``"maze"``, the same square with interior walls and pillars forming
corridors about 4 robot diameters wide. Robots start at uniformly random free
poses (the main noise source between evaluations, with sensor and wheel noise).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import struct
from evojax_swarm.physics.active2d import diffdrive, raycast
from evojax_swarm.physics.active2d.walls import Shapes, box, box_arena, circle, signed_distance, union
from evojax_swarm.tasks.rollout import EpisodeTask, rollout
from evojax_swarm.tasks.base import Evaluation, register_task
from evojax_swarm.ranges import Range, Rule

Array = jax.Array

__all__ = [
    "KheperaObstacleAvoidance",
    "KheperaWorld",
    "open_arena",
    "maze_arena",
    "ARENAS",
    "N_IR",
    "k_closest_neighbours",
    "radius_neighbours",
]

N_IR = len(raycast.KHEPERA_IR_ANGLES)
NEIGHBOURHOODS = ("none", "closest", "radius")
_PLACEMENT_TRIES = 32


def open_arena(size: float) -> Shapes:
    """Open space with a boundary: a square container of side ``size`` (m)."""
    return box_arena(size, size)


def maze_arena(size: float) -> Shapes:
    """A square of side ``size`` with two staggered walls and three pillars."""
    s = size
    t = 0.01  # wall half thickness
    return union(
        box_arena(s, s),
        box((-s / 6, s / 2 - 0.3 * s), (t, 0.3 * s)),  # hangs from the top wall
        box((s / 6, -s / 2 + 0.3 * s), (t, 0.3 * s)),  # stands on the bottom wall
        box((-s / 3, -s / 4), (0.06 * s, 0.06 * s)),
        circle((s / 3, s / 4), 0.06 * s),
        box((s / 3 + 0.02 * s, -s / 3), (0.08 * s, t)),
    )


ARENAS = {"open": open_arena, "maze": maze_arena}


# -- communication neighbourhoods (Pugh et al.'s distributed PSO) ------------------
def _squared_distances(positions: Array) -> Array:
    delta = positions[:, None, :] - positions[None, :, :]
    return jnp.sum(delta * delta, axis=-1)


def k_closest_neighbours(positions: Array, k: int) -> Array:
    """Self plus the ``k`` nearest other robots (capacity-limited communication).

    positions: f32[n, 2] (any trailing dimension works). Returns bool[n, n].
    Ties in distance go to the lower index (``lax.top_k`` is stable). ``k`` is
    static and must satisfy ``0 <= k < n``.
    """
    n = positions.shape[0]
    if not 0 <= k < n:
        raise ValueError(f"k must be in [0, {n}), got {k}")
    d2 = _squared_distances(positions)
    # Self is listed separately, so it must not take one of the k places.
    d2 = jnp.where(jnp.eye(n, dtype=bool), jnp.inf, d2)
    _, nearest = jax.lax.top_k(-d2, k)  # int[n, k]
    chosen = jnp.zeros((n, n), bool).at[jnp.arange(n)[:, None], nearest].set(True)
    return chosen | jnp.eye(n, dtype=bool)


def radius_neighbours(positions: Array, radius: float | Array) -> Array:
    """Self plus every robot within ``radius`` (range-limited communication).

    positions: f32[n, 2]; radius in the same unit (Pugh et al.: 0.4 m).
    Distance exactly ``radius`` counts as in range. Returns bool[n, n].
    """
    n = positions.shape[0]
    within = _squared_distances(positions) <= jnp.square(radius)
    return within | jnp.eye(n, dtype=bool)


@struct.dataclass
class KheperaWorld:
    """pose: diffdrive.Pose (positions f32[n, 2], headings f32[n], overflow);
    ir: f32[n, 8], the last (noisy) readings; motor: f32[n, 2], the last motor
    outputs in [0, 1] (the recurrent inputs)."""

    pose: diffdrive.Pose
    ir: Array
    motor: Array


@register_task("khepera_obstacle_avoidance")
@dataclasses.dataclass(frozen=True)
class KheperaObstacleAvoidance(EpisodeTask):
    """Obstacle avoidance on Khepera-like robots (see module docstring)."""

    n_agents: int = 1
    n_steps: int = 200  # 20 s at control_dt = 0.1 s
    arena: str = "open"
    arena_size: float = 0.8  # m
    control_dt: float = 0.1  # s per control step
    substeps: int = 4  # physics substeps per control step
    max_wheel_speed: float = diffdrive.KHEPERA_MAX_WHEEL_SPEED
    ir_range: float = diffdrive.KHEPERA_IR_RANGE
    ir_noise: float = 0.05  # std of the additive reading noise (full scale 1)
    wheel_noise: float = 0.05  # std of the multiplicative wheel-speed noise
    n_fixed: int = 0  # robots running fixed_controller (scenario 2)
    fixed_controller: tuple = ()  # their 22 weights
    neighbourhood: str = "none"  # "none" | "closest" | "radius": aux["neighbours"] for PSO
    k_closest: int = 2
    comm_radius: float = 0.4  # m
    contacts: str = "dense"  # "dense" (all pairs) or "grid" (active2d cell grid)

    default_policy = ("perceptron", {"activation": "sigmoid"})

    ranges = {
        "arena_size": Range(lo=0, lo_open=True),
        "control_dt": Range(lo=0, lo_open=True),
        "substeps": Range(lo=1),
        "max_wheel_speed": Range(lo=0, lo_open=True),
        "ir_range": Range(lo=0, lo_open=True),
        "ir_noise": Range(lo=0),
        "wheel_noise": Range(lo=0),
        "n_fixed": Range(lo=0),
        "k_closest": Range(lo=1),
        "comm_radius": Range(lo=0),
    }
    rules = (Rule(("n_fixed", "n_agents"), lambda f, n: f < n, "n_fixed < n_agents"),)

    @property
    def provides_neighbours(self) -> bool:
        return self.neighbourhood != "none"

    def __post_init__(self):
        super().__post_init__()
        if self.arena not in ARENAS:
            raise ValueError(f"arena must be one of {sorted(ARENAS)}, got {self.arena!r}")
        if not 0 <= self.n_fixed < self.n_agents:
            raise ValueError(f"n_fixed must be in [0, n_agents={self.n_agents}), got {self.n_fixed}")
        if self.n_fixed and len(self.fixed_controller) != self.policy.n_params:
            raise ValueError(
                f"fixed_controller needs {self.policy.n_params} weights, got {len(self.fixed_controller)}"
            )
        if self.neighbourhood not in NEIGHBOURHOODS:
            raise ValueError(f"neighbourhood must be one of {NEIGHBOURHOODS}, got {self.neighbourhood!r}")
        if self.neighbourhood == "closest" and not 0 <= self.k_closest < self.n_learners:
            raise ValueError(f"k_closest must be in [0, {self.n_learners}), got {self.k_closest}")
        if self.contacts not in ("dense", "grid"):
            raise ValueError(f'contacts must be "dense" or "grid", got {self.contacts!r}')
        object.__setattr__(self, "fixed_controller", tuple(float(w) for w in self.fixed_controller))

    # -- structure -------------------------------------------------------------
    @property
    def obs_dim(self) -> int:
        return N_IR + 2  # readings + recurrent motor outputs

    @property
    def act_dim(self) -> int:
        return 2

    @property
    def n_learners(self) -> int:
        return self.n_agents - self.n_fixed

    @property
    def team_size(self) -> int:
        return self.n_learners if self.heterogeneous else 1

    @property
    def walls(self) -> Shapes:
        return ARENAS[self.arena](self.arena_size)

    @property
    def physics(self) -> diffdrive.DiffDriveParams:
        return diffdrive.make_params(
            self.walls, max_wheel_speed=self.max_wheel_speed, dt=self.control_dt / self.substeps
        )

    def _grid(self):
        if self.contacts != "grid":
            return None
        from evojax_swarm.physics.active2d.grid import CellGrid

        h = self.arena_size / 2 + diffdrive.KHEPERA_RADIUS
        return CellGrid.covering((-h, -h), (h, h), diffdrive.KHEPERA_DIAMETER, 4)

    def robot_params(self, thetas: Array) -> Array:
        """f32[team_size, dim] -> f32[n_agents, dim]: learners first, fixed robots last."""
        if self.heterogeneous:
            learners = thetas
        else:
            learners = jnp.broadcast_to(thetas[0], (self.n_learners, thetas.shape[-1]))
        if not self.n_fixed:
            return learners
        fixed = jnp.broadcast_to(jnp.asarray(self.fixed_controller, thetas.dtype), (self.n_fixed, thetas.shape[-1]))
        return jnp.concatenate([learners, fixed], axis=0)

    # -- world -------------------------------------------------------------------
    def sense(self, key: Array, pose: diffdrive.Pose) -> Array:
        """Noisy IR readings f32[n, 8] of every robot (walls, obstacles, other robots)."""
        n = self.n_agents
        radius = jnp.full((n,), diffdrive.KHEPERA_RADIUS, jnp.float32)
        angles = jnp.asarray(raycast.KHEPERA_IR_ANGLES, jnp.float32)
        others = ~jnp.eye(n, dtype=bool)
        dist = jax.vmap(raycast.ir_distances, (0, 0, 0, None, None, None, None, 0))(
            pose.position, pose.theta, radius, angles, self.walls, pose.position, radius, others
        )
        return raycast.ir_readings(key, dist, self.ir_range, self.ir_noise)

    def place(self, key: Array) -> tuple[Array, Array]:
        """Uniform random free poses, robots apart: (positions f32[n, 2], headings f32[n]).

        Each robot takes the first of ``_PLACEMENT_TRIES`` uniform candidates that is
        clear of the walls and of the robots placed before it (fixed capacity; the
        arenas here leave most of the floor free, so a miss is vanishingly rare).
        """
        n, r = self.n_agents, diffdrive.KHEPERA_RADIUS
        half = self.arena_size / 2 - r - 0.01
        k_pos, k_head = jax.random.split(key)
        cand = jax.random.uniform(k_pos, (n, _PLACEMENT_TRIES, 2), jnp.float32, -half, half)
        walls = self.walls
        clearance = jax.vmap(jax.vmap(signed_distance, (None, 0)), (None, 0))(walls, cand)

        def put(placed, i):
            c = cand[i]  # [tries, 2]
            gap = jnp.sqrt(jnp.sum((c[:, None, :] - placed[None, :, :]) ** 2, -1))  # [tries, n]
            free = (clearance[i] > r + 0.01) & jnp.all(gap > 2 * r + 0.01, axis=1)
            choice = c[jnp.argmax(free)]
            return placed.at[i].set(choice), None

        far = jnp.full((n, 2), 1e3, jnp.float32)
        position, _ = jax.lax.scan(put, far, jnp.arange(n))
        theta = jax.random.uniform(k_head, (n,), jnp.float32, -jnp.pi, jnp.pi)
        return position, theta

    def reset(self, key: Array) -> KheperaWorld:
        k_place, k_sense = jax.random.split(key)
        position, theta = self.place(k_place)
        pose = diffdrive.Pose(position=position, theta=theta, overflow=jnp.asarray(False))
        motor = jnp.full((self.n_agents, 2), 0.5, jnp.float32)  # both wheels at rest
        return KheperaWorld(pose=pose, ir=self.sense(k_sense, pose), motor=motor)

    def observe(self, key: Array, world: KheperaWorld) -> Array:
        del key  # the readings' noise was drawn when they were taken (step / reset)
        return jnp.concatenate([world.ir, world.motor], axis=1)

    def wheel_speeds(self, actions: Array) -> Array:
        """Motor outputs in [0, 1] -> commanded wheel speeds in [-v_max, v_max] (m/s)."""
        return (2.0 * actions - 1.0) * self.max_wheel_speed

    def step(self, key: Array, world: KheperaWorld, actions: Array) -> KheperaWorld:
        k_slip, k_sense = jax.random.split(key)
        slip = 1.0 + self.wheel_noise * jax.random.normal(k_slip, actions.shape, jnp.float32)
        wheels = self.wheel_speeds(actions) * slip
        pose = diffdrive.step(
            world.pose, wheels, self.physics, substeps=self.substeps, neighbours=self.contacts, grid=self._grid()
        )
        return KheperaWorld(pose=pose, ir=self.sense(k_sense, pose), motor=actions)

    # -- fitness -----------------------------------------------------------------
    def init_score(self, world: KheperaWorld):
        z = jnp.zeros((self.n_agents,), jnp.float32)
        return {"phi": z, "speed": z, "straightness": z, "clearance": z, "forward": z}

    def score(self, score, world: KheperaWorld, new_world: KheperaWorld, actions: Array):
        w = 2.0 * actions - 1.0  # wheel commands over v_max, in [-1, 1]
        speed = jnp.abs(w[:, 0] + w[:, 1]) / 2.0  # V
        straightness = 1.0 - jnp.sqrt(jnp.abs(w[:, 0] - w[:, 1]) / 2.0)  # 1 - sqrt(dv)
        clearance = 1.0 - jnp.max(world.ir, axis=1)  # 1 - i, the readings acted on
        phi = speed * straightness * clearance
        forward = (w[:, 0] + w[:, 1]) / 2.0  # signed V: which side leads (not scored)
        new = {"phi": phi, "speed": speed, "straightness": straightness, "clearance": clearance, "forward": forward}
        return {k: score[k] + new[k] for k in score}

    def finalize(self, score, world: KheperaWorld):
        per_robot = {k: v[: self.n_learners] / self.n_steps for k, v in score.items()}
        if not self.heterogeneous:
            per_robot = {k: jnp.mean(v, keepdims=True) for k, v in per_robot.items()}
        overflow = jnp.broadcast_to(world.pose.overflow.astype(jnp.float32), per_robot["phi"].shape)
        # an invalid run (a contact was missed) is never a best
        fitness = jnp.where(world.pose.overflow, jnp.nan, per_robot["phi"])
        return fitness, {**per_robot, "overflow": overflow}

    def evaluate(self, key: Array, thetas: Array) -> Evaluation:
        if self.neighbourhood == "none":
            return super().evaluate(key, thetas)
        fitness, components, final = rollout(self, key, thetas, record_every=self.n_steps)
        position = final.pose.position[-1, : self.n_learners]
        if self.neighbourhood == "closest":
            nb = k_closest_neighbours(position, self.k_closest)
        else:
            nb = radius_neighbours(position, self.comm_radius)
        return Evaluation(fitness=fitness, components=components, aux={"neighbours": nb})

    # -- pictures ----------------------------------------------------------------
    def record(self, key: Array, theta: Array) -> dict[str, np.ndarray]:
        """One episode of ``theta`` on every learning robot, every control step.

        A heterogeneous team runs it as a homogeneous one. Returns ``position``
        f32[n_steps + 1, n_agents, 2] and ``heading`` f32[n_steps + 1, n_agents]
        (frame 0 is the world after ``reset``), ``fitness`` f32[] and every fitness
        component f32[]; fixed robots (if any) are the last ``n_fixed``.
        """
        solo = dataclasses.replace(self, heterogeneous=False) if self.heterogeneous else self
        fitness, components, position, heading = jax.device_get(
            _recording_episode(solo)(key, jnp.asarray(theta, jnp.float32)[None])
        )
        return {
            "position": np.asarray(position),
            "heading": np.asarray(heading),
            "fitness": np.asarray(fitness)[0],
            **{name: np.asarray(v)[0] for name, v in components.items()},
        }


@functools.lru_cache(maxsize=16)
def _recording_episode(task: KheperaObstacleAvoidance):
    """The jitted episode behind :meth:`KheperaObstacleAvoidance.record`, every step kept
    (one per task: a second recording of the same task reuses its executable)."""

    @jax.jit
    def episode(key, thetas):
        fitness, components, frames = rollout(task, key, thetas, record_every=1, record=lambda w: w.pose)
        first = task.reset(jax.random.split(key)[0]).pose  # rollout's first world
        position = jnp.concatenate([first.position[None], frames.position])
        heading = jnp.concatenate([first.theta[None], frames.theta])
        return fitness, components, position, heading

    return episode
