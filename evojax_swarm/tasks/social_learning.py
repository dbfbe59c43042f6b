"""Decentralized social learning of a phototactic policy, online inside the simulation.

Ben Zion, Fersula, Bredeche & Dauchot (2023), Sci. Robot. 8, eabo6140,
"Distributed learning of a phototactic strategy", Fig. 7 and eq. 6. No Strategy
and no trainer: every robot carries its policy and its reward in the world state
and updates them when it meets another robot (DESIGN.md, "Online learning").

- sense-act (Fig. 7B): the perceptron of :func:`~.morphobots.perceptron_go`,
  weights (w, b) drawn at equal probability from 0..255 (mapped onto [-1, 1]);
  every integrator step a robot drives (run-and-tumble) or stops on its own
  light reading;
- reward (eq. 6): ``rho_i = (1/M) sum_k P^i_k``, the time average of the robot's
  light sensor sampled every ``sense_every`` steps; an exact mean over the first
  ``window = M`` samples, then a running mean of horizon M (the robot keeps
  evaluating its current policy, and old samples fade);
- learning (Fig. 7C, F): right after sampling, every robot broadcasts (w, rho);
  a robot adopts the policy of the best-rewarded robot within
  ``communication_range`` (7 cm centre to centre, the Kilobot's infrared range)
  when that reward is higher than its own. Updates are synchronous: everybody
  decides on what was broadcast in the same round. By default the receiver
  restarts eq. 6 from zero for its new policy (it evaluates what it now runs);
  with ``inherit_reward`` it takes over the sender's reward estimate and sample
  count instead (the reward stays attached to the policy that earned it). The
  paper's Algorithm S1 (Supplementary Materials) is not available here; these
  are the two readings of the text. Inheriting lets a robot stopped in the dark
  next to a lit robot refresh a high reward forever (it re-adopts every round),
  which can trap wrong policies at the spot's rim. The paper reports F rising from
  0.4 to 0.55; what each reading reaches here is in ``benchmarks/results/NOTES.md``.

The structure (sampling period, communication range and grid, whether the light
readings are noisy) is the static :class:`LearningSpec`; the rule's numbers (M, the
reading of adoption, the noise's std) are the traced :class:`LearningRule` each swarm
carries, so that swarms with different rules are one vmapped batch: a sensitivity
sweep over them is more swarms in the same compiled call.

Neighbours within range are found through a second cell grid with cells of the
communication range (fixed capacity, with a sticky ``comm_overflow`` flag like
the contact grid's), or through all pairs (``communication="dense"``).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import struct
from evojax_swarm.physics import active2d as a
from evojax_swarm.physics.active2d import constants as C
from evojax_swarm.physics.active2d.grid import CellGrid, build_cells, candidates
from evojax_swarm.tasks.morphobots import byte_weights, perceptron_go, sense

Array = jax.Array

__all__ = [
    "LearningSpec",
    "LearningRule",
    "LearningSwarm",
    "make_learning_spec",
    "init_swarm",
    "random_policies",
    "measure",
    "best_neighbour",
    "social_update",
    "learning_period",
    "correct_policy",
]

COMMUNICATION = ("grid", "dense")


@dataclasses.dataclass(frozen=True)
class LearningSpec:
    """Static structure of the learning layer.

    sense_every: integrator steps between two samples (and two broadcasts);
    communication_range: m; grid: cells of the communication range
    (``communication == "grid"``); noisy_sensor: draw Gaussian noise on the light
    readings (its std is :attr:`LearningRule.sensor_noise`; False: no noise is drawn).
    """

    sense_every: int
    communication_range: float
    grid: CellGrid
    communication: str = "grid"
    noisy_sensor: bool = False

    def __post_init__(self):
        if self.sense_every < 1:
            raise ValueError(f"sense_every must be >= 1, got {self.sense_every}")
        if self.communication not in COMMUNICATION:
            raise ValueError(f"communication must be one of {COMMUNICATION}, got {self.communication!r}")
        if self.grid.cell_size < self.communication_range:
            raise ValueError("communication cells must be at least the communication range")


def make_learning_spec(
    world_spec: a.Spec,
    *,
    sense_every: int = 50,
    communication_range: float = C.COMMUNICATION_RANGE,
    capacity: int = 6,
    communication: str = "grid",
    noisy_sensor: bool = False,
) -> LearningSpec:
    """A learning spec whose communication grid covers the contact grid's region.

    ``capacity = 6``: discs of diameter 4.8 cm overlapping by at most 10 % fit at
    most 5 to a 7-cm cell; ``comm_overflow`` reports any shortfall."""
    g = world_spec.grid
    lower = g.origin
    upper = (g.origin[0] + g.shape[0] * g.cell_size, g.origin[1] + g.shape[1] * g.cell_size)
    grid = CellGrid.covering(lower, upper, communication_range, capacity)
    return LearningSpec(sense_every, float(communication_range), grid, communication, bool(noisy_sensor))


@struct.dataclass
class LearningRule:
    """The learning rule's numbers, traced (a leaf per swarm in a vmapped batch).

    window: f32[], M of eq. 6; inherit_reward: bool[], an adopter takes over the
    sender's reward estimate and sample count (False: it restarts eq. 6; see the
    module docstring); sensor_noise: f32[], std of the Gaussian noise on each light
    reading (drawn only where the spec's ``noisy_sensor`` is set).
    """

    window: Array
    inherit_reward: Array
    sensor_noise: Array

    @classmethod
    def make(cls, window: float = 60, inherit_reward: bool = False, sensor_noise: float = 0.0) -> LearningRule:
        if window < 1 or sensor_noise < 0:
            raise ValueError(f"window must be >= 1 and sensor_noise >= 0, got {window}, {sensor_noise}")
        return cls(window=jnp.float32(window), inherit_reward=jnp.bool_(inherit_reward),
                   sensor_noise=jnp.float32(sensor_noise))  # fmt: skip


@struct.dataclass
class LearningSwarm:
    """World plus each robot's policy and reward.

    world: the active2d World; weights: f32[n, 2], perceptron (w, b);
    reward: f32[n], rho of eq. 6; samples: f32[n], samples averaged into it
    (at most M); adoptions: int32[n], times the robot took a policy different from its own;
    rule: the swarm's :class:`LearningRule`;
    comm_overflow: bool[], sticky, a communication cell overflowed (some message
    may have been lost: the run is invalid).
    """

    world: a.World
    weights: Array
    reward: Array
    samples: Array
    adoptions: Array
    comm_overflow: Array
    rule: LearningRule
    spec: LearningSpec = struct.field(static=True)


def random_policies(key: Array, n: int) -> Array:
    """``f32[n, 2]``: weights drawn uniformly from the integers 0..255 (Fig. 7)."""
    return byte_weights(jax.random.randint(key, (n, 2), 0, 256))


def _positive(x) -> bool:
    """True where a concrete ``x`` has an entry > 0 (a traced one cannot be checked: False)."""
    try:
        return bool(np.any(np.asarray(x) > 0))
    except jax.errors.TracerArrayConversionError:
        return False


def init_swarm(
    key: Array, world: a.World, spec: LearningSpec, weights: Array | None = None, rule: LearningRule | None = None
) -> LearningSwarm:
    """Random policies (or ``weights``), no reward yet, the rule ``rule`` (default
    :meth:`LearningRule.make`'s). A rule with a noisy sensor needs ``spec.noisy_sensor``."""
    n = world.spec.n_agents
    rule = LearningRule.make() if rule is None else rule
    if not spec.noisy_sensor and _positive(rule.sensor_noise):
        raise ValueError("a rule with sensor_noise > 0 needs a LearningSpec with noisy_sensor=True")
    if weights is None:
        weights = random_policies(key, n)
    return LearningSwarm(
        world=world,
        weights=jnp.asarray(weights, jnp.float32).reshape(n, 2),
        reward=jnp.zeros(n, jnp.float32),
        samples=jnp.zeros(n, jnp.float32),
        adoptions=jnp.zeros(n, jnp.int32),
        comm_overflow=jnp.asarray(False),
        rule=rule,
        spec=spec,
    )


def correct_policy(weights: Array) -> Array:
    """bool[...]: drives in the dark (P = 0) and stops in the light (P = 1)."""
    return perceptron_go(weights, jnp.zeros(weights.shape[:-1])) & ~perceptron_go(weights, jnp.ones(weights.shape[:-1]))


def measure(swarm: LearningSwarm, reading: Array) -> LearningSwarm:
    """Add one light sample ``reading: f32[n]`` to eq. 6's average."""
    samples = jnp.minimum(swarm.samples + 1.0, swarm.rule.window)
    reward = swarm.reward + (reading - swarm.reward) / samples
    return struct.replace(swarm, reward=reward, samples=samples)


def _best_of(cand: Array, position: Array, reward: Array, in_play: Array, me: Array, radius: float):
    """Best-rewarded in-range candidate of one robot: (index, reward), (-1, -inf) if none."""
    n = position.shape[0]
    safe = jnp.minimum(cand, n - 1)
    sep = position[safe] - position[me]
    near = (cand < n) & (cand != me) & in_play[safe] & (jnp.sum(sep * sep, axis=-1) <= radius * radius)
    score = jnp.where(near, reward[safe], -jnp.inf)
    k = jnp.argmax(score)
    return jnp.where(near[k], cand[k], -1), score[k]


def best_neighbour(spec: LearningSpec, position: Array, reward: Array, in_play: Array):
    """For every robot, the best-rewarded robot within range: ``(index int32[n]``
    (-1 if nobody is in range), ``reward f32[n]`` (-inf), ``overflow bool[])``."""
    n = position.shape[0]
    me = jnp.arange(n, dtype=jnp.int32)
    if spec.communication == "dense":
        cand = jnp.broadcast_to(me, (n, n))
        overflow = jnp.asarray(False)
    else:
        cells = build_cells(spec.grid, position, in_play)
        cand = candidates(spec.grid, cells)
        overflow = cells.overflow
    best = jax.vmap(_best_of, (0, None, None, None, 0, None))
    index, score = best(cand, position, reward, in_play, me, spec.communication_range)
    return index.astype(jnp.int32), score, overflow


def social_update(swarm: LearningSwarm) -> LearningSwarm:
    """One synchronous round of broadcasts: adopt the best neighbour's policy when its
    reward beats one's own (Fig. 7C)."""
    spec, world = swarm.spec, swarm.world
    in_play = ~world.fallen
    index, score, overflow = best_neighbour(spec, world.position, swarm.reward, in_play)
    adopt = in_play & (index >= 0) & (score > swarm.reward)
    src = jnp.maximum(index, 0)
    weights = jnp.where(adopt[:, None], swarm.weights[src], swarm.weights)
    inherit = swarm.rule.inherit_reward
    reward = jnp.where(adopt, jnp.where(inherit, swarm.reward[src], 0.0), swarm.reward)
    samples = jnp.where(adopt, jnp.where(inherit, swarm.samples[src], 0.0), swarm.samples)
    changed = adopt & jnp.any(weights != swarm.weights, axis=-1)
    return struct.replace(
        swarm,
        weights=weights,
        reward=reward,
        samples=samples,
        adoptions=swarm.adoptions + changed.astype(jnp.int32),
        comm_overflow=swarm.comm_overflow | overflow,
    )


def _reading(key: Array, swarm: LearningSwarm, params: a.Params) -> Array:
    noise = swarm.rule.sensor_noise if swarm.spec.noisy_sensor else None
    return sense(key, params.light, swarm.world.position, noise)


def _act_and_step(key: Array, swarm: LearningSwarm, params: a.Params) -> LearningSwarm:
    k_sense, k_step = jax.random.split(key)
    world = swarm.world
    reading = _reading(k_sense, swarm, params)
    drive = perceptron_go(swarm.weights, reading).astype(jnp.float32)
    world = a.step(k_step, struct.replace(world, drive=drive), params)
    return struct.replace(swarm, world=world)


def learning_period(key: Array, swarm: LearningSwarm, params: a.Params) -> LearningSwarm:
    """``sense_every`` integrator steps under the robots' own policies, then one sample
    (eq. 6) and one round of broadcasts. Pure; jit and vmap it, scan it for a run."""
    k_steps, k_sense = jax.random.split(key)

    def body(s, k):
        return _act_and_step(k, s, params), None

    swarm, _ = jax.lax.scan(body, swarm, jax.random.split(k_steps, swarm.spec.sense_every))
    return social_update(measure(swarm, _reading(k_sense, swarm, params)))
