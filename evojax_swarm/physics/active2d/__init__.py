"""active2d: overdamped self-aligning active discs in 2D, pure JAX.

Implements Ben Zion, Fersula, Bredeche & Dauchot (2023), "Morphological
computation and decentralized learning in a swarm of sterically interacting
robots", Sci. Robot. 8, eabo6140: eqs. 1–2 (self-aligning dynamics), eqs. 3–4
(overdamped pendulum on an incline, used as a test), run-and-tumble, the lit spot
and its light sensor (eqs. 5–6 use it), soft-disc contacts found through a
fixed-capacity cell grid. SI units inside (m, s, rad, N).

Public API
----------
Structure, params, state (:mod:`.world`)::

    spec   = make_spec(n_agents, walls_or_(lower, upper), max_radius=..., capacity=4,
                       neighbours="grid"|"dense"|"none", run_and_tumble=True,
                       durations="exponential"|"fixed")              # static, hashable
    bodies = make_bodies(n, radius=, v0=, mobility=, kappa=, rot_diffusion=, active=)
    params = make_params(bodies, walls=, holes=, light=, dt=, k_rep=, k_wall=,
                         trans_diffusion=, body_force=, tau_run=, tau_tumble=, pivot_rate=)
    world  = init_world(key, spec, params, position, theta=None, drive=None)

``World`` fields: position f32[n,2], theta f32[n], drive f32[n] (motor command set
by controllers), tumbling bool[n], phase_left f32[n], turn f32[n], fallen bool[n]
(sticky), contact_force f32[n,2], overflow bool[] (sticky: the grid dropped a pair;
the run is invalid), steps int32[]; ``spec`` is a static field; ``world.heading``.

Integration (:mod:`.dynamics`)::

    world = step(key, world, params)                          # one Euler–Maruyama dt
    world, frames = rollout(key, world, params, n_steps, record_every=k, record=frame)
    force, overflow = contact_forces(world, params)           # discs + walls
    v, omega = velocities(world, params, force)               # eqs. 1–2

Geometry (:mod:`.walls`): ``circle``, ``box``, ``circle_arena``, ``box_arena``,
``union``, ``no_shapes``; ``signed_distance``, ``in_solid``, ``wall_force``, ``bounds``.

Light (:mod:`.light`): ``light_spot``, ``no_light``, ``light_intensity``,
``in_light``, ``lit_fraction`` (eq. 5).

Contacts (:mod:`.forces`, :mod:`.grid`): ``pair_force``, ``grid_contact_forces``,
``dense_contact_forces``, ``grid_contacts``, ``dense_contacts``, ``CellGrid``,
``build_cells``, ``required_capacity``.

Rendering (:mod:`.render`, imported on its own, matplotlib loaded lazily):
``render(path, world, params, trajectory=None)``, ``draw(ax, world, params)``.

Contracts
---------
* ``step`` and ``rollout`` are pure and unjitted: jit them (``rollout`` with
  ``static_argnames=("n_steps", "record_every", "record")``) and ``vmap`` them over
  worlds and/or params. The spec is a static field of ``World``, so worlds with
  equal specs share one compiled executable.
* ``world.overflow`` is sticky: after a rollout, outside ``jit``, True means some
  step may have missed a contact (a cell over capacity or a disc larger than half
  a cell). The run is invalid; rebuild the spec with
  ``capacity=required_capacity(spec.grid, positions)`` or more and rerun.
* A controller acts between steps by setting ``world.drive`` (``struct.replace``);
  it senses with ``light_intensity(params.light, world.position)``,
  ``world.contact_force``, ``world.heading``.

Paper numbers (:mod:`.constants`): ``MORPHOBOT_RADIUS``, ``V0_MORPHOBOT``,
``KAPPA_ALIGNER``, ``KAPPA_FRONTER``, ``TAU_RUN``, ``TAU_TUMBLE``, ``PIVOT_RATE``, ...
"""

from . import constants
from .dynamics import contact_forces, rollout, step, velocities
from .forces import dense_contact_forces, dense_contacts, grid_contact_forces, grid_contacts, pair_force
from .grid import CellGrid, CellList, build_cells, candidates, required_capacity
from .light import Light, in_light, light_intensity, light_spot, lit_fraction, no_light
from .walls import (
    Shapes,
    bounds,
    box,
    box_arena,
    circle,
    circle_arena,
    in_solid,
    no_shapes,
    signed_distance,
    union,
    wall_force,
)
from .world import (
    Bodies,
    Frame,
    Params,
    Spec,
    World,
    frame,
    hex_positions,
    init_world,
    make_bodies,
    make_params,
    make_spec,
)

__all__ = [
    "constants",
    # world
    "Spec", "Bodies", "Params", "World", "Frame",
    "make_spec", "make_bodies", "make_params", "init_world", "frame", "hex_positions",
    # dynamics
    "step", "rollout", "contact_forces", "velocities",
    # contacts
    "pair_force", "grid_contact_forces", "dense_contact_forces", "grid_contacts", "dense_contacts",
    "CellGrid", "CellList", "build_cells", "candidates", "required_capacity",
    # geometry
    "Shapes", "no_shapes", "circle", "box", "circle_arena", "box_arena", "union",
    "signed_distance", "in_solid", "wall_force", "bounds",
    # light
    "Light", "light_spot", "no_light", "light_intensity", "in_light", "lit_fraction",
]  # fmt: skip
