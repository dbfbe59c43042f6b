"""Coordinated motion of a swarm-bot of physically linked s-bots (MJX).

Baldassarre, Trianni, Bonani, Mondada, Dorigo & Nolfi 2006, "Self-organized
coordinated motion in groups of physically connected robots", IEEE TSMC-B, §II:

- every s-bot runs the same perceptron (homogeneous team): 4 traction inputs
  (l, r, f, b, eq. 2) + bias -> 2 sigmoid motor units (eq. 1), scaled onto
  [-w_M, w_M], w_M = 3.375 rad/s; the turret-chassis motor turns at
  k (w_l - w_r), k = r_w / d_w;
- a trial is T = 150 cycles of 100 ms, each cycle ``control_dt / physics_dt``
  physics steps of 10 ms under one ``lax.scan``; chassis orientations are random
  at the start (the turrets, linked to each other, keep the formation), from the
  pose settled on the floor (``SwarmModel.qpos_rest``);
- fitness (eq. 3, one trial): ||c(T) - c(0)|| / D_M(T), c the centre of mass of
  the s-bots, D_M(T) = w_M r_w T control_dt the distance one s-bot covers at full
  speed; the trainer averages it over the trials ([trainer] n_trials = 5);
- optional ±180° turret rotational limit with the front inversion of §III-B:
  when the turret-chassis angle reaches ``inversion_angle`` (just inside the limit)
  the s-bot swaps its fronts (sensor reading rotated by 180°, motor commands
  swapped and negated); it re-arms once the angle is back below
  ``inversion_angle - rearm_margin``, so that one excursion is one inversion.

The generalization conditions of §IV are fields: ``formation`` (line, square, star,
object), ``n_agents`` (line length; 4 for square and object, 8 for star), ``links``
(rigid: one rigid body; weld: weld equalities; semirigid: pivoting links, by at
most ``pivot_range`` degrees, 180 for a free pivot), ``rotation_limit``; their trials
last 250 cycles (25 s).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from evojax_swarm import struct
from evojax_swarm.physics.mjx import formations as formations_lib
from evojax_swarm.physics.mjx import sensors, stepping
from evojax_swarm.physics.mjx.sbot import SBotGeometry
from evojax_swarm.tasks.rollout import EpisodeTask, rollout
from evojax_swarm.tasks.base import register_task
from evojax_swarm.ranges import Range, Rule

Array = jax.Array

__all__ = ["CoordinatedMotion", "SwarmWorld"]

_FIXED_SIZE = {"square": 4, "star": 8}


@struct.dataclass
class SwarmWorld:
    data: mjx.Data
    front: Array  # f32[n_agents]: +1 on the first front, -1 after a front inversion
    start: Array  # f32[2]: centre of mass of the s-bots at t = 0
    inversions: Array  # i32[n_agents]: front inversions so far
    armed: Array  # bool[n_agents]: the next crossing of inversion_angle inverts the front


@register_task("coordinated_motion")
@dataclasses.dataclass(frozen=True)
class CoordinatedMotion(EpisodeTask):
    """Swarm-bot coordinated motion; one genome cloned on every s-bot (``team_size == 1``)."""

    n_agents: int = 4
    n_steps: int = 150
    formation: str = "line"
    links: str = "rigid"
    pivot_range: float | None = formations_lib.SEMIRIGID_PIVOT_DEG  # semirigid only; None or 180: free
    rotation_limit: bool = False
    inversion_angle: float = 175.0  # degrees: where the front inversion triggers (limit 180)
    rearm_margin: float = 10.0  # degrees
    control_dt: float = 0.1
    physics_dt: float = 0.01
    max_wheel_speed: float = 3.375  # w_M, rad/s
    traction_max: float = 4.0  # N: saturation of the traction sensor
    traction_noise: float = 0.05  # fraction of full scale, uniform
    object_radius: float = 0.1
    object_mass: float = 0.1  # kg: "a lightweight object" (the paper gives no mass)
    object_friction: float | None = None  # with the floor; None: the s-bots' 0.6 (the paper gives none)
    link_gap: float = 0.02  # m between linked turrets (the gripper)
    solver: str = "newton"
    solver_iterations: int = 1
    ls_iterations: int = 4
    jacobian: str = "auto"  # sparse on CPU, dense on GPU
    cholesky: str = "auto"  # pure JAX on CPU (no LAPACK: cannot deadlock), library elsewhere

    default_policy = ("perceptron", {"activation": "sigmoid"})

    ranges = {
        "n_agents": Range(lo=1, hi=64),  # one MJX model holds every s-bot: its size grows with each
        "pivot_range": Range(lo=0),
        "inversion_angle": Range(lo=0, hi=180, lo_open=True, hi_open=True),
        "rearm_margin": Range(lo=0, lo_open=True),
        "control_dt": Range(lo=0, lo_open=True),
        "physics_dt": Range(lo=0, lo_open=True),
        "max_wheel_speed": Range(lo=0, lo_open=True),
        "traction_max": Range(lo=0, lo_open=True),
        "traction_noise": Range(lo=0),
        "object_radius": Range(lo=0, lo_open=True),
        "object_mass": Range(lo=0, lo_open=True),
        "object_friction": Range(lo=0),
        "link_gap": Range(lo=0, hi=1),  # metres between linked s-bots (0.02): beyond, positions overflow f32
        "solver_iterations": Range(lo=1),
        "ls_iterations": Range(lo=1),
    }
    rules = (
        Rule(("rearm_margin", "inversion_angle"), lambda m, a: m < a, "rearm_margin < inversion_angle"),
        Rule(("physics_dt", "control_dt"), lambda p, c: p <= c <= 10_000 * p,
             "physics_dt <= control_dt <= 10000 physics_dt (integrator substeps per control step)"),
    )

    def __post_init__(self):
        if self.formation not in formations_lib.FORMATIONS:
            raise ValueError(f"formation must be one of {tuple(formations_lib.FORMATIONS)}, got {self.formation!r}")
        if self.formation in _FIXED_SIZE and self.n_agents != _FIXED_SIZE[self.formation]:
            raise ValueError(f"formation {self.formation!r} has {_FIXED_SIZE[self.formation]} s-bots, n_agents={self.n_agents}")
        if self.links not in formations_lib.LINKS:
            raise ValueError(f"links must be one of {formations_lib.LINKS}, got {self.links!r}")
        if self.heterogeneous:
            raise ValueError("coordinated motion clones one genome on every s-bot (heterogeneous=false)")
        ratio = self.control_dt / self.physics_dt
        if ratio < 1 or abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(f"control_dt {self.control_dt} must be a whole multiple of physics_dt {self.physics_dt}")
        if not 0 < self.inversion_angle < 180:
            raise ValueError(f"inversion_angle must be in (0, 180) degrees, got {self.inversion_angle}")
        if not 0 < self.rearm_margin < self.inversion_angle:
            raise ValueError(f"rearm_margin must be in (0, inversion_angle), got {self.rearm_margin}")
        if self.object_mass <= 0 or (self.object_friction is not None and self.object_friction < 0):
            raise ValueError(f"object_mass must be > 0 and object_friction >= 0, got {self.object_mass}, {self.object_friction}")
        self.solver_options  # noqa: B018  (validates solver, jacobian, cholesky now, not at trace time)
        super().__post_init__()

    # -- structure ------------------------------------------------------------------
    @property
    def obs_dim(self) -> int:
        return 4

    @property
    def act_dim(self) -> int:
        return 2

    @property
    def n_substeps(self) -> int:
        return int(round(self.control_dt / self.physics_dt))

    @property
    def geometry(self) -> SBotGeometry:
        return SBotGeometry(rotation_limit=180.0 if self.rotation_limit else None)

    @property
    def swarm(self) -> formations_lib.SwarmModel:
        g = self.geometry
        n = None if self.formation in _FIXED_SIZE else self.n_agents
        if self.formation == "object":
            shape = formations_lib.around_object(self.n_agents, self.object_radius, self.link_gap, self.object_mass,
                                                 geometry=g, object_friction=self.object_friction)  # fmt: skip
        else:
            shape = formations_lib.make_formation(self.formation, n, self.link_gap, g)
        return formations_lib.build(shape, g, self.links, self.physics_dt, pivot_range=self.pivot_range)

    @property
    def solver_options(self) -> stepping.SolverOptions:
        return stepping.SolverOptions(self.solver, self.solver_iterations, self.ls_iterations, self.jacobian, self.cholesky)

    @property
    def mjx_model(self) -> mjx.Model:
        return _mjx_model(self.swarm, self.solver_options, jax.default_backend())

    @property
    def max_distance(self) -> float:
        """D_M(T) = w_M r_w T control_dt (eq. 3), in metres."""
        return self.max_wheel_speed * self.geometry.wheel_radius * self.n_steps * self.control_dt

    # -- the world ----------------------------------------------------------------
    def _centre(self, qpos: Array) -> Array:
        # Every part of an s-bot is centred on the vertical through its turret, so the
        # mean of the turret centres (the free joints' positions) is the centroid of the
        # s-bots; for a rigid swarm-bot it is the origin of its one body. A semi-rigid
        # tree has one free joint: its turrets' positions come from forward kinematics.
        sw = self.swarm
        if sw.roots_are_centroid:
            return jnp.mean(qpos[jnp.asarray(sw.root_qpos)[:, None] + jnp.arange(2)], axis=0)
        mx = self.mjx_model
        data = mjx.kinematics(mx, mjx.make_data(mx).replace(qpos=qpos))
        return jnp.mean(data.xpos[jnp.asarray(sw.turret_body), :2], axis=0)

    def reset(self, key: Array) -> SwarmWorld:
        sw, mx = self.swarm, self.mjx_model
        yaw = jax.random.uniform(key, (self.n_agents,), minval=-math.pi, maxval=math.pi)
        # A chassis of heading yaw under a turret of heading 0: turret-chassis angle -yaw.
        qpos = jnp.asarray(sw.qpos_rest, jnp.float32).at[jnp.asarray(sw.turret_qpos)].set(-yaw)
        data = mjx.make_data(mx).replace(qpos=qpos)
        return SwarmWorld(
            data=data,
            front=jnp.ones(self.n_agents),
            start=self._centre(qpos),
            inversions=jnp.zeros(self.n_agents, jnp.int32),
            armed=jnp.ones(self.n_agents, bool),
        )

    def observe(self, key: Array, world: SwarmWorld) -> Array:
        traction = sensors.swarm_traction(world.data, self.swarm)
        keys = jax.random.split(key, self.n_agents)
        encode = functools.partial(sensors.encode_traction, max_force=self.traction_max, noise=self.traction_noise)
        return jax.vmap(encode)(keys, traction, front=world.front)

    def motor_commands(self, actions: Array, front: Array) -> Array:
        """Sigmoid outputs f32[n, 2] in [0, 1] -> ctrl f32[n, 3] (left, right, turret) in rad/s."""
        wheels = self.max_wheel_speed * (2.0 * actions - 1.0)
        inverted = -wheels[:, ::-1]  # second front: swap left and right, invert the signs
        wheels = jnp.where(front[:, None] > 0, wheels, inverted)
        turret = self.geometry.k * (wheels[:, 0] - wheels[:, 1])
        return jnp.concatenate([wheels, turret[:, None]], axis=1)

    def step(self, key: Array, world: SwarmWorld, actions: Array) -> SwarmWorld:
        del key  # the physics is deterministic; the sensor noise is drawn in observe
        sw = self.swarm
        ctrl = self.motor_commands(actions, world.front).reshape(-1)
        data = world.data.replace(ctrl=ctrl)
        data = stepping.substeps(self.mjx_model, data, self.n_substeps, self.solver_options)
        front, inversions, armed = world.front, world.inversions, world.armed
        if self.rotation_limit:
            angle = data.qpos[jnp.asarray(sw.turret_qpos)]
            front, inversions, armed = self.front_inversion(front, inversions, armed, angle)
        return SwarmWorld(data=data, front=front, start=world.start, inversions=inversions, armed=armed)

    def front_inversion(self, front: Array, inversions: Array, armed: Array, angle: Array):
        """§III-B: swap fronts where the turret-chassis ``angle`` (rad) reaches the limit."""
        angle = jnp.abs(angle)
        trigger = armed & (angle >= math.radians(self.inversion_angle))
        front = jnp.where(trigger, -front, front)
        inversions = inversions + trigger.astype(jnp.int32)
        rearm = angle < math.radians(self.inversion_angle - self.rearm_margin)
        return front, inversions, (armed & ~trigger) | rearm

    # -- fitness ------------------------------------------------------------------
    def init_score(self, world: SwarmWorld):
        return {}

    def score(self, score, world, new_world, actions):
        return score

    def finalize(self, score, world: SwarmWorld):
        distance = jnp.linalg.norm(self._centre(world.data.qpos) - world.start)
        fitness = distance / self.max_distance
        components = {"distance": distance[None], "inversions": jnp.sum(world.inversions).astype(jnp.float32)[None]}
        return fitness[None], components


    # -- pictures -------------------------------------------------------------------
    def record(self, key: Array, theta: Array, n_trials: int = 3) -> dict[str, np.ndarray]:
        """:meth:`record_trial` of ``n_trials`` trials, stacked on a leading trial axis.

        Trial ``i`` runs with the key ``jax.random.split(key, n_trials)[i]``.
        """
        trials = [self.record_trial(k, theta) for k in jax.random.split(key, n_trials)]
        return {name: np.stack([t[name] for t in trials]) for name in trials[0]}

    def record_trial(self, key: Array, theta: Array, every: int = 1) -> dict[str, np.ndarray]:
        """One jitted trial of ``theta``, every ``every``-th control step kept.

        ``theta``: f32[dim] (one genome on every s-bot) or f32[team_size, dim];
        ``key``: the trial key as the trainer passes it to :meth:`evaluate`, whose
        fitness this is; ``every`` must divide ``n_steps``. With ``F = n_steps /
        every + 1`` frames (frame 0 is the world after ``reset``): ``time`` f64[F]
        (s), ``qpos`` f32[F, nq], ``mocap_pos`` f32[F, nmocap, 3], ``fitness`` f32[]
        and every fitness component f32[].
        """
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        thetas = jnp.asarray(theta, jnp.float32)
        thetas = thetas[None] if thetas.ndim == 1 else thetas
        fitness, components, qpos, mocap = jax.device_get(_recording_episode(self, every)(key, thetas))
        return {
            "time": np.arange(qpos.shape[0]) * every * self.control_dt,
            "qpos": np.asarray(qpos),
            "mocap_pos": np.asarray(mocap),
            "fitness": np.asarray(fitness).reshape(-1)[0],
            **{name: np.asarray(v).reshape(-1)[0] for name, v in components.items()},
        }


@functools.lru_cache(maxsize=8)
def _recording_episode(task: EpisodeTask, every: int):
    """The compiled recording episode of an MJX task (its world has ``.data``), one per
    (task, every): the trials of :meth:`CoordinatedMotion.record` reuse it."""

    @jax.jit
    def episode(key, thetas):
        keep = lambda world: (world.data.qpos, world.data.mocap_pos)  # noqa: E731
        fitness, components, (qpos, mocap) = rollout(task, key, thetas, record_every=every, record=keep)
        first = keep(task.reset(jax.random.split(key)[0]))  # rollout's first world
        qpos = jnp.concatenate([first[0][None], qpos])
        mocap = jnp.concatenate([first[1][None], mocap])
        return fitness, components, qpos, mocap

    return episode


@functools.lru_cache(maxsize=32)
def _mjx_model(swarm: formations_lib.SwarmModel, options: stepping.SolverOptions, backend: str) -> mjx.Model:
    # First asked for while a trainer is tracing: build concrete arrays, never tracers
    # that the cache would leak into the next trace.
    with jax.ensure_compile_time_eval():
        return stepping.put_model(swarm.model, options, backend)
