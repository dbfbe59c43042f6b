"""MJX physics: s-bots, swarm-bot formations, the traction sensor, batched stepping.

    from mujoco import mjx
    from evojax_swarm.physics import mjx as sbots
    swarm = sbots.build(sbots.line(4))                 # SwarmModel: MjModel + index tables
    mx = sbots.put_model(swarm.model)                  # fast-path options, deadlock guard
    data = mjx.make_data(mx).replace(qpos=swarm.qpos_rest)
    data = sbots.substeps(mx, data, 10)                # one 100 ms control step
    traction = sbots.swarm_traction(data, swarm)       # f32[n, 2] (front, left), N

Modules: :mod:`.sbot` (one s-bot as MJCF), :mod:`.formations` (line, square, star,
object; rigid and semi-rigid links), :mod:`.sensors` (traction, eq. 2),
:mod:`.stepping` (solver options, substeps, the pure-JAX Cholesky, the guard).

The fast path (measured; ``benchmarks/mjx_swarmbot.py``)
--------------------------------------------------------
``mujoco.mjx._src.test_util.benchmark`` is fast because of the options it sets on the
model before ``put_model``: ``solver = Newton``, ``iterations = 1``,
``ls_iterations = 4``. Its ``pmap``/``vmap``/``scan`` structure is the same as a plain
``jit(scan(vmap(mjx.step)))``; what a plain loop around a stock model pays for is:

1. ``opt.iterations > 1`` (default 100): ``mjx.solve`` runs a ``lax.while_loop``.
   Vmapped, the loop runs until *every* world of the batch meets the tolerance
   (1e-8, rarely met in float32 with stick-slip friction), and on a GPU each trip
   copies the predicate to the host. With ``iterations == 1`` MJX calls the solver
   body once, no loop at all.
2. ``opt.ls_iterations`` (default 50): the line search is a ``scan`` over
   ``lax.cond``; under ``vmap`` a ``cond`` with a batched predicate becomes a
   ``select`` that evaluates both branches, so every one of the 50 steps is paid in
   full, every solver iteration.
3. Model-specific passes MJX does not skip: implicit Euler damping factors
   ``M + h D`` every step even when ``D == 0`` (C MuJoCo checks); we disable
   ``eulerdamp`` for the damping-free s-bot.
4. The Jacobian layout: on CPU the sparse layout (MJX's pure-JAX LDL of the
   tree-sparse mass matrix) needs no LAPACK call; on GPUs dense is MJX's choice.
5. Sensors where they are read: a control step of 10 physics steps runs the sensor
   stage (the force sensor's extra ``rne_postconstraint``) only in its last step
   (``substeps(..., sensors="last")``): 10% more env-steps/s for a whole generation
   on CPU, bit-identical fitness.

Beyond the options, the model itself: MJX's cost grows with ``nv`` and the number
of constraint rows (dense ``efc_J``, dense Newton Hessian). A rigidly linked
swarm-bot is built as *one* rigid body carrying the turrets, each chassis hinged
below its turret (:mod:`.formations`): a line of four has 18 degrees of freedom and
only contact rows, instead of 36 and 18 extra weld rows with four free s-bots
(12.5k -> 28k env-steps/s at batch 256 on this 2-core CPU), and it is exactly rigid
where a weld is a soft constraint.

Measured on this 2-core CPU, batch 256 (other sessions' jobs on the machine, so
+-20%): stock options (100 iterations, 50 line-search steps) 3.0k env-steps/s,
84 ms per batched step; the fast path 26k, 9.7 ms; ``test_util.benchmark`` on the
same model 26k. A full coordinated-motion generation (750k env-steps) runs at
22-31k env-steps/s; C MuJoCo's ``mj_step`` on one thread does 34-56k.

Accuracy of the fast path: from a pose settled on the floor
(``SwarmModel.qpos_rest``), float32 MJX with these options and float64 C MuJoCo
with the same options give the same traction to 1e-4 N over 80 steps of a pull
with stick-slip (tests/test_mjx_sbot.py checks 5e-3 N). Starting at ``qpos0``,
with every wheel at contact distance exactly 0, the first impact resolves
differently in C and MJX (either precision) and the trajectories drift apart,
which is why episodes start from ``qpos_rest``.

The CPU Cholesky deadlock (jaxlib 0.10.2)
-----------------------------------------
Reproduced here (2 cores, batch 256): the process sleeps forever (0% CPU) with both
XLA intra-op workers inside ``lapack_spotrf_ffi`` -> ``jax::ParallelBatchMap`` ->
``absl::BlockingCounter::Wait``. The batched Cholesky kernel splits its batch over
the *same* intra-op pool it runs on and blocks its worker until the pieces finish;
XLA's thunk executor runs independent thunks concurrently, so two *independent*
factorizations in one step occupy both workers and the pieces they wait for never
get a thread. On one core the kernel runs its batch inline (pinned runs never hung).
Which MJX configurations have two independent factorizations (measured, runs of
3-6 x 100 steps, a hang = no CPU time consumed for 30 s; the sparse row is 8 rigid
and 6 weld runs):

===============================================  =============  ==========
weld line of 4, Newton, dense mass matrix         factorizations  runs
===============================================  =============  ==========
implicitfast (M - hD beside the Hessian)          2 independent   hung 4/4
  the same, XLA_FLAGS=--xla_cpu_multi_thread_eigen=false          hung 5/5
  the same, pinned to one core (taskset -c 0)                     ran  3/3
Euler + implicit damping (M + hD beside it)       2 independent   hung 5/5
Euler, eulerdamp off (M, then the Hessian)        chained         ran  6/6
sparse mass matrix (pure-JAX LDL), eulerdamp off  1 (Hessian)     ran 14/14
the two hanging rows, pure-JAX Cholesky           no LAPACK       ran  6/6
===============================================  =============  ==========

The cure, by construction: on the CPU backend :func:`substeps` traces MJX with a
pure-JAX Cholesky (:func:`~.stepping.jax_cholesky`: ``cho_factor``/``cho_solve``
swapped for column-by-column ``fori_loop`` versions *during the trace only*), so
the compiled step contains no LAPACK custom call at all and cannot deadlock in any
configuration, also with several CPU devices sharing one pool. The fast path adds
a second guarantee: sparse mass matrix and no implicit damping leave at most one
factorization (the Newton Hessian), on the critical path.
:func:`check_no_concurrent_cholesky` refuses the hanging configurations when the
LAPACK path is asked for explicitly (``cholesky="lapack"``). The pure-JAX
factorization costs nothing measurable here (27.2k against 27.8k env-steps/s at
batch 256, sparse layout); the dense LAPACK layout is ~10% faster on one device but
safe only while its factorizations stay chained.
"""

from evojax_swarm.physics.mjx.formations import (
    FORMATIONS,
    Formation,
    SwarmModel,
    around_object,
    build,
    line,
    make_formation,
    square,
    star,
    swarm_mjcf,
)
from evojax_swarm.physics.mjx.sbot import SBotGeometry
from evojax_swarm.physics.mjx.sensors import encode_traction, swarm_traction
from evojax_swarm.physics.mjx.stepping import (
    FAST,
    SolverOptions,
    check_no_concurrent_cholesky,
    configure,
    jax_cholesky,
    put_model,
    substeps,
    without_sensors,
)

__all__ = [
    "FORMATIONS",
    "Formation",
    "SwarmModel",
    "SBotGeometry",
    "SolverOptions",
    "FAST",
    "around_object",
    "build",
    "line",
    "make_formation",
    "square",
    "star",
    "swarm_mjcf",
    "encode_traction",
    "swarm_traction",
    "check_no_concurrent_cholesky",
    "configure",
    "jax_cholesky",
    "put_model",
    "substeps",
    "without_sensors",
]
