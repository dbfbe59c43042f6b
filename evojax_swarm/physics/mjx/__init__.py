"""MJX physics: s-bots, swarm-bot formations, the traction sensor, batched stepping.

    from evojax_swarm.physics import mjx as sbots
    swarm = sbots.build(sbots.line(4))                 # SwarmModel: MjModel + index tables
    mx = sbots.put_model(swarm.model)                  # fast-path options, deadlock guard
    data = mjx.make_data(mx)                           # (mujoco.mjx)
    data = sbots.substeps(mx, data, 10)                # one 100 ms control step
    traction = sbots.swarm_traction(data, swarm)       # f32[n, 2] (front, left), N

Modules: :mod:`.sbot` (one s-bot as MJCF), :mod:`.formations` (line, square, star,
object; rigid and semi-rigid links), :mod:`.sensors` (traction, eq. 2),
:mod:`.stepping` (solver options, substeps, the Cholesky guard).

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
   tree-sparse mass matrix) beats dense LAPACK calls; on GPUs dense is MJX's choice.

Beyond the options, the model itself: MJX's cost grows with ``nv`` and the number
of constraint rows (dense ``efc_J``, dense Newton Hessian). A rigidly linked
swarm-bot is built as *one* rigid body carrying the turrets, each chassis hinged
below its turret (:mod:`.formations`): a line of four has 18 degrees of freedom and
only contact rows, instead of 36 and 18 extra weld rows with four free s-bots. On
this 2-core CPU that is 2.3x (12.5k -> 28k env-steps/s at batch 256) for a model
that is exactly rigid instead of a soft weld.

Newton with one iteration and warm start is what C MuJoCo converges to for this
model in the first ~50 steps (traction within 0.02 N); over longer horizons the
1-iteration solutions of C and MJX drift apart (stick-slip events), while with
converged solvers (x64) they agree to 1e-3 N over 300 steps.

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
3-6 x 100 steps, a hang = no CPU time consumed for 30 s):

===========================================  ==========  =================
weld line of 4, Newton, dense mass matrix     per step    result
===========================================  ==========  =================
implicitfast (M - hD beside the Hessian)      2 indep.    hung 8/8
Euler + implicit damping (M + hD beside it)   2 indep.    hung 9/9
same, XLA_FLAGS=--xla_cpu_multi_thread_eigen=false      hung 5/5
Euler, eulerdamp off (M, then the Hessian)    chained     ran  6/6
sparse mass matrix (pure-JAX LDL), eulerdamp off         ran 14/14
===========================================  ==========  =================

The cure, by construction: on the CPU backend :func:`substeps` traces MJX with a
pure-JAX Cholesky (:func:`~.stepping.jax_cholesky`: ``cho_factor``/``cho_solve``
swapped for column-by-column ``fori_loop`` versions *during the trace only*), so
the compiled step contains no LAPACK custom call at all and cannot deadlock in any
configuration, also with several CPU devices sharing one pool. The fast path adds
a second guarantee: sparse mass matrix and no implicit damping leave at most one
factorization (the Newton Hessian), on the critical path.
:func:`check_no_concurrent_cholesky` refuses the hanging configurations when the
LAPACK path is asked for explicitly (``cholesky="lapack"``).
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
    put_model,
    substeps,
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
    "put_model",
    "substeps",
]
