"""Self-aligning active discs with run-and-tumble: one Euler–Maruyama step.

Ben Zion, Fersula, Bredeche & Dauchot (2023), Sci. Robot. 8, eabo6140, eqs. 1–2
(after Dauchot and co-workers' self-aligning active particles)::

    dr/dt = v = v0 n + mu F                                          (1)
    dn/dt = kappa (n x v) x n                                         (2)

with ``n = (cos theta, sin theta)``. Since ``(n x v) x n = v - (v.n) n`` is ``v``'s
part perpendicular to ``n``, eq. 2 is the angle equation
``dtheta/dt = kappa (n x v)_z = kappa mu (n x F)_z`` (self-propulsion drops out).
For a constant force ``f x`` this is the overdamped pendulum of eq. 3,
``dtheta/dt = -kappa mu f sin theta``, solved by
``tan(theta/2) = tan(theta_0/2) exp(-kappa mu f t)``: aligners (kappa > 0) turn to
the force (theta -> 0), fronters (kappa < 0) against it (theta -> pi). The paper
prints eq. 3 with the opposite sign, which contradicts its own text and Fig. 3E
(aligners go downhill); the sign here is the one that follows from eq. 2.

``F`` is the sum of soft-disc contacts (:mod:`.forces`), wall pushes
(:mod:`.walls`) and a constant body force (an incline, ``m g sin phi``). Noise is
added as in the paper's simulations ("adding a stochastic term to eqs. 1 and 2"):
rotational ``sqrt(2 D_r dt) xi`` per disc and optionally translational
``sqrt(2 D_t dt) xi``. The paper integrates with fifth-order Runge–Kutta; this is
Euler–Maruyama with an explicit ``dt``: first order (the incline test checks that
the error of eq. 3 halves with ``dt``).

Run-and-tumble (Results, "Individual dynamics"): robots alternate straight runs
of mean duration tau_run = 2 s and tumbles of mean tau_tumble = 4 s, during which
they pivot in place at 45°/s in a random direction. Modelled as a two-state
process per disc: each phase lasts an independent random time (exponential by
default, i.e. constant switching rates; ``Spec.durations = "fixed"`` makes them
exact), the pivot direction is drawn +-1 with equal odds at the start of every
tumble, a tumbling disc has no self-propulsion, and its heading turns at
``drive * pivot_rate``. Forces still act during tumbles (the robot is pushed and
its exoskeleton still reorients it). The phase clock runs in continuous time: a
phase's leftover below zero is carried into the next one, so mean durations are
not biased by ``dt``.

How far a tumble turns the heading is not given by the paper's main text (its
Supplementary Materials, which derive tau_P ~ 18 s, are not available here).
``Params.pivot_reversal_rate`` (gamma) reverses the pivot direction of a tumble
still under way at rate gamma, so that a tumble is a sequence of pivots of
random direction at 45°/s (the paper's "pivoting motions of random duration and
random direction"); the sign is resampled each step with the exact reversal
probability of a telegraph process, ``(1 - exp(-2 gamma dt)) / 2``. ``gamma = 0``
(the default) is one direction per tumble: a tumble of Exp(4 s) then turns by
180° on average. With ``a = 1/tau_run``, ``b = 1/tau_tumble``, ``w`` the pivot
rate and ``D_r`` the rotational diffusion, the ensemble MSD crosses from
ballistic (``p_run v0^2 t^2``, ``p_run = tau_run / (tau_run + tau_tumble)``) to
diffusive (``4 D t``) at::

    tau_P = 4 D / (p_run v0^2) = 2 / (D_r + a (1 - b / B)),
    B = b + D_r + w^2 / (b + D_r + 2 gamma)

(``b / B`` is the mean cosine of one tumble's turn; derivation and check in
``studies/morphobots_calibration.py``). gamma = 0 gives 4.3 s for the paper's
numbers; the calibration study fits gamma to the paper's tau_P with tau_run,
tau_tumble and the pivot rate held at the printed values.

:func:`step` is Euler–Maruyama; :func:`heun_step` is the stochastic Heun
(predictor–corrector) step with the same noise and the same phase clock, for
checking that the integrator does not move a result (``rollout(...,
integrator=heun_step)``).

Disc roles: ``Bodies.active`` False is a passive movable disc (no propulsion, no
pivots). An active disc with ``drive = 0`` is a robot with its motors off (stopped in
the light, or one of a wall of turned-off robots): the same disc with the same
contacts, no propulsion, no pivots, its mobility times ``Params.stopped_mobility``.
Discs whose centre enters a hole are frozen and out of play.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from evojax_swarm import struct

from .forces import dense_contact_forces, grid_contact_forces
from .walls import in_solid, wall_force
from .world import Params, World, frame

Array = jax.Array

__all__ = ["contact_forces", "velocities", "step", "heun_step", "rollout"]


def contact_forces(world: World, params: Params) -> tuple[Array, Array]:
    """Disc–disc plus wall forces ``f32[n, 2]`` on every disc, and ``overflow: bool[]``."""
    spec, b = world.spec, params.bodies
    in_play = ~world.fallen
    if spec.neighbours == "grid":
        pairs, overflow = grid_contact_forces(
            spec.grid, world.position, b.radius, in_play, params.k_rep, batch_size=spec.force_chunk
        )
    elif spec.neighbours == "dense":
        pairs = dense_contact_forces(world.position, b.radius, in_play, params.k_rep)
        overflow = jnp.asarray(False)
    else:
        pairs, overflow = jnp.zeros_like(world.position), jnp.asarray(False)
    walls = jax.vmap(wall_force, (None, 0, 0, None))(params.walls, world.position, b.radius, params.k_wall)
    return jnp.where(in_play[:, None], pairs + walls, 0.0), overflow


def _velocity(heading, propulsion, mobility, force):
    return propulsion * heading + mobility * force  # eq. 1


def _turning(heading, velocity, kappa):
    return kappa * (heading[0] * velocity[1] - heading[1] * velocity[0])  # eq. 2, kappa (n x v)_z


def velocities(world: World, params: Params, force: Array) -> tuple[Array, Array]:
    """Deterministic ``v: f32[n, 2]`` (eq. 1) and ``dtheta/dt: f32[n]`` (eq. 2 plus
    tumble pivots) under the total force ``force: f32[n, 2]``."""
    b = params.bodies
    running = ~world.tumbling if world.spec.run_and_tumble else jnp.ones_like(world.tumbling)
    propulsion = jnp.where(b.active & running, world.drive * b.v0, 0.0)
    # a robot with its motors off (drive 0) may slide less easily than a vibrating one
    mobility = b.mobility * jnp.where(b.active & (world.drive <= 0.0), params.stopped_mobility, 1.0)
    heading = world.heading
    v = jax.vmap(_velocity)(heading, propulsion, mobility, force)
    omega = jax.vmap(_turning)(heading, v, b.kappa)
    if world.spec.run_and_tumble:
        pivoting = b.active & world.tumbling
        omega = omega + jnp.where(pivoting, world.drive * params.pivot_rate * world.turn, 0.0)
    return v, omega


def _run_and_tumble(bits, world: World, params: Params):
    """Advance the phase clocks. One ``uint32`` per disc drives the draws: its top
    23 bits a uniform (the next duration at a switch, else the pivot-reversal
    test), its lowest bit the pivot direction of a new tumble."""
    left = world.phase_left - params.dt
    switch = left <= 0.0
    tumbling = world.tumbling ^ switch
    mean = jnp.where(tumbling, params.tau_tumble, params.tau_run)
    uniform = (bits >> 9).astype(jnp.float32) * jnp.float32(2.0**-23)  # [0, 1)
    if world.spec.durations == "exponential":
        fresh = -mean * jnp.log1p(-uniform)
    else:
        fresh = mean
    left = jnp.where(switch, left + fresh, left)
    sign = jnp.where((bits & 1) == 1, 1.0, -1.0)
    # exact for the sign of a telegraph process of rate gamma sampled every dt; 0 when gamma = 0
    p_reverse = -0.5 * jnp.expm1(-2.0 * params.pivot_reversal_rate * params.dt)
    reverse = tumbling & ~switch & (uniform < p_reverse)
    turn = jnp.where(switch & tumbling, sign, jnp.where(reverse, -world.turn, world.turn))
    return tumbling, left, turn


def _advance(key: Array, world: World, params: Params, corrector: bool) -> World:
    k_rot, k_rt, k_trans = jax.random.split(key, 3)
    n, dt = world.spec.n_agents, params.dt
    b = params.bodies

    contact, overflow = contact_forces(world, params)
    force = contact + params.body_force
    v, omega = velocities(world, params, force)

    in_play = ~world.fallen
    # Normals are costly on a CPU (benchmarks/results/NOTES.md): the translational ones
    # are drawn only when the params have a translational noise at all.
    rot_noise = jnp.sqrt(2.0 * b.rot_diffusion * dt) * jax.random.normal(k_rot, (n,))
    if params.trans_diffusion is None:
        trans_noise = jnp.zeros((), world.position.dtype)
    else:
        trans_noise = jnp.sqrt(2.0 * params.trans_diffusion * dt) * jax.random.normal(k_trans, (n, 2))
    if corrector:
        # Heun: drift averaged over the start and the Euler-predicted end (additive noise,
        # so the same increments enter both); the pivot state is that of the step's start
        predicted = struct.replace(
            world, position=world.position + v * dt + trans_noise, theta=world.theta + omega * dt + rot_noise
        )
        contact_end, overflow_end = contact_forces(predicted, params)
        v_end, omega_end = velocities(predicted, params, contact_end + params.body_force)
        v, omega = 0.5 * (v + v_end), 0.5 * (omega + omega_end)
        overflow = overflow | overflow_end
    position = jnp.where(in_play[:, None], world.position + v * dt + trans_noise, world.position)
    theta = jnp.where(in_play, world.theta + omega * dt + rot_noise, world.theta)
    theta = jnp.mod(theta + jnp.pi, 2 * jnp.pi) - jnp.pi  # keep f32 resolution over long runs

    if world.spec.run_and_tumble:
        tumbling, phase_left, turn = _run_and_tumble(jax.random.bits(k_rt, (n,), jnp.uint32), world, params)
    else:
        tumbling, phase_left, turn = world.tumbling, world.phase_left, world.turn

    fallen = world.fallen | jax.vmap(in_solid, (None, 0))(params.holes, position)
    return struct.replace(
        world,
        position=position,
        theta=theta,
        tumbling=tumbling,
        phase_left=phase_left,
        turn=turn,
        fallen=fallen,
        contact_force=contact,
        overflow=world.overflow | overflow,
        steps=world.steps + 1,
    )


def step(key: Array, world: World, params: Params) -> World:
    """Advance ``world`` by ``params.dt`` (Euler–Maruyama); pure, jittable, vmappable over worlds."""
    return _advance(key, world, params, corrector=False)


def heun_step(key: Array, world: World, params: Params) -> World:
    """Advance ``world`` by ``params.dt`` with the stochastic Heun step (second order in
    the drift, two force evaluations); same keys, noise and phase clock as :func:`step`."""
    return _advance(key, world, params, corrector=True)


def rollout(
    key: Array,
    world: World,
    params: Params,
    n_steps: int,
    *,
    record_every: int = 0,
    record: Callable[[World], object] = frame,
    integrator: Callable[[Array, World, Params], World] = step,
):
    """``n_steps`` steps under ``lax.scan``; returns ``(world, frames)``.

    With ``record_every = k > 0`` (``n_steps`` a multiple of k), ``frames`` stacks
    ``record(world)`` after steps ``k, 2k, ..., n_steps`` (default :class:`Frame`);
    with 0, ``frames`` is None. ``n_steps``, ``record_every`` and ``record`` are
    static: ``jax.jit(rollout, static_argnames=("n_steps", "record_every", "record"))``
    (add ``"integrator"`` to pass :func:`heun_step`). Every step gets its own key
    from one split of ``key``.
    """

    def body(w, k):
        return integrator(k, w, params), None

    if record_every <= 0:
        world, _ = jax.lax.scan(body, world, jax.random.split(key, n_steps))
        return world, None
    n_frames, rest = divmod(n_steps, record_every)
    if rest:
        raise ValueError(f"n_steps={n_steps} is not a multiple of record_every={record_every}")

    def chunk(w, keys):
        w, _ = jax.lax.scan(body, w, keys)
        return w, record(w)

    keys = jax.random.split(key, (n_frames, record_every))
    return jax.lax.scan(chunk, world, keys)

