"""Khepera aggregation co-learning (seed 000, "Co-learning Aggregation"; Pugh & Martinoli).

The lecture's set-up: "same neural network setup as in obstacle avoidance";
"additional capability - sense relative positions of other nearby robots";
"additional inputs to neural network - center of mass (x, y) of detected robots".
The robot, its 8 IR sensors, wheel noise, arenas, placement and the recurrent
perceptron are those of :class:`~evojax_swarm.tasks.khepera.KheperaObstacleAvoidance`
(imported, subclassed); this module adds the centre-of-mass sensor and the
aggregation fitness.

- **range**: robot j is *in range* of robot i when their centres are closer than
  ``sense_range`` (default 0.4 m, the lecture's 40 cm communication radius);
  ``RP(i)`` is that set and ``robRP(i) = |RP(i)|`` (the lecture's notation), i excluded.
- **CoM sensor** (2 inputs): the centre of mass of the robots in range, relative to
  robot i and in its own frame (x forward along the heading, y to the left),
  divided by ``sense_range`` so each input is in [-1, 1]; ``(0, 0)`` when no robot
  is in range. Additive Gaussian noise of std ``com_noise`` (in those units) is
  drawn when a robot is in range.
- **controller inputs**: 8 IR readings + CoM (x, y) + the 2 previous motor outputs
  (the recurrent connections) = 12 inputs + bias -> 2 sigmoid motor neurons,
  2 x 13 = 26 weights.
- **individual fitness** (the lecture's slide gives the formula as a picture; its
  caption: "robRP(i) is number of robots in range of robot i"). Per control step,
  from the true (noise-free) positions after the step::

      f_i = robRP(i) / (N - 1) * (1 - |c_i| / R)        (0 when robRP(i) = 0)

  with ``c_i`` the CoM of RP(i) relative to robot i and ``R = sense_range``: a robot
  scores for having many robots in range *and* for being close to their centre of
  mass; ``0 <= f_i <= 1``. Accumulated over the episode, divided by ``n_steps``.
- **group fitness** ("Group Fitness Function (average)")::

      g_i = (f_i + sum_{j in RP(i)} f_j) / (1 + robRP(i))

  the average individual fitness of robot i and the robots in its range (i
  included, so ``g_i = f_i = 0`` for an isolated robot). "Note: group fitness quite
  aligned with individual one": both reward the same configurations; the group
  one shares credit among neighbours.

``fitness = "individual"`` or ``"group"`` picks which one the optimizer maximizes;
both are reported as components (``individual``, ``group``, plus ``in_range``, the
mean robRP(i)/(N-1), and ``com_distance``, the mean |c_i| over steps with a
robot in range).

Team mapping (the lecture's "MA algorithms for MR systems" slides):

- homogeneous GA/PSO: ``heterogeneous = false`` (``team_size = 1``): the candidate
  is cloned on all ``n_agents`` robots; its fitness is the mean over robots;
- heterogeneous HGA/HPSO: ``heterogeneous = true`` (``team_size = n_agents``): each
  robot carries a different population member and gets its own (individual or
  group) fitness; one episode evaluates ``n_agents`` candidates.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from evojax_swarm.tasks.base import register_task
from evojax_swarm.ranges import Range
from evojax_swarm.tasks.khepera import N_IR, KheperaObstacleAvoidance, KheperaWorld

Array = jax.Array

__all__ = ["KheperaAggregation", "in_range", "centre_of_mass", "individual_fitness", "group_fitness"]

FITNESSES = ("individual", "group")


def in_range(position: Array, sense_range: float) -> Array:
    """bool[n, n]: robot j is in range of robot i (centre distance < range, j != i)."""
    n = position.shape[0]
    d = jnp.sqrt(jnp.sum((position[:, None, :] - position[None, :, :]) ** 2, -1))
    return (d < sense_range) & ~jnp.eye(n, dtype=bool)


def centre_of_mass(position: Array, theta: Array, sense_range: float) -> tuple[Array, Array, Array]:
    """CoM of the robots in range of each robot, in that robot's frame.

    Returns (com f32[n, 2] in metres, x forward / y left, zero when none in range;
    count f32[n] = robRP(i); mask bool[n, n] from :func:`in_range`).
    """
    mask = in_range(position, sense_range)
    count = jnp.sum(mask, axis=1).astype(position.dtype)
    rel = position[None, :, :] - position[:, None, :]  # [i, j, 2]: j relative to i (world axes)
    mean = jnp.sum(jnp.where(mask[..., None], rel, 0.0), axis=1) / jnp.maximum(count, 1.0)[:, None]
    c, s = jnp.cos(theta), jnp.sin(theta)
    local = jnp.stack([c * mean[:, 0] + s * mean[:, 1], -s * mean[:, 0] + c * mean[:, 1]], axis=1)
    return local, count, mask


def individual_fitness(position: Array, theta: Array, sense_range: float) -> Array:
    """f_i = robRP(i)/(N-1) * (1 - |c_i|/R) for every robot (0 if isolated; 0 for N = 1)."""
    n = position.shape[0]
    com, count, _ = centre_of_mass(position, theta, sense_range)
    closeness = jnp.clip(1.0 - jnp.linalg.norm(com, axis=1) / sense_range, 0.0, 1.0)
    return jnp.where(count > 0, count / max(n - 1, 1) * closeness, 0.0)


def group_fitness(individual: Array, mask: Array) -> Array:
    """g_i = mean of f over robot i and the robots in its range."""
    total = individual + jnp.sum(jnp.where(mask, individual[None, :], 0.0), axis=1)
    return total / (1.0 + jnp.sum(mask, axis=1))


@register_task("khepera_aggregation")
@dataclasses.dataclass(frozen=True)
class KheperaAggregation(KheperaObstacleAvoidance):
    """Aggregation on Khepera-like robots sensing the CoM of robots in range (module docstring)."""

    n_agents: int = 10
    arena_size: float = 1.2  # m
    sense_range: float = 0.4  # m: range of the relative-position sensor (and of the fitness)
    com_noise: float = 0.05  # std of the CoM reading noise, in units of sense_range
    fitness: str = "individual"  # "individual" | "group"

    ranges = {
        "sense_range": Range(lo=0),
        "com_noise": Range(lo=0),
    }

    def __post_init__(self):
        super().__post_init__()
        if self.fitness not in FITNESSES:
            raise ValueError(f"fitness must be one of {FITNESSES}, got {self.fitness!r}")
        if self.sense_range <= 0:
            raise ValueError(f"sense_range must be > 0, got {self.sense_range}")
        if self.n_agents < 2:
            raise ValueError("aggregation needs n_agents >= 2")

    @property
    def obs_dim(self) -> int:
        return N_IR + 2 + 2  # IR readings + CoM (x, y) + recurrent motor outputs

    def sense_com(self, key: Array, world: KheperaWorld) -> Array:
        """Noisy CoM readings f32[n, 2] (units of sense_range; 0 when none in range)."""
        com, count, _ = centre_of_mass(world.pose.position, world.pose.theta, self.sense_range)
        noise = self.com_noise * jax.random.normal(key, com.shape, com.dtype)
        return jnp.where((count > 0)[:, None], com / self.sense_range + noise, 0.0)

    def observe(self, key: Array, world: KheperaWorld) -> Array:
        return jnp.concatenate([world.ir, self.sense_com(key, world), world.motor], axis=1)

    # -- fitness -----------------------------------------------------------------
    def init_score(self, world: KheperaWorld):
        z = jnp.zeros((self.n_agents,), jnp.float32)
        return {"individual": z, "group": z, "in_range": z, "com_distance": z, "seen_steps": z}

    def score(self, score, world: KheperaWorld, new_world: KheperaWorld, actions: Array):
        pos, theta = new_world.pose.position, new_world.pose.theta
        com, count, mask = centre_of_mass(pos, theta, self.sense_range)
        f = individual_fitness(pos, theta, self.sense_range)
        seen = (count > 0).astype(jnp.float32)
        new = {
            "individual": f,
            "group": group_fitness(f, mask),
            "in_range": count / (self.n_agents - 1),
            "com_distance": seen * jnp.linalg.norm(com, axis=1),
            "seen_steps": seen,
        }
        return {k: score[k] + new[k] for k in score}

    def finalize(self, score, world: KheperaWorld):
        seen = score["seen_steps"][: self.n_learners]
        per_robot = {k: score[k][: self.n_learners] / self.n_steps for k in ("individual", "group", "in_range")}
        per_robot["com_distance"] = jnp.where(
            seen > 0, score["com_distance"][: self.n_learners] / jnp.maximum(seen, 1.0), self.sense_range
        )
        if not self.heterogeneous:
            per_robot = {k: jnp.mean(v, keepdims=True) for k, v in per_robot.items()}
        overflow = jnp.broadcast_to(world.pose.overflow.astype(jnp.float32), per_robot["individual"].shape)
        fitness = jnp.where(world.pose.overflow, jnp.nan, per_robot[self.fitness])
        return fitness, {**per_robot, "overflow": overflow}
