"""Khepera homing with a battery and a charging nest (Floreano & Mondada 1996).

The lecture's experiment (seed 000, "Evolving homing behavior"; Floreano & Mondada
1996, "Evolution of homing navigation in a real mobile robot", IEEE Trans. SMC-B
26(3)) on the Khepera physics of :mod:`~evojax_swarm.tasks.khepera` (active2d
differential drive, 8 ray-cast IR proximity sensors):

- arena: a rectangle of ``arena_width`` x ``arena_height`` = 45 x 40 cm with a
  boundary wall (assumed; see below);
- nest: the charging area, a disc of radius ``nest_radius`` painted on the floor and
  centred on one corner (``+x, +y``), so a quarter of it lies in the arena; a light
  tower stands above it (the slides: "light tower", charger in a corner);
- sensors, the network's 12 inputs in this order (the lecture and Floreano &
  Mondada 1996: 8 IR proximity, 2 ambient light, 1 floor brightness, 1 battery
  level): the 8 IR readings in [0, 1] (range ``ir_range``, noise ``ir_noise``); two
  ambient-light readings from the lateral sensors (Khepera sensors 0 and 5, at
  +-90 degrees); the floor sensor, 1 over the nest and 0 elsewhere, read at the
  robot's centre; the battery level in [0, 1];
- battery: full at the start of a life, drained linearly by ``1 / battery_steps``
  per control step, refilled at once whenever the floor sensor reads the nest after
  a step. The robot lives while its battery holds charge; at most ``n_steps`` = 150
  control loops (the lecture: "maximal number (150) of control loops");
- fitness (the lecture; Floreano & Mondada 1996), per control step lived::

      Phi = V (1 - i)

  with ``V = |v_l + v_r| / (2 v_max)`` the mean wheel speed from the motor commands
  (its absolute value, as in :mod:`~evojax_swarm.tasks.khepera`) and ``i`` the
  highest of the 8 IR readings the robot acted on; summed over the life and divided
  by the maximum of 150 control loops, so ``0 <= Phi <= 1`` and a robot that never
  recharges scores at most ``battery_steps / n_steps``. The battery appears nowhere
  in the fitness; only a longer life lets a robot collect more.

The episode is a fixed-length scan of ``n_steps`` with an ``alive`` flag: once the
battery is empty the motors stop and nothing more is scored. Logged per episode:
``phi`` (the fitness), ``steps`` (control loops lived), ``recharges`` (entries into
the nest), ``speed`` and ``clearance`` (mean ``V`` and ``1 - i`` per step lived).
:meth:`KheperaHoming.lives` lives the same episodes again with every control loop kept
(pose, battery, floor sensor, light readings, motor outputs, hidden activations), for
the homing study's pictures and its analysis of the hidden layer.

Controller: the ``elman`` policy (:class:`~evojax_swarm.policies.Elman`), 12 inputs,
``n_hidden`` = 5 recurrent sigmoid hidden units, 2 sigmoid motor outputs = 102
parameters. The world keeps the hidden activations (``context``) and ``observe``
appends them to the 12 readings; the policy returns them beside the two motor
outputs, which map to wheel speeds ``(2 o - 1) v_max``.

Sources. The lecture's slides (seed 000, "Evolving homing behavior") give the fitness, the
150-loop maximum, the 102 parameters, real-to-real encoding and 240 generations, and show
the set-up (light tower, charging area, the robot's sensors) without sizes or times. Of
Floreano & Mondada 1996 only the abstract could be read from the public sources at hand
(EPFL Infoscience record 63879: a discrete-time recurrent network, evolution entirely on
the real robot, a battery charger located and periodically returned to, an internal
topographic map "as function of location and remaining energy"); the numbers below that
cite the paper are recalled from it and could not be checked.

Assumed, with why:

- ``arena_width`` x ``arena_height`` = 45 x 40 cm: Floreano & Mondada 1996's arena as
  recalled ("40x45 cm"; not verified, the slides give no size);
- ``battery_steps = 50``: a full battery lasts 50 control loops, a third of the
  maximal life (the brief of issue 22 reading Floreano & Mondada 1996; not verified; the
  lecture gives only the 150);
- ``control_dt = 0.3`` s: the Khepera's sensorimotor cycle in Floreano & Mondada's
  on-board evolution, recalled as about 300 ms (not verified; not in the slides). With
  ``max_wheel_speed`` = 0.1 m/s a loop moves the robot at most 3 cm, so a full battery
  carries it 1.5 m, about 2.5 arena diagonals;
- ``nest_radius = 0.08`` m (ours: a charger a few robot diameters wide, reachable
  with the robot's centre while its body touches both walls);
- the recharge is instantaneous and full (ours, following the brief; the lecture's
  battery trace shows the level jump back to full at the nest);
- ``V`` from the motor commands, not from travelled distance (as in
  :mod:`~evojax_swarm.tasks.khepera`; the differential drive has no motor inertia, so a
  robot that reverses its wheels every loop earns ``V`` without travelling — the
  lecture's own note on obstacle avoidance in an open arena: "some of the evolved
  individuals do straight back and forth movement and achieve high score");
- the light: a point source above the nest corner; a sensor at angle ``a`` off the
  direction to the light reads ``(1 + cos a) / 2 / (1 + (d / light_scale)^2)`` with
  ``d`` its distance to the tower in the plane, ``light_scale = 0.15`` m, plus
  ``N(0, light_noise^2)``, clipped to [0, 1]; walls cast no shadow (the tower is tall).
  The broad angular response and the fall-off are ours;
- the lateral ambient sensors (0 and 5): ours (the lecture does not say which two);
- the floor sensor is binary and noise-free (ours: black paint on a white floor);
- the noise (``ir_noise``, ``light_noise``, ``wheel_noise`` = 0.05): ours, as in
  ``khepera_obstacle_avoidance``;
- robots start at a uniform random pose off the nest with a full battery (ours:
  Floreano & Mondada's robot started each life where the previous one left it).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import struct
from evojax_swarm.physics.active2d import diffdrive, raycast
from evojax_swarm.physics.active2d.walls import Shapes, box_arena, signed_distance
from evojax_swarm.policies import POLICIES, Elman, Policy
from evojax_swarm.tasks.base import register_task
from evojax_swarm.ranges import Range
from evojax_swarm.tasks.rollout import EpisodeTask

Array = jax.Array

__all__ = ["KheperaHoming", "HomingWorld", "N_SENSORS", "LIGHT_SENSORS", "LIFE_FIELDS"]

N_IR = len(raycast.KHEPERA_IR_ANGLES)
#: the Khepera sensors whose ambient-light readings the robot gets (left and right)
LIGHT_SENSORS = (0, 5)
#: readings per step: 8 IR, 2 ambient light, 1 floor, 1 battery
N_SENSORS = N_IR + len(LIGHT_SENSORS) + 2
N_MOTORS = 2
_PLACEMENT_TRIES = 32
#: what :meth:`KheperaHoming.life` returns per control loop, beside the fitness and its components
LIFE_FIELDS = ("position", "heading", "battery", "in_nest", "alive", "motors", "hidden", "light")


@struct.dataclass
class HomingWorld:
    """pose: diffdrive.Pose (positions f32[n, 2], headings f32[n], overflow);
    ir: f32[n, 8] and light: f32[n, 2], the last (noisy) readings; in_nest: bool[n],
    the floor sensor; energy: i32[n], control loops of charge left (battery level
    ``energy / battery_steps``); alive: bool[n], the battery holds charge;
    context: f32[n, n_hidden], the hidden activations of the previous step."""

    pose: diffdrive.Pose
    ir: Array
    light: Array
    in_nest: Array
    energy: Array
    alive: Array
    context: Array


@register_task("khepera_homing")
@dataclasses.dataclass(frozen=True)
class KheperaHoming(EpisodeTask):
    """Homing with a battery and a charging nest under a light (see module docstring)."""

    n_agents: int = 1
    n_steps: int = 150  # the lecture's maximal life, in control loops
    battery_steps: int = 50  # control loops a full battery lasts
    n_hidden: int = 5  # recurrent hidden units of the elman policy
    arena_width: float = 0.45  # m, along x
    arena_height: float = 0.40  # m, along y
    nest_radius: float = 0.08  # m, centred on the (+x, +y) corner
    light_scale: float = 0.15  # m, distance at which the light reading halves
    control_dt: float = 0.3  # s per control loop
    substeps: int = 12  # physics substeps per control loop
    max_wheel_speed: float = diffdrive.KHEPERA_MAX_WHEEL_SPEED
    ir_range: float = diffdrive.KHEPERA_IR_RANGE
    ir_noise: float = 0.05  # std of the additive IR reading noise (full scale 1)
    light_noise: float = 0.05  # std of the additive ambient-light reading noise
    wheel_noise: float = 0.05  # std of the multiplicative wheel-speed noise

    policy_fixes = ("n_inputs", "n_outputs", "n_hidden")
    default_policy = ("elman", {"activation": "sigmoid"})

    ranges = {
        "battery_steps": Range(lo=1, hi=10**6),
        "n_hidden": Range(lo=1),
        "arena_width": Range(lo=0, lo_open=True),
        "arena_height": Range(lo=0, lo_open=True),
        "nest_radius": Range(lo=0, lo_open=True),
        "light_scale": Range(lo=0, lo_open=True),
        "control_dt": Range(lo=0, lo_open=True),
        "substeps": Range(lo=1),
        "max_wheel_speed": Range(lo=0, lo_open=True),
        "ir_range": Range(lo=0, lo_open=True),
        "ir_noise": Range(lo=0),
        "light_noise": Range(lo=0),
        "wheel_noise": Range(lo=0),
    }

    def __post_init__(self):
        if self.n_agents != 1:
            raise ValueError(f"khepera_homing runs one robot (Floreano & Mondada 1996), got n_agents={self.n_agents}")
        if self.battery_steps < 1:
            raise ValueError(f"battery_steps must be >= 1, got {self.battery_steps}")
        policy = self.policy if self.policy is not None else self.default_policy
        if isinstance(policy, Policy) and not isinstance(policy, Elman):
            raise ValueError(f"khepera_homing needs the recurrent 'elman' policy, got {type(policy).__name__}")
        if not isinstance(policy, Elman):
            name, kwargs = policy
            if not issubclass(POLICIES.get(name, type(None)), Elman):
                raise ValueError(f"khepera_homing needs the recurrent 'elman' policy, got {name!r}")
            # the task sizes the context it carries, so it sets the hidden layer
            object.__setattr__(self, "policy", (name, {**kwargs, "n_hidden": self.n_hidden}))
        elif policy.n_hidden != self.n_hidden:
            raise ValueError(f"policy has {policy.n_hidden} hidden units, the task carries {self.n_hidden}")
        super().__post_init__()

    # -- structure -------------------------------------------------------------
    @property
    def obs_dim(self) -> int:
        return N_SENSORS + self.n_hidden  # readings + context

    @property
    def act_dim(self) -> int:
        return N_MOTORS + self.n_hidden  # motors + new hidden activations

    @property
    def episode_steps(self) -> int | None:
        return None  # a life ends when the battery is empty: the "steps" component counts it

    @property
    def walls(self) -> Shapes:
        return box_arena(self.arena_width, self.arena_height)

    @property
    def nest_centre(self) -> tuple[float, float]:
        """The charging corner, under the light tower (m)."""
        return (self.arena_width / 2, self.arena_height / 2)

    @property
    def physics(self) -> diffdrive.DiffDriveParams:
        return diffdrive.make_params(
            self.walls, max_wheel_speed=self.max_wheel_speed, dt=self.control_dt / self.substeps
        )

    # -- sensors -----------------------------------------------------------------
    def in_nest(self, position: Array) -> Array:
        """The floor sensor at the robot's centre: position f32[n, 2] -> bool[n]."""
        offset = position - jnp.asarray(self.nest_centre, jnp.float32)
        return jnp.sum(offset * offset, axis=-1) < self.nest_radius**2

    def ambient_light(self, position: Array, theta: Array) -> Array:
        """Noise-free ambient-light readings f32[n, 2] of the lateral sensors."""
        angles = jnp.asarray(raycast.KHEPERA_IR_ANGLES, jnp.float32)[jnp.asarray(LIGHT_SENSORS)]
        axis = theta[:, None] + angles[None, :]  # [n, 2]
        r = diffdrive.KHEPERA_RADIUS
        sensor = position[:, None, :] + r * jnp.stack([jnp.cos(axis), jnp.sin(axis)], -1)
        to_light = jnp.asarray(self.nest_centre, jnp.float32) - sensor
        d = jnp.sqrt(jnp.sum(to_light * to_light, -1) + 1e-12)
        cos_off = (jnp.cos(axis) * to_light[..., 0] + jnp.sin(axis) * to_light[..., 1]) / d
        return 0.5 * (1.0 + cos_off) / (1.0 + jnp.square(d / self.light_scale))

    def sense(self, key: Array, pose: diffdrive.Pose) -> tuple[Array, Array]:
        """Noisy (IR f32[n, 8], ambient light f32[n, 2]) readings."""
        k_ir, k_light = jax.random.split(key)
        n = self.n_agents
        radius = jnp.full((n,), diffdrive.KHEPERA_RADIUS, jnp.float32)
        angles = jnp.asarray(raycast.KHEPERA_IR_ANGLES, jnp.float32)
        nobody = jnp.zeros((n, n), bool)  # one robot: no other body to see
        dist = jax.vmap(raycast.ir_distances, (0, 0, 0, None, None, None, None, 0))(
            pose.position, pose.theta, radius, angles, self.walls, pose.position, radius, nobody
        )
        ir = raycast.ir_readings(k_ir, dist, self.ir_range, self.ir_noise)
        light = self.ambient_light(pose.position, pose.theta)
        light = light + self.light_noise * jax.random.normal(k_light, light.shape, jnp.float32)
        return ir, jnp.clip(light, 0.0, 1.0)

    # -- world -------------------------------------------------------------------
    def place(self, key: Array) -> tuple[Array, Array]:
        """A uniform random pose clear of the walls and off the nest: (f32[n, 2], f32[n]).

        The first of ``_PLACEMENT_TRIES`` uniform candidates whose body lies wholly
        outside the nest (the free floor is most of the arena, so a miss is vanishingly rare).
        """
        n, r = self.n_agents, diffdrive.KHEPERA_RADIUS
        half = jnp.asarray([self.arena_width / 2, self.arena_height / 2], jnp.float32) - r - 0.01
        k_pos, k_head = jax.random.split(key)
        cand = jax.random.uniform(k_pos, (n, _PLACEMENT_TRIES, 2), jnp.float32, -half, half)
        clearance = jax.vmap(jax.vmap(signed_distance, (None, 0)), (None, 0))(self.walls, cand)
        gap = jnp.sqrt(jnp.sum((cand - jnp.asarray(self.nest_centre, jnp.float32)) ** 2, -1))
        free = (clearance > r + 0.01) & (gap > self.nest_radius + r)
        position = jnp.take_along_axis(cand, jnp.argmax(free, axis=1)[:, None, None], axis=1)[:, 0]
        theta = jax.random.uniform(k_head, (n,), jnp.float32, -jnp.pi, jnp.pi)
        return position, theta

    def reset(self, key: Array) -> HomingWorld:
        k_place, k_sense = jax.random.split(key)
        position, theta = self.place(k_place)
        pose = diffdrive.Pose(position=position, theta=theta, overflow=jnp.asarray(False))
        ir, light = self.sense(k_sense, pose)
        n = self.n_agents
        return HomingWorld(
            pose=pose,
            ir=ir,
            light=light,
            in_nest=self.in_nest(position),
            energy=jnp.full((n,), self.battery_steps, jnp.int32),
            alive=jnp.ones((n,), bool),
            context=jnp.zeros((n, self.n_hidden), jnp.float32),  # ours: a life starts with a silent hidden layer
        )

    def battery_level(self, world: HomingWorld) -> Array:
        """f32[n] in [0, 1]."""
        return world.energy.astype(jnp.float32) / self.battery_steps

    def observe(self, key: Array, world: HomingWorld) -> Array:
        del key  # the readings' noise was drawn when they were taken (step / reset)
        floor = world.in_nest.astype(jnp.float32)[:, None]
        battery = self.battery_level(world)[:, None]
        return jnp.concatenate([world.ir, world.light, floor, battery, world.context], axis=1)

    def wheel_speeds(self, motors: Array) -> Array:
        """Motor outputs in [0, 1] -> commanded wheel speeds in [-v_max, v_max] (m/s)."""
        return (2.0 * motors - 1.0) * self.max_wheel_speed

    def step(self, key: Array, world: HomingWorld, actions: Array) -> HomingWorld:
        k_slip, k_sense = jax.random.split(key)
        motors, hidden = actions[:, :N_MOTORS], actions[:, N_MOTORS:]
        slip = 1.0 + self.wheel_noise * jax.random.normal(k_slip, motors.shape, jnp.float32)
        # an empty battery stops the motors
        wheels = jnp.where(world.alive[:, None], self.wheel_speeds(motors) * slip, 0.0)
        pose = diffdrive.step(world.pose, wheels, self.physics, substeps=self.substeps)
        ir, light = self.sense(k_sense, pose)
        in_nest = self.in_nest(pose.position)
        drained = world.energy - 1
        energy = jnp.where(world.alive, jnp.where(in_nest, self.battery_steps, drained), world.energy)
        return HomingWorld(
            pose=pose,
            ir=ir,
            light=light,
            in_nest=in_nest,
            energy=energy,
            alive=world.alive & (energy > 0),
            context=jnp.where(world.alive[:, None], hidden, world.context),
        )

    # -- fitness -----------------------------------------------------------------
    def init_score(self, world: HomingWorld):
        z = jnp.zeros((self.n_agents,), jnp.float32)
        return {"phi": z, "speed": z, "clearance": z, "steps": z, "recharges": z}

    def score(self, score, world: HomingWorld, new_world: HomingWorld, actions: Array):
        live = world.alive.astype(jnp.float32)  # alive when it acted
        w = 2.0 * actions[:, :N_MOTORS] - 1.0  # wheel commands over v_max, in [-1, 1]
        speed = jnp.abs(w[:, 0] + w[:, 1]) / 2.0  # V
        clearance = 1.0 - jnp.max(world.ir, axis=1)  # 1 - i, the readings acted on
        entered = (new_world.in_nest & ~world.in_nest).astype(jnp.float32)
        new = {"phi": speed * clearance, "speed": speed, "clearance": clearance, "steps": 1.0, "recharges": entered}
        return {k: score[k] + live * new[k] for k in score}

    def finalize(self, score, world: HomingWorld):
        lived = jnp.maximum(score["steps"], 1.0)
        components = {
            "phi": score["phi"] / self.n_steps,  # normalised by the maximal life
            "speed": score["speed"] / lived,
            "clearance": score["clearance"] / lived,
            "steps": score["steps"],
            "recharges": score["recharges"],
            "overflow": jnp.broadcast_to(world.pose.overflow.astype(jnp.float32), score["phi"].shape),
        }
        # an invalid run (a contact was missed) is never a best
        fitness = jnp.where(world.pose.overflow, jnp.nan, components["phi"])
        return fitness, components

    # -- lives, every control loop ------------------------------------------------
    def lives(self, keys: Array, thetas: Array) -> dict[str, np.ndarray]:
        """Lives of every genome of ``thetas`` (f32[R, dim]), one per key of ``keys`` (key[K]),
        every control loop, as host arrays with leading axes ``[R, K]``.

        Life ``(r, k)`` is the episode of ``evaluate(keys[k], thetas[r][None])`` (the
        rollout's keys, the same draws), so ``keys = jax.random.split(key, K)`` gives the
        lives of ``post_evaluate(task, thetas, key, K)``. Frame 0 is the world after
        ``reset``, frame ``t + 1`` the world after loop ``t``: ``position`` f32[R, K, T + 1, 2]
        (m), ``heading`` f32[R, K, T + 1] (rad), ``battery`` f32[R, K, T + 1] (level in
        [0, 1]), ``in_nest`` and ``alive`` bool[R, K, T + 1], ``light`` f32[R, K, T + 1, 2]
        (the ambient readings); per loop ``t``: ``motors`` f32[R, K, T, 2] (the motor
        outputs in [0, 1], left then right, 0.5 standing still) and ``hidden``
        f32[R, K, T, n_hidden] (the hidden activations computed at loop ``t``). Plus
        ``fitness`` f32[R, K] and every fitness component f32[R, K]. ``T = n_steps``; loops
        that begin with an empty battery (``alive[..., t]`` false) are kept, frozen.

        Not the Evaluator's ``record``: that one promises a drawing registered in
        :mod:`evojax_swarm.io.pictures`; the homing study draws these itself.
        """
        out = jax.device_get(_lives(self)(keys, jnp.asarray(thetas, jnp.float32)))
        frames, per_loop, fitness, components = out
        rec = {name: np.concatenate([np.asarray(first)[:, :, None], np.asarray(rest)], axis=2)
               for name, (first, rest) in frames.items()}  # fmt: skip
        rec.update({name: np.asarray(v) for name, v in per_loop.items()})
        rec["fitness"] = np.asarray(fitness)
        rec.update({name: np.asarray(v) for name, v in components.items()})
        return rec

    def life(self, key: Array, theta: Array) -> dict[str, np.ndarray]:
        """One life of :meth:`lives` (no leading axis): the episode of ``evaluate(key, theta[None])``."""
        return {name: v[0, 0] for name, v in self.lives(key[None], jnp.asarray(theta)[None]).items()}

    def frame(self, world: HomingWorld) -> dict[str, Array]:
        """What :meth:`lives` keeps of one world (the single robot's)."""
        return {"position": world.pose.position[0], "heading": world.pose.theta[0],
                "battery": self.battery_level(world)[0], "in_nest": world.in_nest[0], "alive": world.alive[0],
                "light": world.light[0]}  # fmt: skip


@functools.lru_cache(maxsize=16)
def _lives(task: KheperaHoming):
    """The jitted episode behind :meth:`KheperaHoming.lives`, vmapped over genomes and keys: the loop of
    :func:`~evojax_swarm.tasks.rollout.rollout` (same keys, same order of draws) keeping
    each loop's world, motors and hidden activations (one executable per task)."""

    def episode(key, theta):
        k_reset, k_run = jax.random.split(key)
        world = task.reset(k_reset)
        params = task.robot_params(theta[None])

        def body(carry, step_key):
            world, score = carry
            k_obs, k_act, k_step = jax.random.split(step_key, 3)
            obs = task.observe(k_obs, world)
            actions = task.act(k_act, world, params, obs)
            new_world = task.step(k_step, world, actions)
            score = task.score(score, world, new_world, actions)
            loop = {"motors": actions[0, :N_MOTORS], "hidden": actions[0, N_MOTORS:]}
            return (new_world, score), (task.frame(new_world), loop)

        keys = jax.random.split(k_run, task.n_steps)
        (last, score), (frames, per_loop) = jax.lax.scan(body, (world, task.init_score(world)), keys)
        fitness, components = task.finalize(score, last)
        first = task.frame(world)
        return ({name: (first[name], frames[name]) for name in first}, per_loop, fitness[0],
                {name: v[0] for name, v in components.items()})  # fmt: skip

    over_keys = jax.vmap(episode, in_axes=(0, None))
    return jax.jit(jax.vmap(over_keys, in_axes=(None, 0)))
