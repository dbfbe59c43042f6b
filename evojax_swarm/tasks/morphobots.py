"""Morphobot phototaxis (Ben Zion et al. 2023) on active2d, and the ``phototaxis`` trainer task.

Ben Zion, Fersula, Bredeche & Dauchot (2023), "Morphological computation and
decentralized learning in a swarm of sterically interacting robots", Sci. Robot.
8, eabo6140, "Collective phototaxis in the presence of steric interactions" and
"Distributed learning of a phototactic strategy" (Figs. 6-7):

- a circular arena of diameter D = 150 cm with one flat lit spot of diameter
  b = 36 cm (sigma = (b/D)^2 = 5.8 %, "6 %"); N = 64 robots placed at random
  positions and orientations;
- the calibrated policy: run-and-tumble at V0 in the dark, stop (V1 = 0) where
  the light sensor reads above a threshold P_th;
- the learned policy (Fig. 7B): a perceptron over the light sensor, "external
  stimuli are weighted, summed and evaluated through a sigmoid function, the
  output of which is binarized to select an action". Here: ``y = sigmoid(w P + b)``,
  ``y > 1/2`` drives (run-and-tumble), otherwise the robot stops. The paper draws
  the weights "at equal probability from values ranging between 0 and 255";
  byte ``k`` maps to ``-1 + 2 k / 255`` (the binary GA's 8-bit decoding on
  [-1, 1]), so a random policy stops in the dark half of the time (b < 0) -- the
  paper's "about half of the randomly initialized population ... stand in the
  dark" -- and is correct (go in the dark, stop in the light) 1/8 of the time;
- the score is eq. 5, F = N_1 / N, the fraction of robots whose centre is in the
  light; the trainer's fitness is its time average over the episode.

The sensor reads 0 in the dark and 1 in the spot (``Light`` with background 0
and intensity 1), plus optional Gaussian noise. The paper's numbers for the
simulations beyond Table 1 are not given (SM unavailable); the choices here are
the module defaults of :func:`phototaxis_system` (same v0 = 5 cm/s for both
designs, so that kappa's sign is the only difference; dt = 0.02 s with
k_rep = 12.5 N/m, the same stability margin ``mu k dt = 0.25`` as the integrator's
defaults; a push at v0 overlaps by 4 mm).

Run-and-tumble persistence: the paper programs runs of mean 2 s and tumbles of
4 s at 45 deg/s and measures a persistence time tau_P ~ 18 s. A tumble here is a pivot
at 45 deg/s whose direction reverses at rate ``pivot_reversal_rate`` (gamma; see
:mod:`evojax_swarm.physics.active2d.dynamics`), the one run-and-tumble number the paper
does not print; :func:`reversal_rate_for` gives the gamma (closed form) for which
:func:`persistence_time` is the paper's 18 s with the printed tau_run, tau_tumble and
pivot rate (5.65 /s at D_r = 0.01 rad^2/s), fitted by
``studies/morphobots_calibration.py``. gamma = 0 (the task's default, one direction
per tumble) gives 4.3 s.

Traced physics: :class:`PhototaxisPhysics` holds the task's physical numbers as a
pytree, the task's traced params (:mod:`evojax_swarm.tasks.base`; the fields in
``Phototaxis.traced_fields``). :meth:`Phototaxis.reset` takes them from the task's
fields, and :meth:`Phototaxis.evaluate_with` takes them as an argument (the trainer
passes them on every call), so that a sweep over them is one ``vmap`` in one compiled
call; the world carries them (:class:`PhototaxisWorld`). Only the structure (N, the
arena's and spot's geometry, the contact grid, dt, the design's name, the sensor
noise, which switches a draw on or off) is static.

Scaling with N (Fig. 6G-H): :func:`scaled_arena` keeps the packing fraction
(6.6 %) and the lit fraction constant, so ``D`` and ``b`` grow as ``sqrt(N / 64)``.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import struct
from evojax_swarm.physics import active2d as a
from evojax_swarm.physics.active2d import constants as C
from evojax_swarm.tasks.rollout import EpisodeTask, rollout
from evojax_swarm.tasks.base import Evaluation, register_task
from evojax_swarm.ranges import Range, Rule

Array = jax.Array

__all__ = [
    "DESIGNS",
    "kappa_of",
    "scaled_arena",
    "phototaxis_system",
    "placement_sites",
    "random_placement",
    "byte_weights",
    "perceptron_go",
    "calibrated_drive",
    "fast_key",
    "sense",
    "run_and_tumble_diffusion",
    "persistence_time",
    "tau_run_for_persistence",
    "diffusion_limited_fraction",
    "reversal_rate_for",
    "PhototaxisPhysics",
    "PhototaxisWorld",
    "Phototaxis",
]

#: kappa of each exoskeleton, Table 1 (+-0.3 / d)
DESIGNS = {"aligner": C.KAPPA_ALIGNER, "fronter": C.KAPPA_FRONTER, "neutral": 0.0}
#: swarm size of the experiments, for which D = 150 cm and b = 36 cm
BASE_AGENTS = 64
#: below this many discs the all-pairs contact path beats the cell grid on CPU
DENSE_UP_TO = 192


def kappa_of(design: str) -> float:
    try:
        return DESIGNS[design]
    except KeyError:
        raise ValueError(f"design must be one of {tuple(DESIGNS)}, got {design!r}") from None


def scaled_arena(
    n_agents: int,
    *,
    base_agents: int = BASE_AGENTS,
    arena_diameter: float = C.ARENA_DIAMETER,
    spot_diameter: float = C.SPOT_DIAMETER,
) -> tuple[float, float]:
    """Arena and spot diameters for ``n_agents`` at the density and lit fraction of
    ``base_agents`` in ``arena_diameter`` (area proportional to N)."""
    s = math.sqrt(n_agents / base_agents)
    return arena_diameter * s, spot_diameter * s


def phototaxis_system(
    n_agents: int,
    design: str | float = "fronter",
    *,
    arena_diameter: float = C.ARENA_DIAMETER,
    spot_diameter: float = C.SPOT_DIAMETER,
    dt: float = 0.02,
    k_rep: float = 12.5,
    capacity: int = 4,
    v0: float = C.V0_MORPHOBOT,
    rot_diffusion: float = 0.01,
    tau_run: float = C.TAU_RUN,
    tau_tumble: float = C.TAU_TUMBLE,
    pivot_rate: float = C.PIVOT_RATE,
    pivot_reversal_rate: float = 0.0,
    stopped_mobility: float = 1.0,
    neighbours: str = "auto",
) -> tuple[a.Spec, a.Params]:
    """Spec and params of the phototaxis arena: N Morphobots of one design (or a
    kappa value, 1/m), a circular wall of ``arena_diameter`` and a centred lit
    spot of ``spot_diameter`` (intensity 1 on a background of 0).

    ``neighbours="auto"`` takes the exact all-pairs path up to
    :data:`DENSE_UP_TO` robots (cheaper there on CPU) and the cell grid above. The
    numbers may be traced (a sweep builds its params under ``vmap``); the geometry and
    the structure must be Python numbers."""
    kappa = kappa_of(design) if isinstance(design, str) else design
    if neighbours == "auto":
        neighbours = "dense" if n_agents <= DENSE_UP_TO else "grid"
    walls = a.circle_arena(arena_diameter / 2)
    spec = a.make_spec(n_agents, walls, capacity=capacity, neighbours=neighbours)
    bodies = a.make_bodies(n_agents, v0=v0, kappa=kappa, rot_diffusion=rot_diffusion)
    params = a.make_params(
        bodies,
        walls=walls,
        light=a.light_spot(radius=spot_diameter / 2),
        dt=dt,
        k_rep=k_rep,
        k_wall=k_rep,
        tau_run=tau_run,
        tau_tumble=tau_tumble,
        pivot_rate=pivot_rate,
        pivot_reversal_rate=pivot_reversal_rate,
        stopped_mobility=stopped_mobility,
    )
    return spec, params


@functools.lru_cache(maxsize=64)
def _sites(arena_diameter: float, radius: float, spacing: float) -> np.ndarray:
    limit = arena_diameter / 2 - 1.05 * radius - spacing / 2
    n_guess = int(1.3 * math.pi * (arena_diameter / 2) ** 2 / (0.866 * spacing**2)) + 16
    pts = a.hex_positions(n_guess, spacing)
    return pts[np.sum(pts * pts, axis=1) <= limit**2]


def placement_sites(n_agents: int, arena_diameter: float, radius: float = C.MORPHOBOT_RADIUS) -> np.ndarray:
    """Sites of a triangular lattice of spacing 2.4 R filling the arena (numpy,
    cached): the places :func:`random_placement` picks from."""
    sites = _sites(float(arena_diameter), float(radius), 2.4 * radius)
    if len(sites) < n_agents:
        raise ValueError(f"{n_agents} robots do not fit a {arena_diameter} m arena ({len(sites)} sites)")
    return sites


def random_placement(key: Array, sites, n_agents: int, radius: float = C.MORPHOBOT_RADIUS) -> Array:
    """``f32[n, 2]``: n distinct random sites, each jittered uniformly in a disc of
    ``0.2 R`` (half the gap between sites, so no two robots overlap). Jittable."""
    k_pick, k_r, k_phi = jax.random.split(key, 3)
    sites = jnp.asarray(sites, jnp.float32)
    pick = jax.random.choice(k_pick, sites.shape[0], (n_agents,), replace=False)
    r = 0.2 * radius * jnp.sqrt(jax.random.uniform(k_r, (n_agents,)))
    phi = jax.random.uniform(k_phi, (n_agents,), maxval=2 * jnp.pi)
    return sites[pick] + jnp.stack([r * jnp.cos(phi), r * jnp.sin(phi)], axis=-1)


# -- policies ---------------------------------------------------------------------------


def byte_weights(k) -> Array:
    """The paper's weights, integers 0..255, onto [-1, 1] (``-1 + 2 k / 255``)."""
    return -1.0 + 2.0 * jnp.asarray(k, jnp.float32) / 255.0


def perceptron_go(weights: Array, light: Array) -> Array:
    """Fig. 7B, for one or many robots: ``weights: f32[..., 2]`` = (w, b),
    ``light: f32[...]``; True where ``sigmoid(w P + b) > 1/2``, i.e. ``w P + b > 0``:
    the robot drives (runs and tumbles); False: it stops."""
    return weights[..., 0] * light + weights[..., 1] > 0.0


def calibrated_drive(light: Array, threshold: float = 0.5, v1: float = 0.0) -> Array:
    """The calibrated policy of Fig. 6: drive 1 (run-and-tumble at V0) in the dark,
    ``V1 / V0`` (0: stop) where the sensor reads above ``threshold``."""
    return jnp.where(light > threshold, jnp.float32(v1), jnp.float32(1.0))


def fast_key(key: Array) -> Array:
    """An ``rbg`` key drawn from ``key`` (any impl). XLA's RngBitGenerator draws the
    integrator's noise about twice as fast as threefry on CPU; streams differ
    between backends (a run is reproducible on one backend, not across)."""
    return jax.random.wrap_key_data(jax.random.bits(key, (4,), jnp.uint32), impl="rbg")


def sense(key: Array, light: a.Light, position: Array, noise: float | Array | None = 0.0) -> Array:
    """Light sensor readings ``f32[n]``, with Gaussian noise of std ``noise``: none is
    drawn for ``None`` or a number ``<= 0``; a traced std always draws it."""
    reading = a.light_intensity(light, position)
    if noise is not None and (isinstance(noise, jax.Array) or noise > 0):
        reading = reading + noise * jax.random.normal(key, reading.shape)
    return reading


# -- the diffusion-limited prediction (Fig. 6F, dashed line) ---------------------------


def run_and_tumble_diffusion(
    v0: float = C.V0_MORPHOBOT,
    tau_run: float = C.TAU_RUN,
    tau_tumble: float = C.TAU_TUMBLE,
    pivot_rate: float = C.PIVOT_RATE,
    rot_diffusion: float = 0.01,
    reversal_rate: float = 0.0,
) -> float:
    """Long-time diffusion constant (m^2/s) of active2d's run-and-tumble (exponential
    phases, pivots of random sign reversing at ``reversal_rate``, rotational noise):
    ``D = v0^2 p_run Re(sum c/-lam) / 2`` from the three-state orientation process (see
    tests/test_active2d_run_tumble.py and studies/morphobots_calibration.py)."""
    ra, rb, w, d_r, g = 1 / tau_run, 1 / tau_tumble, pivot_rate, rot_diffusion, reversal_rate
    m = np.array([[-ra - d_r, rb, rb], [ra / 2, -rb + 1j * w - d_r - g, g], [ra / 2, g, -rb - 1j * w - d_r - g]])
    lam, vec = np.linalg.eig(m)
    coef = vec[0] * np.linalg.solve(vec, np.array([1, 0, 0]))
    p_run = tau_run / (tau_run + tau_tumble)
    return float(0.5 * v0**2 * p_run * np.real(np.sum(-coef / lam)))


def persistence_time(
    tau_run: float = C.TAU_RUN,
    tau_tumble: float = C.TAU_TUMBLE,
    pivot_rate: float = C.PIVOT_RATE,
    rot_diffusion: float = 0.01,
    reversal_rate: float = 0.0,
) -> float:
    """Crossover (s) of active2d's run-and-tumble MSD from ballistic (``p_run v0^2 t^2``)
    to diffusive (``4 D t``): ``4 D / (p_run v0^2)``, in closed form
    ``2 / (D_r + a (1 - b / B))``, ``B = b + D_r + w^2 / (b + D_r + 2 gamma)`` (a = 1/tau_run,
    b = 1/tau_tumble, w the pivot rate). 4.3 s for the paper's numbers with gamma = 0;
    the paper quotes tau_P ~ 18 s."""
    a_, b, w, d = 1 / tau_run, 1 / tau_tumble, pivot_rate, rot_diffusion
    big_b = b + d + w**2 / (b + d + 2 * reversal_rate)
    return 2.0 / (d + a_ * (1 - b / big_b))


def reversal_rate_for(
    target: float,
    tau_run: float = C.TAU_RUN,
    tau_tumble: float = C.TAU_TUMBLE,
    pivot_rate: float = C.PIVOT_RATE,
    rot_diffusion: float = 0.01,
) -> float:
    """The pivot reversal rate gamma (1/s) for which :func:`persistence_time` is
    ``target`` (closed form); raises if no gamma >= 0 gives it."""
    b, d = 1 / tau_tumble, rot_diffusion
    c = 2.0 / target - d
    cos_turn = 1 - c * tau_run  # the mean cosine b / B of one tumble's turn
    gap = b / cos_turn - b - d if 0 < cos_turn < 1 else -1.0  # w^2 / (b + d + 2 gamma)
    gamma = (pivot_rate**2 / gap - b - d) / 2 if c > 0 and gap > 0 else -1.0
    if gamma < 0:
        raise ValueError(f"no reversal rate gives tau_P = {target} s (tau_run {tau_run}, D_r {d})")
    return float(gamma)


def tau_run_for_persistence(target: float, **kw) -> float:
    """The mean run time that gives :func:`persistence_time` ``target`` (bisection),
    the other run-and-tumble numbers unchanged."""
    lo, hi = 1e-3, 1e3
    for _ in range(100):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if persistence_time(mid, **kw) < target else (lo, mid)
    return math.sqrt(lo * hi)


def diffusion_limited_fraction(
    times, diffusion: float, arena_radius: float, spot_radius: float, n_radial: int = 300
) -> np.ndarray:
    """Smoluchowski first passage: the fraction of independent diffusers (``diffusion``,
    m^2/s) started uniformly in a reflecting disc of ``arena_radius`` that have reached
    an absorbing centred disc of ``spot_radius`` by each of ``times`` (s), counting
    those that start inside it. The radial equation on a grid, solved exactly in time
    through its eigenvectors (numpy)."""
    times = np.asarray(times, float)
    r = np.linspace(spot_radius, arena_radius, n_radial)
    h = r[1] - r[0]
    ri = r[1:]  # unknowns; c(spot_radius) = 0
    n = len(ri)
    lap = np.diag(np.full(n, -2.0))
    lap[np.arange(1, n), np.arange(n - 1)] = 1 - h / (2 * ri[1:])
    lap[np.arange(n - 1), np.arange(1, n)] = 1 + h / (2 * ri[:-1])
    lap[-1, -2] = 2.0  # reflecting wall: c[n] = c[n - 2]
    lap *= diffusion / h**2
    lam, vec = np.linalg.eig(lap)
    coef = np.linalg.solve(vec, np.ones(n))
    weights = ri * h
    weights[-1] *= 0.5
    survival = np.real((weights @ vec) * coef @ np.exp(np.outer(lam, times))) / np.sum(weights)
    sigma = (spot_radius / arena_radius) ** 2
    return 1.0 - (1.0 - sigma) * np.clip(survival, 0.0, 1.0)


# -- the trainer task (experiment f) ------------------------------------------------------


@struct.dataclass
class PhototaxisPhysics:
    """The phototaxis task's physical numbers, all ``f32[]`` leaves (traced: a sweep is a
    ``vmap``, a new value is no recompile).

    v0: run speed (m/s); kappa: alignment parameter (1/m); rot_diffusion: D_r
    (rad^2/s); k_rep: disc-disc and wall stiffness (N/m); tau_run, tau_tumble: mean
    phase durations (s); pivot_rate: tumble pivot rate (rad/s); pivot_reversal_rate:
    gamma (1/s); stopped_mobility: x mobility of a robot with its motors off.
    """

    v0: Array
    kappa: Array
    rot_diffusion: Array
    k_rep: Array
    tau_run: Array
    tau_tumble: Array
    pivot_rate: Array
    pivot_reversal_rate: Array
    stopped_mobility: Array


@struct.dataclass
class PhototaxisWorld:
    """One phototaxis episode's state: the robots (:class:`~.active2d.World`) and the
    integrator params built from its :class:`PhototaxisPhysics` (carried, so that every
    step uses the physics the episode was reset with)."""

    robots: a.World
    params: a.Params

    @property
    def position(self) -> Array:
        return self.robots.position

    @property
    def overflow(self) -> Array:
        return self.robots.overflow


@register_task("phototaxis")
@dataclasses.dataclass(frozen=True)
class Phototaxis(EpisodeTask):
    """Collective phototaxis with one genome cloned on every robot (homogeneous team).

    The controller reads the light sensor (``obs_dim = 1``) and outputs one number
    (``act_dim = 1``); the default perceptron is the paper's sigmoid unit
    ``y = sigmoid(w P + b)`` (``n_params = 2``), binarized: ``y > 1/2`` drives, else
    stop. One control step lasts ``control_dt`` (``control_dt / physics_dt`` integrator
    steps). Fitness: F averaged over the control steps (eq. 5); components
    ``lit_fraction`` (the same), ``final_lit_fraction`` and ``overflow`` (1 if the
    contact grid dropped a pair: the fitness is then NaN, which every strategy ranks
    worst, and the logged ``mean/overflow`` shows it).

    The physical fields (``v0``, ``k_rep``, ``rot_diffusion``, ``tau_run``,
    ``tau_tumble``, ``pivot_reversal_rate``, ``stopped_mobility``; kappa from
    ``design``) are only the defaults of :meth:`physics`; :meth:`evaluate_with` runs
    an episode under any traced :class:`PhototaxisPhysics`.
    """

    n_agents: int = 64
    n_steps: int = 1500
    design: str = "fronter"
    arena_diameter: float = C.ARENA_DIAMETER
    spot_diameter: float = C.SPOT_DIAMETER
    scale_with_agents: bool = False  # arena area proportional to n_agents (Fig. 6G-H)
    control_dt: float = 0.1
    physics_dt: float = 0.02
    k_rep: float = 12.5
    capacity: int = 4
    neighbours: str = "auto"
    v0: float = C.V0_MORPHOBOT
    rot_diffusion: float = 0.01
    tau_run: float = C.TAU_RUN
    tau_tumble: float = C.TAU_TUMBLE
    pivot_reversal_rate: float = 0.0  # 1/s; 5.65 with tau_run 2 s: the paper's tau_P = 18 s
    stopped_mobility: float = 1.0
    sensor_noise: float = 0.0

    default_policy = ("perceptron", {"activation": "sigmoid"})
    #: the fields :meth:`physics` reads (traced task params; kappa comes from ``design``, a name)
    traced_fields = ("v0", "rot_diffusion", "k_rep", "tau_run", "tau_tumble", "pivot_reversal_rate",
                     "stopped_mobility")  # fmt: skip

    ranges = {
        "arena_diameter": Range(lo=0, lo_open=True),
        "spot_diameter": Range(lo=0),
        "control_dt": Range(lo=0, lo_open=True),
        "physics_dt": Range(lo=0, lo_open=True),
        "k_rep": Range(lo=0),
        "capacity": Range(lo=1),
        "v0": Range(lo=0),
        "rot_diffusion": Range(lo=0),
        "tau_run": Range(lo=0, lo_open=True),
        "tau_tumble": Range(lo=0, lo_open=True),
        "pivot_reversal_rate": Range(lo=0),
        "stopped_mobility": Range(lo=0, hi=1),
        "sensor_noise": Range(lo=0),
    }
    rules = (Rule(("physics_dt", "control_dt"), lambda p, c: p <= c <= 10_000 * p,
             "physics_dt <= control_dt <= 10000 physics_dt (integrator substeps per control step)"),)

    def __post_init__(self):
        kappa_of(self.design)
        if self.heterogeneous:
            raise ValueError("phototaxis clones one genome on every robot (heterogeneous=false)")
        ratio = self.control_dt / self.physics_dt
        if ratio < 1 or abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(f"control_dt {self.control_dt} must be a whole multiple of physics_dt {self.physics_dt}")
        if self.sensor_noise < 0:
            raise ValueError(f"sensor_noise must be >= 0, got {self.sensor_noise}")
        placement_sites(self.n_agents, self.arena[0])  # fails early if the swarm does not fit
        super().__post_init__()

    @property
    def obs_dim(self) -> int:
        return 1

    @property
    def act_dim(self) -> int:
        return 1

    @property
    def n_substeps(self) -> int:
        return int(round(self.control_dt / self.physics_dt))

    @property
    def arena(self) -> tuple[float, float]:
        """(arena diameter, spot diameter) in m."""
        if self.scale_with_agents:
            return scaled_arena(self.n_agents, arena_diameter=self.arena_diameter, spot_diameter=self.spot_diameter)
        return self.arena_diameter, self.spot_diameter

    def physics(self) -> PhototaxisPhysics:
        """The task fields' physics (kappa of ``design``)."""
        f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        return PhototaxisPhysics(
            v0=f(self.v0), kappa=f(kappa_of(self.design)), rot_diffusion=f(self.rot_diffusion), k_rep=f(self.k_rep),
            tau_run=f(self.tau_run), tau_tumble=f(self.tau_tumble), pivot_rate=f(C.PIVOT_RATE),
            pivot_reversal_rate=f(self.pivot_reversal_rate), stopped_mobility=f(self.stopped_mobility),
        )  # fmt: skip

    def task_params(self) -> PhototaxisPhysics:
        """The traced task params: :meth:`physics`."""
        return self.physics()

    def system(self) -> tuple[a.Spec, a.Params]:
        """The integrator's spec and params under :meth:`physics` (built once per task,
        outside any trace)."""
        return _task_system(self)

    def params_of(self, physics: PhototaxisPhysics) -> a.Params:
        """Integrator params of ``physics`` (traceable): the cached geometry of
        :meth:`system` with these numbers."""
        _, base = self.system()
        n = self.n_agents
        bodies = a.make_bodies(n, v0=physics.v0, kappa=physics.kappa, rot_diffusion=physics.rot_diffusion)
        f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        return struct.replace(
            base, bodies=bodies, k_rep=f(physics.k_rep), k_wall=f(physics.k_rep), tau_run=f(physics.tau_run),
            tau_tumble=f(physics.tau_tumble), pivot_rate=f(physics.pivot_rate),
            pivot_reversal_rate=f(physics.pivot_reversal_rate), stopped_mobility=f(physics.stopped_mobility),
        )  # fmt: skip

    def reset_with(self, key: Array, physics: PhototaxisPhysics) -> PhototaxisWorld:
        k_place, k_world = jax.random.split(key)
        spec, _ = self.system()
        params = self.params_of(physics)
        position = random_placement(k_place, placement_sites(self.n_agents, self.arena[0]), self.n_agents)
        return PhototaxisWorld(robots=a.init_world(k_world, spec, params, position), params=params)

    def reset(self, key: Array) -> PhototaxisWorld:
        return self.reset_with(key, self.physics())

    def evaluate_with(self, key: Array, thetas: Array, physics: PhototaxisPhysics):
        """:meth:`evaluate` under ``physics`` (traced): ``jax.vmap`` it over a stacked
        :class:`PhototaxisPhysics` for a sweep in one compiled call."""
        fitness, components, _ = rollout(_WithPhysics(self, physics), key, thetas)
        return Evaluation(fitness=fitness, components=components)

    def observe(self, key: Array, world: PhototaxisWorld) -> Array:
        return sense(key, world.params.light, world.position, self.sensor_noise)[:, None]

    def step(self, key: Array, world: PhototaxisWorld, actions: Array) -> PhototaxisWorld:
        robots = struct.replace(world.robots, drive=(actions[:, 0] > 0.5).astype(jnp.float32))
        robots, _ = a.rollout(fast_key(key), robots, world.params, self.n_substeps)
        return struct.replace(world, robots=robots)

    def init_score(self, world: PhototaxisWorld):
        return jnp.zeros((), jnp.float32)

    def score(self, score, world, new_world, actions):
        return score + a.lit_fraction(new_world.params.light, new_world.position)

    def finalize(self, score, world: PhototaxisWorld):
        mean_f = score / self.n_steps
        fitness = jnp.where(world.overflow, jnp.nan, mean_f)
        components = {
            "lit_fraction": mean_f[None],
            "final_lit_fraction": a.lit_fraction(world.params.light, world.position)[None],
            "overflow": world.overflow.astype(jnp.float32)[None],
        }
        return fitness[None], components

    # -- pictures ---------------------------------------------------------------------
    def record(self, key: Array, theta: Array) -> dict[str, np.ndarray]:
        """One episode of ``theta``, about 200 frames evenly spaced (``every`` steps apart).

        Returns, per frame ``F = n_steps / every``: ``time`` f32[F] (s, the end of each
        recorded step), ``position`` f32[F, n, 2], ``theta`` f32[F, n] (headings),
        ``fallen`` bool[F, n], ``frame_lit_fraction`` f32[F] (eq. 5 in each frame); and
        ``fitness`` f32[] with every fitness component f32[] (``lit_fraction`` is F's
        time average).
        """
        every = max(1, self.n_steps // 200)
        while self.n_steps % every:
            every -= 1
        fitness, components, frames = _recording_episode(self, every)(key, jnp.asarray(theta)[None])
        frames = jax.device_get(frames)
        _, params = self.system()
        lit = np.asarray(jax.vmap(lambda p: a.lit_fraction(params.light, p))(frames.position))
        return {
            "time": (np.arange(len(lit)) + 1) * every * self.control_dt,
            "position": np.asarray(frames.position),
            "theta": np.asarray(frames.theta),
            "fallen": np.asarray(frames.fallen),
            "frame_lit_fraction": lit,
            "fitness": np.asarray(fitness)[0],
            **{name: np.asarray(v)[0] for name, v in components.items()},
        }


class _WithPhysics:
    """The task with its reset under given (traced) physics: what :meth:`Phototaxis.evaluate_with`
    hands to the one episode loop. Lives only inside one trace."""

    def __init__(self, task: Phototaxis, physics: PhototaxisPhysics):
        self._task, self._physics = task, physics

    def __getattr__(self, name):
        return getattr(self._task, name)

    def reset(self, key: Array) -> PhototaxisWorld:
        return self._task.reset_with(key, self._physics)


@functools.lru_cache(maxsize=16)
def _recording_episode(task: Phototaxis, every: int):
    """The jitted episode behind :meth:`Phototaxis.record` (one per task: a second recording
    of the same task reuses its executable)."""
    return jax.jit(lambda key, thetas: rollout(task, key, thetas, record_every=every, record=lambda w: w.robots))


@functools.lru_cache(maxsize=32)
def _task_system(task: Phototaxis) -> tuple[a.Spec, a.Params]:
    # Shapes are built with numpy, so this must run eagerly; the task is hashable.
    with jax.ensure_compile_time_eval():
        d, b = task.arena
        return phototaxis_system(
            task.n_agents, task.design, arena_diameter=d, spot_diameter=b, dt=task.physics_dt,
            k_rep=task.k_rep, capacity=task.capacity, v0=task.v0, rot_diffusion=task.rot_diffusion,
            tau_run=task.tau_run, tau_tumble=task.tau_tumble, pivot_reversal_rate=task.pivot_reversal_rate,
            stopped_mobility=task.stopped_mobility, neighbours=task.neighbours,
        )  # fmt: skip
