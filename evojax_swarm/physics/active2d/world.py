"""The three kinds of configuration of an active2d world: structure, params, state.

* :class:`Spec` (static, hashable, a static field of the world): number of discs,
  the cell grid (region, cell size, capacity), which pair search, whether discs
  run and tumble and how phase durations are drawn.
* :class:`Params` (a pytree of numbers, passed to every ``step``; a sweep is a
  ``vmap``): per-disc body properties (:class:`Bodies`), walls, holes, light,
  time step, stiffnesses, noise, body force, run-and-tumble times.
* :class:`World` (a pytree, what evolves): positions, headings, motor command,
  run-and-tumble phase, fallen and overflow flags.

Units are SI (m, s, rad, N). Forces enter only as ``mobility * force`` (eq. 1 of
Ben Zion et al. 2023), so the default mobility is 1 m/(N s) and a force of 1 N
moves a free disc at 1 m/s. Paper values are in :mod:`.constants`.

Choice of defaults (the paper gives no simulation constants beyond Table 1):

* ``k_rep = 25 N/m``: a disc pushing at ``v0 = 5 cm/s`` against another overlaps
  by ``v0 / (mobility k_rep) = 2 mm`` (4 % of a diameter);
* ``k_wall = 25 N/m``, the same law and stiffness for walls;
* ``dt = 0.01 s``: explicit Euler of a harmonic contact network is stable for
  ``mobility * k * dt`` below about ``2 / 4.5`` (the largest eigenvalue of a
  triangular contact lattice is ``4.5 k``); the default ``0.25`` keeps a margin.
  Stiffer discs need a proportionally smaller ``dt``;
* ``rot_diffusion = 0.01 rad^2/s``: the robots' free runs are ballistic across the
  150-cm arena (Fig. 2D), so ``v0 / D_r`` must exceed ~1.5 m; here it is 5 m;
* ``trans_diffusion = None``: no translational noise, and none drawn (a number, even
  0, draws the two normals per disc and step it needs);
* ``stopped_mobility = 1``: a robot with its motors off is the same disc with the same
  contacts and mobility, only without propulsion (the paper does not say how easily a
  switched-off Kilobot slides when pushed).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import struct

from . import constants as C
from .grid import CellGrid
from .light import Light, no_light
from .walls import Shapes, bounds, in_solid, no_shapes

Array = jax.Array

__all__ = [
    "Spec",
    "Bodies",
    "Params",
    "World",
    "Frame",
    "make_spec",
    "make_bodies",
    "make_params",
    "init_world",
    "frame",
    "hex_positions",
    "NEIGHBOURS",
    "DURATIONS",
]

NEIGHBOURS = ("grid", "dense", "none")
DURATIONS = ("exponential", "fixed")


@dataclasses.dataclass(frozen=True)
class Spec:
    """Static structure of a world.

    n_agents: number of discs (active and passive).
    grid: the cell grid (used when ``neighbours == "grid"``).
    neighbours: "grid" (cell grid, the default), "dense" (all pairs, tests and small
      n) or "none" (no disc-disc contacts: ideal active gas).
    run_and_tumble: active discs alternate runs and in-place pivots.
    durations: law of run and tumble durations, "exponential" (mean tau_run and
      tau_tumble, memoryless; the default) or "fixed" (exactly tau_run, tau_tumble).
    force_chunk: discs whose grid forces are evaluated at a time (the ``batch_size`` of
      :func:`~.forces.grid_contact_forces`); None, the default, is 512 on CPU and all
      discs elsewhere. Small chunks keep a large vmapped batch's temporaries in cache;
      a lone swarm on a CPU may run faster with ``n_agents`` (measurements:
      ``benchmarks/results/NOTES.md``).
    """

    n_agents: int
    grid: CellGrid
    neighbours: str = "grid"
    run_and_tumble: bool = True
    durations: str = "exponential"
    force_chunk: int | None = None

    def __post_init__(self):
        if self.n_agents < 1:
            raise ValueError(f"n_agents must be >= 1, got {self.n_agents}")
        if self.neighbours not in NEIGHBOURS:
            raise ValueError(f"neighbours must be one of {NEIGHBOURS}, got {self.neighbours!r}")
        if self.durations not in DURATIONS:
            raise ValueError(f"durations must be one of {DURATIONS}, got {self.durations!r}")
        if self.force_chunk is not None and self.force_chunk < 1:
            raise ValueError(f"force_chunk must be >= 1 or None, got {self.force_chunk}")


def make_spec(
    n_agents: int,
    region,
    *,
    max_radius: float = C.MORPHOBOT_RADIUS,
    capacity: int = 4,
    neighbours: str = "grid",
    run_and_tumble: bool = True,
    durations: str = "exponential",
    force_chunk: int | None = None,
) -> Spec:
    """A spec whose grid covers ``region``: a :class:`Shapes` with containers (the
    arena; its bounding box plus one radius is used) or ``(lower, upper)`` corners.

    Cells have side ``2 * max_radius``, the largest contact distance. The default
    ``capacity = 4`` is provably enough for equal discs as long as no two overlap
    by more than 29 % of a diameter: five points in a square of side ``2R`` have a
    pair closer than ``sqrt(2) R``. (Crowded runs at packing fraction 0.6 reach 3.)
    Smaller discs mixed in, or harder crowding, need more: ask
    :func:`~.grid.required_capacity`; ``World.overflow`` reports any shortfall.
    """
    if isinstance(region, Shapes):
        lower, upper = bounds(region, margin=max_radius)
    else:
        lower, upper = region
    grid = CellGrid.covering(lower, upper, 2.0 * max_radius, capacity)
    return Spec(n_agents, grid, neighbours, run_and_tumble, durations, force_chunk)


@struct.dataclass
class Bodies:
    """Per-disc properties, all ``[n]``.

    radius: f32 (m); v0: f32, nominal self-propulsion speed (m/s); mobility: f32,
    mu of eq. 1 (m/(N s)); kappa: f32, alignment parameter of eq. 2 (1/m; > 0
    aligner, < 0 fronter); rot_diffusion: f32, D_r (rad^2/s); active: bool, self-
    propelled (False: a passive movable disc that only gets pushed).
    """

    radius: Array
    v0: Array
    mobility: Array
    kappa: Array
    rot_diffusion: Array
    active: Array


def make_bodies(
    n: int,
    *,
    radius=C.MORPHOBOT_RADIUS,
    v0=C.V0_MORPHOBOT,
    mobility=1.0,
    kappa=0.0,
    rot_diffusion=0.01,
    active=True,
) -> Bodies:
    """Broadcast scalars or ``[n]`` arrays to the per-disc :class:`Bodies`."""

    def f32(x):
        return jnp.broadcast_to(jnp.asarray(x, jnp.float32), (n,))

    return Bodies(
        radius=f32(radius),
        v0=f32(v0),
        mobility=f32(mobility),
        kappa=f32(kappa),
        rot_diffusion=f32(rot_diffusion),
        active=jnp.broadcast_to(jnp.asarray(active, bool), (n,)),
    )


@struct.dataclass
class Params:
    """Tunable numbers (all leaves; ``vmap`` over any of them).

    bodies: per-disc :class:`Bodies`; walls: :class:`Shapes` that push;
    holes: :class:`Shapes` that swallow; light: :class:`Light`.
    dt: time step (s); k_rep: disc-disc stiffness (N/m); k_wall: wall stiffness
    (N/m); trans_diffusion: D_t (m^2/s), or None for none (then no draw; the
    structure, not the value, decides, so ``None`` is static under ``jit``);
    body_force: f32[2] or f32[n, 2], external force on every disc (N), e.g.
    ``m g sin(phi)`` down an incline;
    tau_run, tau_tumble: mean durations (s); pivot_rate: tumble turning rate (rad/s);
    pivot_reversal_rate: rate (1/s) at which a tumbling disc reverses its pivot
    direction (0: one direction per tumble, the model before the calibration of
    ``studies/morphobots_calibration.py``; see :mod:`.dynamics`);
    stopped_mobility: factor on the mobility of an active disc whose motors are off
    (``drive == 0``: a robot stopped in the light, a robot of a wall of turned-off
    robots); 1, the default, pushes it as easily as a moving robot.
    """

    bodies: Bodies
    walls: Shapes
    holes: Shapes
    light: Light
    dt: Array
    k_rep: Array
    k_wall: Array
    trans_diffusion: Array | None
    body_force: Array
    tau_run: Array
    tau_tumble: Array
    pivot_rate: Array
    pivot_reversal_rate: Array
    stopped_mobility: Array


def make_params(
    bodies: Bodies,
    *,
    walls: Shapes | None = None,
    holes: Shapes | None = None,
    light: Light | None = None,
    dt=0.01,
    k_rep=25.0,
    k_wall=25.0,
    trans_diffusion=None,
    body_force=(0.0, 0.0),
    tau_run=C.TAU_RUN,
    tau_tumble=C.TAU_TUMBLE,
    pivot_rate=C.PIVOT_RATE,
    pivot_reversal_rate=0.0,
    stopped_mobility=1.0,
) -> Params:
    """Params with the defaults argued for in the module docstring."""
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return Params(
        bodies=bodies,
        walls=no_shapes() if walls is None else walls,
        holes=no_shapes() if holes is None else holes,
        light=no_light() if light is None else light,
        dt=f(dt),
        k_rep=f(k_rep),
        k_wall=f(k_wall),
        trans_diffusion=None if trans_diffusion is None else f(trans_diffusion),
        body_force=f(body_force),
        tau_run=f(tau_run),
        tau_tumble=f(tau_tumble),
        pivot_rate=f(pivot_rate),
        pivot_reversal_rate=f(pivot_reversal_rate),
        stopped_mobility=f(stopped_mobility),
    )


@struct.dataclass
class World:
    """State of one world.

    position: f32[n, 2] (m); theta: f32[n], heading angle, n = (cos, sin);
    drive: f32[n], motor command in [0, 1] set by controllers (scales v0 and the
    pivot rate; 0 stops the robot, as V1 = 0 in the light);
    tumbling: bool[n]; phase_left: f32[n], time left in the current run or tumble
    (s); turn: f32[n], +-1, pivot direction of the current tumble;
    fallen: bool[n], sticky, the centre entered a hole (the disc is then frozen
    and out of play); contact_force: f32[n, 2], disc and wall forces of the last
    step (N); overflow: bool[], sticky, the cell grid dropped or may have dropped a
    pair at some step: the run is invalid, rebuild the spec with a larger capacity;
    steps: int32[], steps taken (time = steps * dt).
    """

    position: Array
    theta: Array
    drive: Array
    tumbling: Array
    phase_left: Array
    turn: Array
    fallen: Array
    contact_force: Array
    overflow: Array
    steps: Array
    spec: Spec = struct.field(static=True)

    @property
    def heading(self) -> Array:
        """f32[n, 2]: the unit orientation vector n of eqs. 1-2."""
        return jnp.stack([jnp.cos(self.theta), jnp.sin(self.theta)], axis=-1)


def _draw_phase(key, tumbling, params: Params, durations: str, stationary: bool):
    """Duration of a new phase; ``stationary`` draws the residual time of a phase
    already under way (same law for exponential, uniform for fixed)."""
    mean = jnp.where(tumbling, params.tau_tumble, params.tau_run)
    if durations == "exponential":
        return mean * jax.random.exponential(key, tumbling.shape)
    if stationary:
        return mean * jax.random.uniform(key, tumbling.shape, minval=1e-6)
    return mean


def init_world(key: Array, spec: Spec, params: Params, position, theta=None, drive=None) -> World:
    """A world at rest at ``position: f32[n, 2]``.

    ``theta`` defaults to uniform random headings, ``drive`` to 1. The run-and-
    tumble phases start stationary: tumbling with probability
    ``tau_tumble / (tau_run + tau_tumble)``, with a residual phase time.
    """
    n = spec.n_agents
    k_theta, k_phase, k_left, k_turn = jax.random.split(key, 4)
    position = jnp.asarray(position, jnp.float32).reshape(n, 2)
    if theta is None:
        theta = jax.random.uniform(k_theta, (n,), minval=-jnp.pi, maxval=jnp.pi)
    theta = jnp.broadcast_to(jnp.asarray(theta, jnp.float32), (n,))
    drive = jnp.broadcast_to(jnp.asarray(1.0 if drive is None else drive, jnp.float32), (n,))
    p_tumble = params.tau_tumble / (params.tau_run + params.tau_tumble)
    tumbling = jax.random.bernoulli(k_phase, p_tumble, (n,)) & spec.run_and_tumble
    phase_left = _draw_phase(k_left, tumbling, params, spec.durations, stationary=True)
    turn = jnp.where(jax.random.bernoulli(k_turn, 0.5, (n,)), 1.0, -1.0)
    fallen = jax.vmap(in_solid, (None, 0))(params.holes, position)
    return World(
        position=position,
        theta=theta,
        drive=drive,
        tumbling=tumbling,
        phase_left=phase_left.astype(jnp.float32),
        turn=turn.astype(jnp.float32),
        fallen=fallen,
        contact_force=jnp.zeros((n, 2), jnp.float32),
        overflow=jnp.asarray(False),
        steps=jnp.asarray(0, jnp.int32),
        spec=spec,
    )


@struct.dataclass
class Frame:
    """What :func:`~.dynamics.rollout` records by default: position f32[n, 2],
    theta f32[n], tumbling bool[n], fallen bool[n], steps int32[]."""

    position: Array
    theta: Array
    tumbling: Array
    fallen: Array
    steps: Array


def frame(world: World) -> Frame:
    return Frame(world.position, world.theta, world.tumbling, world.fallen, world.steps)


def hex_positions(n: int, spacing: float, centre=(0.0, 0.0)) -> np.ndarray:
    """The ``n`` points of a triangular lattice of ``spacing`` nearest ``centre``
    (setup helper, numpy): non-overlapping discs for ``spacing >= 2 R``."""
    m = int(np.ceil(np.sqrt(n))) + 3
    i, j = np.meshgrid(np.arange(-m, m + 1), np.arange(-m, m + 1), indexing="ij")
    pts = np.stack([i + 0.5 * j, j * np.sqrt(3) / 2], axis=-1).reshape(-1, 2) * spacing
    order = np.argsort(np.sum(pts * pts, axis=-1), kind="stable")
    return (pts[order[:n]] + np.asarray(centre)).astype(np.float32)
