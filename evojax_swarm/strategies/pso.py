"""Inertia-weight particle swarm optimization with local neighbourhoods.

The model is Kennedy & Eberhart's (1995) particle swarm with the inertia weight
of Shi & Eberhart (1998) and a velocity clamp, in the form Pugh, Zhang &
Martinoli (2005) used to learn obstacle avoidance on Khepera robots (seed 000,
lines 100-170). For particle ``i`` with position ``x``, velocity ``v``, personal
best ``p`` and the best personal best ``l`` among the particles it listens to::

    v <- w v + c_p r1 (p - x) + c_s r2 (l - x),   r1, r2 ~ U[0, 1) per dimension
    v <- clip(v, -v_max, v_max)
    x <- clip(x + v, lo, hi)

A velocity component that carried a particle onto a wall of the box is dropped
from the inertia term of its next update (:func:`stop_at_walls`): the particle
stops at the wall instead of bouncing or flying on (Robinson & Rahmat-Samii's
absorbing walls), and attraction alone can take it back inside.

Who listens to whom is a boolean matrix ``neighbours: bool[pop, pop]`` (row ``i``
lists the particles whose personal bests ``i`` may copy, itself included), built
at ``init`` from the static ``topology``:

- ``"global"``: everyone (the original gbest swarm);
- ``"ring"``: ``ring_k`` particles on each side by index (Pugh et al.'s default,
  "ring topology, 2 neighbours", seed 000 line 340, is ``ring_k=1``);
- ``"given"``: the task supplies the mask on every ``tell`` (communication-based
  neighbourhoods on robots, computed by the task from the robots' positions:
  :func:`~evojax_swarm.tasks.khepera.k_closest_neighbours` for "the two closest
  robots", :func:`~evojax_swarm.tasks.khepera.radius_neighbours` for "all robots
  within 40 cm").

Any topology accepts ``tell(..., neighbours=mask)``; the mask replaces the state's.

Who does what: ``tell`` updates the personal bests and draws the new velocity
with its key; the next ``ask`` moves the particles, ``x + v`` clipped to the box,
and returns those positions (``state.positions`` holds where the particles were
last evaluated). Moving in ``ask`` lets XLA write the new velocity once and read
it once; moving at the end of ``tell`` would let it fuse the whole update, random
numbers included, into both the velocity and the position output, and copy both
buffers on every step of a scan.

Default numbers: ``w = 0.6`` and ``c_p = c_s = 2`` are Pugh et al.'s (2005)
values; their velocity clamp is tied to the search range, and ours defaults to
half the box, ``v_max = (hi - lo) / 2`` (:meth:`PSO.default_params`).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp

from evojax_swarm import struct
from evojax_swarm.ranges import Range, Rule
from evojax_swarm.strategies.base import Strategy, register_strategy, sanitize_fitness, update_best

Array = jax.Array

__all__ = [
    "PSO",
    "PSOParams",
    "PSOState",
    "ring_neighbours",
    "local_best",
    "velocity_update",
    "acceleration_weights",
    "stop_at_walls",
    "velocity_step",
    "position_step",
]

TOPOLOGIES = ("global", "ring", "given")


# -- neighbourhoods ------------------------------------------------------------
def ring_neighbours(n: int, k: int) -> Array:
    """Ring by index: ``i`` listens to ``i-k .. i+k`` (mod n), itself included.

    Returns bool[n, n]. With ``2k + 1 >= n`` every particle hears everyone.
    """
    index = jnp.arange(n)
    offset = (index[None, :] - index[:, None]) % n  # how far j is ahead of i
    return (offset <= k) | (offset >= n - k)


def local_best(pbest_pos: Array, pbest_fit: Array, neighbours: Array) -> Array:
    """Best personal best among each particle's neighbours.

    pbest_pos: f32[pop, dim]; pbest_fit: f32[pop] (sanitized, ``-inf`` = none yet);
    neighbours: bool[pop, pop]. Returns f32[pop, dim]. Ties go to the lower index.
    A particle whose neighbours all have ``-inf`` gets its own personal best, so
    that it is not pulled towards an arbitrary, never-scored position.
    """
    heard = jnp.where(neighbours, pbest_fit[None, :], -jnp.inf)
    # jnp.argmax(heard, axis=1), in two plain reductions: XLA:CPU lowers the
    # (value, index) pair reduce of argmax to a scalar loop, which made this
    # pop x pop step most of a ring PSO's generation on one core. Same result:
    # the first column holding the row maximum (the first NaN if there is one).
    top = jnp.max(heard, axis=1)
    is_top = jnp.where(jnp.isnan(top)[:, None], jnp.isnan(heard), heard == top[:, None])
    n = pbest_fit.shape[0]
    leader = jnp.min(jnp.where(is_top, jax.lax.broadcasted_iota(jnp.int32, heard.shape, 1), n), axis=1)
    has_leader = top > -jnp.inf
    leader = jnp.where(has_leader, leader, jnp.arange(pbest_fit.shape[0]))
    return pbest_pos[leader]


# -- motion --------------------------------------------------------------------
def velocity_update(position, velocity, pbest, lbest, r1, r2, params) -> Array:
    """One inertia-PSO velocity step, clamped to ``|v| <= v_max``.

    Written elementwise, so it serves one particle (f32[dim]) or a swarm
    (f32[pop, dim]) alike; ``r1``, ``r2`` have the shape of ``position``.
    """
    velocity = (
        params.inertia * velocity
        + params.c_personal * r1 * (pbest - position)
        + params.c_social * r2 * (lbest - position)
    )
    return jnp.clip(velocity, -params.v_max, params.v_max)


def stop_at_walls(position: Array, velocity: Array, lo: float, hi: float) -> Array:
    """Velocity with the components that push a particle on a wall outwards zeroed."""
    outwards = ((position <= lo) & (velocity < 0)) | ((position >= hi) & (velocity > 0))
    return jnp.where(outwards, 0.0, velocity)


def _lowbias32(x: Array) -> Array:
    # Wellons' "lowbias32" integer hash: a bijection of uint32 with full avalanche.
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x7FEB352D)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(0x846CA68B)
    return x ^ (x >> 16)


def acceleration_weights(key: Array, shape: tuple[int, ...]) -> tuple[Array, Array]:
    """The random factors ``r1, r2 ~ U[0, 1)``, one pair per particle and dimension.

    Why not ``jax.random.uniform``: drawing ``2 * pop * dim`` Threefry numbers
    per generation is most of a PSO step on a CPU (the timing against evosax's
    PSO, which shares one r1, r2 per particle over all dimensions, is in
    ``benchmarks/results/NOTES.md``). Instead one 32-bit word per (particle, dimension)
    comes from a counter-based hash: the element index ``n`` is mapped to
    ``lowbias32(n * a + b)``, with ``a`` (odd) and ``b`` two words drawn from
    ``key`` by Threefry, and the word's two 16-bit halves are r1 and r2
    (resolution 2^-16, ample for the weights of an attraction). A key-drawn
    multiplier keeps the streams of two generations from being shifted copies
    of one another, as they would be with an offset ``b`` alone.

    Returns ``(r1, r2)``, each f32 of ``shape``.
    """
    multiplier, offset = jax.random.bits(key, (2,), jnp.uint32)
    # index * a + b with the row-major element index written per axis,
    # sum_k iota_k * (stride_k * a) (the same uint32 values, arithmetic mod 2^32):
    # each iota is scaled by a per-generation number, so XLA fuses it into the
    # consumer instead of hoisting a u32[pop, dim] index out of a scan and
    # reading it back from memory on every step.
    a = multiplier | jnp.uint32(1)
    hashed_in = jnp.broadcast_to(offset, shape)
    stride = 1
    for axis in reversed(range(len(shape))):
        hashed_in = hashed_in + jax.lax.broadcasted_iota(jnp.uint32, shape, axis) * (jnp.uint32(stride) * a)
        stride *= shape[axis]
    word = _lowbias32(hashed_in)
    scale = jnp.float32(2.0**-16)
    return (word >> 16).astype(jnp.float32) * scale, (word & 0xFFFF).astype(jnp.float32) * scale


def velocity_step(key, positions, velocities, pbest_pos, lbest_pos, params, lo, hi) -> Array:
    """The swarm's next velocities: walls, fresh r1 and r2, update and clamp.

    positions, velocities, pbest_pos: f32[pop, dim]; lbest_pos: f32[pop, dim] or
    f32[1, dim] (one leader for all). Returns f32[pop, dim].
    """
    r1, r2 = acceleration_weights(key, positions.shape)
    velocities = stop_at_walls(positions, velocities, lo, hi)
    return velocity_update(positions, velocities, pbest_pos, lbest_pos, r1, r2, params)


def position_step(positions: Array, velocities: Array, lo: float, hi: float) -> Array:
    """Move by one velocity step and clip to the box [lo, hi]."""
    moved = positions + velocities
    # Written as selects rather than jnp.clip: XLA:CPU duplicates a clamp into
    # every consumer (and then copies the old positions on each step of a scan
    # to recompute it); selects it materializes once.
    return jnp.where(moved > hi, hi, jnp.where(moved < lo, lo, moved))


# -- strategy ------------------------------------------------------------------
@struct.dataclass
class PSOParams:
    inertia: float = 0.6  # w, Pugh et al. 2005
    c_personal: float = 2.0  # c_p ("pw"), Pugh et al. 2005
    c_social: float = 2.0  # c_s ("nw"), Pugh et al. 2005
    v_max: float = 10.0  # default_params sets (hi - lo) / 2


@struct.dataclass
class PSOState:
    positions: Array  # f32[pop, dim], where the particles were last evaluated
    velocities: Array  # f32[pop, dim], the step the next ask takes
    pbest_pos: Array  # f32[pop, dim]
    pbest_fit: Array  # f32[pop], -inf until first scored
    neighbours: Array  # bool[pop, pop], row i = who i listens to (self included)
    best_theta: Array  # f32[dim], best personal best ever
    best_fitness: Array  # f32[]


@register_strategy("pso")
@dataclasses.dataclass(frozen=True)
class PSO(Strategy):
    """Inertia PSO (see module docstring).

    Structure: ``dim``, ``pop_size`` (20, Pugh et al.), ``topology``
    ("global" | "ring" | "given"), ``ring_k`` (neighbours on each side), box
    ``[lo, hi]`` for initial positions and bounds.
    """

    pop_size: int = 20
    topology: str = "ring"
    ring_k: int = 1
    lo: float = -10.0
    hi: float = 10.0

    Params: ClassVar[type] = PSOParams
    uses_neighbours: ClassVar[bool] = True
    ranges = {
        "ring_k": Range(lo=1), "lo": Range(), "hi": Range(),
        "inertia": Range(lo=0), "c_personal": Range(lo=0), "c_social": Range(lo=0), "v_max": Range(lo=0, lo_open=True),
    }  # fmt: skip
    rules = (Rule(("lo", "hi"), lambda lo, hi: lo < hi, "lo < hi"),)

    def __post_init__(self):
        super().__post_init__()
        if self.topology not in TOPOLOGIES:
            raise ValueError(f"topology must be one of {TOPOLOGIES}, got {self.topology!r}")
        if self.ring_k < 1:
            raise ValueError(f"ring_k must be >= 1, got {self.ring_k}")
        if not self.lo < self.hi:
            raise ValueError(f"need lo < hi, got lo={self.lo}, hi={self.hi}")

    @property
    def needs_neighbours(self) -> bool:
        return self.topology == "given"

    def default_params(self) -> PSOParams:
        return PSOParams(v_max=0.5 * (self.hi - self.lo))

    def initial_neighbours(self) -> Array:
        """bool[pop, pop] from the static topology. "given" starts self-only."""
        n = self.pop_size
        if self.topology == "global":
            return jnp.ones((n, n), bool)
        if self.topology == "ring":
            return ring_neighbours(n, self.ring_k)
        return jnp.eye(n, dtype=bool)

    def _uniform_box(self, key: Array) -> Array:
        return jax.random.uniform(key, (self.pop_size, self.dim), jnp.float32, self.lo, self.hi)

    def init(self, key: Array, params: PSOParams) -> PSOState:
        """Positions uniform in the box; velocities zero (the first move is the
        social pull alone, since every personal best is then the position)."""
        positions = self._uniform_box(key)
        return PSOState(
            positions=positions,
            velocities=jnp.zeros_like(positions),
            pbest_pos=positions,
            pbest_fit=jnp.full((self.pop_size,), -jnp.inf, jnp.float32),
            neighbours=self.initial_neighbours(),
            best_theta=positions[0],
            best_fitness=jnp.array(-jnp.inf, jnp.float32),
        )

    def ask(self, key: Array, state: PSOState, params: PSOParams) -> tuple[Array, PSOState]:
        """Moves the particles: returns ``clip(positions + velocities)`` f32[pop, dim].

        Deterministic (the random factors were drawn by ``tell``), so ``key`` is
        unused; the state is returned unchanged and ``tell`` records the positions.
        """
        del key, params
        return position_step(state.positions, state.velocities, self.lo, self.hi), state

    def _local_best(self, pbest_pos, pbest_fit, neighbours, given: bool) -> Array:
        if self.topology == "global" and not given:
            # One leader for all: a broadcast row, no pop x pop mask, no gather.
            leader = jnp.argmax(pbest_fit)
            return jnp.where(pbest_fit[leader] > -jnp.inf, pbest_pos[leader][None, :], pbest_pos)
        return local_best(pbest_pos, pbest_fit, neighbours)

    def _neighbours(self, state, neighbours: Array | None) -> Array:
        if neighbours is None:
            if self.topology == "given":
                raise ValueError('topology "given" needs tell(..., neighbours=bool[pop, pop])')
            return state.neighbours
        neighbours = jnp.asarray(neighbours, bool)
        if neighbours.shape != (self.pop_size, self.pop_size):
            raise ValueError(f"neighbours must be bool[{self.pop_size}, {self.pop_size}], got {neighbours.shape}")
        # A particle always remembers its own personal best.
        return neighbours | jnp.eye(self.pop_size, dtype=bool)

    def tell(self, key, genomes, fitness, state: PSOState, params: PSOParams, *, neighbours=None, **feedback):
        """genomes: f32[pop, dim] as ``ask`` returned; fitness: f32[pop].

        ``neighbours: bool[pop, pop]`` (optional) replaces the state's mask; self
        is always added. Without one, "global" pulls every particle towards the
        swarm's best personal best directly. Other feedback is not used by PSO.
        """
        del feedback
        given = neighbours is not None
        neighbours = self._neighbours(state, neighbours)
        fitness = sanitize_fitness(fitness)
        improved = fitness > state.pbest_fit  # strictly: ties keep the old memory
        pbest_pos = jnp.where(improved[:, None], genomes, state.pbest_pos)
        pbest_fit = jnp.where(improved, fitness, state.pbest_fit)
        # Personal bests only ever improve, so the best-ever personal best is
        # also the best-ever finite sample.
        best_theta, best_fitness = update_best(state.best_theta, state.best_fitness, pbest_pos, pbest_fit)

        lbest = self._local_best(pbest_pos, pbest_fit, neighbours, given)
        velocities = velocity_step(key, genomes, state.velocities, pbest_pos, lbest, params, self.lo, self.hi)
        state = PSOState(
            positions=genomes,
            velocities=velocities,
            pbest_pos=pbest_pos,
            pbest_fit=pbest_fit,
            neighbours=neighbours,
            best_theta=best_theta,
            best_fitness=best_fitness,
        )
        return state, _metrics(fitness, state, improved)


def _metrics(fitness: Array, state, improved: Array) -> dict[str, Array]:
    finite = jnp.isfinite(fitness)
    return {
        "best_fitness": state.best_fitness,
        "generation_best_fitness": jnp.max(fitness),
        "generation_mean_fitness": jnp.sum(jnp.where(finite, fitness, 0.0)) / jnp.maximum(jnp.sum(finite), 1),
        "pbest_improved_fraction": jnp.mean(improved.astype(jnp.float32)),
        "mean_speed": jnp.mean(jnp.linalg.norm(state.velocities, axis=-1)),
    }
